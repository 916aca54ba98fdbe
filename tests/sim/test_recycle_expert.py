"""The recycling task's scripted expert (hil_sim.recycle_demo.RecycleExpert) as a step function:
its phases end on the measured state, its actions are the 19-D layout's, a phase that cannot end
fails the episode naming it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from yor_client import messages as m

from hil_sim import recycle_scene as rs
from hil_sim.recycle_demo import RecycleExpert, environment_state, route
from hil_sim.remote_procs import quat_down
from yor_host.kinematics.se2 import SE2
from yor_host.record.action import decode

DT = 1.0 / 30.0


def _state(ee: dict[str, np.ndarray], base: SE2, jaw: float, t: float,
           lift_m: float = 1.0) -> m.RobotState:
    arms = {s: m.ArmState(q=np.zeros(6), qd=np.zeros(6), tau=np.zeros(6), ee_pos=p,
                          ee_quat=np.array([0.0, 1.0, 0.0, 0.0])) for s, p in ee.items()}
    return m.RobotState(
        stamp_s=t, seq=int(t * 30), arms=arms,
        grippers={s: m.GripperState(position_rad=jaw, current_ma=0.0) for s in ee},
        lift=m.LiftState(height_m=lift_m, velocity_mps=0.0, homed=True, moving=False),
        base=m.BaseState(odom=m.Pose2(base.x, base.y, base.theta)))


def _expert(seed: int = 2) -> tuple[RecycleExpert, np.ndarray]:
    lay = rs.layout(seed)
    env = environment_state(lay, SE2(), (lay.box_x_m, lay.box_y_m, lay.box_yaw_rad))
    q = {s: np.asarray(quat_down(s)) for s in ("left", "right")}  # EE x outward
    grasp = {"left": (np.array([0.45, 0.18, -0.2]), q["left"]),
             "right": (np.array([0.45, -0.18, -0.2]), q["right"])}
    hold = {"left": (np.array([0.2, 0.3, 0.1]), q["left"]),
            "right": (np.array([0.2, -0.3, 0.1]), q["right"])}
    return RecycleExpert(grasp, env, 1.0, hold), env


def _run(expert: RecycleExpert, follow: float, t_end: float = 200.0) -> list[np.ndarray]:
    """Measured state chasing the commanded targets (first order, ``follow`` per tick)."""
    ee = {s: p.copy() for s, (p, _) in expert.arms.items()}
    base = np.zeros(3)
    lift = 1.0
    actions = []
    t = 0.0
    while not expert.done and not expert.failed and t < t_end:
        st = _state(ee, SE2(*base), 0.0, t, lift)
        a = expert.step(t, st, SE2())
        actions.append(a)
        tgt = decode(a)
        for s in ee:
            ee[s] = ee[s] + follow * (tgt.arms[s].pos - ee[s])
        goal = np.array([tgt.base.x, tgt.base.y, tgt.base.theta])
        base = base + follow * (goal - base)
        lift = lift + follow * (tgt.lift_height_m - lift)
        t += DT
    return actions


def test_the_expert_goes_through_every_phase_in_order_and_ends_at_the_drop_pose() -> None:
    expert, env = _expert()
    actions = _run(expert, follow=0.2)
    assert expert.done and not expert.failed
    assert [n for n, _ in expert.log] == [
        "open", "approach", "pregrasp", "grasp", "close", "raise", "backup", "side_step",
        "past_pillar", "drop_pose", "release", "clear"]
    _, drop, _ = route(env)[-1]
    last = decode(actions[-1])
    assert (last.base.x, last.base.y) == pytest.approx((drop.x, drop.y), abs=1e-9)
    assert last.base.theta == pytest.approx(drop.theta, abs=1e-9)
    # The jaws: open, closed around the box while it is carried, open at the release.
    jaws = [decode(a).arms["left"].gripper_rad for a in actions]
    closed = [j < 0.0 for j in jaws]
    first, last_closed = closed.index(True), len(closed) - 1 - closed[::-1].index(True)
    assert all(closed[first:last_closed + 1]) and not closed[-1]
    # The approach: outward of each wall (the left EE to +y, the right to -y of its grasp).
    k_app = math.ceil(dict(expert.log)["approach"] / DT) + 1
    app = decode(actions[k_app]).arms
    assert app["left"].pos[1] > expert.grasp["left"][0][1] + 0.03
    assert app["right"].pos[1] < expert.grasp["right"][0][1] - 0.03
    # The jaws close with the EEs at the grasp (down from the pre-grasp above the walls).
    k_close = math.ceil(dict(expert.log)["close"] / DT)
    k_pre = math.ceil(dict(expert.log)["pregrasp"] / DT) + 1
    for s in ("left", "right"):
        assert decode(actions[k_close]).arms[s].pos == pytest.approx(expert.grasp[s][0])
        assert decode(actions[k_pre]).arms[s].pos[2] > expert.grasp[s][0][2] + 0.03
    # Carrying: the arms raised above the grasp the whole way.
    t_raise = dict(expert.log)["raise"]
    k = math.ceil(t_raise / DT) + 1
    z_grasp = expert.grasp["left"][0][2]
    assert all(decode(a).arms["left"].pos[2] > z_grasp + 0.03 for a in actions[k:])
    # ... and by the lift, which holds its raised height from then on.
    assert all(decode(a).lift_height_m == pytest.approx(1.08) for a in actions[k:])
    assert all(decode(a).lift_height_m == pytest.approx(1.0) for a in actions[:k - 1])


def test_a_phase_that_cannot_end_fails_the_episode_naming_it() -> None:
    expert, _ = _expert()
    _run(expert, follow=0.0)  # nothing moves
    assert not expert.done
    assert expert.failed.startswith("approach: not done within 20 s"), expert.failed


def test_the_base_holds_its_start_until_the_box_is_raised() -> None:
    expert, _ = _expert()
    actions = _run(expert, follow=0.2)
    t_backup = dict(expert.log)["backup"]
    for i, a in enumerate(actions):
        if i * DT < t_backup - 1e-9:
            b = decode(a).base
            assert (b.x, b.y, b.theta) == (0.0, 0.0, 0.0)
