"""Emulated REV SPARK MAX / SPARK Flex controllers on a python-can bus, driving the swerve plant.

Every frame is encoded and decoded with :mod:`yor_host.hal.spark_frames` (REV's JSON spec), the
same codec the host driver uses (ARCHITECTURE principle 4); no byte is packed by hand here.

* :class:`EmulatedSpark` — one controller: a parameter table (REV's v0.1.2 list with its
  defaults, raw u32 values; a volatile copy and a "persisted" copy that a power cycle restores),
  enable by the Secondary Heartbeat, setpoints, its own PID at the controller's ~1 kHz loop,
  smart current limit, status frames, parameter/firmware/fault commands, and deliberate
  misconfiguration (wrong CAN ID, 24.x firmware, faults, wrong parameters, silence).
* :class:`EmulatedBase` — the eight controllers of ``base.toml`` on one bus, bound to the four
  modules of a :class:`hil_sim.swerve_plant.SwervePlant`. Explicit time: ``step(now_s)`` reads all
  pending frames (non-blocking), runs controllers and plant in ``control_period_s`` ticks up to
  ``now_s``, and sends the status frames that fell due.
* :class:`EmulatedBaseThread` — a real-time wrapper (``start()`` / ``stop()``) for ``yor sim``.

Behaviour, and where it is an assumption ([unconfirmed]: no primary source found):

* **Enable**: a controller drives its motor only while SECONDARY_HEARTBEAT (``0x02052C80``)
  frames with its bit set (bit N = device N [unconfirmed], PROTOCOLS.md) keep arriving; it
  disables ``heartbeat_timeout_s`` (default 0.1 s [unconfirmed]) after the last one, or at once
  when a heartbeat arrives with its bit clear. Disabled: the bridge follows the Idle Mode
  parameter (BRAKE: 0 V into the plant = shorted winding; COAST: ``None`` = bridge off); the
  setpoint resets to duty 0 and the PID state clears, so the host must send setpoints again.
* **roboRIO heartbeat** (``0x01011840``, any payload): every controller that sees it locks to it
  (STATUS_0 ``PRIMARY_HEARTBEAT_LOCK``) and ignores the Secondary Heartbeat until
  :meth:`EmulatedSpark.power_cycle`; the emulator does not emulate a roboRIO enabling it.
* **Setpoints**: DUTY_CYCLE, VOLTAGE, VELOCITY, POSITION (``SETPOINT`` in the controller's
  converted units, ``ARBITRARY_FEEDFORWARD`` in V or duty, ``PID_SLOT``). Other control types
  (current, Smart Motion, MAXMotion) are ignored and counted (``unsupported_frames``).
* **PID**, per control tick (1 ms): ``out = kP e + kI acc + kD (e - e_prev) + kFF setpoint``,
  ``acc`` the per-tick sum of ``e`` (reset outside a non-zero IZone, clamped by a non-zero
  I Max Accum), clamped to Output Min/Max; position error wrapped into ±span/2 when Position PID
  Wrap Enable is set (span = Max Input - Min Input). Gains act on converted units (REVLib 2025
  semantics [unconfirmed: REV's per-iteration I and D scaling]). Feedback: the Closed Loop
  Control Sensor parameter; DUTY_CYCLE = the absolute encoder, anything else = the motor's
  primary encoder. No velocity filtering, ramp rates, soft limits or voltage compensation.
* **Duty → voltage**: ``duty x bus voltage`` (the plant clips to the bus). Inverted flips the
  motor and the primary encoder together (brushless). **Smart current limit** (approximation):
  the limit goes linearly from Smart Current Stall Limit at 0 RPM to Free Limit at Smart Current
  Config RPM [unconfirmed interpretation]; the voltage is clamped to ``emf ± limit x R`` with the
  back-EMF estimated from the last applied voltage and current and R the motor's nominal winding
  resistance (NEO Vortex 12/211 Ω, NEO 550 12/100 Ω).
* **Encoders**: STATUS_2 = primary encoder, motor rotations since power-on x Position Conversion
  Factor and motor RPM x Velocity Conversion Factor. STATUS_5 = duty-cycle absolute encoder from
  the plant's raw (uninverted) reading: Duty Cycle Inverted, Duty Cycle Offset (0..1 turn), Zero
  Centered, then the Duty Cycle Position/Velocity Factors (native: rotations, RPM). A controller
  with no absolute encoder attached (the drives) reports 0.
* **Statuses**: STATUS_0..7 sent while enabled (SET_STATUSES_ENABLED; bit n = STATUS_n
  [unconfirmed]; defaults from the spec: 0 and 1 on) or forced (Force Enable Status n), at their
  period parameters 158-165 read as **ms** (PROTOCOLS.md). STATUS_3/4/6/7 carry zeros.
  LEGACY_STATUS_0 (every fault bit set, as REV does under 25+) every 1 s and UNIQUE_ID_BROADCAST
  (SPARK MAX every 1 s; SPARK Flex at a seeded irregular 1-2 s) cannot be disabled.
* **Faults**: STATUS_1 active faults/warnings and sticky bits (:meth:`EmulatedSpark.set_fault`);
  an active fault keeps the bridge disabled. CLEAR_FAULTS clears the sticky bits (active
  conditions stay until the cause goes). A power cycle sets HAS_RESET_STICKY_WARNING
  (``reset_warning_on_boot``) [unconfirmed that REV does so].
* **Parameters**: PARAMETER_WRITE → PARAMETER_WRITE_RESPONSE with the parameter's type and its
  value after the write, result codes as :class:`ResultCode`: unknown or reserved ID → INVALID_ID;
  a read-only parameter → ACCESS_MODE; a BOOL parameter given a value other than 0/1 →
  MISMATCHED_TYPE; NaN/inf for a FLOAT32, an enumeration value out of range, a CAN ID outside
  1..62 → INVALID. WRITE_PARAMETER_n_AND_m (two responses), READ_PARAMETER_n_AND_m and
  GET_PARAMETER_*_TYPES (remote requests; unknown IDs read 0), PERSIST_PARAMETERS (magic 15011;
  response after ``persist_delay_s``; a wrong magic is ignored), RESET_SAFE_PARAMETERS (magic
  36292: every writable parameter to its default except CAN ID, Motor Type, Idle Mode, Input
  Deadband and Duty Cycle Offset). A new CAN ID takes effect at once (replies come from it).
  Product Id (155) reads 2158 for a SPARK MAX and 2159 for a SPARK Flex (REV's product numbers
  REV-11-2158/2159 [unconfirmed as the parameter's encoding]): the way ``verify`` tells the
  controller type.
* **Remote requests**: GET_FIRMWARE_VERSION, GET_MOTOR_INTERFACE (:data:`MOTOR_INTERFACE`),
  READ_PARAMETER_* and GET_PARAMETER_*_TYPES answer
  only remote frames; following the simulator's socketcand convention (hil_sim/socketcand.py) a
  frame with DLC > 0 and no data bytes counts as a remote request too. Data frames on those IDs
  (another controller's replies) are ignored.
* **Firmware 24.x** (``firmware=(24, ...)``): answers nothing on the 25+ IDs except
  GET_FIRMWARE_VERSION (same ID and layout in 24.x [unconfirmed]; ``answers_firmware_request``
  False emulates one that answers nothing at all) and sends only its status on the legacy status
  0 ID, every 10 ms; the 24.x payload layout is not in the spec, so it is the LEGACY_STATUS_0
  encoding (every fault bit set). It never enables.
* **Silent** (``silent = True``): receives and sends nothing, never enables (unpowered, or
  unplugged from the bus).
"""

