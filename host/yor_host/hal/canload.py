"""Classic CAN bus load: bits on the wire per frame (with exact bit stuffing) and per schedule.

A classic (CAN 2.0) data or remote frame is, in order: SOF (1 dominant bit); arbitration
(11-bit ID + RTR, or 11-bit base ID + SRR + IDE + 18-bit extension + RTR); control (IDE + r0
for 11-bit IDs, r1 + r0 for 29-bit IDs, then the 4-bit DLC); data (8·n bits, none in a remote
frame); CRC-15; then the unstuffed tail: CRC delimiter, ACK slot, ACK delimiter, 7-bit EOF and
the 3-bit intermission (IFS). Bit stuffing covers SOF..CRC: after five equal bits the
transmitter inserts one complementary bit, which itself counts towards the next run.

The worst case is the standard bound (Davis, Burns, Bril, Lukkien, "Controller Area Network
(CAN) schedulability analysis: refuted, revisited and revised", Real-Time Systems 35, 2007):
``8n + g + 13 + floor((g + 8n - 1) / 4)`` with g = 34 (11-bit) or 54 (29-bit) stuffable bits
besides the data, i.e. 135 bits for an 8-byte 11-bit frame and 160 for an 8-byte 29-bit one.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Final

from yor_host.core.errors import ProtocolError

CRC15_POLY: Final[int] = 0x4599  # x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1
TAIL_BITS: Final[int] = 1 + 1 + 1 + 7 + 3  # CRC delim, ACK slot, ACK delim, EOF, IFS
DEFAULT_BITRATE_BPS: Final[int] = 1_000_000
_STD_OVERHEAD: Final[int] = 34  # SOF 1 + ID 11 + RTR + IDE + r0 + DLC 4 + CRC 15
_EXT_OVERHEAD: Final[int] = 54  # SOF 1 + ID 11 + SRR + IDE + ID 18 + RTR + r1 + r0 + DLC 4 + CRC 15


class CanLoadError(ProtocolError):
    """An impossible frame (ID too wide, more than 8 bytes) or schedule entry: a frame classic
    CAN cannot carry, or a rate or bitrate no bus has."""


def crc15(bits: Sequence[int]) -> int:
    """CAN's CRC-15 over a sequence of bits (0 = dominant), initial value 0."""
    crc = 0
    for bit in bits:
        feedback = bit ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= CRC15_POLY
    return crc


def _bits(value: int, width: int) -> list[int]:
    return [(value >> i) & 1 for i in range(width - 1, -1, -1)]


def frame_bit_sequence(
    arb_id: int, data: bytes, extended: bool, rtr: bool = False, dlc: int | None = None
) -> list[int]:
    """The unstuffed bits SOF..CRC of a frame, MSB first per field (0 = dominant)."""
    n = len(data) if dlc is None else dlc
    if not 0 <= n <= 8 or len(data) > 8:
        raise CanLoadError(f"classic CAN carries 0..8 bytes, got {len(data)} (DLC {n})")
    if rtr and data:
        raise CanLoadError("a remote frame carries no data bytes (give its DLC instead)")
    if not rtr and dlc is not None and dlc != len(data):
        raise CanLoadError(f"DLC {dlc} differs from the {len(data)} data bytes")
    rtr_bit = 1 if rtr else 0
    if extended:
        if not 0 <= arb_id < (1 << 29):
            raise CanLoadError(f"29-bit ID out of range: {arb_id:#x}")
        head = [0, *_bits(arb_id >> 18, 11), 1, 1, *_bits(arb_id & 0x3FFFF, 18), rtr_bit, 0, 0]
    else:
        if not 0 <= arb_id < (1 << 11):
            raise CanLoadError(f"11-bit ID out of range: {arb_id:#x}")
        head = [0, *_bits(arb_id, 11), rtr_bit, 0, 0]
    seq = head + _bits(n, 4)
    for byte in data:
        seq += _bits(byte, 8)
    return seq + _bits(crc15(seq), 15)


