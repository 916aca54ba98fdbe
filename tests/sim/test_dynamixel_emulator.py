"""The emulated Dynamixel bus (sim/hil_sim/dynamixel/) driven by the official
``dynamixel_sdk`` over a pty: the SDK is the cross-check of the emulator's Protocol 2.0."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import dynamixel_sdk as dxl
import pytest
import serial
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil_sim import dynamixel as emu
from hil_sim.dynamixel import protocol as wire
from yor_host.hal import gripper as g

PH: Any = dxl.PacketHandler(2.0)
BUS_SERVOS = {1: "XM430-W350", 2: "XL430-W250", 3: "XL330-M288"}


@pytest.fixture
def bus() -> Iterator[emu.EmulatedDynamixelBus]:
    with emu.EmulatedDynamixelBus(BUS_SERVOS, boot_time_s=0.05) as b:
        yield b


# The SDK waits ~34 ms (+ the bytes' time) for a status packet: the emulator's thread, on a
# loaded 2-core machine beside the other test worker, was once not scheduled within that (CI,
# 2026-12-21: "There is no status packet!"). The test is about the protocol, not the timing:
# it gives the emulator this much more (still below test_absent_id_gets_no_reply's 0.2 s).
LOADED_MACHINE_MARGIN_MS = 100.0


class PatientPort(dxl.PortHandler):  # type: ignore[misc]
    def setPacketTimeout(self, packet_length: int) -> None:  # noqa: N802  (the SDK's name)
        super().setPacketTimeout(packet_length)
        self.packet_timeout += LOADED_MACHINE_MARGIN_MS


@pytest.fixture
def port(bus: emu.EmulatedDynamixelBus) -> Iterator[Any]:
    handler = PatientPort(bus.port)
    assert handler.setBaudRate(57600)
    yield handler
    handler.closePort()


def ok(result: int, error: int) -> None:
    assert result == dxl.COMM_SUCCESS, PH.getTxRxResult(result)
    assert error == 0, PH.getRxPacketError(error)


# -- ping, read, write ------------------------------------------------------------------------
def test_ping_returns_model_numbers(port: Any) -> None:
    for dxl_id, number in ((1, 1020), (2, 1060), (3, 1200)):
        model, result, error = PH.ping(port, dxl_id)
        ok(result, error)
        assert model == number
    fw, result, error = PH.read1ByteTxRx(port, 1, g.ADDR_FIRMWARE_VERSION)
    ok(result, error)
    assert fw == 48


def test_broadcast_ping_lists_every_servo(port: Any) -> None:
    found, result = PH.broadcastPing(port)
    assert result == dxl.COMM_SUCCESS
    assert found == {1: [1020, 48], 2: [1060, 48], 3: [1200, 48]}


def test_absent_id_gets_no_reply(port: Any) -> None:
    t0 = time.monotonic()
    _model, result, _error = PH.ping(port, 9)
    assert result == dxl.COMM_RX_TIMEOUT
    assert time.monotonic() - t0 < 0.2


def test_read_write_round_trips(port: Any) -> None:
    ok(*PH.write1ByteTxRx(port, 1, g.ADDR_OPERATING_MODE, g.MODE_CURRENT_BASED_POSITION))
    ok(*PH.write2ByteTxRx(port, 1, g.ADDR_CURRENT_LIMIT, 500))
    ok(*PH.write2ByteTxRx(port, 1, g.ADDR_GOAL_CURRENT, 300))
    ok(*PH.write4ByteTxRx(port, 1, g.ADDR_PROFILE_VELOCITY, 123))
    ok(*PH.write4ByteTxRx(port, 1, g.ADDR_PROFILE_ACCELERATION, 45))
    for addr, size, value in ((g.ADDR_OPERATING_MODE, 1, 5), (g.ADDR_CURRENT_LIMIT, 2, 500),
                              (g.ADDR_GOAL_CURRENT, 2, 300), (g.ADDR_PROFILE_VELOCITY, 4, 123),
                              (g.ADDR_PROFILE_ACCELERATION, 4, 45)):
        read = {1: PH.read1ByteTxRx, 2: PH.read2ByteTxRx, 4: PH.read4ByteTxRx}[size]
        got, result, error = read(port, 1, addr)
        ok(result, error)
        assert got == value, addr
    volts, result, error = PH.read2ByteTxRx(port, 1, g.ADDR_PRESENT_INPUT_VOLTAGE)
    ok(result, error)
    assert volts == 120
    temp, result, error = PH.read1ByteTxRx(port, 1, g.ADDR_PRESENT_TEMPERATURE)
    ok(result, error)
    assert temp == 30
    pos, result, error = PH.read4ByteTxRx(port, 1, g.ADDR_PRESENT_POSITION)
    ok(result, error)
    assert pos == 2048 + round(1.2 / g.RAD_PER_TICK)  # the jaw starts open at 1.2 rad
    # A negative goal (signed, current-based position mode is multi-turn) reads back as such.
    ok(*PH.write4ByteTxRx(port, 1, g.ADDR_GOAL_POSITION, (-5000) & 0xFFFFFFFF))
    raw, result, error = PH.read4ByteTxRx(port, 1, g.ADDR_GOAL_POSITION)
    ok(result, error)
    assert raw - (1 << 32) == -5000


def test_eeprom_write_with_torque_on_is_refused(port: Any) -> None:
    ok(*PH.write1ByteTxRx(port, 1, g.ADDR_TORQUE_ENABLE, 1))
    result, error = PH.write1ByteTxRx(port, 1, g.ADDR_OPERATING_MODE, 5)
    assert result == dxl.COMM_SUCCESS
    assert error == wire.ERR_ACCESS
    result, error = PH.write2ByteTxRx(port, 1, g.ADDR_CURRENT_LIMIT, 100)
    assert error == wire.ERR_ACCESS
    mode, result, error = PH.read1ByteTxRx(port, 1, g.ADDR_OPERATING_MODE)
    assert (mode, result, error) == (g.MODE_POSITION, dxl.COMM_SUCCESS, 0)
    ok(*PH.write1ByteTxRx(port, 1, g.ADDR_TORQUE_ENABLE, 0))
    ok(*PH.write1ByteTxRx(port, 1, g.ADDR_OPERATING_MODE, 5))


def test_range_limit_length_and_access_errors(port: Any) -> None:
    # XL430: no current sensing, no current-based position mode, no current items.
    assert PH.write1ByteTxRx(port, 2, g.ADDR_OPERATING_MODE, 5)[1] == wire.ERR_DATA_RANGE
    assert PH.write2ByteTxRx(port, 2, g.ADDR_CURRENT_LIMIT, 100)[1] == wire.ERR_ACCESS
    assert PH.write2ByteTxRx(port, 2, g.ADDR_GOAL_CURRENT, 100)[1] == wire.ERR_ACCESS
    # XM430: goal current above the current limit; read-only; partial item; beyond the table.
    ok(*PH.write2ByteTxRx(port, 1, g.ADDR_CURRENT_LIMIT, 400))
    assert PH.write2ByteTxRx(port, 1, g.ADDR_GOAL_CURRENT, 401)[1] == wire.ERR_DATA_LIMIT
    assert PH.write2ByteTxRx(port, 1, g.ADDR_CURRENT_LIMIT, 1194)[1] == wire.ERR_DATA_RANGE
    assert PH.write4ByteTxRx(port, 1, g.ADDR_PRESENT_POSITION, 0)[1] == wire.ERR_ACCESS
    assert PH.write1ByteTxRx(port, 1, g.ADDR_GOAL_POSITION, 0)[1] == wire.ERR_DATA_LENGTH
    assert PH.write1ByteTxRx(port, 1, 1, 0)[1] == wire.ERR_DATA_LENGTH  # inside model number
    assert PH.readTxRx(port, 1, 240, 20)[2] == wire.ERR_ACCESS  # Indirect Data 28 ends at 251
    # Position mode: a goal outside the position limits is a limit error.
    assert PH.write4ByteTxRx(port, 1, g.ADDR_GOAL_POSITION, 5000)[1] == wire.ERR_DATA_LIMIT
    # An instruction the emulator does not implement.
    assert PH.factoryReset(port, 1, 0xFF)[1] == wire.ERR_INSTRUCTION


def test_reg_write_waits_for_action(port: Any) -> None:
    ok(*PH.regWriteTxRx(port, 1, g.ADDR_PROFILE_VELOCITY, 4, [77, 0, 0, 0]))
    assert PH.read4ByteTxRx(port, 1, g.ADDR_PROFILE_VELOCITY)[0] == 0
    assert PH.read1ByteTxRx(port, 1, g.ADDR_REGISTERED_INSTRUCTION)[0] == 1
    assert PH.action(port, dxl.BROADCAST_ID) == dxl.COMM_SUCCESS
    time.sleep(0.01)
    assert PH.read4ByteTxRx(port, 1, g.ADDR_PROFILE_VELOCITY)[0] == 77
    assert PH.read1ByteTxRx(port, 1, g.ADDR_REGISTERED_INSTRUCTION)[0] == 0


def test_sync_write_then_sync_read(port: Any) -> None:
    writer = dxl.GroupSyncWrite(port, PH, g.ADDR_PROFILE_VELOCITY, 4)
    for dxl_id, value in ((1, 100), (2, 200), (3, 300)):
        assert writer.addParam(dxl_id, list(value.to_bytes(4, "little")))
    assert writer.txPacket() == dxl.COMM_SUCCESS
    reader = dxl.GroupSyncRead(port, PH, g.ADDR_PROFILE_VELOCITY, 24)  # 112..135
    for dxl_id in (1, 2, 3):
        assert reader.addParam(dxl_id)
    time.sleep(0.01)
    assert reader.txRxPacket() == dxl.COMM_SUCCESS
    for dxl_id, value in ((1, 100), (2, 200), (3, 300)):
        assert reader.isAvailable(dxl_id, g.ADDR_PROFILE_VELOCITY, 4)
        assert reader.getData(dxl_id, g.ADDR_PROFILE_VELOCITY, 4) == value
        assert reader.getData(dxl_id, g.ADDR_PRESENT_POSITION, 4) == 2048 + round(
            1.2 / g.RAD_PER_TICK)


def test_bulk_write_then_bulk_read(port: Any) -> None:
    writer = dxl.GroupBulkWrite(port, PH)
    assert writer.addParam(1, g.ADDR_LED, 1, [1])
    assert writer.addParam(3, g.ADDR_PROFILE_ACCELERATION, 4, [9, 0, 0, 0])
    assert writer.txPacket() == dxl.COMM_SUCCESS
    time.sleep(0.01)
    reader = dxl.GroupBulkRead(port, PH)
    assert reader.addParam(1, g.ADDR_LED, 1)
    assert reader.addParam(3, g.ADDR_PROFILE_ACCELERATION, 4)
    assert reader.txRxPacket() == dxl.COMM_SUCCESS
    assert reader.getData(1, g.ADDR_LED, 1) == 1
    assert reader.getData(3, g.ADDR_PROFILE_ACCELERATION, 4) == 9


def test_status_return_level_one_answers_only_reads(port: Any) -> None:
    ok(*PH.write1ByteTxRx(port, 1, g.ADDR_STATUS_RETURN_LEVEL, 1))
    assert PH.write1ByteTxRx(port, 1, g.ADDR_LED, 1)[0] == dxl.COMM_RX_TIMEOUT
    assert PH.read1ByteTxRx(port, 1, g.ADDR_LED) == (1, dxl.COMM_SUCCESS, 0)
    assert PH.ping(port, 1)[1] == dxl.COMM_SUCCESS


def test_reboot_is_silent_while_booting_and_resets_ram(bus: emu.EmulatedDynamixelBus,
                                                       port: Any) -> None:
    ok(*PH.write1ByteTxRx(port, 1, g.ADDR_OPERATING_MODE, 5))
    ok(*PH.write1ByteTxRx(port, 1, g.ADDR_TORQUE_ENABLE, 1))
    bus.inject_hardware_error(1, g.HW_OVERLOAD)
    _v, result, error = PH.read1ByteTxRx(port, 1, g.ADDR_HARDWARE_ERROR)
    assert result == dxl.COMM_SUCCESS and error == wire.ERR_ALERT  # alert bit, no error number
    assert PH.reboot(port, 1) == (dxl.COMM_SUCCESS, wire.ERR_ALERT)
    assert PH.ping(port, 1)[1] == dxl.COMM_RX_TIMEOUT  # still booting
    time.sleep(0.08)
    assert PH.read1ByteTxRx(port, 1, g.ADDR_HARDWARE_ERROR) == (0, dxl.COMM_SUCCESS, 0)
    assert PH.read1ByteTxRx(port, 1, g.ADDR_TORQUE_ENABLE)[0] == 0
    assert PH.read1ByteTxRx(port, 1, g.ADDR_OPERATING_MODE)[0] == 5  # EEPROM survives


# -- the wire format against the SDK ----------------------------------------------------------
class CapturePort:
    """Just enough of a PortHandler for the SDK's packet code: records writes, plays reads."""

    def __init__(self, rx: bytes = b"") -> None:
        self.is_using = False
        self.written: list[bytes] = []
        self.rx = bytearray(rx)
        self.baudrate = 1_000_000

    def clearPort(self) -> None:  # noqa: N802  (the SDK's names)
        pass

    def writePort(self, packet: list[int]) -> int:  # noqa: N802
        self.written.append(bytes(packet))
        return len(packet)

    def readPort(self, length: int) -> bytes:  # noqa: N802
        out = bytes(self.rx[:length])
        del self.rx[:length]
        return out

    def setPacketTimeout(self, _length: int) -> None:  # noqa: N802
        pass

    def isPacketTimeout(self) -> bool:  # noqa: N802
        return True

    def getBaudRate(self) -> int:  # noqa: N802
        return self.baudrate