from __future__ import annotations

import enum
import math
import random
import re
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Final

import can

from hil_sim.realtime import RealTimeStepper
from hil_sim.swerve_plant import MODULE_NAMES as PLANT_MODULE_NAMES
from hil_sim.swerve_plant import ModuleReading, SwervePlant
from yor_host.hal import spark_frames as sf
from yor_host.hal.swerve_config import MODULE_NAMES, Role, SwerveConfig, load_swerve_config

_TWO_PI: Final[float] = 2.0 * math.pi
_RPM_PER_RADPS: Final[float] = 60.0 / _TWO_PI
DEFAULT_FIRMWARE: Final[tuple[int, int, int]] = (25, 1, 0)
DEFAULT_HEARTBEAT_TIMEOUT_S: Final[float] = 0.1  # [unconfirmed] PROTOCOLS.md: "~100 ms"
DEFAULT_CONTROL_PERIOD_S: Final[float] = 0.001  # the SPARK's ~1 kHz internal loop
LEGACY_STATUS_PERIOD_S: Final[float] = 1.0  # spec defaultPeriodMs of LEGACY_STATUS_0
OLD_FIRMWARE_STATUS_PERIOD_S: Final[float] = 0.010  # a 24.x controller's status 0
N_STATUS: Final[int] = 8
MOTOR_RESISTANCE_OHM: Final[Mapping[str, float]] = {
    "SPARK_FLEX": 12.0 / 211.0,  # NEO Vortex: nominal V / stall current (datasheet, approx.)
    "SPARK_MAX": 12.0 / 100.0,  # NEO 550
}


class SparkKind(enum.StrEnum):
    SPARK_MAX = "SPARK_MAX"
    SPARK_FLEX = "SPARK_FLEX"


# REV product numbers REV-11-2158 (SPARK MAX) and REV-11-2159 (SPARK Flex) as the value of
# parameter 155 "Product Id" [unconfirmed encoding]. The host's verify must use the same table.
PRODUCT_ID: Final[Mapping[SparkKind, int]] = {SparkKind.SPARK_MAX: 2158,
                                              SparkKind.SPARK_FLEX: 2159}

# GET_MOTOR_INTERFACE (spec: 0 none, 1 SPARK Flex Dock / SPARK MAX, 2 SPARK Flex standard motor
# interface; sensor 0 UVW, 1 quadrature, 2 quadrature (integrated)). A Flex driving a Vortex
# directly uses its standard interface; the sensor types are [unconfirmed] for these motors.
MOTOR_INTERFACE: Final[Mapping[SparkKind, int]] = {SparkKind.SPARK_MAX: 1,
                                                   SparkKind.SPARK_FLEX: 2}
PRIMARY_SENSOR_TYPE: Final[Mapping[SparkKind, int]] = {SparkKind.SPARK_MAX: 0,
                                                       SparkKind.SPARK_FLEX: 2}


