"""``yor faults`` for the arms: every arm fault in lock-step simulation, measured.

One trial: build an :class:`ArmTrialSim` (a :class:`hil_sim.arms_demo.ArmsSim` whose host
drivers send through a :class:`hil_sim.faults.TapBus`, the left one over a
:class:`hil_sim.faults.FaultyBus`; the left emulated PiPER publishes through a second FaultyBus
so it can be muted), bring both arms up, stream a joint target to the left arm (teleop,
re-submitted every tick), inject the fault mid-motion, watch it for ``FAULT_HOLD_S``, clear it,
watch ``WATCH_AFTER_CLEAR_S`` with the operator still streaming the target (a latched fault must
not resume by itself), reset and enable, stream a second target and check that the arm moves.
Figures, from injection:

- detection: the supervisor leaves ENABLED or its output is a stop. ``host_killed`` has no
  detection: no host is left, and the PiPER has no link watchdog (it keeps applying its newest
  MIT command per joint); the column stays empty and the trial is judged on what the arm does;
- stop: an arm's stop is a hold (stiffness + gravity), so "stopped" means the world's true joint
  speeds stay below ``REST_RADPS`` (0.02 rad/s) for ``REST_FOR_S`` (a spring's turning point,
  where the speed passes through zero as the arm swings back to its hold, is not a rest); once
  stopped, a joint speed above ``MOVED_RADPS`` while the fault lasts is "moved while faulted" and
  the EE's distance from where it came to rest is its creep;
- drift: the distance of the world's true EE site (relative to the top of the lift) from where it
  was at the injection, max over the fault window and at its end (settled);
- motor off: not applicable (the arm must never go limp): the column stays empty;
- unsafe frames: see :class:`ArmTap` (every frame the host sent, decoded with the PiPER frame
  codec, judged before the fault layer so a frame the fault layer dropped still counts).

Expectations: ``hold`` (trips, holds with bounded drift, latched), ``either`` (frame loss: may
trip, and if it does it must hold and stay latched; otherwise the motion goes on without an
unsafe frame), ``device_hold`` (the host is gone: the arm must hold on its own).
"""

from __future__ import annotations

import functools
import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import can
import numpy as np

from hil_sim.arms_demo import ArmsSim
from hil_sim.fault_matrix import MatrixFault, Row, Trial, run_faults
from hil_sim.faults import FaultyBus, TapBus
from yor_host.commands import ArmCommand, Source
from yor_host.config import RobotConfig
from yor_host.core.errors import CommandError
from yor_host.hal import piper_frames as pf
from yor_host.safety.supervisor import Output, State, SupervisorError

SIDE: Literal["left"] = "left"  # the arm the faults are injected on
SUBSYSTEM = f"arm_{SIDE}"
# The motion before the fault and the one after recovery (reachable, collision-free).
TARGET_A = (0.0, 1.2, -1.0, 0.0, 0.3, 0.0)
TARGET_B = (0.4, 1.6, -1.4, 0.2, -0.2, 0.3)
MOVE_S = 0.1  # streaming TARGET_A before the fault (+ a seeded 0..0.15 s): mid-motion (~0.45 s)
MIN_SPEED_AT_FAULT_RADPS = 0.1
FAULT_HOLD_S = 1.0
MAX_EXTRA_HOLD_S = 1.0  # after a late trip the fault stays on until the hold (at most this)
WATCH_AFTER_CLEAR_S = 0.5
RECOVERY_S = 0.8
RESTART_SETTLE_S = 0.2  # a restarted host: feedback (low-speed enable bits at 10 Hz) first
REST_RADPS = 0.02
REST_FOR_S = 0.05  # ten 200 Hz ticks below REST_RADPS: at rest, not a turning point
MOVED_RADPS = 0.1  # hysteresis over REST_RADPS
RESUMED_MM = 5.0  # EE displacement after the clear that counts as "resumed"
RECOVERED_MM = 20.0  # EE displacement in RECOVERY_S that counts as "moves again"
HOLD_DRIFT_MAX_MM = 40.0  # a hold's max EE drift from the pose at the fault (measured <= 30)
Q_TOL_RAD = 1e-3  # MIT q field resolution is 0.38 mrad


@dataclass(frozen=True)
class ArmFault(MatrixFault):
    """One arm fault: ``kind`` (what :func:`_apply` does), its parameters and its expectation."""

    EXPECTS: ClassVar[tuple[str, ...]] = ("hold", "either", "device_hold")

    expect: str = "hold"


