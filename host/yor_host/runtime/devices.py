"""A CAN bus that may be missing at start or drop out, for the runtime's long-lived drivers.

:class:`ReconnectingBus` is a python-can bus over a bus URL (:func:`yor_host.hal.canbus.open_bus`)
that keeps trying to open it: a driver built once over it never sees the bus go away. While the
bus is down ``recv`` returns nothing and ``send`` raises ``can.CanError`` (the drivers count it),
so their feedback goes stale and the supervisor stops and latches the subsystem as for any
silent device. Opening happens on a thread of its own: python-can's socketcand client retries a
refused connection for 10 s, which must never stall a control loop.

A bus counts as lost when a receive or send fails, or when nothing arrived for ``silence_s``
while its reader kept reading (a socketcand server that went away leaves python-can's client
reading nothing, not failing; every device on the robot's buses streams status at 100 Hz or
more, so a second of silence is a lost link). Silence is only counted while the bus is read:
a loop that has not started yet, or paused longer than ``silence_s``, starts a new window on
its next read instead of finding the bus "silent". It is then closed and reopened every
``retry_s``.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import can

from yor_host.core.errors import YorError
from yor_host.hal.canbus import BusOpenError, open_bus, parse_bus_url, recv_each

log = logging.getLogger(__name__)


def open_bus_quick(url: str) -> can.BusABC:
    """:func:`open_bus`, but a socketcand server that is not listening fails at once (a 0.2 s
    TCP probe) instead of python-can's 10 s of retries."""
    spec = parse_bus_url(url)
    if spec.interface == "socketcand" and spec.host is not None and spec.port is not None:
        try:
            with socket.create_connection((spec.host, spec.port), timeout=0.2):
                pass
        except OSError as e:
            raise BusOpenError(f"cannot open CAN bus {url!r}: no socketcand server ({e})") from e
    return open_bus(url)


