"""The simulator's socketcand server against python-can's real socketcand client (and raw TCP)."""

from __future__ import annotations

import re
import socket
import subprocess
import sys
import textwrap
import threading
import time
import uuid
from collections.abc import Callable, Iterator

import can
import pytest
from can.interfaces.socketcand.socketcand import (
    convert_ascii_message_to_can_message,
    convert_can_message_to_ascii_message,
)
from hypothesis import given
from hypothesis import strategies as st
from socketcand_rig import ServerRig

from hil_sim.socketcand import ProtocolError, SocketcandServer, format_frame, parse_send
from yor_host.hal.canbus import (
    BusOpenError,
    BusUrlError,
    open_bus,
    parse_bus_url,
    socketcand_url,
)

CHANNELS = ("swerve", "arm_left", "arm_right")


class Rig(ServerRig):
    """A server with three channels (started by the fixture); ``device[name]`` is an
    in-process bus on each; ``client`` is python-can's socketcand client."""

    def __init__(self, **server_kwargs: object) -> None:
        super().__init__(CHANNELS, **server_kwargs)

    def client(self, channel: str = "swerve") -> can.BusABC:
        return self.python_can(channel)


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    r.server.start()
    try:
        yield r
    finally:
        r.close()


def recv_n(bus: can.BusABC, n: int, timeout: float = 2.0) -> list[can.Message]:
    out: list[can.Message] = []
    deadline = time.monotonic() + timeout
    while len(out) < n and time.monotonic() < deadline:
        m = bus.recv(timeout=max(0.0, deadline - time.monotonic()))
        if m is not None:
            out.append(m)
    return out


def quiet(bus: can.BusABC, for_s: float = 0.15) -> list[can.Message]:
    """Everything that arrives within ``for_s`` (expected: nothing)."""
    return recv_n(bus, 1_000_000, timeout=for_s)


def key(m: can.Message) -> tuple[int, bool, bool, int, bytes]:
    return (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.dlc, bytes(m.data))


FRAMES = [
    can.Message(arbitration_id=0x123, is_extended_id=False, data=[1, 2, 3]),
    can.Message(arbitration_id=0x7FF, is_extended_id=False, data=[0xFF] * 8),
    can.Message(arbitration_id=0x000, is_extended_id=False, data=[]),
    can.Message(arbitration_id=0x02052C80, is_extended_id=True, data=[0xFF] * 8),
    can.Message(arbitration_id=0x1FFFFFFF, is_extended_id=True, data=[0x0A, 0x00]),
    can.Message(arbitration_id=0x00000005, is_extended_id=True, data=[0x10]),
]


def test_frames_both_ways_exact(rig: Rig) -> None:
    client = rig.client()
    device = rig.device["swerve"]
    for f in FRAMES:
        client.send(f)
    got = recv_n(device, len(FRAMES))
    assert [key(m) for m in got] == [key(f) for f in FRAMES]
    for f in FRAMES:
        device.send(f)
    back = recv_n(client, len(FRAMES))
    assert [key(m) for m in back] == [key(f) for f in FRAMES]
    assert all(abs(m.timestamp - time.time()) < 5 for m in back)
    device.send(can.Message(arbitration_id=0x4, is_error_frame=True, data=[0]))
    (err,) = recv_n(client, 1)
    assert err.is_error_frame and err.arbitration_id == 0x4
    assert quiet(device, 0.05) == []
    # channels are separate buses
    assert quiet(rig.device["arm_left"], 0.05) == []


def test_two_clients_see_each_other_not_themselves(rig: Rig) -> None:
    a, b = rig.client(), rig.client()
    other = rig.client("arm_left")
    a.send(can.Message(arbitration_id=0x101, is_extended_id=False, data=[1]))
    b.send(can.Message(arbitration_id=0x0205B801, is_extended_id=True, data=[2, 2]))
    assert [key(m) for m in recv_n(b, 1)] == [(0x101, False, False, 1, b"\x01")]
    assert [key(m) for m in recv_n(a, 1)] == [(0x0205B801, True, False, 2, b"\x02\x02")]
    assert quiet(a) == [] and quiet(b) == [] and quiet(other, 0.05) == []
    # and both reached the in-process bus
    assert sorted(m.arbitration_id for m in recv_n(rig.device["swerve"], 2)) == [0x101, 0x0205B801]


