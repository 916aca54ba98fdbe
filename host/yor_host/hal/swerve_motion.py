"""``yor swerve verify --motion``: move each of the base's eight motors a little, alone, and check
that the right encoder answers.

Plain ``yor swerve verify`` (:func:`yor_host.hal.swerve_tools.verify`) reads parameters and
statuses: it cannot see a motor wired to the wrong controller. This step, with the base **on
blocks** (every wheel off the floor), runs plain verify first (nothing moves unless it passes),
then, one controller at a time, in base.toml's module order, drive then azimuth:

1. listens ``BASELINE_S`` with nothing enabled: every controller's feedback encoder (a drive's
   STATUS_2 position in m, an azimuth's STATUS_5 absolute position in rad) must be fresh;
2. enables **only** that controller (the Secondary Heartbeat's bitfield names one CAN ID) and
   sends it a small open-loop duty cycle (``duty``, default 5 %, at most ``MAX_DUTY``) every
   control period, until any encoder moved by the target (drive 20 mm of wheel travel, azimuth
   10 degrees of module angle) or ``step_timeout_s`` (default 1 s, at most
   ``MAX_STEP_TIMEOUT_S``). Open loop on purpose: a position or velocity loop closed on an
   encoder that is not the motor's would push until the timeout;
3. holds duty 0 for ``NEUTRAL_S`` while still enabled (the motor stops on a neutral setpoint,
   never on a setpoint dropped mid-motion), then sends the heartbeat that enables nobody and
   listens ``SETTLE_S`` (the idle mode, BRAKE in base.toml, holds the motors);
4. compares every encoder with its baseline. The commanded controller's must have moved at least
   half the target, forward (positive duty = positive reading: for an azimuth that is what keeps
   its position loop stable); every other encoder must stay within ``STILL`` of its baseline.

A failure names the controller and what moved, e.g. ``FL drive (ID 1): commanded CAN ID 1 but
the motion appeared on ID 3's encoder (RR drive): drives of FL and RR swapped (each controller
moves the other's encoder: ...)``. On any exception (Ctrl-C, a bus error) the commanded controller
gets duty 0 and the heartbeat that enables nobody at once; the SPARKs also disable by themselves
when the heartbeat stops (~100 ms).

What the encoders cannot see: two identical controllers whose CAN IDs are swapped carry their
motor and its encoder with them, so commanding ID 1 moves ID 1's encoder, on the other module's
wheel. A drive that rolls the wheel backwards also reads forward (a brushless controller's
Inverted flips motor and encoder together). Only a look at the wheel tells those: ``progress``
announces each motion (``FL drive (ID 1): the front-left wheel rolls forward``) before it starts,
and with ``confirm`` (``--watch``) the builder answers after each one whether that wheel did; a
"no" where the encoders agreed is a problem naming the two likely causes, and two "no"s of the
same role name the pair whose CAN IDs are probably swapped.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Final

import can

from yor_host.core.clock import Clock, RealClock
from yor_host.core.errors import RefusedError
from yor_host.hal.spark import EncoderStatus, SparkBus, SparkController, heartbeat_message
from yor_host.hal.swerve_config import FEEDBACK_STATUS, Role, SwerveConfig
from yor_host.hal.swerve_tools import VerifyReport, verify
from yor_host.kinematics.se2 import wrap_angle

DEFAULT_DUTY: Final[float] = 0.05
MAX_DUTY: Final[float] = 0.2
DEFAULT_STEP_TIMEOUT_S: Final[float] = 1.0
MAX_STEP_TIMEOUT_S: Final[float] = 3.0
# What one step aims for, and what "still" means, in the encoder's converted units (m, rad).
TARGET: Final[dict[Role, float]] = {Role.DRIVE: 0.02, Role.AZIMUTH: math.radians(10.0)}
STILL: Final[dict[Role, float]] = {Role.DRIVE: 0.003, Role.AZIMUTH: math.radians(1.5)}
BASELINE_S: Final[float] = 0.05
NEUTRAL_S: Final[float] = 0.1
SETTLE_S: Final[float] = 0.2
WHERE: Final[dict[str, str]] = {"FL": "front-left", "FR": "front-right", "RR": "rear-right",
                                "RL": "rear-left"}
WHAT: Final[dict[Role, str]] = {Role.DRIVE: "wheel rolls forward",
                                Role.AZIMUTH: "module turns counter-clockwise (seen from above)"}
ASK: Final[dict[Role, tuple[str, str]]] = {
    Role.DRIVE: ("wheel", "roll forward"),
    Role.AZIMUTH: ("module", "turn counter-clockwise (seen from above)")}

Key = tuple[str, Role]


class MotionError(RefusedError):
    """An option outside its limit; the message names it."""


def check_options(duty: float, step_timeout_s: float) -> None:
    """Refuse a duty or a step timeout outside the limits (before anything is opened)."""
    if not (math.isfinite(duty) and 0.0 < duty <= MAX_DUTY):
        raise MotionError(f"--duty {duty!r}: must be > 0 and <= {MAX_DUTY} (a fraction of the "
                          "battery voltage; the motion check moves the base's motors)")
    if not (math.isfinite(step_timeout_s) and 0.0 < step_timeout_s <= MAX_STEP_TIMEOUT_S):
        raise MotionError(f"--step-timeout {step_timeout_s!r}: must be > 0 and <= "
                          f"{MAX_STEP_TIMEOUT_S} s")


def _unit(role: Role, value: float) -> str:
    return f"{value * 1000.0:+.1f} mm" if role is Role.DRIVE else (
        f"{math.degrees(value):+.1f} deg")


@dataclass
class MotionStep:
    """One controller moved alone: every encoder's change (``moved``, label -> m or rad)."""

    module: str
    role: Role
    device_id: int
    duty: float
    moved: dict[str, float] = field(default_factory=dict)
    peak_applied_output: float = 0.0
    elapsed_s: float = 0.0
    appeared_on: list[Key] = field(default_factory=list)  # same-role encoders that moved instead
    seen: bool | None = None  # the builder's answer with confirm (None: not asked)
    problems: list[str] = field(default_factory=list)

    @property
    def label(self) -> str:
        return f"{self.module} {self.role.value} (ID {self.device_id})"

    @property
    def ok(self) -> bool:
        return not self.problems

    def problem(self, text: str) -> None:
        self.problems.append(f"{self.label}: {text}")

    def line(self) -> str:
        if not self.ok:
            return "; ".join(self.problems)
        own = self.moved.get(self.label, 0.0)
        return (f"{self.label}: ok ({_unit(self.role, own)} in {self.elapsed_s:.2f} s at duty "
                f"{self.duty:.2f}; every other encoder still)")

    def to_dict(self) -> dict[str, Any]:
        return {"module": self.module, "role": self.role.value, "device_id": self.device_id,
                "ok": self.ok, "duty": self.duty, "elapsed_s": round(self.elapsed_s, 3),
                "peak_applied_output": round(self.peak_applied_output, 4),
                "moved": {k: round(v, 6) for k, v in self.moved.items()},
                "appeared_on": [f"{m} {r.value}" for m, r in self.appeared_on],
                "seen": self.seen,
                "problems": list(self.problems)}


