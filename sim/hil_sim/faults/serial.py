"""Faults on a byte stream (any serial port): deterministic, seeded, switchable at run time.

``SerialFaultInjector`` filters a byte stream (``bytes -> bytes``). Each ``SerialFault`` kind is
switched on and off while running, optionally for a time window; time comes from an explicit
``now`` argument or an injected ``clock`` (the lock-step simulator's ``now``), never from the
wall clock. Install one on ``SimLink.tx_filter`` (host->board) and/or ``SimLink.rx_filter``
(board->host), or wrap any transport's read/write with it.

Randomness: every injector owns a ``random.Random`` seeded from its ``seed``; the same seed and
the same input give the same output.
"""

from __future__ import annotations

import enum
import math
import random
from collections.abc import Callable
from dataclasses import dataclass, fields


class SerialFault(enum.Enum):
    """What a ``SerialFaultInjector`` can do to a byte stream."""

    GARBAGE = "garbage"  # random bytes inserted at a rate per byte of traffic
    BIT_FLIP = "bit_flip"  # one bit flipped in a byte, with a probability per byte
    TRUNCATE = "truncate"  # the tail of a write dropped, with a probability per write
    DROP = "drop"  # single bytes dropped, with a probability per byte
    STUCK = "stuck"  # a silent line: everything dropped
    DUPLICATE = "duplicate"  # a write delivered twice, with a probability per write


@dataclass
class SerialFaultParams:
    """Rates of the serial faults (each used only while its kind is enabled)."""

    garbage_rate: float = 0.01  # probability, per input byte, that a garbage burst follows it
    garbage_max_len: int = 8  # a burst is 1..garbage_max_len uniformly random bytes (0x00 too)
    bit_flip_prob: float = 0.001  # per byte
    truncate_prob: float = 0.1  # per write; keeps a uniformly random prefix of 0..len-1 bytes
    drop_prob: float = 0.01  # per byte
    duplicate_prob: float = 0.1  # per write

    def validate(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "garbage_max_len":
                if not (isinstance(v, int) and v >= 1):
                    raise ValueError(f"garbage_max_len must be an int >= 1, got {v!r}")
            elif not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"{f.name} must be a probability in [0, 1], got {v!r}")


PARAM_NAMES = frozenset(f.name for f in fields(SerialFaultParams))
"""The rate names ``SerialFaultInjector.enable`` and ``FaultSpec`` params accept."""


@dataclass
class SerialFaultStats:
    """What a ``SerialFaultInjector`` did, in bytes and writes."""

    writes: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    garbage_bytes: int = 0
    garbage_bursts: int = 0
    flipped_bits: int = 0
    truncated_writes: int = 0
    truncated_bytes: int = 0
    dropped_bytes: int = 0
    stuck_bytes: int = 0
    duplicated_writes: int = 0


@dataclass
class _Window:
    start_s: float = -math.inf
    until_s: float = math.inf

    def covers(self, now: float | None) -> bool:
        if now is None:
            return self.start_s == -math.inf and self.until_s == math.inf
        return self.start_s <= now < self.until_s


class SerialFaultInjector:
    """A seeded filter over a byte stream; call it with each write (``inj(data)``).

    ``enable(kind, start_s=..., until_s=..., **rates)`` switches a fault on (for a window of time
    if given: active while ``start_s <= now < until_s``); ``disable(kind)`` / ``clear()`` switch
    off. With nothing enabled the output equals the input. Time is ``filter(data, now)``'s
    ``now`` or else ``clock()``; a windowed fault with no time available stays inactive.

    Order within one write: stuck (drops all) -> truncate -> drop -> bit flip -> garbage ->
    duplicate (the already-damaged write is repeated).
    """

    def __init__(self, seed: int | str = 0, params: SerialFaultParams | None = None,
                 clock: Callable[[], float] | None = None) -> None:
        self.seed = seed
        self.params = params if params is not None else SerialFaultParams()
        self.params.validate()
        self.clock = clock
        self.stats = SerialFaultStats()
        self._rng = random.Random(f"serial-{seed}")
        self._enabled: dict[SerialFault, _Window] = {}

    # -- switching -------------------------------------------------------------------------------
    def enable(self, kind: SerialFault | str, *, start_s: float | None = None,
               until_s: float | None = None, **rates: float) -> None:
        """Switch ``kind`` on (optionally only in a time window); keyword rates update params."""
        kind = SerialFault(kind)
        bad = set(rates) - PARAM_NAMES
        if bad:
            raise ValueError(f"unknown serial fault parameter(s): {sorted(bad)}")
        for name, value in rates.items():
            setattr(self.params, name, value)
        self.params.validate()
        self._enabled[kind] = _Window(-math.inf if start_s is None else start_s,
                                      math.inf if until_s is None else until_s)

    def disable(self, kind: SerialFault | str) -> None:
        self._enabled.pop(SerialFault(kind), None)

    def clear(self) -> None:
        """Every fault off: the stream passes unchanged from the next write on."""
        self._enabled.clear()

    @property
    def enabled(self) -> frozenset[SerialFault]:
        """Kinds switched on (whether or not their time window covers now)."""
        return frozenset(self._enabled)

    def active(self, now: float | None = None) -> frozenset[SerialFault]:
        """Kinds that act on a write made at ``now`` (default: the clock, if any)."""
        if now is None and self.clock is not None:
            now = self.clock()
        return frozenset(k for k, w in self._enabled.items() if w.covers(now))

    # -- filtering -------------------------------------------------------------------------------
    def __call__(self, data: bytes) -> bytes:
        return self.filter(data)

    def filter(self, data: bytes, now: float | None = None) -> bytes:
        st = self.stats
        st.writes += 1
        st.bytes_in += len(data)
        active = self.active(now) if self._enabled else frozenset()
        if not active or not data:
            st.bytes_out += len(data)
            return bytes(data)
        if SerialFault.STUCK in active:
            st.stuck_bytes += len(data)
            return b""
        p = self.params
        rng = self._rng
        out = bytearray(data)
        if SerialFault.TRUNCATE in active and rng.random() < p.truncate_prob:
            keep = rng.randrange(len(out))
            st.truncated_writes += 1
            st.truncated_bytes += len(out) - keep
            del out[keep:]
        if SerialFault.DROP in active:
            kept = bytearray(b for b in out if rng.random() >= p.drop_prob)
            st.dropped_bytes += len(out) - len(kept)
            out = kept
        if SerialFault.BIT_FLIP in active:
            for i in range(len(out)):
                if rng.random() < p.bit_flip_prob:
                    out[i] ^= 1 << rng.randrange(8)
                    st.flipped_bits += 1
        if SerialFault.GARBAGE in active:
            noisy = bytearray()
            for b in out:
                noisy.append(b)
                if rng.random() < p.garbage_rate:
                    n = rng.randint(1, p.garbage_max_len)
                    noisy.extend(rng.randbytes(n))
                    st.garbage_bursts += 1
                    st.garbage_bytes += n
            out = noisy
        if SerialFault.DUPLICATE in active and rng.random() < p.duplicate_prob:
            st.duplicated_writes += 1
            out = out + out
        st.bytes_out += len(out)
        return bytes(out)



__all__ = ["PARAM_NAMES", "SerialFault", "SerialFaultInjector", "SerialFaultParams",
           "SerialFaultStats"]
