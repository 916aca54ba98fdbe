"""A task target that moves (streamed with its twist, as a world hold sends it) is followed on
the emulated PiPER with the joint velocity as a feed-forward, closer than the same stream sent
as targets at rest; a bad twist is refused naming the field and the limit, and nothing moves.
Lock-step: the emulated PiPERs in MuJoCo, the robot's wiring and supervisor."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from hil_sim.arms_demo import ArmsSim
from yor_host.commands import ArmCommand, Source
from yor_host.core.errors import CommandError
from yor_host.safety.arm import (
    ARM_SLACK_MAX_M,
    ARM_SLACK_MAX_RAD,
    TWIST_ANGULAR_MAX_RADPS,
    TWIST_LINEAR_MAX_MPS,
)

Q_HOME = (0.0, 1.2, -1.0, 0.0, 0.3, 0.0)  # in free space, clear of the table (the lift is low)
SPEED_MPS = 0.08  # the hold demo's sideways base speed
STREAM_HZ = 120.0  # the world hold's rate


@pytest.fixture(scope="module")
def sim() -> Iterator[ArmsSim]:
    s = ArmsSim()
    s.bring_up()
    yield s
    s.close()


def _home_pose(sim: ArmsSim) -> tuple[np.ndarray, list[float]]:
    pos, quat = sim.model.ee_pose("left", np.array(Q_HOME), sim.world.lift_travel_m)
    return np.asarray(pos), [float(v) for v in quat]


def _home(sim: ArmsSim) -> None:
    cmd = {"left": ArmCommand.joint(Q_HOME)}
    for _ in range(round(4.0 / sim.period)):
        sim.tick(cmd)


def _stream(sim: ArmsSim, with_twist: bool, seconds: float = 1.5) -> float:
    """The EE target sliding along +y at SPEED_MPS from HOME (new target at STREAM_HZ); the true
    EE's largest distance from where the target is, over the last half (m)."""
    _home(sim)
    home, quat = _home_pose(sim)
    twist = (0.0, SPEED_MPS, 0.0, 0.0, 0.0, 0.0) if with_twist else ()
    t0, worst, next_t = sim.t, 0.0, sim.t
    cmd = None
    while sim.t - t0 < seconds:
        if sim.t >= next_t - 1e-9:
            pos = home + np.array([0.0, SPEED_MPS * (sim.t - t0), 0.0])
            cmd = ArmCommand.task(pos.tolist(), quat, twist)
            next_t += 1.0 / STREAM_HZ
        sim.tick({"left": cmd} if cmd is not None else None)
        if sim.t - t0 > seconds / 2:
            want = home + np.array([0.0, SPEED_MPS * (sim.t - t0), 0.0])
            worst = max(worst, float(np.linalg.norm(sim.ee_true("left")[0] - want)))
    return worst


def test_a_target_streamed_with_its_twist_is_followed_not_trailed(sim: ArmsSim) -> None:
    trailing = _stream(sim, with_twist=False)
    following = _stream(sim, with_twist=True)
    assert following < 0.003, following  # within 3 mm at 8 cm/s
    assert trailing > 2 * following, (trailing, following)


@pytest.mark.parametrize(("twist", "field", "limit"), [
    ((math.nan, 0.0, 0.0, 0.0, 0.0, 0.0), "twist[0]", "finite"),
    ((0.0, 0.0, math.inf, 0.0, 0.0, 0.0), "twist[2]", "finite"),
    ((0.0, 0.0, 0.0), "twist", "(6,)"),
    ((1.2, 1.2, 0.0, 0.0, 0.0, 0.0), "twist (linear)", f"{TWIST_LINEAR_MAX_MPS} m/s"),
    ((0.0, 0.0, 0.0, 0.0, 0.0, -4.0), "twist (angular)", f"{TWIST_ANGULAR_MAX_RADPS} rad/s"),
])
def test_a_bad_twist_is_refused_naming_the_field_and_the_limit_and_nothing_moves(
        sim: ArmsSim, twist: tuple[float, ...], field: str, limit: str) -> None:
    for _ in range(100):  # at rest where the last test left it
        sim.tick()
    q_before = sim.world.q("left").copy()
    home, quat = _home_pose(sim)
    target = (home + np.array([0.0, 0.05, 0.0])).tolist()
    with pytest.raises(CommandError) as e:
        sim.sup.submit(Source.TELEOP, "arm_left", ArmCommand.task(target, quat, twist), sim.t)
    assert field in str(e.value) and limit in str(e.value), str(e.value)
    for _ in range(40):
        sim.tick()
    assert np.max(np.abs(sim.world.q("left") - q_before)) < 2e-3


