"""The bimanual grip and lift of the box (hil_sim/grip_demo.py): both grippers on one emulated
U2D2, commanded through the supervisor (gripper subsystems beside the arms), the servos' goals
turned into jaw torque in MuJoCo; then the host is killed holding the box."""

from __future__ import annotations

from hil_sim.grip_demo import GRIP_CURRENT_MA, HOLD_S, MAX_SLIP_M, MIN_GAIN_M, run_grip


def test_both_grippers_grip_and_lift_the_box_and_a_dead_host_keeps_it() -> None:
    r = run_grip()
    assert r.both_in_contact, r
    assert r.box_height_gain_m >= MIN_GAIN_M, r
    assert r.held_s >= HOLD_S - 1e-9, r
    assert r.slip_m <= MAX_SLIP_M, r
    assert r.ok
    assert r.gripper_states == {"left": "enabled", "right": "enabled"}  # supervised throughout
    for a in r.arms:
        assert a.driver_gripping, a  # the host driver sees a stalled, squeezing jaw
        assert abs(a.goal_current_ma - GRIP_CURRENT_MA) < 5.0, a
        assert 0.0 < a.jaw_angle_rad < 0.4, a  # stopped on the wall, not closed on nothing
        assert a.jaw_torque_nm < 0.0  # closing torque, limited by the goal current
        assert a.ee_pos_error_mm < 5.0, a
    hd = r.host_dead
    assert hd is not None
    # Squeezing with the Bus Watchdog off: it never fires, the grip current stays, the box stays.
    assert all(v == float("inf") for v in hd.watchdog_stop_s.values()), hd
    for before, after in hd.grip_current_ma.values():
        assert after > 0.95 * before > 0.9 * GRIP_CURRENT_MA, hd
    assert hd.box_drop_m < MAX_SLIP_M and hd.box_slip_m < MAX_SLIP_M, hd


def test_the_gripped_box_stays_in_the_jaws_for_a_carry_s_length() -> None:
    """20 s held (a recycling carry's length): the pinched walls do not creep out of the jaws.
    With MuJoCo's default pyramidal friction cones and impratio 1 (the world before) the box
    slid 45 mm and was back on the table after ~5 s; room.xml's elliptic cones hold it."""
    r = run_grip(hold_s=20.0, kill_the_host=False)
    assert r.both_in_contact, r
    assert r.held_s >= 20.0 - 1e-9, r
    assert r.slip_m <= MAX_SLIP_M, r
    assert r.host_dead is None


def test_the_descent_leaves_the_box_where_it_stood() -> None:
    """The fixed jaw clears the wall's inner face on the way down (GRASP_OUTWARD_M): both EEs
    reach their grasp (with the site 3 mm outward the right fixed jaw landed on the wall's top
    edge and stayed there, 36 mm short of its grasp)."""
    notes: list[str] = []
    r = run_grip(notes.append, hold_s=0.1, kill_the_host=False)
    grasp = next(n for n in notes if n.startswith("grasp pose"))
    errs = [float(w) for w in grasp.replace(",", " ").split() if w.replace(".", "").isdigit()]
    assert len(errs) == 2 and max(errs) < 3.0, grasp
    assert r.both_in_contact, r
