"""The control core at edges the other tests leave out (found by mutation testing,
scripts/mutation.py): the against-the-drive distance, the governor without drive evidence, homing on
the built-in defaults, the homing and overspeed time budgets, the settle time, a fresh boot's
status. The column is the Screw where a plant helps; elsewhere the test feeds the counts itself
(``Feed``), so the measured speed is exactly what the test says."""

import struct

from fwtest import PERIOD_MS, Host, Rig, Screw, statuses, tuned_params
from lift import app, control, params, protocol, ticks


class Feed:
    """The control core stepped with counts the test chooses, from a Rig's clock and counts."""

    def __init__(self, r):
        self.ctl = r.ctl
        self.now = r.now
        self.counts = r.plant.counts()
        self.duty = 0
        self.enable = False

    def step(self, dcounts=0, dt_ms=PERIOD_MS):
        self.now = ticks.add(self.now, dt_ms)
        self.counts += dcounts
        self.duty, self.enable = self.ctl.step(self.now, self.counts, False)
        return self.duty


def _homed_rig(p=None, cpm=20000):
    r = Rig(p=p, plant=Screw(counts_per_m=cpm))
    r.home()
    r.ctl.travel_verified = True  # as after one ascent to the soft maximum: moves at cruise
    assert r.ctl.move_to(300000, r.now) == 0
    assert r.run(30000, lambda rr: rr.ctl.state == control.IDLE)
    r.run(50)
    assert r.ctl.faults == 0
    return r


def test_counts_against_a_strong_drive_latch_encoder_just_past_3_mm():
    # 20330 counts/m: 61 counts are 3000.5 um, just past the 3 mm the rule allows
    p = tuned_params()
    p["counts_per_m"] = 20330
    assert params.validate(p) is None
    r = _homed_rig(p, cpm=20330)
    f = Feed(r)
    upc = 1e6 / 20330
    strong = p["stall_duty"] * control.DUTY_FULL
    assert f.ctl.set_velocity(20000, f.now) == 0
    n = 0
    while f.step(0) < strong:  # a column that does not answer yet: the drive grows
        n += 1
        assert n * PERIOD_MS < p["stall_ms"], f.duty
    against = 0
    while against + 2 <= 60:  # 60 counts, 2951 um against the up drive: no fault yet
        f.ctl.set_velocity(20000, f.now)
        f.step(-2)
        against += 2
        assert f.ctl.state == control.VELOCITY, (against, f.ctl.faults)
        assert f.duty >= strong, f.duty
    assert against * upc < 3000
    f.step(-1)
    assert (against + 1) * upc > 3000
    assert f.ctl.state == control.FAULT and f.ctl.faults == control.F_ENCODER, f.ctl.faults
    assert f.duty == 0 and not f.enable


def test_the_governor_grants_no_drive_to_a_column_already_moving_without_one():
    """The column moving up at 15 mm/s (over a quarter of the cap) while the window's duty is 0
    (coasting, or pushed): the governor's bound d * (...) is 0, no up duty, until the measured
    speed falls below a quarter of the cap."""
    r = _homed_rig()
    f = Feed(r)
    for _ in range(10):  # idle, brake on, counts rising 3 per 5 ms: 15 mm/s measured
        f.step(3)
    cap = r.p["v_max_um_s"]
    assert f.ctl.velocity_um_s > control.GOV_ON * cap
    assert f.ctl.set_velocity(cap, f.now) == 0
    for _ in range(10):
        assert f.step(3) == 0, f.duty
        assert f.enable and f.ctl.state == control.VELOCITY
    for _ in range(12):  # the column stopped: the window empties of speed, the drive may grow
        f.step(0)
    assert f.ctl.velocity_um_s <= control.GOV_ON * cap
    assert f.duty > 0 and f.ctl.faults == 0


