"""The emulated base: the eight SPARKs of ``base.toml`` on one python-can bus, moving the plant.

* :class:`EmulatedBase` binds each :class:`hil_sim.spark.node.EmulatedSpark` to its motor on a
  :class:`hil_sim.swerve_plant.SwervePlant`. Explicit time: ``step(now_s)`` reads all pending
  frames (non-blocking), runs controllers and plant in ``control_period_s`` ticks up to
  ``now_s``, and sends the status frames that fell due.
* :class:`EmulatedBaseThread` — a real-time wrapper (``start()`` / ``stop()``) for ``yor sim``.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable

import can

from hil_sim.realtime import RealTimeStepper
from hil_sim.spark.motor import DEFAULT_CONTROL_PERIOD_S, MotorSensors
from hil_sim.spark.node import DEFAULT_FIRMWARE, DEFAULT_HEARTBEAT_TIMEOUT_S, EmulatedSpark
from hil_sim.spark.params import P_CAN_ID
from hil_sim.swerve_plant import MODULE_NAMES as PLANT_MODULE_NAMES
from hil_sim.swerve_plant import ModuleReading, SwervePlant
from yor_host.hal.swerve_config import MODULE_NAMES, Role, SwerveConfig, load_swerve_config

_TWO_PI = 2.0 * math.pi
_RPM_PER_RADPS = 60.0 / _TWO_PI


ControllerKey = tuple[str, Role]


class EmulatedBase:
    """The eight controllers of ``swerve_cfg`` on ``bus``, moving ``plant`` (module order
    FL, FR, RR, RL on both). Each controller is bound to its physical motor; its CAN ID is a
    parameter, so :meth:`swap_ids` or a CAN ID write moves the address, not the motor.

    ``configured``: every controller starts with the parameters ``yor swerve configure`` writes
    (persisted, as on a configured robot); False = REV's factory defaults (CAN ID only).
    """

    def __init__(
        self,
        bus: can.BusABC,
        plant: SwervePlant,
        swerve_cfg: SwerveConfig | None = None,
        *,
        heartbeat_timeout_s: float = DEFAULT_HEARTBEAT_TIMEOUT_S,
        control_period_s: float = DEFAULT_CONTROL_PERIOD_S,
        configured: bool = True,
        firmware: tuple[int, int, int] = DEFAULT_FIRMWARE,
        persist_delay_s: float = 0.0,
        start_time_s: float = 0.0,
        max_frames_per_step: int = 100_000,
    ) -> None:
        if tuple(PLANT_MODULE_NAMES) != tuple(MODULE_NAMES):
            raise ValueError("plant and configuration disagree on the module order")
        if not (math.isfinite(control_period_s) and control_period_s > 0.0):
            raise ValueError(f"control_period_s must be > 0, got {control_period_s!r}")
        self.bus = bus
        self.plant = plant
        self.cfg = swerve_cfg if swerve_cfg is not None else load_swerve_config()
        self.control_period_s = control_period_s
        self.max_frames_per_step = max_frames_per_step
        self.lock = threading.RLock()
        self._t0 = start_time_s
        self._ticks = 0
        self._requested_s = start_time_s
        self.frames_in = 0
        self.frames_out = 0
        self.send_errors = 0
        self.recv_errors = 0
        self.controllers: dict[ControllerKey, EmulatedSpark] = {}
        for index, (module, role, device) in enumerate(self.cfg.controllers()):
            c = self.cfg.controller(role)
            params: dict[int, int | float | bool] = {}
            if configured:
                params = {s.param_id: s.value
                          for s in self.cfg.parameter_settings(role)}
            self.controllers[(module, role)] = EmulatedSpark(
                device, c.controller, firmware=firmware, params=params,
                unique_id=0x52455600 + index, heartbeat_timeout_s=heartbeat_timeout_s,
                persist_delay_s=persist_delay_s, label=f"{module} {role.value}",
                now_s=start_time_s,
            )
        # The wiring: which controller drives each motor, whose absolute encoder each azimuth
        # controller reads (by module); both the identity until swap_motors /
        # swap_absolute_encoders cross two cables.
        self.motor_driver: dict[ControllerKey, ControllerKey] = {k: k for k in self.controllers}
        self.absolute_encoder_of: dict[str, str] = {m: m for m in MODULE_NAMES}
        self._readings = plant.module_readings()
        # (readings, the sensors made from them): see _tick; forgotten when the encoder cables
        # are crossed (swap_absolute_encoders), the other thing the sensors depend on.
        self._sensed: tuple[tuple[ModuleReading, ...],
                            dict[ControllerKey, MotorSensors]] | None = None

    # -- access and misconfiguration ---------------------------------------------------------

    def controller(self, module: str, role: Role | str) -> EmulatedSpark:
        return self.controllers[(module, Role(role))]

    def by_device_id(self, device_id: int) -> list[EmulatedSpark]:
        """Controllers currently answering on ``device_id`` (several if IDs collide)."""
        return [c for c in self.controllers.values() if c.device_id == device_id]

    def swap_ids(self, a: tuple[str, Role | str], b: tuple[str, Role | str]) -> None:
        """Swap two controllers' CAN IDs (persisted): the wiring mistake verify must catch."""
        with self.lock:
            ca, cb = self.controller(*a), self.controller(*b)
            ida, idb = ca.device_id, cb.device_id
            ca.set_parameter(P_CAN_ID, idb)
            cb.set_parameter(P_CAN_ID, ida)

    def swap_motors(self, a: tuple[str, Role | str], b: tuple[str, Role | str]) -> None:
        """Cross two controllers' motor cables: each drives the other's motor and still reads
        its own module's sensors (its encoder input, its absolute encoder), so its own encoder
        stays still and the other controller's moves. Plain verify cannot see it (parameters
        and statuses are all right); ``yor swerve verify --motion`` can. Unlike :meth:`swap_ids`
        (the controller takes its motor and encoder along: no encoder can tell). Same role."""
        ka, kb = (a[0], Role(a[1])), (b[0], Role(b[1]))
        if ka[1] is not kb[1]:
            raise ValueError(f"swap_motors: {ka} and {kb} are not the same role")
        with self.lock:
            self.motor_driver[ka], self.motor_driver[kb] = (self.motor_driver[kb],
                                                            self.motor_driver[ka])

    def swap_absolute_encoders(self, a: str, b: str) -> None:
        """Cross the absolute-encoder cables of two modules' azimuth controllers: each reads the
        other module's through-bore encoder while driving its own motor."""
        with self.lock:
            enc = self.absolute_encoder_of
            enc[a], enc[b] = enc[b], enc[a]
            self._sensed = None

    def power_cycle(self) -> None:
        """Power-cycle all eight controllers (e.g. to drop a roboRIO-heartbeat lock)."""
        with self.lock:
            for c in self.controllers.values():
                c.power_cycle(self.time_s)

    @property
    def time_s(self) -> float:
        """Simulated time up to which controllers and plant have run."""
        return self._t0 + self._ticks * self.control_period_s

    def enabled(self) -> dict[ControllerKey, bool]:
        t = self.time_s
        return {k: c.is_enabled(t) for k, c in self.controllers.items()}

    # -- time -------------------------------------------------------------------------------

    def advance(self, dt: float) -> None:
        """Run ``dt`` seconds of simulated time (see :meth:`step`)."""
        self.step(self._requested_s + dt)

    def step(self, now_s: float) -> None:
        """Read pending frames, run controllers and plant in ticks up to ``now_s``, send statuses.

        Frames read are handled at the current emulator time (the start of the interval).
        Whole control ticks only: a remainder shorter than a tick runs at the next call.
        """
        if not math.isfinite(now_s):
            raise ValueError(f"now_s must be finite, got {now_s!r}")
        with self.lock:
            if now_s < self._requested_s - 1e-12:
                raise ValueError(f"time went backwards: {now_s} < {self._requested_s}")
            self._requested_s = now_s
            self._receive_all()
            dt = self.control_period_s
            target = math.floor((now_s - self._t0) / dt + 1e-6)
            while self._ticks < target:
                self._tick(dt)

    def _sensors(self, readings: tuple[ModuleReading, ...]) -> dict[ControllerKey, MotorSensors]:
        out: dict[ControllerKey, MotorSensors] = {}
        inverted = self.plant.params.azimuth_encoder_inverted
        for module, r in zip(MODULE_NAMES, readings, strict=True):
            out[(module, Role.DRIVE)] = MotorSensors(
                r.drive_position_rot, r.drive_velocity_rpm, r.drive_current_a,
                r.drive_voltage_v, r.drive_temperature_c)
            k = MODULE_NAMES.index(self.absolute_encoder_of[module])
            e = readings[k]  # the module whose absolute encoder this controller reads
            raw_vel = -e.azimuth_abs_velocity_radps if inverted[k] else e.azimuth_abs_velocity_radps
            out[(module, Role.AZIMUTH)] = MotorSensors(
                r.azimuth_motor_position_rot, r.azimuth_motor_velocity_rpm, r.azimuth_current_a,
                r.azimuth_voltage_v, r.azimuth_temperature_c,
                abs_raw_rot=(e.azimuth_abs_raw_rad / _TWO_PI) % 1.0,
                abs_raw_velocity_rpm=raw_vel * _RPM_PER_RADPS)
        return out

    def _tick(self, dt: float) -> None:
        t = self.time_s
        cached = self._sensed
        if cached is None or cached[0] is not self._readings:
            cached = self._sensed = (self._readings, self._sensors(self._readings))
        sensors = cached[1]
        bus_v = self.plant.bus_voltage_v
        volts = {key: c.control(sensors[key], bus_v, t) for key, c in self.controllers.items()}
        by = self.motor_driver  # each motor gets the voltage of the controller wired to it
        self.plant.set_voltages([volts[by[(m, Role.DRIVE)]] for m in MODULE_NAMES],
                                [volts[by[(m, Role.AZIMUTH)]] for m in MODULE_NAMES])
        self.plant.step(dt)
        self._ticks += 1
        t = self.time_s
        self._readings = self.plant.module_readings()
        # The sensors after the step: made only if a frame may be due (most ticks send
        # nothing), and kept for the next tick's control, which reads the same readings (the
        # plant hands out the same readings object while it is at rest: kept as long).
        if self._sensed is not None and self._sensed[0] is not self._readings:
            self._sensed = None
        bus_v = self.plant.bus_voltage_v
        out: list[can.Message] = []
        for key, c in self.controllers.items():
            if not c.periodic_due(t):
                continue
            if self._sensed is None:
                self._sensed = (self._readings, self._sensors(self._readings))
            out.extend(c.periodic(t, self._sensed[1][key], bus_v))
        self._send(out)


    def _receive_all(self) -> None:
        t = self.time_s
        for _ in range(self.max_frames_per_step):
            try:
                msg = self.bus.recv(timeout=0.0)
            except can.CanError:
                self.recv_errors += 1
                break
            if msg is None:
                break
            self.frames_in += 1
            replies: list[can.Message] = []
            for c in self.controllers.values():
                replies.extend(c.receive(msg, t))
            self._send(replies)

    def _send(self, msgs: Iterable[can.Message]) -> None:
        for msg in msgs:
            try:
                self.bus.send(msg)
                self.frames_out += 1
            except can.CanError:
                self.send_errors += 1


class EmulatedBaseThread(RealTimeStepper):
    """Runs an :class:`EmulatedBase` in real time on a daemon thread (``yor sim``).

    Every ``period_s`` of ``clock`` it calls ``base.step`` with the elapsed time. When a step
    falls behind by more than ``max_lag_s`` the simulated clock slips (counted in ``overruns``)
    instead of running an ever longer catch-up.
    """

    def __init__(self, base: EmulatedBase, period_s: float = 0.002,
                 clock: Callable[[], float] = time.monotonic, max_lag_s: float = 0.1) -> None:
        super().__init__(base, period_s, name="emulated-base", clock=clock, max_lag_s=max_lag_s)
        self.base = base


__all__ = ["ControllerKey", "EmulatedBase", "EmulatedBaseThread"]