def _with_ffffd(data: list[int], at: int) -> list[int]:
    """Plant an FF FF FD sequence into ``data`` at ``at`` (the bytes stuffing is about)."""
    out = list(data)
    at = min(at, max(0, len(out) - 3))
    out[at: at + 3] = [0xFF, 0xFF, 0xFD]
    return out


payloads = st.builds(_with_ffffd, st.lists(st.integers(0, 255), min_size=3, max_size=40),
                     st.integers(0, 40))


@given(st.binary(max_size=300))
def test_crc_matches_the_sdk(data: bytes) -> None:
    assert wire.crc16(data) == PH.updateCRC(0, list(data), len(data))


def _sdk_stuff(dxl_id: int, instruction: int, params: bytes) -> bytes:
    """What the SDK's own stuffer (``addStuffing``) makes of a packet, CRC left out."""
    length = len(params) + 3
    pkt = [0xFF, 0xFF, 0xFD, 0x00, dxl_id, length & 0xFF, length >> 8, instruction, *params, 0, 0]
    return bytes(PH.addStuffing(pkt)[:-2])


def _unstuffed_packet(dxl_id: int, instruction: int, params: bytes) -> bytes:
    length = len(params) + 3
    head = wire.HEADER + bytes([dxl_id, length & 0xFF, length >> 8, instruction]) + params
    crc = wire.crc16(head)
    return head + bytes([crc & 0xFF, crc >> 8])