def stuff_bit_count(bits: Sequence[int]) -> int:
    """Stuff bits a transmitter inserts into ``bits`` (one after every run of five equal bits)."""
    count = 0
    last = -1
    run = 0
    for bit in bits:
        if bit == last:
            run += 1
        else:
            last, run = bit, 1
        if run == 5:
            count += 1
            last, run = 1 - bit, 1  # the stuff bit starts the next run
    return count


def frame_bits(arb_id: int, data: bytes, extended: bool, rtr: bool = False) -> int:
    """Exact bits on the wire for this frame, stuffing computed on its actual bits, IFS included.

    For a remote frame pass ``data`` of the requested length only to set the DLC: its bytes are
    not sent (``frame_bits(id, bytes(8), True, rtr=True)`` is an RTR with DLC 8).
    """
    seq = (
        frame_bit_sequence(arb_id, b"", extended, rtr=True, dlc=len(data))
        if rtr
        else frame_bit_sequence(arb_id, data, extended)
    )
    return len(seq) + stuff_bit_count(seq) + TAIL_BITS


def worst_case_bits(dlc: int, extended: bool, rtr: bool = False) -> int:
    """Worst-case bits of a frame with ``dlc`` data bytes (the standard bound, IFS included)."""
    if not 0 <= dlc <= 8:
        raise CanLoadError(f"classic CAN DLC is 0..8, got {dlc}")
    n = 0 if rtr else dlc
    g = _EXT_OVERHEAD if extended else _STD_OVERHEAD
    return 8 * n + g + TAIL_BITS + (g + 8 * n - 1) // 4


@dataclass(frozen=True)
class ScheduledFrame:
    """A frame sent ``rate_hz`` times a second; payload bytes → exact bits, a DLC → worst case."""

    arb_id: int
    payload: bytes | int
    extended: bool
    rate_hz: float
    rtr: bool = False
    label: str = ""

    @property
    def bits(self) -> int:
        if isinstance(self.payload, int):
            return worst_case_bits(self.payload, self.extended, self.rtr)
        return frame_bits(self.arb_id, self.payload, self.extended, self.rtr)

    @property
    def bits_per_s(self) -> float:
        return self.bits * self.rate_hz


ScheduleEntry = ScheduledFrame | tuple[int, bytes | int, bool, float]


def _entry(e: ScheduleEntry) -> ScheduledFrame:
    f = e if isinstance(e, ScheduledFrame) else ScheduledFrame(e[0], e[1], e[2], float(e[3]))
    if not f.rate_hz >= 0.0:  # also refuses NaN
        raise CanLoadError(f"rate must be >= 0 Hz, got {f.rate_hz} ({f.label or hex(f.arb_id)})")
    return f


@dataclass(frozen=True)
class BusLoad:
    """A schedule's share of a bus: ``fraction`` = bits per second / bitrate."""

    frames: tuple[ScheduledFrame, ...]
    bitrate_bps: float = DEFAULT_BITRATE_BPS

    @classmethod
    def of(
        cls, schedule: Iterable[ScheduleEntry], bitrate_bps: float = DEFAULT_BITRATE_BPS
    ) -> BusLoad:
        """From (arb_id, data or dlc, extended, rate_hz) tuples or ScheduledFrame entries."""
        if not bitrate_bps > 0:
            raise CanLoadError(f"bitrate must be > 0, got {bitrate_bps}")
        return cls(tuple(_entry(e) for e in schedule), float(bitrate_bps))

    @property
    def bits_per_s(self) -> float:
        return sum(f.bits_per_s for f in self.frames)

    @property
    def frames_per_s(self) -> float:
        return sum(f.rate_hz for f in self.frames)

    @property
    def fraction(self) -> float:
        return self.bits_per_s / self.bitrate_bps

    def by_label(self) -> dict[str, float]:
        """Bits per second grouped by label (unlabelled entries under their hex ID)."""
        out: dict[str, float] = {}
        for f in self.frames:
            key = f.label or f"{f.arb_id:#x}"
            out[key] = out.get(key, 0.0) + f.bits_per_s
        return out