def test_in_process_device_replies_reach_all_clients(rig: Rig) -> None:
    device = rig.device["arm_left"]
    stop = threading.Event()

    def emulate() -> None:  # answers 0x471 (enable) with a 0x261 status, like an arm would
        while not stop.is_set():
            m = device.recv(timeout=0.05)
            if m is not None and m.arbitration_id == 0x471:
                device.send(can.Message(arbitration_id=0x261, is_extended_id=False,
                                        data=[m.data[0], 0, 0, 0, 0, 0, 0x40, 0]))

    t = threading.Thread(target=emulate, daemon=True)
    t.start()
    try:
        host, monitor = rig.client("arm_left"), rig.client("arm_left")
        host.send(can.Message(arbitration_id=0x471, is_extended_id=False,
                              data=[7, 2, 0, 0, 0, 0, 0, 0]))
        want = (0x261, False, False, 8, bytes([7, 0, 0, 0, 0, 0, 0x40, 0]))
        assert [key(m) for m in recv_n(host, 1)] == [want]
        seen = recv_n(monitor, 2)  # the monitor sees the request and the reply
        assert [m.arbitration_id for m in seen] == [0x471, 0x261]
    finally:
        stop.set()
        t.join()


def test_rtr_convention(rig: Rig) -> None:
    client, watcher = rig.client(), rig.client()
    req = can.Message(arbitration_id=0x02052601, is_extended_id=True, is_remote_frame=True, dlc=8)
    assert convert_can_message_to_ascii_message(req) == "< send 02052601 8  >"  # no bytes
    client.send(req)
    (m,) = recv_n(rig.device["swerve"], 1)
    assert m.is_remote_frame and m.dlc == 8 and m.arbitration_id == 0x02052601
    assert m.is_extended_id and bytes(m.data) == b""
    # a zero-length data frame stays a data frame
    client.send(can.Message(arbitration_id=0x050, is_extended_id=False, data=[]))
    (z,) = recv_n(rig.device["swerve"], 1)
    assert not z.is_remote_frame and z.dlc == 0
    # remote frames cannot be told to socketcand clients: not forwarded, counted
    rig.device["swerve"].send(can.Message(arbitration_id=0x7, is_remote_frame=True, dlc=2))
    assert [m.arbitration_id for m in recv_n(watcher, 1)] == [0x050]
    assert quiet(watcher) == []
    assert rig.server.stats("swerve")["remote_not_forwarded"] == 2


def test_unknown_channel_fails_fast(rig: Rig) -> None:
    result: list[BaseException | None] = []

    def attempt() -> None:
        try:
            can.Bus(interface="socketcand", host="127.0.0.1", port=rig.server.port,
                    channel="nosuchbus").shutdown()
            result.append(None)
        except BaseException as exc:
            result.append(exc)

    t = threading.Thread(target=attempt, daemon=True)
    t.start()
    t.join(timeout=3.0)
    assert result, "client hung on an unknown channel"
    assert isinstance(result[0], can.CanError)
    assert "error" in str(result[0])
    rig.client().send(can.Message(arbitration_id=1, is_extended_id=False, data=[1]))
    assert len(recv_n(rig.device["swerve"], 1)) == 1


