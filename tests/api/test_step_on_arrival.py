"""A command accepted from the network for a subsystem in ``step_on_arrival`` reaches the device in
the request's own handling, not at the subsystem loop's next tick (the command-to-frame latency);
through the supervisor all the same: a refused command or a disabled subsystem sends no motion."""

from __future__ import annotations

import pytest
from api_rig import LiftRobot

from yor_host.commands import LiftCommand
from yor_host.core.errors import YorError


def _ready(step_on_arrival: tuple[str, ...]) -> LiftRobot:
    r = LiftRobot()
    r.link.step_on_arrival = frozenset(step_on_arrival)
    r.bring_up(home=True)  # lock-step ticks; no loop thread afterwards
    r.supervisor.enable("lift", r.sim.now())
    r.tick()
    return r


@pytest.mark.parametrize("on_arrival", [True, False])
def test_a_new_command_leaves_on_arrival_only_when_asked(on_arrival: bool) -> None:
    r = _ready(("lift",) if on_arrival else ())
    before = r.motion_frames.get("move", 0)
    r.link.submit("cli", "lift", LiftCommand.move_to(0.9))
    # No tick since the submit: the MOVE frame is on the wire only if it was stepped on arrival.
    assert r.motion_frames.get("move", 0) == before + (1 if on_arrival else 0)
    r.tick()  # the loop's tick then carries it in either case, once
    assert r.motion_frames.get("move", 0) == before + 1


def test_the_same_command_again_is_not_stepped_again() -> None:
    r = _ready(("lift",))
    cmd = LiftCommand.velocity(0.01)
    r.link.submit("cli", "lift", cmd)
    sent = r.motion_frames.get("velocity", 0)
    assert sent >= 1
    for _ in range(5):  # a stream of the same command: the loop's ticks carry it
        r.link.submit("cli", "lift", cmd)
    assert r.motion_frames.get("velocity", 0) == sent


def test_a_refused_or_stopped_command_sends_no_motion_on_arrival() -> None:
    r = _ready(("lift",))
    before = r.motion_frame_count
    with pytest.raises(YorError, match="height"):
        r.link.submit("cli", "lift", LiftCommand.move_to(5.0))
    r.supervisor.disable("lift", r.sim.now())
    r.link.submit("cli", "lift", LiftCommand.move_to(0.9))  # accepted, but the lift is disabled
    assert r.motion_frame_count == before
