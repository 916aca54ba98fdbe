"""Physical plant of YOR's lift: DC motor, gearbox, self-locking lead screw, payload, end stops.

Runs unchanged under CPython (imported with ``hil_sim/mp`` on ``sys.path``) and the MicroPython
unix port (``MICROPYPATH=hil_sim/mp``), so it uses no dataclasses, typing, enum or numpy, and it
iterates over parameter names in fixed tuples (MicroPython dicts are unordered).

Model (everything reduced to the motor shaft, angle in rad, angular velocity ``w`` in rad/s):

* Electrical, averaged over the 20 kHz PWM period, inductance neglected (L/R is well below the
  1 ms substep): bridge enabled -> terminal voltage ``u = duty * supply_v`` and current
  ``i = (u - k_t * w) / R`` (the BTS7960 shorts the motor through its low sides during the PWM
  off-time, so duty 0 with the bridge enabled is a short: back-EMF braking). Bridge disabled
  (both enables low) -> open circuit, ``i = 0`` (coast; body-diode conduction is ignored, it needs
  a back-EMF above the supply, which this plant never reaches).
* Transmission: ``x = w_angle * k`` with ``k = screw_lead_m / (2 pi gear_ratio)`` m/rad.
* Lead screw (square-thread friction model): lead angle ``tan(lam) = lead / (pi d)``, friction
  angle ``tan(phi) = screw_friction_coeff``. To raise the weight ``W`` the nut needs an axial push
  ``W * tan(lam + phi) / tan(lam)``; to lower it, ``W * tan(phi - lam) / tan(lam)``, which is
  positive because ``phi > lam`` (self-locking, enforced at construction): the load alone can
  never back-drive the screw, so power always flows motor -> screw while the column slides and
  the gearbox loss is always a division by ``gear_efficiency``. Gravity therefore enters as a
  direction-dependent Coulomb torque: raising needs more torque than lowering, lowering is faster.
  The axial load is the static weight; the payload's own acceleration force is neglected (its
  reflected inertia, ``m k^2``, is about 1 % of the rotor's and is included in the inertia).
* Friction at the motor: Coulomb ``motor_coulomb_friction_nm`` plus viscous
  ``motor_viscous_friction_nms * w``. Breakaway (static) torque is ``stiction_factor`` times the
  sliding friction (screw and Coulomb); below ``stiction_band_mps`` of travel speed the column
  sticks unless the drive torque exceeds the breakaway torque in that direction.
* End stops at 0 and ``travel_m`` are rigid: the column stops there (velocity 0) and the motor
  stalls, drawing ``u / R``.
* Encoder: ``counts = floor(position_m * encoder_counts_per_m) + encoder_offset_counts + glitch``.
  20 counts/mm is consistent with a 4-pulse hall encoder decoded x4 (16 counts per motor rev),
  a 5:1 gearbox and a 4 mm lead: 16 * 5 / 0.004 m = 20000 counts/m.

Integration: fixed substeps of at most ``substep_s``; the velocity-proportional terms (back-EMF
and viscous) are implicit and friction is clipped at zero crossings, so any step size is stable.

Parameters (``LiftPlant.params``; names carry their units):

==============================  ==============================================================
supply_v                        H-bridge supply voltage [V] (not varied by the seed)
winding_resistance_ohm          motor winding + bridge resistance [ohm]
torque_constant_nm_per_a        motor torque constant [N m/A] = back-EMF constant [V s/rad]
rotor_inertia_kgm2              rotor + gear inertia at the motor shaft [kg m^2]
gear_ratio                      motor revolutions per screw revolution [-] (not varied)
gear_efficiency                 gearbox efficiency, 0 < eta <= 1 [-]
screw_lead_m                    screw travel per screw revolution [m/rev] (not varied)
screw_pitch_diameter_m          screw pitch diameter [m] (not varied)
screw_friction_coeff            effective thread friction coefficient (includes the thread-angle
                                wedge factor) [-]; must exceed lead / (pi d) (self-locking)
motor_coulomb_friction_nm       Coulomb friction of motor, gearbox and column guides at the
                                motor shaft [N m]
motor_viscous_friction_nms      viscous friction at the motor shaft [N m s/rad]
stiction_factor                 breakaway / sliding friction ratio, >= 1 [-]
stiction_band_mps               travel speed below which the column may stick [m/s]
payload_kg                      mass carried on the column: two arms + shoulder plate [kg]
column_moving_kg                moving mass of the telescopic column itself [kg]
gravity_mps2                    gravitational acceleration [m/s^2] (not varied)
travel_m                        stroke between the hard end stops [m] (not varied)
encoder_counts_per_m            quadrature counts per metre of travel [1/m] (not varied)
encoder_offset_counts           count at the bottom end; power-on need not read 0 [counts]
initial_position_m              travel from the bottom end at power-on [m]
substep_s                       longest integration substep [s]
==============================  ==============================================================

``LiftPlant(overrides=None, seed=None)``: with a seed, each parameter in ``VARIED`` is multiplied by
a factor in [0.8, 1.2) drawn from a 32-bit xorshift generator (identical under CPython and
MicroPython); ``overrides`` (name -> value) are applied after that and are exact.
"""

