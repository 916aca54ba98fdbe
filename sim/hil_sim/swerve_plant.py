"""Physical plant of YOR's swerve base: 8 motors, 4 MAXSwerve modules, tyres, chassis, battery.

The emulated SPARK controllers sit on top of this model: they apply terminal voltages (duty x bus
voltage) and read back what the real controllers' sensors would see. REP-103 throughout: x forward,
y left, yaw counter-clockwise seen from above; module order FL, FR, RR, RL at (+-L, +-W); a module
heading ``theta`` of 0 rolls the wheel along the chassis +x axis, positive ``theta`` is CCW.

Model
-----
* Motors (drive: NEO Vortex, azimuth: NEO 550) are brushless DC motors approximated as
  permanent-magnet DC motors, inductance neglected (L/R is tens of microseconds, far below a
  substep), from four datasheet numbers: ``R = V / I_stall``, ``k_t = T_stall / I_stall``,
  ``k_e = (V - I_free R) / w_free`` and a viscous loss ``b = k_t I_free / w_free`` that draws the
  free current at free speed. Winding current ``i = (u - k_e w) / R``. A bridge that is off
  (``None`` voltage: a disabled SPARK in coast mode) carries no current; 0 V is a shorted winding
  (brake mode). A lumped thermal mass per motor heats with ``i^2 R`` (the thermal constants are
  estimates, for the status frames' temperature, not a datasheet model).
* Drive train: motor -> module reduction ``45*22 / (pinion*15)`` -> wheel. Rotor inertia reflected
  (``J_rotor G^2``) plus the wheel's own; gear friction as a Coulomb torque at the motor shaft.
* Azimuth: motor -> ``azimuth_reduction`` -> module, rotor + module inertia, Coulomb friction of the
  bearings plus the tyre's scrub torque (``mu N r_scrub``, also while rolling: conservative),
  viscous motor loss. The through-bore absolute encoder reads the module angle directly. The
  contact patch is on the steering axis (no caster); drive/steer gear coupling is neglected.
* Tyres: each contact's slip velocity ``s = v_contact - r w e`` (``e`` the wheel heading in the
  world) produces ``F = -C s`` with an anisotropic damping ``C`` (longitudinal along ``e``,
  cornering across it) set so that the force reaches ``mu N`` at the given slip ratio / slip angle,
  ``N = m g / 4``; the force is clipped to the friction circle ``|F| <= mu N``. Rolling resistance
  ``c_rr N`` (plus the gear friction) opposes the wheel's spin. Wheels that disagree (modules
  fighting) slide: the sliding power ``-F . s`` is accounted per module (``slip_power_w``,
  ``slip_energy_j``) and never makes the integration fail.
* Chassis: a planar rigid body (mass, yaw inertia) in the world; no weight transfer, no air drag.
* Battery: ``V_bus = V_oc - R_int I_bus`` with ``I_bus = sum(u i) / V_bus`` (lossless bridges) plus
  other loads, solved by Newton iteration each substep; commanded voltages are clipped to the bus.
  Regeneration raises the bus; body-diode conduction of an off bridge is neglected (it needs a
  back-EMF above the bus, i.e. the wheels driven beyond free speed).

Integration: equal substeps of at most ``max_substep_s``. The 7 coupled velocities (chassis vx, vy,
wz in the world and the four wheel spins) take a linearly implicit (backward Euler) step: the
wheels are eliminated analytically (Schur complement) and a 3x3 system is solved by Cholesky.
Saturation (friction circle, rolling resistance) scales each damping by ``lam = min(1, limit /
|force|)``, iterated to 1 %: every iterate is an implicit step with dissipative forces only, so the
integration is stable at any step and kinetic energy only grows through the motors. Positions
follow with the new velocities (semi-implicit Euler), so encoder positions are exactly the sum of
velocity x substep. The azimuth is a scalar implicit step per module with exact Coulomb stick/slip.

Datasheet values are approximate published figures (REV product pages, as quoted in the project's
brief): NEO Vortex free speed ~6784 RPM, stall torque ~3.6 N m, stall current ~211 A, free current
~3.6 A at 12 V; NEO 550 ~11000 RPM, ~0.97 N m, ~100 A, ~1.4 A. MAXSwerve azimuth reduction
9424/203 (~46.42:1) is REV's stated figure, not verified here. Values marked [estimate] have no
primary source and are engineering guesses: tune them against the robot.
"""

from __future__ import annotations

import dataclasses
import math
import random
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from yor_host.core.errors import RefusedError
from yor_host.kinematics.swerve import YOR_HALF_LENGTH_M, YOR_HALF_WIDTH_M

N_MODULES = 4
MODULE_NAMES = ("FL", "FR", "RR", "RL")
_TWO_PI = 2.0 * math.pi
_RPM_PER_RADPS = 60.0 / _TWO_PI
# The friction fixed point: iterations per substep and the relative change that ends them. An
# unconverged iterate is still a stable, dissipative step; only the force magnitude is off.
_MAX_FRICTION_ITERATIONS = 12
_FRICTION_TOLERANCE = 0.01


