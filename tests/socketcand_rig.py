"""The simulator's socketcand server on 127.0.0.1 over in-process buses, for the tests of the
server (tests/sim/test_socketcand.py) and of the host's client
(tests/hal/test_socketcand_bus.py)."""

from __future__ import annotations

import uuid
from collections.abc import Sequence

import can

from hil_sim.socketcand import SocketcandServer


class ServerRig:
    """A server with a virtual bus per channel; ``device[name]`` is another node on each (the
    emulated devices' side). Clients made here are shut down by :meth:`close`, then the server
    and the buses."""

    def __init__(self, channels: Sequence[str], *, preserve_timestamps: bool = False,
                 **server_kwargs: object) -> None:
        tag = uuid.uuid4().hex
        self.backing = {n: can.Bus(interface="virtual", channel=f"{n}-{tag}") for n in channels}
        self.device = {n: can.Bus(interface="virtual", channel=f"{n}-{tag}",
                                  preserve_timestamps=preserve_timestamps) for n in channels}
        self.server = SocketcandServer(buses=self.backing, **server_kwargs)  # type: ignore[arg-type]
        self.clients: list[can.BusABC] = []

    def python_can(self, channel: str = "swerve") -> can.BusABC:
        """python-can's own socketcand client on ``channel``."""
        bus = can.Bus(interface="socketcand", host="127.0.0.1", port=self.server.port,
                      channel=channel)
        self.clients.append(bus)
        return bus

    def close(self) -> None:
        for c in self.clients:
            c.shutdown()
        self.server.stop()
        for b in (*self.backing.values(), *self.device.values()):
            b.shutdown()
