"""The arm subsystem (host/yor_host/safety/arm.py) at its edges, through the supervisor against the
emulated PiPERs (lock-step: hil_sim.arms_demo.ArmsSim, the robot's own wiring on virtual CAN
buses). Found by mutation testing (scripts/mutation.py): refusals name the field, the value and
the limit; only the park may lean an arm on its rest; a park is refused while the other arm lies
over the rest, naming each contact; a target is checked again when the lift moved between its
submission and its step; a refused path does not block the next target; an arm disabled on its
rest sends nothing until its motors have been seen off and brought up again, and then parks
again when asked; a park streamed as equal commands (not the one object) seats."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence

import numpy as np
import pytest

from hil_sim.arms_demo import ArmsSim
from yor_host.commands import ARM_PARK, ArmCommand, Source
from yor_host.core.errors import CommandError
from yor_host.safety import park as pk

HOME = (0.0, 1.57, -1.3485, 0.0, 0.0, 0.0)  # where the emulated arms start
# Found by search on the model: the right arm's wrist and jaw over the left arm's park rest,
# touching nothing else (the rest's pads within the model's 1 cm margin).
RIGHT_OVER_LEFT_REST = (1.23, 1.616, -0.483, -1.389, -0.603, -0.722)
# From test_arm_path_check: both ends clear; J1 sweeping from A to B crosses the left park rest.
Q_A = (-2.5, 1.0, -0.5, 0.0, 0.0, 0.0)
Q_B = (-1.0, 1.0, -0.5, 0.0, 0.0, 0.0)


def _quiet() -> None:
    logging.getLogger("yor_host.safety").setLevel(logging.ERROR)


@pytest.fixture(scope="module")
def still() -> Iterator[ArmsSim]:
    """Both arms up and holding; the tests using it only submit (refusals move nothing)."""
    _quiet()
    s = ArmsSim()
    s.bring_up()
    yield s
    s.close()
    logging.getLogger("yor_host.safety").setLevel(logging.NOTSET)


@pytest.fixture
def sim() -> Iterator[ArmsSim]:
    _quiet()
    s = ArmsSim()
    s.bring_up()
    yield s
    s.close()
    logging.getLogger("yor_host.safety").setLevel(logging.NOTSET)


def _refusal(sim: ArmsSim, side: str, command: ArmCommand) -> CommandError:
    with pytest.raises(CommandError) as e:
        sim.sup.submit(Source.TELEOP, f"arm_{side}", command, sim.t)
    assert e.value.subsystem == f"arm_{side}"
    return e.value


def _stream(sim: ArmsSim, side: str, command: ArmCommand, seconds: float,
            source: Source = Source.TELEOP,
            until: Callable[[], bool] = lambda: False) -> list[str]:
    """Stream ``command`` for ``seconds`` or until ``until()``; the reasons of the changes the
    arm's outputs carried."""
    reasons: list[str] = []
    for _ in range(round(seconds / sim.period)):
        sim.t += sim.period
        sim.arms.step(sim.t)
        for d in sim.drivers.values():
            d.service(sim.t)
        sim.sup.submit(source, f"arm_{side}", command, sim.t)
        out = sim.sup.step(sim.t)[f"arm_{side}"]
        reasons += [c.limit for c in out.changes]
        if until():
            break
    return reasons


def _at(sim: ArmsSim, side: str, q: Sequence[float], tol: float = 0.01) -> Callable[[], bool]:
    return lambda: bool(np.max(np.abs(_q(sim, side) - np.asarray(q))) < tol)


def _q(sim: ArmsSim, side: str) -> np.ndarray:
    return np.asarray(sim.drivers[side].state.q)


# -- refusals at submission: the field, the value, the limit -------------------------------------


@pytest.mark.parametrize("j", range(6))
def test_a_joint_target_outside_a_limit_is_refused_naming_that_joint(still: ArmsSim,
                                                                      j: int) -> None:
    lim = still.subs["left"].controller.limits
    lo, hi = lim.q_min[j], lim.q_max[j]
    q = list(HOME)
    q[j] = lo - 0.01 if j % 2 else hi + 0.01  # below the lower limit or above the upper one
    e = _refusal(still, "left", ArmCommand.joint(q))
    assert e.field == f"q[{j}] (joint {j + 1})" and e.value == q[j]
    assert e.limit == f"outside the joint limits [{lo:.4f}, {hi:.4f}] rad"