class SwervePlantError(RefusedError):
    """A parameter or an input the swerve plant cannot accept."""


class Pose2D(NamedTuple):
    """Planar pose in the world: position [m], yaw [rad] in (-pi, pi]."""

    x_m: float
    y_m: float
    yaw_rad: float


class Twist2D(NamedTuple):
    """Planar velocity: linear [m/s] and yaw rate [rad/s], in the frame its owner states."""

    vx_mps: float
    vy_mps: float
    wz_radps: float


@dataclass(frozen=True)
class ModuleReading:
    """What one module's two SPARKs and their sensors report (plus slip bookkeeping).

    ``drive_position_rot``/``drive_velocity_rpm``: the SPARK Flex primary (motor) encoder, motor
    rotations and motor RPM, no conversion factor. ``azimuth_abs_rad`` in [0, 2 pi): the absolute
    encoder after the module's inversion and zero offset; ``azimuth_abs_raw_rad`` the same sensor
    without inversion (an emulator applying its own inversion setting uses the raw one).
    """

    drive_position_rot: float
    drive_velocity_rpm: float
    drive_current_a: float
    drive_voltage_v: float
    drive_temperature_c: float
    azimuth_abs_rad: float
    azimuth_abs_raw_rad: float
    azimuth_abs_velocity_radps: float
    azimuth_motor_position_rot: float
    azimuth_motor_velocity_rpm: float
    azimuth_current_a: float
    azimuth_voltage_v: float
    azimuth_temperature_c: float
    slip_speed_mps: float
    slip_power_w: float
    slip_energy_j: float


def _default_offsets() -> tuple[float, float, float, float]:
    # Non-zero "as assembled" offsets so that code which forgets calibration fails visibly.
    return (1.2, 4.0, 2.6, 5.5)