ARM_FAULTS: tuple[ArmFault, ...] = (
    ArmFault("feedback_loss", "mute",
             "the left PiPER stops publishing (it still obeys): feedback stale -> latched -> "
             "the host holds the last pose it measured (it cannot recompute gravity)"),
    ArmFault("error_status", "status",
             "the left PiPER reports an error status (COLLISION) in 0x2A1: the driver reports "
             "it -> latched -> hold", params={"code": int(pf.ArmStatus.COLLISION)}),
    ArmFault("frame_loss", "can",
             "30 % of frames lost in both directions for 1 s on the host side: may trip "
             "(feedback ages out -> latched hold); must never be unsafe", expect="either",
             params={"tx": {"loss_prob": 0.3}, "rx": {"loss_prob": 0.3}}),
    ArmFault("host_killed", "host_killed",
             "the host process dies (nothing more is sent): the PiPER keeps its newest MIT "
             "command (no zero torque, no disable); the restarted host starts DISABLED, "
             "holding", expect="device_hold"),
    ArmFault("estop_software", "estop_sw",
             "a software e-stop request: every arm ESTOPPED -> hold (never disable)"),
)
ARM_FAULTS_BY_NAME = {f.name: f for f in ARM_FAULTS}


# -- the frames the host sends -------------------------------------------------------------------


class ArmTap:
    """Judges every frame a host driver sends to a PiPER.

    Unsafe: an MIT frame with kp = 0, kd = 0 and tau_ff = 0 (zero torque on that joint), an MIT
    frame with q_ref outside the joint limits, a 0x471 disable (no trial parks the arm, and the
    only disable the host ever sends is a verified park's: ``ArmCommand.disable_parked``), a
    0x150 e-stop (the PiPER's e-stop is a damped fall, not a hold) and any frame the codec cannot
    decode. The 0x471 enable
    and 0x151 mode frames of the bring-up are fine.
    """

    def __init__(self, side: str, clock: Callable[[], float], state: Callable[[], str],
                 q_min: tuple[float, ...], q_max: tuple[float, ...]) -> None:
        self.side = side
        self.clock = clock
        self.state = state
        self.q_min = q_min
        self.q_max = q_max
        self.violations: list[str] = []
        self.frames = 0
        self.mit_frames = 0
        kp, kd, tau = (pf.MIT_FIELDS[k] for k in ("kp", "kd", "tau"))
        # A field "is zero" when it decodes within one step of 0 (the codec truncates).
        self._zero = {"kp": kp.resolution, "kd": kd.resolution, "tau": tau.resolution}

    def record(self, msg: can.Message) -> None:
        self.frames += 1
        t, st = self.clock(), self.state()
        where = f"{self.side} arm, {st}, at {t:.3f} s"
        try:
            cmd = pf.decode_command(msg.arbitration_id, bytes(msg.data))
        except pf.PiperFrameError as e:
            self.violations.append(f"undecodable frame {msg.arbitration_id:#05x}: {e} ({where})")
            return
        if isinstance(cmd, pf.MitJointCommand):
            self.mit_frames += 1
            z = self._zero
            if abs(cmd.kp) < z["kp"] and abs(cmd.kd) < z["kd"] and abs(cmd.tau) < z["tau"]:
                self.violations.append(f"zero-torque MIT frame on joint {cmd.joint} ({where})")
            i = cmd.joint - 1
            if not self.q_min[i] - Q_TOL_RAD <= cmd.q <= self.q_max[i] + Q_TOL_RAD:
                self.violations.append(
                    f"joint {cmd.joint} q_ref {cmd.q:.4f} rad outside [{self.q_min[i]:.4f}, "
                    f"{self.q_max[i]:.4f}] ({where})")
        elif isinstance(cmd, pf.EnableCommand):
            if not cmd.enable:
                self.violations.append(f"0x471 disable of motor {cmd.motor} ({where})")
        elif isinstance(cmd, pf.MotionCtrl1):
            if cmd.estop == pf.EStop.STOP:
                self.violations.append(f"0x150 e-stop (a damped fall) ({where})")


# -- the simulated arms with a faultable host side -----------------------------------------------