@dataclass
class MotionReport:
    """Plain verify's report, then one step per controller (none when verify failed)."""

    static: VerifyReport | None
    steps: list[MotionStep] = field(default_factory=list)
    other_problems: list[str] = field(default_factory=list)
    duration_s: float = 0.0

    @property
    def problems(self) -> list[str]:
        static = [] if self.static is None else self.static.problems
        return static + [p for s in self.steps for p in s.problems] + list(self.other_problems)

    @property
    def ok(self) -> bool:
        return not self.problems

    def lines(self) -> list[str]:
        out = [] if self.static is None else self.static.lines()[:-1]
        out += [s.line() for s in self.steps] + list(self.other_problems)
        verdict = "passed" if self.ok else f"FAILED ({len(self.problems)} problem(s))"
        out.append(f"swerve verify --motion {verdict} in {self.duration_s:.2f} s")
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"action": "verify", "motion": True, "ok": self.ok,
                "duration_s": round(self.duration_s, 3), "problems": self.problems,
                "static": None if self.static is None else self.static.to_dict(),
                "steps": [s.to_dict() for s in self.steps]}


# -- the steps --------------------------------------------------------------------------------


class _Base:
    def __init__(self, sparks: SparkBus, cfg: SwerveConfig, clock: Clock,
                 period_s: float) -> None:
        self.sparks, self.cfg, self.clock, self.period_s = sparks, cfg, clock, period_s
        self.ctrls: dict[Key, SparkController] = {}
        for module, role, device in cfg.controllers():
            ctrl = sparks.controller(device)
            if ctrl is None:
                ctrl = SparkController(sparks, device, role.value, f"{module} {role.value}")
            self.ctrls[(module, role)] = ctrl
        self.feedback = {role: FEEDBACK_STATUS[cfg.controller(role).feedback_sensor]
                         for role in Role}

    def label(self, key: Key) -> str:
        return f"{key[0]} {key[1].value} (ID {self.ctrls[key].device_id})"

    def reading(self, key: Key) -> EncoderStatus | None:
        got = self.ctrls[key].status.frame(self.feedback[key[1]])
        return got if isinstance(got, EncoderStatus) else None

    def deltas(self, base: dict[Key, EncoderStatus]) -> dict[Key, float]:
        out = {}
        for key, b in base.items():
            now = self.reading(key)
            d = 0.0 if now is None else now.position - b.position
            out[key] = wrap_angle(d) if key[1] is Role.AZIMUTH else d
        return out

    def listen(self, seconds: float) -> None:
        end = self.clock.now() + seconds
        while True:
            self.sparks.service(self.clock.now())
            if self.clock.now() >= end:
                return
            self.clock.sleep(self.period_s)


