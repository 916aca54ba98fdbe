"""The speed cap holds on the measured speed whatever the gains (the governor), and a drive the
governor cannot hold latches ``overspeed``. Gains at the parameters' bounds are accepted by the
firmware, so the cap cannot rest on the host tuning them well."""

from fwtest import Rig, f32, tuned_params
from lift import control, params

CAP_UM_S = 35000
# The plant's true speed may exceed the cap by at most this: the windowed estimate resolves one
# count in 35 ms (1.4 mm/s at 20 counts/mm) and lags the column by ~20 ms.
MARGIN_UM_S = 3000


class FastScrew:
    """A column that answers duty within a period, like the real one (motor time constant ~4 ms):
    speed = full * (duty - friction) once past the friction duty, self-locking below it."""

    def __init__(self, start_m=0.1, full_speed_mps=0.066, friction=0.13, tau_s=0.004):
        self.cpm = 20000
        self.travel = 0.64
        self.pos = start_m
        self.vel = 0.0
        self.full = full_speed_mps
        self.friction = friction
        self.tau = tau_s
        self.offset = 777

    def step(self, dt, duty_frac, enable):
        n = 5
        h = dt / n
        for _ in range(n):
            if not enable or abs(duty_frac) <= self.friction:
                target = 0.0
            elif duty_frac > 0:
                target = self.full * (duty_frac - self.friction) / (1.0 - self.friction)
            else:
                target = self.full * (duty_frac + self.friction) / (1.0 - self.friction)
            self.vel += (target - self.vel) * (h / self.tau if h < self.tau else 1.0)
            self.pos += self.vel * h
            if self.pos < 0.0:
                self.pos = 0.0
                self.vel = 0.0
            if self.pos > self.travel:
                self.pos = self.travel
                self.vel = 0.0

    def counts(self):
        return int(self.pos * self.cpm) + self.offset


class Runaway:
    """A column that moves at the firmware's own reference speed plus ``extra_mps`` whatever the
    drive (a back-driven screw, a bridge stuck on): no stall, no counts against a strong drive;
    only the speed can tell."""

    def __init__(self, start_m=0.3):
        self.pos = start_m
        self.vel = 0.0
        self.extra_mps = 0.0
        self.ctl = None
        self.cpm = 20000

    def step(self, dt, duty_frac, enable):
        self.vel = self.ctl._ref_vel / 1e6 + self.extra_mps if self.ctl is not None else 0.0
        self.pos += self.vel * dt

    def counts(self):
        return int(self.pos * self.cpm)


def hot_params():
    p = tuned_params()
    p["kp_pos_per_s"] = f32(30.0)
    p["kp_vel"] = f32(0.2)
    return p


def _verified_rig(p):
    r = Rig(p=p, plant=FastScrew())
    r.home()
    r.ctl.travel_verified = True  # as after one ascent to the soft maximum: moves at cruise
    return r


def test_hot_gains_are_within_the_firmware_bounds():
    assert params.validate(hot_params()) is None


def test_hot_gains_keep_the_true_speed_at_the_cap_up_and_down():
    r = _verified_rig(hot_params())
    for target in (300000, 310000, 300000, 500000, 300000, 100000):
        r.max_speed = 0.0
        assert r.ctl.move_to(target, r.now) == 0
        assert r.run(30000, lambda rr: rr.ctl.state == control.IDLE), (target, r.ctl.faults)
        assert r.ctl.faults == 0, r.ctl.faults
        assert abs(r.plant.pos * 1e6 - target) <= r.p["pos_tol_um"] + 50, (target, r.plant.pos)
        assert r.max_speed * 1e6 <= CAP_UM_S + MARGIN_UM_S, (target, r.max_speed)


def test_hot_gains_in_velocity_mode_stay_at_the_cap():
    r = _verified_rig(hot_params())
    for v in (CAP_UM_S, -CAP_UM_S):
        r.max_speed = 0.0
        t = 0
        while t < 1500:
            assert r.ctl.set_velocity(v, r.now) == 0
            r.run(50)
            t += 50
        assert r.ctl.faults == 0, r.ctl.faults
        assert r.max_speed * 1e6 <= CAP_UM_S + MARGIN_UM_S, (v, r.max_speed)
        r.ctl.stop()
        r.run(200)


def _runaway_rig():
    r = Rig(plant=Runaway())
    r.ctl.homed = True
    r.ctl.travel_verified = True
    r.ctl.frontier_um = 600000
    r.ctl.state = control.IDLE
    r.run(100)
    r.plant.ctl = r.ctl
    assert r.ctl.set_velocity(CAP_UM_S, r.now) == 0
    return r


def _drive_at_the_cap(r, ms, until=None):
    """Velocity commands at the cap, renewed as a host does; True when ``until`` held."""
    t = 0
    while t < ms:
        if r.ctl.state == control.VELOCITY:
            assert r.ctl.set_velocity(CAP_UM_S, r.now) == 0
        if r.run(20, until):
            return True
        t += 20
    return False


def test_a_runaway_above_the_cap_latches_overspeed_and_stops_driving():
    r = _runaway_rig()
    assert not _drive_at_the_cap(r, 500, lambda rr: rr.ctl.state == control.FAULT)
    assert r.ctl.state == control.VELOCITY and r.ctl.faults == 0
    r.plant.extra_mps = (control.OVERSPEED_MARGIN_UM_S + 2000) / 1e6  # 42 mm/s
    # The window fills (35 ms), then the fault needs OVERSPEED_MS of it.
    assert _drive_at_the_cap(r, 200, lambda rr: rr.ctl.state == control.FAULT), r.ctl.state
    assert r.ctl.faults == control.F_OVERSPEED and r.duty == 0 and not r.enable, r.ctl.faults
    assert control.LATCHED & control.F_OVERSPEED
    assert r.ctl.move_to(100000, r.now) == 4  # FAULTED until CLEAR
    names = [n for b, n in control.FAULT_NAMES if b == control.F_OVERSPEED]
    assert names == ["overspeed"]
    r.plant.ctl = None  # stopped
    r.run(100)
    assert r.ctl.state == control.FAULT and r.ctl.faults & control.F_OVERSPEED
    assert r.ctl.clear(False) == 0 and r.ctl.faults & control.F_OVERSPEED == 0


def test_speed_within_the_margin_does_not_trip():
    r = _runaway_rig()
    assert not _drive_at_the_cap(r, 500, lambda rr: rr.ctl.state == control.FAULT)
    r.plant.extra_mps = MARGIN_UM_S / 1e6  # 38 mm/s: the governor's own margin
    assert not _drive_at_the_cap(r, 1000, lambda rr: rr.ctl.state == control.FAULT), r.ctl.faults
    assert r.ctl.faults == 0 and r.ctl.state == control.VELOCITY