class ArmTrialSim(ArmsSim):
    """An ArmsSim with tapped host buses, a FaultyBus under the left host driver and a mutable
    left PiPER (a FaultyBus on its side: ``mute()`` drops everything it publishes).

    ``host_alive`` False: the host is not stepped at all (only the PiPERs and the world run).
    :meth:`restart_host` builds fresh drivers, subsystems and a supervisor (a restarted process:
    DISABLED, holding, no state carried over) on the same buses.
    """

    def __init__(self, cfg: RobotConfig, seed: int = 0) -> None:
        super().__init__(cfg)
        self.host_alive = True
        self.command: dict[str, ArmCommand] = {}
        self.last_output: Output | None = None
        self.refused: list[str] = []
        self.raw_host = {side: pair[1] for side, pair in self.buses.items()}
        self.faulty = FaultyBus(self.raw_host[SIDE], seed=seed, clock=lambda: self.t,
                                own_inner=False)
        self.device_faulty = FaultyBus(self.buses[SIDE][0], seed=f"dev-{seed}",
                                       clock=lambda: self.t, own_inner=False)
        self.arms[SIDE].bus = self.device_faulty
        self.taps: dict[str, ArmTap] = {}
        self.tap_buses: dict[str, TapBus] = {}
        for side in ("left", "right"):
            tap = ArmTap(side, lambda: self.t, functools.partial(self._state, side),
                         self.limits.q_min, self.limits.q_max)
            inner: can.BusABC = self.faulty if side == SIDE else self.raw_host[side]
            self.taps[side] = tap
            self.tap_buses[side] = TapBus(inner, tap.record)
            self.drivers[side].bus = self.tap_buses[side]

    def _state(self, side: str) -> str:
        sup = getattr(self, "sup", None)
        return sup.state(f"arm_{side}").value if sup is not None else State.DISABLED.value

    def _build_host_on_taps(self) -> None:
        """Drivers, controllers, subsystems and supervisor as ArmsSim builds them, on the
        tapped buses."""
        self._build_host(dict(self.tap_buses))

    def restart_host(self) -> None:
        """A new host process: fresh sockets (nothing old queued), drivers and supervisor."""
        for raw in self.raw_host.values():
            while raw.recv(0) is not None:
                pass
        self._build_host_on_taps()

    def close(self) -> None:
        for b in (*self.tap_buses.values(), self.faulty, self.device_faulty):
            b.shutdown()
        super().close()

    def tick(self, commands: dict[str, ArmCommand] | None = None) -> None:
        self.t += self.period
        self.arms.step(self.t)
        if self.host_alive:
            for d in self.drivers.values():
                d.service(self.t)
            for side, cmd in (commands if commands is not None else self.command).items():
                try:
                    self.sup.submit(Source.TELEOP, f"arm_{side}", cmd, self.t)
                except CommandError as e:
                    self.refused.append(str(e))
            self.last_output = self.sup.step(self.t)[SUBSYSTEM]
        self.watch_ground_truth()

    def spin(self, seconds: float, each: Callable[[], None] | None = None) -> None:
        for _ in range(round(seconds / self.period)):
            self.tick()
            if each is not None:
                each()

    # -- ground truth -------------------------------------------------------------------------
    def speed(self) -> float:
        return float(np.max(np.abs(self.world.qd(SIDE))))

    def ee(self) -> np.ndarray:
        return self.ee_true(SIDE)[0]


# -- trials ------------------------------------------------------------------------------------


@dataclass
class ArmTrial(Trial):
    expect: str = "hold"
    tripped: bool = False
    speed_at_fault_radps: float = 0.0
    max_drift_mm: float = 0.0  # EE from its pose at the injection, whole fault window
    settled_drift_mm: float = 0.0  # the same at the end of the fault window
    creep_mm: float = 0.0  # EE from its pose when it stopped, max while the fault lasts
    resumed_mm: float = 0.0
    recovered_mm: float = 0.0
    limits_exceeded: bool = False
    restarted_host: bool = False
    host_mit_frames: int = 0


@dataclass
class ArmRow(Row):
    expect: str = "hold"

    @property
    def ok(self) -> bool:
        return all(_trial_ok(t, self.expect) for t in self.trials if isinstance(t, ArmTrial))

    def _arm_trials(self) -> list[ArmTrial]:
        return [t for t in self.trials if isinstance(t, ArmTrial)]

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        ts = self._arm_trials()
        d.update({
            "expect": self.expect,
            "tripped_trials": sum(1 for t in ts if t.tripped),
            "max_drift_mm": round(max((t.max_drift_mm for t in ts), default=0.0), 2),
            "settled_drift_mm": round(max((t.settled_drift_mm for t in ts), default=0.0), 2),
            "creep_mm": round(max((t.creep_mm for t in ts), default=0.0), 2),
            "speed_at_fault_radps": round(min((t.speed_at_fault_radps for t in ts),
                                              default=0.0), 3),
            "resumed_max_mm": round(max((t.resumed_mm for t in ts), default=0.0), 2),
            "limits_exceeded": any(t.limits_exceeded for t in ts),
        })
        return d