import math

DEFAULTS = {
    "supply_v": 24.0,
    "winding_resistance_ohm": 1.4,
    "torque_constant_nm_per_a": 0.040,
    "rotor_inertia_kgm2": 5.0e-6,
    "gear_ratio": 5.0,
    "gear_efficiency": 0.78,
    "screw_lead_m": 0.004,
    "screw_pitch_diameter_m": 0.010,
    "screw_friction_coeff": 0.21,
    "motor_coulomb_friction_nm": 0.02,
    "motor_viscous_friction_nms": 2.0e-6,
    "stiction_factor": 1.3,
    "stiction_band_mps": 1.0e-4,
    "payload_kg": 12.0,
    "column_moving_kg": 3.5,
    "gravity_mps2": 9.81,
    "travel_m": 0.64,
    "encoder_counts_per_m": 20000.0,
    "encoder_offset_counts": 1000,
    "initial_position_m": 0.20,
    "substep_s": 0.001,
}

# Fixed order: the seeded generator draws one factor per name, in this order.
NAMES = (
    "supply_v",
    "winding_resistance_ohm",
    "torque_constant_nm_per_a",
    "rotor_inertia_kgm2",
    "gear_ratio",
    "gear_efficiency",
    "screw_lead_m",
    "screw_pitch_diameter_m",
    "screw_friction_coeff",
    "motor_coulomb_friction_nm",
    "motor_viscous_friction_nms",
    "stiction_factor",
    "stiction_band_mps",
    "payload_kg",
    "column_moving_kg",
    "gravity_mps2",
    "travel_m",
    "encoder_counts_per_m",
    "encoder_offset_counts",
    "initial_position_m",
    "substep_s",
)

# Physical uncertainties the seed varies by +-20 %; geometry, supply and encoder are exact.
VARIED = (
    "winding_resistance_ohm",
    "torque_constant_nm_per_a",
    "rotor_inertia_kgm2",
    "gear_efficiency",
    "screw_friction_coeff",
    "motor_coulomb_friction_nm",
    "motor_viscous_friction_nms",
    "stiction_factor",
    "payload_kg",
    "column_moving_kg",
)

VARIATION = 0.2  # relative half-width of the seeded variation


class Xorshift32:
    """Tiny deterministic generator (Marsaglia xorshift32); same sequence on every interpreter."""

    def __init__(self, seed):
        s = (int(seed) * 2654435761 + 0x9E3779B9) & 0xFFFFFFFF
        self.state = s if s else 0x6D2B79F5
        for _ in range(4):  # decorrelate neighbouring seeds
            self.next_u32()

    def next_u32(self):
        x = self.state
        x ^= (x << 13) & 0xFFFFFFFF
        x ^= x >> 17
        x ^= (x << 5) & 0xFFFFFFFF
        self.state = x
        return x

    def uniform(self):
        """A float in [0, 1)."""
        return self.next_u32() / 4294967296.0


def _finite(v):
    return v == v and v not in (float("inf"), float("-inf"))


