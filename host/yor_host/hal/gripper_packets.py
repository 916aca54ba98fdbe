"""Dynamixel Protocol 2.0 framing for the gripper driver's reads: one instruction packet out, one
status packet in, in a few system calls.

``dynamixel_sdk``'s ``rxPacket`` builds the status packet in Python lists (the CRC a byte at a
time from a 256-entry table it rebuilds on every call, the byte stuffing undone byte by byte)
and reads the port in two steps (11 bytes, then the rest); its ``txPacket`` builds a 1024-entry
list for the stuffing of every packet. The periodic state read (``GripperDriver.read_state``,
50 Hz per servo) spent most of its CPU there. :func:`read_transaction` sends the same bytes and
keeps the SDK's rules and timeouts:

- before sending, input left on the port is dropped (the SDK's ``clearPort``:
  ``reset_input_buffer``), so a late reply to an earlier request is not taken for this one's;
- the reply is waited for in ``select`` and read with one ``read`` of the whole expected status
  (11 bytes + the data) where it arrives at once, until the SDK's packet timeout
  (:func:`packet_timeout_s`: the bytes' time on the wire plus twice the SDK's latency timer
  plus 2 ms) has passed;
- a status is looked for as the SDK does: junk before the header ``FF FF FD 00`` is skipped, a
  header with an ID above 252, a length over 1024 or an instruction other than 0x55 (status)
  is skipped a byte at a time, a status from another ID is skipped (a late reply of another
  servo's), a bad CRC is a corrupt reply; nothing at all by the deadline is a timeout, part of
  a status a corrupt reply (the SDK's ``COMM_RX_TIMEOUT`` / ``COMM_RX_CORRUPT``);
- and the driver's own rule: a status whose data is not the length asked for is a corrupt
  reply (a late reply to another read of this servo's), except a status of an error alone (no
  data): the servo refused the read (its error is returned, as the SDK's ``readTxRx`` does).

The CRC (polynomial 0x8005, initial value 0, not reflected: ROBOTIS e-Manual, Protocol 2.0) is
table-driven; stuffing (``FF FF FD`` in the body followed by an extra ``FD``) is undone in a
status and applied to an instruction. Both are cross-checked byte for byte against the SDK's
``updateCRC``, ``addStuffing``, ``removeStuffing`` and the packets its ``readTxRx`` sends
(tests/hal/test_gripper_packets.py): the SDK stays the reference, and the driver's other
transactions (ping, write, reboot) stay the SDK's.
"""

from __future__ import annotations

import os
import select
import termios
import time
from collections.abc import Callable
from functools import lru_cache

from dynamixel_sdk.port_handler import LATENCY_TIMER
from dynamixel_sdk.robotis_def import (
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    COMM_TX_FAIL,
    INST_READ,
    INST_STATUS,
    MAX_ID,
)

HEADER = b"\xff\xff\xfd\x00"
STATUS_MIN_BYTES = 11
"""Header (4), ID, length (2), instruction, error, CRC (2): a status without data."""
PACKET_MAX_LEN = 1024
"""The SDK's ``RXPACKET_MAX_LEN``: a status length field above it is noise."""


def _crc_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """Protocol 2.0's CRC-16 of ``data`` (from ``crc``, 0 for a packet)."""
    table = CRC_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFF00) ^ table[(crc >> 8) ^ byte]
    return crc


def stuff(body: bytes) -> bytes:
    """Byte stuffing of an instruction's body (instruction and parameters): an ``FD`` more after
    every ``FF FF FD``."""
    if b"\xff\xff\xfd" not in body:
        return body
    out = bytearray()
    for byte in body:
        out.append(byte)
        if byte == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes | bytearray) -> bytes:
    """Undo :func:`stuff`: the ``FD`` after every ``FF FF FD`` is dropped."""
    if b"\xff\xff\xfd\xfd" not in body:
        return bytes(body)
    out = bytearray()
    i, n = 0, len(body)
    while i < n:
        byte = body[i]
        out.append(byte)
        i += 1
        if (byte == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF
                and i < n and body[i] == 0xFD):
            i += 1
    return bytes(out)


