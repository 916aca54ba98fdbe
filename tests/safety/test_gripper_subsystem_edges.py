"""Edges of the gripper subsystem (host/yor_host/safety/gripper.py) found by mutation testing
(scripts/mutation.py): a single lost reply, a failed hold, a reset that must not arm the Bus
Watchdog of a squeezing jaw or must bring torque back, the servo's current-limit cap as reported,
the servo's clock as the samples' stamp, a reboot as the servo's restart.

The rig of tests/safety/test_gripper_supervised.py: both grippers built by ``build_grippers`` on
one emulated U2D2 (hil_sim.dynamixel over a pty, the official dynamixel_sdk on the host side),
stepped by the supervisor on a virtual clock the emulated servos share; the SDK's timeouts stay on
the wall clock."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator

import pytest
from test_gripper_supervised import (
    ARMS,
    GRIP_MA,
    LEFT,
    OBJECT_RAD,
    RIGHT,
    Clock,
    Rig,
    grip_left,
    make_rig,
)

from hil_sim import dynamixel as emu
from yor_host.commands import GripperCommand, Source
from yor_host.core.changes import Change
from yor_host.hal import gripper as g
from yor_host.safety.gripper import SILENT_AFTER, build_grippers
from yor_host.safety.supervisor import State, Supervisor, SupervisorConfig


@pytest.fixture
def rig() -> Iterator[Rig]:
    yield from make_rig(wall=False)


@pytest.fixture
def left_only() -> Iterator[Rig]:
    """The left gripper alone on the bus and under the supervisor, polled every step."""
    clock = Clock()
    with emu.EmulatedDynamixelBus({ARMS.left_gripper_id: "XM430-W350"}, boot_time_s=0.05,
                                  clock=clock) as bus:
        _shared, subs = build_grippers(ARMS, bus.port, poll_period_s=1e-5)
        left = {LEFT: subs[LEFT]}
        left[LEFT].driver.connect()
        sup = Supervisor([left[LEFT]], SupervisorConfig())
        r = Rig(bus, left, sup, clock)
        r.run(0.05)
        sup.enable(None, r.now)
        yield r
        left[LEFT].driver.disconnect()


def while_the_servo_reboots(rig: Rig, name: str, call: Callable[[], None]) -> None:
    """Run ``call``, during which the host reboots the servo: the virtual clock goes on while the
    servo boots (as the wall clock would while the host waits for it), and stands still again
    once it has booted, so the host's writes after the reboot come in time."""
    servo = rig.servo(name)
    reboots = servo.reboots
    done = threading.Event()

    def tick() -> None:
        while not done.is_set():
            with rig.bus.lock:
                booting = servo.reboots == reboots or servo.booting_until_s != -math.inf
            if booting:
                rig.clock.t += 0.002
            time.sleep(0.001)

    th = threading.Thread(target=tick, daemon=True)
    th.start()
    try:
        call()
    finally:
        done.set()
        th.join()
    assert servo.reboots == reboots + 1


def test_one_lost_reply_neither_mutes_nor_faults_the_gripper(rig: Rig) -> None:
    """A timeout is retried by the next poll (20 ms on); only SILENT_AFTER in a row mute the servo
    to a probe every 250 ms, which is past its 200 ms feedback timeout."""
    left = rig.subs[LEFT]
    assert SILENT_AFTER > 1
    rig.servo(LEFT).responsive = False
    for _ in range(10):
        rig.run(0.01)
        if left.errors:
            break
    rig.servo(LEFT).responsive = True
    assert len(left.errors) == 1, left.errors
    assert not left.silent
    rig.run(0.5)
    assert rig.sup.state(LEFT) is State.ENABLED, rig.sup.latched_reason(LEFT)
    assert len(left.errors) == 1
    rig.run(0.3, {LEFT: GripperCommand.position(1.0, 300.0)})
    assert rig.servo(LEFT).theta_rad > 0.9  # and it takes commands at once


