"""The gripper driver's own Protocol 2.0 framing (host/yor_host/hal/gripper_packets.py) and its
state decode (host/yor_host/hal/gripper_state.py), cross-checked against the official
``dynamixel_sdk`` (the reference): its CRC, its stuffing, the bytes its ``readTx`` puts on a pty,
how its ``rxPacket`` reads a status from a pty, its packet timeout. The transaction runs over a
real pty against a scripted servo (this test's thread on the master end) and against the emulated
bus (hil_sim.dynamixel)."""

from __future__ import annotations

import os
import select
import threading
from collections.abc import Iterator
from typing import Any

import dynamixel_sdk as dxl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil_sim import dynamixel as emu
from hil_sim.dynamixel import protocol as wire
from hil_sim.pty_port import close_fds, open_raw_pty
from yor_host.hal import gripper as g
from yor_host.hal import gripper_packets as gp
from yor_host.hal import gripper_state as gs

PH: Any = dxl.PacketHandler(2.0)
FAST = settings(max_examples=60, deadline=None)


@pytest.fixture
def pty() -> Iterator[tuple[int, int, str]]:
    master, slave, path = open_raw_pty()
    try:
        yield master, slave, path
    finally:
        close_fds(master, slave)


@pytest.fixture
def sdk_port(pty: tuple[int, int, str]) -> Iterator[Any]:
    """The SDK's own port handler on the pty's slave (the host's end)."""
    port = dxl.PortHandler(pty[2])
    assert port.setBaudRate(57600)
    yield port
    port.closePort()


def drain(fd: int, timeout_s: float = 1.0) -> bytes:
    out = b""
    while select.select([fd], [], [], timeout_s if not out else 0.05)[0]:
        out += os.read(fd, 4096)
    return out


# -- CRC, stuffing, the instruction packets: the SDK's --------------------------------------------
@FAST
@given(st.binary(max_size=300))
def test_the_crc_is_the_sdks(data: bytes) -> None:
    assert gp.crc16(data) == PH.updateCRC(0, list(data), len(data)) == wire.crc16(data)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 252), st.integers(0, 0x3FF), st.integers(1, 400))
def test_a_read_is_the_bytes_the_sdks_readtx_puts_on_the_wire(
        dxl_id: int, address: int, length: int) -> None:
    master, slave, path = open_raw_pty()
    port = dxl.PortHandler(path)
    try:
        assert port.setBaudRate(57600)
        assert PH.readTx(port, dxl_id, address, length) == dxl.COMM_SUCCESS
        assert drain(master) == gp.read_packet(dxl_id, address, length)
    finally:
        port.closePort()
        close_fds(master, slave)


@FAST
@given(st.integers(0, 252), st.sampled_from([dxl.INST_WRITE, dxl.INST_READ, 0x55]),
       st.lists(st.sampled_from([0x00, 0x01, 0xFD, 0xFF]), max_size=40))
def test_stuffing_is_the_sdks(dxl_id: int, instruction: int, params: list[int]) -> None:
    """Byte for byte against the packet the SDK's addStuffing returns (its txPacket then drops
    it, which is why the driver refuses to write such values through the SDK) and its CRC; a
    status of that body unstuffs as the SDK's removeStuffing does."""
    body = [instruction, *params]
    tx = [0xFF, 0xFF, 0xFD, 0x00, dxl_id, (len(body) + 2) & 0xFF, (len(body) + 2) >> 8,
          *body, 0, 0]
    stuffed = PH.addStuffing(tx)
    total = (stuffed[5] | stuffed[6] << 8) + 7
    crc = PH.updateCRC(0, stuffed, total - 2)
    stuffed[total - 2:total] = [crc & 0xFF, crc >> 8]
    assert gp.instruction_packet(dxl_id, instruction, bytes(params)) == bytes(stuffed[:total])
    assert gp.unstuff(gp.stuff(bytes(body))) == bytes(body)
    status = wire.encode_status(dxl_id, 0, bytes(params))  # the emulator's own stuffing
    buf = bytearray(status)
    result, got, total = gp.parse_status(buf, dxl_id)
    assert result == dxl.COMM_SUCCESS and total == len(status) and not buf
    assert got == bytes([0, *params])
    sdk = sdk_unstuffed(status)
    if sdk == bytes([0, *params]):  # not the SDK's unstuffing defect (the test below)
        assert got == sdk


def sdk_unstuffed(status: bytes) -> bytes:
    """The status body (error, data) as the SDK's removeStuffing leaves it."""
    sdk = PH.removeStuffing(list(status))
    n = (sdk[5] | sdk[6] << 8) - 3  # instruction, CRC
    return bytes(sdk[8:8 + n])


