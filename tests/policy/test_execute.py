"""The 19-D action executor against the live lift robot (the real lift firmware core and plant in
lock-step, the real supervisor and ApiServer on 127.0.0.1, a real RobotClient): each action's
lift part reaches the supervisor as a move to that height; a refused action is reported with
the field and the limit, and the next goes on; malformed actions raise before anything moves."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from yor_client.client import RobotClient

sys.path.insert(0, str(Path(__file__).resolve().parent))
from policy_rig import LiftRobot, keep_outputs, lift_log, requested_heights, until

from yor_host.kinematics.se2 import SE2
from yor_host.record import RecordError
from yor_host.record.action import LIFT
from yor_host.record.execute import Executor, check_chunk, present_parts


@pytest.fixture()
def robot() -> Iterator[LiftRobot]:
    r = LiftRobot().start(home=True)
    try:
        yield r
    finally:
        r.stop()


def _action(height_m: float) -> np.ndarray:
    a = np.zeros(19)
    a[17] = 1.0  # cos of the yaw: a base yaw of 0
    a[LIFT] = height_m
    return a


def test_actions_reach_the_supervisor_and_a_refusal_is_reported(robot: LiftRobot) -> None:
    kept = keep_outputs(robot)
    with RobotClient(**robot.client_kwargs()) as c:
        s = c.state()
        assert present_parts(s) == ["lift"]
        c.acquire("cli", present_parts(s))
        c.enable(["lift"])
        ex = Executor(c, SE2(), grip_current_ma=300.0)
        heights = [0.64, 0.65, 5.0, 0.66]  # the third above lift.operating_height_max_m
        results = []
        for h in heights:
            results.append(ex.execute(_action(h)))
            n = len(kept.all)
            until(lambda n=n: len(kept.all) > n + 1, 2.0, "two supervisor steps")
        assert [r.sent for r in results] == [["lift_height"], ["lift_height"], [],
                                             ["lift_height"]]
        refused = results[2].refusals
        assert len(refused) == 1 and ex.refused == 1 and ex.actions == 4
        r = refused[0]
        assert (r.component, r.subsystem, r.field, r.value) == (
            "lift.height_m", "lift", "height_m", "5.0")
        assert "operating range [0.620, 1.220] m" in r.limit
        # The supervisor was asked for exactly the accepted heights, in order (the refusal put
        # the source's stop in its slot in between).
        log = lift_log(kept)
        assert requested_heights(log) == [0.64, 0.65, 0.66]
        i65, i66 = (next(i for i, (k, h) in enumerate(log) if k == "move" and h == x)
                    for x in (0.65, 0.66))
        assert any(k == "stop" for k, _ in log[i65:i66])
        # hold: the lease's stop for the commanded parts
        ex.hold()
        until(lambda: lift_log(kept)[-1][0] == "stop", 2.0, "the lift's stop")


def test_malformed_actions_are_refused_before_anything_is_sent(robot: LiftRobot) -> None:
    kept = keep_outputs(robot)
    with RobotClient(**robot.client_kwargs()) as c:
        c.acquire("cli", ["lift"])
        c.enable(["lift"])
        ex = Executor(c, SE2(), grip_current_ma=300.0)
        bad = _action(0.64)
        bad[LIFT] = np.nan
        with pytest.raises(RecordError, match=r"lift\.height_m not finite"):
            ex.execute(bad)
        no_yaw = _action(0.64)
        no_yaw[17] = 0.0
        with pytest.raises(RecordError, match=r"base\.sin_yaw, base\.cos_yaw norm"):
            ex.execute(no_yaw)
        with pytest.raises(RecordError, match=r"shape \(18,\)"):
            ex.execute(np.zeros(18))
        chunk = np.stack([_action(0.64)] * 3)
        chunk[1, 3] = np.inf
        with pytest.raises(RecordError, match=r"actions\[1\]: action: arm_left.ee_rx_rad not"):
            check_chunk(chunk, 10)
        with pytest.raises(RecordError, match=r"11 actions, expected 1..10"):
            check_chunk(np.stack([_action(0.64)] * 11), 10)
        assert ex.actions == 0
        assert all(k != "move" for k, _ in lift_log(kept))
        with pytest.raises(RecordError, match="arm_left not in the lease"):
            Executor(c, SE2(), grip_current_ma=300.0, parts=["arm_left"])


def test_a_gripper_limit_read_back_as_float32_is_put_onto_the_limit() -> None:
    """A dataset stores float32: a closed gripper's -0.1 rad reads -0.1000000015, which the
    supervisor refuses as outside the jaw's travel -- replay and the policy path never closed
    the jaws. Only float32 rounding is put back; anything further out still goes to the
    supervisor, which refuses it naming the travel."""
    from yor_host.config import load_config
    from yor_host.record.execute import onto_limits

    arms = load_config().arms
    lo, hi = arms.gripper_closed_rad, arms.gripper_open_rad
    f32 = float(np.float32(lo))
    assert f32 < lo  # the float32 of the shipped closed limit lies beyond it
    assert onto_limits(f32, lo, hi) == lo
    assert onto_limits(hi + 1e-7, lo, hi) == hi
    assert onto_limits(lo - 1e-3, lo, hi) == lo - 1e-3  # a real overshoot: left to refuse
    assert onto_limits(hi + 1e-3, lo, hi) == hi + 1e-3
    assert onto_limits(0.2, lo, hi) == 0.2

    class Lease:  # Executor's only use of its client before execute(): the lease's parts
        subsystems = ("gripper_left", "gripper_right")

    a = np.zeros(19)
    a[17] = 1.0
    a[6] = a[13] = f32
    ex = Executor(Lease(), SE2(), grip_current_ma=300.0, gripper_travel_rad=(lo, hi))
    assert ex.commands(a).gripper_rad == {"left": lo, "right": lo}
    plain = Executor(Lease(), SE2(), grip_current_ma=300.0)
    assert plain.commands(a).gripper_rad["left"] == f32
