"""A tap on a CAN bus: ``TapBus`` passes every frame through and hands each one sent to a recorder.

The fault matrices put it between a host driver and the fault layer (:class:`FaultyBus`), so
what the host sent is judged before any fault drops or alters it.
"""

from __future__ import annotations

from collections.abc import Callable

import can


class TapBus(can.BusABC):
    """A pass-through python-can bus that hands every frame sent to ``record`` first."""

    def __init__(self, inner: can.BusABC, record: Callable[[can.Message], None]) -> None:
        self.inner = inner
        self._record = record
        self.channel_info = f"tap({inner.channel_info})"
        self._can_protocol = inner.protocol
        super().__init__(channel=inner.channel_info)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._record(msg)
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        # The wrapped bus's own receive, without a second BusABC.recv around it (one frame in
        # a fault matrix passes this layer for every status frame the host reads).
        inner = self.inner
        try:
            msg, filtered = inner._recv_internal(timeout)
        except NotImplementedError:  # a legacy interface that only overrides recv()
            return inner.recv(timeout), True
        if msg is None or filtered or inner._matches_filters(msg):
            return msg, True
        return inner.recv(0.0), True  # its own filters refused that one: the next that passes

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()  # the inner bus is owned by whoever made it


__all__ = ["TapBus"]
