"""Emulated Dynamixel X-series servos on a pseudo-terminal, speaking Protocol 2.0.

``EmulatedDynamixelBus`` opens a pty (raw) and serves it from a background thread: the host opens
``.port`` exactly like ``/dev/ttyUSB0`` (a U2D2), with the official SDK or anything else. Each
emulated ID has its model's control table (XM430-W350, XL330-M288, XL430-W250...; addresses and
model data from ``yor_host.hal.gripper``, the project's single definition) and a jaw:

- an angular jaw on the servo shaft (angles in radians from the servo's centre, position 2048)
  closes toward the goal position in current-based position mode, limited by the goal current;
- it stops where the fingers meet (``JawModel.closed_stop_rad``) or on an object placed with
  ``place_object(angle_rad)``; the object is stiff (``contact_stiffness_ma_per_rad``), so the jaw
  sinks in a little as it squeezes, and the present current rises toward the goal current with
  the time constant ``current_tau_s``;
- squeezing near the model's maximum current for ``overload_time_s`` latches the overload
  hardware error (bit 5): torque off and the alert bit (0x80) in every status packet until a
  reboot; overheating and input voltage errors follow the same rule when enabled in Shutdown.

Packets: header ``FF FF FD 00``, ID, length (params + 3, after byte stuffing), instruction,
params, CRC-16 (poly 0x8005, init 0, little-endian) over header..params; ``FF FF FD`` in the body
is stuffed to ``FF FF FD FD``. Instructions: ping (model number, firmware version), read, write,
reg write, action, reboot, sync read/write, bulk read/write; others get an instruction error.
Packets with a bad CRC, or cut short (a new header arrives, or nothing for
``INTER_BYTE_TIMEOUT_S``), get no reply, as on a real bus; they are counted in ``stats``. The
reply to ``action`` is not sent (the SDK never reads it; a late one would be taken for the next
transaction's reply), nor is the return delay time modelled.

EEPROM items (addresses below 64) are written only with torque off (else access error, 0x07);
values outside an item's range give a data range error (0x04), beyond a limit item (goal current
above the current limit, goal position outside the position limits in position mode) a data limit
error (0x06); a model without current sensing has no current limit or goal current items (access
error) and refuses operating mode 5 (data range error).
"""

from __future__ import annotations

import errno
import math
import os
import select
import threading
import time
import tty
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import TracebackType
from typing import Self

import yor_host.hal.gripper as g

HEADER = b"\xff\xff\xfd\x00"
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
ERR_ALERT = 0x80

MAX_PACKET_LENGTH = 1024
"""Largest length field accepted; a larger one is taken for noise and skipped."""
INTER_BYTE_TIMEOUT_S = 0.02
"""An incomplete packet with no new byte for this long is dropped (counted as truncated)."""


# -- wire format ------------------------------------------------------------------------------
def _crc_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray) -> int:
    """CRC-16 of Protocol 2.0: polynomial 0x8005, initial value 0, not reflected."""
    crc = 0
    for byte in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Byte stuffing of instruction..params: after every ``FF FF FD`` insert an extra ``FD``."""
    out = bytearray()
    for byte in body:
        out.append(byte)
        if byte == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            # The three bytes before this FD may themselves end in a stuffed FD: only a fresh
            # FF FF FD (not FF FD FD) counts, which the check above already guarantees.
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes | bytearray) -> bytes:
    """Undo ``stuff``: drop the ``FD`` that follows every ``FF FF FD``."""
    out = bytearray()
    i = 0
    n = len(body)
    while i < n:
        byte = body[i]
        out.append(byte)
        i += 1
        if (byte == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF
                and i < n and body[i] == 0xFD):
            i += 1
    return bytes(out)


def encode_packet(dxl_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A whole packet: header, ID, stuffed length, instruction, stuffed params, CRC."""
    body = stuff(bytes([instruction]) + bytes(params))
    length = len(body) + 2
    head = HEADER + bytes([dxl_id & 0xFF, length & 0xFF, (length >> 8) & 0xFF])
    crc = crc16(head + body)
    return head + body + bytes([crc & 0xFF, crc >> 8])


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


# -- control table ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Item:
    address: int
    size: int
    default: int
    lo: int = 0
    hi: int = 0
    writable: bool = True
    signed: bool = False


