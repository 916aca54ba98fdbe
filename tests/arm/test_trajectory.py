"""Ruckig joint references: within v/a/j limits (finite differences), reach, resume from rest."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from yor_host.arm.trajectory import JointTrajectory, TrajectoryError
from yor_host.config.arms import JointLimits

DT = 0.005
LIM = JointLimits.piper()
LO, HI = np.array(LIM.q_min), np.array(LIM.q_max)
V, A, J = np.array(LIM.v_max), np.array(LIM.a_max), np.array(LIM.j_max)
REL = 1e-6  # Ruckig's profiles touch the limits exactly; allow rounding only
POS_EPS = 1e-8  # [rad] Ruckig's rounding at a target on a limit (seen: 1e-9)


def in_range(frac: list[float]) -> np.ndarray:
    return LO + np.array(frac) * (HI - LO)


fracs = st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6)


def run(tr: JointTrajectory, max_steps: int = 20_000) -> np.ndarray:
    qs = []
    for _ in range(max_steps):
        q, _qd, _qdd, done = tr.step()
        qs.append(q)
        if done:
            return np.array(qs)
    raise AssertionError("trajectory did not finish")


def check_limits(q0: np.ndarray, qs: np.ndarray) -> None:
    """First, second and third finite differences of the sampled positions (from rest at q0)."""
    hist = np.vstack([q0, q0, q0, qs])  # at rest before the first step
    v = np.diff(hist, axis=0) / DT
    a = np.diff(v, axis=0) / DT
    j = np.diff(a, axis=0) / DT
    assert np.all(np.abs(v) <= V * (1 + REL)), np.abs(v).max(axis=0)
    assert np.all(np.abs(a) <= A * (1 + REL)), np.abs(a).max(axis=0)
    assert np.all(np.abs(j) <= J * (1 + REL)), np.abs(j).max(axis=0)
    assert np.all(qs >= LO - POS_EPS) and np.all(qs <= HI + POS_EPS)


@settings(max_examples=60)
@given(fracs, fracs)
def test_references_respect_limits_and_reach_the_target(start, goal):
    q0, q1 = in_range(start), in_range(goal)
    tr = JointTrajectory(DT, LIM)
    tr.reset(q0)
    tr.set_target(q1)
    qs = run(tr)
    check_limits(q0, qs)
    np.testing.assert_array_equal(qs[-1], q1)
    q, qd, qdd, done = tr.step()  # stays there, at rest
    assert done
    np.testing.assert_array_equal(q, q1)
    np.testing.assert_array_equal(qd, np.zeros(6))
    np.testing.assert_array_equal(qdd, np.zeros(6))


@settings(max_examples=60)
@given(fracs, fracs, fracs, st.integers(1, 150))
def test_retargeting_mid_motion_stays_within_limits(start, goal1, goal2, k):
    """A new target while moving: continuous from the current reference; refused if it would
    overshoot a joint limit (then the old plan continues)."""
    q0 = in_range(start)
    tr = JointTrajectory(DT, LIM)
    tr.reset(q0)
    tr.set_target(in_range(goal1))
    qs = [tr.step()[0] for _ in range(k)]
    goal = in_range(goal2)
    try:
        tr.set_target(goal)
        accepted = True
    except TrajectoryError as e:
        assert "would overshoot" in str(e)
        accepted = False
    rest = run(tr)
    check_limits(q0, np.vstack([np.array(qs), rest]))
    np.testing.assert_array_equal(rest[-1], goal if accepted else in_range(goal1))


def test_overshoot_of_a_joint_limit_is_refused_and_the_plan_kept():
    """A target passed at speed near a limit: the brake to rest after it would leave the range."""
    tr = JointTrajectory(DT, LIM)
    q0 = np.array([-2.0, 1.57, -1.3, 0.0, 0.0, 0.0])
    tr.reset(q0)
    far = q0.copy()
    far[0] = 2.0
    tr.set_target(far)
    for _ in range(100):
        tr.step()
    near = far.copy()
    near[0] = HI[0] - 0.1
    qd = np.zeros(6)
    qd[0] = 2.0  # stopping from 2 rad/s takes ~0.3 rad > 0.1 rad to the limit
    with pytest.raises(TrajectoryError, match=r"joint 1 would overshoot its upper limit") as info:
        tr.set_target(near, qd)
    assert info.value.joint == 0
    qs = run(tr)
    np.testing.assert_array_equal(qs[-1], far)  # the previous plan went on
    assert qs[:, 0].max() <= HI[0]
    qd[0] = 0.5  # slow enough to brake in time: accepted
    tr.set_target(near, qd)
    qs = run(tr)
    assert qs[-1, 0] > near[0] and qs[:, 0].max() <= HI[0]


def test_target_outside_limits_is_refused_naming_joint_and_limit():
    tr = JointTrajectory(DT, LIM)
    tr.reset(np.zeros(6) + (LO + HI) / 2)
    bad = (LO + HI) / 2
    bad[2] = 0.1  # J3 upper limit is 0 rad
    with pytest.raises(TrajectoryError, match=r"joint 3 target 0\.1000 rad .* upper limit 0\.0000"):
        tr.set_target(bad)
    bad = (LO + HI) / 2
    bad[1] = -0.2
    with pytest.raises(TrajectoryError, match=r"joint 2 .* lower limit") as info:
        tr.set_target(bad)
    assert info.value.joint == 1
    with pytest.raises(TrajectoryError, match="not finite"):
        tr.set_target(np.full(6, np.nan))
    with pytest.raises(TrajectoryError, match="velocity limit"):
        tr.set_target((LO + HI) / 2, np.full(6, 10.0))


def test_resume_from_rest_at_the_measured_pose_no_lurch():
    tr = JointTrajectory(DT, LIM)
    q0 = np.array([0.0, 1.57, -1.3, 0.0, 0.0, 0.0])
    tr.reset(q0)
    goal = np.array([1.0, 1.0, -0.5, 0.5, 0.5, 1.0])
    tr.set_target(goal)
    for _ in range(60):
        tr.step()  # moving fast now
    # A stop, then the arm was pushed: the measured pose differs from the old reference.
    q_meas = np.array([0.3, 1.4, -1.0, 0.1, 0.1, 0.2])
    tr.reset(q_meas)
    q, qd, qdd, done = tr.step()
    assert done
    np.testing.assert_array_equal(q, q_meas)
    np.testing.assert_array_equal(qd, np.zeros(6))
    np.testing.assert_array_equal(qdd, np.zeros(6))
    tr.set_target(goal)
    qs = run(tr)
    check_limits(q_meas, qs)  # from rest at q_meas: the first steps move by jerk-limited amounts
    assert np.max(np.abs(qs[0] - q_meas)) <= J.max() * DT**3  # <= j dt^3 / 6 per axis, bounded
    np.testing.assert_array_equal(qs[-1], goal)


def test_moving_target_is_followed_by_a_brake_to_rest_inside_the_range():
    tr = JointTrajectory(DT, LIM)
    q0 = (LO + HI) / 2
    tr.reset(q0)
    goal = q0 + 0.3
    qd = np.full(6, 0.5)
    tr.set_target(goal, qd)
    qs = run(tr)
    check_limits(q0, qs)
    assert np.all(qs[-1] > goal)  # braked beyond the pass-through point
    assert tr.done
    np.testing.assert_array_equal(tr.target, qs[-1])


def _stream(horizon_s: float, seconds: float = 1.0, v: float = 0.3,
            check: object = None) -> tuple[JointTrajectory, float]:
    """A target moving at ``v`` rad/s on every joint, streamed every 1/120 s with its velocity
    (as a world hold sends), the reference stepped at 200 Hz; the reference's largest distance
    from the moving target over the last half (rad)."""
    tr = JointTrajectory(DT, LIM)
    q0 = LO + 0.3 * (HI - LO)
    tr.reset(q0)
    t, next_t, worst = 0.0, 0.0, 0.0
    qd = np.full(6, v)
    while t < seconds:
        if t >= next_t - 1e-12:
            tr.set_target(q0 + qd * t, qd, check_path=check, horizon_s=horizon_s)  # type: ignore[arg-type]
            next_t += 1.0 / 120.0
        t += DT
        q, _qd, _qdd, _done = tr.step()
        if t > seconds / 2:
            worst = max(worst, float(np.max(np.abs(q - (q0 + qd * t)))))
    return tr, worst


def test_a_streamed_moving_target_is_ridden_on_not_trailed():
    """A target at q(t) moving at qd, planned with a horizon, is reached where it will be after
    the horizon: the reference then stays on it (here within 1e-4 rad). Planned to its present
    position instead (no horizon), the time-optimal plan arrives after the target moved on and
    trails it (here ~0.02 rad, a few mm at the EE)."""
    _tr, on = _stream(0.05)
    _tr, trailing = _stream(0.0)
    assert on < 1e-4, on
    assert trailing > 0.01, trailing


def test_a_moving_target_whose_brake_would_leave_the_range_is_refused_and_the_plan_kept():
    tr = JointTrajectory(DT, LIM)
    q0 = HI - 0.05
    tr.reset(q0)
    with pytest.raises(TrajectoryError, match="overshoot its upper limit"):
        tr.set_target(HI - 0.02, np.full(6, 0.5), horizon_s=0.05)
    np.testing.assert_array_equal(tr.target, q0)


def test_a_bad_horizon_is_refused():
    tr = JointTrajectory(DT, LIM)
    tr.reset((LO + HI) / 2)
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(TrajectoryError, match="horizon_s"):
            tr.set_target((LO + HI) / 2, np.full(6, 0.1), horizon_s=bad)


def test_a_small_streamed_step_is_path_checked_at_its_end_and_a_long_move_everywhere():
    """A segment no joint spans more than PATH_RESOLUTION_RAD of (a streamed target, the brake
    after it) has every pose within the resolution of its end: one check. Ruckig 0.19 reports
    a brake's extrema as including 0 rad, which would make every brake away from 0 look long."""
    from yor_host.arm.trajectory import PATH_RESOLUTION_RAD

    calls: list[np.ndarray] = []
    counting = [False]

    def check(q: np.ndarray) -> str:
        if counting[0]:
            calls.append(q)
        return ""
    tr, _ = _stream(0.05, seconds=0.5, v=0.3, check=check)  # on the target by now
    counting[0] = True
    q_now, qd_now, _ = tr.state()
    for k in range(10):  # ten more streamed targets, one every two steps
        tr.set_target(q_now + qd_now * 2 * DT * k, qd_now, check_path=check, horizon_s=0.05)
        for _ in range(2):
            tr.step()
    assert len(calls) <= 10 * 3, len(calls)  # the join: 1; the brake from 0.3 rad/s: 2
    calls.clear()
    q_now = tr.state()[0]
    tr = JointTrajectory(DT, LIM)
    tr.reset(q_now)
    tr.set_target(q_now + 0.5, check_path=check)  # a long move: sampled along the path
    assert len(calls) >= 0.5 / PATH_RESOLUTION_RAD
    steps = np.max(np.abs(np.diff(np.array([q_now, *calls]), axis=0)), axis=1)
    assert np.all(steps <= PATH_RESOLUTION_RAD + 1e-9)


