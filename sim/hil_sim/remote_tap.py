"""A listening tap on the simulator's CAN channels (for ``yor demo remote``).

``yor sim`` serves each emulated CAN bus over socketcand (:mod:`hil_sim.socketcand`); a frame one
client sends goes to the emulated devices and to every *other* client of the channel. So a second
client on a channel sees every frame the runtime puts on it (and the devices' replies). ``BusTap``
opens one such client per bus and counts, per bus, every frame and those ``classify(bus,
arbitration_id, data)`` calls command frames.
"""

from __future__ import annotations

import contextlib
import threading
from collections import Counter
from collections.abc import Callable, Mapping
from types import TracebackType
from typing import Any

from yor_host.hal.canbus import open_bus


class BusTap:
    def __init__(self, urls: Mapping[str, str],
                 classify: Callable[[str, int, bytes], bool]) -> None:
        self.urls = dict(urls)
        self.classify = classify
        self._lock = threading.Lock()
        self._counts: dict[str, dict[str, int]] = {b: {"all": 0, "command": 0} for b in urls}
        self._ids: dict[str, dict[int, int]] = {b: {} for b in urls}
        self._patterns: Counter[tuple[str, int, bytes]] = Counter()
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
            cmd = self.classify(name, msg.arbitration_id, bytes(msg.data))
            with self._lock:
                c = self._counts[name]
                c["all"] += 1
                if cmd:
                    c["command"] += 1
                    ids = self._ids[name]
                    ids[msg.arbitration_id] = ids.get(msg.arbitration_id, 0) + 1
                    self._patterns[(name, msg.arbitration_id, bytes(msg.data))] += 1

    def snapshot(self) -> dict[str, dict[str, int]]:
        """Per bus: frames seen so far ("all") and command frames among them ("command")."""
        with self._lock:
            return {b: dict(c) for b, c in self._counts.items()}

    def patterns(self) -> Counter[tuple[str, int, bytes]]:
        """Every command frame seen so far, as (bus, arbitration ID, data) -> count."""
        with self._lock:
            return Counter(self._patterns)

    def command_ids(self) -> dict[str, dict[int, int]]:
        with self._lock:
            return {b: dict(c) for b, c in self._ids.items()}

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2.0)
        for bus in self._buses.values():
            with contextlib.suppress(Exception):
                bus.shutdown()