def instruction_packet(dxl_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A whole instruction packet: header, ID, length (after stuffing), the stuffed body, CRC."""
    body = stuff(bytes([instruction]) + params)
    length = len(body) + 2
    packet = HEADER + bytes([dxl_id, length & 0xFF, length >> 8]) + body
    crc = crc16(packet)
    return packet + bytes([crc & 0xFF, crc >> 8])


@lru_cache(maxsize=64)
def read_packet(dxl_id: int, address: int, length: int) -> bytes:
    """The READ instruction of ``length`` bytes from ``address`` (the same bytes as the SDK's
    ``readTxRx``); kept, since the periodic reads ask for the same few."""
    return instruction_packet(dxl_id, INST_READ, bytes([address & 0xFF, address >> 8,
                                                        length & 0xFF, length >> 8]))


def packet_timeout_s(baudrate: int, status_bytes: int) -> float:
    """The SDK's packet timeout for a status of ``status_bytes`` bytes (``setPacketTimeout``):
    their time on the wire (10 bits a byte) plus twice its latency timer plus 2 ms."""
    tx_ms_per_byte = 1000.0 / baudrate * 10.0
    latency_ms = float(LATENCY_TIMER)
    return (tx_ms_per_byte * status_bytes + latency_ms * 2.0 + 2.0) / 1000.0


def parse_status(buf: bytearray, dxl_id: int) -> tuple[int, bytes, int]:
    """Look for ``dxl_id``'s status packet in ``buf``, consuming what it looks at.

    Returns ``(result, body, total)``: ``COMM_SUCCESS`` with the unstuffed body (error byte,
    data) and the packet's length on the wire; ``COMM_RX_CORRUPT`` for a bad CRC; otherwise
    ``COMM_RX_TIMEOUT`` with ``total`` the bytes still needed (0: unknown, at least one)."""
    while True:
        i = buf.find(HEADER)
        if i < 0:
            del buf[:max(0, len(buf) - 3)]  # keep what may begin a header
            return COMM_RX_TIMEOUT, b"", 0
        if i:
            del buf[:i]
        if len(buf) < STATUS_MIN_BYTES:
            return COMM_RX_TIMEOUT, b"", STATUS_MIN_BYTES - len(buf)
        length = buf[5] | buf[6] << 8
        if buf[4] > MAX_ID or length > PACKET_MAX_LEN or length < 4 or buf[7] != INST_STATUS:
            del buf[:1]  # not a status header (the SDK: drop a byte, look again)
            continue
        total = 7 + length
        if len(buf) < total:
            return COMM_RX_TIMEOUT, b"", total - len(buf)
        if crc16(memoryview(buf)[:total - 2]) != buf[total - 2] | buf[total - 1] << 8:
            del buf[:total]
            return COMM_RX_CORRUPT, b"", total
        if buf[4] != dxl_id:  # another servo's (late) status: not this transaction's
            del buf[:total]
            continue
        body = unstuff(buf[8:total - 2])
        del buf[:total]
        return COMM_SUCCESS, body, total


def read_transaction(fd: int, dxl_id: int, address: int, length: int, timeout_s: float,
                     clock: Callable[[], float] = time.monotonic,
                     ) -> tuple[bytes, int, int]:
    """One READ of ``length`` bytes at ``address`` from ``dxl_id`` on the port ``fd`` (a serial
    port opened non-blocking, as the SDK's is): ``(data, result, error)`` as the SDK's
    ``readTxRx`` answers, ``result`` one of its ``COMM_*`` (module docstring). A port that
    fails (the U2D2 unplugged) raises ``OSError``."""
    try:
        termios.tcflush(fd, termios.TCIFLUSH)  # the SDK's clearPort
    except termios.error as e:  # not an OSError: the driver's handling of a vanished port
        raise OSError(*e.args) from e
    packet = read_packet(dxl_id, address, length)
    try:
        sent = os.write(fd, packet)
    except BlockingIOError:
        sent = 0
    if sent < len(packet) and not _write_rest(fd, packet, sent, clock() + timeout_s, clock):
        return b"", COMM_TX_FAIL, 0
    deadline = clock() + timeout_s  # the SDK's packet timeout starts once the packet is out
    remaining = timeout_s
    buf = bytearray()
    want = STATUS_MIN_BYTES + length  # the whole status, in one read where it is all there
    seen = 0
    while True:
        if remaining <= 0 or not select.select([fd], [], [], remaining)[0]:
            return b"", COMM_RX_CORRUPT if seen else COMM_RX_TIMEOUT, 0
        try:
            chunk = os.read(fd, want)
        except BlockingIOError:
            chunk = None
        if chunk is not None:
            if not chunk:  # select said readable, read found the end: the port went away
                raise OSError(f"the port (fd {fd}) reads end of file")
            seen += len(chunk)
            buf += chunk
            result, body, need = parse_status(buf, dxl_id)
            if result == COMM_RX_CORRUPT:
                return b"", result, 0
            if result == COMM_SUCCESS:
                if len(body) == 1 and body[0] & 0x7F:  # refused (an error, no data): the error
                    return b"", COMM_SUCCESS, body[0]
                if len(body) != length + 1:  # not this read's length: a late reply to another
                    return b"", COMM_RX_CORRUPT, 0
                return body[1:], COMM_SUCCESS, body[0]
            want = need if need else STATUS_MIN_BYTES + length
        remaining = deadline - clock()


def _write_rest(fd: int, packet: bytes, sent: int, deadline: float,
                clock: Callable[[], float]) -> bool:
    """The rest of a packet the port did not take at once, until ``deadline``."""
    while sent < len(packet):
        remaining = deadline - clock()
        if remaining <= 0 or not select.select([], [fd], [], remaining)[1]:
            return False
        try:
            sent += os.write(fd, packet[sent:])
        except BlockingIOError:
            pass
    return True


__all__ = [
    "CRC_TABLE",
    "HEADER",
    "crc16",
    "instruction_packet",
    "packet_timeout_s",
    "parse_status",
    "read_packet",
    "read_transaction",
    "stuff",
    "unstuff",
]