def test_a_joint_target_of_the_wrong_length_is_refused_showing_what_came(still: ArmsSim) -> None:
    q = HOME[:5]
    e = _refusal(still, "right", ArmCommand.joint(q))
    assert (e.field, e.value, e.limit) == ("q", q, "must have 6 joints")
    assert repr(q) in str(e)


def test_an_unknown_kind_is_refused_listing_the_kinds(still: ArmsSim) -> None:
    e = _refusal(still, "left", ArmCommand("wave"))  # type: ignore[arg-type]
    assert (e.field, e.value) == ("kind", "wave")
    assert e.limit == "one of joint, task, hold, park, disable"


def test_a_disable_of_an_arm_not_parked_says_how_to_park_it(still: ArmsSim) -> None:
    e = _refusal(still, "left", ArmCommand.disable_parked())
    assert (e.field, e.value) == ("disable", "0x471")
    assert e.limit == ("left arm is not parked, not seated on its park rest: stream "
                       "ArmCommand.park() until it is, then disable")


@pytest.mark.parametrize("side", ["left", "right"])
def test_only_the_park_may_lean_an_arm_on_its_rest(still: ArmsSim, side: str) -> None:
    """The park pose as a joint target touches the arm's own rest: refused, naming the target
    (rounded to 0.1 mrad) and the contacts; the park itself, which is meant to, is accepted."""
    q = tuple(float(x) for x in pk.park_pose(side))
    e = _refusal(still, side, ArmCommand.joint(q))
    assert e.field == "target" and e.value == tuple(round(x, 4) for x in q)
    assert e.limit.startswith("would collide: ") and e.limit.endswith(" (model geometry)")
    assert f"{side}_park_rest" in e.limit
    still.sup.submit(Source.TELEOP, f"arm_{side}", ArmCommand.park(), still.t)


def test_a_park_is_refused_while_the_other_arm_lies_over_the_rest_naming_each_contact() -> None:
    """The right arm, motors off, put down with its wrist over the left arm's rest: the left
    arm's park is refused at submission, every contact of its approach listed, comma-separated,
    as the model finds them at the measured poses."""
    _quiet()
    s = ArmsSim()
    try:
        for _ in range(10):  # both arms measured, motors still off
            s.tick()
        s.world.set_arm_pose("right", RIGHT_OVER_LEFT_REST)
        s.tick()
        s.tick()
        expected = pk.allowed_rest_contacts("right", s.model.check_self_collision(
            pk.approach_pose("left"), _q(s, "right"), s.world.lift_travel_m))
        assert len(expected) >= 2 and all("left_park_rest" in p for p in expected), expected
        e = _refusal(s, "left", ArmCommand.park())
        assert (e.field, e.value) == ("park approach", "park")
        listed = e.limit.removeprefix("would collide: ").removesuffix(" (model geometry)")
        assert listed.split(", ") == expected[:4], e.limit
    finally:
        s.close()
        logging.getLogger("yor_host.safety").setLevel(logging.NOTSET)


# -- in the step -------------------------------------------------------------------------------


def test_a_target_is_checked_again_when_the_lift_moved_after_its_submission(sim: ArmsSim) -> None:
    """The lift moves between a target's submission (checked at the old height) and the step
    that plans it: the step checks it at the new height and plans it; the arm gets there."""
    target = (0.3, 1.3, -1.1, 0.1, 0.2, 0.1)
    cmd = ArmCommand.joint(target)
    travel = sim.world.lift_travel_m
    reasons: list[str] = []
    arrived = _at(sim, "left", target)
    for k in range(round(3.0 / sim.period)):
        sim.t += sim.period
        sim.arms.step(sim.t)
        for d in sim.drivers.values():
            d.service(sim.t)
        sim.sup.submit(Source.TELEOP, "arm_left", cmd, sim.t)
        if k == 0:
            sim.world.set_lift_travel(travel + 0.05, teleport=True)
        out = sim.sup.step(sim.t)["arm_left"]
        reasons += [c.limit for c in out.changes]
        if arrived():
            break
    assert not [r for r in reasons if "target" in r or "collide" in r], reasons[:3]
    assert np.max(np.abs(_q(sim, "left") - target)) < 0.02, _q(sim, "left")
    assert sim.sup.state("arm_left").value == "enabled"