def _sdk_round_trip_loses(data: bytes) -> bool:
    """The SDK's removeStuffing(addStuffing(x)) != x (its unstuffer works in place and, after
    dropping one FD, can match a second FF FF FD FD made of already-shifted bytes)."""
    pkt = [*wire.HEADER, 1, (len(data) + 4) & 0xFF, 0, wire.INST_STATUS, 0, *data, 0, 0]
    stuffed = PH.addStuffing(pkt)
    length = stuffed[5] | (stuffed[6] << 8)
    back = PH.removeStuffing(list(stuffed))
    out_len = back[5] | (back[6] << 8)
    return bytes(back[9: 9 + out_len - 4]) != data or length - 4 < len(data)


@given(payloads, st.integers(0, 252), st.integers(0, 0xFFFF))
def test_instruction_packets_against_the_sdk(data: list[int], dxl_id: int,
                                             address: int) -> None:
    params = bytes([address & 0xFF, address >> 8, *data])
    ours = wire.encode_packet(dxl_id, wire.INST_WRITE, params)
    # Our stuffing and CRC are the SDK's stuffer's, byte for byte.
    assert ours[:-2] == _sdk_stuff(dxl_id, wire.INST_WRITE, params)
    assert wire.crc16(ours[:-2]) == PH.updateCRC(0, list(ours[:-2]), len(ours) - 2)
    assert b"\xff\xff\xfd\xfd" in ours[7:]
    assert wire.PacketParser().feed(ours) == [wire.Packet(dxl_id, wire.INST_WRITE, params)]
    # Found here: the SDK's txPacket ignores addStuffing's result when it grows the packet,
    # so what it puts on the wire is unstuffed (dynamixel-sdk 4.1.0). If this assertion
    # starts failing, the SDK was fixed: the packet must then equal ``ours``.
    cap = CapturePort()
    assert PH.writeTxOnly(cap, dxl_id, address, len(data), data) == dxl.COMM_SUCCESS
    assert cap.written[0] == _unstuffed_packet(dxl_id, wire.INST_WRITE, params)
    # The emulator still takes such a packet (length and CRC agree; an FF FF FD not followed
    # by FD is kept) unless the data itself holds FF FF FD FD, which any receiver unstuffs.
    if b"\xff\xff\xfd\xfd" not in params:
        assert wire.PacketParser().feed(cap.written[0]) == [
            wire.Packet(dxl_id, wire.INST_WRITE, params)]