def test_a_collision_at_a_small_step_s_end_refuses_it():
    tr = JointTrajectory(DT, LIM)
    q0 = (LO + HI) / 2
    tr.reset(q0)
    with pytest.raises(TrajectoryError, match="collide"):
        tr.set_target(q0 + 0.001, check_path=lambda q: "arm in the table")
    np.testing.assert_array_equal(tr.target, q0)  # the plan kept


def test_reset_outside_the_range_holds_there_and_may_move_back_in():
    tr = JointTrajectory(DT, LIM)
    q0 = np.array([0.0, -0.002, -1.0, 0.0, 0.0, 0.0])  # J2 resting a hair below 0
    tr.reset(q0)
    q, *_ = tr.step()
    np.testing.assert_array_equal(q, q0)
    goal = np.array([0.0, 0.5, -1.0, 0.0, 0.0, 0.0])
    tr.set_target(goal)
    np.testing.assert_array_equal(run(tr)[-1], goal)


def test_step_before_reset_is_an_error():
    with pytest.raises(TrajectoryError, match="reset"):
        JointTrajectory(DT, LIM).step()


# -- the controller's step: trajectory + gravity + stiffness (gravity stubbed here) -------------


def _controller():
    from yor_host.arm.controller import ArmController
    from yor_host.arm.stiffness import StiffnessGains

    def gravity(q: np.ndarray, lift_travel_m: float) -> np.ndarray:
        return np.array([0.0, 10.0 * np.cos(q[1]), 3.0, 0.0, 0.1, 0.0])

    gains = StiffnessGains(np.array([20.0, 30.0, 25.0, 10.0, 10.0, 5.0]),
                           np.array([1.0, 1.5, 1.0, 0.5, 0.5, 0.3]))
    return ArmController("left", gravity, gains, limits=LIM, dt=DT), gravity, gains


