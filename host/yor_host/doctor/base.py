"""``yor doctor``'s base checks: the eight SPARKs of ``base.toml`` on ``base.bus``, read-only.

The controllers are checked by :func:`yor_host.hal.swerve_tools.verify` (the code behind
``yor swerve verify``: firmware version requests and parameter reads, never a heartbeat, a
setpoint or a parameter write); its per-controller problem lines are sorted into the doctor's
checks. While it listens, a tap on the shared :class:`~yor_host.hal.spark.SparkBus` records every
status frame, for what verify does not measure: the rates, the bus voltage and the absolute
encoders.

Checks, in order (a bus that does not open, or on which nothing answers, ends the list):

1. ``bus_opens``         the bus URL opens;
2. ``sparks_answer``     every configured CAN ID answers, on a firmware the driver speaks, and no
                         controller answers on an ID base.toml does not name;
3. ``spark_types``       each ID is the controller type base.toml expects (IDs swapped?);
4. ``spark_faults``      no active or sticky fault, no roboRIO heartbeat lock;
5. ``spark_parameters``  every parameter reads back as base.toml sets it;
6. ``status_frames``     STATUS_0, STATUS_1 and the feedback status arrive, at their configured
                         periods (mean interval within ``RATE_TOLERANCE``), never with a gap
                         the driver would call stale (``hal.swerve.STALE_PERIODS`` periods, at
                         least ``base.feedback_timeout_s``);
7. ``bus_voltage``       every controller reads its bus voltage within ``BUS_VOLTAGE_MIN_V``
                         (or ``safety.min_supply_v`` if higher) .. ``BUS_VOLTAGE_MAX_V``, and
                         within ``BUS_VOLTAGE_SPREAD_V`` of the others (one supply feeds all);
8. ``absolute_encoders`` each azimuth's duty-cycle encoder (STATUS_5) reads inside one turn and
                         not exactly 0 in every frame (how a SPARK reports an unplugged encoder
                         is [unconfirmed]; an exact 0 from a live encoder is unlikely, and
                         turning the wheel a little by hand tells the two apart).
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Final

import can

from yor_host.config import RobotConfig
from yor_host.core.clock import Clock
from yor_host.doctor.bus import BusOpener, open_can
from yor_host.doctor.report import Record, finite
from yor_host.hal import spark_frames as sf
from yor_host.hal import swerve_tools
from yor_host.hal.spark import SparkBus
from yor_host.hal.swerve import STALE_PERIODS
from yor_host.hal.swerve_config import FEEDBACK_STATUS, TWO_PI, Role, SwerveConfig
from yor_host.runtime.devices import open_bus_quick

CHECKS: Final[tuple[str, ...]] = (
    "sparks_answer", "spark_types", "spark_faults", "spark_parameters", "status_frames",
    "bus_voltage", "absolute_encoders")

# The base runs on a 12 V battery (the swerve plant's model); project choices: a 12 V battery
# below 11 V at rest is flat, above 14.8 V something other than a battery feeds the bus. A 24 V
# system needs these raised; the SPARKs themselves accept 5.5-24 V [REV, SPARK MAX data sheet].
BUS_VOLTAGE_MIN_V: Final[float] = 11.0
BUS_VOLTAGE_MAX_V: Final[float] = 14.8
BUS_VOLTAGE_SPREAD_V: Final[float] = 1.0  # one supply: more than this apart is a wiring drop
RATE_TOLERANCE: Final[float] = 1.5  # a mean interval above 1.5 periods is a slow status
LISTEN_S: Final[float] = 0.5  # at least five STATUS_1 periods (100 ms)

WIRING_FIX: Final[str] = (
    "check the controller's power (breaker, connector) and CAN wiring (CAN H/L, the 120 ohm "
    "terminations at both ends), the bus at 1 Mbit/s (scripts/can-up.sh --check), and its CAN "
    "ID in REV Hardware Client; then yor swerve verify")
FIRMWARE_FIX: Final[str] = "update it to 25+ with REV Hardware Client, then yor swerve verify"
TYPE_FIX: Final[str] = ("give each controller the CAN ID base.toml names for it (REV Hardware "
                        "Client), then yor swerve verify")
CONFIGURE_FIX: Final[str] = "yor swerve configure (writes base.toml's settings and persists them)"


def _category(text: str) -> str:
    """The doctor check a verify problem line (after its label) belongs to."""
    if text.startswith("STATUS_"):
        return "status_frames"
    if "fault" in text or text.startswith("locked to the roboRIO"):
        return "spark_faults"
    return "spark_parameters"


def _fault_fix(text: str) -> str:
    if text.startswith("locked to the roboRIO"):
        return "remove whatever sends the roboRIO heartbeat, then power-cycle the base"
    if text.startswith("active"):
        return ("find and remove the cause (SENSOR: the encoder cable; DRV/TEMPERATURE: the "
                "motor and its wiring); yor swerve verify shows it live")
    return "find the cause, then clear them: yor swerve configure --clear-faults"


class _Tap:
    """Every status frame of a configured controller: arrival times, and the values read."""

    def __init__(self, sparks: SparkBus, devices: set[int]) -> None:
        self.sparks = sparks
        self.devices = devices
        self.arrivals: dict[tuple[int, str], list[float]] = defaultdict(list)
        self.voltages: dict[int, list[float]] = defaultdict(list)
        self.absolute: dict[int, list[tuple[float, float]]] = defaultdict(list)

    def __call__(self, msg: can.Message, now_s: float) -> None:
        found = sf.identify(msg.arbitration_id) if msg.is_extended_id else None
        if found is None or msg.is_remote_frame:
            return
        frame, device = found
        if device not in self.devices or not frame.name.startswith("STATUS_"):
            return
        self.arrivals[(device, frame.name)].append(now_s)
        ctrl = self.sparks.controller(device)
        if ctrl is None:
            return
        st = ctrl.status
        if frame.name == "STATUS_0" and st.status0 is not None:
            self.voltages[device].append(st.status0.bus_voltage_v)
        elif frame.name == "STATUS_5" and st.duty_cycle_encoder is not None:
            enc = st.duty_cycle_encoder
            self.absolute[device].append((enc.position, enc.velocity))


def check_base(cfg: RobotConfig, swerve_cfg: SwerveConfig, rec: Record, clock: Clock,
               timeout_s: float, *, opener: BusOpener = open_bus_quick,
               listen_s: float = LISTEN_S) -> None:
    url = cfg.base.bus
    rec.summary.update({"bus": url, "controllers_expected": len(swerve_cfg.controllers())})
    bus = open_can(url, rec, "base.bus", opener)
    if bus is None:
        rec.skip_all(CHECKS)
        return
    try:
        _check_sparks(cfg, swerve_cfg, SparkBus(bus), rec, clock, timeout_s, listen_s)
    finally:
        bus.shutdown()


def _check_sparks(cfg: RobotConfig, swerve_cfg: SwerveConfig, sparks: SparkBus, rec: Record,
                  clock: Clock, timeout_s: float, listen_s: float) -> None:
    tap = _Tap(sparks, set(swerve_cfg.device_ids))
    sparks.on_frame.append(tap)
    window_start = clock.now()
    report = swerve_tools.verify(sparks, swerve_cfg, timeout_s, clock=clock, listen_s=listen_s)
    window_s = max(clock.now() - window_start, 1e-9)
    controllers = report.controllers
    rec.summary["controllers"] = [c.to_dict() for c in controllers]
    rec.summary["duration_s"] = round(report.duration_s, 3)
    by_check: dict[str, list[tuple[str, str]]] = defaultdict(list)

    # 2.-5.: verify's findings, one problem per line it wrote
    answered = [c for c in controllers if c.answered]
    if not answered and not report.other_problems:
        rec.problem("sparks_answer",
                    f"no SPARK answered on {cfg.base.bus} within {report.duration_s:.2f} s "
                    f"(expected IDs {', '.join(str(d) for d in swerve_cfg.device_ids)})",
                    "is the base powered (main breaker)? check the bus is up at 1 Mbit/s "
                    "(scripts/can-up.sh --check), the USB-CAN adapter, the CAN cable and the "
                    "two 120 ohm terminations; then yor swerve verify")
        rec.skip_all(CHECKS[1:])
        return
    ready = []
    for c in controllers:
        major = int(c.firmware.split(".")[0]) if c.firmware else -1
        if not c.answered or major < swerve_cfg.firmware_major_min:
            fix = WIRING_FIX if not c.answered else FIRMWARE_FIX
            by_check["sparks_answer"] += [(p, fix) for p in c.problems]
        elif c.controller_type != c.expected_type:
            fix = TYPE_FIX if c.controller_type is not None else (
                "it answers, but not this parameter read: check the bus for errors and load "
                "(scripts/can-up.sh --check), then yor swerve verify")
            by_check["spark_types"] += [(p, fix) for p in c.problems]
        else:
            ready.append(c)
            for p in c.problems:
                text = p.removeprefix(f"{c.label}: ")
                cat = _category(text)
                fix = _fault_fix(text) if cat == "spark_faults" else CONFIGURE_FIX
                by_check[cat].append((p, fix))
    by_check["sparks_answer"] += [(p, "set its CAN ID to the one base.toml names (REV Hardware "
                                      "Client), or add it to base.toml") for p in
                                  report.other_problems]
    n = len(controllers)
    ok_text = {
        "sparks_answer": f"{len(answered)} of {n} answer, firmware "
                         f"{', '.join(sorted({c.firmware or '?' for c in answered}))}",
        "spark_types": "each ID is the controller type base.toml expects",
        "spark_faults": "no active or sticky fault",
        "spark_parameters": f"{sum(c.parameters_checked for c in ready)} parameters read back "
                            "as base.toml sets them",
    }
    for check in CHECKS[:4]:
        _emit(rec, check, by_check[check], ok_text[check])

    # 6.-8.: measured from the tap
    rates = _status_rates(cfg, swerve_cfg, tap, ready, window_start, window_s, by_check)
    rec.summary["status_rates"] = rates
    _emit(rec, "status_frames", by_check["status_frames"],
          f"STATUS_0/1 and the feedback status at their periods over {window_s:.2f} s")
    _bus_voltage(cfg, rec, tap, answered)
    _absolute_encoders(swerve_cfg, rec, tap, ready)


def _emit(rec: Record, check: str, problems: list[tuple[str, str]], ok_detail: str) -> None:
    for message, fix in problems:
        rec.problem(check, message, fix)
    if not problems:
        rec.ok(check, ok_detail)


def _status_rates(cfg: RobotConfig, swerve_cfg: SwerveConfig, tap: _Tap,
                  ready: list[swerve_tools.ControllerReport], start: float, window_s: float,
                  by_check: dict[str, list[tuple[str, str]]]) -> dict[str, dict[str, object]]:
    """Per ready controller and status it relies on: count, mean interval and the longest gap
    (between arrivals, and from the last one to the end; the wait for the first is the bus's
    start-up, not a gap). A frame slow on every controller sending it is one line."""
    out: dict[str, dict[str, object]] = {}
    end = start + window_s
    already = {p for p, _ in by_check["status_frames"]}
    slow: dict[str, list[tuple[str, float, int]]] = defaultdict(list)  # frame -> (label, mean, n)
    senders: dict[str, int] = defaultdict(int)
    fix = ("check the bus for errors and load (ip -details -statistics link show; "
           "scripts/can-up.sh --check) and the host's load; yor swerve configure sets the "
           "periods")
    for c in ready:
        ctrl_cfg = swerve_cfg.controller(Role(c.role))
        periods = ctrl_cfg.status_periods
        rates: dict[str, object] = {}
        for frame in ("STATUS_0", "STATUS_1", FEEDBACK_STATUS[ctrl_cfg.feedback_sensor]):
            times = tap.arrivals.get((c.device_id, frame), [])
            period_s = periods[frame] / 1000.0
            if not times or any(p.startswith(f"{c.label}: {frame} ") for p in already):
                continue  # verify said it is missing
            senders[frame] += 1
            gaps = [b - a for a, b in zip(times, [*times[1:], end], strict=True)]
            mean = (times[-1] - times[0]) / (len(times) - 1) if len(times) > 1 else window_s
            worst = max(gaps)
            stale_s = max(cfg.base.feedback_timeout_s, STALE_PERIODS * period_s)
            rates[frame] = {"count": len(times), "period_ms": periods[frame],
                            "mean_interval_ms": finite(mean * 1000.0, 2),
                            "max_gap_ms": finite(worst * 1000.0, 2)}
            if mean > RATE_TOLERANCE * period_s:
                slow[frame].append((c.label, mean, len(times)))
            elif worst > stale_s:
                by_check["status_frames"].append(
                    (f"{c.label}: {frame} gap of {worst * 1000:.0f} ms (configured every "
                     f"{periods[frame]} ms; the driver calls it stale after "
                     f"{stale_s * 1000:.0f} ms)", fix))
        out[c.label] = rates
    for frame, rows in slow.items():
        period_ms = next(c.status_periods[frame] for c in (swerve_cfg.drive, swerve_cfg.azimuth)
                         if frame in c.status_periods)
        if len(rows) > 1 and len(rows) == senders[frame]:
            lo_ms, hi_ms = (round(f(m for _, m, _ in rows) * 1000) for f in (min, max))
            span = f"{lo_ms}" if lo_ms == hi_ms else f"{lo_ms}..{hi_ms}"
            by_check["status_frames"].append(
                (f"{frame} every {span} ms on average "
                 f"from all {len(rows)} controllers sending it, configured {period_ms} ms "
                 f"(over {window_s:.2f} s)", fix))
            continue
        for label, mean, n in rows:
            by_check["status_frames"].append(
                (f"{label}: {frame} every {mean * 1000:.0f} ms on average, configured "
                 f"{period_ms} ms ({n} in {window_s:.2f} s)", fix))
    return out


def _bus_voltage(cfg: RobotConfig, rec: Record, tap: _Tap,
                 answered: list[swerve_tools.ControllerReport]) -> None:
    lo = max(BUS_VOLTAGE_MIN_V, cfg.safety.min_supply_v)
    hi = BUS_VOLTAGE_MAX_V
    volts = {c.label: min(tap.voltages[c.device_id]) for c in answered
             if tap.voltages.get(c.device_id)}
    rec.summary["bus_voltage_v"] = {k: round(v, 2) for k, v in volts.items()}
    if not volts:
        rec.skipped("bus_voltage", "no STATUS_0 from any controller")
        return
    low, high = min(volts.values()), max(volts.values())
    found = False
    if high < lo or low > hi:  # all out of range together: the supply
        what = "below" if high < lo else "above"
        rec.problem("bus_voltage",
                    f"bus voltage {low:.2f}..{high:.2f} V at every controller, {what} "
                    f"{lo:.1f}..{hi:.1f} V",
                    "charge or replace the battery (a 12 V battery reads 12.0-13.0 V at rest)"
                    if high < lo else "check what feeds the base's bus: a 12 V battery only")
        return
    median = sorted(volts.values())[len(volts) // 2]
    for label, v in volts.items():
        if not lo <= v <= hi or abs(v - median) > BUS_VOLTAGE_SPREAD_V:
            found = True
            rec.problem("bus_voltage",
                        f"{label} reads {v:.2f} V, the others {median:.2f} V (range "
                        f"{lo:.1f}..{hi:.1f} V)",
                        "check its power wiring: connector, breaker/fuse and wire gauge "
                        "(all eight share one supply)")
    if not found:
        rec.ok("bus_voltage", f"{low:.2f}..{high:.2f} V at {len(volts)} controllers "
                              f"(range {lo:.1f}..{hi:.1f} V)")


def _absolute_encoders(swerve_cfg: SwerveConfig, rec: Record, tap: _Tap,
                       ready: list[swerve_tools.ControllerReport]) -> None:
    if swerve_cfg.azimuth.feedback_sensor != "DUTY_CYCLE":
        rec.skipped("absolute_encoders", "azimuth.feedback_sensor is not the absolute encoder")
        return
    azimuths = [c for c in ready if c.role == Role.AZIMUTH.value]
    readings: dict[str, float] = {}
    found = False
    for c in azimuths:
        samples = tap.absolute.get(c.device_id, [])
        if not samples:
            continue  # verify reported STATUS_5 missing (status_frames)
        readings[c.label] = round(samples[-1][0], 4)
        out = [p for p, _ in samples if not (-1e-6 <= p <= TWO_PI + 1e-6) or not math.isfinite(p)]
        if out:
            found = True
            rec.problem("absolute_encoders",
                        f"{c.label}: absolute encoder reads {out[0]:.4f} rad, outside one turn "
                        "(0..2*pi)", f"the duty-cycle settings are off: {CONFIGURE_FIX}")
        elif all(p == 0.0 and v == 0.0 for p, v in samples):
            found = True
            rec.problem("absolute_encoders",
                        f"{c.label}: absolute encoder reads exactly 0 rad in all {len(samples)} "
                        "frames (unplugged?)",
                        "check the encoder's cable to the SPARK MAX's data port; if the module "
                        "really points at the encoder's zero, turn the wheel a little by hand "
                        "and run yor doctor again")
    rec.summary["absolute_encoder_rad"] = readings
    if not azimuths:
        rec.skipped("absolute_encoders", "no azimuth controller passed the earlier checks")
    elif not found and readings:
        rec.ok("absolute_encoders", f"{len(readings)} azimuth encoders read inside one turn")
    elif not found:
        rec.skipped("absolute_encoders", "no STATUS_5 (see status_frames)")
