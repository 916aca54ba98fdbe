"""A gripper as a supervised subsystem: jaw position with a current limit, and its stop.

One subsystem per gripper (``gripper_left``, ``gripper_right``), each over its own
:class:`~yor_host.hal.gripper.GripperDriver`; both drivers share the one U2D2
(:class:`~yor_host.hal.gripper.GripperBus`: one port, one lock, so the two subsystems' transactions
never interleave on the wire, whichever thread steps them).

Commands (:class:`~yor_host.commands.GripperCommand`): a jaw position (``position_rad``, the jaw
servo's shaft angle) pushed with at most ``current_ma`` (the goal current of current-based
position mode: the grip force), and ``hold``. Refused at submission, naming the field and the
limit: non-finite values, a position outside the jaw's travel (``arms.gripper_closed_rad`` ..
``arms.gripper_open_rad``), a current that is not positive or above the grip force limit
(``arms.grip_current_ma``, itself at most ``ceilings.GRIPPER_CURRENT_MAX_MA``). The jaw's speed is
the servo's own Profile Velocity (``arms.gripper_speed_max_radps``, written at connect), so the
host has no rate to limit; a current above the limit the servo accepted (a model with a lower
range) is capped and reported.

The gripper's stop, disabled, faulted or e-stopped alike: hold. The jaw keeps where it is with
the torque on and the goal current it had (at most the grip force limit): a jaw squeezing an
object keeps its goal beyond the object, so the squeeze does not loosen; a moving jaw gets its
present position as the goal. Never a torque-off: a gripper that lets go drops what it holds, and
nothing in the driver or the servo needs one to be safe (the current limit bounds the force, the
servo's own protections turn torque off on overload, overheating or bad supply).

The servo's Bus Watchdog (``arms.gripper_bus_watchdog_ms``) stops a jaw in place when the host
goes silent; its stop sets the goal to where the jaw is, which relaxes a squeeze to what the
position loop gives at zero error — on a stiff object most of the grip force (measured in the
grip demo: the servo's current from 449 to 92 mA and the held box slipping 13 mm in 1 s after
the host died). So the watchdog is on while the jaw can move and off while it squeezes an object
(the driver reads ``gripping`` or ``closed_empty``: stalled, current near the goal current): a
dead host then leaves a squeezing jaw squeezing at its bounded current — nothing moves, the box
stays held, as a PiPER holds its last command — and a moving jaw stopped within the watchdog
period. It is switched on again before any new goal is written and as soon as a read finds the
jaw no longer squeezing.

Feedback: one state read per ``poll_period_s`` (also what feeds the servo's Bus Watchdog while
the supervisor runs; due ``POLL_EARLY`` of a period early, so a loop at the poll period reads at
every tick); the first poll after a connect reads the driver's indirect mapping back
instead (``verify_state_block``), and the state follows at the next step. A servo that stops
answering costs the shared bus an SDK timeout per try (about 40 ms for a state read of the
indirect block, 50 ms for one read whole, 36 ms for a write), so its timeouts are kept apart by
the other servo's transactions, in whichever order the two are stepped (the supervisor's: both
polls, then both commands; the runtime's: each gripper's command and poll in turn). Every
transaction of a step is tried once (``retries=0``: the next step is the retry; a connect and a
reset's clearing keep the driver's retries); a servo that timed out is tried no more in that
step, and in the next one only once the other servo (``others``) has had a transaction since
(without one, from the step after). So at most one timeout falls between two packets to the
other servo, inside its own Bus Watchdog, and the servo that timed out is tried again right
after the other's turn (tested: the other gripper stays ENABLED, its hold or goal unchanged,
when one stops answering as its hold or a goal is written). A servo that timed out
``SILENT_AFTER`` times in a row is only probed, with one single-try ping every
``SILENT_PROBE_S``, and sent nothing. Samples are stamped by the servo's own millisecond clock
(Realtime Tick, unwrapped); the boot id is the driver's reboot count. Latched faults: the
servo's hardware errors, torque found off, and its Bus Watchdog having fired (the host went
silent: the servo stopped in place). ``clear_faults`` (after a supervisor reset) clears the
watchdog, reboots a servo with a hardware error (its torque is already off), and brings torque
back at the present position (no motion).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from yor_host.commands import GRIPPER_HOLD, Feedback, GripperCommand, Source
from yor_host.config import ceilings
from yor_host.config.arms import ArmsConfig
from yor_host.core.changes import Change
from yor_host.core.errors import CommandError, ConfigError
from yor_host.hal.gripper import (
    GripperBus,
    GripperDriver,
    GripperError,
    GripperPortError,
    GripperState,
    GripperTimeoutError,
)
from yor_host.safety.limits import command_number

TICK_WRAP_MS = 32768  # Realtime Tick counts 0..32767 ms
POLL_PERIOD_S = 0.02  # 50 Hz: five reads within the shipped 100 ms Bus Watchdog
POLL_EARLY = 0.25
"""A state read is due this fraction of ``poll_period_s`` early: a loop ticking at the poll
period (its ticks a little early or late) reads at every tick, not at every other one."""
SILENT_AFTER = 2  # consecutive timeouts before a servo counts as silent (a loaded host: one)
SILENT_PROBE_S = 0.25  # a silent servo: one single-try ping this often (36 ms: 15 % of the bus)


@dataclass(frozen=True)
class GripperLimits:
    """The jaw's travel (rad) and the most current a command may ask for (mA)."""

    closed_rad: float
    open_rad: float
    current_max_ma: float

    @classmethod
    def from_config(cls, arms: ArmsConfig) -> GripperLimits:
        if not arms.gripper_open_rad > arms.gripper_closed_rad:
            raise ConfigError([("arms.gripper_open_rad",
                                f"arms.gripper_open_rad = {arms.gripper_open_rad} must be above "
                                f"arms.gripper_closed_rad = {arms.gripper_closed_rad}")])
        return cls(arms.gripper_closed_rad, arms.gripper_open_rad,
                   min(arms.grip_current_ma, ceilings.GRIPPER_CURRENT_MAX_MA))