def test_controller_holds_until_a_target_then_tracks_from_the_measured_pose():
    from yor_host.arm.controller import Mode

    ctl, gravity, _ = _controller()
    q0 = np.array([0.0, 0.3, -0.5, 0.0, 0.0, 0.0])
    cmd = ctl.step(0.0, q0, np.zeros(6))  # no target yet: hold
    assert ctl.mode is Mode.HOLD
    np.testing.assert_array_equal(cmd.q_des, q0)
    np.testing.assert_array_equal(cmd.qd_ref, np.zeros(6))
    np.testing.assert_allclose(cmd.drive_torque(q0, np.zeros(6)), gravity(q0, 0.0), atol=1e-12)
    goal = np.array([0.5, 1.0, -1.0, 0.2, 0.1, 0.3])
    ctl.set_joint_target(goal)
    assert ctl.mode is Mode.TRACK
    q = q0
    prev = q0
    for i in range(1, 400):
        cmd = ctl.step(i * DT, q, np.zeros(6))
        assert np.all(np.abs(cmd.q_des - prev) <= V * DT * (1 + REL))
        prev = cmd.q_des
        q = cmd.q_des  # a perfect arm follows the reference
    assert ctl.status().done
    np.testing.assert_array_equal(cmd.q_des, goal)
    np.testing.assert_allclose(cmd.drive_torque(goal, np.zeros(6)), gravity(goal, 0.0),
                               atol=1e-12)


