"""A listening tap on the simulator's CAN channels (for ``yor demo remote``).

``yor sim`` serves each emulated CAN bus over socketcand (:mod:`hil_sim.socketcand`); a frame one
client sends goes to the emulated devices and to every *other* client of the channel. So a second
client on a channel sees every frame the runtime puts on it (and the devices' replies). ``BusTap``
opens one such client per bus, counts every frame per bus and feeds each to a
:class:`hil_sim.remote_checks.MotionFrames`, which keeps the frames that could set something
moving, each with its arrival time (``time.monotonic()``), so any window can be counted later.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Mapping
from types import TracebackType
from typing import Any

from hil_sim.remote_checks import MotionFrames
from yor_host.hal.canbus import open_bus


class BusTap:
    def __init__(self, urls: Mapping[str, str]) -> None:
        self.urls = dict(urls)
        self.motion = MotionFrames()
        self._lock = threading.Lock()
        self._all: dict[str, int] = dict.fromkeys(urls, 0)
        self._stop = threading.Event()
        self._buses: dict[str, Any] = {}
        self._threads: list[threading.Thread] = []

    def __enter__(self) -> BusTap:
        for name, url in self.urls.items():
            self._buses[name] = open_bus(url)
        for name in self.urls:
            t = threading.Thread(target=self._run, args=(name,), name=f"tap-{name}", daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def _run(self, name: str) -> None:
        bus = self._buses[name]
        while not self._stop.is_set():
            try:
                msg = bus.recv(0.1)
            except Exception:  # the channel went away: the counts stand as they are
                return
            if msg is None or msg.is_error_frame:
                continue
            now = time.monotonic()
            with self._lock:
                self._all[name] += 1
                self.motion.feed(name, msg.arbitration_id, bytes(msg.data), now)

    def all_frames(self) -> dict[str, int]:
        """Per bus: every frame seen so far (the runtime's and the devices')."""
        with self._lock:
            return dict(self._all)

    def count(self, t0_s: float, t1_s: float) -> dict[str, int]:
        """Per bus: the motion frames that arrived in ``[t0_s, t1_s)``."""
        with self._lock:
            return self.motion.count(t0_s, t1_s, self.urls)

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2.0)
        for bus in self._buses.values():
            with contextlib.suppress(Exception):
                bus.shutdown()