def _step(b: _Base, key: Key, duty: float, timeout_s: float) -> MotionStep:
    module, role = key
    ctrl = b.ctrls[key]
    step = MotionStep(module, role, ctrl.device_id, duty)
    t0 = b.clock.now()
    b.listen(BASELINE_S)
    base: dict[Key, EncoderStatus] = {}
    for k in b.ctrls:
        r = b.reading(k)
        if r is None or r.arrival_s < t0:
            step.problem(f"not moved: no fresh {b.feedback[k[1]]} from {b.label(k)} to compare "
                         "against (run yor swerve verify)")
            return step
        base[k] = r
    enable = heartbeat_message([ctrl.device_id])
    go = ctrl.setpoint_message("duty_cycle", duty)
    neutral = ctrl.setpoint_message("duty_cycle", 0.0)
    start = b.clock.now()
    try:
        while True:
            now = b.clock.now()
            b.sparks.service(now)
            s0 = ctrl.status.status0
            if s0 is not None and s0.arrival_s > start:
                step.peak_applied_output = max(step.peak_applied_output,
                                               abs(s0.applied_output))
            d = b.deltas(base)
            if any(abs(v) >= TARGET[k[1]] for k, v in d.items()) or now - start >= timeout_s:
                break
            b.sparks.send(enable)
            b.sparks.send(go)
            b.clock.sleep(b.period_s)
        step.elapsed_s = b.clock.now() - start
        end = b.clock.now() + NEUTRAL_S  # stop on a neutral setpoint, still enabled
        while b.clock.now() < end:
            b.sparks.service(b.clock.now())
            b.sparks.send(enable)
            b.sparks.send(neutral)
            b.clock.sleep(b.period_s)
    except BaseException:
        b.sparks.send(neutral)
        b.sparks.send(heartbeat_message(()))
        raise
    b.sparks.send(heartbeat_message(()))
    b.listen(SETTLE_S)
    d = b.deltas(base)
    step.moved = {b.label(k): v for k, v in d.items()}
    _judge(b, step, key, d, timeout_s)
    return step