def test_controller_refuses_out_of_limit_target_and_keeps_holding():
    from yor_host.arm.controller import Mode

    ctl, _, _ = _controller()
    q0 = np.array([0.0, 0.3, -0.5, 0.0, 0.0, 0.0])
    ctl.hold(0.0, q0, np.zeros(6))
    bad = q0.copy()
    bad[4] = 2.0
    with pytest.raises(TrajectoryError, match=r"left arm: joint 5 target"):
        ctl.set_joint_target(bad)
    assert ctl.mode is Mode.HOLD
    cmd = ctl.step(DT, q0 + 0.01, np.zeros(6))
    np.testing.assert_array_equal(cmd.q_des, q0)  # still the latched pose


def test_controller_hold_latches_the_pose_and_resumes_without_lurch():
    ctl, _, gains = _controller()
    q0 = np.array([0.0, 0.3, -0.5, 0.0, 0.0, 0.0])
    ctl.hold(0.0, q0, np.zeros(6))
    ctl.set_joint_target(np.array([1.0, 1.0, -1.0, 0.0, 0.0, 0.0]))
    q = q0
    for i in range(1, 50):
        q = ctl.step(i * DT, q, np.zeros(6)).q_des
    moving = q.copy()
    cmd = ctl.hold(50 * DT, moving, np.full(6, 0.5))  # stop while moving
    np.testing.assert_array_equal(cmd.q_des, moving)
    pushed = moving + 0.05
    cmd = ctl.hold(51 * DT, pushed, np.zeros(6))
    np.testing.assert_array_equal(cmd.q_des, moving)  # the spring pulls back to the latch
    tau = cmd.drive_torque(pushed, np.zeros(6)) - cmd.gravity
    np.testing.assert_allclose(tau, -gains.kp * 0.05, atol=1e-9)
    # Resume: the new plan starts at rest at the measured (pushed) pose.
    ctl.set_joint_target(np.array([1.0, 1.0, -1.0, 0.0, 0.0, 0.0]))
    cmd = ctl.step(52 * DT, pushed, np.zeros(6))
    assert np.max(np.abs(cmd.q_des - pushed)) <= J.max() * DT**3
    np.testing.assert_array_equal(cmd.qd_ref, ctl.traj.state()[1])