def test_a_twist_at_its_limits_is_accepted_and_just_above_refused(sim: ArmsSim) -> None:
    home, quat = _home_pose(sim)
    target = home.tolist()
    for twist in ((0.0, TWIST_LINEAR_MAX_MPS, 0.0, 0.0, 0.0, 0.0),
                  (0.0, 0.0, 0.0, 0.0, 0.0, -TWIST_ANGULAR_MAX_RADPS)):
        sim.subs["left"].check(ArmCommand.task(target, quat, twist))
    for twist, field in (((TWIST_LINEAR_MAX_MPS * 1.0001, 0.0, 0.0, 0.0, 0.0, 0.0), "linear"),
                         ((0.0, 0.0, 0.0, 0.0, TWIST_ANGULAR_MAX_RADPS * 1.0001, 0.0), "angular")):
        with pytest.raises(CommandError, match=field):
            sim.subs["left"].check(ArmCommand.task(target, quat, twist))


@pytest.mark.parametrize(("slack", "field", "limit"), [
    ((math.nan, 0.0), "slack_m", "finite"),
    ((0.0, math.inf), "slack_rad", "finite"),
    ((-0.001, 0.0), "slack_m", f"[0, {ARM_SLACK_MAX_M}] m"),
    ((ARM_SLACK_MAX_M * 1.0001, 0.0), "slack_m", f"[0, {ARM_SLACK_MAX_M}] m"),
    ((0.0, ARM_SLACK_MAX_RAD * 1.0001), "slack_rad", f"[0, {ARM_SLACK_MAX_RAD}] rad"),
])
def test_a_bad_slack_is_refused_naming_the_field_and_the_limit(
        sim: ArmsSim, slack: tuple[float, float], field: str, limit: str) -> None:
    home, quat = _home_pose(sim)
    sim.subs["left"].check(ArmCommand.task(home.tolist(), quat, slack_m=ARM_SLACK_MAX_M,
                                           slack_rad=ARM_SLACK_MAX_RAD))
    with pytest.raises(CommandError) as e:
        sim.subs["left"].check(ArmCommand.task(home.tolist(), quat, slack_m=slack[0],
                                               slack_rad=slack[1]))
    assert field in str(e.value) and limit in str(e.value), str(e.value)


def test_a_target_just_out_of_reach_moves_the_arm_only_with_slack(sim: ArmsSim) -> None:
    """Through the supervisor on the emulated PiPER: refused exact (nothing moves); with a slack
    above its residual, accepted, and the true EE comes to rest that near the target."""
    _home(sim)
    home, quat = _home_pose(sim)
    sub = sim.subs["left"]
    target = None
    for d in np.arange(0.0, 0.6, 0.01):  # pushed out along the arm's reach
        pos = (home + d * np.array([1.0, 0.0, 0.0])).tolist()
        try:
            sub.check(ArmCommand.task(pos, quat))
        except CommandError as e:
            if "not reachable" in str(e):
                target = pos
                break
    assert target is not None, "no unreachable pose found ahead of home"
    q_before = sim.world.q("left").copy()
    with pytest.raises(CommandError, match="not reachable"):
        sim.sup.submit(Source.TELEOP, "arm_left", ArmCommand.task(target, quat), sim.t)
    cmd = ArmCommand.task(target, quat, slack_m=ARM_SLACK_MAX_M, slack_rad=ARM_SLACK_MAX_RAD)
    sim.sup.submit(Source.TELEOP, "arm_left", cmd, sim.t)
    for _ in range(round(4.0 / sim.period)):
        sim.tick({"left": cmd})
    assert np.max(np.abs(sim.world.q("left") - q_before)) > 0.05  # it went
    err = float(np.linalg.norm(sim.ee_true("left")[0] - np.asarray(target)))
    assert 0.001 < err < ARM_SLACK_MAX_M + 0.003, err
