"""Lift motion control as a step function: homing, position and velocity modes, limits, faults.

``LiftControl.step(now_ms, counts, estop_in)`` returns ``(duty, enable)``: duty is a signed int in
1/DUTY_FULL of full scale (+ = up, the BTS7960's RPWM input), enable False means both half-bridges
off (coast), enable True with duty 0 means brake. Travel is integer um from the homed bottom end.

Control law (position mode): an on-line trapezoidal reference (ref_pos, ref_vel) moves toward the
target at <= v_cruise with |accel| <= a_max; the velocity command is
v_cmd = ref_vel + kp_pos * (ref_pos - travel), clamped to +-v_max; a velocity PI with feed-forward
turns it into duty. Anti-windup: the integrator is clamped to +-i_max and frozen while the output
saturates in the integrating direction; the reference never leads the measured travel by more
than max_lag_um, so a long saturation cannot store a lurch in the reference either.

The speed cap holds on the measurement, whatever the gains (``_duty_limit``, firmware constants):
the column answers a duty change within a period, so the duty may grow only at GOV_SLEW_PER_S,
and from GOV_ON of the cap up it is bounded by what the windowed speed and the duty that produced
it say reaches GOV_T of the cap; a measured speed above the cap can only lower it. Above the cap by
OVERSPEED_MARGIN_UM_S for OVERSPEED_MS while driving latches ``overspeed``.

Homing takes a stall as the bottom end only on evidence (``_homing``, ``_home_verdict``): it first
backs off up HOME_BACKOFF_UM (the encoder must count, in the right direction), then descends at
v_home_um_s onto the end stop with the duty held to HOME_DUTY_MAX; the stall is accepted only when
the counts moved in at least one direction (else ``homing_no_counts``: a dead encoder or a jammed
column), the descent covered at least the back-off, the column stopped abruptly from speed as at a
rigid end stop (a gradual stop is something being squeezed), and, with a bottom switch fitted
(``bottom_in`` not None), the switch opened on the way up and is closed at the stall; otherwise
``homing_not_bottom``. A rigid block under the carriage looks like the end stop to every signal
this board has (counts and duty; no current sense), so the travel found afterwards decides
without a switch: until the column has been up to the soft maximum since homing, any travel above
the highest seen so far (the frontier) is entered at homing speed, and a stall up there, short of
the configured column, or travel below the zero, latches ``travel_mismatch`` and un-homes.
"""

from . import ticks

DUTY_FULL = 10000

# States
UNHOMED = 0
HOMING = 1
IDLE = 2
MOVING = 3
VELOCITY = 4
ESTOP = 5
FAULT = 6
STATE_NAMES = ("unhomed", "homing", "idle", "moving", "velocity", "estop", "fault")

# Fault bits (latched ones need CLEAR)
F_STALL = 0x01  # drive applied, no counts, away from the bottom end (latched)
F_ENCODER = 0x02  # implausible count jump or counts moving against the drive (latched)
F_ESTOP = 0x04  # e-stop input tripped (latched until released + CLEAR)
F_LINK = 0x08  # host silent past link_timeout_ms (cleared by a new handshake)
F_HOMING = 0x10  # homing did not find the end in time (latched)
F_WDT_RESET = 0x20  # this boot followed a watchdog reset (informational)
F_HOME_NO_COUNTS = 0x40  # homing drove up and down and saw no counts: dead encoder or jam (latched)
F_HOME_NOT_BOTTOM = 0x80  # homing's stall had not the bottom end stop's evidence (latched)
F_TRAVEL = 0x100  # after homing the column's travel contradicted the configured one (latched)
F_OVERSPEED = 0x200  # measured speed above the cap + OVERSPEED_MARGIN_UM_S while driving (latched)
LATCHED = (F_STALL | F_ENCODER | F_ESTOP | F_HOMING | F_HOME_NO_COUNTS | F_HOME_NOT_BOTTOM
           | F_TRAVEL | F_OVERSPEED)
