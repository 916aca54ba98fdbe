"""Homing takes a stall as the bottom end only on evidence; the travel found afterwards decides the
rest. Plants: the small Screw of fwtest, with a dead encoder, a block under the carriage (rigid,
or compliant) and an optional bottom limit switch."""

from lift import control

from fwtest import Rig, Screw


def _name(bit):
    return dict(control.FAULT_NAMES)[bit]


class DeadEncoder(Screw):
    """The encoder's cable is off: the count never changes, the column still moves."""

    def counts(self):
        return self.offset


class Floor(Screw):
    """Something under the carriage at floor_m: rigid (soft_m = 0) or compliant over soft_m."""

    def __init__(self, floor_m, start_m, soft_m=0.0):
        Screw.__init__(self, start_m=start_m)
        self.floor = floor_m
        self.soft = soft_m
        self.impact_speed = 0.0

    def step(self, dt, duty_frac, enable):
        if self.soft > 0.0 and self.pos < self.floor + self.soft and duty_frac < 0:
            pen = (self.floor + self.soft - self.pos) / self.soft
            duty_frac = duty_frac * max(0.0, 1.0 - pen)  # the squeeze takes the drive's push
        was, arriving = self.pos, self.vel
        Screw.step(self, dt, duty_frac, enable)
        if self.pos < self.floor:
            self.pos = self.floor
            self.vel = 0.0
        if self.pos >= self.travel and was < self.travel:
            self.impact_speed = max(self.impact_speed, arriving)  # the speed it hit the stop at


def _home_until_done(r):
    assert r.ctl.home(r.now) == 0
    r.run(90000, lambda rr: rr.ctl.state != control.HOMING)


def test_homing_backs_off_up_before_descending():
    r = Rig(plant=Screw(start_m=0.0))
    highest = [0.0]

    def watch(rr):
        highest[0] = max(highest[0], rr.plant.pos)
        return rr.ctl.state != control.HOMING

    assert r.ctl.home(r.now) == 0
    r.run(30000, watch)
    assert r.ctl.homed and r.ctl.faults == 0
    assert highest[0] >= control.HOME_BACKOFF_UM * 1e-6 * 0.9  # it really went up first
    assert r.plant.pos < 0.0001


def test_a_dead_encoder_faults_instead_of_homing():
    r = Rig(plant=DeadEncoder(start_m=0.3))
    _home_until_done(r)
    assert not r.ctl.homed
    assert r.ctl.state == control.FAULT
    assert r.ctl.faults & control.F_HOME_NO_COUNTS, r.ctl.faults
    assert _name(control.F_HOME_NO_COUNTS) == "homing_no_counts"
    assert r.duty == 0 and not r.enable
    assert r.max_speed <= 0.035  # the homing duty bound: no runaway with no feedback


def test_a_jammed_column_faults_instead_of_homing():
    plant = Screw(start_m=0.3)
    plant.blocked = True
    r = Rig(plant=plant)
    _home_until_done(r)
    assert not r.ctl.homed and r.ctl.faults & control.F_HOME_NO_COUNTS


def test_a_compliant_block_is_not_taken_for_the_bottom():
    r = Rig(plant=Floor(0.30, 0.36, soft_m=0.020))  # 20 mm of give (a cable, a soft object)
    _home_until_done(r)
    assert not r.ctl.homed
    assert r.ctl.faults & control.F_HOME_NOT_BOTTOM, r.ctl.faults


def test_a_descent_that_stops_above_its_start_is_not_the_bottom():
    class Slides(Screw):  # something slides under the carriage while it backs off up
        def step(self, dt, duty_frac, enable):
            Screw.step(self, dt, duty_frac, enable)
            if self.pos > 0.304:
                self.floor = 0.302
            if getattr(self, "floor", None) is not None and self.pos < self.floor:
                self.pos = self.floor
                self.vel = 0.0

    r = Rig(plant=Slides(start_m=0.30))
    _home_until_done(r)
    assert not r.ctl.homed and r.ctl.faults & control.F_HOME_NOT_BOTTOM


def test_a_rigid_block_is_found_by_the_first_ascent_at_homing_speed():
    """Blocked at 0.30 m: no signal this board has tells the block from the end stop, so it homes
    there; the move to the soft maximum then meets the top end stop 0.34 m up at homing speed,
    not at cruise speed, and latches travel_mismatch (not homed any more)."""
    plant = Floor(0.30, 0.35)
    r = Rig(plant=plant)
    _home_until_done(r)
    assert r.ctl.homed  # (not verified: see the next test)
    assert r.ctl.move_to(r.p["soft_max_um"], r.now) == 0
    r.run(60000, lambda rr: rr.ctl.state != control.MOVING)
    assert plant.pos >= plant.travel - 1e-6  # it did reach the top end stop...
    assert plant.impact_speed <= r.p["v_home_um_s"] * 1e-6 * 1.15, plant.impact_speed  # slowly
    assert r.ctl.state == control.FAULT and r.ctl.faults & control.F_TRAVEL
    assert _name(control.F_TRAVEL) == "travel_mismatch"
    assert not r.ctl.homed
    assert r.ctl.move_to(100000, r.now) == 4  # latched: refused until cleared and re-homed
    r.ctl.clear(False)
    assert r.ctl.move_to(100000, r.now) == 8  # NOT_HOMED


def test_after_one_ascent_to_the_soft_maximum_the_column_runs_at_cruise_speed():
    r = Rig(plant=Screw(start_m=0.02))
    r.home()
    assert not r.ctl.travel_verified
    explored = r.ctl.frontier_um * 1e-6  # the descent's start (and the back-off) is explored
    assert explored >= 0.02
    above = [0.0]

    def watch(rr):
        if rr.plant.pos > explored + 0.001:
            above[0] = max(above[0], abs(rr.plant.vel))
        return rr.ctl.state == control.IDLE

    assert r.ctl.move_to(r.p["soft_max_um"], r.now) == 0
    assert r.run(80000, watch)
    assert r.ctl.travel_verified and r.ctl.faults == 0
    assert 0.0 < above[0] <= r.p["v_home_um_s"] * 1e-6 * 1.15  # unexplored: homing speed
    for target in (100000, 500000):
        r.max_speed = 0.0
        assert r.ctl.move_to(target, r.now) == 0
        assert r.run(60000, lambda rr: rr.ctl.state == control.IDLE)
        assert r.max_speed >= 0.9 * r.p["v_cruise_um_s"] * 1e-6


def _switch(plant):
    return plant.pos <= 0.0005  # closes in the last 0.5 mm


def test_with_a_bottom_switch_homing_is_verified_at_once():
    r = Rig(plant=Screw(start_m=0.05))
    r.bottom = _switch
    r.home()
    assert r.ctl.travel_verified and r.ctl.faults == 0


def test_with_a_bottom_switch_a_rigid_block_faults_instead_of_homing():
    r = Rig(plant=Floor(0.30, 0.35))
    r.bottom = _switch
    _home_until_done(r)
    assert not r.ctl.homed and r.ctl.faults & control.F_HOME_NOT_BOTTOM


def test_a_bottom_switch_stuck_closed_or_open_faults_homing():
    for stuck in (True, False):
        r = Rig(plant=Screw(start_m=0.05))
        r.bottom = (lambda plant, v=stuck: v)
        _home_until_done(r)
        assert not r.ctl.homed and r.ctl.faults & control.F_HOME_NOT_BOTTOM, stuck