@dataclass(frozen=True)
class SwervePlantParams:
    """Nominal parameters (SI unless the name says otherwise). See the module docstring."""

    # Drive motor, NEO Vortex (approximate datasheet values).
    drive_free_speed_rpm: float = 6784.0
    drive_stall_torque_nm: float = 3.6
    drive_stall_current_a: float = 211.0
    drive_free_current_a: float = 3.6
    drive_nominal_v: float = 12.0
    drive_rotor_inertia_kgm2: float = 7.0e-5  # [estimate]
    drive_gear_coulomb_nm: float = 0.01  # at the motor shaft [estimate]
    drive_pinion_teeth: int = 14
    wheel_diameter_m: float = 0.0762
    wheel_inertia_kgm2: float = 2.0e-4  # wheel + bevel gear about the axle [estimate]
    # Azimuth motor, NEO 550 (approximate datasheet values).
    azimuth_free_speed_rpm: float = 11000.0
    azimuth_stall_torque_nm: float = 0.97
    azimuth_stall_current_a: float = 100.0
    azimuth_free_current_a: float = 1.4
    azimuth_nominal_v: float = 12.0
    azimuth_rotor_inertia_kgm2: float = 8.0e-6  # [estimate]
    azimuth_reduction: float = 9424.0 / 203.0  # REV's figure, ~46.42:1 (approximate)
    azimuth_module_inertia_kgm2: float = 1.5e-3  # about the steering axis [estimate]
    azimuth_coulomb_nm: float = 0.3  # bearings and gears, at the module [estimate]
    azimuth_scrub_radius_m: float = 0.008  # effective lever of the tyre's scrub torque [estimate]
    # +1: positive azimuth voltage turns the module CCW (theta increases).
    azimuth_motor_sign: int = 1
    # True as in REV's MAXSwerve template (the raw sensor counts the other way than the module).
    azimuth_encoder_inverted: tuple[bool, bool, bool, bool] = (True, True, True, True)
    # Reading (after inversion) = wrap(theta - offset): the host must subtract the offset.
    azimuth_encoder_offset_rad: tuple[float, float, float, float] = dataclasses.field(
        default_factory=_default_offsets
    )
    # Chassis.
    mass_kg: float = 30.0  # with lift and arms (brief: 25-35 kg)
    yaw_inertia_kgm2: float = 1.2  # [estimate]; a uniform 0.43 x 0.345 m box of 30 kg: 0.76
    half_length_m: float = YOR_HALF_LENGTH_M
    half_width_m: float = YOR_HALF_WIDTH_M
    gravity_mps2: float = 9.81
    # Tyres [estimates].
    tire_friction_coeff: float = 0.9
    rolling_resistance_coeff: float = 0.015
    slip_ratio_at_peak: float = 0.15
    slip_angle_at_peak_rad: float = 0.14
    slip_reference_speed_mps: float = 0.1  # regularises the slip at standstill
    rolling_band_mps: float = 0.005  # below this wheel surface speed, rolling resistance is linear
    azimuth_friction_band_radps: float = 0.02
    # Battery and bus.
    battery_open_circuit_v: float = 12.0
    battery_internal_resistance_ohm: float = 0.02  # battery + wiring [estimate]
    other_load_current_a: float = 0.0  # arms, computer, ... on the same battery
    # Thermal [estimates].
    ambient_temperature_c: float = 25.0
    drive_thermal_capacitance_j_per_k: float = 150.0
    drive_thermal_resistance_k_per_w: float = 1.0
    azimuth_thermal_capacitance_j_per_k: float = 50.0
    azimuth_thermal_resistance_k_per_w: float = 3.0
    # Seeded variation and integration.
    variation_frac: float = 0.10
    wheel_diameter_variation_frac: float = 0.0  # tread wear; 0: geometry is exact
    max_substep_s: float = 0.002

    @property
    def drive_reduction(self) -> float:
        """Motor revolutions per wheel revolution: 45*22 / (pinion*15)."""
        return 45.0 * 22.0 / (self.drive_pinion_teeth * 15.0)

    @property
    def free_ground_speed_mps(self) -> float:
        """Unloaded top speed at the nominal voltage: free speed x circumference / reduction."""
        return self.drive_free_speed_rpm / 60.0 / self.drive_reduction * math.pi * (
            self.wheel_diameter_m
        )

    def module_positions_m(self) -> tuple[tuple[float, float], ...]:
        """Module contact points (x, y) in the chassis frame, order FL, FR, RR, RL."""
        el, w = self.half_length_m, self.half_width_m
        return ((el, w), (el, -w), (-el, -w), (-el, w))

    def validate(self) -> None:
        """Raise SwervePlantError naming the first bad parameter."""
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                if len(v) != N_MODULES:
                    raise SwervePlantError(f"{f.name} must have {N_MODULES} entries, got {v!r}")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise SwervePlantError(f"{f.name} must be a finite number, got {v!r}")
            if f.name == "azimuth_motor_sign":
                if v not in (1, -1):
                    raise SwervePlantError(f"azimuth_motor_sign must be +1 or -1, got {v!r}")
            elif f.name in ("variation_frac", "wheel_diameter_variation_frac"):
                if not 0.0 <= v < 0.5:
                    raise SwervePlantError(f"{f.name} must be in [0, 0.5), got {v!r}")
            elif f.name in ("other_load_current_a", "drive_gear_coulomb_nm", "azimuth_coulomb_nm",
                            "rolling_resistance_coeff", "azimuth_scrub_radius_m"):
                if v < 0.0:
                    raise SwervePlantError(f"{f.name} must be >= 0, got {v!r}")
            elif f.name != "ambient_temperature_c" and v <= 0.0:
                raise SwervePlantError(f"{f.name} must be > 0, got {v!r}")
        for name in ("drive", "azimuth"):
            free_a = getattr(self, f"{name}_free_current_a")
            stall_a = getattr(self, f"{name}_stall_current_a")
            if free_a >= stall_a:
                raise SwervePlantError(
                    f"{name}_free_current_a ({free_a}) must be below {name}_stall_current_a"
                    f" ({stall_a})"
                )
        for i, off in enumerate(self.azimuth_encoder_offset_rad):
            if not math.isfinite(off):
                raise SwervePlantError(f"azimuth_encoder_offset_rad[{i}] must be finite: {off!r}")


def on_blocks(params: SwervePlantParams | None = None) -> SwervePlantParams:
    """``params`` (default: nominal) for the base lifted onto blocks, wheels in the air: the tyres
    touch nothing (no traction, no rolling resistance, no scrub torque on the steering), so a
    wheel spins and a module turns without moving the chassis (``yor swerve verify --motion``)."""
    p = params if params is not None else SwervePlantParams()
    return dataclasses.replace(p, tire_friction_coeff=1e-9, rolling_resistance_coeff=0.0)


class _Motors:
    """Per-module motor constants derived from datasheet numbers (lists of 4)."""

    def __init__(self, free_rpm: list[float], stall_nm: list[float], stall_a: list[float],
                 free_a: list[float], nominal_v: float) -> None:
        self.r_ohm = [nominal_v / ia for ia in stall_a]
        self.kt = [t / ia for t, ia in zip(stall_nm, stall_a, strict=True)]
        w_free = [rpm / _RPM_PER_RADPS for rpm in free_rpm]
        self.ke = [(nominal_v - fa * r) / w
                   for fa, r, w in zip(free_a, self.r_ohm, w_free, strict=True)]
        self.b = [kt * fa / w for kt, fa, w in zip(self.kt, free_a, w_free, strict=True)]


def _wrap_2pi(a: float) -> float:
    r = math.fmod(a, _TWO_PI)
    if r < 0.0:
        r += _TWO_PI
    return 0.0 if r >= _TWO_PI else r  # r + 2 pi can round up to exactly 2 pi