def make_params(overrides=None, seed=None):
    """The parameter dict for a plant: defaults, seeded variation, then exact overrides."""
    p = {}
    for name in NAMES:
        p[name] = DEFAULTS[name]
    if seed is not None:
        rng = Xorshift32(seed)
        for name in VARIED:
            p[name] = p[name] * (1.0 + VARIATION * (2.0 * rng.uniform() - 1.0))
    if overrides:
        for name in overrides:
            if name not in DEFAULTS:
                raise ValueError("unknown lift plant parameter %r" % (name,))
            value = overrides[name]
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError("lift plant parameter %s must be a number" % name)
            if name == "encoder_offset_counts":
                if not isinstance(value, int):
                    raise ValueError("encoder_offset_counts must be an int")
                p[name] = value
            else:
                p[name] = float(value)
    _check(p)
    return p


def _check(p):
    for name in NAMES:
        if not _finite(p[name]):
            raise ValueError("lift plant parameter %s must be finite, got %r" % (name, p[name]))
        if name not in ("encoder_offset_counts", "initial_position_m") and p[name] < 0.0:
            raise ValueError("lift plant parameter %s must be >= 0, got %r" % (name, p[name]))
    for name in ("winding_resistance_ohm", "torque_constant_nm_per_a", "rotor_inertia_kgm2",
                 "gear_ratio", "gear_efficiency", "screw_lead_m", "screw_pitch_diameter_m",
                 "travel_m", "encoder_counts_per_m", "substep_s"):
        if p[name] <= 0.0:
            raise ValueError("lift plant parameter %s must be > 0, got %r" % (name, p[name]))
    if p["gear_efficiency"] > 1.0:
        raise ValueError("gear_efficiency = %r exceeds 1" % (p["gear_efficiency"],))
    if p["stiction_factor"] < 1.0:
        raise ValueError("stiction_factor = %r is below 1" % (p["stiction_factor"],))
    tan_lead = p["screw_lead_m"] / (math.pi * p["screw_pitch_diameter_m"])
    if p["screw_friction_coeff"] <= tan_lead:
        raise ValueError(
            "screw_friction_coeff = %r does not exceed tan(lead angle) = %r: the screw would not "
            "be self-locking" % (p["screw_friction_coeff"], tan_lead))
    if tan_lead * p["screw_friction_coeff"] >= 1.0:
        raise ValueError("screw lead angle + friction angle reach 90 deg: the screw would jam")
    if not 0.0 <= p["initial_position_m"] <= p["travel_m"]:
        raise ValueError("initial_position_m = %r is outside 0..travel_m = %r"
                         % (p["initial_position_m"], p["travel_m"]))