@given(payloads, st.integers(0, 252), st.integers(0, 0x7F))
def test_status_packets_parse_in_the_sdk(data: list[int], dxl_id: int, error: int) -> None:
    raw = wire.encode_status(dxl_id, error, bytes(data))
    assert raw[:-2] == _sdk_stuff(dxl_id, wire.INST_STATUS, bytes([error, *data]))
    assert wire.unstuff(wire.stuff(bytes(data))) == bytes(data)
    rx, result = PH.rxPacket(CapturePort(raw), False)
    assert result == dxl.COMM_SUCCESS
    length = rx[5] | (rx[6] << 8)
    assert rx[4] == dxl_id and rx[7] == wire.INST_STATUS and rx[8] == error
    got = bytes(rx[9: 9 + length - 4])
    assert got == bytes(data) or _sdk_round_trip_loses(bytes(data))


def test_stuffing_exhaustively_on_the_reserved_alphabet() -> None:
    """Every payload of 3..6 bytes over {FF, FD, 00, 01}: our stuffer is the SDK's, ours round
    trips, and the SDK parses our status packets except where its own round trip loses a byte."""
    import itertools

    sdk_lossy = 0
    for n in range(3, 7):
        for combo in itertools.product((0xFF, 0xFD, 0x00, 0x01), repeat=n):
            data = bytes(combo)
            assert wire.unstuff(wire.stuff(data)) == data
            raw = wire.encode_status(7, 0, data)
            assert raw[:-2] == _sdk_stuff(7, wire.INST_STATUS, b"\x00" + data)
            rx, result = PH.rxPacket(CapturePort(raw), False)
            assert result == dxl.COMM_SUCCESS
            got = bytes(rx[9: 9 + (rx[5] | (rx[6] << 8)) - 4])
            if got != data:
                assert _sdk_round_trip_loses(data)
                sdk_lossy += 1
    assert sdk_lossy == 1  # FF FF FD FF FD FD (at 7 bytes there are 11 more)