def test_a_refused_path_does_not_block_the_next_target(sim: ArmsSim) -> None:
    _stream(sim, "left", ArmCommand.joint(Q_A), 3.0, until=_at(sim, "left", Q_A))
    q_a = _q(sim, "left")
    assert np.max(np.abs(q_a - Q_A)) < 0.02, q_a
    reasons = _stream(sim, "left", ArmCommand.joint(Q_B), 0.2)
    assert any("would collide" in r and "left_park_rest" in r for r in reasons), reasons[:3]
    q_c = (-2.5, 1.3, -0.8, 0.2, 0.0, 0.0)  # elsewhere, off the rest's way
    right = _q(sim, "right")
    assert all(sim.model.check_self_collision(q_a + (np.array(q_c) - q_a) * s, right,
                                              sim.world.lift_travel_m) == []
               for s in np.linspace(0.0, 1.0, 21))
    reasons = _stream(sim, "left", ArmCommand.joint(q_c), 3.0, until=_at(sim, "left", q_c))
    assert not [r for r in reasons if "collide" in r], reasons[:3]
    assert np.max(np.abs(_q(sim, "left") - q_c)) < 0.02, _q(sim, "left")


# -- the park and the disable --------------------------------------------------------------------


def _park_and_settle(sim: ArmsSim, side: str) -> None:
    sub = sim.subs[side]
    _stream(sim, side, ArmCommand.park(), 4.0, Source.POLICY,
            until=lambda: sub.disable_blocker(sim.t) == "")
    assert sub.park_phase == "seated" and sub.disable_blocker(sim.t) == "", (
        sub.park_phase, sub.disable_blocker(sim.t))


def test_a_target_ends_a_park_and_the_arm_reports_no_park_phase(sim: ArmsSim) -> None:
    """``park_phase`` (published as the state stream's ``arm_*.park_phase``) is "" once a
    target has taken over from a park, and the arm goes to the target."""
    sub = sim.subs["left"]
    _stream(sim, "left", ArmCommand.park(), 0.2)
    assert sub.park_phase == "approach"
    target = (0.2, 1.4, -1.2, 0.0, 0.1, 0.0)
    _stream(sim, "left", ArmCommand.joint(target), 3.0, until=_at(sim, "left", target))
    assert sub.park_phase == ""
    assert np.max(np.abs(_q(sim, "left") - target)) < 0.01


def test_an_arm_disabled_on_its_rest_and_brought_up_parks_again_when_asked(sim: ArmsSim) -> None:
    """A disable submitted once (the supervisor keeps the arm enabled, the disable's slot still
    fresh); the motors seen off, then brought up (enable, MIT mode): the arm reports no park
    phase, and a park streamed then starts from the approach again."""
    _park_and_settle(sim, "left")
    sub, drv = sim.subs["left"], sim.drivers["left"]
    t0 = sim.t
    _stream(sim, "left", ArmCommand.disable_parked(), sim.period, Source.POLICY)  # once
    for _ in range(40):
        if not drv.state.any_enabled:
            break
        sim.tick()
    assert not drv.state.any_enabled  # the motors are off
    drv.enable(sim.t)
    drv.set_mode_mit(sim.t)
    for _ in range(40):
        sim.tick()
        if drv.state.all_enabled:
            break
    sim.tick()
    assert sim.t - t0 < 0.5  # the disable's slot (POLICY: 0.5 s) still fresh: the arm enabled
    assert sim.sup.state("arm_left").value == "enabled"
    assert not sub.powered_off and sub.park_phase == ""
    _stream(sim, "left", ArmCommand.park(), 0.3, Source.POLICY)
    assert sub.park_phase == "approach"
    assert np.max(np.abs(_q(sim, "left") - pk.park_pose("left"))) > 0.05  # lifting off the rest