def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


class SwervePlant:
    """The swerve base as a physical model. Explicit time: nothing happens outside ``step(dt)``.

    ``seed=None`` uses the nominal parameters; an integer seed multiplies each physical parameter
    (motor constants, inertias, frictions, mass, battery resistance; per module where it belongs
    to a module) by a factor drawn uniformly from [1 - v, 1 + v), ``v = params.variation_frac``,
    from Python's ``random.Random(seed)`` (the same sequence on every platform). Geometry, gear
    ratios and encoder offsets are not varied (tread wear only if
    ``wheel_diameter_variation_frac`` > 0).
    """

    def __init__(self, params: SwervePlantParams | None = None, seed: int | None = None) -> None:
        p = params if params is not None else SwervePlantParams()
        p.validate()
        self.params = p
        self.seed = seed
        rng = random.Random(seed) if seed is not None else None
        var = p.variation_frac

        def vary(nominal: float, n: int = N_MODULES) -> list[float]:
            if rng is None:
                return [float(nominal)] * n
            return [nominal * rng.uniform(1.0 - var, 1.0 + var) for _ in range(n)]

        def vary1(nominal: float) -> float:
            return vary(nominal, 1)[0]

        # The order of draws is fixed: changing it changes every seeded plant.
        self._drive = _Motors(vary(p.drive_free_speed_rpm), vary(p.drive_stall_torque_nm),
                              vary(p.drive_stall_current_a), vary(p.drive_free_current_a),
                              p.drive_nominal_v)
        self._az = _Motors(vary(p.azimuth_free_speed_rpm), vary(p.azimuth_stall_torque_nm),
                           vary(p.azimuth_stall_current_a), vary(p.azimuth_free_current_a),
                           p.azimuth_nominal_v)
        g = p.drive_reduction
        g_az = p.azimuth_reduction
        self._g, self._g_az = g, g_az
        self._sgn_az = float(p.azimuth_motor_sign)
        self._j_wheel = [jw + jr * g * g for jw, jr in zip(
            vary(p.wheel_inertia_kgm2), vary(p.drive_rotor_inertia_kgm2), strict=True)]
        gear_coulomb_wheel = [c * g for c in vary(p.drive_gear_coulomb_nm)]
        self._j_az = [jm + jr * g_az * g_az for jm, jr in zip(
            vary(p.azimuth_module_inertia_kgm2), vary(p.azimuth_rotor_inertia_kgm2), strict=True)]
        az_coulomb = vary(p.azimuth_coulomb_nm)
        mu = vary(p.tire_friction_coeff)
        crr = vary(p.rolling_resistance_coeff)
        self._mass = vary1(p.mass_kg)
        self._iz = vary1(p.yaw_inertia_kgm2)
        self._r_int = vary1(p.battery_internal_resistance_ohm)
        self._c_th = vary(p.drive_thermal_capacitance_j_per_k) + vary(
            p.azimuth_thermal_capacitance_j_per_k)
        self._r_th = vary(p.drive_thermal_resistance_k_per_w) + vary(
            p.azimuth_thermal_resistance_k_per_w)
        dv = p.wheel_diameter_variation_frac
        self._r_wheel = [0.5 * p.wheel_diameter_m * (rng.uniform(1.0 - dv, 1.0 + dv)
                                                     if rng is not None and dv > 0.0 else 1.0)
                         for _ in range(N_MODULES)]
        normal_n = self._mass * p.gravity_mps2 / N_MODULES
        self._fmax = [m * normal_n for m in mu]
        self._rr_limit_nm = [c * normal_n * r + gc for c, r, gc in zip(
            crr, self._r_wheel, gear_coulomb_wheel, strict=True)]
        self._rr_band_radps = [p.rolling_band_mps / r for r in self._r_wheel]
        self._az_fric_limit_nm = [c + f * p.azimuth_scrub_radius_m
                                  for c, f in zip(az_coulomb, self._fmax, strict=True)]
        self._r_all = self._drive.r_ohm + self._az.r_ohm
        self._ke_all = self._drive.ke + self._az.ke
        self._inv_slip_ratio = 1.0 / p.slip_ratio_at_peak
        self._inv_tan_slip_angle = 1.0 / math.tan(p.slip_angle_at_peak_rad)
        self._pos_body = p.module_positions_m()
        self._cmd: list[float | None] = [0.0] * (2 * N_MODULES)
        self.reset()

    # -- commands and time ------------------------------------------------------------------

    def reset(self, pose: Sequence[float] = (0.0, 0.0, 0.0),
              module_headings_rad: Sequence[float] | None = None) -> None:
        """Put the base at rest at ``pose`` (x_m, y_m, yaw_rad); encoders and heat start fresh.

        ``module_headings_rad``: the modules' physical headings (default all 0). The motor
        encoders restart at 0 (as a SPARK's do at power-on); the absolute encoder keeps reading
        the true module angle. Held voltages are cleared to 0 V.
        """
        if len(pose) != 3:
            raise SwervePlantError(f"pose must be (x_m, y_m, yaw_rad), got {pose!r}")
        x, y, yaw = (self._finite(c, "pose") for c in pose)
        heads = [0.0] * N_MODULES if module_headings_rad is None else self._vec4(
            module_headings_rad, "module_headings_rad")
        self._x, self._y, self._yaw = x, y, yaw
        self._q = [0.0, 0.0, 0.0]  # chassis vx, vy [m/s], wz [rad/s] in the world
        self._w = [0.0] * N_MODULES  # wheel spin [rad/s], positive rolls along the heading
        self._wheel_angle = [0.0] * N_MODULES
        self._theta = list(heads)
        self._theta0 = list(heads)
        self._w_az = [0.0] * N_MODULES
        self._i = [0.0] * (2 * N_MODULES)
        self._u_applied = [0.0] * (2 * N_MODULES)
        self._temp = [self.params.ambient_temperature_c] * (2 * N_MODULES)
        self._slip_speed = [0.0] * N_MODULES
        self._slip_power = [0.0] * N_MODULES
        self._slip_energy = [0.0] * N_MODULES
        self._lam = [1.0] * N_MODULES  # friction-circle scale of each tyre's damping
        self._bus_v = self.params.battery_open_circuit_v
        self._cmd = [0.0] * (2 * N_MODULES)
        self._time_s = 0.0
        self._fixed: tuple[object, ...] | None = None  # see step()
        self._version = getattr(self, "_version", 0) + 1  # +1 per substep run, and here
        self._readings: tuple[int, tuple[ModuleReading, ...]] | None = None

    @staticmethod
    def _finite(value: float, name: str) -> float:
        v = float(value)
        if not math.isfinite(v):
            raise SwervePlantError(f"{name} must be finite, got {value!r}")
        return v

    @classmethod
    def _vec4(cls, values: Sequence[float], name: str) -> list[float]:
        if len(values) != N_MODULES:
            raise SwervePlantError(f"{name} must have {N_MODULES} entries, got {len(values)}")
        return [cls._finite(v, name) for v in values]

    def set_voltages(self, drive_v: Sequence[float | None],
                     azimuth_v: Sequence[float | None]) -> None:
        """Motor terminal voltages [V] (duty x bus voltage), FL, FR, RR, RL; held until changed.

        ``None`` = bridge off (a disabled SPARK in coast mode): no current. 0.0 = shorted winding
        (brake mode). Values beyond the bus voltage are clipped to it at every substep.
        """
        cmd: list[float | None] = []
        for seq, name in ((drive_v, "drive_v"), (azimuth_v, "azimuth_v")):
            if len(seq) != N_MODULES:
                raise SwervePlantError(f"{name} must have {N_MODULES} entries, got {len(seq)}")
            cmd.extend(None if x is None else self._finite(x, name) for x in seq)
        self._cmd = cmd

    def step(self, dt: float) -> None:
        """Advance the plant by ``dt`` seconds in equal substeps of at most ``max_substep_s``."""
        if not (math.isfinite(dt) and dt >= 0.0):
            raise SwervePlantError(f"dt must be finite and >= 0, got {dt!r}")
        if dt == 0.0:
            return
        n = max(1, math.ceil(dt / self.params.max_substep_s - 1e-9))
        h = dt / n
        for _ in range(n):
            # A base at rest (no current, every speed exactly zero, at ambient temperature)
            # is a fixed point of the substep: once a substep has left every state variable
            # equal to what it was, the same substep (same h, parameters and voltages) from the same
            # state would again, so it is skipped until something differs (the state and the
            # outputs stay those of stepping it, up to the sign of a zero).
            key = (h, self.params, *self._cmd, *self._state())
            if key == self._fixed:
                continue
            self._substep(h)
            self._version += 1
            self._fixed = key if key[len(self._cmd) + 2:] == self._state() else None
        self._time_s += dt

    def _state(self) -> tuple[float | None, ...]:
        """Every variable a substep reads or writes, but the parameters and the voltages."""
        return (self._bus_v, self._x, self._y, self._yaw, *self._q, *self._w, *self._wheel_angle,
                *self._theta, *self._w_az, *self._i, *self._u_applied, *self._temp,
                *self._slip_speed, *self._slip_power, *self._slip_energy, *self._lam)

    # -- physics ----------------------------------------------------------------------------

    def _solve_bus(self, emf: list[float]) -> list[float]:
        """Terminal voltages clipped to the bus; updates the bus voltage. ``emf``: back-EMFs."""
        v_oc = self.params.battery_open_circuit_v
        r_int, other_a = self._r_int, self.params.other_load_current_a
        cmd, r_all = self._cmd, self._r_all
        v = self._bus_v
        for _ in range(4):  # Newton on g(V) = V - V_oc + R_int (P(V) / V + I_other)
            p_w = 0.0
            dp = 0.0  # d(P/V)/dV
            for c, e, r in zip(cmd, emf, r_all, strict=True):
                if c is None:
                    continue
                if abs(c) > v:  # clipped: u = +-V, u i / V = (V -+ e) / R
                    p_w += v * (v - _sign(c) * e) / r
                    dp += 1.0 / r
                else:
                    p_k = c * (c - e) / r
                    p_w += p_k
                    dp -= p_k / (v * v)
            g = v - v_oc + r_int * (p_w / v + other_a)
            dg = 1.0 + r_int * dp
            v_new = v - g / dg if dg > 0.1 else 0.5 * (v + v_oc - r_int * (p_w / v + other_a))
            v = min(max(v_new, 0.05 * v_oc), 2.0 * v_oc)
        self._bus_v = v
        return [0.0 if c is None else (c if abs(c) <= v else _sign(c) * v) for c in cmd]

    def _substep(self, h: float) -> None:
        nm = N_MODULES
        p = self.params
        d, az = self._drive, self._az
        g, g_az, sgn = self._g, self._g_az, self._sgn_az
        cmd = self._cmd
        w0 = self._w
        emf = [d.ke[k] * g * w0[k] for k in range(nm)] + [
            az.ke[k] * g_az * sgn * self._w_az[k] for k in range(nm)]
        u_term = self._solve_bus(emf)
        self._u_applied = u_term

        # Per wheel: a w = b - h r e.F  (a, b without the tyre); motor torque G kt u / R - D w.
        a_w: list[float] = []
        b_w: list[float] = []
        rr_damp: list[float] = []
        for k in range(nm):
            on = cmd[k] is not None
            damp = g * g * (d.b[k] + (d.kt[k] * d.ke[k] / d.r_ohm[k] if on else 0.0))
            a_w.append(self._j_wheel[k] + h * damp)
            b_w.append(self._j_wheel[k] * w0[k] + h * g * d.kt[k] * u_term[k] / d.r_ohm[k])
            rr_damp.append(self._rr_limit_nm[k] / self._rr_band_radps[k])

        # Contact geometry and tyre damping (start of substep).
        cy, sy = math.cos(self._yaw), math.sin(self._yaw)
        vx0, vy0, wz0 = self._q
        dxs: list[float] = []
        dys: list[float] = []
        exs: list[float] = []
        eys: list[float] = []
        c_long: list[float] = []
        c_lat: list[float] = []
        for k in range(nm):
            bx, by = self._pos_body[k]
            dx, dy = cy * bx - sy * by, sy * bx + cy * by
            hd = self._yaw + self._theta[k]
            dxs.append(dx)
            dys.append(dy)
            exs.append(math.cos(hd))
            eys.append(math.sin(hd))
            v_ref = max(math.hypot(vx0 - wz0 * dy, vy0 + wz0 * dx),
                        self._r_wheel[k] * abs(w0[k]), p.slip_reference_speed_mps)
            c_long.append(self._fmax[k] * self._inv_slip_ratio / v_ref)
            c_lat.append(self._fmax[k] * self._inv_tan_slip_angle / v_ref)

        # Saturation as scaled damping: contact k applies F = -lam_k C_k s (lam_k in (0, 1]), the
        # rolling resistance -lam_rr_k c_rr w, with lam = min(1, limit / |unscaled force|) found
        # by fixed-point iteration (started from the last substep's lam and the wheel speed).
        # Every iterate is a dissipative, implicit step, and the direction of a sliding force is
        # implicit too, so a wheel sliding sideways still balances its drive torque along e.
        lam = self._lam
        lam_rr = [1.0 if rr_damp[k] * abs(w0[k]) <= self._rr_limit_nm[k]
                  else self._rr_limit_nm[k] / (rr_damp[k] * abs(w0[k])) for k in range(nm)]
        m, iz = self._mass, self._iz
        q = (vx0, vy0, wz0)
        w_new = list(w0)
        forces = [(0.0, 0.0)] * nm
        slip = [(0.0, 0.0)] * nm
        for _ in range(_MAX_FRICTION_ITERATIONS):
            # Chassis equations after eliminating the wheels (Schur complement), symmetric 3x3.
            a00, a11, a22 = m, m, iz
            a01 = a02 = a12 = 0.0
            r0, r1, r2 = m * vx0, m * vy0, iz * wz0
            a_k: list[float] = []
            for k in range(nm):
                ak = a_w[k] + h * lam_rr[k] * rr_damp[k]
                a_k.append(ak)
                dx, dy, ex, ey = dxs[k], dys[k], exs[k], eys[k]
                rk = self._r_wheel[k]
                cl, ct = lam[k] * c_long[k], lam[k] * c_lat[k]
                a_eff = ak + h * rk * rk * cl
                beta = cl * ak / a_eff  # tyre and wheel inertia in series, along e
                cxx = beta * ex * ex + ct * ey * ey
                cxy = (beta - ct) * ex * ey
                cyy = beta * ey * ey + ct * ex * ex
                t0 = -cxx * dy + cxy * dx
                t1 = -cxy * dy + cyy * dx
                a00 += h * cxx
                a01 += h * cxy
                a02 += h * t0
                a11 += h * cyy
                a12 += h * t1
                a22 += h * (-dy * t0 + dx * t1)
                f0 = cl * rk * b_w[k] / a_eff
                fx, fy = f0 * ex, f0 * ey
                r0 += h * fx
                r1 += h * fy
                r2 += h * (-dy * fx + dx * fy)
            q = _solve_sym3(a00, a01, a02, a11, a12, a22, r0, r1, r2)
            worst = 0.0
            for k in range(nm):
                dx, dy, ex, ey = dxs[k], dys[k], exs[k], eys[k]
                rk = self._r_wheel[k]
                vcx, vcy = q[0] - q[2] * dy, q[1] + q[2] * dx
                cl = lam[k] * c_long[k]
                wk = (b_w[k] + h * rk * cl * (ex * vcx + ey * vcy)) / (a_k[k] + h * rk * rk * cl)
                w_new[k] = wk
                sx, sy_ = vcx - rk * wk * ex, vcy - rk * wk * ey
                slip[k] = (sx, sy_)
                sl, st = ex * sx + ey * sy_, -ey * sx + ex * sy_
                ux = -(c_long[k] * sl * ex - c_lat[k] * st * ey)  # unscaled tyre force
                uy = -(c_long[k] * sl * ey + c_lat[k] * st * ex)
                forces[k] = (lam[k] * ux, lam[k] * uy)
                mag = math.hypot(ux, uy)
                new = 1.0 if mag <= self._fmax[k] else self._fmax[k] / mag
                worst = max(worst, abs(new - lam[k]) / new)
                lam[k] = new
                rr_w = rr_damp[k] * abs(wk)
                new = 1.0 if rr_w <= self._rr_limit_nm[k] else self._rr_limit_nm[k] / rr_w
                worst = max(worst, abs(new - lam_rr[k]) / new)
                lam_rr[k] = new
            if worst < _FRICTION_TOLERANCE:
                break

        slip_speed: list[float] = []
        slip_power: list[float] = []
        for k in range(nm):
            fx, fy = forces[k]
            sx, sy_ = slip[k]
            slip_speed.append(math.hypot(sx, sy_))
            pw = max(-(fx * sx + fy * sy_), 0.0)
            slip_power.append(pw)
            self._slip_energy[k] += pw * h
            self._wheel_angle[k] += h * w_new[k]
        self._slip_speed, self._slip_power = slip_speed, slip_power
        self._q = list(q)
        self._w = w_new
        self._x += h * q[0]
        self._y += h * q[1]
        self._yaw += h * q[2]

        # Azimuth: scalar implicit per module, Coulomb friction by a two-way active set.
        band_az = p.azimuth_friction_band_radps
        for k in range(nm):
            on = cmd[nm + k] is not None
            tau = sgn * g_az * az.kt[k] * u_term[nm + k] / az.r_ohm[k]
            damp = g_az * g_az * (az.b[k] + (az.kt[k] * az.ke[k] / az.r_ohm[k] if on else 0.0))
            lim = self._az_fric_limit_nm[k]
            ja = self._j_az[k]
            mom = ja * self._w_az[k] + h * tau
            w_lin = mom / (ja + h * (damp + lim / band_az))
            if abs(w_lin) <= band_az:
                wa = w_lin
            else:
                wa = (mom - h * lim * _sign(w_lin)) / (ja + h * damp)
                if _sign(wa) != _sign(w_lin):
                    wa = 0.0
            self._w_az[k] = wa
            self._theta[k] += h * wa

        # Currents with the end-of-substep back-EMF; heat.
        amb = p.ambient_temperature_c
        for j in range(2 * nm):
            if cmd[j] is None:
                self._i[j] = 0.0
            else:
                w_motor = g * w_new[j] if j < nm else sgn * g_az * self._w_az[j - nm]
                self._i[j] = (u_term[j] - self._ke_all[j] * w_motor) / self._r_all[j]
            i = self._i[j]
            heat = i * i * self._r_all[j] - (self._temp[j] - amb) / self._r_th[j]
            self._temp[j] += h * heat / self._c_th[j]

    # -- outputs ----------------------------------------------------------------------------

    def module_readings(self) -> tuple[ModuleReading, ...]:
        """Sensor readings of the four modules, FL, FR, RR, RL (the same tuple again while no
        substep has run: a base at rest, see step())."""
        if self._readings is not None and self._readings[0] == self._version:
            return self._readings[1]
        out = self._module_readings()
        self._readings = (self._version, out)
        return out

    def _module_readings(self) -> tuple[ModuleReading, ...]:
        nm = N_MODULES
        p = self.params
        sgn, g, g_az = self._sgn_az, self._g, self._g_az
        out = []
        for k in range(nm):
            raw = _wrap_2pi(p.azimuth_encoder_offset_rad[k] - self._theta[k])
            inv = p.azimuth_encoder_inverted[k]
            out.append(ModuleReading(
                drive_position_rot=g * self._wheel_angle[k] / _TWO_PI,
                drive_velocity_rpm=g * self._w[k] * _RPM_PER_RADPS,
                drive_current_a=self._i[k],
                drive_voltage_v=self._u_applied[k],
                drive_temperature_c=self._temp[k],
                azimuth_abs_rad=_wrap_2pi(-raw) if inv else raw,
                azimuth_abs_raw_rad=raw,
                azimuth_abs_velocity_radps=self._w_az[k] if inv else -self._w_az[k],
                azimuth_motor_position_rot=sgn * g_az * (self._theta[k] - self._theta0[k])
                / _TWO_PI,
                azimuth_motor_velocity_rpm=sgn * g_az * self._w_az[k] * _RPM_PER_RADPS,
                azimuth_current_a=self._i[nm + k],
                azimuth_voltage_v=self._u_applied[nm + k],
                azimuth_temperature_c=self._temp[nm + k],
                slip_speed_mps=self._slip_speed[k],
                slip_power_w=self._slip_power[k],
                slip_energy_j=self._slip_energy[k],
            ))
        return tuple(out)

    @property
    def time_s(self) -> float:
        """Simulated time since the last reset [s]."""
        return self._time_s

    @property
    def pose(self) -> Pose2D:
        """Ground-truth pose in the world, yaw wrapped to (-pi, pi]."""
        yaw = math.atan2(math.sin(self._yaw), math.cos(self._yaw))
        return Pose2D(self._x, self._y, math.pi if yaw == -math.pi else yaw)

    @property
    def yaw_unwrapped_rad(self) -> float:
        """Ground-truth yaw without wrapping (counts full turns) [rad]."""
        return self._yaw

    @property
    def twist_world(self) -> Twist2D:
        """Ground-truth chassis velocity in the world frame."""
        return Twist2D(self._q[0], self._q[1], self._q[2])

    @property
    def twist_body(self) -> Twist2D:
        """Ground-truth chassis velocity in the chassis frame (REP-103)."""
        c, s = math.cos(self._yaw), math.sin(self._yaw)
        vx, vy, wz = self._q
        return Twist2D(c * vx + s * vy, -s * vx + c * vy, wz)

    @property
    def bus_voltage_v(self) -> float:
        """Battery terminal (bus) voltage at the controllers [V]."""
        return self._bus_v

    @property
    def module_headings_rad(self) -> tuple[float, ...]:
        """Ground-truth module headings relative to the chassis, unwrapped [rad]."""
        return tuple(self._theta)

    @property
    def wheel_speeds_radps(self) -> tuple[float, ...]:
        """Ground-truth wheel spin rates [rad/s] (positive rolls along the heading)."""
        return tuple(self._w)

    def kinetic_energy_j(self, steering: bool = True) -> float:
        """Kinetic energy of chassis and wheels with drive rotors (and steering, if asked) [J]."""
        vx, vy, wz = self._q
        e = self._mass * (vx * vx + vy * vy) + self._iz * wz * wz
        e += sum(j * w * w for j, w in zip(self._j_wheel, self._w, strict=True))
        if steering:
            e += sum(j * w * w for j, w in zip(self._j_az, self._w_az, strict=True))
        return 0.5 * e

    def to_mujoco_qpos(self, z_m: float = 0.0) -> tuple[float, ...]:
        """The pose as a MuJoCo free-joint qpos: (x, y, z, qw, qx, qy, qz)."""
        half = 0.5 * self._yaw
        return (self._x, self._y, z_m, math.cos(half), 0.0, 0.0, math.sin(half))


def _solve_sym3(a00: float, a01: float, a02: float, a11: float, a12: float, a22: float,
                r0: float, r1: float, r2: float) -> tuple[float, float, float]:
    """Solve a symmetric positive-definite 3x3 system by Cholesky."""
    l00 = math.sqrt(a00)
    l10 = a01 / l00
    l20 = a02 / l00
    l11 = math.sqrt(a11 - l10 * l10)
    l21 = (a12 - l20 * l10) / l11
    l22 = math.sqrt(a22 - l20 * l20 - l21 * l21)
    y0 = r0 / l00
    y1 = (r1 - l10 * y0) / l11
    y2 = (r2 - l20 * y0 - l21 * y1) / l22
    x2 = y2 / l22
    x1 = (y1 - l21 * x2) / l11
    x0 = (y0 - l10 * x1 - l20 * x2) / l00
    return x0, x1, x2