@settings(max_examples=25, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.integers(0, 255), st.integers(0, 3), st.sampled_from([-131073, -65537, -3, 1048575]))
def test_stuffed_values_round_trip_over_the_pty(port: Any, low: int, k: int, goal: int) -> None:
    """Values whose bytes hold FF FF FD, in both the instruction and the status packets."""
    homing = -256 + low  # bytes: low FF FF FF
    threshold = 0xFD + 256 * k  # bytes: FD k 00 00 -> ... FF FF FF FD ...
    block = list(homing.to_bytes(4, "little", signed=True)) + list(threshold.to_bytes(4, "little"))
    ok(*PH.writeTxRx(port, 1, g.ADDR_HOMING_OFFSET, 8, block))
    data, result, error = PH.readTxRx(port, 1, g.ADDR_HOMING_OFFSET, 8)
    ok(result, error)
    assert list(data) == block
    ok(*PH.write1ByteTxRx(port, 1, g.ADDR_OPERATING_MODE, g.MODE_EXTENDED_POSITION))
    ok(*PH.write4ByteTxRx(port, 1, g.ADDR_GOAL_POSITION, goal & 0xFFFFFFFF))
    raw, result, error = PH.read4ByteTxRx(port, 1, g.ADDR_GOAL_POSITION)
    ok(result, error)
    assert int.from_bytes(raw.to_bytes(4, "little"), "little", signed=True) == goal


