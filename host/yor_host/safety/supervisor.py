"""The safety supervisor: the one gate between every command source and every driver.

Generic over subsystems (lift now; base, arms and grippers plug in the same way). A step function
with explicit time: ``submit()`` records a command from a source, ``step(now)`` decides, for every
subsystem, what reaches its driver, and returns a report of what was sent and what was changed.

Per subsystem the state is one of DISABLED, ENABLED, FAULT, ESTOPPED; every transition is logged
with its reason. Outside ENABLED the subsystem gets its stop (docs/safety.md: lift stops, the base
decelerates, an arm holds its pose) and nothing else. Rules:

- Non-finite or out-of-range input is refused with an error naming the field and the limit, and
  that source's slot becomes the subsystem's stop (no motion; nothing else is lost).
- Arbitration: the highest-priority source with a fresh command wins (teleop over navigation over
  policy). A teleop command takes over: lower sources are ignored until ``takeover_hold_s`` after
  teleop's last command, or until released.
- Command watchdog: the winning command older than its source's timeout gives the stop (not
  latched: the next fresh command resumes, from rest).
- Feedback watchdog: a device whose feedback is older than its timeout is stopped and latched in
  FAULT; it never resumes by itself (reset, then enable). Feedback is accepted only when its device
  timestamp is newer than the last accepted one: duplicates and reordering never move state back.
- E-stop (software or any hardware input): every subsystem ESTOPPED, latched until the inputs are
  released and ``reset()`` is called.
- Low-voltage gate: enabling is refused while any reported supply voltage is below the minimum; a
  drop below it while enabled is a brown-out: reported, subsystem stopped and latched.
- After any stop, the first output starts from rest (``from_rest`` to the subsystem's limiter).
- Time is the supervisor's own: every call takes ``now`` from one monotonic clock (the runtime's
  :class:`~yor_host.core.clock.Clock`). A command is stamped with ``now`` when it is submitted and
  lives ``timeout`` from then, whatever stamp its client put on it (``stamp_s`` is kept only to
  measure latency). Feedback is fresh from its arrival: the supervisor's ``now`` when it is taken
  in, or the host driver's earlier receive time when the driver reports one, never a time later
  than ``now`` (a sample stamped in the future cannot hold the feedback watchdog off; the device's
  own stamp only orders samples and measures latency). A ``now`` earlier than the last one seen
  (a clock running backwards) is refused with :class:`SupervisorError` naming the rule, after
  every subsystem got its stop and every queued command was dropped; the e-stop is never refused.
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from yor_host.commands import Feedback, Source
from yor_host.core.changes import Change
from yor_host.core.errors import CommandError, RefusedError
from yor_host.safety.estop import EStopLatch

log = logging.getLogger(__name__)


class State(enum.Enum):
    DISABLED = "disabled"
    ENABLED = "enabled"
    FAULT = "fault"
    ESTOPPED = "estopped"


class SupervisorError(RefusedError):
    """A request to the supervisor (enable, reset) that could not be granted; says why."""


class Subsystem(Protocol):
    """What the supervisor needs from a subsystem (its policy + its driver)."""

    name: str
    devices: tuple[str, ...]
    feedback_timeout_s: float

    def check(self, command: Any) -> None:
        """Raise CommandError (naming field and limit) for non-finite or out-of-range input."""

    def limit(self, command: Any, now_s: float, dt_s: float, from_rest: bool,
              source: Source) -> tuple[Any, list[Change]]:
        """Apply the caps (some depend on the source: the navigator's profile differs from
        teleop's); returns the command actually to send and every change made."""

    def send(self, command: Any, now_s: float) -> None:
        """Hand a limited command to the driver."""

    def send_stop(self, now_s: float, hard: bool = False) -> Any:
        """The subsystem's stop (called every step while stopped); returns what it sent (the
        base's stop is a deceleration ramp, so not always the stop command itself). ``hard``:
        the subsystem is not enabled (disabled, fault, e-stop), as opposed to a command
        timeout while enabled; a subsystem may then also drop its devices' enable."""

    def stop_command(self) -> Any:
        """The command value that means "stop" for this subsystem (for slots and reports)."""

    def poll_feedback(self, now_s: float) -> Sequence[Feedback]:
        """New feedback samples since the last poll (may be empty)."""

    def clear_faults(self, now_s: float) -> None:
        """Ask the devices to clear their own latched faults (after a supervisor reset)."""

    def enable_blocker(self) -> str:
        """Why this subsystem must not be enabled now ("" when nothing forbids it), e.g. the
        base when its controllers failed verification at start-up."""


@dataclass
class _Slot:
    command: Any
    stamp_s: float


@dataclass
class Transition:
    t_s: float
    subsystem: str
    old: State
    new: State
    reason: str


@dataclass
class Output:
    """What one step did for one subsystem (what ``send_action`` would return)."""

    subsystem: str
    state: State
    source: Source | None
    requested: Any
    sent: Any
    changes: list[Change]
    stopped_because: str = ""


@dataclass
class SourceConfig:
    timeout_s: float


@dataclass
class SupervisorConfig:
    """Timeouts and gates; every value comes from robot.toml's [safety] table in the CLI."""

    source_timeouts_s: Mapping[Source, float] = field(default_factory=lambda: {
        Source.TELEOP: 0.25, Source.NAVIGATION: 0.25, Source.POLICY: 0.5})
    takeover_hold_s: float = 1.0
    min_supply_v: float = 0.0  # 0 disables nothing: devices without voltage simply don't report
    # Rate limits integrate over at most one control period: a late step must not earn a bigger
    # velocity jump than an on-time one.
    control_period_s: float = 0.02
    # Per subsystem (by name) when its loop runs at another period (the arms at 200 Hz).
    control_periods_s: Mapping[str, float] = field(default_factory=dict)
    # A reset is one press: requests closer together than this are one held press, which acts
    # only on its first request (the rising edge), so a stream of resets cannot clear every new
    # latch as it happens.
    reset_release_s: float = 0.1


CLOCK_RULE = "monotonic clock: now may not run backwards"


@dataclass
class _Sub:
    sub: Subsystem
    state: State = State.DISABLED
    latched: str = ""
    slots: dict[Source, _Slot] = field(default_factory=dict)
    last_stamp: dict[str, tuple[int, float]] = field(default_factory=dict)
    retired_boots: dict[str, set[int]] = field(default_factory=dict)
    last_arrival: dict[str, float] = field(default_factory=dict)
    supply_v: dict[str, float] = field(default_factory=dict)
    device_faults: dict[str, tuple[str, ...]] = field(default_factory=dict)
    moving: bool = False
    stopped_last: bool = True
    last_step_s: float | None = None
    teleop_until_s: float = -math.inf
    enabled_at_s: float = -math.inf
    reset_at_s: float = -math.inf
    command_latency_s: float = math.nan  # now - the client's stamp of the last command
    feedback_latency_s: dict[str, float] = field(default_factory=dict)  # now - driver stamp


class Supervisor:
    def __init__(self, subsystems: Sequence[Subsystem],
                 config: SupervisorConfig | None = None) -> None:
        self.config = config or SupervisorConfig()
        self._subs: dict[str, _Sub] = {s.name: _Sub(s) for s in subsystems}
        self.estop = EStopLatch()
        self.transitions: list[Transition] = []
        self.events: list[tuple[float, str, str]] = []  # (t, subsystem, message)
        self._now = -math.inf
        self._last_reset_request_s = -math.inf
        self.clock_refusals = 0

    @property
    def now_s(self) -> float:
        """The latest time the supervisor has seen (-inf before the first call)."""
        return self._now

    def _advance(self, now_s: float, what: str) -> None:
        """Take ``now_s`` as the supervisor's time, or refuse it (see the module docstring)."""
        if not now_s >= self._now:  # also refuses NaN
            last = self._now
            self.clock_refusals += 1
            for s in self._subs.values():
                s.slots.clear()  # the last command is not live any more
                self._stop(s, last if math.isfinite(last) else 0.0, None, None,
                           "clock ran backwards")
            self._event(last, "supervisor", f"refused {what} at {now_s!r} s: earlier than "
                                            f"{last:.6f} s ({CLOCK_RULE})")
            raise SupervisorError(f"{what} refused: now = {now_s!r} s is earlier than the last "
                                  f"time seen, {last:.6f} s ({CLOCK_RULE}); every subsystem "
                                  "stopped")
        self._now = now_s

    def command_latency_s(self, name: str) -> float:
        """``now - stamp_s`` of the last command submitted with a client stamp (nan: none)."""
        return self._subs[name].command_latency_s

    def feedback_age_s(self, name: str, now_s: float | None = None) -> dict[str, float]:
        """Per device: seconds since its last accepted feedback (inf: never)."""
        s = self._subs[name]
        t = self._now if now_s is None else now_s
        return {d: t - s.last_arrival.get(d, -math.inf) for d in s.sub.devices}

    def device_faults(self, name: str) -> dict[str, tuple[str, ...]]:
        """Per device: the faults and notices in its last accepted feedback."""
        return dict(self._subs[name].device_faults)

    # -- inspection ----------------------------------------------------------------------------
    def state(self, name: str) -> State:
        return self._subs[name].state

    def latched_reason(self, name: str) -> str:
        return self._subs[name].latched

    def subsystems(self) -> list[str]:
        return list(self._subs)

    def _event(self, t: float, name: str, text: str) -> None:
        log.info("%s: %s", name, text)
        self.events.append((t, name, text))
        del self.events[:-1000]

    def _set_state(self, s: _Sub, new: State, reason: str, now_s: float) -> None:
        if s.state is new:
            return
        tr = Transition(now_s, s.sub.name, s.state, new, reason)
        # A stop (fault, e-stop) is a warning; an enable, a disable or a reset is routine.
        level = logging.WARNING if new in (State.FAULT, State.ESTOPPED) else logging.INFO
        log.log(level, "%s: %s -> %s (%s)", tr.subsystem, tr.old.value, tr.new.value, reason)
        self.transitions.append(tr)
        del self.transitions[:-1000]
        s.state = new

    # -- requests ------------------------------------------------------------------------------
    def submit(self, source: Source, subsystem: str, command: Any, now_s: float,
               stamp_s: float | None = None) -> None:
        """Record a command, stamped ``now_s`` (the supervisor's clock). ``stamp_s``: the
        client's own stamp, kept only to measure latency. Invalid input raises CommandError and
        stops that subsystem; a ``now_s`` earlier than the last seen raises SupervisorError."""
        s = self._subs.get(subsystem)
        if s is None:
            raise CommandError(subsystem, "subsystem", subsystem,
                               f"unknown subsystem (known: {', '.join(self._subs)})")
        self._advance(now_s, f"a command for {subsystem}")
        if stamp_s is not None and math.isfinite(stamp_s):
            s.command_latency_s = now_s - stamp_s
        try:
            try:
                s.sub.check(command)
            except CommandError:
                raise
            except (TypeError, ValueError, AttributeError, OverflowError, KeyError,
                    IndexError) as exc:  # malformed beyond what the check names: refused too
                raise CommandError(subsystem, "command", command,
                                   f"malformed ({type(exc).__name__}: {exc})") from exc
        except CommandError:
            # The refusal replaces the source's slot with the stop: its previous command does
            # not run on until its timeout.
            s.slots[source] = _Slot(s.sub.stop_command(), now_s)
            self._event(now_s, subsystem, f"refused a command from {source.name.lower()}")
            raise
        s.slots[source] = _Slot(command, now_s)
        if source is Source.TELEOP:
            s.teleop_until_s = now_s + self.config.takeover_hold_s

    def release_takeover(self, subsystem: str) -> None:
        self._subs[subsystem].teleop_until_s = -math.inf

    def request_estop(self, why: str, now_s: float) -> None:
        """Never refused, whatever ``now_s`` (a clock running backwards is no reason not to
        stop): it is taken as the latest time seen when it is earlier."""
        now_s = now_s if now_s >= self._now else self._now
        self._now = now_s
        self.estop.request(why, now_s)
        self._apply_estop(now_s)

    def set_estop_input(self, name: str, pressed: bool, now_s: float) -> None:
        """The hardware e-stop as read by a device or a GPIO."""
        now_s = now_s if now_s >= self._now else self._now
        if self.estop.set_input(name, pressed, now_s):
            self._apply_estop(now_s)

    def _apply_estop(self, now_s: float) -> None:
        for s in self._subs.values():
            self._set_state(s, State.ESTOPPED, self.estop.reason, now_s)
            s.slots.clear()

    def enable(self, name: str | None, now_s: float) -> None:
        """Enable one subsystem (or all): refused with the reason while anything forbids it."""
        names = [name] if name is not None else list(self._subs)
        self._advance(now_s, "enable")
        for n in names:
            s = self._subs[n]
            if self.estop.latched:
                raise SupervisorError(f"{n}: cannot enable: e-stop latched ({self.estop.reason});"
                                      " release it and reset")
            if s.latched:
                raise SupervisorError(f"{n}: cannot enable: fault latched ({s.latched}); reset")
            if s.state in (State.FAULT, State.ESTOPPED):
                raise SupervisorError(f"{n}: cannot enable from {s.state.value}: reset first")
            blocker = s.sub.enable_blocker()
            if blocker:
                raise SupervisorError(f"{n}: cannot enable: {blocker}")
            for dev in s.sub.devices:
                age = now_s - s.last_arrival.get(dev, -math.inf)
                if age > s.sub.feedback_timeout_s:
                    raise SupervisorError(f"{n}: cannot enable: no fresh feedback from {dev}")
            low = {d: v for d, v in s.supply_v.items() if v < self.config.min_supply_v}
            if low:
                d, v = next(iter(low.items()))
                raise SupervisorError(f"{n}: cannot enable: {d} supply {v:.2f} V below "
                                      f"safety.min_supply_v = {self.config.min_supply_v:.2f} V")
        for n in names:
            s = self._subs[n]
            if s.state is State.ENABLED:
                continue  # already enabled: nothing to reset, the stream goes on
            s.slots.clear()  # nothing queued before enabling may move the robot
            s.stopped_last = True
            s.enabled_at_s = now_s
            self._set_state(s, State.ENABLED, "enabled by request", now_s)

    def disable(self, name: str | None, now_s: float) -> None:
        """Never refused (disabling is always safe); an earlier ``now_s`` counts as the last."""
        now_s = now_s if now_s >= self._now else self._now
        for n in [name] if name is not None else list(self._subs):
            s = self._subs[n]
            if s.state is State.ENABLED:
                self._set_state(s, State.DISABLED, "disabled by request", now_s)

    def reset(self, now_s: float, source: Source) -> None:
        """Clear the e-stop latch (inputs released) and latched faults; everything DISABLED.

        Only from an operator (``Source.TELEOP``), never from navigation or a policy; only on the
        rising edge of a request (a request within ``reset_release_s`` of the previous one is a
        held press: refused); never while its cause is present (an e-stop input pressed, a
        device's feedback stale). All or nothing: every precondition is checked before anything
        changes, so a refused reset leaves every latch exactly as it was.
        """
        self._advance(now_s, "reset")
        if source is not Source.TELEOP:
            raise SupervisorError(f"reset refused: only an operator (teleop) source may reset, "
                                  f"not {source.name.lower()}")
        since = now_s - self._last_reset_request_s
        self._last_reset_request_s = now_s
        if since < self.config.reset_release_s:
            raise SupervisorError(
                f"reset refused: {since:.3f} s after the previous reset request (< "
                f"{self.config.reset_release_s:g} s: a held press acts once); release and press "
                "again")
        pressed = sorted(n for n, p in self.estop.inputs.items() if p)
        if self.estop.latched and pressed:
            raise SupervisorError(f"e-stop input still pressed: {', '.join(pressed)}; "
                                  "release it first")
        for s in self._subs.values():
            for dev in s.sub.devices:
                age = now_s - s.last_arrival.get(dev, -math.inf)
                if age > s.sub.feedback_timeout_s:
                    raise SupervisorError(f"{s.sub.name}: cannot reset: {dev} feedback still "
                                          f"stale ({age:.2f} s)")
        ok, why = self.estop.reset()
        if not ok:  # unreachable after the check above; kept so a latch is never lost
            raise SupervisorError(why)
        for s in self._subs.values():
            if s.latched or s.state in (State.FAULT, State.ESTOPPED):
                s.sub.clear_faults(now_s)
            s.latched = ""
            s.slots.clear()
            s.reset_at_s = now_s
            self._set_state(s, State.DISABLED, "reset", now_s)

    def reset_subsystem(self, name: str, now_s: float) -> None:
        """Clear one subsystem's latched fault (the others untouched): it becomes DISABLED and
        needs an enable before anything moves. Refused while the e-stop is latched (only
        :meth:`reset` clears that) or while its feedback is stale. The runtime uses it when a
        device that dropped out is back with fresh feedback."""
        self._advance(now_s, f"reset of {name}")
        s = self._subs[name]
        if self.estop.latched or s.state is State.ESTOPPED:
            raise SupervisorError(f"{name}: cannot reset alone: e-stop latched "
                                  f"({self.estop.reason}); reset everything")
        for dev in s.sub.devices:
            age = now_s - s.last_arrival.get(dev, -math.inf)
            if age > s.sub.feedback_timeout_s:
                raise SupervisorError(f"{name}: cannot reset: {dev} feedback still stale "
                                      f"({age:.2f} s)")
        if s.latched or s.state is State.FAULT:
            s.sub.clear_faults(now_s)
        s.latched = ""
        s.slots.clear()
        s.reset_at_s = now_s
        self._set_state(s, State.DISABLED, "reset", now_s)

    # -- feedback ------------------------------------------------------------------------------
    def feedback(self, name: str, fb: Feedback, now_s: float) -> bool:
        """Accept one sample if it is newer than the last from its device. True when accepted.

        It is fresh from ``min(fb.arrival_s, now_s)``: never later than the supervisor's clock."""
        self._advance(now_s, f"feedback from {name}")
        s = self._subs[name]
        prev = s.last_stamp.get(fb.device)
        if prev is not None and prev[0] == fb.boot_id and fb.device_stamp <= prev[1]:
            return False  # duplicate or reordered: never moves state backwards
        retired = s.retired_boots.setdefault(fb.device, set())
        if fb.boot_id in retired:
            return False  # a late sample from before the device restarted
        if prev is not None and prev[0] != fb.boot_id:
            retired.add(prev[0])
            if len(retired) > 64:
                retired.pop()
            self._event(now_s, name, f"{fb.device} restarted")
            if s.state is State.ENABLED:
                # Its state (homing, targets) is gone: never carry on as if nothing happened.
                self._latch(s, f"{fb.device} restarted while enabled", now_s)
        s.last_stamp[fb.device] = (fb.boot_id, fb.device_stamp)
        arrival = min(fb.arrival_s, now_s)
        if math.isnan(fb.arrival_s):
            arrival = s.last_arrival.get(fb.device, -math.inf)  # no time: not fresher
        s.last_arrival[fb.device] = arrival
        s.feedback_latency_s[fb.device] = now_s - fb.arrival_s
        s.moving = fb.moving
        if fb.estop_input is not None:
            self.set_estop_input(fb.device, fb.estop_input, now_s)
        if fb.supply_v is not None:
            s.supply_v[fb.device] = fb.supply_v
            if fb.supply_v < self.config.min_supply_v and s.state is State.ENABLED:
                self._latch(s, f"brown-out: {fb.device} supply {fb.supply_v:.2f} V below "
                               f"{self.config.min_supply_v:.2f} V", now_s)
        latched_faults = fb.faults
        # Samples in flight when reset() asked the device to clear may still carry the old
        # faults: give the device one feedback timeout to clear them before latching again.
        in_grace = arrival - s.reset_at_s <= 2 * s.sub.feedback_timeout_s
        if latched_faults and not s.latched and s.state is not State.ESTOPPED and not in_grace:
            self._latch(s, f"{fb.device} reports {', '.join(latched_faults)}", now_s)
        s.device_faults[fb.device] = (*fb.faults, *fb.notices)
        return True

    def _latch(self, s: _Sub, reason: str, now_s: float) -> None:
        s.latched = reason
        s.slots.clear()
        self._event(now_s, s.sub.name, f"latched: {reason}")
        if s.state is not State.ESTOPPED:
            self._set_state(s, State.FAULT, reason, now_s)

    # -- the step ------------------------------------------------------------------------------
    def step(self, now_s: float, only: str | None = None) -> dict[str, Output]:
        """One control step for every subsystem, or only one (when each runs its own loop).
        A ``now_s`` earlier than the last seen: every subsystem stopped, SupervisorError."""
        self._advance(now_s, "step")
        out: dict[str, Output] = {}
        subs = [self._subs[only]] if only is not None else list(self._subs.values())
        for s in subs:
            for fb in s.sub.poll_feedback(now_s):
                self.feedback(s.sub.name, fb, now_s)
        for s in subs:
            out[s.sub.name] = self._step_one(s, now_s)
        return out

    def _step_one(self, s: _Sub, now_s: float) -> Output:
        sub = s.sub
        dt = 0.0 if s.last_step_s is None else max(0.0, now_s - s.last_step_s)
        s.last_step_s = now_s
        if dt > min(self.config.source_timeouts_s.values(), default=0.25):
            # The supervisor itself was not stepped for longer than any command may live (a
            # stalled host): the devices' own watchdogs have stopped them; resume from rest.
            s.stopped_last = True
        # Feedback watchdog: stale device -> stop, latched.
        if s.state is State.ENABLED:
            for dev in sub.devices:
                age = now_s - s.last_arrival.get(dev, -math.inf)
                if age > sub.feedback_timeout_s:
                    self._latch(s, f"{dev} feedback stale ({age:.3f} s > "
                                   f"{sub.feedback_timeout_s:.3f} s)", now_s)
                    break
        if s.state is not State.ENABLED:
            return self._stop(s, now_s, None, None, s.latched or s.state.value)
        chosen = self._arbitrate(s, now_s)
        if chosen is None:
            return self._stop(s, now_s, None, None, "no fresh command")
        source, slot = chosen
        if slot.command == sub.stop_command():
            return self._stop(s, now_s, source, slot.command, "stop requested")
        period = self.config.control_periods_s.get(sub.name, self.config.control_period_s)
        dt_limit = min(dt, period) if dt > 0 else period
        limited, changes = sub.limit(slot.command, now_s, dt_limit, s.stopped_last, source)
        sub.send(limited, now_s)
        s.stopped_last = False
        return Output(sub.name, s.state, source, slot.command, limited, changes)

    def _arbitrate(self, s: _Sub, now_s: float) -> tuple[Source, _Slot] | None:
        timeouts = self.config.source_timeouts_s
        for source in sorted(s.slots):
            if source is not Source.TELEOP and now_s < s.teleop_until_s:
                continue  # teleop took over: autonomy waits
            slot = s.slots[source]
            if slot.stamp_s < s.enabled_at_s:
                continue
            if now_s - slot.stamp_s <= timeouts.get(source, 0.25):
                return source, slot
        return None

    def _stop(self, s: _Sub, now_s: float, source: Source | None, requested: Any,
              why: str) -> Output:
        sent = s.sub.send_stop(now_s, s.state is not State.ENABLED)
        s.stopped_last = True
        return Output(s.sub.name, s.state, source, requested, sent, [], stopped_because=why)
