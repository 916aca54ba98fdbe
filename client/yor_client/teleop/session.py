"""A teleoperation session: one lease, intents turned into requests, a dead-man by construction.

:class:`TeleopSession` holds a lease (``acquire(..., renew=False)``: nothing renews it but the
teleop loop's own commands, so a teleop process that hangs or dies loses its lease within the
lease timeout and the robot stops its subsystems) and applies one
:class:`~yor_client.teleop.mapping.Intent` per step:

- the base: ``base_velocity`` every step (zero when the input is stale);
- the lift: ``lift_velocity`` while it moves, and one zero when it stops (a lift stopped by
  teleop is then left alone: a height set by a tool is not overridden by a resting input);
- each arm: ``arm_pose`` every step while its clutch is engaged, the home pose once, and one
  ``stop`` (the arm's stop: it holds where it is) when tracking ends;
- each gripper: ``gripper`` when the jaw's open/closed choice changes (and once at the start);
- and a ``renew`` in a step that sent nothing else.

A refused command does not end the session: it is counted and said once per distinct reason
(``refusals``), and the next step tries again. :func:`run` is the loop (a source of frames, the
mapper, the session) at a fixed rate until stopped; it releases the lease on the way out.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

from yor_client.errors import ClientError, RefusedError
from yor_client.teleop.mapping import SIDES, Intent, TeleopLimits

__all__ = ["DEFAULT_SUBSYSTEMS", "StepTimes", "TeleopSession", "ee_poses"]

DEFAULT_SUBSYSTEMS: Final[tuple[str, ...]] = (
    "base", "lift", "arm_left", "arm_right", "gripper_left", "gripper_right")
Say = Callable[[str], None]


def ee_poses(state: Any) -> dict[str, tuple[Any, Any] | None]:
    """Each arm's measured EE pose (lift-top frame) from a state message, or None."""
    out: dict[str, tuple[Any, Any] | None] = {}
    for side in SIDES:
        arm = None if state is None else state.arms.get(side)
        out[side] = None if arm is None else (np.asarray(arm.ee_pos), np.asarray(arm.ee_quat))
    return out


@dataclass
class StepTimes:
    """Per step: ``sent`` requests; the input's age when applied (s)."""

    sent: int = 0
    input_age_s: list[float] = field(default_factory=list)