FAULT_NAMES = (
    (F_STALL, "stall"),
    (F_ENCODER, "encoder"),
    (F_ESTOP, "estop"),
    (F_LINK, "link_timeout"),
    (F_HOMING, "homing_timeout"),
    (F_WDT_RESET, "watchdog_reset"),
    (F_HOME_NO_COUNTS, "homing_no_counts"),
    (F_HOME_NOT_BOTTOM, "homing_not_bottom"),
    (F_TRAVEL, "travel_mismatch"),
    (F_OVERSPEED, "overspeed"),
)

# Homing evidence (firmware constants, not parameters: the host cannot loosen them).
HOME_BACKOFF_UM = 5000  # first up by 5 mm: the encoder must count, and the right way
HOME_DUTY_MAX = 0.5  # duty bound while homing (see _home_duty_bound): no runaway without counts
HOME_TOL_UM = 1000  # the descent must cover the back-off to within 1 mm
HOME_SOFT_UM = 1000  # from half homing speed to standstill within 1 mm: a rigid stop
TRAVEL_TOL_UM = 2000  # travel below -2 mm contradicts the zero

# The speed governor (_duty_limit; firmware constants: no parameter loosens it).
GOV_SLEW_PER_S = 10.0  # |duty| grows by at most 0.05 per 5 ms period
GOV_ON = 0.25  # from a quarter of the cap up the measured speed bounds the duty
GOV_T = 0.97  # ... aiming at 97 % of it: the window resolves 1.4 mm/s (one count)
GOV_K = 0.5  # ... assuming at most twice the speed-per-duty that measurement shows
# Overspeed: the windowed speed above the cap by 5 mm/s (3.5 counts in its 35 ms at 20 counts/mm;
# the governor keeps it within 1.5 mm/s, one count, in simulation) for 50 ms (longer than the
# window, so one count's noise cannot trip it) latches F_OVERSPEED.
OVERSPEED_MARGIN_UM_S = 5000
OVERSPEED_MS = 50
_VEL_WINDOW = 8  # samples in the velocity estimate (40 ms at 200 Hz)
_DT_MAX_MS = 50  # a longer gap (a stalled loop) is integrated as 50 ms


def _clamp(v, lo, hi):
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