def _trial_ok(t: ArmTrial, expect: str) -> bool:
    if t.error or t.unsafe or not t.recovered or t.limits_exceeded:
        return False
    held = (t.stopped_s is not None and not t.moved_while_faulted
            and t.max_drift_mm <= HOLD_DRIFT_MAX_MM and not (t.latched and t.resumed_without_reset))
    if expect == "hold":
        return t.tripped and t.latched and held
    if expect == "device_hold":
        return held
    return (t.tripped and held) or not t.tripped  # either


def _apply(sim: ArmTrialSim, fault: ArmFault) -> None:
    k, p = fault.kind, fault.params
    if k == "mute":
        sim.device_faulty.tx.loss_prob = 1.0
    elif k == "status":
        sim.arms[SIDE].inject_status(int(p["code"]))
    elif k == "can":
        sim.faulty.set_faults(tx=p.get("tx"), rx=p.get("rx"))
    elif k == "host_killed":
        sim.host_alive = False
    elif k == "estop_sw":
        sim.sup.request_estop("fault matrix", sim.t)
    else:
        raise ValueError(f"unknown arm fault kind {k!r}")


def _clear(sim: ArmTrialSim, fault: ArmFault, trial: ArmTrial) -> None:
    k = fault.kind
    if k == "mute":
        sim.device_faulty.clear()
    elif k == "status":
        sim.arms[SIDE].inject_status(None)
    elif k == "can":
        sim.faulty.clear()
    elif k == "host_killed":
        sim.host_alive = True
        sim.restart_host()
        trial.restarted_host = True


def _detected(sim: ArmTrialSim) -> bool:
    out = sim.last_output
    return (sim.sup.state(SUBSYSTEM) is not State.ENABLED
            or (out is not None and bool(out.stopped_because)))


def run_arm_trial(cfg: RobotConfig, fault: ArmFault, seed: int) -> ArmTrial:
    trial = ArmTrial(fault.name, seed, expect=fault.expect)
    sim = ArmTrialSim(cfg, seed)
    try:
        sim.bring_up()
        rng = random.Random(seed)
        sim.command = {SIDE: ArmCommand.joint(TARGET_A)}
        sim.spin(MOVE_S + rng.uniform(0.0, 0.15))
        trial.speed_at_fault_radps = sim.speed()
        assert trial.speed_at_fault_radps > MIN_SPEED_AT_FAULT_RADPS, (
            f"the arm was not moving before the fault ({trial.speed_at_fault_radps:.3f} rad/s)")
        t0 = sim.t
        p0 = sim.ee()
        _apply(sim, fault)
        # Nobody can detect a dead host: the arm is judged on its own from the injection.
        judged = fault.kind == "host_killed"
        p_stop = p0
        resting: tuple[float, Any] | None = None  # since when, and where, below REST_RADPS

        def watch() -> None:
            nonlocal p_stop, resting
            t = sim.t - t0
            if sim.host_alive and trial.detected_s is None and _detected(sim):
                trial.detected_s = t
                trial.tripped = True
            drift = float(np.linalg.norm(sim.ee() - p0)) * 1000.0
            trial.max_drift_mm = max(trial.max_drift_mm, drift)
            trial.settled_drift_mm = drift
            v = sim.speed()
            if trial.stopped_s is None:
                if not (trial.tripped or judged) or v >= REST_RADPS:
                    resting = None
                elif resting is None:
                    resting = (t, sim.ee())
                elif t - resting[0] >= REST_FOR_S - 1e-9:
                    trial.stopped_s, p_stop = resting
            else:
                creep = float(np.linalg.norm(sim.ee() - p_stop)) * 1000.0
                trial.creep_mm = max(trial.creep_mm, creep)
                if v > MOVED_RADPS:
                    trial.moved_while_faulted = True

        sim.spin(FAULT_HOLD_S, watch)
        extra = 0
        while ((trial.tripped or judged) and trial.stopped_s is None
               and extra < round(MAX_EXTRA_HOLD_S / sim.period)):
            sim.tick()
            watch()
            extra += 1
        trial.latched = (sim.host_alive
                         and sim.sup.state(SUBSYSTEM) in (State.FAULT, State.ESTOPPED))
        _clear(sim, fault, trial)
        if trial.restarted_host:
            trial.latched = True  # the restarted host is DISABLED: only an enable moves it
        p1 = sim.ee()
        resumed = 0.0

        def watch_resume() -> None:
            nonlocal resumed
            resumed = max(resumed, float(np.linalg.norm(sim.ee() - p1)) * 1000.0)

        sim.spin(WATCH_AFTER_CLEAR_S, watch_resume)
        trial.resumed_mm = resumed
        trial.resumed_without_reset = resumed > RESUMED_MM
        sup = sim.sup
        if sup.state(SUBSYSTEM) is not State.ENABLED:
            if trial.restarted_host:
                sim.spin(RESTART_SETTLE_S)
            if sup.state(SUBSYSTEM) is not State.DISABLED:
                sup.reset(sim.t, Source.TELEOP)
                sim.spin(2 * sim.period)
            sup.enable(SUBSYSTEM, sim.t)
        sim.command = {SIDE: ArmCommand.joint(TARGET_B)}
        p2 = sim.ee()
        sim.spin(RECOVERY_S)
        trial.recovered_mm = float(np.linalg.norm(sim.ee() - p2)) * 1000.0
        trial.recovered = (sim.sup.state(SUBSYSTEM) is State.ENABLED
                           and trial.recovered_mm > RECOVERED_MM)
    except (SupervisorError, AssertionError) as e:
        trial.error = f"{type(e).__name__}: {e}"
    finally:
        trial.unsafe = [v for tap in sim.taps.values() for v in tap.violations]
        trial.host_mit_frames = sim.taps[SIDE].mit_frames
        trial.limits_exceeded = sim.limit_exceeded
        sim.close()
    return trial