def test_the_sdks_unstuffing_defect_is_not_copied() -> None:
    """The SDK's removeStuffing compacts the packet in place while looking back at bytes it has
    already overwritten: data ``FF FF FD FF FD FD`` (on the wire ``FF FF FD FD FF FD FD``) comes
    back one ``FD`` short (the SDK's rxPacket then hands the driver a status of the wrong
    length: a corrupt reply). The driver's framing unstuffs it as the e-Manual (and the
    emulator) define; this notices the day the SDK is fixed."""
    data = bytes([0xFF, 0xFF, 0xFD, 0xFF, 0xFD, 0xFD])
    status = wire.encode_status(1, 0, data)
    assert status[9:16] == bytes([0xFF, 0xFF, 0xFD, 0xFD, 0xFF, 0xFD, 0xFD])
    assert sdk_unstuffed(status) == b"\x00" + data[:-1]  # the SDK's defect
    assert gp.parse_status(bytearray(status), 1)[1] == b"\x00" + data


@pytest.mark.parametrize("baudrate", [57600, 115200, 1000000, 4000000])
def test_the_packet_timeout_is_the_sdks(pty: tuple[int, int, str], baudrate: int) -> None:
    port = dxl.PortHandler(pty[2])
    try:
        assert port.setBaudRate(baudrate)
        port.setPacketTimeout(11 + 25)  # what the SDK's readTxRx of 25 bytes sets
        assert gp.packet_timeout_s(baudrate, 36) == pytest.approx(port.packet_timeout / 1000.0)
    finally:
        port.closePort()


# -- reading a status: as the SDK's rxPacket ------------------------------------------------------
@FAST
@given(st.binary(max_size=12).filter(lambda junk: b"\xff" not in junk),
       st.integers(0, 252), st.binary(max_size=40), st.integers(0, 0xFF))
def test_a_status_after_junk_is_found_as_the_sdk_finds_it(
        junk: bytes, dxl_id: int, data: bytes, error: int) -> None:
    status = wire.encode_status(dxl_id, error, data)
    master, slave, path = open_raw_pty()
    port = dxl.PortHandler(path)
    try:
        assert port.setBaudRate(57600)
        os.write(master, junk + status)
        port.setPacketTimeout(len(junk + status))
        rx, result = PH.rxPacket(port, False)
    finally:
        port.closePort()
        close_fds(master, slave)
    assert result == dxl.COMM_SUCCESS
    buf = bytearray(junk + status)
    mine, body, _total = gp.parse_status(buf, dxl_id)
    assert mine == dxl.COMM_SUCCESS
    assert body == bytes(rx[8:8 + len(data) + 1]) == bytes([error]) + data


def test_what_is_not_a_status_of_this_id_is_skipped_or_corrupt() -> None:
    mine = wire.encode_status(1, 0, b"\x05\x06")
    other = wire.encode_status(2, 0, b"\x07\x08")  # another servo's late reply: skipped
    echo = wire.encode_packet(1, dxl.INST_READ, b"\x00\x00\x02\x00")  # not a status: skipped
    result, body, _n = gp.parse_status(bytearray(echo + other + mine), 1)
    assert result == dxl.COMM_SUCCESS and body == b"\x00\x05\x06"
    bad = bytearray(mine)
    bad[-1] ^= 0xFF
    assert gp.parse_status(bad, 1)[0] == dxl.COMM_RX_CORRUPT
    result, _body, need = gp.parse_status(bytearray(mine[:9]), 1)  # cut short: more needed
    assert result == dxl.COMM_RX_TIMEOUT and need == 2
    result, _body, need = gp.parse_status(bytearray(mine[:-1]), 1)
    assert result == dxl.COMM_RX_TIMEOUT and need == 1


# -- the transaction over a pty -------------------------------------------------------------------
class ScriptedServo:
    """The pty's master end: reads one request, checks it, answers ``reply`` (bytes, in pieces
    when a list); ``stale``: written before the request (a late reply left on the port)."""

    def __init__(self, master: int, request: bytes, reply: bytes | list[bytes]) -> None:
        self.master, self.request, self.reply = master, request, reply
        self.got = b""
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while len(self.got) < len(self.request):
            if not select.select([self.master], [], [], 5.0)[0]:
                return
            self.got += os.read(self.master, 4096)
        for piece in self.reply if isinstance(self.reply, list) else [self.reply]:
            os.write(self.master, piece)

    def join(self) -> None:
        self.thread.join(5.0)


def transact(pty: tuple[int, int, str], reply: bytes | list[bytes], *, stale: bytes = b"",
             length: int = 2, timeout_s: float = 2.0) -> tuple[bytes, int, int]:
    master, slave, _path = pty
    request = gp.read_packet(1, 132, length)
    if stale:
        os.write(master, stale)
    servo = ScriptedServo(master, request, reply)
    os.set_blocking(slave, False)  # as pyserial opens it
    out = gp.read_transaction(slave, 1, 132, length, timeout_s)
    servo.join()
    assert servo.got == request
    return out


