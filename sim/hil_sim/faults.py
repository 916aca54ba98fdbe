"""Fault injection for any serial port or CAN bus: deterministic, seeded, switchable at run time.

Three pieces:

* ``SerialFaultInjector`` filters a byte stream (``bytes -> bytes``). Each ``SerialFault`` kind
  is switched on and off while running, optionally for a time window; time comes from an
  explicit ``now`` argument or an injected ``clock`` (the lock-step simulator's ``now``), never
  from the wall clock. Install one on ``SimLink.tx_filter`` (host->board) and/or
  ``SimLink.rx_filter`` (board->host), or wrap any transport's read/write with it.
* ``FaultyBus`` wraps any python-can bus and is itself a ``can.BusABC``: loss, delay,
  duplication, reordering and (optional) corruption in either direction, bus-off, and silencing
  of arbitration IDs (a device that stops talking). It counts what it did in ``stats``.
* ``FaultSpec`` and ``SERIAL_FAULTS``: the lift faults ``yor faults`` runs, each with
  ``apply(sim, now)`` and ``clear(sim, now)`` against a ``hil_sim.lockstep.LiftLockstep``.

Randomness: every injector owns a ``random.Random`` seeded from its ``seed``; the same seed and
the same input give the same output. A ``FaultyBus`` uses one generator per direction, so the
frames sent do not change what happens to the frames received.
"""

from __future__ import annotations

import copy
import enum
import heapq
import itertools
import math
import random
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

import can

if TYPE_CHECKING:
    from hil_sim.lockstep import LiftLockstep


# =================================================================================================
# Serial
# =================================================================================================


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


_PARAM_NAMES = frozenset(f.name for f in fields(SerialFaultParams))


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
        bad = set(rates) - _PARAM_NAMES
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


# =================================================================================================
# CAN
# =================================================================================================


@dataclass
class CanFaults:
    """Faults applied to frames going one way through a ``FaultyBus`` (all off by default).

    Probabilities are per frame. ``delay_s`` (+ uniform ``jitter_s``) holds every frame back;
    a delayed frame is delivered by the first ``send``/``recv``/``poll`` at or after its time.
    ``reorder_prob`` holds a frame back until the next frame has passed (adjacent swap); a held
    frame with no successor is released after ``reorder_hold_s``. ``corrupt_prob`` flips one bit
    of the data: CAN's own 15-bit CRC would reject real bit errors on the wire, so this models a
    controller/driver bug or a frame altered above the CRC (gateway, firmware); keep it 0 for wire
    faults.
    """

    loss_prob: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    duplicate_prob: float = 0.0
    reorder_prob: float = 0.0
    reorder_hold_s: float = 0.1
    corrupt_prob: float = 0.0

    def validate(self) -> None:
        for name in ("loss_prob", "duplicate_prob", "reorder_prob", "corrupt_prob"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"{name} must be a probability in [0, 1], got {v!r}")
        for name in ("delay_s", "jitter_s", "reorder_hold_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {v!r}")

    @property
    def any(self) -> bool:
        return (self.loss_prob > 0 or self.delay_s > 0 or self.jitter_s > 0
                or self.duplicate_prob > 0 or self.reorder_prob > 0 or self.corrupt_prob > 0)


@dataclass
class CanDirectionStats:
    frames_in: int = 0  # frames offered to this direction (sent by the user / read from inner)
    delivered: int = 0  # frames handed on (to the inner bus / to the caller)
    lost: int = 0
    delayed: int = 0
    duplicated: int = 0
    reordered: int = 0
    corrupted: int = 0
    silenced: int = 0  # rx only: frames of a silenced ID
    bus_off_dropped: int = 0  # frames discarded because the bus was off


@dataclass
class CanFaultStats:
    tx: CanDirectionStats = field(default_factory=CanDirectionStats)
    rx: CanDirectionStats = field(default_factory=CanDirectionStats)
    bus_off_send_errors: int = 0  # send() calls refused with CanOperationError while bus-off


@dataclass(frozen=True)
class Silence:
    """Frames with ``arbitration_id & mask == can_id & mask`` (and, if given, that ID type)."""

    can_id: int
    mask: int = 0x1FFFFFFF
    extended: bool | None = None

    def matches(self, msg: can.Message) -> bool:
        if self.extended is not None and msg.is_extended_id != self.extended:
            return False
        return (msg.arbitration_id ^ self.can_id) & self.mask == 0