def _items(model: g.DynamixelModel) -> dict[int, Item]:
    """The control table of an X-series model (defaults as shipped; e-Manual)."""
    xl330 = model.name.startswith("XL330")
    xl430 = "XL430" in model.name
    max_v, min_v = (70, 35) if xl330 else (140, 60) if xl430 else (160, 95)
    v_lo, v_hi = (31, 70) if xl330 else (60, 140) if xl430 else (95, 160)
    ro = False
    items = [
        Item(g.ADDR_MODEL_NUMBER, 2, model.number, writable=ro),
        Item(2, 4, 0, writable=ro),  # model information
        Item(g.ADDR_FIRMWARE_VERSION, 1, 48, writable=ro),
        Item(g.ADDR_ID, 1, 1, 0, MAX_ID),
        Item(g.ADDR_BAUD_RATE, 1, 1, 0, 7),
        Item(g.ADDR_RETURN_DELAY, 1, 250, 0, 254),
        Item(g.ADDR_DRIVE_MODE, 1, 0, 0, 13),
        Item(g.ADDR_OPERATING_MODE, 1, g.MODE_POSITION, 0, 16),
        Item(12, 1, 255, 0, 255),  # secondary ID
        Item(g.ADDR_PROTOCOL_TYPE, 1, 2, 1, 2),
        Item(g.ADDR_HOMING_OFFSET, 4, 0, -1044479, 1044479, signed=True),
        Item(g.ADDR_MOVING_THRESHOLD, 4, 10, 0, 1023),
        Item(g.ADDR_TEMPERATURE_LIMIT, 1, 80 if not xl330 else 70, 0, 100),
        Item(g.ADDR_MAX_VOLTAGE_LIMIT, 2, max_v, v_lo, v_hi),
        Item(g.ADDR_MIN_VOLTAGE_LIMIT, 2, min_v, v_lo, v_hi),
        Item(g.ADDR_PWM_LIMIT, 2, 885, 0, 885),
        Item(g.ADDR_VELOCITY_LIMIT, 4, 200, 0, 2047),
        Item(g.ADDR_MAX_POSITION_LIMIT, 4, 4095, 0, 4095),
        Item(g.ADDR_MIN_POSITION_LIMIT, 4, 0, 0, 4095),
        Item(g.ADDR_SHUTDOWN, 1, 52, 0, 255),
        Item(g.ADDR_TORQUE_ENABLE, 1, 0, 0, 1),
        Item(g.ADDR_LED, 1, 0, 0, 1),
        Item(g.ADDR_STATUS_RETURN_LEVEL, 1, 2, 0, 2),
        Item(g.ADDR_REGISTERED_INSTRUCTION, 1, 0, writable=ro),
        Item(g.ADDR_HARDWARE_ERROR, 1, 0, writable=ro),
        Item(76, 2, 1920, 0, 16383),  # velocity I gain
        Item(78, 2, 100, 0, 16383),  # velocity P gain
        Item(80, 2, 0, 0, 16383),  # position D gain
        Item(82, 2, 0, 0, 16383),  # position I gain
        Item(84, 2, 800, 0, 16383),  # position P gain
        Item(88, 2, 0, 0, 16383),  # feedforward 2nd gain
        Item(90, 2, 0, 0, 16383),  # feedforward 1st gain
        Item(98, 1, 0, 0, 127),  # bus watchdog
        Item(g.ADDR_GOAL_PWM, 2, 885, -885, 885, signed=True),
        Item(g.ADDR_GOAL_VELOCITY, 4, 0, -2047, 2047, signed=True),
        Item(g.ADDR_PROFILE_ACCELERATION, 4, 0, 0, 32767),
        Item(g.ADDR_PROFILE_VELOCITY, 4, 0, 0, 32767),
        Item(g.ADDR_GOAL_POSITION, 4, 2048, -1048575, 1048575, signed=True),
        Item(g.ADDR_REALTIME_TICK, 2, 0, writable=ro),
        Item(g.ADDR_MOVING, 1, 0, writable=ro),
        Item(g.ADDR_MOVING_STATUS, 1, 0, writable=ro),
        Item(g.ADDR_PRESENT_PWM, 2, 0, writable=ro, signed=True),
        Item(g.ADDR_PRESENT_CURRENT, 2, 0, writable=ro, signed=True),
        Item(g.ADDR_PRESENT_VELOCITY, 4, 0, writable=ro, signed=True),
        Item(g.ADDR_PRESENT_POSITION, 4, 0, writable=ro, signed=True),
        Item(g.ADDR_VELOCITY_TRAJECTORY, 4, 0, writable=ro, signed=True),
        Item(g.ADDR_POSITION_TRAJECTORY, 4, 0, writable=ro, signed=True),
        Item(g.ADDR_PRESENT_INPUT_VOLTAGE, 2, 0, writable=ro),
        Item(g.ADDR_PRESENT_TEMPERATURE, 1, 0, writable=ro),
    ]
    if model.current_limit_max is not None:
        items += [
            Item(g.ADDR_CURRENT_LIMIT, 2, model.current_limit_max, 0, model.current_limit_max),
            Item(g.ADDR_GOAL_CURRENT, 2, model.current_limit_max, -model.current_limit_max,
                 model.current_limit_max, signed=True),
        ]
    return {it.address: it for it in items}


