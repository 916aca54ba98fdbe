"""What every PiPER encoder and decoder shares: scales, field ranges, layouts, checks, clamps.

Multi-byte fields are big-endian, signed fields two's complement. An encoder clamps each value
to its field's range *before* encoding and reports each clamp as a
:class:`~yor_host.core.changes.Change` whose ``limit`` names the range and its unit; NaN and
infinity are refused (:class:`PiperFrameError` naming the joint and field), never clamped.
Every encoder returns an :class:`Encoded` ``(arb_id, data, clamps)``.
"""

from __future__ import annotations

import math
import struct
from typing import Final, NamedTuple

import can

from yor_host.core.changes import Change
from yor_host.core.errors import ProtocolError
from yor_host.hal.piper_frames.ids import DLC, N_JOINTS

# -- scales ------------------------------------------------------------------------------------
MDEG_PER_RAD: Final[float] = 180_000.0 / math.pi
JOINT_SCALE_RAD: Final[float] = math.pi / 180_000.0  # one count of 0.001 deg
SPEED_SCALE: Final[float] = 0.001  # rad/s per count (high-speed feedback)
CURRENT_SCALE: Final[float] = 0.001  # A per count
VOLTAGE_SCALE: Final[float] = 0.1  # V per count (low-speed feedback)
GRIPPER_WIDTH_SCALE: Final[float] = 1e-6  # m per count (0.001 mm)
GRIPPER_EFFORT_SCALE: Final[float] = 0.001  # N*m per count
GRIPPER_EFFORT_RANGE: Final[tuple[float, float]] = (0.0, 5.0)  # SDK: 0..5000 counts
# High-speed feedback position: the SDK documents an int32 "in rad" with no scale; the project
# reads it as 0.001 rad [unconfirmed on a real arm]. Joint angles come from 0x2A5..0x2A7.
HIGH_SPEED_POSITION_SCALE: Final[float] = 0.001

INT8: Final[tuple[int, int]] = (-(1 << 7), (1 << 7) - 1)
INT16: Final[tuple[int, int]] = (-(1 << 15), (1 << 15) - 1)
UINT16: Final[tuple[int, int]] = (0, (1 << 16) - 1)
INT32: Final[tuple[int, int]] = (-(1 << 31), (1 << 31) - 1)

# Precompiled layouts of the 8-byte frames (struct.Struct skips the format cache per call).
JOINT_PAIR_LAYOUT: Final[struct.Struct] = struct.Struct(">ii")  # joint targets / feedback, mdeg
HIGH_SPEED_LAYOUT: Final[struct.Struct] = struct.Struct(">hhi")  # speed, current, position raw
LOW_SPEED_LAYOUT: Final[struct.Struct] = struct.Struct(">HhbBH")  # low-speed feedback
GRIPPER_COMMAND_LAYOUT: Final[struct.Struct] = struct.Struct(">iHBB")  # gripper command
GRIPPER_FEEDBACK_LAYOUT: Final[struct.Struct] = struct.Struct(">ihBB")  # gripper feedback


class PiperFrameError(ProtocolError):
    """A value that cannot be encoded (NaN, infinity, bad joint or motor number, bad length).

    For a refused value, ``joint`` (1..6 or None), ``field`` and ``value`` say which one."""

    def __init__(self, message: str, *, joint: int | None = None, field: str | None = None,
                 value: object = None) -> None:
        super().__init__(message)
        self.joint = joint
        self.field = field
        self.value = value


class Encoded(NamedTuple):
    """An encoded frame: unpacks as ``arb_id, data, clamps``."""

    arb_id: int
    data: bytes
    clamps: list[Change]

    def message(self) -> can.Message:
        return to_message(self.arb_id, self.data)


def to_message(arb_id: int, data: bytes) -> can.Message:
    """A standard-ID, DLC-8 ``can.Message``."""
    return can.Message(arbitration_id=arb_id, data=data, is_extended_id=False, dlc=DLC)


def _number(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def range_text(lo: float, hi: float, unit: str = "") -> str:
    """A clamp's ``limit``: ``"range -8..8 N*m"`` (integer fields in full)."""
    text = f"range {_number(lo)}..{_number(hi)}"
    return f"{text} {unit}" if unit else text


def finite(value: float, fld: str, joint: int | None) -> float:
    """``value`` as a float; PiperFrameError naming the joint and field if it is not a finite
    number."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        where = f"joint {joint} " if joint is not None else ""
        raise PiperFrameError(f"PiPER {where}{fld}: {value!r} is not a number", joint=joint,
                              field=fld, value=value) from exc
    if not math.isfinite(v):
        where = f"joint {joint} " if joint is not None else ""
        raise PiperFrameError(f"PiPER {where}{fld}: {v} refused (not finite); nothing sent",
                              joint=joint, field=fld, value=value)
    return v


def clamp(value: float, lo: float, hi: float, fld: str, joint: int | None,
          clamps: list[Change], unit: str) -> float:
    """A finite ``value`` saturated to lo..hi [``unit``]; a change is appended to ``clamps``."""
    v = finite(value, fld, joint)
    if v < lo or v > hi:
        sent = min(max(v, lo), hi)
        clamps.append(Change(fld, v, sent, range_text(lo, hi, unit), joint))
        return sent
    return v


def clamp_int(value: int, lo: int, hi: int, fld: str, joint: int | None,
              clamps: list[Change], unit: str) -> int:
    """An integer field's ``value`` saturated to lo..hi; a change is appended to ``clamps``."""
    if value < lo or value > hi:
        sent = min(max(value, lo), hi)
        clamps.append(Change(fld, float(value), float(sent), range_text(lo, hi, unit), joint))
        return sent
    return value


def counts(value: float, scale: float, lo: int, hi: int, fld: str, raw_fld: str,
           joint: int | None, clamps: list[Change], unit: str) -> int:
    """The field's integer for an SI ``value`` (checked finite as ``fld``): ``value / scale``
    rounded to nearest and saturated to lo..hi as ``raw_fld`` (counts of ``unit``)."""
    return clamp_int(round(finite(value, fld, joint) / scale), lo, hi, raw_fld, joint, clamps,
                     unit)


def joint_number(joint: int) -> int:
    """``joint`` if it is a joint number 1..6; PiperFrameError otherwise."""
    if isinstance(joint, bool) or not isinstance(joint, int) or not 1 <= joint <= N_JOINTS:
        raise PiperFrameError(f"PiPER joint number {joint!r} out of range 1..{N_JOINTS}")
    return joint


def length_error(arb_id: int, data: bytes | bytearray) -> PiperFrameError:
    """The error for a frame whose data is not 8 bytes long, naming the frame."""
    return PiperFrameError(f"PiPER frame {arb_id:#05x}: {len(data)} data bytes, expected 8")


def check_data(arb_id: int, data: bytes | bytearray) -> bytes:
    """``data`` as bytes if it is 8 long; PiperFrameError naming the frame otherwise."""
    if len(data) != DLC:
        raise length_error(arb_id, data)
    return bytes(data)


def check_byte(value: int, what: str) -> int:
    """``value`` if it fits a byte (0..255); PiperFrameError naming ``what`` otherwise."""
    if not 0 <= value <= 255:
        raise PiperFrameError(f"{what} {value!r} is not a byte")
    return value