def test_a_read_gets_its_status_in_pieces_after_another_servos(
        pty: tuple[int, int, str]) -> None:
    status = wire.encode_status(1, 0x80, b"\x34\x12")
    other = wire.encode_status(2, 0, b"\x00\x00")
    assert transact(pty, [other + status[:5], status[5:]]) == (b"\x34\x12", 0, 0x80)


def test_input_left_on_the_port_is_dropped_before_the_request(
        pty: tuple[int, int, str]) -> None:
    """A late reply of the same ID and length (to a request that timed out) already on the
    port is never taken for this one's (the SDK's clearPort before each packet)."""
    late = wire.encode_status(1, 0, b"\x99\x99")
    assert transact(pty, wire.encode_status(1, 0, b"\x01\x02"), stale=late) == (
        b"\x01\x02", 0, 0)


def test_the_wrong_length_a_bad_crc_part_or_nothing_is_not_data(
        pty: tuple[int, int, str]) -> None:
    assert transact(pty, wire.encode_status(1, 0, b"\x01\x02\x03"))[1] == dxl.COMM_RX_CORRUPT
    bad = bytearray(wire.encode_status(1, 0, b"\x01\x02"))
    bad[9] ^= 0x01
    assert transact(pty, bytes(bad))[1] == dxl.COMM_RX_CORRUPT
    part = wire.encode_status(1, 0, b"\x01\x02")[:8]
    assert transact(pty, part, timeout_s=0.3)[1] == dxl.COMM_RX_CORRUPT  # (a loaded machine)
    assert transact(pty, b"", timeout_s=0.05) == (b"", dxl.COMM_RX_TIMEOUT, 0)
    # An error alone (no data) is the servo refusing the read, as the SDK's readTxRx says.
    assert transact(pty, wire.encode_status(1, wire.ERR_ACCESS)) == (b"", 0, wire.ERR_ACCESS)


def test_a_port_that_fails_raises_an_oserror() -> None:
    """What the driver turns into GripperPortError (an unplugged U2D2): termios' own error
    (not an OSError) included."""
    master, slave, _path = open_raw_pty()
    close_fds(master, slave)
    with pytest.raises(OSError):
        gp.read_transaction(slave, 1, 132, 4, 0.05)


def test_reads_over_the_emulated_bus_are_the_sdks() -> None:
    """The same reads (the state block whole, the model number, a refused address) through
    the SDK's readTxRx and through the driver's framing: the same data and errors (the servo on
    a frozen clock: its Realtime Tick does not move between the two)."""
    with emu.EmulatedDynamixelBus({1: "XM430-W350"}, clock=lambda: 500.0) as bus:  # frozen
        port = dxl.PortHandler(bus.port)
        assert port.setBaudRate(57600)
        try:
            fd = port.ser.fileno()
            for address, length in ((64, 83), (0, 2), (g.ADDR_TORQUE_ENABLE, 1), (1000, 4)):
                want = PH.readTxRx(port, 1, address, length)
                got = gp.read_transaction(fd, 1, address, length, 1.0)
                assert got[1] == want[1] == dxl.COMM_SUCCESS
                assert got[2] == want[2]
                if not want[2]:
                    assert list(got[0]) == want[0]
            assert gp.read_transaction(fd, 7, 0, 2, 0.05)[1] == dxl.COMM_RX_TIMEOUT  # no ID 7
        finally:
            port.closePort()


# -- the state decode -----------------------------------------------------------------------------
_SIGNED = {g.ADDR_GOAL_POSITION, g.ADDR_PRESENT_CURRENT, g.ADDR_PRESENT_VELOCITY,
           g.ADDR_PRESENT_POSITION}


@FAST
@given(st.binary(min_size=83, max_size=83))
def test_the_layouts_decode_each_item_as_the_control_table_defines_it(raw: bytes) -> None:
    """Every item at its offset, little-endian, signed where the control table's is (goal and
    present position, present current and velocity): the whole read and the indirect block."""
    block = bytes(b for addr, size in g.STATE_ITEMS
                  for b in raw[addr - 64:addr - 64 + size])
    for layout, data in ((gs.FULL_LAYOUT, raw), (gs.block_layout(224), block)):
        values = layout.values(data)
        for addr, size in g.STATE_ITEMS:
            at = layout.offsets[addr]
            want = int.from_bytes(data[at:at + size], "little", signed=addr in _SIGNED)
            assert values[addr] == want, (addr, layout.block)
    assert gs.FULL_LAYOUT.block == (64, 83) and gs.block_layout(224).block == (224, 25)
    assert gs.FULL_LAYOUT.voltage_at == 80 and gs.block_layout(224).voltage_at == 22
