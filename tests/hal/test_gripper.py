"""The gripper driver (yor_host/hal/gripper.py) through dynamixel_sdk against the emulated
Dynamixel bus on a pty: model check, current units, grip detection, hardware errors, failures."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterator

import pytest

from hil_sim import dynamixel as emu
from hil_sim.dynamixel.protocol import ERR_ACCESS
from yor_host.hal import gripper as g
from yor_host.hal.gripper import GripperDriver, GripperState

SERVOS = {1: "XM430-W350", 2: "XL430-W250", 3: "XL330-M288"}


@pytest.fixture
def bus() -> Iterator[emu.EmulatedDynamixelBus]:
    with emu.EmulatedDynamixelBus(SERVOS, boot_time_s=0.05) as b:
        yield b


@pytest.fixture
def driver(bus: emu.EmulatedDynamixelBus) -> Iterator[GripperDriver]:
    d = GripperDriver(bus.port, 1, current_limit_ma=1000.0, grip_current_ma=600.0)
    d.connect()
    yield d
    d.disconnect()


def wait_for(d: GripperDriver, pred: Callable[[GripperState], bool],
             timeout_s: float = 2.0) -> GripperState:
    end = time.monotonic() + timeout_s
    while True:
        state = d.read_state()
        if pred(state):
            return state
        if time.monotonic() > end:
            raise AssertionError(f"timed out; last state {state}")
        time.sleep(0.01)


def settle(d: GripperDriver, timeout_s: float = 2.0) -> GripperState:
    """Wait until position and current stop changing."""
    last = d.read_state()
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        time.sleep(0.05)
        state = d.read_state()
        if (abs(state.position_rad - last.position_rad) < 0.002
                and abs(state.current_ma - last.current_ma) < 5 and not state.moving):
            return state
        last = state
    raise AssertionError(f"did not settle; last state {last}")


# -- connect and configuration ----------------------------------------------------------------
def test_connect_checks_the_model_and_configures_mode_5(bus: emu.EmulatedDynamixelBus,
                                                        driver: GripperDriver) -> None:
    assert driver.model is not None and driver.model.name == "XM430-W350"
    assert driver.firmware_version == 48
    servo = bus.servo(1)
    assert servo.register(g.ADDR_OPERATING_MODE) == g.MODE_CURRENT_BASED_POSITION
    assert servo.register(g.ADDR_CURRENT_LIMIT) == round(1000 / 2.69)  # 372 units
    assert driver.current_limit_ma == pytest.approx(372 * 2.69)
    assert servo.torque_enabled
    assert driver.clamps == []
    state = driver.read_state()
    assert state.position_rad == pytest.approx(1.2, abs=0.002)  # no jump at torque on
    assert state.goal_position_rad == pytest.approx(state.position_rad)
    assert state.voltage_v == pytest.approx(12.0)
    assert state.temperature_c == 30.0
    assert state.torque_enabled and not state.alert and state.hardware_errors == ()
    assert g.latency_timer_ms(bus.port) is None  # a pty has no FTDI latency timer


def test_current_limit_is_clamped_to_the_model_and_reported(bus: emu.EmulatedDynamixelBus
                                                            ) -> None:
    d = GripperDriver(bus.port, 1, current_limit_ma=5000.0)
    d.connect()
    assert bus.servo(1).register(g.ADDR_CURRENT_LIMIT) == 1193
    assert d.current_limit_ma == pytest.approx(1193 * 2.69)
    [clamp] = d.clamps
    assert (clamp.field, clamp.requested) == ("current_limit", 5000.0)
    assert clamp.limit == "XM430-W350 current limit range 0..3209 mA"
    assert clamp.sent == pytest.approx(1193 * 2.69)
    d.disconnect()


def test_xl330_uses_milliamp_units(bus: emu.EmulatedDynamixelBus) -> None:
    d = GripperDriver(bus.port, 3, current_limit_ma=800.0)
    d.connect()
    assert d.model is not None and d.model.name == "XL330-M288"
    assert bus.servo(3).register(g.ADDR_CURRENT_LIMIT) == 800
    bus.place_object(3, 0.4)
    d.close(500.0)
    state = wait_for(d, lambda s: s.gripping)
    state = settle(d)
    assert abs(state.current_ma) == pytest.approx(500, rel=0.05)
    assert abs(bus.servo(3).register(g.ADDR_PRESENT_CURRENT)) == pytest.approx(500, rel=0.05)
    d.disconnect()


def test_xl430_is_refused_with_a_clear_error(bus: emu.EmulatedDynamixelBus) -> None:
    d = GripperDriver(bus.port, 2)
    with pytest.raises(g.GripperModelError, match=r"XL430-W250.*no current sensing"):
        d.connect()
    assert not d.connected
    assert bus.servo(2).register(g.ADDR_OPERATING_MODE) == g.MODE_POSITION  # untouched


# -- gripping ---------------------------------------------------------------------------------
def test_close_on_an_object_stops_there_and_squeezes_at_the_limit(
        bus: emu.EmulatedDynamixelBus, driver: GripperDriver) -> None:
    bus.place_object(1, 0.5)
    t0 = time.monotonic()
    applied = driver.close(600.0)
    assert applied == pytest.approx(223 * 2.69)  # 600 mA in 2.69 mA units
    wait_for(driver, lambda s: s.gripping)
    grip_s = time.monotonic() - t0
    state = settle(driver)
    assert state.gripping and not state.closed_empty
    assert 0.5 - 0.03 < state.position_rad <= 0.5 + 0.002  # at the object, not the goal
    assert state.goal_position_rad == pytest.approx(-0.1, abs=0.002)
    assert abs(state.current_ma) == pytest.approx(applied, rel=0.03)
    assert grip_s < 1.0


def test_open_releases(bus: emu.EmulatedDynamixelBus, driver: GripperDriver) -> None:
    bus.place_object(1, 0.5)
    driver.close()
    wait_for(driver, lambda s: s.gripping)
    driver.open()
    state = wait_for(driver, lambda s: abs(s.position_rad - 1.2) < 0.01 and not s.moving)
    assert not state.gripping
    assert abs(state.current_ma) < 100


def test_close_on_nothing_is_not_a_grip(bus: emu.EmulatedDynamixelBus,
                                        driver: GripperDriver) -> None:
    driver.close()
    wait_for(driver, lambda s: s.closed_empty)
    state = settle(driver)
    assert state.closed_empty and not state.gripping
    assert -0.03 < state.position_rad <= 0.002


def test_grip_current_above_the_limit_is_clamped(driver: GripperDriver) -> None:
    applied = driver.close(5000.0)
    assert applied == pytest.approx(driver.current_limit_ma)
    assert driver.clamps[-1].field == "goal_current"
    assert driver.clamps[-1].requested == 5000.0
    driver.set_position(3.0)
    assert driver.clamps[-1].field == "position"
    assert driver.clamps[-1].sent == 1.2
    assert "jaw travel" in driver.clamps[-1].limit and "rad" in driver.clamps[-1].limit


def test_hold_keeps_the_grip(bus: emu.EmulatedDynamixelBus, driver: GripperDriver) -> None:
    bus.place_object(1, 0.5)
    driver.close(600.0)
    wait_for(driver, lambda s: s.gripping)
    held = driver.hold()
    assert held.gripping
    time.sleep(0.2)
    state = driver.read_state()
    assert state.gripping and abs(state.current_ma) == pytest.approx(600, rel=0.05)
    assert state.goal_position_rad == pytest.approx(-0.1, abs=0.002)


def test_hold_stops_a_moving_jaw(driver: GripperDriver) -> None:
    driver.set_position(0.2)
    state = wait_for(driver, lambda s: s.moving, timeout_s=0.5)
    held = driver.hold()
    time.sleep(0.2)
    state = driver.read_state()
    assert state.position_rad == pytest.approx(held.position_rad, abs=0.02)
    assert state.position_rad > 0.3  # it stopped well short of 0.2
    assert state.goal_position_rad == pytest.approx(held.position_rad, abs=0.002)


# -- hardware errors --------------------------------------------------------------------------
def test_overload_is_decoded_and_reboot_clears_it(bus: emu.EmulatedDynamixelBus) -> None:
    bus.servo(1).jaw.overload_time_s = 0.3
    d = GripperDriver(bus.port, 1, current_limit_ma=5000.0)
    d.connect()
    bus.place_object(1, 0.5)
    d.close(5000.0)  # the model's full 3.2 A, held: an overload
    state = wait_for(d, lambda s: bool(s.hardware_errors), timeout_s=2.0)
    assert state.hardware_errors == ("overload",)
    assert state.alert and not state.torque_enabled
    with pytest.raises(g.GripperHardwareError, match="overload") as info:
        d.close()
    assert info.value.flags == ("overload",)
    t0 = time.monotonic()
    assert d.reboot() == ("overload",)
    reboot_s = time.monotonic() - t0
    state = d.read_state()
    assert state.hardware_errors == () and not state.alert and state.torque_enabled
    assert bus.servo(1).register(g.ADDR_OPERATING_MODE) == g.MODE_CURRENT_BASED_POSITION
    assert state.goal_position_rad == pytest.approx(state.position_rad, abs=0.002)
    assert d.stats.reboots == 1
    assert reboot_s < 0.5
    d.disconnect()


def test_injected_error_names_every_flag(bus: emu.EmulatedDynamixelBus,
                                         driver: GripperDriver) -> None:
    bus.inject_hardware_error(1, g.HW_OVERHEATING | g.HW_ELECTRICAL_SHOCK)
    state = driver.read_state()
    assert state.hardware_errors == ("overheating", "electrical_shock")
    assert g.hardware_error_names(0x41) == ("input_voltage", "bit_6")
    driver.reboot()
    assert driver.read_state().hardware_errors == ()


def test_connect_to_a_faulted_servo_keeps_the_port_for_a_reboot(
        bus: emu.EmulatedDynamixelBus) -> None:
    bus.inject_hardware_error(1, g.HW_OVERLOAD)
    d = GripperDriver(bus.port, 1)
    with pytest.raises(g.GripperHardwareError, match="overload"):
        d.connect()
    assert d.reboot() == ("overload",)
    assert d.read_state().torque_enabled
    d.disconnect()


# -- failures ---------------------------------------------------------------------------------
def test_missing_port_is_a_clear_error() -> None:
    t0 = time.monotonic()
    with pytest.raises(g.GripperPortError, match=r"/dev/ttyUSB-nonexistent.*U2D2"):
        GripperDriver("/dev/ttyUSB-nonexistent", 1).connect()
    assert time.monotonic() - t0 < 0.5


def test_silent_id_times_out_quickly(bus: emu.EmulatedDynamixelBus) -> None:
    d = GripperDriver(bus.port, 9, retries=1)
    t0 = time.monotonic()
    with pytest.raises(g.GripperTimeoutError, match=r"no answer from Dynamixel ID 9.*2 tries"):
        d.connect()
    elapsed = time.monotonic() - t0
    assert elapsed < 0.5
    assert d.stats.timeouts == 2
    assert not d.connected


def test_servo_going_silent_mid_run(bus: emu.EmulatedDynamixelBus,
                                    driver: GripperDriver) -> None:
    bus.servo(1).responsive = False
    with pytest.raises(g.GripperTimeoutError, match="XM430-W350"):
        driver.read_state()
    bus.servo(1).responsive = True
    assert driver.read_state().torque_enabled


def test_crc_errors_are_counted_and_retried(bus: emu.EmulatedDynamixelBus,
                                            driver: GripperDriver) -> None:
    bus.corrupt_replies(1)
    state = driver.read_state()  # the retry succeeds
    assert state.torque_enabled
    assert driver.stats.corrupt_replies == 1 and driver.stats.retries == 1
    bus.corrupt_replies(2)
    with pytest.raises(g.GripperCommError, match="corrupt replies"):
        driver.read_state()
    assert driver.stats.corrupt_replies == 3


def test_refused_write_names_the_error(bus: emu.EmulatedDynamixelBus) -> None:
    d = GripperDriver(bus.port, 1)
    d.connect()
    with pytest.raises(g.GripperRefusedError, match="access error") as info:
        d._write(g.ADDR_OPERATING_MODE, 1, 3, "operating mode")  # EEPROM, torque on
    assert info.value.error == ERR_ACCESS
    assert d.stats.refused == 1
    d.disconnect()


def test_values_that_need_stuffing_are_never_sent(driver: GripperDriver) -> None:
    with pytest.raises(g.GripperError, match="unstuffed"):
        driver._write(g.ADDR_GOAL_POSITION, 4, -131073, "goal position")  # FF FF FD FF


def test_read_state_round_trip_time(driver: GripperDriver) -> None:
    times = []
    for _ in range(100):
        t0 = time.perf_counter()
        driver.read_state()
        times.append(time.perf_counter() - t0)
    times.sort()
    median_ms = times[50] * 1e3
    print(f"read_state over the pty: median {median_ms:.2f} ms, max {times[-1] * 1e3:.2f} ms")
    assert median_ms < 20.0
    assert math.isfinite(times[-1])


# -- the Bus Watchdog and the shared port ------------------------------------------------------
def test_connect_sets_the_bus_watchdog_and_clears_a_dead_hosts_error(
        bus: emu.EmulatedDynamixelBus) -> None:
    d = GripperDriver(bus.port, 1, current_limit_ma=1000.0, bus_watchdog_ms=100)
    d.connect()
    try:
        servo = bus.servo(1)
        assert servo.register(g.ADDR_BUS_WATCHDOG) == 5  # 5 x 20 ms
        assert d.bus_watchdog_ms == 100.0
        d.set_position(0.2)
        time.sleep(0.2)  # the host goes silent: the servo stops where it is
        assert servo.watchdog_fired_s is not None
        assert servo.torque_enabled
        state = d.read_state()
        assert state.bus_watchdog_expired and state.torque_enabled
        with pytest.raises(g.GripperRefusedError, match="data range"):
            d.set_position(1.0)  # goals are read-only until cleared
        d.disconnect()
        d.connect()  # a new host: 0 clears it, then the watchdog is set again
        assert servo.register(g.ADDR_BUS_WATCHDOG) == 5
        assert not d.read_state().bus_watchdog_expired
        d.set_position(1.0)
    finally:
        d.disconnect()


def test_bus_watchdog_rounds_down_to_its_unit_and_zero_leaves_it_off(
        bus: emu.EmulatedDynamixelBus) -> None:
    for ms, units in ((130, 6), (10, 1), (0, 0), (5000, 127)):
        d = GripperDriver(bus.port, 1, bus_watchdog_ms=ms)
        d.connect()
        assert bus.servo(1).register(g.ADDR_BUS_WATCHDOG) == units, ms
        assert d.bus_watchdog_ms == units * 20
        d.torque_off()  # nothing counts with torque off
        d.disconnect()
    with pytest.raises(g.GripperError, match="bus_watchdog_ms"):
        GripperDriver(bus.port, 1, bus_watchdog_ms=float("nan"))


def test_a_silent_host_stops_the_jaw_within_the_watchdog_period(
        bus: emu.EmulatedDynamixelBus) -> None:
    """The host dies mid-motion (its driver thread stops): measured from the host's last packet
    to the servo at rest with its goal where it stopped, on the emulator's wall clock."""
    d = GripperDriver(bus.port, 1, bus_watchdog_ms=100, profile_velocity_rad_s=0.5)
    d.connect()
    try:
        d.set_position(-0.1)  # closing, 2.6 s at 0.5 rad/s: still moving when the host dies
        servo = bus.servo(1)
        last = servo.last_instruction_s
        end = time.monotonic() + 1.0
        while servo.watchdog_fired_s is None and time.monotonic() < end:
            time.sleep(0.001)
        assert servo.watchdog_fired_s is not None
        stop_s = servo.watchdog_fired_s - last
        theta = servo.theta_rad
        time.sleep(0.05)
        assert abs(servo.theta_rad - theta) < 2e-3  # settled onto the tick it stopped at
        assert abs(servo.velocity_rad_s) < 0.01
        assert servo.torque_enabled
        assert 0.100 <= stop_s <= 0.150, stop_s  # 1 ms emulator tick; slack for a loaded CI
        print(f"host silent -> jaw stopped after {stop_s * 1000:.1f} ms (watchdog 100 ms)")
    finally:
        d.disconnect()