class Raw:
    """A hand-written TCP client."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=2.0)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.buf = b""

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def read_msg(self) -> str:
        while b">" not in self.buf:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise EOFError(self.buf)
            self.buf += chunk
        end = self.buf.index(b">") + 1
        msg, self.buf = self.buf[:end], self.buf[end:]
        return msg.decode().strip()

    def at_eof(self, within: float = 2.0) -> bool:
        self.sock.settimeout(within)
        try:
            while True:
                if not self.sock.recv(4096):
                    return True
        except TimeoutError:
            return False
        except OSError:
            return True

    def close(self) -> None:
        self.sock.close()


def test_wire_format_exact(rig: Rig) -> None:
    raw = Raw(rig.server.port)
    try:
        assert raw.sock.recv(256) == b"< hi >"  # exactly, alone, no newline
        raw.send(b"< open swerve >")
        assert raw.sock.recv(256) == b"< ok >"
        raw.send(b"< rawmode >")
        assert raw.sock.recv(256) == b"< ok >"
        time.sleep(0.1)
        dev = rig.device["swerve"]
        dev.send(can.Message(arbitration_id=0x12, is_extended_id=False, data=[0xAB, 1]))
        dev.send(can.Message(arbitration_id=0x12, is_extended_id=True, data=[]))
        assert re.fullmatch(r"< frame 012 \d+\.\d{6} AB01 >", raw.read_msg())
        assert re.fullmatch(r"< frame 00000012 \d+\.\d{6}  >", raw.read_msg())
        raw.send(b"< send 7ff 2 a 0b >\n< send 0000abcd 0 >")
        got = recv_n(dev, 2)
        assert [key(m) for m in got] == [(0x7FF, False, False, 2, b"\x0a\x0b"),
                                         (0xABCD, True, False, 0, b"")]
    finally:
        raw.close()


BAD_SEND = [
    b"< send 12 1 00 >",  # 2-digit ID
    b"< send 1234 1 00 >",  # 4-digit ID
    b"< send 800 1 00 >",  # standard ID out of range
    b"< send 3FFFFFFF 1 00 >",  # extended out of range
    b"< send 123 9 0 0 0 0 0 0 0 0 0 >",  # DLC 9
    b"< send 123 3 01 02 >",  # too few bytes
    b"< send 123 1 01 02 >",  # too many bytes
    b"< send 123 1 zz >",  # bad hex
    b"< send 123 1 123 >",  # 3-digit byte
    b"< send 1_3 1 00 >",  # int() would take it; we do not
    b"< send 123 x >",
    b"< send >",
    b"< frobnicate >",
    b"< \xff\xfe >",
    b"no brackets at all >",
    b"< rawmode >",  # already in rawmode
]


def test_garbage_does_not_hurt_server_or_others(rig: Rig) -> None:
    good = rig.client()
    raw = Raw(rig.server.port)
    try:
        assert raw.read_msg() == "< hi >"
        raw.send(b"< open swerve >")
        assert raw.read_msg() == "< ok >"
        raw.send(b"< rawmode >")
        assert raw.read_msg() == "< ok >"
        for bad in BAD_SEND:
            raw.send(bad)
            reply = raw.read_msg()
            assert reply.startswith("< error "), (bad, reply)
            raw.send(b"< send 001 1 01 >")  # a good one in between keeps the client alive
        assert len(recv_n(rig.device["swerve"], len(BAD_SEND))) == len(BAD_SEND)
        assert len(recv_n(good, len(BAD_SEND))) == len(BAD_SEND)
    finally:
        raw.close()

    # a flood of errors gets the client dropped; so does an endless command
    flood = Raw(rig.server.port)
    flood.send(b"<>" * 50)
    assert flood.at_eof()
    flood.close()
    endless = Raw(rig.server.port)
    endless.send(b"< open " + b"x" * 1000)
    assert endless.at_eof()
    endless.close()
    # half-closed and abruptly closed connections
    half = Raw(rig.server.port)
    half.send(b"< open swerve >< rawmode >< send 002 1 02 >")
    half.sock.shutdown(socket.SHUT_WR)
    assert half.at_eof()
    half.close()
    rude = socket.create_connection(("127.0.0.1", rig.server.port), timeout=2.0)
    rude.sendall(b"< open swerve >< rawm")
    rude.close()
    # the well-behaved client still works both ways
    assert [m.arbitration_id for m in quiet(good, 0.1)] == [0x002]  # from the half-closed one
    assert [m.arbitration_id for m in quiet(rig.device["swerve"], 0.01)] == [0x002]
    good.send(can.Message(arbitration_id=0x3AA, is_extended_id=False, data=[9]))
    assert [m.arbitration_id for m in recv_n(rig.device["swerve"], 1)] == [0x3AA]
    rig.device["swerve"].send(can.Message(arbitration_id=0x3AB, is_extended_id=False, data=[8]))
    assert [m.arbitration_id for m in recv_n(good, 1)] == [0x3AB]


def test_handshake_timeout_and_slow_reader() -> None:
    r = Rig(handshake_timeout_s=0.3, client_queue_frames=50, stall_timeout_s=0.5)
    r.server.start()
    try:
        idle = Raw(r.server.port)
        assert idle.read_msg() == "< hi >"
        assert idle.at_eof(2.0)
        idle.close()
        # a client that never reads: its queue stays bounded, frames are dropped and counted
        stuck = Raw(r.server.port)
        stuck.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        stuck.send(b"< open swerve >< rawmode >")
        deadline = time.monotonic() + 2
        while r.server.client_count("swerve") < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        dev = r.device["swerve"]
        for i in range(20_000):
            dev.send(can.Message(arbitration_id=i & 0x7FF, is_extended_id=False, data=[0] * 8))
        deadline = time.monotonic() + 5
        while r.server.stats("swerve")["frames_from_bus"] < 20_000 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert r.server.stats("swerve")["frames_dropped"] > 0
        stuck.close()
        # a client piling up unread replies (bad and good commands alternating), then joining the
        # channel: the channel keeps serving the others
        piler = Raw(r.server.port)
        piler.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        piler.send(b"< open swerve >" + b"<>< send 001 0 >" * 200 + b"< rawmode >")
        assert len(recv_n(dev, 200)) == 200
        good = r.client()
        dev.send(can.Message(arbitration_id=0x55, is_extended_id=False, data=[5]))
        assert [m.arbitration_id for m in recv_n(good, 1)] == [0x55]
        piler.close()
    finally:
        r.close()


def test_bus_factory_and_stop() -> None:
    made: list[can.BusABC] = []

    def factory(name: str) -> can.BusABC | None:
        if name not in ("lift", "tool"):
            return None
        bus = can.Bus(interface="virtual", channel=f"factory-{name}-{id(made)}")
        made.append(bus)
        return bus

    server = SocketcandServer(buses=factory).start()
    c1 = can.Bus(interface="socketcand", host="127.0.0.1", port=server.port, channel="lift")
    c2 = can.Bus(interface="socketcand", host="127.0.0.1", port=server.port, channel="lift")
    with pytest.raises(can.CanError):
        can.Bus(interface="socketcand", host="127.0.0.1", port=server.port, channel="other")
    assert server.channels == ["lift"] and len(made) == 1
    c1.send(can.Message(arbitration_id=0x10, is_extended_id=False, data=[1]))
    assert [m.arbitration_id for m in recv_n(c2, 1)] == [0x10]
    t0 = time.monotonic()
    server.stop()
    assert time.monotonic() - t0 < 2.0
    assert not any(t.name.startswith("socketcand") for t in threading.enumerate())
    with pytest.raises(can.CanOperationError):
        made[0].send(can.Message(arbitration_id=1))  # the server shut down the bus it made
    for c in (c1, c2):
        c.shutdown()


def test_only_loopback_bind() -> None:
    with pytest.raises(ValueError, match=r"127\.0\.0\.1"):
        SocketcandServer(host="0.0.0.0", buses={})
    with pytest.raises(RuntimeError):
        _ = SocketcandServer(buses={}).port


SUBPROCESS_CLIENT = textwrap.dedent("""
    import sys, can
    from yor_host.hal.canbus import open_bus
    bus = open_bus(sys.argv[1])
    bus.send(can.Message(arbitration_id=0x0205B841, is_extended_id=True, data=[1, 2, 3, 4]))
    msg = bus.recv(timeout=5)
    print(f"{msg.arbitration_id:X} {msg.is_extended_id} {bytes(msg.data).hex()}")
    bus.shutdown()
