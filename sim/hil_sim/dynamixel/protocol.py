"""Dynamixel Protocol 2.0 on the wire: packets, byte stuffing, CRC, and a resynchronising parser.

Packets: header ``FF FF FD 00``, ID, length (params + 3, after byte stuffing), instruction,
params, CRC-16 (poly 0x8005, init 0, little-endian) over header..params; ``FF FF FD`` in the body
is stuffed to ``FF FF FD FD``. Packets with a bad CRC, or cut short (a new header arrives, or
nothing for ``INTER_BYTE_TIMEOUT_S``), are dropped by :class:`PacketParser` and counted in its
``stats``. The status error byte's alert bit is the host's definition
(:data:`yor_host.hal.gripper.STATUS_ALERT`), and so are the CRC, the byte stuffing and the
packet's layout (:mod:`yor_host.hal.gripper_packets`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import yor_host.hal.gripper as g
import yor_host.hal.gripper_packets as gp

HEADER = gp.HEADER
BROADCAST_ID = 0xFE
MAX_ID = 0xFC
INST_PING = 0x01
INST_READ = 0x02
INST_WRITE = 0x03
INST_REG_WRITE = 0x04
INST_ACTION = 0x05
INST_FACTORY_RESET = 0x06
INST_REBOOT = 0x08
INST_CLEAR = 0x10
INST_STATUS = 0x55
INST_SYNC_READ = 0x82
INST_SYNC_WRITE = 0x83
INST_BULK_READ = 0x92
INST_BULK_WRITE = 0x93

ERR_RESULT_FAIL = 0x01
ERR_INSTRUCTION = 0x02
ERR_CRC = 0x03
ERR_DATA_RANGE = 0x04
ERR_DATA_LENGTH = 0x05
ERR_DATA_LIMIT = 0x06
ERR_ACCESS = 0x07
ERR_ALERT = g.STATUS_ALERT

MAX_PACKET_LENGTH = 1024
"""Largest length field accepted; a larger one is taken for noise and skipped."""
INTER_BYTE_TIMEOUT_S = 0.02
"""An incomplete packet with no new byte for this long is dropped (counted as truncated)."""


# The framing (CRC, byte stuffing, the packet) is the host driver's, one definition for both
# ends; the host's is cross-checked byte for byte against dynamixel-sdk's
# (tests/hal/test_gripper_packets.py).
crc16 = gp.crc16
stuff = gp.stuff
unstuff = gp.unstuff


def encode_packet(dxl_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A whole packet: header, ID, stuffed length, instruction, stuffed params, CRC."""
    return gp.instruction_packet(dxl_id & 0xFF, instruction, bytes(params))


def encode_status(dxl_id: int, error: int, data: bytes = b"") -> bytes:
    return encode_packet(dxl_id, INST_STATUS, bytes([error & 0xFF]) + bytes(data))


@dataclass(frozen=True)
class Packet:
    dxl_id: int
    instruction: int
    params: bytes
    """After unstuffing; for a status packet the first byte is the error."""


@dataclass
class ParserStats:
    packets: int = 0
    bad_crc: int = 0
    truncated: int = 0
    bad_length: int = 0
    junk_bytes: int = 0


class PacketParser:
    """Bytes in, whole packets out; resynchronises on the next header after any damage."""

    def __init__(self, inter_byte_timeout_s: float = INTER_BYTE_TIMEOUT_S) -> None:
        self.buf = bytearray()
        self.stats = ParserStats()
        self.timeout_s = inter_byte_timeout_s
        self._last_byte_s = -math.inf

    def expire(self, now_s: float) -> None:
        """Drop a packet left incomplete for longer than the inter-byte timeout."""
        if self.buf and now_s - self._last_byte_s > self.timeout_s:
            if self.buf.startswith(HEADER):
                self.stats.truncated += 1
            else:
                self.stats.junk_bytes += len(self.buf)
            self.buf.clear()

    def feed(self, data: bytes, now_s: float = 0.0) -> list[Packet]:
        self.expire(now_s)
        if data:
            self.buf += data
            self._last_byte_s = now_s
        out: list[Packet] = []
        buf = self.buf
        while True:
            i = buf.find(HEADER)
            if i < 0:
                keep = 3 if len(buf) >= 3 else len(buf)
                self.stats.junk_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                break
            if i:
                self.stats.junk_bytes += i
                del buf[:i]
            if len(buf) < 7:
                break
            length = buf[5] | (buf[6] << 8)
            if length < 3 or length > MAX_PACKET_LENGTH:
                self.stats.bad_length += 1
                del buf[:1]
                continue
            total = 7 + length
            if len(buf) < total:
                # A header wholly inside the body cannot be (stuffing forbids FF FF FD 00):
                # if one is there, this packet was cut short and the next one has begun.
                j = buf.find(HEADER, 1)
                if 0 < j and j + 3 < total - 2:
                    self.stats.truncated += 1
                    del buf[:j]
                    continue
                break
            crc = buf[total - 2] | (buf[total - 1] << 8)
            if crc16(buf[: total - 2]) != crc:
                j = buf.find(HEADER, 1, total + len(HEADER) - 1)  # starting before the end
                if j > 0:  # the next packet began inside this one: this one was cut short
                    self.stats.truncated += 1
                    del buf[:j]
                else:
                    self.stats.bad_crc += 1
                    del buf[:1]
                continue
            body = unstuff(buf[7: total - 2])
            if not body:
                del buf[:total]
                continue
            out.append(Packet(buf[4], body[0], body[1:]))
            self.stats.packets += 1
            del buf[:total]
        return out