# -- broken packets ---------------------------------------------------------------------------
@pytest.fixture
def raw(bus: emu.EmulatedDynamixelBus) -> Iterator[serial.Serial]:
    s = serial.Serial(bus.port, 57600, timeout=0.05)
    yield s
    s.close()


PING_1 = wire.encode_packet(1, wire.INST_PING)


def test_bad_crc_gets_no_reply(bus: emu.EmulatedDynamixelBus, raw: serial.Serial) -> None:
    bad = PING_1[:-1] + bytes([PING_1[-1] ^ 0x01])
    raw.write(bad)
    assert raw.read(64) == b""
    assert bus.parser.stats.bad_crc == 1
    raw.write(PING_1)
    reply = raw.read(14)
    assert reply == wire.encode_status(1, 0, bytes([0xFC, 0x03, 48]))  # 1020 = 0x03FC


def test_truncated_packet_gets_no_reply_and_the_next_is_served(
        bus: emu.EmulatedDynamixelBus, raw: serial.Serial) -> None:
    read = wire.encode_packet(1, wire.INST_READ, bytes([132, 0, 4, 0]))
    raw.write(read[:9] + b"\x13\x37" + PING_1)  # cut short, junk, then a whole ping
    assert raw.read(14) == wire.encode_status(1, 0, bytes([0xFC, 0x03, 48]))
    assert raw.read(64) == b""
    assert bus.parser.stats.truncated == 1
    raw.write(read[:10])  # cut short with nothing after it: dropped after the timeout
    assert raw.read(64) == b""
    time.sleep(wire.INTER_BYTE_TIMEOUT_S * 2)
    raw.write(PING_1)
    assert len(raw.read(14)) == 14
    assert bus.parser.stats.truncated == 2


def test_corrupt_replies_are_seen_by_the_sdk(bus: emu.EmulatedDynamixelBus, port: Any) -> None:
    bus.corrupt_replies(1)
    assert PH.ping(port, 1)[1] == dxl.COMM_RX_CORRUPT
    assert PH.ping(port, 1)[1] == dxl.COMM_SUCCESS


# -- the jaw ----------------------------------------------------------------------------------
def _servo(model: str = "XM430-W350", **jaw: Any) -> emu.EmulatedServo:
    servo = emu.EmulatedServo(1, g.MODEL_BY_NAME[model], emu.JawModel(**jaw))
    assert servo.write(g.ADDR_OPERATING_MODE, bytes([5]), 0.0) == 0
    return servo


def _run(servo: emu.EmulatedServo, seconds: float, dt: float = 0.001) -> None:
    for _ in range(round(seconds / dt)):
        servo.step(dt)


def _goal(servo: emu.EmulatedServo, rad: float, current_units: int) -> None:
    ticks = 2048 + round(rad / g.RAD_PER_TICK)
    assert servo.write(g.ADDR_GOAL_CURRENT, current_units.to_bytes(2, "little"), 0.0) == 0
    assert servo.write(g.ADDR_GOAL_POSITION, ticks.to_bytes(4, "little", signed=True), 0.0) == 0
    assert servo.write(g.ADDR_TORQUE_ENABLE, b"\x01", 0.0) == 0


def test_jaw_closes_on_an_object_and_the_current_rises_to_the_goal_current() -> None:
    servo = _servo()
    servo.place_object(0.5)
    _goal(servo, -0.1, 223)  # 223 x 2.69 mA = 600 mA
    currents = []
    for _ in range(40):
        _run(servo, 0.01)
        currents.append(abs(servo.current_ma))
    assert 0.5 - 0.03 < servo.theta_rad <= 0.5
    assert currents[-1] == pytest.approx(600, rel=0.02)
    assert currents.index(max(currents)) > 20  # it rose while squeezing, then held
    present = servo.register(g.ADDR_PRESENT_CURRENT) * 2.69
    assert abs(present) == pytest.approx(600, rel=0.02)
    # Opening releases: the jaw leaves the object and the current falls.
    _goal(servo, 1.2, 223)
    _run(servo, 0.5)
    assert servo.theta_rad == pytest.approx(1.2, abs=0.01)
    assert abs(servo.current_ma) < 100


def test_no_object_stops_where_the_fingers_meet() -> None:
    servo = _servo()
    _goal(servo, -0.1, 223)
    _run(servo, 0.6)
    assert -0.03 < servo.theta_rad <= 0.0