class LiftPlant:
    """The lift column as seen from the H-bridge and the encoder.

    ``step(dt_s, duty_frac, enabled)`` advances time; ``duty_frac`` in [-1, 1] (+ = up) is the
    averaged bridge voltage over the supply; ``enabled`` False coasts (open circuit), True with
    duty 0 brakes (shorted terminals). State: ``position_m`` (travel from the bottom end [m]),
    ``velocity_mps`` [m/s], ``current_a`` [A], ``at_bottom``/``at_top``, ``time_s`` [s].
    """

    def __init__(self, overrides=None, seed=None):
        p = make_params(overrides, seed)
        self.params = p
        self.seed = seed
        r = p["winding_resistance_ohm"]
        kt = p["torque_constant_nm_per_a"]
        k = p["screw_lead_m"] / (2.0 * math.pi * p["gear_ratio"])  # m of travel per rad of motor
        mass = p["payload_kg"] + p["column_moving_kg"]
        weight = mass * p["gravity_mps2"]
        tan_lead = p["screw_lead_m"] / (math.pi * p["screw_pitch_diameter_m"])
        mu = p["screw_friction_coeff"]
        push_up = (1.0 + mu / tan_lead) / (1.0 - mu * tan_lead)  # axial push / W, raising
        push_down = (mu - tan_lead) / (1.0 + mu * tan_lead) / tan_lead  # axial push / W, lowering
        eta = p["gear_efficiency"]
        coulomb = p["motor_coulomb_friction_nm"]
        self._k = k
        self._r = r
        self._kt = kt
        self._supply = p["supply_v"]
        self._inertia = p["rotor_inertia_kgm2"] + mass * k * k
        self._visc = p["motor_viscous_friction_nms"]
        self._emf_damping = kt * kt / r  # N m s/rad with the bridge enabled
        self.friction_up_nm = weight * push_up * k / eta + coulomb  # sliding torque, raising
        self.friction_down_nm = weight * push_down * k / eta + coulomb  # sliding torque, lowering
        self._break_up = p["stiction_factor"] * self.friction_up_nm
        self._break_down = p["stiction_factor"] * self.friction_down_nm
        self._w_band = p["stiction_band_mps"] / k
        self._travel = p["travel_m"]
        self._cpm = p["encoder_counts_per_m"]
        self._substep = p["substep_s"]
        self._offset = p["encoder_offset_counts"]
        self._glitch = 0
        self._w = 0.0
        self.position_m = p["initial_position_m"]
        self.current_a = 0.0
        self.time_s = 0.0

    # -- state -------------------------------------------------------------------------------
    @property
    def velocity_mps(self):
        return self._w * self._k

    @property
    def at_bottom(self):
        return self.position_m <= 0.0

    @property
    def at_top(self):
        return self.position_m >= self._travel

    @property
    def stall_current_a(self):
        """Current with the rotor held and full supply across the winding [A]."""
        return self._supply / self._r

    def encoder_counts(self):
        """Quadrature count: floor(position * counts/m) + offset + injected glitches."""
        return int(math.floor(self.position_m * self._cpm)) + self._offset + self._glitch

    @property
    def supply_v(self):
        """The H-bridge supply voltage now [V]."""
        return self._supply

    def set_supply_v(self, volts):
        """Change the supply voltage (a sagging battery, a brown-out) [V]."""
        self._supply = float(volts)

    def inject_glitch(self, counts):
        """Add a permanent offset to the encoder count (lost or spurious edges)."""
        self._glitch += int(counts)

    # -- dynamics ----------------------------------------------------------------------------
    def step(self, dt_s, duty_frac, enabled):
        """Advance ``dt_s`` seconds with the bridge at ``duty_frac`` (clipped to [-1, 1])."""
        if not (_finite(dt_s) and dt_s >= 0.0):
            raise ValueError("dt_s must be finite and >= 0, got %r" % (dt_s,))
        if not _finite(duty_frac):
            raise ValueError("duty_frac must be finite, got %r" % (duty_frac,))
        if dt_s == 0.0:
            return
        n = int(math.ceil(dt_s / self._substep))
        if n < 1:
            n = 1
        h = dt_s / n
        if enabled:
            d = duty_frac
            if d > 1.0:
                d = 1.0
            elif d < -1.0:
                d = -1.0
            u = d * self._supply
            drive = self._kt * u / self._r  # motor torque at w = 0 [N m]
            damping = self._emf_damping + self._visc
        else:
            u = 0.0
            drive = 0.0
            damping = self._visc
        inertia = self._inertia
        k = self._k
        travel = self._travel
        w = self._w
        x = self.position_m
        for _ in range(n):
            if -self._w_band < w < self._w_band:
                # Stuck (or nearly): move only if the drive beats the breakaway torque.
                if drive > self._break_up and x < travel:
                    direction = 1
                elif drive < -self._break_down and x > 0.0:
                    direction = -1
                else:
                    w = 0.0
                    continue
            else:
                direction = 1 if w > 0.0 else -1
            friction = self.friction_up_nm if direction > 0 else -self.friction_down_nm
            w_new = (inertia * w + h * (drive - friction)) / (inertia + h * damping)
            if w_new * direction < 0.0:
                w_new = 0.0  # friction stops the column; it cannot reverse it
            x += 0.5 * h * k * (w + w_new)
            w = w_new
            if x <= 0.0:
                x = 0.0
                if w < 0.0:
                    w = 0.0
            elif x >= travel:
                x = travel
                if w > 0.0:
                    w = 0.0
        self._w = w
        self.position_m = x
        self.time_s += dt_s
        self.current_a = (u - self._kt * w) / self._r if enabled else 0.0
