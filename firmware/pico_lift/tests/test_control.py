"""Homing, moves, limits, stall, e-stop latch and velocity expiry of the control core."""

from lift import control, ticks

from fwtest import Rig


def test_homing_finds_the_bottom_end_without_a_fault():
    r = Rig()
    r.home()
    assert r.ctl.faults == 0
    assert r.ctl.travel_um == 0
    assert r.plant.pos < 0.0001


def test_moves_are_refused_until_homed():
    r = Rig()
    assert r.ctl.move_to(300000, r.now) == 8
    assert r.ctl.set_velocity(1000, r.now) == 8
    r.run(500)
    assert r.duty == 0


def test_move_reaches_target_within_tolerance_under_the_speed_cap():
    r = Rig()
    r.home()
    for target in (300000, 50000, 600000, 599000):
        assert r.ctl.move_to(target, r.now) == 0
        assert r.run(60000, lambda rr: rr.ctl.state == control.IDLE)
        assert abs(r.plant.pos * 1e6 - target) <= 300, (target, r.plant.pos)
        assert r.ctl.at_target
    assert r.max_speed <= 0.035


def test_targets_outside_the_soft_limits_are_refused():
    r = Rig()
    r.home()
    assert r.ctl.move_to(r.p["soft_max_um"] + 1, r.now) == 2
    assert r.ctl.move_to(r.p["soft_min_um"] - 1, r.now) == 2
    assert r.ctl.state == control.IDLE


def test_velocity_mode_stops_at_the_soft_limit():
    r = Rig()
    r.home()
    t_end = 60000  # the first ascent after homing is at homing speed above the explored travel
    t = 0
    while t < t_end:
        r.ctl.set_velocity(30000, r.now)
        r.run(100)
        t += 100
    assert r.plant.pos * 1e6 <= r.p["soft_max_um"] + 500
    assert r.plant.pos * 1e6 >= r.p["soft_max_um"] - 2000


def test_velocity_command_expires():
    r = Rig()
    r.home()
    r.ctl.set_velocity(20000, r.now)
    r.run(r.p["vel_timeout_ms"] + 20)
    assert r.ctl.state == control.IDLE
    assert r.duty == 0


def test_stall_during_a_move_latches_a_fault():
    r = Rig()
    r.home()
    r.ctl.move_to(400000, r.now)
    r.run(2000)
    r.plant.blocked = True
    assert r.run(5000, lambda rr: rr.ctl.state == control.FAULT)
    assert r.ctl.faults & control.F_STALL
    assert r.duty == 0 and not r.enable
    assert r.ctl.move_to(300000, r.now) == 4
    r.plant.blocked = False
    assert r.ctl.clear(False) == 0
    assert r.ctl.move_to(300000, r.now) == 0


def test_estop_latches_until_released_and_cleared():
    r = Rig()
    r.home()
    r.ctl.move_to(400000, r.now)
    r.run(1000)
    r.estop = True
    r.run(10)
    assert r.ctl.state == control.ESTOP and r.duty == 0 and not r.enable
    assert r.ctl.clear(True) == 3
    assert r.ctl.move_to(300000, r.now) == 3
    r.estop = False
    r.run(100)
    assert r.ctl.state == control.ESTOP
    assert r.ctl.move_to(300000, r.now) == 3
    assert r.ctl.clear(False) == 0
    assert r.ctl.state == control.IDLE


def test_a_move_across_the_tick_wrap_is_unaffected():
    r = Rig(start_ms=ticks.PERIOD - 3000)
    r.home()
    r.ctl.move_to(200000, r.now)
    assert r.run(60000, lambda rr: rr.ctl.state == control.IDLE)
    assert abs(r.plant.pos * 1e6 - 200000) <= 300
    assert r.max_speed <= 0.035


def test_encoder_jump_is_a_latched_fault():
    r = Rig()
    r.home()
    r.ctl.move_to(300000, r.now)
    r.run(500)
    r.plant.offset += 5000
    r.run(20)
    assert r.ctl.faults & control.F_ENCODER
    assert r.ctl.state == control.FAULT


def test_long_saturation_does_not_wind_up_into_overshoot():
    r = Rig()
    r.home()
    r.ctl.move_to(300000, r.now)
    r.run(1000)
    # Half the motor's strength for a long stretch: the drive saturates, the lift lags far behind.
    r.plant.full = 0.012
    r.run(8000)
    r.plant.full = 0.06
    peak = [0.0]

    def track(rr):
        peak[0] = max(peak[0], rr.plant.pos)
        return rr.ctl.state == control.IDLE
    assert r.run(60000, track)
    assert peak[0] * 1e6 <= 300000 + 300