class ResultCode(enum.IntEnum):
    """PARAMETER_WRITE_RESPONSE.RESULT_CODE (the spec's list)."""

    SUCCESS = 0
    INVALID_ID = 1
    MISMATCHED_TYPE = 2
    ACCESS_MODE = 3
    INVALID = 4
    NOT_IMPLEMENTED = 5


class ControlType(enum.IntEnum):
    """The control types the emulator follows (ordinals of REV's ControlType enumeration)."""

    DUTY_CYCLE = 0
    VELOCITY = 1
    VOLTAGE = 2
    POSITION = 3


_SETPOINT_FRAMES: Final[Mapping[str, ControlType]] = {
    "DUTY_CYCLE_SETPOINT": ControlType.DUTY_CYCLE,
    "VELOCITY_SETPOINT": ControlType.VELOCITY,
    "VOLTAGE_SETPOINT": ControlType.VOLTAGE,
    "POSITION_SETPOINT": ControlType.POSITION,
}
_UNSUPPORTED_SETPOINTS: Final[frozenset[str]] = frozenset(
    ("CURRENT_SETPOINT", "SMART_VELOCITY_SETPOINT", "SMART_MOTION_SETPOINT",
     "MAXMOTION_POSITION_SETPOINT", "MAXMOTION_VELOCITY_SETPOINT")
)
_PAIR = re.compile(r"(READ|WRITE)_PARAMETER_(\d+)_AND_(\d+)")
_TYPES = re.compile(r"GET_PARAMETER_(\d+)_TO_(\d+)_TYPES")
# Parameters RESET_SAFE_PARAMETERS keeps (spec description of the frame).
_RESET_SAFE_KEEP: Final[tuple[str, ...]] = ("CAN ID", "Motor Type", "Idle Mode", "Input Deadband",
                                            "Duty Cycle Offset")
_FAULT_NAMES: Final[tuple[str, ...]] = tuple(
    s.name for s in sf.frame("STATUS_1").signals
    if s.type is sf.SignalType.BOOL and s.bit_position < 8
)
_WARNING_NAMES: Final[tuple[str, ...]] = tuple(
    s.name for s in sf.frame("STATUS_1").signals
    if s.type is sf.SignalType.BOOL and 16 <= s.bit_position < 24
)
# active fault/warning -> its sticky twin (OTHER_FAULT -> OTHER_STICKY_FAULT), checked on import
_STICKY_NAME: Final[Mapping[str, str]] = {
    n: sf.frame("STATUS_1").signal(
        n.replace("_FAULT", "_STICKY_FAULT") if n.endswith("_FAULT")
        else n.replace("_WARNING", "_STICKY_WARNING")).name
    for n in _FAULT_NAMES + _WARNING_NAMES
}


def _pid(name: str) -> int:
    return sf.parameter(name).id


P_CAN_ID = _pid("CAN ID")
P_MOTOR_TYPE = _pid("Motor Type")
P_IDLE_MODE = _pid("Idle Mode")
P_SENSOR = _pid("Closed Loop Control Sensor")
P_INVERTED = _pid("Inverted")
P_STALL_LIMIT = _pid("Smart Current Stall Limit")
P_FREE_LIMIT = _pid("Smart Current Free Limit")
P_LIMIT_RPM = _pid("Smart Current Config")
P_POS_FACTOR = _pid("Position Conversion Factor")
P_VEL_FACTOR = _pid("Velocity Conversion Factor")
P_DC_POS_FACTOR = _pid("Duty Cycle Position Factor")
P_DC_VEL_FACTOR = _pid("Duty Cycle Velocity Factor")
P_DC_INVERTED = _pid("Duty Cycle Inverted")
P_DC_OFFSET = _pid("Duty Cycle Offset")
P_DC_ZERO_CENTERED = _pid("Duty Cycle Zero Centered")
P_WRAP = _pid("Position PID Wrap Enable")
P_WRAP_MIN = _pid("Position PID Min Input")
P_WRAP_MAX = _pid("Position PID Max Input")
P_PRODUCT_ID = _pid("Product Id")
P_CONTROL_TYPE = _pid("Control Type")
P_STATUS_PERIOD = tuple(_pid(f"Status {n} Period") for n in range(N_STATUS))
P_FORCE_STATUS = tuple(_pid(f"Force Enable Status {n}") for n in range(N_STATUS))
SENSOR_DUTY_CYCLE: Final[int] = sf.enum_value("Sensor", "DUTY_CYCLE")
IDLE_BRAKE: Final[int] = sf.enum_value("IdleMode", "BRAKE")


@dataclass(frozen=True)
class _Gains:
    kp: int
    ki: int
    kd: int
    kf: int
    izone: int
    out_min: int
    out_max: int
    i_max: int


_SLOTS: Final[tuple[_Gains, ...]] = tuple(
    _Gains(_pid(f"P {k}"), _pid(f"I {k}"), _pid(f"D {k}"), _pid(f"F {k}"), _pid(f"IZone {k}"),
           _pid(f"Output Min {k}"), _pid(f"Output Max {k}"), _pid(f"I Max Accum {k}"))
    for k in range(4)
)


