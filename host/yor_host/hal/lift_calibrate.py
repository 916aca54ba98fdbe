"""``yor lift calibrate``: the lift encoder's counts per mm, measured over the column's travel.

The firmware reports travel, not raw counts: ``travel_um = int((counts - zero) * 1e6 /
counts_per_m)`` with ``zero`` the count at the homed bottom end (``yor_lift_fw.control``). With
``counts_per_m`` at most 40000 one count is at least 25 um, so the truncation loses less than one
count and :func:`counts_from_travel` recovers the exact count from the reported travel and the
scale the firmware was running on.

The procedure (:func:`calibrate`), every command through the session's supervisor:

1. **Run to the top.** Home (the zero is the bottom end stop), then move to the top of the
   operating range (``operating_height_max_m``, the firmware's soft maximum) on the *run scale*
   (robot.toml's ``encoder_counts_per_mm`` unless given), with position moves at homing speed.
   Physically the column stops at ``soft_max * run_scale / true_scale``: below the soft maximum
   when the true scale is the higher, above it when the true scale is the lower. Above the
   travel explored since homing the firmware moves at homing speed and takes a stall at an end
   it did not expect as ``travel_mismatch`` (it stops and un-homes): when the true scale is so
   much lower that the column meets its top end stop first, the run refuses and names a run
   scale that will fit (:func:`top_end_refusal`).
2. **Measure.** The builder measures how far the carriage rose above the bottom end stop (a tape
   from the same mark at both ends). Because the run always ends at the same count (the soft
   maximum at the run scale), the top repeats: the measurement may be taken after one run and
   given to the next with ``--measured-mm``.
3. **Compute and check** (:func:`counts_per_mm`): counts / measured mm, refused (nothing
   written) unless the rise is at least ``MIN_RISE_MM`` and at most the column's stroke
   (``shoulder_height_max_m - shoulder_height_min_m``) + ``STROKE_MARGIN_MM``, and the result
   lies in the firmware's own range for the field, ``COUNTS_PER_MM_MIN``..``COUNTS_PER_MM_MAX``
   (0.5x..2x the column's design value, 20 counts/mm).
4. **Write** (:func:`counts_text`): a copy of robot.toml's text with only the ``[lift]``
   ``encoder_counts_per_mm`` line changed, validated by the loader, written to the robot's
   configuration directory (robot.toml there overrides the shipped copy), never site-packages.
5. **Verify** (:func:`verify`): a new session on the written file (the firmware confirms the new
   parameter hash), home again on the new scale, move to the middle of the operating range; the
   firmware's travel must be within the position tolerance of the target, and the builder's
   measured rise (when given) within ``VERIFY_TOLERANCE_MM`` of the expected rise.

The gain-tuning step (``yor lift step``, :func:`step_response`): one position step of the homed
lift, its telemetry recorded, and the numbers docs/lift_tuning.md reads: rise time against the
firmware's own trapezoidal reference, overshoot, settle time, steady-state error, peak speed and
peak duty.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from yor_lift_fw import params as fwparams

from yor_host.commands import LiftCommand
from yor_host.config import LiftConfig, RobotConfig
from yor_host.config.loader import load_config_text
from yor_host.core.clock import Clock
from yor_host.core.errors import YorError
from yor_host.hal.lift import LiftDriver, LiftError

# The firmware's bounds on counts_per_m (params.FIELDS), per mm.
COUNTS_PER_MM_MIN = fwparams.FIELDS[fwparams.INDEX["counts_per_m"]][3] / 1000.0
COUNTS_PER_MM_MAX = fwparams.FIELDS[fwparams.INDEX["counts_per_m"]][4] / 1000.0
MIN_RISE_MM = 100.0  # a 1 mm reading error is then at most 1 % of the scale
STROKE_MARGIN_MM = 10.0  # a measured rise beyond the stroke + this is a misreading
VERIFY_TOLERANCE_MM = 2.0  # the builder's tape against the expected rise after calibration
HOME_TIMEOUT_MARGIN_S = 5.0


class LiftCalibrationError(LiftError):
    """A calibration refused; the message names the check, its limit and what to do."""


class LiftSession(Protocol):
    """What calibration needs of a supervised lift session (``safety.session.SupervisedLift``
    is one): every command goes through its supervisor."""

    @property
    def driver(self) -> LiftDriver: ...

    @property
    def clock(self) -> Clock: ...

    def connect(self, timeout_s: float | None = None) -> None: ...

    def enable(self) -> None: ...

    def run(self, command: LiftCommand) -> None: ...

    def stop(self) -> None: ...

    def home(self, timeout_s: float | None = None) -> None: ...

    def spin(self, duration_s: float) -> None: ...

    def wait_until(self, pred: Callable[[], bool], timeout_s: float, what: str,
                   abort_when_stopped: bool = True) -> None: ...


OpenSession = Callable[[RobotConfig], LiftSession]


def counts_from_travel(travel_m: float, counts_per_m: float) -> int:
    """The encoder counts above the homed zero behind a reported travel (see the docstring)."""
    return round(round(travel_m * 1e6) * counts_per_m / 1e6)


def run_config(robot: RobotConfig, counts_per_mm: float | None = None) -> RobotConfig:
    """The configuration of the calibration run: ``counts_per_mm`` (default robot.toml's) and
    position moves at homing speed (with the true scale up to 2x lower the column then moves at
    most twice homing speed, still below the speed cap)."""
    lift = robot.lift
    scale = lift.encoder_counts_per_mm if counts_per_mm is None else counts_per_mm
    check_counts_per_mm(scale, "the run scale (--run-counts-per-mm)")
    run = dataclasses.replace(lift, encoder_counts_per_mm=scale,
                              cruise_speed_mm_s=lift.homing_speed_mm_s)
    return dataclasses.replace(robot, lift=run)


def check_counts_per_mm(value: float, what: str = "lift.encoder_counts_per_mm") -> None:
    if not (math.isfinite(value) and COUNTS_PER_MM_MIN <= value <= COUNTS_PER_MM_MAX):
        raise LiftCalibrationError(
            f"{what} = {value:g} counts/mm is outside the firmware's range "
            f"{COUNTS_PER_MM_MIN:g}..{COUNTS_PER_MM_MAX:g} counts/mm (0.5x..2x the column's "
            "20 counts/mm): check the encoder's wiring and the measurement")


@dataclass(frozen=True)
class TopReading:
    """Where the calibration run stopped: the counts above the homed zero, on which scale."""

    counts: int
    run_counts_per_mm: float
    travel_m: float  # as the firmware reported it, on the run scale
    target_travel_m: float


@dataclass
class Calibration:
    """The result of :func:`calibrate`; ``stage`` is how far it got."""

    top: TopReading | None = None
    measured_mm: float | None = None
    counts_per_mm: float | None = None
    previous_counts_per_mm: float | None = None
    written: str = ""
    stage: str = "run"  # run -> measure (waiting for the builder's rise) -> written -> verified
    verify_target_rise_mm: float | None = None
    verify_travel_mm: float | None = None
    verify_measured_mm: float | None = None
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems and self.stage in ("measure", "verified")

    def to_dict(self) -> dict[str, object]:
        top = self.top
        return {
            "ok": self.ok, "stage": self.stage, "problems": list(self.problems),
            "counts": top.counts if top else None,
            "run_counts_per_mm": top.run_counts_per_mm if top else None,
            "run_travel_mm": round(top.travel_m * 1000.0, 3) if top else None,
            "measured_mm": self.measured_mm,
            "counts_per_mm": (round(self.counts_per_mm, 4) if self.counts_per_mm is not None
                              else None),
            "previous_counts_per_mm": self.previous_counts_per_mm,
            "written": self.written,
            "verify_target_rise_mm": self.verify_target_rise_mm,
            "verify_travel_mm": self.verify_travel_mm,
            "verify_measured_mm": self.verify_measured_mm,
        }

    def lines(self) -> list[str]:
        out: list[str] = []
        top = self.top
        if top is not None:
            out.append(f"top of the run: {top.counts} counts above the homed bottom "
                       f"({top.travel_m * 1000:.2f} mm at {top.run_counts_per_mm:g} counts/mm)")
        if self.stage == "measure":
            out.append("nothing written: measure how far the carriage rose above the bottom end "
                       "stop and run again with --measured-mm MM (the run ends at the same "
                       "place each time)")
        if self.counts_per_mm is not None:
            out.append(f"counts per mm: {self.counts_per_mm:.4f} (was "
                       f"{self.previous_counts_per_mm:g}) from a measured rise of "
                       f"{self.measured_mm:g} mm")
        if self.written:
            out.append(f"written: {self.written}")
        if self.verify_target_rise_mm is not None:
            seen = (f"{self.verify_travel_mm:.2f} mm" if self.verify_travel_mm is not None
                    else "no reading")
            tape = (f", measured {self.verify_measured_mm:g} mm"
                    if self.verify_measured_mm is not None
                    else ": check it with the tape (it should rise "
                         f"{self.verify_target_rise_mm:.1f} mm above the bottom end)")
            out.append(f"verify: moved to a rise of {self.verify_target_rise_mm:.1f} mm, the "
                       f"firmware reports {seen}{tape}")
        if self.stage == "verified" and not self.problems:
            out.append("verified: the firmware homed and moved on the new scale"
                       + (" and the tape agrees" if self.verify_measured_mm is not None
                          else "; the tape check above is yours"))
        out.extend(f"problem: {p}" for p in self.problems)
        return out


def _wait_homed(session: LiftSession, lift: LiftConfig) -> None:
    """Home (waiting for this homing, also on a lift homed before) with ``lift``'s timeout: the
    scale homed on may differ from the session's."""
    session.home(lift.travel_m / lift.homing_speed_mps * 1.5 + HOME_TIMEOUT_MARGIN_S)
    session.stop()
    session.spin(0.05)


def _move(session: LiftSession, lift: LiftConfig, height_m: float, what: str) -> None:
    drv = session.driver
    session.run(LiftCommand.move_to(height_m))
    start = session.clock.now()
    tel = drv.telemetry
    dist = abs(height_m - tel.height_m) if tel is not None else lift.travel_m
    # Unexplored travel is entered at homing speed; the run's moves are at homing speed anyway.
    timeout = dist / lift.homing_speed_mps * 1.5 + HOME_TIMEOUT_MARGIN_S
    target = lift.height_to_travel_m(height_m)

    def there() -> bool:
        t = drv.telemetry
        return (t is not None and t.stamp_s > start and t.state == "idle" and t.at_target
                and abs(t.travel_m - target) <= lift.position_tolerance_m + 1e-9)

    session.wait_until(there, timeout, what)
    session.stop()
    session.spin(0.05)


def top_end_refusal(counts: int, lift: LiftConfig) -> str:
    """The run met the column's top end before the soft maximum: the true scale is lower than
    the run's; the counts at the end stop over the stroke estimate it."""
    stroke_mm = lift.travel_m * 1000.0
    estimate = counts / stroke_mm
    suggest = max(COUNTS_PER_MM_MIN, math.floor(estimate * 0.95 * 10) / 10)
    return (f"the column met its top end at {counts} counts, short of the soft maximum at "
            f"{lift.encoder_counts_per_mm:g} counts/mm (lift.operating_height_max_m = "
            f"{lift.operating_height_max_m}): the true scale is lower, about {estimate:.1f} "
            f"counts/mm over the {stroke_mm:.0f} mm stroke; nothing written. Clear the fault "
            f"(yor lift clear) and run again with --run-counts-per-mm {suggest:g}")


def run_to_top(session: LiftSession, lift: LiftConfig) -> TopReading:
    """Home, then move to the top of the operating range on the run scale (``lift``'s)."""
    drv = session.driver
    session.connect()
    session.enable()
    _wait_homed(session, lift)
    try:
        _move(session, lift, lift.operating_height_max_m, "the top of the calibration run")
    except LiftError:
        tel = drv.telemetry
        if tel is not None and "travel_mismatch" in tel.faults:
            raise LiftCalibrationError(top_end_refusal(
                counts_from_travel(tel.travel_m, lift.encoder_counts_per_m), lift)) from None
        raise
    tel = drv.telemetry
    assert tel is not None  # _move returned on a fresh status
    return TopReading(counts=counts_from_travel(tel.travel_m, lift.encoder_counts_per_m),
                      run_counts_per_mm=lift.encoder_counts_per_mm, travel_m=tel.travel_m,
                      target_travel_m=lift.operating_travel_max_m)


def counts_per_mm(top: TopReading, measured_mm: float, lift: LiftConfig) -> float:
    """Counts per mm from the run's counts and the builder's measured rise, checked (see the
    module docstring, step 3)."""
    stroke_mm = lift.travel_m * 1000.0
    if not math.isfinite(measured_mm) or measured_mm < MIN_RISE_MM:
        raise LiftCalibrationError(
            f"measured rise --measured-mm = {measured_mm:g} mm is below {MIN_RISE_MM:g} mm: "
            "measure the carriage's rise from the bottom end stop to the top of the run, in mm")
    if measured_mm > stroke_mm + STROKE_MARGIN_MM:
        raise LiftCalibrationError(
            f"measured rise --measured-mm = {measured_mm:g} mm exceeds the column's stroke "
            f"{stroke_mm:g} mm + {STROKE_MARGIN_MM:g} mm (lift.shoulder_height_max_m - "
            "shoulder_height_min_m): measure from the bottom end stop, in mm")
    value = top.counts / measured_mm
    check_counts_per_mm(value, f"the measured scale ({top.counts} counts / {measured_mm:g} mm)")
    return value


_TABLE = re.compile(r"^\s*\[(?P<name>[^\]]+)\]\s*(#.*)?$")
_LINE = re.compile(r"^(?P<head>\s*encoder_counts_per_mm\s*=\s*)(?P<value>[^#\n]*?)"
                   r"(?P<tail>\s*(#.*)?)$")


def counts_text(text: str, value: float, source: str = "robot.toml") -> str:
    """robot.toml's text with ``[lift] encoder_counts_per_mm`` set to ``value``; every other
    line unchanged. The result is validated (it must load)."""
    lines = text.splitlines(keepends=True)
    table = ""
    done = False
    for i, line in enumerate(lines):
        bare = line.rstrip("\n")
        t = _TABLE.match(bare)
        if t:
            table = t.group("name").strip()
            continue
        m = _LINE.match(bare)
        if m and table == "lift":
            nl = "\n" if line.endswith("\n") else ""
            lines[i] = f"{m.group('head')}{value:.4f}{m.group('tail')}{nl}"
            done = True
    if not done:
        raise LiftCalibrationError(f"{source}: no encoder_counts_per_mm line in its [lift] table")
    new = "".join(lines)
    load_config_text(new, source)  # refuses anything the loader refuses
    return new


def verify(session: LiftSession, lift: LiftConfig, measure_rise_mm: Callable[[float],
           float | None] | None, cal: Calibration) -> None:
    """Home on the written scale, move to the middle of the operating range, compare (module
    docstring, step 5); problems go into ``cal.problems``."""
    drv = session.driver
    session.connect()  # the handshake confirms the new parameter hash
    session.enable()
    _wait_homed(session, lift)
    height = round((lift.operating_height_min_m + lift.operating_height_max_m) / 2.0, 4)
    rise_mm = lift.height_to_travel_m(height) * 1000.0
    cal.verify_target_rise_mm = round(rise_mm, 3)
    _move(session, lift, height, "the verification height")
    tel = drv.telemetry
    assert tel is not None
    cal.verify_travel_mm = round(tel.travel_m * 1000.0, 3)
    tol_mm = lift.position_tolerance_mm
    if abs(cal.verify_travel_mm - rise_mm) > tol_mm + 1e-6:
        cal.problems.append(f"the firmware reports {cal.verify_travel_mm:.3f} mm at a target of "
                            f"{rise_mm:.3f} mm (lift.position_tolerance_mm = {tol_mm:g})")
    measured = measure_rise_mm(rise_mm) if measure_rise_mm is not None else None
    if measured is not None:
        cal.verify_measured_mm = measured
        if not abs(measured - rise_mm) <= VERIFY_TOLERANCE_MM:
            cal.problems.append(
                f"measured rise {measured:g} mm after calibration, expected {rise_mm:.1f} mm "
                f"(limit +-{VERIFY_TOLERANCE_MM:g} mm): measure again from the same mark, or "
                "calibrate again")


def calibrate(open_session: OpenSession, robot: RobotConfig, source_text: str, source: str,
              out: Path, measure_top_mm: Callable[[TopReading], float | None],
              measure_rise_mm: Callable[[float], float | None] | None = None,
              run_counts_per_mm: float | None = None) -> Calibration:
    """The whole procedure (module docstring). ``measure_top_mm`` gives the builder's measured
    rise at the top of the run (None: stop there, nothing written, ``stage`` "measure");
    ``measure_rise_mm(expected_mm)`` the measured rise at the verification height (None: not
    measured). ``source_text`` is robot.toml's text (``source`` names it), rewritten to ``out``."""
    cal = Calibration(previous_counts_per_mm=robot.lift.encoder_counts_per_mm)
    run = run_config(robot, run_counts_per_mm)
    if run.lift.encoder_counts_per_mm < robot.lift.encoder_counts_per_mm:
        # Homing from high up on a scale below the true one would measure a descent longer than
        # the column (homing_not_bottom): home on robot.toml's scale first (the firmware keeps
        # its zero, in counts, across parameter sets), then on the run's from the bottom.
        home_on = run_config(robot)
        session = open_session(home_on)
        try:
            session.connect()
            session.enable()
            _wait_homed(session, home_on.lift)
        finally:
            _close(session)
    session = open_session(run)
    try:
        cal.top = run_to_top(session, run.lift)
    finally:
        _close(session)
    measured = measure_top_mm(cal.top)
    if measured is None:
        cal.stage = "measure"
        return cal
    cal.measured_mm = measured
    cal.counts_per_mm = counts_per_mm(cal.top, measured, run.lift)
    text = counts_text(source_text, cal.counts_per_mm, source)
    new_robot = load_config_text(text, source)
    # The run's own settings (the port given with --port) carry over; only the scale is new.
    new_robot = dataclasses.replace(new_robot, lift=dataclasses.replace(
        robot.lift, encoder_counts_per_mm=new_robot.lift.encoder_counts_per_mm))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    cal.written = str(out)
    cal.stage = "written"
    session = open_session(new_robot)
    try:
        verify(session, new_robot.lift, measure_rise_mm, cal)
    except YorError as e:
        cal.problems.append(f"verify failed: {e}")
    else:
        cal.stage = "verified"
    finally:
        _close(session)
    return cal


# -- the gain-tuning step ------------------------------------------------------------------------


@dataclass(frozen=True)
class StepSample:
    t_s: float
    travel_m: float
    velocity_mps: float
    duty: float


@dataclass(frozen=True)
class StepResponse:
    """A position step's response, from the firmware's telemetry (the encoder): the numbers
    docs/lift_tuning.md reads. Times from the command; distances in mm."""

    start_height_m: float
    target_height_m: float
    step_mm: float
    rise_time_s: float | None  # 10 % -> 90 % of the step (None: never reached 90 %)
    profile_rise_time_s: float  # the same for the firmware's trapezoidal reference itself
    overshoot_mm: float  # beyond the target, in the step's direction
    settle_time_s: float | None  # the last time outside +-position tolerance (None: never in)
    steady_state_error_mm: float  # mean travel - target over the hold after the move
    peak_speed_mm_s: float
    peak_duty: float  # near 1.0: the loop ran out of authority (lower accel or cruise speed)
    samples: int
    # Homed and the whole operating range explored since: else, above the travel explored since
    # homing, the firmware moves at homing speed, slower than the reference (cruise speed).
    travel_verified: bool = True

    def to_dict(self) -> dict[str, object]:
        return {k: (round(v, 4) if isinstance(v, float) else v)
                for k, v in dataclasses.asdict(self).items()}

    def line(self) -> str:
        rise = f"{self.rise_time_s:.2f} s" if self.rise_time_s is not None else "never 90 %"
        settle = (f"{self.settle_time_s:.2f} s" if self.settle_time_s is not None
                  else "never within tolerance")
        return (f"step {self.start_height_m:.3f} -> {self.target_height_m:.3f} m "
                f"({self.step_mm:+.1f} mm): rise {rise} (reference "
                f"{self.profile_rise_time_s:.2f} s), overshoot {self.overshoot_mm:.2f} mm, "
                f"settled {settle}, steady-state error {self.steady_state_error_mm:+.3f} mm, "
                f"peak {self.peak_speed_mm_s:.1f} mm/s, peak duty {self.peak_duty:.2f}"
                + ("" if self.travel_verified else
                   "; travel not verified since homing: above the travel explored the firmware "
                   "moves at homing speed (move to the top once first)"))


def profile_time_s(x_m: float, d_m: float, v_mps: float, a_mps2: float) -> float:
    """When the firmware's trapezoidal reference (cruise ``v``, acceleration ``a``) over a move
    of ``d`` has covered ``x`` (0 <= x <= d), from its start at rest."""
    if d_m * a_mps2 >= v_mps * v_mps:  # reaches cruise speed
        da = v_mps * v_mps / (2.0 * a_mps2)
        total = d_m / v_mps + v_mps / a_mps2
    else:  # a triangle
        da = d_m / 2.0
        total = 2.0 * math.sqrt(d_m / a_mps2)
    if x_m <= da:
        return math.sqrt(2.0 * x_m / a_mps2)
    if x_m >= d_m - da:
        return total - math.sqrt(2.0 * max(0.0, d_m - x_m) / a_mps2)
    return math.sqrt(2.0 * da / a_mps2) + (x_m - da) / v_mps


def step_metrics(samples: list[StepSample], t0_s: float, start_m: float, target_m: float,
                 tolerance_m: float, hold_from_s: float) -> tuple[float | None, float,
                                                                  float | None, float]:
    """(rise time, overshoot [m], settle time, steady-state error [m]) of ``samples`` for a
    step from ``start_m`` to ``target_m`` commanded at ``t0_s``; the steady state is the mean
    over the samples from ``hold_from_s`` on."""
    step = target_m - start_m
    sign = 1.0 if step >= 0 else -1.0
    t10 = t90 = None
    for s in samples:
        done = (s.travel_m - start_m) * sign
        if t10 is None and done >= 0.1 * abs(step):
            t10 = s.t_s
        if t90 is None and done >= 0.9 * abs(step):
            t90 = s.t_s
    rise = t90 - t10 if t10 is not None and t90 is not None else None
    overshoot = max([(s.travel_m - target_m) * sign for s in samples] + [0.0])
    outside = [s.t_s for s in samples if abs(s.travel_m - target_m) > tolerance_m + 1e-9]
    settle: float | None = (outside[-1] - t0_s) if outside else 0.0
    if samples and outside and outside[-1] == samples[-1].t_s:
        settle = None
    hold = [s.travel_m - target_m for s in samples if s.t_s >= hold_from_s]
    sse = sum(hold) / len(hold) if hold else math.nan
    return rise, overshoot, settle, sse


def step_response(session: LiftSession, lift: LiftConfig, height_m: float,
                  hold_s: float = 0.5) -> StepResponse:
    """Move the homed lift to ``height_m`` through the session, record its telemetry until it
    settles and for ``hold_s`` after, and compute the response (:class:`StepResponse`)."""
    drv = session.driver
    tel = drv.telemetry
    if tel is None or not tel.homed:
        raise LiftError("the lift is not homed: yor lift home first")
    start = tel.travel_m
    target = lift.height_to_travel_m(height_m)
    samples: list[StepSample] = []
    last = [tel.stamp_s]

    def record() -> None:
        t = drv.telemetry
        if t is not None and t.stamp_s > last[0]:
            last[0] = t.stamp_s
            samples.append(StepSample(t.stamp_s, t.travel_m, t.velocity_mps, t.duty))

    t0 = session.clock.now()
    session.run(LiftCommand.move_to(height_m))
    timeout = abs(target - start) / lift.homing_speed_mps * 1.5 + HOME_TIMEOUT_MARGIN_S

    def settled() -> bool:
        record()
        t = drv.telemetry
        return (t is not None and t.stamp_s > t0 and t.state == "idle" and t.at_target
                and abs(t.travel_m - target) <= lift.position_tolerance_m + 1e-9)

    session.wait_until(settled, timeout, f"the lift to reach {height_m:.3f} m")
    session.stop()
    hold_from = session.clock.now()

    def held() -> bool:
        record()
        return session.clock.now() >= hold_from + hold_s

    session.wait_until(held, hold_s + 1.0, "the hold after the step")
    rise, overshoot, settle, sse = step_metrics(samples, t0, start, target,
                                                lift.position_tolerance_m, hold_from)
    d = abs(target - start)
    v = lift.cruise_speed_mps
    profile_rise = (profile_time_s(0.9 * d, d, v, lift.accel_mps2)
                    - profile_time_s(0.1 * d, d, v, lift.accel_mps2))
    return StepResponse(
        start_height_m=lift.travel_to_height_m(start), target_height_m=height_m,
        step_mm=(target - start) * 1000.0, rise_time_s=rise, profile_rise_time_s=profile_rise,
        overshoot_mm=overshoot * 1000.0,
        settle_time_s=settle, steady_state_error_mm=sse * 1000.0,
        peak_speed_mm_s=max([abs(s.velocity_mps) for s in samples] + [0.0]) * 1000.0,
        peak_duty=max([abs(s.duty) for s in samples] + [0.0]), samples=len(samples),
        travel_verified=tel.travel_verified)


def _close(session: LiftSession) -> None:
    session.stop()
    try:
        session.spin(0.05)  # the supervisor sends the lift's stop
    except YorError:
        pass
    session.driver.stop(session.clock.now())
    session.driver.close()


__all__ = [
    "COUNTS_PER_MM_MAX",
    "COUNTS_PER_MM_MIN",
    "MIN_RISE_MM",
    "STROKE_MARGIN_MM",
    "VERIFY_TOLERANCE_MM",
    "Calibration",
    "LiftCalibrationError",
    "LiftSession",
    "StepResponse",
    "StepSample",
    "TopReading",
    "calibrate",
    "counts_from_travel",
    "counts_per_mm",
    "counts_text",
    "profile_time_s",
    "run_config",
    "run_to_top",
    "step_metrics",
    "step_response",
    "top_end_refusal",
    "verify",
]
