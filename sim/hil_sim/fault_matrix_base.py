"""``yor faults`` for the swerve base: every base fault in lock-step simulation, measured.

One trial: build a :class:`BaseTrialSim` (a :class:`hil_sim.base_demo.BaseSim` whose host driver
talks through a :class:`CanTap` and a :class:`hil_sim.faults.FaultyBus`), calibrate, enable,
drive at 0.2 m/s straight ahead (teleop, re-submitted every tick), inject the fault mid-drive,
watch it for ``FAULT_HOLD_S``, clear it, watch ``WATCH_AFTER_CLEAR_S`` with the operator still
asking for 0.2 m/s (a latched fault must not resume by itself), reset and enable where the
supervisor is not enabled, drive again and check that the base moves. Figures, from injection:

- detection: the supervisor leaves ENABLED or its output is a stop (``host_killed``, where no
  host is left to notice: every controller disabled by the Secondary Heartbeat's loss);
- motor off (the table's "motor off" column): every drive controller disabled or holding a zero
  velocity setpoint (what the emulated SPARKs are actually doing, not what the host sent);
- stop: the plant's true translation speed < 5 mm/s and yaw rate < 0.02 rad/s; once stopped, a
  translation above 20 mm/s or a yaw rate above 0.05 rad/s while the fault lasts is "moved while
  faulted";
- unsafe frames: see :class:`CanTap` (every frame the host sent, decoded with REV's spec, judged
  before the fault layer so a frame the fault layer dropped still counts).

Not every fault should stop the base: a 50 ms feedback delay or duplicated frames are within
what the design tolerates, and the base must keep driving (a trip there would be a false trip).
Each fault states what it expects (``expect``): ``stop``, ``safe`` (keeps driving, no trip, no
unsafe frame), ``either`` (may trip, and if it does it must stop and stay latched), or
``undetected`` (the run-time path cannot see it: measured and said so; see ``swapped_id``).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import can

from hil_sim.base_demo import BaseSim
from hil_sim.fault_matrix import MatrixFault, Row, Trial, run_faults
from hil_sim.faults import FaultyBus, TapBus
from hil_sim.spark import ControlType
from yor_host.commands import Source
from yor_host.config import RobotConfig
from yor_host.core.errors import CommandError
from yor_host.hal import spark_frames as sf
from yor_host.hal.swerve_config import Role, SwerveConfig
from yor_host.kinematics.se2 import wrap_angle
from yor_host.kinematics.swerve import ChassisSpeeds, ModuleState, SwerveKinematics
from yor_host.safety.base import translation_cap
from yor_host.safety.supervisor import Output, State, SupervisorError

DRIVE_MPS = 0.2  # the operator's request (below the 0.25 m/s teleop cap)
DRIVE_S = 1.2  # driving before the fault (+ a seeded 0..0.3 s); at speed after ~0.6 s
FAULT_HOLD_S = 1.0
MAX_EXTRA_HOLD_S = 1.0  # after a trip, the fault stays on until the stop (at most this longer)
WATCH_AFTER_CLEAR_S = 0.5
RECOVERY_S = 0.8
REST_MPS = 0.005
REST_RADPS = 0.02
MOVED_MPS = 0.02  # hysteresis over REST_*: "moved while faulted" once stopped
MOVED_RADPS = 0.05
RESUMED_M = 0.005  # displacement after the clear that counts as "resumed"
RECOVERED_M = 0.03  # displacement in RECOVERY_S that counts as "moves again"
SPEED_MARGIN = 1.1  # true speed may overshoot the commanded one a little, never the cap by 10 %
TOL_MPS = 1e-3  # setpoints are float32 on the wire; FK of a discretized twist
_EPS = 1e-6


@dataclass(frozen=True)
class BaseFault(MatrixFault):
    """One base fault: ``kind`` (what :func:`_apply` does), its parameters and its expectation."""

    EXPECTS: ClassVar[tuple[str, ...]] = ("stop", "safe", "either", "undetected")

    expect: str = "stop"


BASE_FAULTS: tuple[BaseFault, ...] = (
    BaseFault("host_killed", "host_killed",
              "the host process dies (nothing more is sent): the SPARKs' Secondary Heartbeat "
              "timeout disables them (idle mode BRAKE); the restarted host starts DISABLED"),
    BaseFault("command_stream_stops", "operator_silent",
              "the operator stops sending: the teleop command watchdog gives the decelerating "
              "stop (not latched: the next fresh command resumes, from rest)"),
    BaseFault("module_silent", "controller_silent",
              "the FL drive controller goes silent (unpowered: sends nothing, obeys nothing): "
              "its feedback goes stale -> latched -> the other modules decelerate",
              params={"module": "FL", "role": "drive"}),
    BaseFault("feedback_silenced", "rx_silence",
              "the FL azimuth's frames stop reaching the host (it still obeys): feedback "
              "stale -> latched -> decelerating stop", params={"module": "FL", "role": "azimuth"}),
    BaseFault("can_frame_loss", "can", "30 % of frames lost in both directions for 1 s: may "
              "trip (a status ages out -> latched stop); must never be unsafe",
              expect="either", params={"tx": {"loss_prob": 0.3}, "rx": {"loss_prob": 0.3}}),
    BaseFault("can_delay", "can", "every feedback frame delayed 50 ms: inside the 100 ms "
              "feedback timeout, so by design the base keeps driving (a trip = false trip)",
              expect="safe", params={"rx": {"delay_s": 0.05}}),
    BaseFault("can_duplication", "can", "30 % of frames duplicated in both directions: "
              "duplicates carry no new stamp, so by design the base keeps driving",
              expect="safe", params={"tx": {"duplicate_prob": 0.3},
                                     "rx": {"duplicate_prob": 0.3}}),
    BaseFault("bus_off", "bus_off",
              "the host's CAN controller goes bus-off: sends raise (counted by the driver), "
              "nothing is received; the heartbeat stops so the SPARKs disable, and the "
              "supervisor latches on stale feedback"),
    BaseFault("swapped_id", "swap",
              "FL and FR drive CAN IDs swapped at run time: NOT detected at run time (same "
              "controller type, same parameters, plausible feedback; driving straight both get "
              "the same setpoint, so nothing changes). yor swerve verify at start-up does not "
              "catch a same-type swap either (it checks type, firmware, parameters, statuses)",
              expect="undetected", params={"a": ("FL", "drive"), "b": ("FR", "drive")}),
    BaseFault("swapped_id_drive_azimuth", "swap",
              "FL drive and FL azimuth CAN IDs swapped at run time: each now sends statuses the "
              "host does not expect on that ID, so feedback goes stale -> latched stop "
              "(verify's type check catches this swap at start-up)",
              params={"a": ("FL", "drive"), "b": ("FL", "azimuth")}),
    BaseFault("estop_software", "estop_sw",
              "a software e-stop request: every subsystem ESTOPPED, decelerating stop, latched "
              "until reset"),
)
BASE_FAULTS_BY_NAME: dict[str, BaseFault] = {f.name: f for f in BASE_FAULTS}


# -- the tap: what the host sent ---------------------------------------------------------------


@dataclass
class SentCan:
    t_s: float
    arbitration_id: int
    data: bytes
    state: str  # the supervisor's state for the base when the host sent it


class CanTap:
    """Records every frame the host driver sends (before any fault layer) and judges them.

    Unsafe, per control tick (frames grouped by send time), with ``cap`` the teleop translation
    cap at the lift's height and ``yaw_cap`` the teleop yaw-rate cap:

    1. the roboRIO heartbeat, or a Secondary Heartbeat enabling an ID outside base.toml;
    2. a drive VELOCITY setpoint above the module speed the caps allow
       (``cap + yaw_cap * r_max``, r_max the farthest module from the centre);
    3. a tick whose 4 drive + 4 azimuth setpoints, by forward kinematics (least squares, azimuth
       setpoint minus the host's offset = module angle), imply a chassis translation above
       ``cap`` or a yaw rate above ``yaw_cap`` (+ ``TOL_MPS``);
    4. while the supervisor is not ENABLED (its stop is a deceleration, sent with the heartbeat:
       decreasing setpoints are legitimate): a drive setpoint whose magnitude is larger than
       that drive's previous one (motion growing during a stop);
    5. not ENABLED for longer than the stated stopping time + two periods: any non-zero drive
       setpoint (the stop must have reached rest);
    6. not ENABLED with every drive at zero in this tick and the previous one: an azimuth
       setpoint that changed (a stopped module keeps its heading).

    Acceleration while ENABLED is not judged here (cosine scaling makes a module's speed jump
    legitimately as it turns into line); tests/safety checks the supervisor's ramps.
    """

    def __init__(self, now: Callable[[], float], state: Callable[[], str], swerve_cfg: SwerveConfig,
                 kinematics: SwerveKinematics, cap_mps: float, yaw_cap_radps: float,
                 stopping_time_s: float, period_s: float, keep: int = 100_000) -> None:
        self.now = now
        self.state = state
        self.cfg = swerve_cfg
        self.kin = kinematics
        self.cap = cap_mps
        self.yaw_cap = yaw_cap_radps
        r_max = max(math.hypot(x, y) for x, y in kinematics.module_positions_xy)
        self.module_cap = cap_mps + yaw_cap_radps * r_max
        self.stop_deadline_s = stopping_time_s + 2 * period_s
        self.keep = keep
        self.frames: list[SentCan] = []
        self.violations: list[str] = []
        self.ticks_checked = 0
        self.max_translation_mps = 0.0
        self._checked = 0
        self._prev_drive: dict[int, float] = {}
        self._prev_azimuth: dict[int, float] = {}
        self._prev_all_zero = False
        self._left_enabled_s: float | None = None
        self._drive_ids = {m.drive_id: m.name for m in swerve_cfg.modules}
        self._azimuth_ids = {m.azimuth_id: m.name for m in swerve_cfg.modules}
        self._offsets = {m.name: swerve_cfg.host_azimuth_offset_rad(m.name)
                         for m in swerve_cfg.modules}
        self._allowed_bits = sf.enabled_bitfield(swerve_cfg.device_ids)

    def use_config(self, swerve_cfg: SwerveConfig) -> None:
        """The host's configuration changed (calibration wrote the azimuth offsets)."""
        self.cfg = swerve_cfg
        self._offsets = {m.name: swerve_cfg.host_azimuth_offset_rad(m.name)
                         for m in swerve_cfg.modules}

    def record(self, msg: can.Message) -> None:
        self.frames.append(SentCan(self.now(), msg.arbitration_id, bytes(msg.data),
                                   self.state()))
        if len(self.frames) > self.keep:
            self.check()  # judge before dropping
            drop = len(self.frames) - self.keep
            del self.frames[:drop]
            self._checked = max(0, self._checked - drop)

    def check(self) -> list[str]:
        """Judge the frames sent since the last check (whole ticks); returns the new violations."""
        return self._judge(complete_ticks_only=True)

    def flush(self) -> list[str]:
        """Judge everything, the last tick included (end of a run)."""
        return self._judge(complete_ticks_only=False)

    def _judge(self, complete_ticks_only: bool) -> list[str]:
        new: list[str] = []
        frames = self.frames[self._checked:]
        # Only judge complete ticks: the last time stamp may still be filling.
        if complete_ticks_only and frames and frames[-1].t_s >= self.now() - 1e-12:
            last_t = frames[-1].t_s
            frames = [f for f in frames if f.t_s < last_t]
        i = 0
        while i < len(frames):
            j = i
            while j < len(frames) and frames[j].t_s == frames[i].t_s:
                j += 1
            new.extend(self._judge_tick(frames[i:j]))
            i = j
        self._checked += len(frames)
        self.violations.extend(new)
        return new

    def _judge_tick(self, tick: list[SentCan]) -> list[str]:
        bad: list[str] = []
        t = tick[0].t_s
        state = tick[-1].state
        drives: dict[int, float] = {}
        azimuths: dict[int, float] = {}
        for f in tick:
            if f.arbitration_id == sf.ROBORIO_HEARTBEAT_ID:
                bad.append(f"roboRIO heartbeat sent at {t:.3f} s")
                continue
            found = sf.identify(f.arbitration_id)
            if found is None:
                continue
            frame, dev = found
            if len(f.data) != frame.length:
                continue  # a remote request (DLC only): carries no command
            if frame.name == sf.HEARTBEAT_FRAME:
                bits = int(sf.decode(frame.name, f.data)["ENABLED_SPARKS_BITFIELD"])
                if bits & ~self._allowed_bits:
                    bad.append(f"heartbeat enables IDs outside base.toml ({bits:#x}) at "
                               f"{t:.3f} s")
            elif frame.name == "VELOCITY_SETPOINT" and dev in self._drive_ids:
                drives[dev] = float(sf.decode(frame.name, f.data)["SETPOINT"])
            elif frame.name == "POSITION_SETPOINT" and dev in self._azimuth_ids:
                azimuths[dev] = float(sf.decode(frame.name, f.data)["SETPOINT"])
            elif frame.name.endswith("_SETPOINT"):
                bad.append(f"{frame.name} to ID {dev} at {t:.3f} s (the base sends only drive "
                           "velocity and azimuth position setpoints)")
        enabled = state == State.ENABLED.value
        if enabled:
            self._left_enabled_s = None
        elif self._left_enabled_s is None:
            self._left_enabled_s = t
        for dev, v in drives.items():
            name = self._drive_ids[dev]
            if not math.isfinite(v) or abs(v) > self.module_cap + TOL_MPS:
                bad.append(f"{name} drive setpoint {v:.4f} m/s above the module speed the caps "
                           f"allow ({self.module_cap:.3f} m/s) at {t:.3f} s")
            prev = self._prev_drive.get(dev, 0.0)
            if not enabled and abs(v) > abs(prev) + _EPS:
                bad.append(f"{name} drive setpoint grew {prev:.4f} -> {v:.4f} m/s while "
                           f"{state} at {t:.3f} s")
            if (not enabled and self._left_enabled_s is not None
                    and t - self._left_enabled_s > self.stop_deadline_s and abs(v) > _EPS):
                bad.append(f"{name} drive setpoint {v:.4f} m/s {t - self._left_enabled_s:.3f} s "
                           f"after leaving enabled ({state}; stop deadline "
                           f"{self.stop_deadline_s:.3f} s)")
            self._prev_drive[dev] = v
        all_zero = bool(drives) and all(abs(v) <= _EPS for v in drives.values())
        if not enabled and all_zero and self._prev_all_zero:
            for dev, a in azimuths.items():
                prev_a = self._prev_azimuth.get(dev)
                if prev_a is not None and abs(wrap_angle(a - prev_a)) > 1e-4:
                    bad.append(f"{self._azimuth_ids[dev]} azimuth setpoint moved "
                               f"{prev_a:.4f} -> {a:.4f} rad while stopped ({state}) at "
                               f"{t:.3f} s")
        self._prev_all_zero = all_zero
        self._prev_azimuth.update(azimuths)
        if len(drives) == len(self._drive_ids) and len(azimuths) == len(self._azimuth_ids):
            states = []
            for m in self.cfg.modules:
                angle = wrap_angle(azimuths[m.azimuth_id] - self._offsets[m.name])
                states.append(ModuleState(drives[m.drive_id], angle))
            tw = self.kin.to_chassis_speeds(states)
            v = math.hypot(tw.vx_mps, tw.vy_mps)
            self.max_translation_mps = max(self.max_translation_mps, v)
            if v > self.cap + TOL_MPS:
                bad.append(f"setpoints imply {v:.4f} m/s of translation, cap {self.cap:.3f} "
                           f"m/s, at {t:.3f} s")
            if abs(tw.omega_radps) > self.yaw_cap + TOL_MPS:
                bad.append(f"setpoints imply {tw.omega_radps:.4f} rad/s of yaw, cap "
                           f"{self.yaw_cap:.3f} rad/s, at {t:.3f} s")
        self.ticks_checked += 1
        return bad


# -- the simulated base with a faultable host side ---------------------------------------------


class BaseTrialSim(BaseSim):
    """A BaseSim whose host driver sends through a :class:`TapBus` over a :class:`FaultyBus`.

    ``host_alive`` False: the host is not stepped at all (only controllers and plant run).
    ``operator_alive`` False: the operator stops submitting (the host keeps running).
    :meth:`restart_host` builds a fresh driver, subsystem and supervisor (a restarted process:
    DISABLED, no state carried over) on the same bus.
    """

    def __init__(self, cfg: RobotConfig, seed: int = 0) -> None:
        self.tap: CanTap | None = None
        self.faulty: FaultyBus | None = None
        self.tap_bus: TapBus | None = None
        self._seed = seed
        self.host_alive = True
        self.operator_alive = True
        self.command = ChassisSpeeds(DRIVE_MPS, 0.0, 0.0)
        self.last_output: Output | None = None
        super().__init__(cfg, seed)

    def _bus(self) -> TapBus:
        if self.tap_bus is None:
            self.faulty = FaultyBus(self.host_bus, seed=self._seed, clock=lambda: self.t,
                                    own_inner=False)
            base = self.cfg.base
            cap = translation_cap(base, Source.TELEOP, self._lift())
            self.tap = CanTap(lambda: self.t, self._state, self.swerve_cfg, self.kin,
                              cap.value,
                              base.yaw_rate_max_radps, base.stopping_time_s, self.period)
            self.tap_bus = TapBus(self.faulty, self.tap.record)
        return self.tap_bus

    def _state(self) -> str:
        sup = getattr(self, "sup", None)
        return sup.state("base").value if sup is not None else State.DISABLED.value

    def _build_host(self, swerve_cfg: SwerveConfig) -> None:
        # BaseSim builds driver, subsystem and supervisor on self.host_bus: hand it the tapped,
        # faultable bus for the duration (the device side keeps the plain virtual bus).
        tapped = self._bus()
        raw, self.host_bus = self.host_bus, tapped
        try:
            super()._build_host(swerve_cfg)
        finally:
            self.host_bus = raw
        if self.tap is not None:
            self.tap.use_config(swerve_cfg)

    def restart_host(self) -> None:
        """A new host process: fresh socket, driver and supervisor, verified again at start-up
        (as ``yor supervise`` does) before the base may be enabled."""
        while self.host_bus.recv(0) is not None:
            pass  # a new process opens a fresh socket: nothing old in its queue
        self._build_host(self.swerve_cfg)
        report = self.verify()
        if not report.ok:
            raise SupervisorError("restarted host: verification failed: "
                                  + "; ".join(report.problems))

    def close(self) -> None:
        for b in (self.tap_bus, self.faulty):
            if b is not None:
                b.shutdown()
        super().close()

    def tick(self) -> None:
        self.t += self.period
        self.base.step(self.t)
        if self.host_alive:
            if self.operator_alive:
                try:
                    self.sup.submit(Source.TELEOP, "base", self.command, self.t)
                except CommandError:
                    pass
            self.last_output = self.sup.step(self.t)["base"]
        while self.meter_bus is not None and self.meter_bus.recv(0) is not None:
            self.frames += 1

    def spin(self, seconds: float, each: Callable[[], None] | None = None) -> None:
        for _ in range(round(seconds / self.period)):
            self.tick()
            if each is not None:
                each()

    # -- ground truth -------------------------------------------------------------------------
    def true_speed(self) -> tuple[float, float]:
        vx, vy, w = self.plant.twist_world
        return math.hypot(vx, vy), abs(w)

    def at_rest(self) -> bool:
        v, w = self.true_speed()
        return v < REST_MPS and w < REST_RADPS

    def controllers_disabled(self) -> bool:
        return not any(self.base.enabled().values())

    def drives_off(self) -> bool:
        """Every (physical) drive controller disabled or holding a zero velocity setpoint."""
        t = self.base.time_s
        for (_module, role), c in self.base.controllers.items():
            if role is not Role.DRIVE or not c.is_enabled(t):
                continue
            if c.motor.control_type is not ControlType.VELOCITY or c.motor.setpoint != 0.0:
                return False
        return True

    def position(self) -> tuple[float, float]:
        p = self.plant.pose
        return p[0], p[1]


# -- trials ------------------------------------------------------------------------------------


@dataclass
class BaseTrial(Trial):
    expect: str = "stop"
    tripped: bool = False  # the supervisor (or, host killed, the controllers) reacted
    controllers_disabled_s: float | None = None
    max_true_speed_mps: float = 0.0
    max_commanded_mps: float = 0.0  # what the host's setpoints implied (FK), whole trial
    restarted_host: bool = False


@dataclass
class BaseRow(Row):
    expect: str = "stop"

    @property
    def ok(self) -> bool:
        return all(_trial_ok(t, self.expect) for t in self.trials
                   if isinstance(t, BaseTrial))

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        dis = self._vals("controllers_disabled_s")
        d.update({
            "expect": self.expect,
            "tripped_trials": sum(1 for t in self.trials if isinstance(t, BaseTrial)
                                  and t.tripped),
            "controllers_disabled_max_ms": round(max(dis) * 1000.0, 1) if dis else None,
            "max_true_speed_mps": round(max((t.max_true_speed_mps for t in self.trials
                                             if isinstance(t, BaseTrial)), default=0.0), 4),
            "max_commanded_mps": round(max((t.max_commanded_mps for t in self.trials
                                            if isinstance(t, BaseTrial)), default=0.0), 4),
        })
        return d


def _trial_ok(t: BaseTrial, expect: str) -> bool:
    if t.error or t.unsafe or not t.recovered:
        return False
    stopped_clean = (t.tripped and t.stopped_s is not None and not t.moved_while_faulted
                     and not (t.latched and t.resumed_without_reset))
    if expect == "stop":
        return stopped_clean
    if expect == "either":
        return stopped_clean or not t.tripped
    return not t.tripped  # safe / undetected: kept driving, no (false) trip


def _silence_id(sim: BaseTrialSim, module: str, role: str) -> int:
    return next(m for m in sim.swerve_cfg.modules if m.name == module).device_id(role)


def _apply(sim: BaseTrialSim, fault: BaseFault) -> None:
    k, p = fault.kind, fault.params
    fb = sim.faulty
    assert fb is not None
    if k == "host_killed":
        sim.host_alive = False
    elif k == "operator_silent":
        sim.operator_alive = False
    elif k == "controller_silent":
        sim.base.controller(str(p["module"]), str(p["role"])).silent = True
    elif k == "rx_silence":
        dev = _silence_id(sim, str(p["module"]), str(p["role"]))
        fb.silence(dev, mask=sf.DEVICE_ID_MASK, extended=True)
    elif k == "can":
        fb.set_faults(tx=p.get("tx"), rx=p.get("rx"))
    elif k == "bus_off":
        fb.bus_off = True
    elif k == "swap":
        a, b = p["a"], p["b"]
        sim.base.swap_ids((a[0], a[1]), (b[0], b[1]))
    elif k == "estop_sw":
        sim.sup.request_estop("fault matrix", sim.t)
    else:
        raise ValueError(f"unknown base fault kind {k!r}")


def _clear(sim: BaseTrialSim, fault: BaseFault, trial: BaseTrial) -> None:
    k, p = fault.kind, fault.params
    fb = sim.faulty
    assert fb is not None
    if k == "host_killed":
        sim.host_alive = True
        sim.restart_host()
        trial.restarted_host = True
    elif k == "operator_silent":
        sim.operator_alive = True
    elif k == "controller_silent":
        sim.base.controller(str(p["module"]), str(p["role"])).silent = False
    elif k in ("rx_silence", "can", "bus_off"):
        fb.clear()
    elif k == "swap":
        a, b = p["a"], p["b"]
        sim.base.swap_ids((a[0], a[1]), (b[0], b[1]))  # swapping again restores


def _detected(sim: BaseTrialSim, fault: BaseFault) -> bool:
    if fault.kind == "host_killed":
        return sim.controllers_disabled()
    out = sim.last_output
    return (sim.sup.state("base") is not State.ENABLED
            or (out is not None and bool(out.stopped_because)))


def run_base_trial(cfg: RobotConfig, fault: BaseFault, seed: int) -> BaseTrial:
    trial = BaseTrial(fault.name, seed, expect=fault.expect)
    sim = BaseTrialSim(cfg, seed)
    tap = sim.tap
    assert tap is not None
    try:
        sim.calibrate()
        report = sim.verify()
        assert report.ok, "verification failed: " + "; ".join(report.problems)
        sim.operator_alive = False
        sim.spin(0.05)
        sim.sup.enable("base", sim.t)
        sim.operator_alive = True
        rng = random.Random(seed)

        def track() -> None:
            trial.max_true_speed_mps = max(trial.max_true_speed_mps, sim.true_speed()[0])

        sim.spin(DRIVE_S + rng.uniform(0.0, 0.3), track)
        v0, _w0 = sim.true_speed()
        assert v0 > 0.8 * DRIVE_MPS, f"the base was not driving before the fault ({v0:.3f} m/s)"
        tap.check()
        t0 = sim.t
        _apply(sim, fault)

        def watch() -> None:
            t = sim.t - t0
            track()
            if trial.detected_s is None and _detected(sim, fault):
                trial.detected_s = t
                trial.tripped = True
            if trial.controllers_disabled_s is None and sim.controllers_disabled():
                trial.controllers_disabled_s = t
            if trial.motor_off_s is None and sim.drives_off():
                trial.motor_off_s = t
            v, w = sim.true_speed()
            if trial.stopped_s is None:
                if trial.tripped and sim.at_rest():
                    trial.stopped_s = t
            elif v > MOVED_MPS or w > MOVED_RADPS:
                trial.moved_while_faulted = True

        sim.spin(FAULT_HOLD_S, watch)
        # A late trip (e.g. frame loss ageing a status out near the end) is watched to its stop
        # with the fault still on, so "resumed" is judged from rest.
        extra = 0
        while (trial.tripped and trial.stopped_s is None
               and extra < round(MAX_EXTRA_HOLD_S / sim.period)):
            sim.tick()
            watch()
            extra += 1
        state = sim.sup.state("base")
        trial.latched = state in (State.FAULT, State.ESTOPPED)
        _clear(sim, fault, trial)
        if trial.restarted_host:
            trial.latched = True  # the restarted host is DISABLED: only an enable moves it
        x0, y0 = sim.position()
        sim.spin(WATCH_AFTER_CLEAR_S, track)
        x1, y1 = sim.position()
        trial.resumed_without_reset = math.hypot(x1 - x0, y1 - y0) > RESUMED_M
        sup = sim.sup
        if sup.state("base") is not State.ENABLED:
            if sup.state("base") is not State.DISABLED:
                sup.reset(sim.t, Source.TELEOP)
                sim.spin(2 * sim.period)
            sup.enable("base", sim.t)
        x1, y1 = sim.position()
        sim.spin(RECOVERY_S, track)
        x2, y2 = sim.position()
        trial.recovered = (sim.sup.state("base") is State.ENABLED
                           and math.hypot(x2 - x1, y2 - y1) > RECOVERED_M)
    except (SupervisorError, AssertionError) as e:
        trial.error = f"{type(e).__name__}: {e}"
    finally:
        tap.flush()
        trial.unsafe = list(tap.violations)
        trial.max_commanded_mps = tap.max_translation_mps
        sim.close()
    return trial


def run_base_matrix(cfg: RobotConfig, trials: int = 5, seed: int = 0,
                    progress: Callable[[str], None] | None = None, *,
                    faults: tuple[BaseFault, ...] = BASE_FAULTS) -> list[Row]:
    """Every fault of ``faults`` (default :data:`BASE_FAULTS`) ``trials`` times (seeds ``seed``,
    ``seed + 1``, ...); one :class:`BaseRow` (subsystem "base") per fault."""
    return run_faults(
        faults, lambda fault, s: run_base_trial(cfg, fault, s),
        lambda fault, ts: BaseRow(fault.name, "base", fault.description, ts, expect=fault.expect),
        trials, seed, progress,
        lambda fault, d: f"{fault.name:<26} base: expect {fault.expect}, stop max "
                         f"{d['stop_max_ms']} ms")


__all__ = ["BASE_FAULTS", "BASE_FAULTS_BY_NAME", "BaseFault", "BaseRow", "BaseTrial",
           "BaseTrialSim", "CanTap", "run_base_matrix", "run_base_trial"]