@dataclass(frozen=True)
class MotorSensors:
    """What one controller's sensors see, in the plant's motor direction (before Inverted).

    ``abs_raw_rot``/``abs_raw_velocity_rpm``: the duty-cycle absolute encoder before the
    controller's inversion, rotations in [0, 1) and RPM; None when none is attached.
    """

    position_rot: float
    velocity_rpm: float
    current_a: float
    voltage_v: float
    temperature_c: float
    abs_raw_rot: float | None = None
    abs_raw_velocity_rpm: float | None = None


_NO_SENSORS = MotorSensors(0.0, 0.0, 0.0, 0.0, 25.0)


def _is_remote(msg: can.Message) -> bool:
    """A remote request: a real RTR, or DLC > 0 without data (the socketcand convention)."""
    return bool(msg.is_remote_frame) or (msg.dlc > 0 and len(msg.data) == 0)


def _zeros(frame: sf.FrameDef) -> dict[str, object]:
    """Every required signal of a frame at 0 (for statuses the emulator has no data for)."""
    return {s.name: 0 for s in frame.signals if s.default() is None}


def _wrap_error(error: float, span: float) -> float:
    return error - span * math.floor(error / span + 0.5)


class EmulatedSpark:
    """One emulated SPARK MAX / SPARK Flex (see the module docstring for its behaviour).

    Plant-agnostic: :meth:`receive` takes a frame and returns the replies, :meth:`control` runs
    one control tick from :class:`MotorSensors` and returns the motor voltage (None = bridge
    off), :meth:`periodic` returns the status frames due. :class:`EmulatedBase` drives these.
    """

    def __init__(
        self,
        device_id: int,
        kind: SparkKind | str,
        *,
        firmware: tuple[int, int, int] = DEFAULT_FIRMWARE,
        params: Mapping[int, int | float | bool] | None = None,
        unique_id: int = 0x52455600,
        heartbeat_timeout_s: float = DEFAULT_HEARTBEAT_TIMEOUT_S,
        motor_resistance_ohm: float | None = None,
        persist_delay_s: float = 0.0,
        reset_warning_on_boot: bool = True,
        hw_rev: int = 0,
        label: str = "",
        now_s: float = 0.0,
    ) -> None:
        self.kind = SparkKind(kind)
        self.firmware = firmware
        self.unique_id = unique_id & 0xFFFFFFFF
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.motor_resistance_ohm = (motor_resistance_ohm if motor_resistance_ohm is not None
                                     else MOTOR_RESISTANCE_OHM[self.kind.value])
        self.persist_delay_s = persist_delay_s
        self.reset_warning_on_boot = reset_warning_on_boot
        self.hw_rev = hw_rev
        self.label = label or f"{self.kind.value}#{device_id}"
        self.silent = False
        self.answers_firmware_request = True
        # counters (for tests and `yor faults` reports)
        self.unsupported_frames = 0
        self.persist_count = 0
        self.frames_received = 0
        self._raw: dict[int, int] = {}
        self._val: dict[int, int | float | bool] = {}
        for p in sf.PARAMETERS.values():
            self._store(p.id, sf.pack_parameter_value(p.id, p.default))
        self._store(P_PRODUCT_ID, PRODUCT_ID[self.kind])
        self._store(P_CAN_ID, sf.pack_parameter_value(P_CAN_ID, device_id))
        for key, value in (params or {}).items():
            self._store(key, sf.pack_parameter_value(key, value))
        self._persisted: dict[int, int] = dict(self._raw)
        self._rng = random.Random(self.unique_id)
        self._uid_period_s = 1.0
        self._active: set[str] = set()
        self._sticky: set[str] = set()
        self._scheduled: list[tuple[float, can.Message]] = []
        self._now = now_s
        self._hb_last: float | None = None
        self.heartbeat_locked = False
        self.power_cycle(now_s)

    # -- parameters -------------------------------------------------------------------------

    def _store(self, param_id: int, raw: int) -> None:
        self._raw[param_id] = raw
        self._val[param_id] = sf.unpack_parameter_value(param_id, raw)

    def parameter(self, key: int | str) -> int | float | bool:
        """The current (volatile) typed value of a parameter, by ID or REV's name."""
        return self._val[sf.parameter(key).id]

    def raw_parameter(self, key: int | str) -> int:
        return self._raw[sf.parameter(key).id]

    def set_parameter(self, key: int | str, value: int | float | bool,
                      persist: bool = True) -> None:
        """Set a parameter directly (misconfiguration on purpose; no frame, no checks but type).

        ``persist``: also into the persisted table (as if written and persisted long ago).
        """
        p = sf.parameter(key)
        self._store(p.id, sf.pack_parameter_value(p.id, value))
        if persist:
            self._persisted[p.id] = self._raw[p.id]

    def persisted_parameter(self, key: int | str) -> int | float | bool:
        p = sf.parameter(key)
        return sf.unpack_parameter_value(p.id, self._persisted[p.id])

    @property
    def device_id(self) -> int:
        """The CAN ID the controller answers on (its CAN ID parameter)."""
        return int(self._val[P_CAN_ID])

    def _f(self, param_id: int) -> float:
        return float(self._val[param_id])

    def _write(self, param_id: int, raw: int) -> ResultCode:
        p = sf.PARAMETERS.get(param_id)
        if p is None:
            return ResultCode.INVALID_ID
        if not p.writable:
            return ResultCode.ACCESS_MODE
        value = sf.unpack_parameter_value(param_id, raw)
        if p.type is sf.ParamType.BOOL and raw not in (0, 1):
            return ResultCode.MISMATCHED_TYPE
        if isinstance(value, float) and not math.isfinite(value):
            return ResultCode.INVALID
        if p.enum is not None and isinstance(value, int) and not 0 <= value < len(
                sf.PARAMETER_ENUMS[p.enum]):
            return ResultCode.INVALID
        if param_id == P_CAN_ID and not sf.DEVICE_ID_MIN <= int(value) <= sf.DEVICE_ID_MAX:
            return ResultCode.INVALID
        self._store(param_id, raw)
        return ResultCode.SUCCESS

    def _write_response(self, replying_id: int, param_id: int, code: ResultCode) -> can.Message:
        p = sf.PARAMETERS.get(param_id)
        return sf.message(
            "PARAMETER_WRITE_RESPONSE", replying_id, PARAMETER_ID=param_id,
            PARAMETER_TYPE=0 if p is None else int(p.type),
            VALUE=self._raw.get(param_id, 0), RESULT_CODE=int(code),
        )

    # -- faults -----------------------------------------------------------------------------

    def set_fault(self, name: str, active: bool = True, sticky: bool = True) -> None:
        """Raise (or, ``active=False``, end) a STATUS_1 fault/warning condition by signal name.

        ``name``: e.g. ``"DRV_FAULT"`` or ``"OVERCURRENT_WARNING"``; ``sticky`` also latches
        the sticky bit, which stays until CLEAR_FAULTS. An active fault keeps the bridge off.
        """
        if name not in _FAULT_NAMES and name not in _WARNING_NAMES:
            raise ValueError(f"{name!r} is not a STATUS_1 fault or warning: "
                             f"{list(_FAULT_NAMES + _WARNING_NAMES)}")
        if active:
            self._active.add(name)
            if sticky:
                self._sticky.add(name)
        else:
            self._active.discard(name)

    def clear_faults(self) -> None:
        """What CLEAR_FAULTS does: the sticky bits go; active conditions stay."""
        self._sticky.clear()

    @property
    def active_faults(self) -> frozenset[str]:
        return frozenset(self._active)

    @property
    def sticky_faults(self) -> frozenset[str]:
        return frozenset(self._sticky)

    # -- power and enable -------------------------------------------------------------------

    def power_cycle(self, now_s: float | None = None) -> None:
        """Reboot: persisted parameters back, statuses to defaults, heartbeat lock gone,
        encoders restart at 0, setpoint duty 0, sticky faults kept (REV keeps them over a
        reset [unconfirmed]) plus HAS_RESET_STICKY_WARNING."""
        if now_s is not None:
            self._now = now_s
        for pid, raw in self._persisted.items():
            self._store(pid, raw)
        self.heartbeat_locked = False
        self._hb_last = None
        self._status_enabled = sum(
            1 << n for n in range(N_STATUS)
            if sf.frame(f"STATUS_{n}").enabled_by_default
        )
        self._next_due: dict[str, float] = {}
        self._encoder_zero_rot: float | None = None  # set at the first control tick
        self._scheduled = []
        self._reset_control()
        if self.reset_warning_on_boot:
            self._sticky.add("HAS_RESET_WARNING")

    def _reset_control(self) -> None:
        self.control_type = ControlType.DUTY_CYCLE
        self.setpoint = 0.0
        self._arb_ff = 0.0
        self._arb_ff_duty = True
        self._slot = 0
        self._i_acc = 0.0
        self._e_prev: float | None = None
        self.applied_output = 0.0

    @property
    def speaks_25(self) -> bool:
        return self.firmware[0] >= 25

    def is_enabled(self, now_s: float) -> bool:
        """Whether the bridge may drive: heartbeat fresh, not locked, no active fault."""
        if self.silent or not self.speaks_25 or self.heartbeat_locked or self._hb_last is None:
            return False
        if any(f in _FAULT_NAMES for f in self._active):
            return False
        return now_s - self._hb_last <= self.heartbeat_timeout_s + 1e-9

    @property
    def status_enabled_bitfield(self) -> int:
        forced = sum(1 << n for n in range(N_STATUS) if self._val[P_FORCE_STATUS[n]])
        return self._status_enabled | forced

    # -- frames in --------------------------------------------------------------------------

    def receive(self, msg: can.Message, now_s: float) -> list[can.Message]:
        """Handle one bus frame at ``now_s``; the replies to send (maybe none)."""
        if self.silent or msg.is_error_frame or not msg.is_extended_id:
            return []
        self._now = now_s
        if msg.arbitration_id == sf.ROBORIO_HEARTBEAT_ID:
            self.heartbeat_locked = True
            return []
        found = sf.identify(msg.arbitration_id)
        if found is None:
            return []
        frame, dev = found
        remote = _is_remote(msg)
        if frame.name == sf.HEARTBEAT_FRAME:
            if dev == 0 and self.speaks_25 and not remote and len(msg.data) == frame.length:
                field = int(sf.decode(frame.name, msg.data)["ENABLED_SPARKS_BITFIELD"])
                if field >> self.device_id & 1:
                    self._hb_last = now_s
                else:
                    self._hb_last = None
            return []
        if not frame.addressed or dev != self.device_id:
            return []
        self.frames_received += 1
        if frame.is_rtr:
            return self._remote(frame, remote) if remote else []
        if not self.speaks_25 or remote or len(msg.data) != frame.length:
            return []
        return self._command(frame.name, sf.decode(frame.name, msg.data), now_s)

    def _remote(self, frame: sf.FrameDef, remote: bool) -> list[can.Message]:
        me = self.device_id
        if frame.name == "GET_FIRMWARE_VERSION":
            if not self.answers_firmware_request:
                return []
            major, minor, build = self.firmware
            return [sf.message(frame.name, me, MAJOR=major, MINOR=minor, BUILD=build,
                               DEBUG_BUILD=0, HW_REV=self.hw_rev)]
        if not self.speaks_25:
            return []
        if frame.name == "GET_MOTOR_INTERFACE":
            return [sf.message(frame.name, me, MOTOR_INTERFACE=MOTOR_INTERFACE[self.kind],
                               PRIMARY_SENSOR_TYPE=PRIMARY_SENSOR_TYPE[self.kind])]
        if m := _PAIR.fullmatch(frame.name):
            if m.group(1) == "READ":
                a, b = int(m.group(2)), int(m.group(3))
                return [sf.message(frame.name, me, FIRST_PARAMETER_VALUE=self._raw.get(a, 0),
                                   SECOND_PARAMETER_VALUE=self._raw.get(b, 0))]
        if m := _TYPES.fullmatch(frame.name):
            first = int(m.group(1))
            types = {}
            for k in range(16):
                p = sf.PARAMETERS.get(first + k)
                types[f"TYPE_{k}"] = 0 if p is None else int(p.type)
            return [sf.message(frame.name, me, **types)]
        self.unsupported_frames += 1
        return []

    def _command(self, name: str, values: Mapping[str, sf.Value],
                 now_s: float) -> list[can.Message]:
        me = self.device_id
        if name in _SETPOINT_FRAMES:
            ctype = _SETPOINT_FRAMES[name]
            setpoint = float(values["SETPOINT"])
            if not math.isfinite(setpoint):
                return []
            if ctype is not self.control_type:
                self._i_acc, self._e_prev = 0.0, None
            self.control_type = ctype
            self.setpoint = setpoint
            self._arb_ff = float(values["ARBITRARY_FEEDFORWARD"])
            self._arb_ff_duty = bool(values["ARBITRARY_FEEDFORWARD_UNITS"])
            self._slot = int(values["PID_SLOT"])
            self._store(P_CONTROL_TYPE, int(ctype))
            return []
        if name == "PARAMETER_WRITE":
            pid = int(values["PARAMETER_ID"])
            code = self._write(pid, int(values["VALUE"]))
            return [self._write_response(me, pid, code)]
        if m := _PAIR.fullmatch(name):
            out = []
            for pid, key in ((int(m.group(2)), "FIRST_PARAMETER_VALUE"),
                             (int(m.group(3)), "SECOND_PARAMETER_VALUE")):
                code = self._write(pid, int(values[key]))
                out.append(self._write_response(me, pid, code))
            return out
        if name == "PERSIST_PARAMETERS":
            if int(values["MAGIC_NUMBER"]) == 15011:
                self._persisted = dict(self._raw)
                self.persist_count += 1
                reply = sf.message("PERSIST_PARAMETERS_RESPONSE", me, RESULT_CODE=0)
                if self.persist_delay_s > 0.0:
                    self._scheduled.append((now_s + self.persist_delay_s, reply))
                    return []
                return [reply]
            return []
        if name == "RESET_SAFE_PARAMETERS":
            keep = {sf.parameter(k).id for k in _RESET_SAFE_KEEP}
            for p in sf.PARAMETERS.values():
                if p.writable and p.id not in keep:
                    self._store(p.id, sf.pack_parameter_value(p.id, p.default))
            return [sf.message("RESET_SAFE_PARAMETERS_RESPONSE", me, RESULT_CODE=0)]
        if name == "SET_STATUSES_ENABLED":
            mask = int(values["MASK"])
            bits = int(values["ENABLED_BITFIELD"])
            valid = (1 << N_STATUS) - 1
            self._status_enabled = (self._status_enabled & ~mask | bits & mask) & valid
            bad = bits & mask & ~valid
            return [sf.message("SET_STATUSES_ENABLED_RESPONSE", me, RESULT_CODE=int(bad != 0),
                               SPECIFIED_MASK=mask,
                               ENABLED_BITFIELD=self.status_enabled_bitfield)]
        if name == "CLEAR_FAULTS":
            self.clear_faults()
            return []
        self.unsupported_frames += 1  # _UNSUPPORTED_SETPOINTS and every other command
        return []

    # -- control ----------------------------------------------------------------------------

    def _primary(self, s: MotorSensors) -> tuple[float, float]:
        """Primary encoder (position, velocity) in converted units, the controller's sign."""
        if self._encoder_zero_rot is None:
            self._encoder_zero_rot = s.position_rot
        sign = -1.0 if self._val[P_INVERTED] else 1.0
        return (sign * (s.position_rot - self._encoder_zero_rot) * self._f(P_POS_FACTOR),
                sign * s.velocity_rpm * self._f(P_VEL_FACTOR))

    def _absolute(self, s: MotorSensors) -> tuple[float, float]:
        """Duty-cycle absolute encoder (position, velocity) in converted units."""
        if s.abs_raw_rot is None or s.abs_raw_velocity_rpm is None:
            return 0.0, 0.0
        rot, rpm = s.abs_raw_rot, s.abs_raw_velocity_rpm
        if self._val[P_DC_INVERTED]:
            rot, rpm = 1.0 - rot, -rpm
        rot = (rot - self._f(P_DC_OFFSET)) % 1.0
        if self._val[P_DC_ZERO_CENTERED] and rot >= 0.5:
            rot -= 1.0
        return rot * self._f(P_DC_POS_FACTOR), rpm * self._f(P_DC_VEL_FACTOR)

    def _feedback(self, s: MotorSensors) -> tuple[float, float]:
        if self._val[P_SENSOR] == SENSOR_DUTY_CYCLE:
            return self._absolute(s)
        return self._primary(s)

    def _pid_output(self, error: float) -> float:
        g = _SLOTS[self._slot]
        izone, i_max = self._f(g.izone), self._f(g.i_max)
        self._i_acc += error
        if izone > 0.0 and abs(error) > izone:
            self._i_acc = 0.0
        if i_max > 0.0:
            self._i_acc = min(max(self._i_acc, -i_max), i_max)
        d = 0.0 if self._e_prev is None else error - self._e_prev
        self._e_prev = error
        out = (self._f(g.kp) * error + self._f(g.ki) * self._i_acc + self._f(g.kd) * d
               + self._f(g.kf) * self.setpoint)
        return min(max(out, self._f(g.out_min)), self._f(g.out_max))

    def _smart_limit_a(self, rpm: float) -> float:
        stall, free = self._f(P_STALL_LIMIT), self._f(P_FREE_LIMIT)
        limit_rpm = self._f(P_LIMIT_RPM)
        frac = 1.0 if limit_rpm <= 0.0 else min(1.0, abs(rpm) / limit_rpm)
        return stall + (free - stall) * frac

    def control(self, s: MotorSensors, bus_v: float, now_s: float) -> float | None:
        """One control tick at ``now_s``: the motor terminal voltage (None: bridge off)."""
        self._now = now_s
        if self._encoder_zero_rot is None:
            self._encoder_zero_rot = s.position_rot
        brake = self._val[P_IDLE_MODE] == IDLE_BRAKE
        if not self.is_enabled(now_s):
            if self.control_type is not ControlType.DUTY_CYCLE or self.setpoint != 0.0:
                self._reset_control()
            self._i_acc, self._e_prev = 0.0, None
            self.applied_output = 0.0
            return 0.0 if brake else None
        v = max(bus_v, 1e-3)
        ctype = self.control_type
        if ctype is ControlType.DUTY_CYCLE:
            duty = self.setpoint
        elif ctype is ControlType.VOLTAGE:
            duty = self.setpoint / v
        else:
            position, velocity = self._feedback(s)
            if ctype is ControlType.VELOCITY:
                error = self.setpoint - velocity
            else:
                error = self.setpoint - position
                if self._val[P_WRAP]:
                    span = self._f(P_WRAP_MAX) - self._f(P_WRAP_MIN)
                    if span > 0.0:
                        error = _wrap_error(error, span)
            duty = self._pid_output(error)
        duty += self._arb_ff if self._arb_ff_duty else self._arb_ff / v
        duty = min(max(duty, -1.0), 1.0)
        # smart current limit, in the plant's motor direction
        sign = -1.0 if self._val[P_INVERTED] else 1.0
        u = sign * duty * v
        r = self.motor_resistance_ohm
        emf = s.voltage_v - s.current_a * r
        limit = self._smart_limit_a(s.velocity_rpm)
        u = min(max(u, emf - limit * r, -v), emf + limit * r, v)
        self.applied_output = sign * u / v
        if self.applied_output == 0.0 and not brake:
            return None
        return u

    # -- frames out -------------------------------------------------------------------------

    def _due(self, name: str, period_s: float, now_s: float) -> bool:
        """Whether frame ``name`` is due at ``now_s``; the first one goes out at once. The phase
        is kept; periods missed in a long gap are skipped, not sent in a burst."""
        due = self._next_due.get(name)
        if due is not None and due > now_s + period_s:  # the period was shortened
            due = self._next_due[name] = now_s + period_s
        if due is not None and now_s + 1e-9 < due:
            return False
        nxt = now_s + period_s if due is None else due + period_s
        self._next_due[name] = nxt if nxt > now_s + 1e-9 else now_s + period_s
        return True

    def periodic(self, now_s: float, s: MotorSensors, bus_v: float) -> list[can.Message]:
        """The status frames (and delayed replies) due at ``now_s``."""
        if self.silent:
            return []
        me = self.device_id
        out: list[can.Message] = []
        if self._scheduled:
            out.extend(msg for due, msg in self._scheduled if due <= now_s + 1e-9)
            self._scheduled = [(d, m) for d, m in self._scheduled if d > now_s + 1e-9]
        if not self.speaks_25:
            if self._due("LEGACY_STATUS_0", OLD_FIRMWARE_STATUS_PERIOD_S, now_s):
                out.append(sf.message("LEGACY_STATUS_0", me))
            return out
        if self._due("LEGACY_STATUS_0", LEGACY_STATUS_PERIOD_S, now_s):
            out.append(sf.message("LEGACY_STATUS_0", me))
        if self._due("UNIQUE_ID_BROADCAST", self._uid_period_s, now_s):
            out.append(sf.message("UNIQUE_ID_BROADCAST", me, UNIQUE_ID=self.unique_id))
            if self.kind is SparkKind.SPARK_FLEX:  # irregular, to avoid collisions
                self._uid_period_s = self._rng.uniform(1.0, 2.0)
                self._next_due["UNIQUE_ID_BROADCAST"] = now_s + self._uid_period_s
        enabled = self.status_enabled_bitfield
        for n in range(N_STATUS):
            name = f"STATUS_{n}"
            if not enabled >> n & 1:
                self._next_due.pop(name, None)
                continue
            period_s = max(1, int(self._val[P_STATUS_PERIOD[n]])) / 1000.0
            if self._due(name, period_s, now_s):
                out.append(self._status(n, s, bus_v))
        return out

    def _status(self, n: int, s: MotorSensors, bus_v: float) -> can.Message:
        me = self.device_id
        name = f"STATUS_{n}"
        if n == 0:
            f = sf.frame(name)
            return sf.message(
                name, me,
                APPLIED_OUTPUT=f.signal("APPLIED_OUTPUT").clamp(self.applied_output),
                VOLTAGE=f.signal("VOLTAGE").clamp(bus_v),
                CURRENT=f.signal("CURRENT").clamp(abs(s.current_a)),
                MOTOR_TEMPERATURE=f.signal("MOTOR_TEMPERATURE").clamp(round(s.temperature_c)),
                INVERTED=bool(self._val[P_INVERTED]),
                PRIMARY_HEARTBEAT_LOCK=self.heartbeat_locked,
            )
        if n == 1:
            bits: dict[str, object] = dict.fromkeys(self._active, True)
            for k in self._sticky:
                bits[_STICKY_NAME[k]] = True
            return sf.message(name, me, RESERVED_ACTIVES=0, RESERVED_STICKIES=0, **bits)
        if n == 2:
            pos, vel = self._primary(s)
            return sf.message(name, me, PRIMARY_ENCODER_VELOCITY=vel,
                              PRIMARY_ENCODER_POSITION=pos)
        if n == 5:
            pos, vel = self._absolute(s)
            return sf.message(name, me, DUTY_CYCLE_ENCODER_VELOCITY=vel,
                              DUTY_CYCLE_ENCODER_POSITION=pos)
        return sf.message(name, me, **_zeros(sf.frame(name)))