@dataclass
class JawModel:
    """The jaw on the servo shaft. Angles in radians from the servo's centre (position 2048).

    ``close_direction`` -1: closing lowers the angle. ``no_load_speed_rad_s`` None: the model's.
    """

    close_direction: int = -1
    closed_stop_rad: float = 0.0
    initial_rad: float = 1.2
    no_load_speed_rad_s: float | None = None
    position_gain_ma_per_rad: float = 10000.0
    """Current demanded per radian of position error (the servo's position loop, lumped)."""
    approach_rate_per_s: float = 25.0
    """Free motion slows near the goal: speed = rate x error, up to the no-load speed."""
    friction_ma: float = 60.0
    contact_stiffness_ma_per_rad: float = 40000.0
    current_tau_s: float = 0.04
    overload_fraction: float = 0.9
    """Of the model's maximum current; sustained for ``overload_time_s`` it is an overload."""
    overload_time_s: float = 1.0
    stall_current_ma: float = 1400.0
    """For a model without current sensing (its present load is relative to this)."""
    ambient_c: float = 30.0
    heating_c_per_a2: float = 6.0
    thermal_tau_s: float = 120.0


class EmulatedServo:
    """One servo: control table, registered instruction, jaw physics. Thread-safe via the bus."""

    def __init__(self, dxl_id: int, model: g.DynamixelModel, jaw: JawModel | None = None,
                 *, input_voltage_v: float | None = None) -> None:
        self.model = model
        self.items = _items(model)
        self.jaw = jaw or JawModel()
        self.table = bytearray(g.CONTROL_TABLE_END)
        self._owner: set[int] = set()
        for it in self.items.values():
            self._owner.update(range(it.address, it.address + it.size))
        self.responsive = True
        """False: the servo is on the bus but never answers (no power, wrong baud rate...)."""
        if input_voltage_v is None:
            input_voltage_v = 5.0 if model.name.startswith("XL330") else (
                11.1 if "XL430" in model.name else 12.0)
        self.input_voltage_v = input_voltage_v
        self.object_rad: float | None = None
        self.theta_rad = self.jaw.initial_rad
        self.velocity_rad_s = 0.0
        self.current_ma = 0.0
        """Motor current, positive in the closing direction."""
        self.temperature_c = self.jaw.ambient_c
        self.turn_offset_ticks = 0
        self.booting_until_s = -math.inf
        self.registered: tuple[int, bytes] | None = None
        self.reboots = 0
        self._overload_s = 0.0
        self._start_s = time.monotonic()
        for it in self.items.values():
            self._set(it.address, it.default)
        self._set(g.ADDR_ID, dxl_id)
        self._boot()

    # -- table access -----------------------------------------------------------------------
    @property
    def dxl_id(self) -> int:
        return self.table[g.ADDR_ID]

    def _get(self, address: int) -> int:
        it = self.items[address]
        return int.from_bytes(self.table[address: address + it.size], "little", signed=it.signed)

    def _set(self, address: int, value: int) -> None:
        it = self.items[address]
        raw = value & ((1 << (8 * it.size)) - 1)
        self.table[address: address + it.size] = raw.to_bytes(it.size, "little")

    def register(self, address: int) -> int:
        """A register's value as the host would read it (tests, scenarios)."""
        self.publish(time.monotonic())
        return self._get(address)

    @property
    def torque_enabled(self) -> bool:
        return bool(self.table[g.ADDR_TORQUE_ENABLE])

    @property
    def hardware_error(self) -> int:
        return self.table[g.ADDR_HARDWARE_ERROR]

    def status_error(self, error: int = 0) -> int:
        return error | (ERR_ALERT if self.hardware_error else 0)

    # -- the world --------------------------------------------------------------------------
    def place_object(self, angle_rad: float) -> None:
        """An object between the jaws at this jaw angle (place it with the jaw open)."""
        self.object_rad = angle_rad

    def remove_object(self) -> None:
        self.object_rad = None

    def inject_hardware_error(self, bits: int) -> None:
        """Latch hardware error bits (only those enabled in Shutdown, as the firmware does)."""
        self._latch(bits)

    def _latch(self, bits: int) -> None:
        bits &= self.table[g.ADDR_SHUTDOWN]
        if not bits:
            return
        self.table[g.ADDR_HARDWARE_ERROR] |= bits
        self.table[g.ADDR_TORQUE_ENABLE] = 0

    # -- boot -------------------------------------------------------------------------------
    def _boot(self) -> None:
        """Power-up or reboot: RAM to defaults, multi-turn folded into one turn, goal = here."""
        for it in self.items.values():
            if it.address >= g.EEPROM_END:
                self._set(it.address, it.default)
        if self.model.current_limit_max is not None:
            self._set(g.ADDR_GOAL_CURRENT, self._get(g.ADDR_CURRENT_LIMIT))
        raw = self._raw_ticks()
        self.turn_offset_ticks = (raw // g.TICKS_PER_TURN) * g.TICKS_PER_TURN
        self._set(g.ADDR_GOAL_POSITION, raw - self.turn_offset_ticks)
        self.registered = None
        self._overload_s = 0.0

    def _raw_ticks(self) -> int:
        return round(self.theta_rad / g.RAD_PER_TICK) + 2048

    def _ticks_to_theta(self, ticks: int) -> float:
        return (ticks + self.turn_offset_ticks - 2048) * g.RAD_PER_TICK

    # -- writes -----------------------------------------------------------------------------
    def check_write(self, address: int, data: bytes) -> int:
        """The status error a write would get (0 when it would be accepted)."""
        end = address + len(data)
        if not data or end > g.CONTROL_TABLE_END:
            return ERR_ACCESS
        a = address
        while a < end:
            it = self.items.get(a)
            if it is None:
                # Not an item's first byte: inside an item (partial write) or no item at all.
                return ERR_DATA_LENGTH if a in self._owner else ERR_ACCESS
            if not it.writable:
                return ERR_ACCESS
            if a + it.size > end:
                return ERR_DATA_LENGTH
            if a < g.EEPROM_END and self.torque_enabled:
                return ERR_ACCESS
            value = int.from_bytes(data[a - address: a - address + it.size], "little",
                                   signed=it.signed)
            err = self._check_value(it, value, data, address)
            if err:
                return err
            a += it.size
        return 0

    def _pending(self, address: int, data: bytes, item: int) -> int:
        """Value of ``item`` after the write (the written value if it is in the write)."""
        it = self.items[item]
        if address <= item and item + it.size <= address + len(data):
            return int.from_bytes(data[item - address: item - address + it.size], "little",
                                  signed=it.signed)
        return self._get(item)

    def _check_value(self, it: Item, value: int, data: bytes, address: int) -> int:
        if not it.lo <= value <= it.hi:
            return ERR_DATA_RANGE
        if it.address == g.ADDR_OPERATING_MODE and value not in self.model.operating_modes:
            return ERR_DATA_RANGE
        if it.address == g.ADDR_GOAL_CURRENT:
            limit = self._pending(address, data, g.ADDR_CURRENT_LIMIT)
            if abs(value) > limit:
                return ERR_DATA_LIMIT
        mode = self._get(g.ADDR_OPERATING_MODE)
        if it.address == g.ADDR_GOAL_POSITION and mode == g.MODE_POSITION:
            lo = self._get(g.ADDR_MIN_POSITION_LIMIT)
            hi = self._get(g.ADDR_MAX_POSITION_LIMIT)
            if not lo <= value <= hi:
                return ERR_DATA_LIMIT
        return 0

    def write(self, address: int, data: bytes, now_s: float) -> int:
        """Validate and apply a write (all or nothing); returns the status error number."""
        err = self.check_write(address, data)
        if err:
            return err
        torque_on = (address <= g.ADDR_TORQUE_ENABLE < address + len(data)
                     and data[g.ADDR_TORQUE_ENABLE - address] == 1)
        if torque_on and self.hardware_error:
            # Torque cannot come back before a reboot; the write is otherwise accepted and the
            # status carries the alert bit.
            masked = bytearray(data)
            masked[g.ADDR_TORQUE_ENABLE - address] = 0
            data = bytes(masked)
        self.table[address: address + len(data)] = data
        if torque_on and not self.hardware_error:
            self._overload_s = 0.0
        return 0

    def read(self, address: int, length: int, now_s: float) -> tuple[int, bytes]:
        if length <= 0 or address + length > g.CONTROL_TABLE_END:
            return ERR_ACCESS, b""
        self.publish(now_s)
        return 0, bytes(self.table[address: address + length])

    # -- physics ----------------------------------------------------------------------------
    def _max_current_ma(self) -> float:
        m = self.model
        if m.current_unit_ma is None or m.current_limit_max is None:
            return self.jaw.stall_current_ma
        return m.current_limit_max * m.current_unit_ma

    def _ceiling_ma(self, mode: int) -> float:
        m = self.model
        if m.current_unit_ma is None:
            return self.jaw.stall_current_ma
        limit = self._get(g.ADDR_CURRENT_LIMIT) * m.current_unit_ma
        if mode in (g.MODE_CURRENT_BASED_POSITION, g.MODE_CURRENT):
            return min(abs(self._get(g.ADDR_GOAL_CURRENT)) * m.current_unit_ma, limit)
        return limit

    def step(self, dt: float) -> None:
        jaw = self.jaw
        d = 1 if jaw.close_direction >= 0 else -1
        s = d * self.theta_rad
        contact = d * jaw.closed_stop_rad
        if self.object_rad is not None:
            contact = min(contact, d * self.object_rad)
        if s > contact + 0.2:  # an object placed where the jaw already was: pushed open
            s = contact
        mode = self._get(g.ADDR_OPERATING_MODE)
        vmax = jaw.no_load_speed_rad_s or self.model.no_load_speed_rpm * 2 * math.pi / 60.0
        profile = self._get(g.ADDR_PROFILE_VELOCITY)
        if profile and mode != g.MODE_CURRENT:
            vmax = min(vmax, profile * g.PROFILE_VELOCITY_RPM_PER_UNIT * 2 * math.pi / 60.0)
        ceiling = self._ceiling_ma(mode)
        active = self.torque_enabled and mode in (g.MODE_CURRENT, g.MODE_POSITION,
                                                  g.MODE_EXTENDED_POSITION,
                                                  g.MODE_CURRENT_BASED_POSITION)
        goal_s = s
        if not active:
            demand = 0.0
        elif mode == g.MODE_CURRENT:
            signed = self._get(g.ADDR_GOAL_CURRENT) * (self.model.current_unit_ma or 1.0)
            demand = d * signed
            goal_s = s + math.copysign(1.0, demand) if demand else s
        else:
            goal_s = d * self._ticks_to_theta(self._get(g.ADDR_GOAL_POSITION))
            demand = max(-ceiling, min(ceiling, jaw.position_gain_ma_per_rad * (goal_s - s)))
        alpha = min(1.0, dt / jaw.current_tau_s)
        if demand > 0 and s >= contact - 1e-9:
            # Squeezing: the jaw stays on the object, sinking in as the current builds up.
            self.current_ma += (demand - self.current_ma) * alpha
            s = contact + max(self.current_ma, 0.0) / jaw.contact_stiffness_ma_per_rad
            self.velocity_rad_s = 0.0
        else:
            if not active or ceiling <= jaw.friction_ma:
                v = 0.0
            elif mode == g.MODE_CURRENT:
                v = math.copysign(vmax, demand) if abs(demand) > jaw.friction_ma else 0.0
            else:
                v = max(-vmax, min(vmax, jaw.approach_rate_per_s * (goal_s - s)))
            s_new = s + v * dt
            if s > contact and not active:
                s_new = contact  # torque off: the object springs the jaw back
            elif s_new > contact >= s:
                s_new = contact  # touched the object
            self.velocity_rad_s = d * (s_new - s) / dt if dt > 0 else 0.0
            s = s_new
            target = math.copysign(jaw.friction_ma * min(1.0, abs(v) / 0.3), v) if v else 0.0
            self.current_ma += (target - self.current_ma) * alpha
        self.theta_rad = d * s
        # Protection: overload, overheating, input voltage.
        if abs(self.current_ma) >= jaw.overload_fraction * self._max_current_ma():
            self._overload_s += dt
            if self._overload_s >= jaw.overload_time_s:
                self._latch(g.HW_OVERLOAD)
        else:
            self._overload_s = 0.0
        amps = self.current_ma / 1000.0
        t_ss = jaw.ambient_c + jaw.heating_c_per_a2 * amps * amps
        self.temperature_c += (t_ss - self.temperature_c) * min(1.0, dt / jaw.thermal_tau_s)
        if self.temperature_c > self._get(g.ADDR_TEMPERATURE_LIMIT):
            self._latch(g.HW_OVERHEATING)
        volts10 = round(self.input_voltage_v * 10)
        if not (self._get(g.ADDR_MIN_VOLTAGE_LIMIT) <= volts10
                <= self._get(g.ADDR_MAX_VOLTAGE_LIMIT)):
            self._latch(g.HW_INPUT_VOLTAGE)

    def publish(self, now_s: float) -> None:
        """Write the physical state into the read-only items."""
        m = self.model
        d = 1 if self.jaw.close_direction >= 0 else -1
        current_tick_dir = d * self.current_ma
        if m.current_unit_ma is not None:
            present_current = round(current_tick_dir / m.current_unit_ma)
        else:  # present load, 0.1 % of the stall torque
            present_current = round(1000.0 * current_tick_dir / self.jaw.stall_current_ma)
        self._set(g.ADDR_PRESENT_CURRENT, max(-32768, min(32767, present_current)))
        position = self._raw_ticks() - self.turn_offset_ticks
        self._set(g.ADDR_PRESENT_POSITION, position)
        self._set(g.ADDR_POSITION_TRAJECTORY, position)
        rpm = self.velocity_rad_s * 60.0 / (2 * math.pi)
        vel = round(rpm / g.PROFILE_VELOCITY_RPM_PER_UNIT)
        self._set(g.ADDR_PRESENT_VELOCITY, vel)
        self._set(g.ADDR_MOVING, int(abs(vel) > self._get(g.ADDR_MOVING_THRESHOLD)))
        self._set(g.ADDR_PRESENT_INPUT_VOLTAGE, round(self.input_voltage_v * 10))
        self._set(g.ADDR_PRESENT_TEMPERATURE, round(self.temperature_c))
        self._set(g.ADDR_REALTIME_TICK, int((now_s - self._start_s) * 1000) % 32768)


@dataclass
class BusStats:
    instructions: dict[int, int] = field(default_factory=dict)
    replies: int = 0
    ignored_while_booting: int = 0
    dropped_replies: int = 0
    """Replies the host did not read fast enough (pty buffer full)."""
    corrupted_replies: int = 0


def _u16(b: bytes, i: int) -> int:
    return b[i] | (b[i + 1] << 8)


class EmulatedDynamixelBus:
    """Servos on one emulated U2D2: ``EmulatedDynamixelBus({1: "XM430-W350"}).start().port``.

    ``servos`` maps an ID to a model name, a ``DynamixelModel`` or an ``EmulatedServo``.
    ``boot_time_s`` is how long a servo stays silent after a reboot. ``tick_s`` is the physics
    step (also the thread's polling period).
    """

    def __init__(self, servos: Mapping[int, str | g.DynamixelModel | EmulatedServo],
                 *, boot_time_s: float = 0.1, tick_s: float = 0.001,
                 jaw: JawModel | None = None) -> None:
        self.servos: dict[int, EmulatedServo] = {}
        for dxl_id, spec in servos.items():
            if isinstance(spec, EmulatedServo):
                servo = spec
            else:
                model = g.MODEL_BY_NAME[spec] if isinstance(spec, str) else spec
                servo = EmulatedServo(dxl_id, model,
                                      JawModel(**vars(jaw)) if jaw is not None else None)
            self.servos[dxl_id] = servo
        self.boot_time_s = boot_time_s
        self.tick_s = tick_s
        self.parser = PacketParser()
        self.stats = BusStats()
        self.lock = threading.RLock()
        self._corrupt_next = 0
        self._master: int | None = None
        self._slave: int | None = None
        self._port: str | None = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self._last_step_s = time.monotonic()

    # -- lifecycle --------------------------------------------------------------------------
    @property
    def port(self) -> str:
        if self._port is None:
            raise RuntimeError("the emulated Dynamixel bus is not started")
        return self._port

    def start(self) -> Self:
        if self._master is not None:
            raise RuntimeError("the emulated Dynamixel bus is already started")
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self._port = os.ttyname(slave)
        self._stopping.clear()
        self._last_step_s = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="emulated-dynamixel",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = None

    def __enter__(self) -> Self:
        return self.start() if self._master is None else self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    # -- scenario hooks ---------------------------------------------------------------------
    def servo(self, dxl_id: int) -> EmulatedServo:
        return self.servos[dxl_id]

    def place_object(self, dxl_id: int, angle_rad: float) -> None:
        with self.lock:
            self.servos[dxl_id].place_object(angle_rad)

    def remove_object(self, dxl_id: int) -> None:
        with self.lock:
            self.servos[dxl_id].remove_object()

    def inject_hardware_error(self, dxl_id: int, bits: int) -> None:
        with self.lock:
            self.servos[dxl_id].inject_hardware_error(bits)

    def corrupt_replies(self, count: int) -> None:
        """Send the next ``count`` status packets with a wrong CRC (noise on the bus)."""
        with self.lock:
            self._corrupt_next = count

    def advance(self, now_s: float | None = None) -> None:
        """Step the physics up to ``now_s`` (the thread does this; tests may too)."""
        now = time.monotonic() if now_s is None else now_s
        with self.lock:
            elapsed = now - self._last_step_s
            if elapsed <= 0:
                return
            self._last_step_s = now
            elapsed = min(elapsed, 0.25)  # a stalled thread does not teleport the jaw
            steps = max(1, math.ceil(elapsed / self.tick_s))
            dt = elapsed / steps
            for servo in self.servos.values():
                for _ in range(steps):
                    servo.step(dt)
                if servo.booting_until_s != -math.inf and now >= servo.booting_until_s:
                    servo.booting_until_s = -math.inf
                    servo._boot()

    # -- the thread -------------------------------------------------------------------------
    def _run(self) -> None:
        master = self._master
        assert master is not None
        while not self._stopping.is_set():
            try:
                ready, _, _ = select.select([master], [], [], self.tick_s)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            self.advance(now)
            data = b""
            if ready:
                try:
                    data = os.read(master, 4096)
                except BlockingIOError:
                    data = b""
                except OSError as e:
                    if e.errno == errno.EIO:  # no slave open right now
                        time.sleep(self.tick_s)
                        continue
                    return
            with self.lock:
                packets = self.parser.feed(data, now)
                replies: list[bytes] = []
                for packet in packets:
                    replies += self.handle(packet, now)
            for reply in replies:
                self._send(reply)

    def _send(self, reply: bytes) -> None:
        if self._master is None:
            return
        with self.lock:
            if self._corrupt_next > 0:
                self._corrupt_next -= 1
                self.stats.corrupted_replies += 1
                reply = reply[:-1] + bytes([reply[-1] ^ 0xFF])
        try:
            os.write(self._master, reply)
            self.stats.replies += 1
        except (BlockingIOError, OSError):
            self.stats.dropped_replies += 1

    # -- instructions -----------------------------------------------------------------------
    def _live(self, dxl_id: int, now_s: float) -> EmulatedServo | None:
        servo = self.servos.get(dxl_id)
        if servo is None or not servo.responsive:
            return None
        if now_s < servo.booting_until_s:
            self.stats.ignored_while_booting += 1
            return None
        return servo

    def _status(self, servo: EmulatedServo, error: int, data: bytes = b"",
                *, level: int = 2, srl: int | None = None) -> list[bytes]:
        """A status packet if the status return level (``srl``, default the servo's present
        one) allows it: 0 ping only, 1 ping and reads, 2 all."""
        if (servo.table[g.ADDR_STATUS_RETURN_LEVEL] if srl is None else srl) < level:
            return []
        return [encode_status(servo.dxl_id, servo.status_error(error), data)]

    def handle(self, p: Packet, now_s: float) -> list[bytes]:
        """Carry out one instruction packet; the status packets to send, in order."""
        self.stats.instructions[p.instruction] = self.stats.instructions.get(p.instruction, 0) + 1
        inst, params = p.instruction, p.params
        if p.dxl_id == BROADCAST_ID:
            return self._broadcast(inst, params, now_s)
        servo = self._live(p.dxl_id, now_s)
        if servo is None:
            return []
        if inst == INST_PING:
            return [encode_status(servo.dxl_id, servo.status_error(),
                                  bytes([servo.model.number & 0xFF, servo.model.number >> 8,
                                         servo.table[g.ADDR_FIRMWARE_VERSION]]))]
        if inst == INST_READ:
            if len(params) != 4:
                return self._status(servo, ERR_DATA_LENGTH, level=1)
            err, data = servo.read(_u16(params, 0), _u16(params, 2), now_s)
            return self._status(servo, err, data, level=1)
        if inst in (INST_WRITE, INST_REG_WRITE):
            if len(params) < 3:
                return self._status(servo, ERR_DATA_LENGTH)
            address, data = _u16(params, 0), bytes(params[2:])
            if inst == INST_WRITE:
                srl = servo.table[g.ADDR_STATUS_RETURN_LEVEL]  # the level before this write
                err = servo.write(address, data, now_s)
                replies = self._status(servo, err, srl=srl)
                if not err and address <= g.ADDR_ID < address + len(data):
                    self._rekey(servo)
                return replies
            err = servo.check_write(address, data)
            if not err:
                servo.registered = (address, data)
                servo.table[g.ADDR_REGISTERED_INSTRUCTION] = 1
            return self._status(servo, err)
        if inst == INST_ACTION:
            self._action(servo, now_s)
            return []  # see the module docstring
        if inst == INST_REBOOT:
            replies = self._status(servo, 0)
            self._reboot(servo, now_s)
            return replies
        return self._status(servo, ERR_INSTRUCTION)

    def _rekey(self, servo: EmulatedServo) -> None:
        for key, value in list(self.servos.items()):
            if value is servo and key != servo.dxl_id:
                del self.servos[key]
                self.servos[servo.dxl_id] = servo

    def _reboot(self, servo: EmulatedServo, now_s: float) -> None:
        servo.reboots += 1
        servo.booting_until_s = now_s + self.boot_time_s
        servo.table[g.ADDR_TORQUE_ENABLE] = 0

    def _action(self, servo: EmulatedServo, now_s: float) -> None:
        if servo.registered is None:
            return
        address, data = servo.registered
        servo.registered = None
        servo.table[g.ADDR_REGISTERED_INSTRUCTION] = 0
        servo.write(address, data, now_s)

    def _in_id_order(self, now_s: float) -> Iterable[EmulatedServo]:
        for dxl_id in sorted(self.servos):
            servo = self._live(dxl_id, now_s)
            if servo is not None:
                yield servo

    def _broadcast(self, inst: int, params: bytes, now_s: float) -> list[bytes]:
        replies: list[bytes] = []
        servo: EmulatedServo | None
        if inst == INST_PING:
            for servo in self._in_id_order(now_s):
                replies.append(encode_status(
                    servo.dxl_id, servo.status_error(),
                    bytes([servo.model.number & 0xFF, servo.model.number >> 8,
                           servo.table[g.ADDR_FIRMWARE_VERSION]])))
        elif inst in (INST_WRITE, INST_REG_WRITE) and len(params) >= 3:
            address, data = _u16(params, 0), bytes(params[2:])
            for servo in self._in_id_order(now_s):
                if inst == INST_WRITE:
                    servo.write(address, data, now_s)
                elif not servo.check_write(address, data):
                    servo.registered = (address, data)
                    servo.table[g.ADDR_REGISTERED_INSTRUCTION] = 1
        elif inst == INST_ACTION:
            for servo in self._in_id_order(now_s):
                self._action(servo, now_s)
        elif inst == INST_REBOOT:
            for servo in self._in_id_order(now_s):
                self._reboot(servo, now_s)
        elif inst == INST_SYNC_READ and len(params) >= 4:
            address, length = _u16(params, 0), _u16(params, 2)
            for dxl_id in params[4:]:
                servo = self._live(dxl_id, now_s)
                if servo is not None:
                    err, data = servo.read(address, length, now_s)
                    replies += self._status(servo, err, data, level=1)
        elif inst == INST_SYNC_WRITE and len(params) >= 4:
            address, length = _u16(params, 0), _u16(params, 2)
            chunk = 1 + length
            body = params[4:]
            if length and len(body) % chunk == 0:
                for k in range(0, len(body), chunk):
                    servo = self._live(body[k], now_s)
                    if servo is not None:
                        servo.write(address, bytes(body[k + 1: k + chunk]), now_s)
        elif inst == INST_BULK_READ and len(params) % 5 == 0:
            for k in range(0, len(params), 5):
                servo = self._live(params[k], now_s)
                if servo is not None:
                    err, data = servo.read(_u16(params, k + 1), _u16(params, k + 3), now_s)
                    replies += self._status(servo, err, data, level=1)
        elif inst == INST_BULK_WRITE:
            k = 0
            while k + 5 <= len(params):
                address, length = _u16(params, k + 1), _u16(params, k + 3)
                servo = self._live(params[k], now_s)
                data = bytes(params[k + 5: k + 5 + length])
                if servo is not None and len(data) == length:
                    servo.write(address, data, now_s)
                k += 5 + length
        return replies


__all__ = [
    "BusStats",
    "EmulatedDynamixelBus",
    "EmulatedServo",
    "JawModel",
    "Packet",
    "PacketParser",
    "crc16",
    "encode_packet",
    "encode_status",
    "stuff",
    "unstuff",
]