@dataclass
class GripperSubsystem:
    """One gripper: its driver (one servo on the shared bus) and its limits."""

    name: str  # "gripper_left" / "gripper_right"
    side: str  # "left" / "right"
    driver: GripperDriver
    limits: GripperLimits
    feedback_timeout_s: float
    poll_period_s: float = POLL_PERIOD_S
    devices: tuple[str, ...] = ()
    state: GripperState | None = None
    """The newest state read (None until the first read)."""
    errors: list[str] = field(default_factory=list)
    _sent: GripperCommand | None = None
    _holding: bool = False
    _last_poll_s: float = -math.inf
    disarm_while_gripping: bool = True
    """Switch the Bus Watchdog off while squeezing an object (module docstring); False keeps it
    on throughout (the simulator measures what that does to a held box)."""
    silent: bool = False
    """``SILENT_AFTER`` timeouts in a row: only probed until it answers again, sent nothing."""
    others: tuple[GripperDriver, ...] = ()
    """The other servos' drivers on the shared bus (``build_grippers`` sets them)."""
    _timeouts: int = 0
    _step: int = 0
    """Steps seen (calls with a new ``now_s``)."""
    _step_s: float = -math.inf
    _timeout_step: int = -2
    """The step of the newest timeout."""
    _others_at: int = 0
    """The other servos' transactions at that timeout."""
    _tick_prev: int | None = None
    _tick_ms: int = 0
    _same_tick: int = 0

    def __post_init__(self) -> None:
        self.devices = (f"{self.side}_gripper",)

    # -- Subsystem protocol --------------------------------------------------------------------
    def stop_command(self) -> GripperCommand:
        return GRIPPER_HOLD

    def check(self, command: object) -> None:
        if not isinstance(command, GripperCommand):
            raise CommandError(self.name, "command", command, "not a GripperCommand")
        if command.kind == "hold":
            return
        if command.kind != "position":
            raise CommandError(self.name, "kind", command.kind, "one of position, hold")
        lim = self.limits
        for nm, v in (("position_rad", command.position_rad), ("current_ma", command.current_ma)):
            command_number(self.name, nm, v)
        if not lim.closed_rad <= command.position_rad <= lim.open_rad:
            raise CommandError(self.name, "position_rad", command.position_rad,
                               f"outside the jaw's travel [{lim.closed_rad:.3f}, "
                               f"{lim.open_rad:.3f}] rad (arms.gripper_closed_rad / "
                               "arms.gripper_open_rad)")
        if not 0.0 < command.current_ma <= lim.current_max_ma:
            raise CommandError(self.name, "current_ma", command.current_ma,
                               f"must be in (0, {lim.current_max_ma:g}] mA, the grip force limit "
                               "(arms.grip_current_ma)")

    def limit(self, command: GripperCommand, now_s: float, dt_s: float, from_rest: bool,
              source: Source) -> tuple[GripperCommand, list[Change]]:
        if command.kind != "position":
            return command, []
        applied = self.driver.current_limit_ma  # what the servo accepted as its Current Limit
        if self.driver.connected and command.current_ma > applied:
            limited = GripperCommand.position(command.position_rad, applied)
            return limited, [Change("current_ma", command.current_ma, applied,
                                    f"the servo's current limit {applied:.0f} mA")]
        return command, []

    def send(self, command: GripperCommand, now_s: float) -> None:
        if command.kind == "hold":
            self.send_stop(now_s)
            return
        self._holding = False
        resting = not self._may_try(now_s)
        if command == self._sent or self.silent or resting:
            return  # goals are edge-triggered: the servo keeps its goal until told otherwise
        try:
            self._arm_watchdog(True)  # before the jaw may move again
            self.driver.set_position(command.position_rad, command.current_ma, retries=0)
            self._sent = command
        except GripperError as e:
            self._sent = None  # retried next step
            self._failed(e)

    def send_stop(self, now_s: float, hard: bool = False) -> GripperCommand:
        """Hold (see the module docstring): the same for a command timeout and after a fault or
        an e-stop (``hard``): never a torque-off, which would drop what the jaw holds."""
        self._sent = None
        resting = not self._may_try(now_s)
        if self._holding or self.silent or resting:
            return GRIPPER_HOLD  # one hold write per stop; the servo keeps it
        try:
            self.state = self.driver.hold(retries=0)
            self._holding = True
        except GripperError as e:
            # A servo whose Bus Watchdog fired refuses goals, but has stopped in place itself;
            # an unreachable one is caught by the feedback watchdog. Retried next step.
            self._failed(e)
        return GRIPPER_HOLD

    def poll_feedback(self, now_s: float) -> Sequence[Feedback]:
        resting = not self._may_try(now_s)
        due = SILENT_PROBE_S if self.silent else self.poll_period_s * (1.0 - POLL_EARLY)
        if resting or now_s - self._last_poll_s < due:
            return ()
        self._last_poll_s = now_s
        if self.silent:
            if not self.driver.answers():
                return ()  # still silent: the feedback watchdog decides
            self.silent = False
            self._holding = False  # its hold is written again (the servo may have rebooted)
        try:
            if self.driver.state_block_pending:
                # After a connect: its indirect mapping read back, as this step's transaction;
                # the state is read at the next step (not a poll period later).
                self.driver.verify_state_block(retries=0)
                self._last_poll_s = -math.inf
                return ()
            st = self.driver.read_state(retries=0)  # the next poll is the retry
        except GripperError as e:
            self._failed(e)  # no sample: the feedback watchdog decides
            return ()
        self._timeouts = 0
        self.state = st
        try:  # off while squeezing an object, on otherwise (module docstring)
            squeezing = (st.gripping or st.closed_empty) and st.torque_enabled
            self._arm_watchdog(not (squeezing and self.disarm_while_gripping)
                               or st.bus_watchdog_expired)
        except GripperError as e:
            self._failed(e)
        prev = st.realtime_tick_ms if self._tick_prev is None else self._tick_prev
        step = (st.realtime_tick_ms - prev) % TICK_WRAP_MS
        self._tick_ms += step
        self._tick_prev = st.realtime_tick_ms
        self._same_tick = self._same_tick + 1 if step == 0 else 0
        faults = list(st.hardware_errors)
        if st.bus_watchdog_expired:
            faults.append("bus_watchdog_expired")
        if not st.torque_enabled and not st.hardware_errors:
            faults.append("torque_off")
        # The servo's clock; a second read within one of its milliseconds (a fast bus, or a
        # simulation running ahead of the wall clock) is newer by a microsecond per read.
        stamp = self._tick_ms / 1000.0 + min(self._same_tick, 999) * 1e-6
        return (Feedback(self.devices[0], now_s, stamp, boot_id=self.driver.stats.reboots,
                         faults=tuple(faults), moving=st.moving),)

    def clear_faults(self, now_s: float) -> None:
        self._sent = None
        self._holding = False
        st = self.state
        try:
            if st is not None and st.hardware_errors:
                self.driver.reboot()  # its torque is off already: the reboot loses no grip
                self._tick_prev = None
            elif st is not None and st.bus_watchdog_expired:
                self.driver.clear_bus_watchdog()
            elif st is not None and not st.torque_enabled:
                self.driver.connect()  # goal = present position, then torque on: no motion
        except GripperError as e:
            self._note(str(e))
        self._last_poll_s = -math.inf  # read again at once

    def enable_blocker(self) -> str:
        if not self.driver.connected:
            return f"{self.side} gripper not connected ({self.driver.port} ID {self.driver.dxl_id})"
        st = self.state
        if st is not None and not st.torque_enabled:
            return f"{self.side} gripper torque is off: reset the supervisor to bring it back"
        return ""

    def _arm_watchdog(self, armed: bool) -> None:
        drv = self.driver
        if drv.bus_watchdog_request_ms > 0 and drv.bus_watchdog_armed != armed:
            st = self.state
            if armed or st is None or not st.bus_watchdog_expired:
                drv.arm_bus_watchdog(armed, retries=0)

    def _may_try(self, now_s: float) -> bool:
        """Counts the steps; after a timeout: not in its step, in the next only once another
        servo has had a transaction (module docstring)."""
        if now_s != self._step_s:
            self._step_s = now_s
            self._step += 1
        if self._step == self._timeout_step + 1:
            return self._others_transactions() > self._others_at
        return self._step != self._timeout_step

    def _others_transactions(self) -> int:
        return sum(d.stats.transactions for d in self.others)

    def _failed(self, e: GripperError) -> None:
        if isinstance(e, (GripperTimeoutError, GripperPortError)):
            self._timeouts += 1  # a corrupt reply (GripperCommError) is retried next step
            self.silent = self._timeouts >= SILENT_AFTER
            self._timeout_step = self._step  # the other servo's turn first
            self._others_at = self._others_transactions()
        self._note(str(e))

    def _note(self, text: str) -> None:
        self.errors.append(text)
        del self.errors[:-50]