# -- the base ---------------------------------------------------------------------------------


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
        self._readings = plant.module_readings()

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
        for k, (module, r) in enumerate(zip(MODULE_NAMES, readings, strict=True)):
            out[(module, Role.DRIVE)] = MotorSensors(
                r.drive_position_rot, r.drive_velocity_rpm, r.drive_current_a,
                r.drive_voltage_v, r.drive_temperature_c)
            raw_vel = -r.azimuth_abs_velocity_radps if inverted[k] else r.azimuth_abs_velocity_radps
            out[(module, Role.AZIMUTH)] = MotorSensors(
                r.azimuth_motor_position_rot, r.azimuth_motor_velocity_rpm, r.azimuth_current_a,
                r.azimuth_voltage_v, r.azimuth_temperature_c,
                abs_raw_rot=(r.azimuth_abs_raw_rad / _TWO_PI) % 1.0,
                abs_raw_velocity_rpm=raw_vel * _RPM_PER_RADPS)
        return out

    def _tick(self, dt: float) -> None:
        t = self.time_s
        sensors = self._sensors(self._readings)
        bus_v = self.plant.bus_voltage_v
        drive: list[float | None] = []
        azimuth: list[float | None] = []
        for module in MODULE_NAMES:
            drive.append(self.controllers[(module, Role.DRIVE)].control(
                sensors[(module, Role.DRIVE)], bus_v, t))
            azimuth.append(self.controllers[(module, Role.AZIMUTH)].control(
                sensors[(module, Role.AZIMUTH)], bus_v, t))
        self.plant.set_voltages(drive, azimuth)
        self.plant.step(dt)
        self._ticks += 1
        t = self.time_s
        self._readings = self.plant.module_readings()
        sensors = self._sensors(self._readings)
        bus_v = self.plant.bus_voltage_v
        out: list[can.Message] = []
        for key, c in self.controllers.items():
            out.extend(c.periodic(t, sensors[key], bus_v))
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


__all__ = [
    "DEFAULT_CONTROL_PERIOD_S", "DEFAULT_FIRMWARE", "DEFAULT_HEARTBEAT_TIMEOUT_S",
    "MOTOR_INTERFACE", "PRIMARY_SENSOR_TYPE", "PRODUCT_ID",
    "ControlType", "EmulatedBase", "EmulatedBaseThread", "EmulatedSpark", "MotorSensors",
    "ResultCode", "SparkKind",
]