class _Pipe:
    """One direction's fault pipeline: a seeded RNG, a due-time queue and a held (reordered) frame.

    Every frame draws the same four random numbers whatever is enabled, so switching one fault
    does not change the random sequence seen by the others.
    """

    def __init__(self, rng: random.Random, stats: CanDirectionStats) -> None:
        self.rng = rng
        self.stats = stats
        self.queue: list[tuple[float, int, can.Message]] = []
        self.held: tuple[float, can.Message] | None = None
        self._order = itertools.count()

    def offer(self, msg: can.Message, faults: CanFaults, now: float) -> None:
        st = self.stats
        st.frames_in += 1
        rng = self.rng
        u_loss, u_corrupt, u_dup, u_reorder = (rng.random(), rng.random(), rng.random(),
                                               rng.random())
        u_bit, u_jitter = rng.random(), rng.random()
        if u_loss < faults.loss_prob:
            st.lost += 1
            return
        msg = copy.deepcopy(msg)
        if u_corrupt < faults.corrupt_prob and msg.dlc > 0 and len(msg.data) > 0:
            bit = int(u_bit * len(msg.data) * 8)
            msg.data[bit // 8] ^= 1 << (bit % 8)
            st.corrupted += 1
        copies = [msg]
        if u_dup < faults.duplicate_prob:
            copies.append(copy.deepcopy(msg))
            st.duplicated += 1
        delay = faults.delay_s + faults.jitter_s * u_jitter
        if delay > 0:
            st.delayed += 1
        due = now + delay
        if self.held is None and u_reorder < faults.reorder_prob:
            self.held = (now, copies[0])
            st.reordered += 1
            for m in copies[1:]:
                self._push(due, m)
            return
        for m in copies:
            self._push(due, m)
        if self.held is not None:
            _t, held = self.held
            self.held = None
            self._push(due, held)  # same due time, later order: after the frame that passed it

    def _push(self, due: float, msg: can.Message) -> None:
        heapq.heappush(self.queue, (due, next(self._order), msg))

    def release_held(self, now: float, hold_s: float, force: bool = False) -> None:
        if self.held is not None and (force or now - self.held[0] >= hold_s):
            t, msg = self.held
            self.held = None
            self._push(max(now, t), msg)

    def pop_due(self, now: float) -> can.Message | None:
        if self.queue and self.queue[0][0] <= now:
            return heapq.heappop(self.queue)[2]
        return None

    def next_due(self, hold_s: float) -> float | None:
        """When the next frame falls due (a held frame's release included), or None."""
        due = [self.queue[0][0]] if self.queue else []
        if self.held is not None:
            due.append(self.held[0] + hold_s)
        return min(due) if due else None

    def discard(self) -> int:
        n = len(self.queue) + (self.held is not None)
        self.queue.clear()
        self.held = None
        return n


class FaultyBus(can.BusABC):
    """A python-can bus wrapped with faults; used exactly like the bus it wraps.

    ``FaultyBus(can.Bus(interface="virtual", channel="swerve"), tx=CanFaults(loss_prob=0.1))``.
    ``tx`` applies to frames this bus sends, ``rx`` to frames it receives; their fields,
    ``bus_off`` and the silenced IDs may be changed at any time (``clear()`` turns everything
    off). With no fault configured and nothing pending, frames go straight through. Delayed and
    reordered frames wait in this object and go out on the first ``send``, ``recv`` or ``poll``
    at or after their due time on ``clock`` (inject the simulator's clock; the default is
    ``time.monotonic``, which is only read, never slept on).

    Bus-off: ``send`` raises ``can.CanOperationError`` and frames waiting to go out are lost (a
    controller discards its transmit buffers); ``recv`` returns nothing (frames arriving in the
    meantime are discarded) but never raises, so a ``can.Notifier`` thread survives it. Its
    ``state`` then reads ``BusState.ERROR`` (python-can has no bus-off state).

    Filters set on this bus are passed to the wrapped bus (so hardware filtering still works);
    ``shutdown()`` shuts the wrapped bus down too unless ``own_inner=False``.
    """

    def __init__(self, inner: can.BusABC, *, tx: CanFaults | None = None,
                 rx: CanFaults | None = None, seed: int | str = 0,
                 clock: Callable[[], float] = time.monotonic,
                 silenced: Iterable[Silence] = (), own_inner: bool = True,
                 can_filters: can.typechecking.CanFilters | None = None,
                 **kwargs: object) -> None:
        self.inner = inner  # before super().__init__: it applies the filters to the inner bus
        self.tx = tx if tx is not None else CanFaults()
        self.rx = rx if rx is not None else CanFaults()
        self.tx.validate()
        self.rx.validate()
        self.clock = clock
        self.own_inner = own_inner
        self.stats = CanFaultStats()
        self.silenced: set[Silence] = set(silenced)
        self._bus_off = False
        self._lock = threading.RLock()
        self._tx = _Pipe(random.Random(f"can-tx-{seed}"), self.stats.tx)
        self._rx = _Pipe(random.Random(f"can-rx-{seed}"), self.stats.rx)
        self.channel_info = f"faulty({inner.channel_info})"
        self._can_protocol = inner.protocol
        super().__init__(channel=inner.channel_info, can_filters=can_filters,
                         **kwargs)

    # -- fault switches ----------------------------------------------------------------------------
    @property
    def bus_off(self) -> bool:
        return self._bus_off

    @bus_off.setter
    def bus_off(self, value: bool) -> None:
        with self._lock:
            if value and not self._bus_off:
                self.stats.tx.bus_off_dropped += self._tx.discard()
            self._bus_off = bool(value)

    def silence(self, can_id: int, mask: int = 0x1FFFFFFF,
                extended: bool | None = None) -> Silence:
        """Drop every received frame matching ``can_id``/``mask``: that device goes silent."""
        s = Silence(can_id, mask, extended)
        with self._lock:
            self.silenced.add(s)
        return s

    def unsilence(self, s: Silence | None = None) -> None:
        """Lift one silence (or all of them with no argument)."""
        with self._lock:
            if s is None:
                self.silenced.clear()
            else:
                self.silenced.discard(s)

    def clear(self) -> None:
        """All faults off (frames already delayed still arrive at their time; held ones now)."""
        with self._lock:
            for faults in (self.tx, self.rx):  # in place: references to bus.tx/rx stay valid
                for f in fields(CanFaults):
                    setattr(faults, f.name, f.default)
            self.silenced.clear()
            self._bus_off = False
            now = self.clock()
            self._tx.release_held(now, 0.0, force=True)
            self._rx.release_held(now, 0.0, force=True)

    @property
    def pending(self) -> tuple[int, int]:
        """Frames waiting in this object: (to send, to receive)."""
        with self._lock:
            return (len(self._tx.queue) + (self._tx.held is not None),
                    len(self._rx.queue) + (self._rx.held is not None))

    # -- BusABC ------------------------------------------------------------------------------------
    @property
    def state(self) -> can.BusState:
        return can.BusState.ERROR if self._bus_off else self.inner.state

    @state.setter
    def state(self, new_state: can.BusState) -> None:
        self.inner.state = new_state

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        self.inner.set_filters(filters)

    def poll(self) -> None:
        """Deliver whatever is due in the send direction (also done by every send and recv)."""
        with self._lock:
            self._flush_tx(self.clock())

    def _flush_tx(self, now: float) -> None:
        self._tx.release_held(now, self.tx.reorder_hold_s)
        while (msg := self._tx.pop_due(now)) is not None:
            self.inner.send(msg)
            self.stats.tx.delivered += 1

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        with self._lock:
            if self._bus_off:
                self.stats.bus_off_send_errors += 1
                raise can.CanOperationError("simulated bus-off: frame not sent")
            now = self.clock()
            self._flush_tx(now)
            faults = self.tx
            if not faults.any and not self._tx.queue and self._tx.held is None:
                self.stats.tx.frames_in += 1
                self.inner.send(msg, timeout)
                self.stats.tx.delivered += 1
                return
            self._tx.offer(msg, faults, now)
            self._flush_tx(now)

    def _take_rx(self, now: float) -> can.Message | None:
        self._rx.release_held(now, self.rx.reorder_hold_s)
        msg = self._rx.pop_due(now)
        if msg is not None:
            self.stats.rx.delivered += 1
        return msg

    def _inner_get(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """One frame from the wrapped bus: (frame passing its filters or None, anything arrived).

        Not ``inner.recv``: with software filtering, ``BusABC.recv(0)`` returns None as soon as
        the first queued frame fails the filters, even when matching frames are queued behind it.
        """
        inner = self.inner
        try:
            msg, filtered = inner._recv_internal(timeout)
        except NotImplementedError:  # a legacy interface that only overrides recv()
            got = inner.recv(timeout)
            return got, got is not None
        if msg is None:
            return None, False
        if filtered or inner._matches_filters(msg):
            return msg, True
        return None, True

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        # already_filtered=True: the inner bus's filters (ours, passed on) were applied.
        with self._lock:
            now = self.clock()
            self._flush_tx(now)
            if not self._bus_off:
                msg = self._take_rx(now)
                if msg is not None:
                    return msg, True
            wait = timeout
            due = None if self._bus_off else self._rx.next_due(self.rx.reorder_hold_s)
            if due is not None:
                left = max(0.0, due - now)
                wait = left if wait is None else min(wait, left)
        while True:
            raw, arrived = self._inner_get(wait)
            if not arrived:
                return None, True
            wait = 0.0  # after the first frame, only take what is already queued
            with self._lock:
                if raw is None:
                    continue
                now = self.clock()
                if self._bus_off:
                    self.stats.rx.bus_off_dropped += 1
                    continue
                if any(s.matches(raw) for s in self.silenced):
                    self.stats.rx.frames_in += 1
                    self.stats.rx.silenced += 1
                    continue
                if not self.rx.any and not self._rx.queue and self._rx.held is None:
                    self.stats.rx.frames_in += 1
                    self.stats.rx.delivered += 1
                    return raw, True
                self._rx.offer(raw, self.rx, now)
                msg = self._take_rx(now)
                if msg is not None:
                    return msg, True

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()
        if self.own_inner:
            self.inner.shutdown()


# =================================================================================================
# Declarative lift faults, for ``yor faults``
# =================================================================================================

TX_TARGET = "lift.tx"  # host -> board bytes
RX_TARGET = "lift.rx"  # board -> host bytes
BOTH_TARGET = "lift.both"  # both directions of the serial line
LINK_TARGET = "lift.link"  # the USB cable
BOARD_TARGET = "lift.board"  # the Pico
PLANT_TARGET = "lift.plant"  # the mechanism (encoder)
HOST_TARGET = "lift.host"  # the host process

_SERIAL_KINDS = frozenset(k.value for k in SerialFault)
_ONE_SHOT_KINDS = frozenset({"reset", "glitch"})
_KINDS = _SERIAL_KINDS | _ONE_SHOT_KINDS | {"unplug", "freeze", "host_killed"}
_TARGETS = {TX_TARGET, RX_TARGET, BOTH_TARGET, LINK_TARGET, BOARD_TARGET, PLANT_TARGET,
            HOST_TARGET}


def serial_injectors(sim: LiftLockstep, seed: int = 0) -> tuple[SerialFaultInjector,
                                                                 SerialFaultInjector]:
    """The (host->board, board->host) injectors on ``sim.link``, installed if not there yet.

    Installed injectors are clean (nothing enabled) and read time from ``sim.now``; the board->
    host one is seeded ``seed + 1`` so the two directions draw independent random numbers.
    """
    link = sim.link
    if not isinstance(link.tx_filter, SerialFaultInjector):
        link.tx_filter = SerialFaultInjector(seed, clock=sim.now)
    if not isinstance(link.rx_filter, SerialFaultInjector):
        link.rx_filter = SerialFaultInjector(seed + 1, clock=sim.now)
    assert isinstance(link.tx_filter, SerialFaultInjector)
    assert isinstance(link.rx_filter, SerialFaultInjector)
    return link.tx_filter, link.rx_filter


@dataclass(frozen=True)
class FaultSpec:
    """One lift fault: ``kind`` done to ``target`` with ``params``; start/stop on a LiftLockstep.

    Kinds: the ``SerialFault`` values (params: ``SerialFaultParams`` fields; target lift.tx,
    lift.rx or lift.both), ``unplug`` (lift.link), ``freeze`` (lift.rx: frozen telemetry),
    ``reset`` (lift.board, one shot), ``glitch`` (lift.plant, one shot, params ``counts``),
    ``host_killed`` (lift.host). One-shot faults happen at ``apply``; their ``clear`` does nothing
    (a reset board stays reset, lost encoder counts stay lost).
    """

    name: str
    kind: str
    params: Mapping[str, Any] = field(default_factory=dict)
    target: str = BOTH_TARGET
    description: str = ""

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ValueError(f"fault {self.name}: unknown kind {self.kind!r}")
        if self.target not in _TARGETS:
            raise ValueError(f"fault {self.name}: unknown target {self.target!r}")
        if self.kind in _SERIAL_KINDS:
            bad = set(self.params) - _PARAM_NAMES
            if bad:
                raise ValueError(f"fault {self.name}: unknown parameter(s) {sorted(bad)}")
            if self.target not in (TX_TARGET, RX_TARGET, BOTH_TARGET):
                raise ValueError(f"fault {self.name}: a serial fault needs target lift.tx, "
                                 "lift.rx or lift.both")

    @property
    def one_shot(self) -> bool:
        return self.kind in _ONE_SHOT_KINDS

    def _injectors(self, sim: LiftLockstep) -> list[SerialFaultInjector]:
        tx, rx = serial_injectors(sim)
        return {TX_TARGET: [tx], RX_TARGET: [rx], BOTH_TARGET: [tx, rx]}[self.target]

    def apply(self, sim: LiftLockstep, now: float) -> None:
        """Start the fault at ``now`` (the simulator's time, ``sim.now()``)."""
        k = self.kind
        if k in _SERIAL_KINDS:
            for inj in self._injectors(sim):
                inj.enable(k, **self.params)
        elif k == "unplug":
            sim.link.unplugged = True
        elif k == "freeze":
            sim.link.freeze_rx = True
        elif k == "reset":
            sim.reset_board()
        elif k == "glitch":
            sim.plant.inject_glitch(int(self.params.get("counts", 200)))
        elif k == "host_killed":
            sim.host_alive = False  # a runner stops servicing the driver
            tx, _rx = serial_injectors(sim)
            tx.enable(SerialFault.STUCK)  # and nothing it writes gets through

    def clear(self, sim: LiftLockstep, now: float) -> None:
        """Stop the fault (no-op for one-shot kinds)."""
        k = self.kind
        if k in _SERIAL_KINDS:
            for inj in self._injectors(sim):
                inj.disable(k)
        elif k == "unplug":
            sim.link.unplugged = False
        elif k == "freeze":
            sim.link.freeze_rx = False
        elif k == "host_killed":
            sim.host_alive = True
            tx, _rx = serial_injectors(sim)
            tx.disable(SerialFault.STUCK)


SERIAL_FAULTS: tuple[FaultSpec, ...] = (
    FaultSpec("serial_garbage", SerialFault.GARBAGE.value,
              {"garbage_rate": 0.02, "garbage_max_len": 8}, BOTH_TARGET,
              "random bytes inserted into both directions (2 % per byte, bursts of 1..8)"),
    FaultSpec("serial_bit_flips", SerialFault.BIT_FLIP.value, {"bit_flip_prob": 0.002},
              BOTH_TARGET, "one bit flipped in 0.2 % of bytes, both directions"),
    FaultSpec("serial_truncation", SerialFault.TRUNCATE.value, {"truncate_prob": 0.1},
              BOTH_TARGET, "the tail of 10 % of writes lost, both directions"),
    FaultSpec("serial_byte_drop", SerialFault.DROP.value, {"drop_prob": 0.005}, BOTH_TARGET,
              "0.5 % of bytes lost, both directions"),
    FaultSpec("disconnect", "unplug", {}, LINK_TARGET, "USB cable unplugged (port disappears)"),
    FaultSpec("silent_board", SerialFault.STUCK.value, {}, RX_TARGET,
              "the board's output never reaches the host"),
    FaultSpec("frozen_feedback", "freeze", {}, RX_TARGET,
              "the board repeats its last STATUS frame unchanged"),
    FaultSpec("pico_reset", "reset", {}, BOARD_TARGET,
              "the Pico resets (mid-move): firmware state lost, plant keeps its position"),
    FaultSpec("encoder_glitch", "glitch", {"counts": 200}, PLANT_TARGET,
              "200 encoder counts (10 mm) gained at once, permanently"),
    FaultSpec("host_killed", "host_killed", {}, HOST_TARGET,
              "the host process dies: nothing more is sent to the board"),
)

SERIAL_FAULTS_BY_NAME: dict[str, FaultSpec] = {f.name: f for f in SERIAL_FAULTS}


def clear_all(sim: LiftLockstep, now: float) -> None:
    """Every non-one-shot lift fault off, and every serial injector on the link cleared."""
    for spec in SERIAL_FAULTS:
        spec.clear(sim, now)
    for filt in (sim.link.tx_filter, sim.link.rx_filter):
        if isinstance(filt, SerialFaultInjector):
            filt.clear()
