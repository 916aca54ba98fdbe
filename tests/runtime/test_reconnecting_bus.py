"""The runtime's reconnecting CAN bus: when a silent bus counts as lost."""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Iterator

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
Read = Callable[[ReconnectingBus], "can.Message | None"]


def _one_batch(bus: ReconnectingBus) -> can.Message | None:
    got = bus.recv_batch(1)
    return got[0] if got else None


@pytest.fixture(params=["recv", "recv_batch"])
def read(request: pytest.FixtureRequest) -> Read:
    """The two ways a driver reads the bus (one frame; a drain's batch): the same rules."""
    return (lambda bus: bus.recv(0.0)) if request.param == "recv" else _one_batch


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


def test_a_bus_nobody_reads_yet_is_not_called_silent(rig: Rig, read: Read) -> None:
    """A loop that starts seconds after the bus connected (a slow start-up) must find it open."""
    bus, device, clock = rig
    clock.t += 5.0
    _settle()
    assert bus.connected and bus.drops == 0
    device.send(can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=False))
    assert read(bus) is not None


def test_silence_while_read_drops_the_bus_and_it_reopens(rig: Rig, read: Read) -> None:
    bus, _device, clock = rig
    for _ in range(6):  # read every 0.2 s for 1.2 s, nothing arrives
        assert read(bus) is None
        clock.t += 0.2
    _settle()
    assert bus.drops == 1
    assert "nothing received for 1 s" in bus.last_error or bus.connected
    assert bus.wait_connected(5.0)  # reopened


def test_frames_arriving_keep_a_read_bus_open(rig: Rig, read: Read) -> None:
    bus, device, clock = rig
    for _ in range(10):
        device.send(can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=False))
        assert read(bus) is not None
        clock.t += 0.2
    _settle()
    assert bus.connected and bus.drops == 0


def test_a_reader_back_from_a_pause_gets_a_new_window(rig: Rig, read: Read) -> None:
    bus, _device, clock = rig
    assert read(bus) is None
    clock.t += 3.0  # the loop paused 3 s (e.g. verifying another device)
    assert read(bus) is None
    _settle()
    assert bus.connected and bus.drops == 0


def test_a_batch_takes_every_waiting_frame_in_order_and_a_failed_read_drops_the_bus(
        rig: Rig) -> None:
    bus, device, _clock = rig
    for n in range(5):
        device.send(can.Message(arbitration_id=0x10 + n, data=b"\x01", is_extended_id=False))
    assert [m.arbitration_id for m in bus.recv_batch(3)] == [0x10, 0x11, 0x12]
    assert [m.arbitration_id for m in bus.recv_batch(64)] == [0x13, 0x14]
    assert bus.recv_batch(64) == []
    inner = bus._inner
    assert inner is not None

    def broken(_timeout: float | None = None) -> can.Message | None:
        raise can.CanOperationError("adapter unplugged")

    inner.recv = broken  # type: ignore[method-assign]
    assert bus.recv_batch(64) == []
    assert bus.drops == 1 and "receive failed: adapter unplugged" in bus.last_error
    assert bus.wait_connected(5.0)  # reopened by its keeper


def test_frames_sent_together_go_in_order_and_a_failed_one_drops_the_bus(rig: Rig) -> None:
    bus, device, _clock = rig
    msgs = [can.Message(arbitration_id=0x20 + n, data=bytes([n]), is_extended_id=False)
            for n in range(4)]
    assert bus.send_many(msgs, timeout=0.1) == ["", "", "", ""]
    got = [device.recv(1.0) for _ in msgs]
    assert [(m.arbitration_id, bytes(m.data)) for m in got if m is not None] == [
        (0x20 + n, bytes([n])) for n in range(4)]
    inner = bus._inner
    assert inner is not None

    def broken(_msg: can.Message, _timeout: float | None = None) -> None:
        raise can.CanOperationError("adapter unplugged")

    inner.send = broken  # type: ignore[method-assign]
    reasons = bus.send_many(msgs[:2], timeout=0.1)
    assert len(reasons) == 2 and all("adapter unplugged" in r for r in reasons)
    assert bus.drops == 1 and "send failed: " in bus.last_error
    assert bus.wait_connected(5.0)  # reopened by its keeper