def _judge(b: _Base, step: MotionStep, key: Key, d: dict[Key, float], timeout_s: float) -> None:
    role = key[1]
    own, target = d[key], TARGET[role]
    others = {k: v for k, v in d.items() if k != key and abs(v) > STILL[k[1]]}
    if own >= 0.5 * target:
        if others:
            step.problem("moved as commanded, but so did " + ", ".join(
                f"{b.label(k)} {_unit(k[1], v)}" for k, v in others.items())
                + ": is the base on blocks with every wheel off the floor?")
        return
    if own <= -0.5 * target:
        fix = ("the absolute encoder counts against the motor, so the position loop would run "
               "away: set azimuth.absolute_encoder_inverted (or azimuth.inverted) in base.toml to "
               "match the module, then yor swerve configure" if role is Role.AZIMUTH else
               "the encoder counts against the commanded direction: check drive.inverted in "
               "base.toml and the controller's motor type")
        step.problem(f"moved the wrong way ({_unit(role, own)} for duty +{step.duty:.2f}): {fix}")
        return
    instead = [k for k, v in others.items() if k[1] is role and abs(v) >= 0.5 * TARGET[role]]
    if instead:
        step.appeared_on = instead
        return  # worded once every step has run (a pair is one swap)
    if others:
        step.problem(f"moved only {_unit(role, own)} while " + ", ".join(
            f"{b.label(k)} moved {_unit(k[1], v)}" for k, v in others.items())
            + ": crossed wiring between different roles, or the base is not on blocks")
        return
    if step.peak_applied_output == 0.0:
        step.problem(f"no motion and no applied output in {timeout_s:.2f} s: the controller "
                     "did not enable (an active fault, or locked to a roboRIO heartbeat: run yor "
                     "swerve verify)")
        return
    step.problem(f"no encoder moved ({_unit(role, own)}) in {timeout_s:.2f} s at duty "
                 f"{step.duty:.2f} (applied {step.peak_applied_output:.2f}): the motor is "
                 "unplugged, the encoder cable is loose, the mechanism is blocked, or the duty is "
                 "too low for its friction (try --duty 0.1)")


def _word_swaps(b: _Base, steps: list[MotionStep]) -> None:
    by_key = {(s.module, s.role): s for s in steps}
    for s in steps:
        if not s.appeared_on:
            continue
        key = (s.module, s.role)
        names = ", ".join(f"ID {b.ctrls[k].device_id}'s encoder ({k[0]} {k[1].value})"
                          for k in s.appeared_on)
        text = f"commanded CAN ID {s.device_id} but the motion appeared on {names}"
        other = s.appeared_on[0]
        back = by_key.get(other)
        what = "drives" if s.role is Role.DRIVE else "azimuths"
        if len(s.appeared_on) == 1 and back is not None and back.appeared_on == [key]:
            cables = ("motor or encoder cables" if s.role is Role.DRIVE
                      else "motor or absolute-encoder cables")
            text += (f": {what} of {s.module} and {other[0]} swapped (each controller moves the "
                     f"other's encoder: their {cables} are crossed; put them back so that each "
                     "controller drives the motor whose encoder it reads)")
        else:
            text += (f": its motor moves another module's encoder (crossed {what[:-1]} wiring; "
                     "each controller must drive the motor whose encoder it reads)")
        s.problem(text)


def plan(swerve_cfg: SwerveConfig, duty: float = DEFAULT_DUTY,
         step_timeout_s: float = DEFAULT_STEP_TIMEOUT_S) -> list[str]:
    """What :func:`verify_motion` would do, for the builder to read before ``--yes``."""
    check_options(duty, step_timeout_s)
    return [f"plain verify, then each of the {len(swerve_cfg.controllers())} motors alone: every "
            f"azimuth turns ~{math.degrees(TARGET[Role.AZIMUTH]):.0f} deg and every drive rolls "
            f"~{TARGET[Role.DRIVE] * 1000:.0f} mm at duty {duty:.2f} (at most "
            f"{step_timeout_s:.1f} s each)",
            "put the base on blocks with every wheel off the floor, and keep clear of the wheels",
            "nothing moved: run again with --yes to move the motors"]


