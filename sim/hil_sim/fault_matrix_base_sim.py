"""The instrumented base of the base's fault matrix (:mod:`hil_sim.fault_matrix_base`).

:class:`CanTap` records every frame the host driver sends, before any fault layer, and judges
each against REV's frame spec and the supervisor's state (an "unsafe frame"); :class:`LiftSide`
is a real lock-step lift whose telemetry the base's lift-height speed cap reads, as the runtime
does (``lift_height_of``); :class:`BaseTrialSim` is a :class:`hil_sim.base_demo.BaseSim` whose
driver talks through the tap and a :class:`hil_sim.faults.FaultyBus`, with what the trials read
off the emulated SPARKs and the plant.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import can

from hil_sim.base_demo import DEMO_LIFT_HEIGHT_M, BaseSim
from hil_sim.faults import FaultyBus, TapBus
from hil_sim.lift_demo import home
from hil_sim.lockstep import LiftLockstep
from hil_sim.spark import ControlType
from yor_host.commands import Source
from yor_host.config import RobotConfig
from yor_host.core.errors import CommandError
from yor_host.hal import spark_frames as sf
from yor_host.hal.lift import LiftDriver
from yor_host.hal.swerve_config import Role, SwerveConfig
from yor_host.kinematics.se2 import wrap_angle
from yor_host.kinematics.swerve import ChassisSpeeds, ModuleState, SwerveKinematics
from yor_host.runtime.wiring import lift_height_of
from yor_host.safety.base import translation_cap
from yor_host.safety.session import SupervisedLift
from yor_host.safety.supervisor import Output, State, SupervisorError

DRIVE_MPS = 0.2  # the operator's request (below the 0.25 m/s teleop cap)
REST_MPS = 0.005
REST_RADPS = 0.02
TOL_MPS = 1e-3  # setpoints are float32 on the wire; FK of a discretized twist
_EPS = 1e-6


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
# -- the simulated base with a faultable host side ---------------------------------------------


class LiftSide:
    """The lift next to the base (the stale_lift_telemetry row): firmware, plant and host driver
    in lock-step (:class:`hil_sim.lockstep.LiftLockstep`), homed at the bottom, its own loop
    (driver service + its supervisor's step every ``safety.control_period_s``) advanced with the
    base's ticks. The base's lift-height cap reads it through the runtime's rule,
    :func:`yor_host.runtime.wiring.lift_height_of` with the lift's clock (the one clock its
    telemetry is stamped on): an unhomed lift or telemetry older than
    ``lift.telemetry_timeout_s`` is an unknown height (the lowest cap)."""

    def __init__(self, cfg: RobotConfig, seed: int) -> None:
        self.sim = LiftLockstep({"initial_position_m": 0.03}, seed=seed)
        driver = LiftDriver(cfg.lift, open_transport=self.sim.link.host_end)
        self.session = SupervisedLift(cfg, driver, self.sim)
        self.session.connect()
        self.session.enable()
        home(self.session)
        self.height_m = lift_height_of(driver, self.sim.now)
        self._next_s = self.sim.now()

    def tick(self, dt_s: float) -> None:
        sim, s = self.sim, self.session
        sim.sleep(dt_s)
        now = sim.now()
        if now + 1e-9 < self._next_s:
            return
        self._next_s = now + s.period_s
        s.driver.service(now)
        s.supervisor.submit(s.source, "lift", s.command, now)
        s.last_output = s.supervisor.step(now)["lift"]

    def silence(self, on: bool) -> None:
        """The board's frames stop reaching the host (``on``) or reach it again."""
        self.sim.link.rx_filter = (lambda _data: b"") if on else None



class BaseTrialSim(BaseSim):
    """A BaseSim whose host driver sends through a :class:`TapBus` over a :class:`FaultyBus`.

    ``host_alive`` False: the host is not stepped at all (only controllers and plant run).
    ``operator_alive`` False: the operator stops submitting (the host keeps running).
    :meth:`restart_host` builds a fresh driver, subsystem and supervisor (a restarted process:
    DISABLED, no state carried over) on the same bus.
    """

    def __init__(self, cfg: RobotConfig, seed: int = 0, lift: LiftSide | None = None) -> None:
        self.tap: CanTap | None = None
        self.faulty: FaultyBus | None = None
        self.tap_bus: TapBus | None = None
        self._seed = seed
        self.host_alive = True
        self.operator_alive = True
        self.command = ChassisSpeeds(DRIVE_MPS, 0.0, 0.0)
        self.last_output: Output | None = None
        # The host loop's clock is ``t - clock_back_s`` (the clock_backwards row); the
        # supervisor's refusals it caught are counted.
        self.clock_back_s = 0.0
        self.clock_refused = 0
        # Sources other than the operator that try reset + enable + a drive command every tick
        # (the reset_by_non_operator row), and what became of their resets.
        self.foreign_sources: tuple[Source, ...] = ()
        self.foreign_command = ChassisSpeeds()
        self.foreign_resets_refused = 0
        self.foreign_resets_accepted = 0
        # The lift next to the base, when there is one (it may be attached later): the base's
        # lift-height cap reads its height; without one, the demo's lift at the bottom.
        self.lift = lift
        # No bus-load meter: the matrix reports no bus load, and a third node on the virtual
        # channel costs a deep copy of every frame.
        super().__init__(cfg, seed, lift_height_m=self._lift_height_m, meter=False)

    def _lift_height_m(self) -> float | None:
        return DEMO_LIFT_HEIGHT_M if self.lift is None else self.lift.height_m()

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
        if self.lift is not None:
            self.lift.tick(self.period)
        if self.host_alive:
            now = self.t - self.clock_back_s
            for source in self.foreign_sources:
                self._foreign(source, now)
            if self.operator_alive:
                try:
                    self.sup.submit(Source.TELEOP, "base", self.command, now)
                except CommandError:
                    pass
                except SupervisorError as e:
                    self._refused(e)
            try:
                self.last_output = self.sup.step(now)["base"]
            except SupervisorError as e:
                self._refused(e)
                self.last_output = None
        while self.meter_bus is not None and self.meter_bus.recv(0) is not None:
            self.frames += 1

    def _refused(self, e: SupervisorError) -> None:
        """A SupervisorError from submit or step: expected only while the clock runs behind."""
        if not self.clock_back_s:
            raise e
        self.clock_refused += 1

    def _foreign(self, source: Source, now: float) -> None:
        """Navigation or a policy trying to clear the latch and drive on."""
        sup = self.sup
        try:
            sup.reset(now, source)
            self.foreign_resets_accepted += 1
        except SupervisorError:
            self.foreign_resets_refused += 1
        try:
            sup.enable("base", now)
        except SupervisorError:
            pass
        try:
            sup.submit(source, "base", self.foreign_command, now)
        except CommandError:
            pass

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


__all__ = ["DRIVE_MPS", "REST_MPS", "REST_RADPS", "TOL_MPS", "BaseTrialSim", "CanTap", "LiftSide",
           "SentCan"]
