"""An emulated SPARK's device model: the closed loop and output stage that drive the plant's motor.

:class:`MotorController` runs one control tick (the SPARK's ~1 kHz loop) from what the motor's
sensors see (:class:`MotorSensors`) and returns the motor terminal voltage for the swerve plant.
It reads its configuration from the controller's :class:`hil_sim.spark.params.ParameterTable`
every tick, as a SPARK does. Behaviour, and where it is an assumption ([unconfirmed]: no primary
source found):

* **Setpoints**: DUTY_CYCLE, VOLTAGE, VELOCITY, POSITION (``SETPOINT`` in the controller's
  converted units, ``ARBITRARY_FEEDFORWARD`` in V or duty, ``PID_SLOT``).
* **PID**, per control tick (1 ms): ``out = kP e + kI acc + kD (e - e_prev) + kFF setpoint``,
  ``acc`` the per-tick sum of ``e`` (reset outside a non-zero IZone, clamped by a non-zero
  I Max Accum), clamped to Output Min/Max; position error wrapped into ±span/2 when Position PID
  Wrap Enable is set (span = Max Input - Min Input). Gains act on converted units (REVLib 2025
  semantics [unconfirmed: REV's per-iteration I and D scaling]). Feedback: the Closed Loop
  Control Sensor parameter; DUTY_CYCLE = the absolute encoder, anything else = the motor's
  primary encoder. No velocity filtering, ramp rates, soft limits or voltage compensation.
* **Disabled**: the bridge follows the Idle Mode parameter (BRAKE: 0 V into the plant = shorted
  winding; COAST: ``None`` = bridge off); the setpoint resets to duty 0 and the PID state
  clears, so the host must send setpoints again.
* **Duty → voltage**: ``duty x bus voltage`` (the plant clips to the bus). Inverted flips the
  motor and the primary encoder together (brushless). **Smart current limit** (approximation):
  the limit goes linearly from Smart Current Stall Limit at 0 RPM to Free Limit at Smart Current
  Config RPM [unconfirmed interpretation]; the voltage is clamped to ``emf ± limit x R`` with the
  back-EMF estimated from the last applied voltage and current and R the motor's nominal winding
  resistance (NEO Vortex 12/211 Ω, NEO 550 12/100 Ω).
* **Encoders**: the primary encoder reads motor rotations since power-on x Position Conversion
  Factor and motor RPM x Velocity Conversion Factor. The duty-cycle absolute encoder reads the
  plant's raw (uninverted) value through Duty Cycle Inverted, Duty Cycle Offset (0..1 turn), Zero
  Centered, then the Duty Cycle Position/Velocity Factors (native: rotations, RPM). A controller
  with no absolute encoder attached (the drives) reports 0.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final

from hil_sim.spark.params import (
    IDLE_BRAKE,
    P_CONTROL_TYPE,
    P_DC_INVERTED,
    P_DC_OFFSET,
    P_DC_POS_FACTOR,
    P_DC_VEL_FACTOR,
    P_DC_ZERO_CENTERED,
    P_FREE_LIMIT,
    P_IDLE_MODE,
    P_INVERTED,
    P_LIMIT_RPM,
    P_POS_FACTOR,
    P_SENSOR,
    P_STALL_LIMIT,
    P_VEL_FACTOR,
    P_WRAP,
    P_WRAP_MAX,
    P_WRAP_MIN,
    SENSOR_DUTY_CYCLE,
    SLOTS,
    ParameterTable,
)

DEFAULT_CONTROL_PERIOD_S: Final[float] = 0.001  # the SPARK's ~1 kHz internal loop
MOTOR_RESISTANCE_OHM: Final[Mapping[str, float]] = {
    "SPARK_FLEX": 12.0 / 211.0,  # NEO Vortex: nominal V / stall current (datasheet, approx.)
    "SPARK_MAX": 12.0 / 100.0,  # NEO 550
}


class ControlType(enum.IntEnum):
    """The control types the emulator follows (ordinals of REV's ControlType enumeration)."""

    DUTY_CYCLE = 0
    VELOCITY = 1
    VOLTAGE = 2
    POSITION = 3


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


def _wrap_error(error: float, span: float) -> float:
    return error - span * math.floor(error / span + 0.5)


class MotorController:
    """The closed loop of one controller over ``params`` (see the module docstring)."""

    def __init__(self, params: ParameterTable, motor_resistance_ohm: float) -> None:
        self.params = params
        self._val = params.values
        self._f = params.f
        self.motor_resistance_ohm = motor_resistance_ohm
        self.power_on()

    def power_on(self) -> None:
        """Encoders restart at 0 (at the next reading), setpoint duty 0."""
        self._encoder_zero_rot: float | None = None
        self.reset()

    def reset(self) -> None:
        """Setpoint back to duty 0, PID state cleared."""
        self.control_type = ControlType.DUTY_CYCLE
        self.setpoint = 0.0
        self._arb_ff = 0.0
        self._arb_ff_duty = True
        self._slot = 0
        self._i_acc = 0.0
        self._e_prev: float | None = None
        self.applied_output = 0.0

    def set_setpoint(self, ctype: ControlType, setpoint: float, arb_ff: float,
                     arb_ff_duty: bool, slot: int) -> None:
        """A setpoint frame; a change of control type clears the PID state."""
        if ctype is not self.control_type:
            self._i_acc, self._e_prev = 0.0, None
        self.control_type = ctype
        self.setpoint = setpoint
        self._arb_ff = arb_ff
        self._arb_ff_duty = arb_ff_duty
        self._slot = slot
        self.params.store(P_CONTROL_TYPE, int(ctype))

    # -- encoders ---------------------------------------------------------------------------

    def primary(self, s: MotorSensors) -> tuple[float, float]:
        """Primary encoder (position, velocity) in converted units, the controller's sign."""
        if self._encoder_zero_rot is None:
            self._encoder_zero_rot = s.position_rot
        sign = -1.0 if self._val[P_INVERTED] else 1.0
        return (sign * (s.position_rot - self._encoder_zero_rot) * self._f(P_POS_FACTOR),
                sign * s.velocity_rpm * self._f(P_VEL_FACTOR))

    def absolute(self, s: MotorSensors) -> tuple[float, float]:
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
            return self.absolute(s)
        return self.primary(s)

    # -- control ----------------------------------------------------------------------------

    def _pid_output(self, error: float) -> float:
        g = SLOTS[self._slot]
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

    def step(self, s: MotorSensors, bus_v: float, enabled: bool) -> float | None:
        """One control tick: the motor terminal voltage (None: bridge off)."""
        if self._encoder_zero_rot is None:
            self._encoder_zero_rot = s.position_rot
        brake = self._val[P_IDLE_MODE] == IDLE_BRAKE
        if not enabled:
            if self.control_type is not ControlType.DUTY_CYCLE or self.setpoint != 0.0:
                self.reset()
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


__all__ = ["DEFAULT_CONTROL_PERIOD_S", "MOTOR_RESISTANCE_OHM", "ControlType", "MotorController",
           "MotorSensors"]