class LiftControl:
    def __init__(self, params):
        self.p = params
        self.state = UNHOMED
        self.faults = 0
        self.homed = False
        self.zero_counts = 0
        self.travel_um = 0
        self.velocity_um_s = 0
        self.target_um = 0
        self.duty = 0
        self.at_target = False
        self._last_ms = None
        self._last_counts = None
        self._hist_t = []
        self._hist_x = []
        self._hist_d = []
        self._ref_pos = 0.0
        self._ref_vel = 0.0
        self._integ = 0.0
        self._vel_target = 0
        self._vel_cmd_ms = 0
        self._still_ms = 0
        self._over_ms = 0
        self._settle_ms = 0
        self._home_ms = 0
        self._against_um = 0.0
        self._h_phase = 0
        self._h_start = None
        self._h_max = 0
        self._h_min = 0
        self._h_up_um = 0
        self._h_slow = None
        self._h_fast = False
        self._h_sw_open = False
        self.frontier_um = 0
        self.travel_verified = False
        self.bottom_in = None
        self.set_params(params)

    def set_params(self, params):
        self.p = params
        self._um_per_count = 1000000.0 / params["counts_per_m"]

    # -- commands: each returns a protocol result code (0 = accepted) --------------------------
    def _blocked(self):
        if self.state == ESTOP:
            return 3  # protocol.ESTOPPED
        if self.state == FAULT:
            return 4  # protocol.FAULTED
        return 0

    def home(self, now_ms):
        r = self._blocked()
        if r:
            return r
        self._begin(HOMING, now_ms)
        self._home_ms = 0
        self.homed = False
        self.travel_verified = False
        self._h_phase = 0
        self._h_start = None  # the counts at the first homing step
        self._h_up_um = 0
        self._h_slow = None
        self._h_fast = False
        self._h_sw_open = False
        return 0

    def move_to(self, target_um, now_ms):
        r = self._blocked()
        if r:
            return r
        if not self.homed:
            return 8  # NOT_HOMED
        if target_um < self.p["soft_min_um"] or target_um > self.p["soft_max_um"]:
            return 2  # OUT_OF_RANGE
        if self.state != MOVING:
            self._begin(MOVING, now_ms)
        self.target_um = target_um
        self._settle_ms = 0
        self.at_target = False
        return 0

    def set_velocity(self, v_um_s, now_ms):
        r = self._blocked()
        if r:
            return r
        if not self.homed:
            return 8
        vmax = self.p["v_max_um_s"]
        if v_um_s < -vmax or v_um_s > vmax:
            return 9  # BAD_PAYLOAD: beyond the speed cap
        if self.state != VELOCITY:
            self._begin(VELOCITY, now_ms)
        self._vel_target = v_um_s
        self._vel_cmd_ms = now_ms
        return 0

    def stop(self):
        """The lift's stop: no drive, brake on; the self-locking column holds."""
        if self.state in (HOMING, MOVING, VELOCITY):
            self.state = IDLE if self.homed else UNHOMED
        self._idle_outputs()

    def clear(self, estop_in):
        """Clear latched faults; an e-stop only once its input is released."""
        if estop_in:
            return 3
        self.faults &= ~LATCHED
        if self.state in (ESTOP, FAULT):
            self.state = IDLE if self.homed else UNHOMED
        self._idle_outputs()
        return 0

    # -- internals -----------------------------------------------------------------------------
    def _begin(self, state, now_ms):
        self.state = state
        # Start from rest at the measured travel: no stored error, no lurch.
        self._ref_pos = float(self.travel_um)
        self._ref_vel = float(self.velocity_um_s) if state != HOMING else 0.0
        self._integ = 0.0
        self._still_ms = 0
        self._over_ms = 0
        self._against_um = 0.0

    def _idle_outputs(self):
        self.duty = 0
        self._ref_vel = 0.0
        self._integ = 0.0

    def _latch(self, bit, state):
        self.faults |= bit
        self.state = state
        self._idle_outputs()

    def _measure(self, now_ms, counts):
        self.travel_um = int((counts - self.zero_counts) * self._um_per_count)
        ht = self._hist_t
        hx = self._hist_x
        hd = self._hist_d
        ht.append(now_ms)
        hx.append(self.travel_um)
        hd.append(self.duty)  # the duty applied over the interval this sample ends
        if len(ht) > _VEL_WINDOW:
            ht.pop(0)
            hx.pop(0)
            hd.pop(0)
        span = ticks.diff(ht[-1], ht[0])
        if span > 0:
            self.velocity_um_s = int((hx[-1] - hx[0]) * 1000 / span)
        else:
            self.velocity_um_s = 0

    def step(self, now_ms, counts, estop_in, bottom_in=None):
        """bottom_in: the bottom limit switch (True = closed, at the bottom), None = not fitted."""
        self.bottom_in = bottom_in
        if self._last_ms is None:
            dt_ms = 0
            dcounts = 0
        else:
            dt_ms = _clamp(ticks.diff(now_ms, self._last_ms), 0, _DT_MAX_MS)
            dcounts = counts - self._last_counts
        self._last_ms = now_ms
        self._last_counts = counts
        self._measure(now_ms, counts)
        p = self.p

        if estop_in and self.state != ESTOP:
            self._latch(F_ESTOP, ESTOP)
        if self.state == ESTOP:
            self._idle_outputs()
            return 0, False

        # Encoder plausibility: a jump far beyond what the motor can do in dt.
        if dt_ms > 0:
            limit = (4 * p["v_max_um_s"] * dt_ms) // 1000 + 3 * self._um_per_count + 200
            if abs(dcounts) * self._um_per_count > limit:
                self._latch(F_ENCODER, FAULT)
        if self.state == FAULT:
            return 0, False

        if self.homed and self._check_travel():
            return 0, False

        if self.state in (IDLE, UNHOMED):
            self._idle_outputs()
            return 0, True
        if self._overspeed(dt_ms):
            return 0, False

        dt = dt_ms / 1000.0
        if self.state == HOMING:
            v_cmd = self._homing(dt_ms, dcounts, counts)
        elif self.state == VELOCITY:
            if ticks.diff(now_ms, self._vel_cmd_ms) > p["vel_timeout_ms"]:
                self.stop()  # the command expired: stop, do not coast on
                return 0, True
            v_cmd = self._velocity_ref(dt, self._vel_target)
        else:
            v_cmd = self._position_ref(dt)
        if self.state not in (HOMING, MOVING, VELOCITY):
            return 0, self.state != FAULT

        duty = self._velocity_loop(v_cmd, dt)
        if self.state == HOMING:
            bound = self._home_duty_bound()
            duty = _clamp(duty, -bound, bound)
        self._check_motion(dt_ms, dcounts, duty)
        if self.state not in (HOMING, MOVING, VELOCITY):
            return 0, self.state != FAULT
        self.duty = int(duty * DUTY_FULL)
        return self.duty, True

    def _overspeed(self, dt_ms):
        """Driving, the measured speed above the cap by OVERSPEED_MARGIN_UM_S for OVERSPEED_MS
        latches F_OVERSPEED (True): the governor should never let it happen."""
        lim = self.p["v_max_um_s"] + OVERSPEED_MARGIN_UM_S
        if self.velocity_um_s > lim or self.velocity_um_s < -lim:
            self._over_ms += dt_ms
        else:
            self._over_ms = 0
        if self._over_ms >= OVERSPEED_MS:
            self._latch(F_OVERSPEED, FAULT)
            return True
        return False

    def _homing(self, dt_ms, dcounts, counts):
        p = self.p
        self._home_ms += dt_ms
        limit_ms = (p["travel_um"] * 1500) // p["v_home_um_s"] + 4000
        if self._home_ms > limit_ms:
            self._latch(F_HOMING, FAULT)
            return 0.0
        if self._h_start is None:
            self._h_start = self._h_max = self._h_min = counts
        if counts > self._h_max:
            self._h_max = counts
        if counts < self._h_min:
            self._h_min = counts
        if dcounts == 0 and abs(self.duty) >= p["stall_duty"] * DUTY_FULL:
            self._still_ms += dt_ms
        elif dcounts != 0:
            self._still_ms = 0
        v_home = float(p["v_home_um_s"])
        if self._h_phase == 0:
            # Back off up: the encoder has to count (a stall here is the top, a jam or no encoder).
            up_um = (counts - self._h_start) * self._um_per_count
            if up_um >= HOME_BACKOFF_UM or self._still_ms >= p["stall_ms"]:
                self._h_up_um = int(up_um) if up_um > 0 else 0
                self._h_phase = 1
                self._still_ms = 0
                self._integ = 0.0
            v_des = v_home
        else:
            if self.bottom_in is False:
                self._h_sw_open = True
            # Where the descent, once at speed, fell below half homing speed (None while at it).
            if self.velocity_um_s <= -0.5 * v_home:
                self._h_slow = None
                self._h_fast = True
            elif self._h_slow is None and self._h_fast:
                self._h_slow = counts
            if self._still_ms >= p["stall_ms"]:
                self._home_verdict(counts)
                return 0.0
            v_des = -v_home
        dt = dt_ms / 1000.0
        # Ramp toward v_des; the reference follows the measurement so no position error builds.
        self._ref_vel = self._ramp(self._ref_vel, v_des, dt)
        self._ref_pos = float(self.travel_um)
        return self._ref_vel

    def _home_duty_bound(self):
        """Twice the feed-forward of homing speed (at least stall_duty + 0.1, so a stall is seen),
        never above HOME_DUTY_MAX: without encoder feedback the column stays near homing speed."""
        p = self.p
        b = 2.0 * p["kff_vel"] * p["v_home_um_s"] / 1000.0
        if b < p["stall_duty"] + 0.1:
            b = p["stall_duty"] + 0.1
        return b if b < HOME_DUTY_MAX else HOME_DUTY_MAX

    def _home_verdict(self, counts):
        """The descent stalled: the bottom end stop, or a fault naming why not."""
        p = self.p
        upc = self._um_per_count
        if self._h_max == self._h_start and self._h_min == self._h_start:
            self._latch(F_HOME_NO_COUNTS, FAULT)  # driven both ways, not one count
            return
        down_um = (self._h_max - counts) * upc
        slow_um = 0 if self._h_slow is None else (self._h_slow - counts) * upc
        if (down_um + HOME_TOL_UM < self._h_up_um or down_um > p["travel_um"] + HOME_TOL_UM
                or slow_um > HOME_SOFT_UM
                or (self.bottom_in is not None and not (self.bottom_in and self._h_sw_open))):
            self._latch(F_HOME_NOT_BOTTOM, FAULT)
            return
        self.zero_counts = counts
        self.travel_um = 0
        self._hist_t = []
        self._hist_x = []
        self._hist_d = []
        self.velocity_um_s = 0
        self.homed = True
        self.frontier_um = int(down_um)  # explored on the way down
        self.travel_verified = self.bottom_in is not None  # the switch is the evidence
        self.state = IDLE
        self._idle_outputs()

    def _check_travel(self):
        """After homing: the frontier, and travel below the zero (True when it latched)."""
        if self.travel_um > self.frontier_um:
            self.frontier_um = self.travel_um
        p = self.p
        if not self.travel_verified and self.frontier_um >= p["soft_max_um"] - p["pos_tol_um"]:
            self.travel_verified = True  # the whole operating range explored without a stop
        if self.travel_um < -TRAVEL_TOL_UM:
            self._travel_fault()
            return True
        return False

    def _travel_fault(self):
        self.homed = False
        self.travel_verified = False
        self._latch(F_TRAVEL, FAULT)

    def _up_cap(self, v_des):
        """Above the explored travel, and closing in on it, no faster than homing speed."""
        if v_des <= 0 or self.travel_verified:
            return v_des
        v_home = float(self.p["v_home_um_s"])
        room = self.frontier_um - self._ref_pos
        cap = v_home if room <= 0 else (v_home * v_home + 2.0 * self.p["a_max_um_s2"] * room) ** 0.5
        return v_des if v_des < cap else cap

    def _ramp(self, v, v_des, dt):
        dv = self.p["a_max_um_s2"] * dt
        if v_des > v + dv:
            return v + dv
        if v_des < v - dv:
            return v - dv
        return v_des

    def _velocity_ref(self, dt, v_des):
        p = self.p
        # Stop at the soft limits with the deceleration the ramp allows.
        a = float(p["a_max_um_s2"])
        room_up = p["soft_max_um"] - self._ref_pos
        room_down = self._ref_pos - p["soft_min_um"]
        if v_des > 0:
            v_des = min(v_des, (2.0 * a * room_up) ** 0.5 if room_up > 0 else 0.0)
        elif v_des < 0:
            v_des = max(v_des, -((2.0 * a * room_down) ** 0.5) if room_down > 0 else 0.0)
        v_des = self._up_cap(v_des)
        self._ref_vel = self._ramp(self._ref_vel, float(v_des), dt)
        self._ref_pos += self._ref_vel * dt
        return self._track()

    def _position_ref(self, dt):
        p = self.p
        err = self.target_um - self._ref_pos
        a = float(p["a_max_um_s2"])
        vc = float(p["v_cruise_um_s"])
        # Fastest speed from which the ramp can still stop at the target.
        v_stop = (2.0 * a * abs(err)) ** 0.5
        v_des = min(vc, v_stop)
        if err < 0:
            v_des = -v_des
        v_des = self._up_cap(v_des)
        self._ref_vel = self._ramp(self._ref_vel, v_des, dt)
        step = self._ref_vel * dt
        if (err > 0 and step >= err) or (err < 0 and step <= err) or err == 0:
            self._ref_pos = float(self.target_um)
            self._ref_vel = 0.0
        else:
            self._ref_pos += step
        v_cmd = self._track()
        # Settled: reference at the target, travel within tolerance for 100 ms -> brake and idle.
        if (self._ref_pos == self.target_um
                and abs(self.travel_um - self.target_um) <= p["pos_tol_um"]):
            self._settle_ms += int(dt * 1000)
            if self._settle_ms >= 100:
                self.at_target = True
                self.state = IDLE
                self._idle_outputs()
                return 0.0
        else:
            self._settle_ms = 0
        return v_cmd

    def _track(self):
        p = self.p
        lag = float(p["max_lag_um"])
        x = float(self.travel_um)
        if self._ref_pos > x + lag:
            self._ref_pos = x + lag
        elif self._ref_pos < x - lag:
            self._ref_pos = x - lag
        v_cmd = self._ref_vel + p["kp_pos_per_s"] * (self._ref_pos - x)
        vmax = float(p["v_max_um_s"])
        return _clamp(v_cmd, -vmax, vmax)

    def _velocity_loop(self, v_cmd, dt):
        p = self.p
        v_mm = v_cmd / 1000.0
        e_mm = (v_cmd - self.velocity_um_s) / 1000.0
        hi = self._duty_limit(1, dt)
        lo = -self._duty_limit(-1, dt)
        u = p["kff_vel"] * v_mm + p["kp_vel"] * e_mm + self._integ
        # Anti-windup: no integration while the output is held in the integrating direction.
        saturated_up = u >= hi and e_mm > 0
        saturated_down = u <= lo and e_mm < 0
        if not (saturated_up or saturated_down):
            imax = p["i_max"]
            self._integ = _clamp(self._integ + p["ki_vel"] * e_mm * dt, -imax, imax)
        u = p["kff_vel"] * v_mm + p["kp_vel"] * e_mm + self._integ
        return _clamp(u, lo, hi)

    def _duty_limit(self, sign, dt):
        """The speed governor: the largest duty magnitude allowed this step in direction ``sign``.

        Firmware constants, no parameter loosens it. The column answers a duty change within a
        few ms, faster than any speed estimate the encoder allows (the windowed one lags ~20 ms),
        so the duty may grow by at most GOV_SLEW_PER_S (a reversal starts from 0). Once the
        windowed speed v in that direction is above GOV_ON of the cap, the duty is at most the
        window's mean duty d plus (GOV_T cap - v) / (v / (GOV_K d)): the duty that reaches
        GOV_T of the cap if the column's speed per duty were 1 / GOV_K times what v / d shows
        (friction takes part of d, so the true slope is steeper than v / d). Above GOV_T of the
        cap that bound is below d: a measured speed above the cap can only lower the duty."""
        prev = sign * self.duty / DUTY_FULL
        if prev < 0.0:
            prev = 0.0
        lim = prev + GOV_SLEW_PER_S * dt
        vmax = self.p["v_max_um_s"]
        v = sign * self.velocity_um_s
        hd = self._hist_d
        if v > GOV_ON * vmax and len(hd) > 1:
            mean = 0
            for d in hd[1:]:
                mean += d
            mean = sign * mean / ((len(hd) - 1) * DUTY_FULL)
            held = mean * (1.0 + (GOV_T * vmax / v - 1.0) * GOV_K) if mean > 0 else 0.0
            if held < lim:
                lim = held
        return lim if lim < 1.0 else 1.0

    def _check_motion(self, dt_ms, dcounts, duty):
        p = self.p
        strong = abs(duty) >= p["stall_duty"]
        if self.state != HOMING:  # homing counts its own stall (_homing)
            if strong and dcounts == 0:
                self._still_ms += dt_ms
            elif dcounts != 0:
                self._still_ms = 0
            if self._still_ms >= p["stall_ms"]:
                if (duty > 0 and not self.travel_verified
                        and self.travel_um >= self.frontier_um - HOME_TOL_UM):
                    self._travel_fault()  # an end met in unexplored travel, short of the column
                else:
                    self._latch(F_STALL, FAULT)
                return
        # Counts running against a strong drive: miswired encoder or motor.
        if strong and dcounts != 0 and (dcounts > 0) != (duty > 0):
            self._against_um += abs(dcounts) * self._um_per_count
        elif strong and dcounts != 0:
            self._against_um = 0.0
        if self._against_um > 3000:
            self._latch(F_ENCODER, FAULT)