def _watched(step: MotionStep, confirm: Callable[[str], bool]) -> None:
    where = WHERE.get(step.module, step.module)
    noun, verb = ASK[step.role]
    step.seen = confirm(f"{step.label}: did the {where} {noun} {verb}?")
    if not step.seen:
        cause = ("it rolled backwards (drive.inverted in base.toml)" if step.role is Role.DRIVE
                 else "it turned the other way (azimuth.inverted and "
                      "azimuth.absolute_encoder_inverted in base.toml)")
        step.problem(f"its encoder answered but the {where} {noun} did not {verb}: another "
                     f"module's {noun} moved (two "
                     "identical controllers with swapped CAN IDs: set each one's ID with REV "
                     f"Hardware Client) or {cause}")


def _pair_unseen(steps: list[MotionStep]) -> list[str]:
    out = []
    for role in Role:
        unseen = [s for s in steps if s.role is role and s.seen is False]
        if len(unseen) == 2:
            a, b = unseen
            out.append(f"{a.module} {role.value} (ID {a.device_id}) and {b.module} {role.value} "
                       f"(ID {b.device_id}): neither moved what was announced; their CAN IDs "
                       "are probably swapped")
    return out


def verify_motion(bus: can.BusABC | SparkBus, swerve_cfg: SwerveConfig, *,
                  clock: Clock | None = None, duty: float = DEFAULT_DUTY,
                  step_timeout_s: float = DEFAULT_STEP_TIMEOUT_S, verify_timeout_s: float = 2.0,
                  period_s: float | None = None,
                  progress: Callable[[str], None] | None = None,
                  confirm: Callable[[str], bool] | None = None) -> MotionReport:
    """Plain verify, then the motion steps (see the module docstring). The base must be on
    blocks; the caller has asked (``--yes``) and checked no supervisor holds the bus.
    ``confirm(question)``: asked after each step whose encoders agreed (the motors stopped);
    False = the builder did not see that wheel move that way."""
    check_options(duty, step_timeout_s)
    clk: Clock = clock if clock is not None else RealClock()
    say = progress or (lambda _s: None)
    sparks = bus if isinstance(bus, SparkBus) else SparkBus(bus)
    start = clk.now()
    static = verify(sparks, swerve_cfg, timeout_s=verify_timeout_s, clock=clk)
    report = MotionReport(static)
    if not static.ok:
        report.other_problems.append("nothing moved: plain verify failed (fix what it names "
                                     "first, then run verify --motion again)")
        report.duration_s = clk.now() - start
        return report
    b = _Base(sparks, swerve_cfg, clk,
              period_s if period_s is not None else 1.0 / swerve_cfg.bus.control_rate_hz)
    try:
        for module, role, _device in swerve_cfg.controllers():
            key = (module, role)
            say(f"{b.label(key)}: the {WHERE.get(module, module)} {WHAT[role]}")
            step = _step(b, key, duty, step_timeout_s)
            report.steps.append(step)
            if confirm is not None and step.ok and not step.appeared_on:
                _watched(step, confirm)
    finally:
        sparks.send(heartbeat_message(()))
    _word_swaps(b, report.steps)
    report.other_problems += _pair_unseen(report.steps)
    report.duration_s = clk.now() - start
    return report


__all__ = ["DEFAULT_DUTY", "DEFAULT_STEP_TIMEOUT_S", "MAX_DUTY", "MAX_STEP_TIMEOUT_S",
           "MotionError", "MotionReport", "MotionStep", "check_options", "plan", "verify_motion"]
