"""An arm target whose end pose is clear but whose planned path (Ruckig, sampled every 0.02 rad)
runs through the robot is refused, and the arm holds; a checked target is checked again when the
lift has moved (#12 item 7). Lock-step: the emulated PiPERs in MuJoCo, the robot's wiring."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from hil_sim.arms_demo import ArmsSim
from yor_host.arm.trajectory import PATH_RESOLUTION_RAD
from yor_host.commands import ArmCommand, Source

# Found by search on the model: both ends clear; J1 sweeping between them crosses the left
# arm's own park rest (link 6 against it).
Q_A = (-2.5, 1.0, -0.5, 0.0, 0.0, 0.0)
Q_B = (-1.0, 1.0, -0.5, 0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def sim() -> Iterator[ArmsSim]:
    s = ArmsSim()
    s.bring_up()
    yield s
    s.close()


def _go(sim: ArmsSim, q: tuple[float, ...], seconds: float) -> list[Any]:
    outs = []
    for _ in range(round(seconds / sim.period)):
        sim.t += sim.period
        sim.arms.step(sim.t)
        for d in sim.drivers.values():
            d.service(sim.t)
        sim.sup.submit(Source.TELEOP, "arm_left", ArmCommand.joint(q), sim.t)
        outs.append(sim.sup.step(sim.t)["arm_left"])
    return outs


def test_the_model_says_the_ends_are_clear_and_the_sweep_is_not(sim: ArmsSim) -> None:
    right = np.asarray(sim.drivers["right"].state.q)
    m = sim.model
    assert m.check_self_collision(np.array(Q_A), right) == []
    assert m.check_self_collision(np.array(Q_B), right) == []
    mids = [m.check_self_collision(np.array(Q_A) + (np.array(Q_B) - Q_A) * s, right)
            for s in np.linspace(0.0, 1.0, 31)]
    assert any("left_park_rest" in p for pairs in mids for p in pairs)


def test_a_path_through_the_robot_is_refused_and_the_arm_holds(sim: ArmsSim) -> None:
    _go(sim, Q_A, 6.0)
    q_a = np.asarray(sim.drivers["left"].state.q)
    assert np.max(np.abs(q_a - Q_A)) < 0.02, q_a  # at A
    outs = _go(sim, Q_B, 1.0)
    reasons = [c.limit for o in outs for c in getattr(o, "changes", ())]
    assert any("path to this target would collide" in r and "left_park_rest" in r
               for r in reasons), reasons[:3]
    q_now = np.asarray(sim.drivers["left"].state.q)
    assert np.max(np.abs(q_now - q_a)) < 0.01  # it held at A
    assert sim.sup.state("arm_left").value == "enabled"  # a refusal, not a fault
    # The same target streamed again is not planned again every tick (one refusal kept).
    sub = sim.subs["left"]
    assert sub._path_refused is not None and sub._path_refused[0] == ArmCommand.joint(Q_B)


def test_path_samples_are_no_further_apart_than_the_resolution() -> None:
    from yor_host.arm.trajectory import JointTrajectory

    traj = JointTrajectory()
    traj.reset(np.zeros(6))
    seen: list[np.ndarray] = []
    traj.set_target(np.array([1.0, 0.5, -0.5, 0.2, 0.0, 0.3]),
                    check_path=lambda q: seen.append(q.copy()) or "")  # type: ignore[func-returns-value]
    steps = np.abs(np.diff(np.vstack([np.zeros(6), *seen]), axis=0))
    assert steps.max() <= PATH_RESOLUTION_RAD + 1e-9
    np.testing.assert_allclose(seen[-1], [1.0, 0.5, -0.5, 0.2, 0.0, 0.3], atol=1e-9)
    with pytest.raises(Exception, match="would collide"):
        traj.set_target(np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0]),
                        check_path=lambda q: "would collide: x|y" if q[0] > 0.25 else "")
    assert traj.target[0] == pytest.approx(1.0)  # the refused plan left the old one


def test_a_checked_target_is_checked_again_when_the_lift_moved(sim: ArmsSim) -> None:
    sub = sim.subs["left"]
    calls: list[float] = []
    check = sub.collision_check
    assert check is not None

    def counted(q: np.ndarray) -> list[str]:
        calls.append(float(sub.lift_travel_m()))
        return check(q)

    travel = [0.0]
    sub.collision_check = counted
    saved = sub.lift_travel_m
    sub.lift_travel_m = lambda: travel[0]
    try:
        cmd = ArmCommand.joint((0.1, 0.9, -0.6, 0.0, 0.0, 0.0))
        sub.check(cmd)
        n = len(calls)
        sub.check(cmd)  # a stream: checked once
        assert len(calls) == n
        travel[0] = 0.2  # the lift moved 200 mm: checked again at the new height
        sub.check(cmd)
        assert len(calls) > n and calls[-1] == pytest.approx(0.2)
    finally:
        sub.collision_check = check
        sub.lift_travel_m = saved
