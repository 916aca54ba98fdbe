"""A tap on what the host writes to the lift's port: every frame decoded, timed and judged.

It wraps the driver's transport (so it sees exactly what the host sent, before any fault layer on
the line) and records each command frame with the simulated time and the supervisor's state at
that moment. ``check()`` lists the frames no safe host may send: motion while the supervisor is
not enabled, a velocity beyond the cap, or a velocity step away from rest beyond the acceleration
limit (steps toward rest are the lift's stop, which is immediate: the column is self-locking).
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, field

from yor_lift_fw import protocol

from yor_host.hal.lift import Transport

KINDS = {protocol.VELOCITY: "velocity", protocol.MOVE: "move", protocol.HOME: "home",
         protocol.STOP: "stop", protocol.CLEAR: "clear", protocol.HELLO: "hello",
         protocol.PARAMS: "params", protocol.STATUS_REQ: "status_req", protocol.MAINT: "maint"}
MOTION = ("velocity", "move", "home")


@dataclass
class SentFrame:
    t_s: float
    kind: str
    value: float  # m/s for velocity, travel in m for move, 0 otherwise
    state: str  # the supervisor's state for the lift when the frame was written


@dataclass
class PortTap:
    now: Callable[[], float]
    state: Callable[[], str]
    frames: list[SentFrame] = field(default_factory=list)
    keep: int = 100_000  # bounded: a soak keeps only the tail
    _reader: protocol.FrameReader = field(default_factory=protocol.FrameReader)
    _checked: int = 0
    _prev_v: float = 0.0
    _prev_t: float | None = None
    violations: list[str] = field(default_factory=list)

    def wrap(self, open_transport: Callable[[], Transport]) -> Callable[[], Transport]:
        def opener() -> Transport:
            return _Tapped(open_transport(), self)

        return opener

    def record(self, data: bytes) -> None:
        state = self.state()
        for t, _seq, payload in self._reader.feed(data):
            value = 0.0
            if t in (protocol.VELOCITY, protocol.MOVE):
                (raw,) = struct.unpack("<i", payload)
                value = raw / 1e6
            self.frames.append(SentFrame(self.now(), KINDS.get(t, hex(t)), value, state))
        if len(self.frames) > self.keep:
            drop = len(self.frames) - self.keep
            del self.frames[:drop]
            self._checked = max(0, self._checked - drop)

    def check(self, cap_mps: float, accel_mps2: float, period_s: float) -> list[str]:
        """Judge the frames written since the last check; returns (and keeps) the violations."""
        new: list[str] = []
        for f in self.frames[self._checked:]:
            if f.kind in MOTION and f.state != "enabled":
                new.append(f"{f.kind} sent while {f.state} at {f.t_s:.3f} s")
            if f.kind == "velocity":
                if abs(f.value) > cap_mps + 1e-6:
                    new.append(f"velocity {f.value:.4f} m/s above the cap at {f.t_s:.3f} s")
                gap = period_s if self._prev_t is None else f.t_s - self._prev_t
                if gap > 1.5 * period_s:
                    self._prev_v = 0.0  # a pause in the stream restarts from rest
                toward_rest = abs(f.value) <= abs(self._prev_v) and f.value * self._prev_v >= 0
                if not toward_rest and abs(f.value - self._prev_v) > accel_mps2 * period_s + 2e-6:
                    new.append(f"velocity step {self._prev_v:.4f} -> {f.value:.4f} m/s beyond "
                               f"the acceleration limit at {f.t_s:.3f} s")
                self._prev_v, self._prev_t = f.value, f.t_s
            elif f.kind in ("move", "home", "stop"):
                self._prev_v, self._prev_t = 0.0, f.t_s
        self._checked = len(self.frames)
        self.violations.extend(new)
        return new


class _Tapped:
    def __init__(self, inner: Transport, tap: PortTap) -> None:
        self._inner = inner
        self._tap = tap

    def read(self) -> bytes:
        return self._inner.read()

    def write(self, data: bytes) -> None:
        self._tap.record(data)
        self._inner.write(data)

    def close(self) -> None:
        self._inner.close()