def test_homing_on_the_built_in_defaults_finds_the_bottom():
    """Before the host sends its set the firmware runs on DEFAULTS, whose weak feed-forward puts
    the homing duty bound at its floor stall_duty + 0.1: the stall must still be seen."""
    p = params.defaults()
    assert 2.0 * p["kff_vel"] * p["v_home_um_s"] / 1000.0 < p["stall_duty"] + 0.1
    r = Rig(p=p)
    peak = [0]

    def track(rr):
        peak[0] = max(peak[0], abs(rr.duty))
        return rr.ctl.state != control.HOMING
    assert r.ctl.home(r.now) == 0
    assert r.run(120000, track)
    assert r.ctl.state == control.IDLE and r.ctl.homed and r.ctl.faults == 0, r.ctl.faults
    assert r.plant.pos < 0.0001
    bound = p["stall_duty"] + 0.1
    assert peak[0] <= bound * control.DUTY_FULL + 1, peak[0]
    assert peak[0] >= p["stall_duty"] * control.DUTY_FULL, peak[0]


def test_homing_times_out_one_period_after_its_budget_not_at_it():
    """The budget is 1.5 x travel / v_home + 4 s; a descent that keeps counting (never a stall)
    is still homing when the budget is used up exactly, and latched homing_timeout past it."""
    p = tuned_params()
    budget = (p["travel_um"] * 1500) // p["v_home_um_s"] + 4000
    assert budget % PERIOD_MS == 0
    ctl = control.LiftControl(p)
    now = 1000
    counts = 5000
    ctl.step(now, counts, False)
    assert ctl.home(now) == 0
    elapsed = 0
    while elapsed < budget:
        now += PERIOD_MS
        elapsed += PERIOD_MS
        counts += 1 if elapsed <= 600 else -1  # up the back-off, then down for ever
        ctl.step(now, counts, False)
        assert ctl.state == control.HOMING, (elapsed, ctl.faults)
    now += PERIOD_MS
    ctl.step(now, counts - 1, False)
    assert ctl.state == control.FAULT and ctl.faults == control.F_HOMING, ctl.faults


def test_overspeed_latches_after_overspeed_ms_of_it_not_before():
    """Periods of 7 ms: the measured speed above the cap + margin for 49 ms does not latch, the
    period that brings it to 56 ms does (after a stretch under the margin)."""
    r = _homed_rig()
    cap = r.p["v_max_um_s"]
    for _ in range(50):  # up at the cap on the Screw for 1 s, as a host renews the command
        assert r.ctl.set_velocity(cap, r.now) == 0
        r.run(20)
    assert r.ctl.state == control.VELOCITY and r.ctl.faults == 0
    f = Feed(r)
    lim = cap + control.OVERSPEED_MARGIN_UM_S
    for _ in range(10):  # 5 counts per 7 ms: 35.7 mm/s, within the margin
        f.ctl.set_velocity(cap, f.now)
        f.step(5, 7)
        assert f.ctl.state == control.VELOCITY, f.ctl.faults
    assert f.ctl.velocity_um_s <= lim
    over = 0
    for _ in range(40):  # 6 counts per 7 ms: 42.9 mm/s, above the cap + 5 mm/s
        f.ctl.set_velocity(cap, f.now)
        f.step(6, 7)
        if f.ctl.velocity_um_s > lim:
            over += 7
        if over < control.OVERSPEED_MS:
            assert f.ctl.state == control.VELOCITY, (over, f.ctl.faults)
        else:
            break
    assert over == 56, over
    assert f.ctl.state == control.FAULT and f.ctl.faults == control.F_OVERSPEED, f.ctl.faults


def test_a_move_to_where_the_lift_stands_settles_in_100_ms():
    r = _homed_rig()
    f = Feed(r)
    target = f.ctl.travel_um
    assert abs(target - 300000) <= r.p["pos_tol_um"]
    assert f.ctl.move_to(target, f.now) == 0
    for _ in range(100 // PERIOD_MS - 1):
        f.step(0)
        assert f.ctl.state == control.MOVING and not f.ctl.at_target
    f.step(0)
    assert f.ctl.state == control.IDLE and f.ctl.at_target and f.ctl.faults == 0


def test_a_fresh_boot_reports_no_frame_accepted_until_the_handshake():
    a = app.LiftApp(0x1234)
    host = Host(seq=500)
    a.feed(host.frame(protocol.STATUS_REQ), 0)
    (st,) = statuses(a.take_output())
    assert st[-1] == 0  # last_seq: nothing accepted since boot
    a.feed(host.hello(), 5)
    a.feed(host.frame(protocol.STOP), 10)
    a.feed(host.frame(protocol.STATUS_REQ), 15)
    assert statuses(a.take_output())[-1][-1] == host.seq
    assert struct.calcsize(protocol.STATUS_FMT) == 34