def test_sustained_maximum_current_latches_overload() -> None:
    servo = _servo(overload_time_s=0.3)
    servo.place_object(0.5)
    _goal(servo, -0.5, 1193)  # the model's maximum, 3.2 A
    _run(servo, 0.25)
    assert servo.hardware_error == 0
    _run(servo, 0.4)
    assert servo.hardware_error == g.HW_OVERLOAD
    assert not servo.torque_enabled
    assert servo.status_error() == wire.ERR_ALERT
    # Torque cannot come back before a reboot.
    assert servo.write(g.ADDR_TORQUE_ENABLE, b"\x01", 0.0) == 0
    assert not servo.torque_enabled
    _run(servo, 0.2)
    assert abs(servo.current_ma) < 10  # torque off: the grip is gone


def test_hardware_errors_only_latch_when_enabled_in_shutdown() -> None:
    servo = _servo()
    servo.input_voltage_v = 20.0  # above the 16.0 V limit, but Shutdown (52) leaves bit 0 out
    _run(servo, 0.01)
    assert servo.hardware_error == 0
    assert servo.write(g.ADDR_SHUTDOWN, bytes([52 | g.HW_INPUT_VOLTAGE]), 0.0) == 0
    _run(servo, 0.01)
    assert servo.hardware_error == g.HW_INPUT_VOLTAGE


def test_xl330_current_unit_is_one_milliamp() -> None:
    servo = _servo("XL330-M288")
    servo.place_object(0.4)
    _goal(servo, -0.1, 500)
    _run(servo, 0.6)
    assert servo.register(g.ADDR_PRESENT_CURRENT) == pytest.approx(-500, abs=10)


# -- the Bus Watchdog (address 98) -----------------------------------------------------------------
def _write1(port: Any, dxl_id: int, address: int, value: int) -> int:
    result, error = PH.write1ByteTxRx(port, dxl_id, address, value)
    assert result == dxl.COMM_SUCCESS, PH.getTxRxResult(result)
    return int(error) & 0x7F


def test_bus_watchdog_fires_on_silence_stops_in_place_and_locks_the_goals(
        bus: emu.EmulatedDynamixelBus, port: Any) -> None:
    """e-Manual, Bus Watchdog(98): silence longer than the setting with torque on -> the servo
    stops where it is, torque stays on, 98 reads -1, goal writes get a data range error; writing 0
    clears it (a non-zero value is refused until then)."""
    ok(*PH.write1ByteTxRx(port, 1, g.ADDR_OPERATING_MODE, g.MODE_CURRENT_BASED_POSITION))
    ok(*PH.write4ByteTxRx(port, 1, g.ADDR_PROFILE_VELOCITY, 20))  # 0.48 rad/s: still moving
    ok(*PH.write1ByteTxRx(port, 1, g.ADDR_TORQUE_ENABLE, 1))
    ok(*PH.write1ByteTxRx(port, 1, g.ADDR_BUS_WATCHDOG, 5))  # 100 ms
    ok(*PH.write4ByteTxRx(port, 1, g.ADDR_GOAL_POSITION, 2048))  # close from 1.2 rad
    servo = bus.servo(1)
    last = servo.last_instruction_s
    deadline = time.monotonic() + 1.0
    while servo.watchdog_fired_s is None and time.monotonic() < deadline:
        time.sleep(0.001)
    assert servo.watchdog_fired_s is not None, "the watchdog never fired"
    fired_after_s = servo.watchdog_fired_s - last
    assert 0.100 <= fired_after_s <= 0.150, fired_after_s  # 1 ms tick; slack for a loaded CI
    with bus.lock:
        theta = servo.theta_rad
        goal = servo.register(g.ADDR_GOAL_POSITION)
        present = servo.register(g.ADDR_PRESENT_POSITION)
    assert abs(goal - present) <= 1  # the goal is where it stopped
    assert 0.3 < theta < 1.2  # stopped part-way, not at the goal
    time.sleep(0.1)
    assert abs(servo.theta_rad - theta) < 0.01  # and stays there
    assert servo.torque_enabled  # torque stays on
    value, result, error = PH.read1ByteTxRx(port, 1, g.ADDR_BUS_WATCHDOG)
    assert result == dxl.COMM_SUCCESS and value == g.BUS_WATCHDOG_ERROR  # -1
    result, error = PH.write4ByteTxRx(port, 1, g.ADDR_GOAL_POSITION, 2100)
    assert error & 0x7F == wire.ERR_DATA_RANGE
    assert _write1(port, 1, g.ADDR_BUS_WATCHDOG, 5) == wire.ERR_DATA_RANGE
    assert _write1(port, 1, g.ADDR_BUS_WATCHDOG, 0) == 0  # cleared
    ok(*PH.write4ByteTxRx(port, 1, g.ADDR_GOAL_POSITION, 2100))  # goals writable again


