"""The runtime's reconnecting CAN bus: when a silent bus counts as lost."""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator

import can
import pytest

from yor_host.runtime.devices import ReconnectingBus

_ids = itertools.count()


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


Rig = tuple[ReconnectingBus, can.BusABC, _Clock]


@pytest.fixture
def rig() -> Iterator[Rig]:
    """A connected ReconnectingBus over a virtual channel, a device node on it, and its clock."""
    clock = _Clock()
    channel = f"reconnecting-test-{next(_ids)}"
    device = can.Bus(interface="virtual", channel=channel)
    bus = ReconnectingBus(channel, silence_s=1.0, retry_s=0.05, clock=clock,
                          opener=lambda _url: can.Bus(interface="virtual", channel=channel))
    assert bus.wait_connected(5.0)
    yield bus, device, clock
    bus.shutdown()
    device.shutdown()


def _settle() -> None:
    time.sleep(0.35)  # the keeper checks every 0.05-0.1 s


def test_a_bus_nobody_reads_yet_is_not_called_silent(rig: Rig) -> None:
    """A loop that starts seconds after the bus connected (a slow start-up) must find it open."""
    bus, device, clock = rig
    clock.t += 5.0
    _settle()
    assert bus.connected and bus.drops == 0
    device.send(can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=False))
    assert bus.recv(0.0) is not None


def test_silence_while_read_drops_the_bus_and_it_reopens(rig: Rig) -> None:
    bus, _device, clock = rig
    for _ in range(6):  # read every 0.2 s for 1.2 s, nothing arrives
        assert bus.recv(0.0) is None
        clock.t += 0.2
    _settle()
    assert bus.drops == 1
    assert "nothing received for 1 s" in bus.last_error or bus.connected
    assert bus.wait_connected(5.0)  # reopened


def test_frames_arriving_keep_a_read_bus_open(rig: Rig) -> None:
    bus, device, clock = rig
    for _ in range(10):
        device.send(can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=False))
        assert bus.recv(0.0) is not None
        clock.t += 0.2
    _settle()
    assert bus.connected and bus.drops == 0


def test_a_reader_back_from_a_pause_gets_a_new_window(rig: Rig) -> None:
    bus, _device, clock = rig
    assert bus.recv(0.0) is None
    clock.t += 3.0  # the loop paused 3 s (e.g. verifying another device)
    assert bus.recv(0.0) is None
    _settle()
    assert bus.connected and bus.drops == 0