def test_a_steady_hold_is_the_same_command_every_period_until_the_lift_moves():
    # Gravity at the held pose, not at each noisy measurement: the driver can leave an unchanged
    # MIT command unrepeated (a PiPER executes its newest command); a lift move recomputes it.
    calls = []
    ctl, gravity, _ = _controller()

    def counted(q: np.ndarray, lift_travel_m: float) -> np.ndarray:
        calls.append(lift_travel_m)
        return gravity(q, lift_travel_m) + np.array([0, 0, 0, 0, 0, lift_travel_m])

    ctl.gravity = counted
    q0 = np.array([0.0, 0.3, -0.5, 0.0, 0.0, 0.0])
    rng = np.random.default_rng(0)
    first = ctl.hold(0.0, q0, np.zeros(6), 0.1)
    for i in range(1, 50):
        noisy = q0 + rng.normal(0.0, 1e-3, 6)
        assert ctl.hold(i * DT, noisy, np.zeros(6), 0.1) is first
    assert calls == [0.1]
    np.testing.assert_allclose(first.gravity, gravity(q0, 0.1) + np.array([0, 0, 0, 0, 0, 0.1]))
    moved = ctl.hold(50 * DT, q0, np.zeros(6), 0.2)
    assert calls == [0.1, 0.2] and moved.gravity[5] == pytest.approx(0.2)
    np.testing.assert_array_equal(moved.q_des, q0)  # still the pose latched at the start
    from yor_host.arm.stiffness import StiffnessGains

    ctl.gains = StiffnessGains(ctl.gains.kp * 0.5, ctl.gains.kd)  # new gains: a new command
    softer = ctl.hold(51 * DT, q0, np.zeros(6), 0.2)
    np.testing.assert_allclose(softer.kp, moved.kp * 0.5)


def test_controller_rejects_time_going_backwards_and_nan_measurements():
    ctl, _, _ = _controller()
    ctl.hold(1.0, np.zeros(6), np.zeros(6))
    with pytest.raises(ValueError, match="not after"):
        ctl.hold(0.5, np.zeros(6), np.zeros(6))
    with pytest.raises(ValueError, match="not finite"):
        ctl.step(2.0, np.full(6, np.nan), np.zeros(6))


def test_controller_refuses_inf_and_wrong_shapes_in_the_measurement():
    ctl, _, _ = _controller()
    ctl.hold(0.0, np.zeros(6), np.zeros(6))
    for q, qd in ((np.array([0, 0, np.inf, 0, 0, 0]), np.zeros(6)),
                  (np.zeros(6), np.array([0, 0, 0, 0, -np.inf, 0]))):
        with pytest.raises(ValueError, match="not finite"):
            ctl.step(1.0, q, qd)
    with pytest.raises(ValueError, match="shape"):
        ctl.step(2.0, np.zeros(5), np.zeros(6))
    big = np.full(6, 1e308)  # finite values whose sum overflows still pass (as before)
    ctl.hold(3.0, big, np.zeros(6))
    assert ctl._q_meas is not None and ctl._q_meas[0] == 1e308


def test_a_twist_beyond_the_joint_speeds_is_scaled_into_them_and_planned() -> None:
    """The feed-forward of an EE twist no joint can follow is scaled down as a whole (its
    direction kept) to just inside the velocity limits, so the plan is accepted."""
    from yor_host.arm.controller import ArmController
    from yor_host.arm.model import YorModel
    from yor_host.arm.stiffness import StiffnessGains

    m = YorModel.load()
    c = ArmController.from_model(m, "left", StiffnessGains(np.full(6, 100.0), np.full(6, 3.0)))
    q = np.array([0.017, 1.886, -0.96, 0.99, 1.008, 0.912])  # the teleop home, pointing down
    c.hold(0.0, q, np.zeros(6), 0.4)
    twist = (0.0, 1.4, 0.0, 0.0, 0.0, 2.9)  # far beyond what the joints can do at 3 rad/s
    raw = c.ik.joint_velocity(q, twist)
    qd = c.task_joint_velocity(q, twist)
    assert np.max(np.abs(raw)) > V.max()
    assert np.all(np.abs(qd) <= V)
    assert np.max(np.abs(qd) / V) == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(qd / np.linalg.norm(qd), raw / np.linalg.norm(raw), atol=1e-12)
    c.set_joint_target(q, qd)  # accepted