class ReconnectingBus(can.BusABC):
    """See the module docstring. ``connected``, ``connects``, ``drops`` and ``last_error`` say
    how it is going; ``opener`` (default :func:`open_bus_quick`) opens the URL."""

    def __init__(self, url: str, *, retry_s: float = 0.5, silence_s: float = 1.0,
                 opener: Callable[[str], can.BusABC] = open_bus_quick,
                 clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(channel=url)
        self.url = url
        self.channel_info = f"reconnecting {url}"
        self.retry_s = retry_s
        self.silence_s = silence_s
        self._opener = opener
        self._clock = clock
        self._inner: can.BusABC | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._last_rx = clock()
        self._last_read = float("-inf")
        self.connects = 0
        self.drops = 0
        self.last_error = "not opened yet"
        self._thread = threading.Thread(target=self._keeper, name=f"bus {url}", daemon=True)
        self._thread.start()

    @property
    def connected(self) -> bool:
        return self._inner is not None

    def wait_connected(self, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while not self.connected and time.monotonic() < end:
            time.sleep(0.01)
        return self.connected

    def _keeper(self) -> None:
        while not self._stop.is_set():
            if self._inner is None:
                try:
                    inner = self._opener(self.url)
                except (YorError, can.CanError, OSError, TimeoutError) as e:
                    self.last_error = str(e)
                    self._stop.wait(self.retry_s)
                    continue
                with self._lock:
                    if self._stop.is_set():
                        inner.shutdown()
                        return
                    self._inner = inner
                    self._last_rx = self._clock()
                    self.connects += 1
                    self.last_error = ""
                log.info("CAN bus %s: connected", self.url)
            elif self._silent(self._clock()):
                self._drop(f"nothing received for {self.silence_s:g} s")
            self._stop.wait(min(0.1, self.retry_s))

    def _silent(self, now: float) -> bool:
        """Nothing arrived for ``silence_s`` although the bus was being read all along."""
        return now - self._last_rx > self.silence_s and now - self._last_read <= self.silence_s

    def _drop(self, why: str) -> None:
        with self._lock:
            inner, self._inner = self._inner, None
            if inner is None:
                return
            self.drops += 1
            self.last_error = why
        log.warning("CAN bus %s lost (%s); reopening every %g s", self.url, why, self.retry_s)
        with contextlib.suppress(Exception):
            inner.shutdown()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        inner = self._inner
        if inner is None:
            return None, False
        now = self._clock()
        if now - self._last_read > self.silence_s:
            self._last_rx = now  # the reader is back after a pause: a new silence window
        self._last_read = now
        try:
            msg = inner.recv(0.0)
        except (can.CanError, OSError, ValueError) as e:
            self._drop(f"receive failed: {e}")
            return None, False
        if msg is not None:
            self._last_rx = now
        return msg, False

    def recv_batch(self, max_frames: int) -> list[can.Message]:
        """Every frame waiting, at most ``max_frames``, never blocking (the inner bus's
        ``recv_batch`` when it has one, else its ``recv`` frame by frame); a receive error
        drops the connection (as :meth:`recv`) and returns what was read before it."""
        if self._filters is not None:
            return recv_each(self, max_frames)
        inner = self._inner
        if inner is None:
            return []
        now = self._clock()
        if now - self._last_read > self.silence_s:
            self._last_rx = now  # the reader is back after a pause: a new silence window
        self._last_read = now
        batch = getattr(inner, "recv_batch", None)
        got: list[can.Message] = []
        try:
            if batch is not None:
                got = batch(max_frames)
            else:
                recv_each(inner, max_frames, got)  # what it read before an error is kept
        except (can.CanError, OSError, ValueError) as e:
            self._drop(f"receive failed: {e}")
        if got:
            self._last_rx = now
        return got

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame waiting, never blocking (as ``can.BusABC.recv`` with a zero timeout,
        which it uses when filters are set): a driver drains its bus every period, and the
        base class's per-call bookkeeping was a third of the cost of a frame."""
        if self._filters is not None:
            return super().recv(timeout)
        return self._recv_internal(timeout)[0]

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        inner = self._inner
        if inner is None:
            raise can.CanError(f"CAN bus {self.url} not connected ({self.last_error})")
        try:
            inner.send(msg, timeout)
        except (can.CanError, OSError, ValueError) as e:
            self._drop(f"send failed: {e}")
            raise can.CanError(f"CAN bus {self.url}: send failed: {e}") from e

    def send_many(self, msgs: list[can.Message], timeout: float | None = None) -> list[str]:
        """Send ``msgs`` in order, in one write when the inner bus can (the socketcand
        client's ``send_many``), else frame by frame; per frame "" if it went or why not (as
        ``hal.canbus.send_all_counted`` expects). A frame not sent drops the connection, as
        :meth:`send` does."""
        inner = self._inner
        if inner is None:
            return [f"CAN bus {self.url} not connected ({self.last_error})"] * len(msgs)
        many = getattr(inner, "send_many", None)
        if many is not None:
            try:
                reasons: list[str] = many(msgs, timeout=timeout)
            except (can.CanError, OSError, ValueError) as e:
                reasons = [str(e)] * len(msgs)
            why = next((r for r in reasons if r), "")
            if why:  # as a failed send: the connection is reopened
                self._drop(f"send failed: {why}")
            return reasons
        out = []
        for msg in msgs:
            try:
                self.send(msg, timeout)
            except can.CanError as e:
                out.append(str(e))
            else:
                out.append("")
        return out

    def shutdown(self) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=15.0)
        with self._lock:
            inner, self._inner = self._inner, None
        if inner is not None:
            with contextlib.suppress(Exception):
                inner.shutdown()
        super().shutdown()

    def status(self) -> dict[str, Any]:
        return {"url": self.url, "connected": self.connected, "connects": self.connects,
                "drops": self.drops, "error": self.last_error}