""")


def test_client_in_another_process(rig: Rig) -> None:
    device = rig.device["arm_right"]
    stop = threading.Event()

    def answer() -> None:
        while not stop.is_set():
            m = device.recv(timeout=0.05)
            if m is not None and m.arbitration_id == 0x0205B841:
                device.send(can.Message(arbitration_id=0x2A1, is_extended_id=False,
                                        data=bytes(reversed(m.data))))

    t = threading.Thread(target=answer, daemon=True)
    t.start()
    try:
        out = subprocess.run([sys.executable, "-c", SUBPROCESS_CLIENT,
                              rig.server.url("arm_right")],
                             capture_output=True, text=True, timeout=15, check=True)
    finally:
        stop.set()
        t.join()
    assert out.stdout.split() == ["2A1", "False", "04030201"]


def wait_for(pred: Callable[[], bool], timeout: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def test_open_bus_virtual_and_socketcand(rig: Rig) -> None:
    name = f"ob-{uuid.uuid4().hex}"
    a, b = open_bus(f"virtual:{name}"), open_bus(f"virtual:{name}")
    try:
        a.send(can.Message(arbitration_id=0x44, is_extended_id=False, data=[4]))
        assert [m.arbitration_id for m in recv_n(b, 1)] == [0x44]
    finally:
        a.shutdown()
        b.shutdown()
    url = rig.server.url("swerve")
    assert url == f"socketcand://127.0.0.1:{rig.server.port}/swerve"
    for u in (url, url.replace("127.0.0.1", "localhost")):
        bus = open_bus(u)
        try:
            assert wait_for(lambda: rig.server.client_count("swerve") >= 1)
            bus.send(can.Message(arbitration_id=0x45, is_extended_id=False, data=[5]))
            assert [m.arbitration_id for m in recv_n(rig.device["swerve"], 1)] == [0x45]
        finally:
            bus.shutdown()


@pytest.mark.parametrize("url", [
    "socketcand://10.0.0.5:29536/can0",
    "socketcand://192.168.1.2:29536/swerve",
    "socketcand://example.com:29536/swerve",
    "socketcand://0.0.0.0:29536/swerve",
    "socketcand://127.0.0.2:29536/swerve",
    "socketcand://[::1]:29536/swerve",
])
def test_open_bus_refuses_non_loopback(url: str) -> None:
    with pytest.raises(BusUrlError, match=re.escape(url)):
        open_bus(url)


@pytest.mark.parametrize("url", [
    "", "   ", "can0", "socketcan:", "socketcan:can 0", "socketcan:waytoolonginterfacename",
    "virtual:", "virtual:a b", "pcan:PCAN_USBBUS1", "udp_multicast:239.0.0.1",
    "socketcand://127.0.0.1/swerve", "socketcand://127.0.0.1:0/swerve",
    "socketcand://127.0.0.1:99999/swerve", "socketcand://127.0.0.1:port/swerve",
    "socketcand://127.0.0.1:29536", "socketcand://127.0.0.1:29536/", "socketcand://:29536/x",
    "socketcand://127.0.0.1:29536/a b", "socketcand://127.0.0.1:29536/a/b",
    "socketcand:127.0.0.1:29536/x",
])
def test_open_bus_malformed(url: str) -> None:
    with pytest.raises(BusUrlError, match=re.escape(repr(url))):
        open_bus(url)


def test_open_bus_interface_python_can_cannot_open() -> None:
    with pytest.raises(BusOpenError, match="socketcan:yornosuch0"):
        open_bus("socketcan:yornosuch0")
    spec = parse_bus_url("socketcan:can0")
    assert spec.kwargs() == {"interface": "socketcan", "channel": "can0"}


def test_socketcand_url() -> None:
    assert socketcand_url("localhost", 29536, "arm_left") == "socketcand://127.0.0.1:29536/arm_left"
    with pytest.raises(BusUrlError):
        socketcand_url("10.1.1.1", 29536, "x")
    with pytest.raises(BusUrlError):
        socketcand_url("127.0.0.1", 0, "x")


# The parser and formatter against python-can's own conversion functions, for any classic frame.
frames = st.builds(
    lambda ext, ident, data, rtr, dlc: (
        can.Message(arbitration_id=ident & (0x1FFFFFFF if ext else 0x7FF), is_extended_id=ext,
                    is_remote_frame=True, dlc=dlc)
        if rtr else
        can.Message(arbitration_id=ident & (0x1FFFFFFF if ext else 0x7FF), is_extended_id=ext,
                    data=data)),
    st.booleans(), st.integers(0, 0x1FFFFFFF), st.binary(max_size=8), st.booleans(),
    st.integers(1, 8))


@given(frames)
def test_parse_send_matches_python_can_client(msg: can.Message) -> None:
    text = convert_can_message_to_ascii_message(msg)
    assert text.startswith("< ") and text.endswith(" >")
    assert key(parse_send(text[2:-2].split())) == key(msg)


@given(frames, st.floats(1.0, 4e9))
def test_format_frame_parses_in_python_can_client(msg: can.Message, ts: float) -> None:
    msg.timestamp = ts
    line = format_frame(msg)
    if msg.is_remote_frame:
        assert line is None
        return
    assert line is not None
    back = convert_ascii_message_to_can_message(line.decode())
    assert key(back) == key(msg)
    assert abs(back.timestamp - ts) < 2e-6 * max(1.0, ts / 1e9)


@given(st.lists(st.text(alphabet="0123456789abcdefxsend<> ", max_size=12), max_size=12))
def test_parse_send_rejects_or_accepts_cleanly(tokens: list[str]) -> None:
    try:
        m = parse_send(["send", *tokens])
    except ProtocolError:
        return
    assert m.dlc <= 8 and len(m.data) in (0, m.dlc)