def test_a_killed_host_that_closed_the_port_stops_the_jaw_within_the_watchdog(
        bus: emu.EmulatedDynamixelBus) -> None:
    """The host process dies mid-motion and its port closes (no slave on the pty any more): the
    servo's Bus Watchdog still runs, so the jaw stops within it, not at its old goal."""
    d = GripperDriver(bus.port, 1, bus_watchdog_ms=100, profile_velocity_rad_s=0.5)
    d.connect()
    d.set_position(-0.1)  # closing for ~2.6 s
    servo = bus.servo(1)
    last = servo.last_instruction_s
    d.disconnect()  # the port closes with the process
    end = time.monotonic() + 1.0
    while servo.watchdog_fired_s is None and time.monotonic() < end:
        time.sleep(0.001)
    assert servo.watchdog_fired_s is not None, "the watchdog never fired without a host"
    assert servo.watchdog_fired_s - last <= 0.2
    theta = servo.theta_rad
    time.sleep(0.1)
    assert abs(servo.theta_rad - theta) < 2e-3 and servo.torque_enabled


def test_two_drivers_share_one_port_without_interleaving(
        bus: emu.EmulatedDynamixelBus) -> None:
    import threading

    shared = g.GripperBus(bus.port)
    a = GripperDriver(bus.port, 1, bus=shared)
    b = GripperDriver(bus.port, 3, bus=shared)  # the XL330 on the same U2D2
    a.connect()
    b.connect()
    errors: list[BaseException] = []

    def hammer(d: GripperDriver) -> None:
        try:
            for _ in range(40):
                d.read_state()
        except BaseException as e:  # reported by the assertion below
            errors.append(e)

    threads = [threading.Thread(target=hammer, args=(d,)) for d in (a, b)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert not errors, errors
    assert a.stats.corrupt_replies == b.stats.corrupt_replies == 0
    assert a.stats.timeouts == b.stats.timeouts == 0
    a.disconnect()
    assert shared.handler is not None  # b still uses it
    assert b.read_state().torque_enabled
    b.disconnect()
    assert shared.handler is None


def test_a_restarting_host_adopts_a_squeezing_servo_without_letting_go(
        bus: emu.EmulatedDynamixelBus, driver: GripperDriver) -> None:
    bus.place_object(1, 0.5)
    driver.close()
    gripping = wait_for(driver, lambda s: s.gripping)
    driver.disconnect()  # the host dies holding the object
    servo = bus.servo(1)
    offs = servo.torque_offs
    again = GripperDriver(bus.port, 1, current_limit_ma=1000.0, grip_current_ma=600.0)
    again.connect()
    try:
        assert again.adopted
        assert servo.torque_offs == offs  # torque never went off
        state = again.read_state()
        assert state.gripping and state.goal_position_rad == gripping.goal_position_rad
        assert abs(state.current_ma) >= 0.95 * abs(gripping.current_ma)  # not loosened
    finally:
        again.disconnect()
    other = GripperDriver(bus.port, 1, current_limit_ma=500.0)  # another current limit
    with pytest.raises(g.GripperError, match="would drop what it holds"):
        other.connect()
    assert servo.torque_enabled and servo.torque_offs == offs
    other.disconnect()


# -- the waiting port handler (hal/gripper_bus.py) ---------------------------------------------
def test_the_waiting_port_handler_changes_only_how_a_read_waits() -> None:
    """Every byte on the wire and every timeout stay the SDK's: only readPort is replaced."""
    import dynamixel_sdk as dxl

    own = {k for k, v in vars(g.WaitingPortHandler).items() if callable(v)}
    assert own == {"readPort"}
    assert issubclass(g.WaitingPortHandler, dxl.PortHandler)


def test_a_timed_out_read_sleeps_instead_of_spinning(bus: emu.EmulatedDynamixelBus) -> None:
    """A silent ID: the SDK's packet timeout (~34 ms) passes as before, but asleep in select:
    the SDK's own PortHandler spends it polling the port (a core's worth of CPU)."""
    import dynamixel_sdk as dxl

    ph = dxl.PacketHandler(2.0)

    def timed_out_ping(port: object) -> tuple[float, float]:
        wall0, cpu0 = time.perf_counter(), time.thread_time()
        _model, result, _err = ph.ping(port, 9)
        assert result == dxl.COMM_RX_TIMEOUT
        return time.perf_counter() - wall0, time.thread_time() - cpu0

    waiting = g.WaitingPortHandler(bus.port)
    assert waiting.setBaudRate(57600)
    try:
        runs = [timed_out_ping(waiting) for _ in range(3)]
    finally:
        waiting.closePort()
    for wall, cpu in runs:
        assert 0.030 <= wall < 1.0  # the SDK's timeout, 2 x 16 ms + 2 ms + the bytes (loaded)
        assert cpu < 0.3 * wall, f"{cpu * 1e3:.1f} ms of CPU in a {wall * 1e3:.1f} ms timeout"
    spinning = dxl.PortHandler(bus.port)
    assert spinning.setBaudRate(57600)
    try:
        wall, cpu = timed_out_ping(spinning)
    finally:
        spinning.closePort()
    print(f"timed-out ping: waiting {runs[-1][1] * 1e3:.2f} ms CPU in {runs[-1][0] * 1e3:.1f} ms;"
          f" SDK's {cpu * 1e3:.2f} ms CPU in {wall * 1e3:.1f} ms")
    assert cpu > max(c for _w, c in runs)  # the reference spins: the comparison can fail


def test_a_reply_in_pieces_is_read_whole_and_a_short_one_ends_at_the_deadline() -> None:
    import threading

    from hil_sim.pty_port import close_fds, open_raw_pty

    master, slave, path = open_raw_pty()
    ph = g.WaitingPortHandler(path)
    try:
        assert ph.setBaudRate(57600)
        reply = bytes(range(1, 31))

        def write_in_pieces() -> None:
            os.write(master, reply[:7])
            time.sleep(0.01)
            os.write(master, reply[7:])

        ph.setPacketTimeoutMillis(2000.0)
        writer = threading.Thread(target=write_in_pieces)
        t0 = time.perf_counter()  # before the writer starts: its 10 ms gap lies inside
        writer.start()
        got = ph.readPort(len(reply))
        elapsed = time.perf_counter() - t0
        writer.join()
        assert got == reply
        assert 0.008 <= elapsed < 1.0  # woke for the second piece, not at the 2 s deadline
        os.write(master, reply[:5])  # a reply cut short
        ph.setPacketTimeoutMillis(40.0)
        t0 = time.perf_counter()
        got = ph.readPort(len(reply))
        elapsed = time.perf_counter() - t0
        assert got == reply[:5]
        assert 0.035 <= elapsed < 1.0  # what arrived, at the packet's deadline
        ph.packet_timeout = 0  # no deadline (the SDK's state after a timeout): at once
        t0 = time.perf_counter()
        assert ph.readPort(4) == b""
        assert time.perf_counter() - t0 < 0.5
    finally:
        ph.closePort()
        close_fds(master, slave)



def test_a_reply_of_the_wrong_length_is_never_taken_as_the_data(
        bus: emu.EmulatedDynamixelBus, driver: GripperDriver) -> None:
    """A late reply to an earlier request arriving in place of this one's (a valid status from
    the same ID, of another length) is a corrupt reply, retried: the SDK's readTxRx would slice
    it and return the wrong bytes as the value."""
    good = driver.read_state()
    bus.misplaced_replies(1)
    again = driver.read_state()  # the retry's reply is the right one
    assert driver.stats.corrupt_replies == 1 and driver.stats.retries == 1
    assert again.torque_enabled == good.torque_enabled
    bus.misplaced_replies(2)
    with pytest.raises(g.GripperCommError, match="corrupt replies"):
        driver.read_state()