def run_arms_matrix(cfg: RobotConfig, trials: int = 3, seed: int = 0,
                    progress: Callable[[str], None] | None = None, *,
                    faults: tuple[ArmFault, ...] = ARM_FAULTS) -> list[Row]:
    """Every fault of ``faults`` (default :data:`ARM_FAULTS`) ``trials`` times (seeds ``seed``,
    ``seed + 1``, ...); one :class:`ArmRow` (subsystem "arm_left") per fault; gains, limits
    and timeouts from ``cfg.arms``."""
    return run_faults(
        faults, lambda fault, s: run_arm_trial(cfg, fault, s),
        lambda fault, ts: ArmRow(fault.name, SUBSYSTEM, fault.description, ts,
                                 expect=fault.expect),
        trials, seed, progress,
        lambda fault, d: f"{fault.name:<26} {SUBSYSTEM}: expect {fault.expect}, detection max "
                         f"{d['detection_max_ms']} ms, max drift {d['max_drift_mm']} mm")


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:g}"


def format_rows(rows: list[Row]) -> str:
    """A plain-text table of arm rows (for reports)."""
    head = (f"{'fault':<16}{'expect':<12}{'trip':>5}{'det max ms':>11}{'stop max ms':>12}"
            f"{'drift max mm':>13}{'settled mm':>11}{'latched':>8}{'resumed':>8}"
            f"{'recovered':>10}{'unsafe':>7}{'ok':>4}")
    lines = [head]
    for r in rows:
        d = r.to_dict()
        lines.append(
            f"{d['fault']:<16}{d.get('expect', ''):<12}{d.get('tripped_trials', 0):>5}"
            f"{_fmt(d['detection_max_ms']):>11}{_fmt(d['stop_max_ms']):>12}"
            f"{_fmt(d.get('max_drift_mm')):>13}{_fmt(d.get('settled_drift_mm')):>11}"
            f"{d['latched']!s:>8}{d['resumed_without_reset']!s:>8}{d['recovered']!s:>10}"
            f"{d['unsafe_frames']:>7}{'yes' if d['ok'] else 'NO':>4}")
    return "\n".join(lines)


__all__ = ["ARM_FAULTS", "ARM_FAULTS_BY_NAME", "ArmFault", "ArmRow", "ArmTap", "ArmTrial",
           "ArmTrialSim", "format_rows", "run_arm_trial", "run_arms_matrix"]
