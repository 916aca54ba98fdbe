"""``yor doctor``'s arm checks: one PiPER per bus (``arms.left_bus``, ``arms.right_bus``), listened
to only.

The arm streams its feedback whether or not a host talks to it, so the doctor sends nothing at
all (no enable, no mode change, no e-stop or resume): it opens the bus and decodes what arrives
for ``LISTEN_S`` from the first frame with the driver's own decoding
(:class:`yor_host.hal.piper.PiperDriver`); both arms are listened to at the same time.

Checks, in order (a bus that does not open, or an arm that sends nothing, ends the list):

1. ``bus_opens``   the bus URL opens;
2. ``feedback``    every feedback frame arrives: the arm status (0x2A1), the joint angles
                   (0x2A5..0x2A7) and each motor's high- and low-speed frames (0x251..0x256,
                   0x261..0x266); none malformed;
3. ``feedback_rates``  the frames the arm's supervisor watches (joint angles, motor speeds) and
                   the status never leave a gap longer than ``arms.feedback_timeout_s``;
4. ``arm_status``  the status code is not an error, no joint limit or joint communication bit,
                   no motor fault bit;
5. ``mode``        the control mode is not teaching (the teach button: CAN commands ignored);
6. ``motors``      information: enabled bits, supply voltage, temperatures.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Final

import can

from yor_host.config import ArmsConfig
from yor_host.config.arms import JointLimits
from yor_host.core.clock import Clock
from yor_host.doctor.bus import BusOpener, open_can
from yor_host.doctor.report import Record, finite
from yor_host.hal import piper_frames as pf
from yor_host.hal.canbus import drain
from yor_host.hal.piper import GROUPS, MAX_FRAMES_PER_SERVICE, PiperDriver
from yor_host.runtime.devices import open_bus_quick

CHECKS: Final[tuple[str, ...]] = ("feedback", "feedback_rates", "arm_status", "mode", "motors")
LISTEN_S: Final[float] = 0.5  # five periods of the slowest feedback (low speed, ~10 Hz)
FIRST_FRAME_S: Final[float] = 0.5  # an arm that sent nothing for this long does not answer
POLL_S: Final[float] = 0.002
WATCHED: Final[tuple[str, ...]] = ("status", "joints", "high_speed")  # stale = arm stops
TEACH_MODES: Final[frozenset[int]] = frozenset(
    {int(pf.CtrlMode.TEACHING), int(pf.CtrlMode.LINKAGE_TEACHING_INPUT)})

_GROUP_WHAT: Final[dict[str, str]] = {
    "status": "arm status", "joints": "joint angles", "high_speed": "motor speed/current",
    "low_speed": "motor voltage/temperature/status", "gripper": "PiPER gripper"}


def _ids_text(ids: list[int]) -> str:
    return ", ".join(f"{i:#05x}" for i in ids)


class _Listener:
    """One arm's bus being listened to: its driver's decoding, every arrival, its window."""

    def __init__(self, side: str, url: str, bus: can.BusABC, rec: Record, opened: float) -> None:
        lim = JointLimits.piper()
        self.side, self.url, self.bus, self.rec, self.opened = side, url, bus, rec, opened
        self.driver = PiperDriver(bus, side, list(zip(lim.q_min, lim.q_max, strict=True)))
        self.arrivals: dict[int, list[float]] = defaultdict(list)
        self.start: float | None = None  # the window starts at the first frame (bus start-up)
        self.now = opened

    def service(self, now: float) -> None:
        self.now = now
        drain(self.bus, self._handle, MAX_FRAMES_PER_SERVICE, self.driver.stats,
              f"{self.side}: ")

    def _handle(self, msg: can.Message) -> None:
        if self.start is None:
            self.start = self.now
        if self.driver.handle(msg, self.now):
            self.arrivals[msg.arbitration_id].append(self.now)

    def done(self, listen_s: float) -> bool:
        if self.start is None:
            return self.now - self.opened >= FIRST_FRAME_S
        return self.now - self.start >= listen_s


def check_arms(targets: list[tuple[str, str, Record]], arms: ArmsConfig, clock: Clock, *,
               opener: BusOpener = open_bus_quick, listen_s: float = LISTEN_S) -> None:
    """Check each ``(side, bus URL, record)``; the arms are listened to at the same time."""
    listeners: list[_Listener] = []
    try:
        for side, url, rec in targets:
            rec.summary.update({"bus": url})
            bus = open_can(url, rec, f"arms.{side}_bus", opener)
            if bus is None:
                rec.skip_all(CHECKS)
            else:
                listeners.append(_Listener(side, url, bus, rec, clock.now()))
        while listeners:
            now = clock.now()
            for li in listeners:
                li.service(now)
            if all(li.done(listen_s) for li in listeners):
                break
            clock.sleep(POLL_S)
        for li in listeners:
            _evaluate(li, arms)
    finally:
        for li in listeners:
            li.bus.shutdown()


def _evaluate(li: _Listener, arms: ArmsConfig) -> None:
    side, url, rec, driver, arrivals = li.side, li.url, li.rec, li.driver, li.arrivals
    now, opened = li.now, li.opened
    start = li.start if li.start is not None else opened
    window_s = max(now - start, 1e-9)
    st, stats = driver.state, driver.stats
    rec.summary.update({"listened_s": round(window_s, 3), "frames": stats.rx_frames,
                        "foreign_frames": stats.foreign_frames, "bad_frames": stats.bad_frames})

    # 2. feedback present
    if not arrivals:
        if stats.foreign_frames:
            rec.problem("feedback",
                        f"{stats.foreign_frames} frames on {url} in {window_s:.2f} s, but none "
                        "is PiPER feedback",
                        f"is this the {side} arm's bus? (another device on it, or the adapters "
                        "swapped: udev/99-yor-can.rules)")
        else:
            rec.problem("feedback", f"no frame from the {side} PiPER on {url} in "
                                    f"{now - opened:.2f} s",
                        "is the arm powered (its switch, the 24 V supply)? check its CAN cable "
                        "and termination, the bus at 1 Mbit/s (scripts/can-up.sh --check), and "
                        "that this is the adapter of the " + side + " arm")
        rec.skip_all(CHECKS[1:])
        return
    missing: dict[str, list[int]] = {}
    for group in ("status", "joints", "high_speed", "low_speed"):
        absent = [i for i in GROUPS[group] if i not in arrivals]
        if absent:
            missing[group] = absent
    if missing:
        for group, ids in missing.items():
            motors = [k + 1 for k, i in enumerate(GROUPS[group]) if i in ids]
            which = (f" (motor{'s' if len(motors) > 1 else ''} "
                     f"{', '.join(map(str, motors))})" if group in ("high_speed", "low_speed")
                     else "")
            rec.problem("feedback",
                        f"no {_GROUP_WHAT[group]} frame {_ids_text(ids)}{which} in "
                        f"{window_s:.2f} s",
                        "a joint motor that does not report: check the arm's internal cable "
                        "to that joint, then power-cycle the arm")
    if stats.bad_frames:
        rec.problem("feedback", f"{stats.bad_frames} malformed PiPER frames ({stats.last_error})",
                    "check the CAN wiring and termination, and that the bus runs at 1 Mbit/s")
    if not missing and not stats.bad_frames:
        rec.ok("feedback", f"status, joint angles and all 6 motors report "
                           f"({stats.rx_frames} frames in {window_s:.2f} s)")

    # 3. rates of the frames the arm's supervisor watches
    rates: dict[str, object] = {}
    worst_gap: dict[str, float] = {}
    for group in GROUPS:
        ids = [i for i in GROUPS[group] if i in arrivals]
        if not ids:
            continue
        n = min(len(arrivals[i]) for i in ids)
        rates[group] = finite(n / window_s, 1)
        gaps = []
        for i in ids:
            t = arrivals[i]
            gaps += [b - a for a, b in zip(t, [*t[1:], start + window_s], strict=True)]
        worst_gap[group] = max(gaps)
    rec.summary["rates_hz"] = rates
    rec.summary["max_gap_ms"] = {g: finite(v * 1000.0, 1) for g, v in worst_gap.items()}
    limit = arms.feedback_timeout_s
    slow = [g for g in WATCHED if g in worst_gap and worst_gap[g] > limit]
    for g in slow:
        rec.problem("feedback_rates",
                    f"{_GROUP_WHAT[g]} gap of {worst_gap[g] * 1000:.0f} ms, longer than "
                    f"arms.feedback_timeout_s = {limit * 1000:.0f} ms (the arm would stop)",
                    "check the bus for errors and load (ip -details -statistics link show; "
                    "scripts/can-up.sh --check) and the USB-CAN adapter's link")
    if not slow:
        shown = ", ".join(f"{g} {rates[g]} Hz" for g in GROUPS if g in rates)
        rec.ok("feedback_rates", f"{shown}; gaps within {limit * 1000:.0f} ms")

    # 4. errors the arm reports
    errors = st.errors()
    status = st.status
    rec.summary.update({
        "arm_status": st.arm_status_name, "err_code": st.err_code, "errors": errors,
        "ctrl_mode": None if status is None else status.ctrl_mode_name,
        "mode_feed": None if status is None else status.mode_feed_name,
        "enabled": st.enabled})
    for e in errors:
        rec.problem("arm_status", e, _error_fix(e))
    if status is None:
        rec.skipped("arm_status", "no status frame")
    elif not errors:
        rec.ok("arm_status", f"{st.arm_status_name}, no joint limit, communication or motor "
                             "fault bit")

    # 5. control mode
    if status is None:
        rec.skipped("mode", "no status frame")
    elif status.ctrl_mode in TEACH_MODES or status.teach_status != pf.TeachStatus.OFF:
        rec.problem("mode", f"in {status.ctrl_mode_name} mode (teach status "
                            f"{status.teach_status}): CAN commands are ignored",
                    "press the arm's teach button to leave teaching mode (or power-cycle it)")
    else:
        rec.ok("mode", f"control mode {status.ctrl_mode_name}, move mode "
                       f"{status.mode_feed_name} (yor supervise sets its own)")

    # 6. motors (information only)
    low = [m for m in st.low_speed if m is not None]
    enabled = [k + 1 for k, e in enumerate(st.enabled) if e]
    if low:
        volts = [m.voltage for m in low]
        hot = max(max(m.driver_temp_c, m.motor_temp_c) for m in low)
        rec.summary.update({"voltage_v": round(min(volts), 2), "temperature_max_c": hot})
        state = ("all 6 disabled" if not enabled else
                 f"motor{'s' if len(enabled) > 1 else ''} {', '.join(map(str, enabled))} "
                 "enabled (left enabled by the last host, holding)")
        rec.info("motors", f"{state}; supply {min(volts):.1f} V; hottest {hot} degC")
    else:
        rec.skipped("motors", "no low-speed frame")


def _error_fix(error: str) -> str:
    if error.startswith("arm status EMERGENCY_STOP"):
        return "the arm is e-stopped (a damped fall): support it, then power-cycle it"
    if "communication error" in error:
        return "check the arm's internal cable to that joint, then power-cycle the arm"
    if "angle limit" in error:
        return ("the joint is beyond its angle limit: with the arm powered off, move it back "
                "inside its range by hand")
    if error.startswith("motor"):
        return "let the motor cool / check for a blocked joint, then power-cycle the arm"
    return "power-cycle the arm; if it comes back, see the PiPER manual for the status code"