def test_a_disabled_arm_gets_no_frame_until_seen_off_and_brought_up(sim: ArmsSim) -> None:
    """The enabled bits read just after the disable are the old ones: they do not count as a
    bring-up. Nothing is sent to the arm (no MIT frame) while it lies disabled, and a park is
    refused, until its motors have been seen off and enabled again."""
    _park_and_settle(sim, "left")
    sub, drv, em = sim.subs["left"], sim.drivers["left"], sim.arms["left"]
    _stream(sim, "left", ArmCommand.disable_parked(), sim.period, Source.POLICY)  # once
    assert sub.powered_off
    frames = em.stats.mit_frames + em.stats.ignored_commands
    for _ in range(round(0.3 / sim.period)):  # the disable's slot stays fresh meanwhile
        sim.tick()
        assert sub.powered_off
    assert not drv.state.any_enabled
    assert em.stats.mit_frames + em.stats.ignored_commands == frames
    e = _refusal(sim, "left", ARM_PARK)
    assert "already parked and disabled" in e.limit


def test_a_park_streamed_as_equal_commands_seats(sim: ArmsSim) -> None:
    """A client that builds its park command anew every tick (equal, not the same object, as
    a deserialised one) parks like one streaming ArmCommand.park()."""
    for _ in range(round(4.0 / sim.period)):
        sim.tick({"left": ArmCommand("park")})
        if sim.subs["left"].disable_blocker(sim.t) == "":
            break
    assert sim.subs["left"].park_phase == "seated"
    assert sim.subs["left"].disable_blocker(sim.t) == ""


# -- streamed joint targets (the whole-body reach's) ----------------------------------------------


@pytest.mark.parametrize("bad", [-0.02, 1.5, float("nan"), float("inf")])
def test_a_streamed_target_with_a_bad_period_is_refused_naming_stream_s(still: ArmsSim,
                                                                         bad: float) -> None:
    e = _refusal(still, "left", ArmCommand.joint(HOME, stream_s=bad))
    assert e.field == "stream_s"
    assert "stream_s" in str(e)


def test_a_streamed_target_crossing_the_rest_is_refused_and_the_next_one_moves(
        sim: ArmsSim) -> None:
    """The stream's path is checked like a plan's: the J1 sweep that crosses the park rest is
    refused as a streamed target too; a clear one is then reached, at rest."""
    _stream(sim, "left", ArmCommand.joint(Q_A), 3.0, until=_at(sim, "left", Q_A))
    reasons = _stream(sim, "left", ArmCommand.joint(Q_B, stream_s=0.02), 0.2)
    assert any("would collide" in r and "left_park_rest" in r for r in reasons), reasons[:3]
    q_c = (-2.5, 1.3, -0.8, 0.2, 0.0, 0.0)
    reasons = _stream(sim, "left", ArmCommand.joint(q_c, stream_s=0.02), 3.0,
                      until=_at(sim, "left", q_c))
    assert not [r for r in reasons if "collide" in r], reasons[:3]
    assert np.max(np.abs(_q(sim, "left") - q_c)) < 0.02, _q(sim, "left")


def test_a_streamed_target_is_streamed_and_a_plain_one_planned(sim: ArmsSim) -> None:
    """The first step toward a target 0.1 rad away on J1: streamed, the reference accelerates
    at the limit at once (10 rad/s^2); planned, Ruckig's jerk limit starts it at 100 rad/s^3
    x 5 ms = 0.5 rad/s^2."""
    first = {}
    for stream_s in (0.02, 0.0):
        _stream(sim, "left", ArmCommand.joint(HOME), 2.0, until=lambda: sim.subs["left"]
                .controller.trajectory_done)
        q = list(HOME)
        q[0] += 0.1 if stream_s else -0.1
        _stream(sim, "left", ArmCommand.joint(q, stream_s=stream_s), sim.period)
        first[stream_s] = float(np.max(np.abs(sim.subs["left"].controller.traj.state()[2])))
    a_max = max(sim.subs["left"].controller.limits.a_max)
    assert first[0.02] == pytest.approx(a_max), first
    assert first[0.0] < 0.1 * a_max, first
