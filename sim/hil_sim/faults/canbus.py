"""Faults on a CAN bus: ``FaultyBus`` wraps any python-can bus and is itself a ``can.BusABC``.

Loss, delay, duplication, reordering and (optional) corruption in either direction, bus-off, and
silencing of arbitration IDs (a device that stops talking), all switchable at run time; it counts
what it did in ``stats``. Randomness: one ``random.Random`` per direction, seeded from ``seed``,
so the frames sent do not change what happens to the frames received, and the same seed and the
same input give the same output.
"""

from __future__ import annotations

import copy
import heapq
import itertools
import math
import random
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, fields, replace

import can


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

    def set_faults(self, tx: Mapping[str, float] | None = None,
                   rx: Mapping[str, float] | None = None) -> None:
        """Switch faults on by :class:`CanFaults` field name, per direction, in place (e.g.
        ``set_faults(tx={"loss_prob": 0.3}, rx={"delay_s": 0.05})``); other fields keep theirs."""
        known = {f.name for f in fields(CanFaults)}
        changes = ((self.tx, dict(tx or {})), (self.rx, dict(rx or {})))
        for faults, values in changes:  # everything checked before anything changes
            bad = set(values) - known
            if bad:
                raise ValueError(f"unknown CAN fault field(s): {sorted(bad)}")
            replace(faults, **values).validate()
        with self._lock:
            for faults, values in changes:
                for name, value in values.items():
                    setattr(faults, name, value)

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



__all__ = ["CanDirectionStats", "CanFaultStats", "CanFaults", "FaultyBus", "Silence"]