def build_grippers(arms: ArmsConfig, port: str | None = None, *,
                   clock: Callable[[], float] | None = None,
                   baudrate: int = 57600,
                   poll_period_s: float = POLL_PERIOD_S,
                   ) -> tuple[GripperBus, dict[str, GripperSubsystem]]:
    """Both grippers on the one U2D2 (``port``, default ``arms.gripper_port``): the shared bus
    and a subsystem per gripper, ``{"gripper_left": ..., "gripper_right": ...}``. Not connected:
    call ``sub.driver.connect()`` (each retried on its own when a servo is missing)."""
    lim = GripperLimits.from_config(arms)
    if arms.left_gripper_id == arms.right_gripper_id:
        raise ConfigError([("arms.right_gripper_id",
                            f"arms.right_gripper_id = {arms.right_gripper_id} is also "
                            "arms.left_gripper_id: two servos with one ID on one bus")])
    bus = GripperBus(port or arms.gripper_port, baudrate)
    speed = min(arms.gripper_speed_max_radps, ceilings.GRIPPER_JAW_SPEED_MAX_RADPS)
    subs: dict[str, GripperSubsystem] = {}
    ids: Mapping[str, int] = {"left": arms.left_gripper_id, "right": arms.right_gripper_id}
    for side, dxl_id in ids.items():
        driver = GripperDriver(
            bus.port, dxl_id, bus=bus, current_limit_ma=lim.current_max_ma,
            grip_current_ma=lim.current_max_ma, open_rad=lim.open_rad,
            closed_rad=lim.closed_rad, profile_velocity_rad_s=speed,
            bus_watchdog_ms=arms.gripper_bus_watchdog_ms, clock=clock or time.monotonic)
        subs[f"gripper_{side}"] = GripperSubsystem(
            f"gripper_{side}", side, driver, lim, arms.gripper_feedback_timeout_s,
            poll_period_s=poll_period_s)
    for sub in subs.values():
        sub.others = tuple(o.driver for o in subs.values() if o is not sub)
    return bus, subs


__all__ = ["POLL_EARLY", "POLL_PERIOD_S", "GripperLimits", "GripperSubsystem", "build_grippers"]