def test_bus_watchdog_is_fed_by_traffic_and_only_counts_with_torque_on(
        bus: emu.EmulatedDynamixelBus, port: Any) -> None:
    ok(*PH.write1ByteTxRx(port, 1, g.ADDR_BUS_WATCHDOG, 2))  # 40 ms, torque off
    time.sleep(0.1)
    assert bus.servo(1).watchdog_fired_s is None  # torque off: not counting
    ok(*PH.write1ByteTxRx(port, 1, g.ADDR_TORQUE_ENABLE, 1))
    end = time.monotonic() + 0.2
    while time.monotonic() < end:  # a read every 10 ms feeds it
        PH.read1ByteTxRx(port, 1, g.ADDR_BUS_WATCHDOG)
        time.sleep(0.01)
    assert bus.servo(1).watchdog_fired_s is None
    time.sleep(0.08)
    assert bus.servo(1).watchdog_fired_s is not None


def test_bus_watchdog_range_and_broadcast_feeding(bus: emu.EmulatedDynamixelBus,
                                                  port: Any) -> None:
    assert _write1(port, 1, g.ADDR_BUS_WATCHDOG, 128) == wire.ERR_DATA_RANGE  # 1..127 x 20 ms
    ok(*PH.write1ByteTxRx(port, 1, g.ADDR_TORQUE_ENABLE, 1))
    ok(*PH.write1ByteTxRx(port, 1, g.ADDR_BUS_WATCHDOG, 3))  # 60 ms
    ok(*PH.write1ByteTxRx(port, 3, g.ADDR_TORQUE_ENABLE, 1))
    ok(*PH.write1ByteTxRx(port, 3, g.ADDR_BUS_WATCHDOG, 3))
    sync = dxl.GroupSyncRead(port, PH, g.ADDR_PRESENT_POSITION, 4)
    assert sync.addParam(1)
    end = time.monotonic() + 0.2
    while time.monotonic() < end:  # sync reads (broadcast ID) naming servo 1 only
        assert sync.txRxPacket() == dxl.COMM_SUCCESS
        time.sleep(0.01)
    assert bus.servo(1).watchdog_fired_s is None
    assert bus.servo(3).watchdog_fired_s is not None  # named by none of them


def test_a_long_poll_still_answers_at_once_and_steps_the_physics_every_tick() -> None:
    """``poll_s`` only bounds the thread's wait on a quiet bus: a packet wakes it at once (a
    ping answered well within one poll), and the servos' physics still runs in ``tick_s``
    steps over the time that passed; a poll longer than one wake may step is refused."""
    with pytest.raises(ValueError, match="poll_s"):
        emu.EmulatedDynamixelBus({1: "XM430-W350"}, poll_s=1.0)
    with emu.EmulatedDynamixelBus({1: "XM430-W350"}, poll_s=0.2) as b:
        handler = dxl.PortHandler(b.port)
        assert handler.setBaudRate(57600)
        try:
            time.sleep(0.3)
            steps = []
            servo = b.servos[1]
            inner = servo.step

            def counted(dt: float) -> None:
                steps.append(dt)
                inner(dt)
            servo.step = counted  # type: ignore[method-assign]
            t0 = time.monotonic()
            _model, result, error = PH.ping(handler, 1)
            took = time.monotonic() - t0
            ok(result, error)
            assert took < 0.1, took  # not a 0.2 s poll
            time.sleep(0.5)  # quiet: the wakes are the poll's
            PH.ping(handler, 1)
            assert steps and max(steps) <= b.tick_s + 1e-9  # 1 ms steps, however long the wait
            assert sum(steps) > 0.45  # the time that passed, stepped
        finally:
            handler.closePort()