class TeleopSession:
    """See the module docstring. ``client`` a connected RobotClient."""

    def __init__(self, client: Any, source: str = "teleop",
                 subsystems: Sequence[str] = DEFAULT_SUBSYSTEMS, *,
                 limits: TeleopLimits | None = None, lease_timeout_s: float = 0.3,
                 say: Say | None = None) -> None:
        self.client = client
        self.source = source
        self.subsystems = tuple(subsystems)
        self.limits = limits or TeleopLimits()
        self.lease_timeout_s = lease_timeout_s
        self.say: Say = say or (lambda _s: None)
        self.refusals: dict[str, int] = {}
        self.sent = 0
        self._tracking: set[str] = set()
        self._jaws: dict[str, bool] = {}
        self._lift_moving = False
        self._active = False

    def _has(self, subsystem: str) -> bool:
        return subsystem in self.subsystems

    def start(self) -> TeleopSession:
        self.client.acquire(self.source, list(self.subsystems), timeout_s=self.lease_timeout_s,
                            renew=False)
        self._active = True
        self.say(f"teleop: lease as {self.source!r} on {', '.join(self.subsystems)} "
                 f"(timeout {self.lease_timeout_s:g} s)")
        return self

    def close(self) -> None:
        """Stop everything of the lease and release it (the robot stops them too)."""
        if not self._active:
            return
        self._active = False
        try:
            self.client.stop(list(self.subsystems))
        except ClientError as e:
            self.say(f"teleop: stop on exit failed: {e}")
        try:
            self.client.release()
        except ClientError as e:
            self.say(f"teleop: release failed: {e}")

    def __enter__(self) -> TeleopSession:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def _send(self, what: str, fn: Callable[..., Any], *args: Any) -> bool:
        try:
            fn(*args)
        except RefusedError as e:
            key = f"{what}: {e.subsystem}.{e.field}: {e.limit or e}"
            n = self.refusals.get(key, 0)
            self.refusals[key] = n + 1
            if n == 0:
                self.say(f"teleop: {what} refused: {e}")
            return False
        self.sent += 1
        return True

    def apply(self, intent: Intent) -> int:
        """Send what ``intent`` asks; returns the number of requests sent."""
        c = self.client
        before = self.sent
        for event in intent.events:
            self.say(f"teleop: {event}")
        if self._has("base"):
            self._send("base", c.base_velocity, intent.vx_mps, intent.vy_mps, intent.omega_radps)
        if self._has("lift"):
            if intent.lift_mps != 0.0:
                self._lift_moving = True
                self._send("lift", c.lift_velocity, intent.lift_mps)
            elif self._lift_moving:
                self._lift_moving = False
                self._send("lift", c.lift_velocity, 0.0)
        for side in SIDES:
            name = f"arm_{side}"
            arm = intent.arms.get(side)
            if arm is None or not self._has(name):
                continue
            if arm.mode == "track":
                self._tracking.add(side)
                self._send(name, c.arm_pose, side, list(arm.pos), list(arm.quat),
                           self.limits.arm_slack_m, self.limits.arm_slack_rad)
            elif arm.mode == "home":
                self._tracking.discard(side)
                self._send(name, c.arm_pose, side, list(arm.pos), list(arm.quat))
            elif side in self._tracking:  # hold (or idle) after tracking: the arm's stop
                self._tracking.discard(side)
                self._send(name, c.stop, [name])
        lim = self.limits
        for side, closed in intent.grippers_closed.items():
            name = f"gripper_{side}"
            if not self._has(name) or self._jaws.get(side) == closed:
                continue
            rad = lim.gripper_closed_rad if closed else lim.gripper_open_rad
            if self._send(name, c.gripper, side, rad, lim.grip_current_ma):
                self._jaws[side] = closed
        if self.sent == before:
            self._send("lease", c.renew)
        return self.sent - before


def run(session: TeleopSession, latest: Callable[[], tuple[Any, float] | None],
        mapper: Any, *, rate_hz: float = 60.0, should_stop: Callable[[], bool] = lambda: False,
        max_steps: int | None = None, times: StepTimes | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        wait_newer: Callable[[float, float], bool] | None = None) -> int:
    """The teleop loop: every 1/``rate_hz`` s, the newest input (``latest()``: (frame, stamp on
    arrival) or None), the robot's newest state, the mapper's step, the session's requests.
    ``wait_newer(stamp, timeout)`` (a source that says when a frame arrives, e.g.
    ``QuestSubscriber.wait_newer``): the loop steps as soon as a newer frame arrives, and at the
    latest one period after its last step (the dead-man's staleness is checked either way).
    Returns the steps run. Stops (and releases the lease) on ``should_stop()`` or Ctrl-C."""
    period = 1.0 / rate_hz
    steps = 0
    next_t = clock()
    seen = -1.0
    try:
        while not should_stop() and (max_steps is None or steps < max_steps):
            got = latest()
            now = clock()
            frame, stamp = (None, -1.0) if got is None else got
            seen = max(seen, stamp)
            intent = mapper.step(frame, stamp, now, ee_poses(session.client.latest))
            n = session.apply(intent)
            if times is not None:
                times.sent += n
                if got is not None:
                    times.input_age_s.append(clock() - stamp)
            steps += 1
            next_t += period
            delay = next_t - clock()
            if delay <= 0:
                next_t = clock()  # behind: no burst to catch up
            elif wait_newer is not None:
                if wait_newer(seen, delay):
                    next_t = clock()  # stepped on arrival: the next period counts from here
            else:
                sleep(delay)
    except KeyboardInterrupt:
        session.say("teleop: interrupted")
    finally:
        session.close()
    return steps