def test_a_failed_hold_counts_as_a_timeout_and_is_recorded_with_its_reason(rig: Rig) -> None:
    """The runtime reports a gripper's last error as why its device is not seen: each failure,
    the stop's hold too, is kept with the driver's message; the hold's timeout counts toward
    muting the silent servo like a read's."""
    left = rig.subs[LEFT]
    rig.run(0.05, {LEFT: GripperCommand.position(1.0, 300.0)})  # moving: the stop writes a hold
    rig.servo(LEFT).responsive = False
    rig.sup.disable(LEFT, rig.now)
    for _ in range(10):
        rig.run(0.01)
        if left.silent:
            break
    assert left.silent
    assert len(left.errors) == SILENT_AFTER, left.errors  # the hold's timeout was one of them
    assert all(e.startswith("no answer from") and f"ID {ARMS.left_gripper_id}" in e
               for e in left.errors), left.errors


def test_a_reset_while_squeezing_leaves_the_bus_watchdog_off_so_the_grip_holds(rig: Rig) -> None:
    """A fault that is not the servo's own (its feedback went stale; torque on, no error) is
    reset without touching the servo: the Bus Watchdog stays off while the jaw squeezes, so a
    host dying right after the reset does not loosen the grip."""
    grip_left(rig)
    rig.run(0.05)
    servo = rig.servo(LEFT)
    assert servo.register(g.ADDR_BUS_WATCHDOG) == 0
    servo.responsive = False
    rig.run(0.5)
    assert "feedback stale" in rig.sup.latched_reason(LEFT)
    servo.responsive = True
    rig.run(0.3)
    assert not rig.subs[LEFT].silent and servo.torque_enabled
    rig.sup.reset(rig.now, Source.TELEOP)
    assert servo.register(g.ADDR_BUS_WATCHDOG) == 0
    before = servo.current_ma
    assert before > 0.8 * GRIP_MA
    rig.host_dead(0.5)
    assert servo.watchdog_fired_s is None
    assert servo.torque_enabled and servo.current_ma > 0.95 * before
    assert abs(servo.theta_rad - OBJECT_RAD) < 0.05


def test_torque_found_off_is_latched_and_a_reset_brings_it_back_without_motion(rig: Rig) -> None:
    servo = rig.servo(RIGHT)
    rig.run(0.3, {RIGHT: GripperCommand.position(0.8, 300.0)})
    with rig.bus.lock:  # another tool on the bus switched it off
        assert servo.write(g.ADDR_TORQUE_ENABLE, bytes([0]), rig.now) == 0
    rig.run(0.1)
    assert rig.sup.state(RIGHT) is State.FAULT
    assert "torque_off" in rig.sup.latched_reason(RIGHT)
    theta = servo.theta_rad
    rig.sup.reset(rig.now, Source.TELEOP)
    assert servo.torque_enabled
    rig.run(0.2)
    assert abs(servo.theta_rad - theta) < 0.02  # torque back at the present position
    rig.sup.enable(RIGHT, rig.now)
    rig.run(0.3, {RIGHT: GripperCommand.position(0.3, 300.0)})
    assert rig.sup.state(RIGHT) is State.ENABLED
    assert servo.theta_rad < theta - 0.2  # goals reach it again


def test_a_current_above_what_the_servo_accepted_is_capped_and_reported(rig: Rig) -> None:
    """The grip force limit (600 mA) is 223.05 of the XM430's 2.69 mA units: the servo's Current
    Limit is 223 units, so a command at the limit is sent at what the servo accepted."""
    left = rig.subs[LEFT]
    applied = left.driver.current_limit_ma
    assert applied < left.limits.current_max_ma  # else nothing is capped and this tests nothing
    rig.sup.submit(Source.TELEOP, LEFT, GripperCommand.position(0.8, left.limits.current_max_ma),
                   rig.now)
    out = rig.sup.step(rig.now)[LEFT]
    assert out.sent == GripperCommand.position(0.8, applied)
    assert out.changes == [Change("current_ma", left.limits.current_max_ma, applied,
                                  f"the servo's current limit {applied:.0f} mA")]
    with rig.bus.lock:
        units = rig.servo(LEFT).register(g.ADDR_GOAL_CURRENT)
    assert units * 2.69 == pytest.approx(applied)


