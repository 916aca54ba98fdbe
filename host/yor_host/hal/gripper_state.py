"""The gripper's state read: which bytes it reads, how they are decoded, and the state in SI
units (re-exported by :mod:`yor_host.hal.gripper`).

A state read is one READ of either the indirect block (``STATE_ITEMS`` mapped byte by byte into
Indirect Data 1..25 by :func:`indirect_addresses`) or the control table's 64..146 whole; a
:class:`StateLayout` says where each item lies in the bytes read and decodes them all with one
precompiled ``struct`` (little-endian, signed where the control table's item is), so the decode
costs one call, not one ``int.from_bytes`` per item. :func:`decode_state` turns the values into a
:class:`GripperState` (angles from the servo's centre position, currents in mA).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any, Protocol

from yor_host.hal.gripper_table import (
    ADDR_BUS_WATCHDOG,
    ADDR_GOAL_CURRENT,
    ADDR_GOAL_POSITION,
    ADDR_HARDWARE_ERROR,
    ADDR_MOVING,
    ADDR_PRESENT_CURRENT,
    ADDR_PRESENT_INPUT_VOLTAGE,
    ADDR_PRESENT_POSITION,
    ADDR_PRESENT_TEMPERATURE,
    ADDR_PRESENT_VELOCITY,
    ADDR_REALTIME_TICK,
    ADDR_TORQUE_ENABLE,
    BUS_WATCHDOG_ERROR,
    CONTROL_TABLE_END,
    PROFILE_VELOCITY_RPM_PER_UNIT,
    RAD_PER_TICK,
    STATE_ITEMS,
    VOLTAGE_V_PER_UNIT,
    hardware_error_names,
)

_SIGNED = frozenset({ADDR_GOAL_POSITION, ADDR_PRESENT_CURRENT, ADDR_PRESENT_VELOCITY,
                     ADDR_PRESENT_POSITION})
"""The items decoded signed (the Bus Watchdog too is, but the driver compares its byte with
``BUS_WATCHDOG_ERROR``, 0xFF)."""
_CODES = {1: "B", 2: "H", 4: "I"}

_HW_NAMES: tuple[tuple[str, ...], ...] = tuple(hardware_error_names(b) for b in range(256))
"""``hardware_error_names`` of every byte value (the decode's lookup)."""


def indirect_addresses() -> bytes:
    """The Indirect Address table (from Indirect Address 1) that maps ``STATE_ITEMS``, byte by
    byte, into Indirect Data 1.. (2 bytes per slot, little-endian)."""
    out = bytearray()
    for addr, size in STATE_ITEMS:
        for k in range(size):
            out += (addr + k).to_bytes(2, "little")
    return bytes(out)


class StateLayout:
    """Where ``STATE_ITEMS`` lie in a state read of ``length`` bytes from ``address``:
    ``offsets`` (item address -> offset in the bytes read), decoded by one ``struct``."""

    def __init__(self, address: int, length: int, offsets: dict[int, int]) -> None:
        self.address = address
        self.length = length
        self.offsets = offsets
        fmt, at = "<", 0
        for addr, size in STATE_ITEMS:  # in order: the decode takes the values so
            gap = offsets[addr] - at
            if gap < 0:
                raise ValueError(f"state item at address {addr} is not after the one before it")
            code = _CODES[size]
            fmt += "x" * gap + (code.lower() if addr in _SIGNED else code)
            at = offsets[addr] + size
        if at > length:
            raise ValueError(f"the state items need {at} bytes, the read has {length}")
        self.struct = struct.Struct(fmt + "x" * (length - at))
        self.unpack = self.struct.unpack
        """The items' values in ``STATE_ITEMS`` order from the bytes read."""
        self.voltage_at = offsets[ADDR_PRESENT_INPUT_VOLTAGE]

    @property
    def block(self) -> tuple[int, int]:
        """(address, length) of the read."""
        return self.address, self.length

    def values(self, raw: bytes) -> dict[int, int]:
        """Every item's value by its address."""
        return dict(zip((addr for addr, _size in STATE_ITEMS), self.unpack(raw), strict=True))


def _full_offsets() -> dict[int, int]:
    return {addr: addr - ADDR_TORQUE_ENABLE for addr, _size in STATE_ITEMS}


def _block_offsets() -> dict[int, int]:
    offsets, at = {}, 0
    for addr, size in STATE_ITEMS:
        offsets[addr] = at
        at += size
    return offsets


FULL_LAYOUT = StateLayout(ADDR_TORQUE_ENABLE, CONTROL_TABLE_END - ADDR_TORQUE_ENABLE,
                          _full_offsets())
"""The control table's 64..146 read whole."""


def block_layout(indirect_data_1: int) -> StateLayout:
    """The indirect block: ``STATE_ITEMS`` packed in order from Indirect Data 1."""
    offsets = _block_offsets()
    return StateLayout(indirect_data_1, sum(size for _a, size in STATE_ITEMS), offsets)


# STATE_ITEMS order, which the decode below relies on (checked at import).
_ORDER = (ADDR_TORQUE_ENABLE, ADDR_HARDWARE_ERROR, ADDR_BUS_WATCHDOG, ADDR_GOAL_CURRENT,
          ADDR_GOAL_POSITION, ADDR_REALTIME_TICK, ADDR_MOVING, ADDR_PRESENT_CURRENT,
          ADDR_PRESENT_VELOCITY, ADDR_PRESENT_POSITION, ADDR_PRESENT_INPUT_VOLTAGE,
          ADDR_PRESENT_TEMPERATURE)
if tuple(addr for addr, _size in STATE_ITEMS) != _ORDER:  # pragma: no cover (a table edit)
    raise ImportError("gripper_state: STATE_ITEMS changed; update the decode's order")


# -- data -------------------------------------------------------------------------------------
@dataclass
class GripperStats:
    transactions: int = 0
    retries: int = 0
    timeouts: int = 0
    corrupt_replies: int = 0
    """Replies with a bad CRC or cut short (the SDK's COMM_RX_CORRUPT)."""
    refused: int = 0
    reboots: int = 0


@dataclass(frozen=True)
class GripperState:
    """One read of the servo's state, in SI units (angles from ``center_ticks``)."""

    stamp_s: float
    position_rad: float
    velocity_rad_s: float
    current_ma: float
    goal_position_rad: float
    goal_current_ma: float
    temperature_c: float
    voltage_v: float
    moving: bool
    torque_enabled: bool
    hardware_errors: tuple[str, ...]
    alert: bool
    bus_watchdog_expired: bool
    """The servo's Bus Watchdog fired (address 98 reads -1): it stopped, and refuses goals until
    ``clear_bus_watchdog()``."""
    realtime_tick_ms: int
    """The servo's own millisecond clock (Realtime Tick, address 120; wraps at 32767)."""
    gripping: bool
    """Stalled short of the goal with the current near the goal current, and not where the
    fingers meet: an object is held."""
    closed_empty: bool
    """Stalled where the fingers meet: closed on nothing."""


class Jaw(Protocol):
    """What the decode needs of the driver's configuration (``GripperDriver``'s attributes)."""

    center_ticks: int
    open_rad: float
    closed_rad: float
    fingers_meet_rad: float
    grip_current_fraction: float
    grip_position_error_rad: float


def decode_state(values: tuple[Any, ...], current_unit_ma: float, jaw: Jaw, stamp_s: float,
                 alert: bool) -> GripperState:
    """A :class:`GripperState` from the items' values (``StateLayout.unpack``) for ``jaw`` (its
    centre, the sides it opens and closes to, where its fingers meet, what counts as a grip);
    ``alert``: the status packet's alert bit."""
    (torque_b, hw, watchdog, goal_current_u, goal_ticks, tick, moving_b, current_u, velocity_u,
     position_ticks, voltage_u, temperature) = values
    center = jaw.center_ticks
    position = (position_ticks - center) * RAD_PER_TICK
    goal = (goal_ticks - center) * RAD_PER_TICK
    current = current_u * current_unit_ma
    goal_current = goal_current_u * current_unit_ma
    torque = bool(torque_b)
    err = jaw.grip_position_error_rad
    stalled = (torque and goal_current > 0
               and abs(current) >= jaw.grip_current_fraction * goal_current
               and abs(goal - position) > err)
    opening = 1.0 if jaw.open_rad >= jaw.closed_rad else -1.0
    empty = (position - jaw.fingers_meet_rad) * opening <= err
    return GripperState(
        stamp_s=stamp_s, position_rad=position,
        velocity_rad_s=velocity_u * PROFILE_VELOCITY_RPM_PER_UNIT * 2 * math.pi / 60.0,
        current_ma=current, goal_position_rad=goal, goal_current_ma=goal_current,
        temperature_c=float(temperature), voltage_v=voltage_u * VOLTAGE_V_PER_UNIT,
        moving=bool(moving_b), torque_enabled=torque, hardware_errors=_HW_NAMES[hw],
        alert=alert or hw != 0, bus_watchdog_expired=watchdog == BUS_WATCHDOG_ERROR,
        realtime_tick_ms=tick, gripping=stalled and not empty, closed_empty=stalled and empty)


__all__ = [
    "FULL_LAYOUT",
    "GripperState",
    "GripperStats",
    "Jaw",
    "StateLayout",
    "block_layout",
    "decode_state",
    "indirect_addresses",
]