def test_reads_faster_than_the_servos_millisecond_are_each_fresh(left_only: Rig) -> None:
    """A fast bus or a simulation running ahead of the wall clock reads the servo several times
    within one of its milliseconds: each sample is newer than the last (one microsecond per
    read), none is dropped as a duplicate."""
    rig = left_only
    for _ in range(30):
        rig.run(0.0002, dt=0.0002)  # five reads per servo millisecond
        assert rig.sup.feedback_age_s(LEFT, rig.now) == {"left_gripper": 0.0}


def test_samples_are_stamped_by_the_servos_clock_a_microsecond_apart_within_one_tick(
        left_only: Rig) -> None:
    rig = left_only
    left = rig.subs[LEFT]
    servo = rig.servo(LEFT)
    stamps = []
    with rig.bus.lock:
        tick = servo.register(g.ADDR_REALTIME_TICK)
    for i in range(5):  # the servo's time stands still; the host's goes on
        (fb,) = left.poll_feedback(rig.now + 0.001 * (i + 1))
        stamps.append(fb.device_stamp)
    first = stamps[0]
    assert first == pytest.approx(round(first, 3), abs=2e-6)  # whole ms (+ µs of earlier reads)
    assert [s - first for s in stamps] == pytest.approx([i * 1e-6 for i in range(5)], abs=1e-9)
    rig.clock.t += 0.01  # the servo's clock goes on: its first read in a new tick
    rig.bus.advance(rig.clock.t)
    (fb,) = left.poll_feedback(rig.now + 1.0)
    with rig.bus.lock:
        tick_now = servo.register(g.ADDR_REALTIME_TICK)
    assert fb.device_stamp == pytest.approx(round(first, 3) + (tick_now - tick) / 1000.0,
                                            abs=1e-9)  # a new tick: the microseconds start over


def test_a_reset_that_reboots_the_servo_is_recorded_as_its_restart(left_only: Rig) -> None:
    rig = left_only
    rig.bus.inject_hardware_error(ARMS.left_gripper_id, g.HW_OVERLOAD)
    rig.run(0.05)
    assert "reports overload" in rig.sup.latched_reason(LEFT)
    assert not any("restarted" in text for _t, _n, text in rig.sup.events)
    while_the_servo_reboots(rig, LEFT, lambda: rig.sup.reset(rig.now, Source.TELEOP))
    assert rig.subs[LEFT].driver.stats.reboots == 1
    rig.run(0.05)
    assert (LEFT, "left_gripper restarted") in [(n, text) for _t, n, text in rig.sup.events]
    assert rig.sup.state(LEFT) is State.DISABLED  # a restart while enabled would latch again
    rig.sup.enable(LEFT, rig.now)
    rig.run(0.3, {LEFT: GripperCommand.position(1.0, 300.0)})
    assert rig.sup.state(LEFT) is State.ENABLED
    assert rig.servo(LEFT).theta_rad > 0.9


def test_corrupt_replies_are_retried_not_muted_and_the_record_keeps_the_newest_50(
        left_only: Rig) -> None:
    """Noise on the bus (bad CRCs) is no silent servo: each poll tries again. The gripper's error
    record (the runtime shows its last entry) stays bounded: the newest 50."""
    rig = left_only
    left = rig.subs[LEFT]
    rig.bus.corrupt_replies(60)
    for _ in range(60):
        rig.run(0.001, dt=0.001)
    assert not left.silent
    assert len(left.errors) == 50
    assert all(e.startswith("corrupt replies from") for e in left.errors)
    assert f"({left.driver.stats.corrupt_replies} so far)" in left.errors[-1]  # the newest last
    assert f"({left.driver.stats.corrupt_replies - 49} so far)" in left.errors[0]
