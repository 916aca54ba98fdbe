"""The host's socketcand client (yor_host.hal.socketcand_bus) against the simulator's server,
python-can's own socketcand client (the reference), and a raw TCP peer for what a well-behaved
server never sends."""

from __future__ import annotations

import re
import select
import socket
import threading
import time
from collections.abc import Iterator

import can
import pytest
from can.interfaces.socketcand.socketcand import convert_ascii_message_to_can_message
from hypothesis import given, settings
from hypothesis import strategies as st
from socketcand_rig import ServerRig

from hil_sim.socketcand import format_frame, parse_send
from yor_host.hal import socketcand_bus
from yor_host.hal.canbus import SOCKETCAND_CLIENT_ENV, BusOpenError, open_bus
from yor_host.hal.socketcand_bus import MAX_LINE, FrameParser, SocketcandBus, format_send

CHANNELS = ("swerve", "arm_left")


class Rig(ServerRig):
    """The project's server on 127.0.0.1 with two channels, started; ``device[name]`` sits on
    each. Clients are returned once the server has them on their channel."""

    def __init__(self, **server_kwargs: object) -> None:
        super().__init__(CHANNELS, preserve_timestamps=True,
                         **{"rawmode_grace_s": 0.0, "io_timeout_s": 0.05, **server_kwargs})
        self.server.start()

    def client(self, channel: str = "swerve") -> SocketcandBus:
        before = self.server.client_count(channel)
        bus = SocketcandBus(channel, "127.0.0.1", self.server.port)
        self.clients.append(bus)
        assert wait_for(lambda: self.server.client_count(channel) > before)
        return bus

    def python_can(self, channel: str = "swerve") -> can.BusABC:
        before = self.server.client_count(channel)
        bus = super().python_can(channel)
        assert wait_for(lambda: self.server.client_count(channel) > before)
        return bus


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig(client_queue_frames=20_000)
    try:
        yield r
    finally:
        r.close()


def wait_for(pred: object, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while not pred():  # type: ignore[operator]
        if time.monotonic() > deadline:
            return False
        time.sleep(0.002)
    return True


def recv_n(bus: can.BusABC, n: int, timeout: float = 5.0) -> list[can.Message]:
    out: list[can.Message] = []
    deadline = time.monotonic() + timeout
    while len(out) < n and time.monotonic() < deadline:
        m = bus.recv(timeout=max(0.0, deadline - time.monotonic()))
        if m is not None:
            out.append(m)
    return out


def key(m: can.Message) -> tuple[object, ...]:
    """Everything python-can decodes from a socketcand line."""
    return (m.timestamp, m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.is_error_frame,
            m.dlc, bytes(m.data), m.is_rx, m.is_fd, m.channel)


def wire(m: can.Message) -> tuple[object, ...]:
    return (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.dlc, bytes(m.data))


FRAMES = [
    can.Message(arbitration_id=0x0205B801, is_extended_id=True, data=bytes(range(8))),
    can.Message(arbitration_id=0x1FFFFFFF, is_extended_id=True, data=b"\xff" * 8),
    can.Message(arbitration_id=0, is_extended_id=True, data=b""),
    can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\x00"),
    can.Message(arbitration_id=0x2A1, is_extended_id=False, data=b""),
    can.Message(arbitration_id=0x001, is_extended_id=False, data=b"\x0a\xb0\x0c"),
    *[can.Message(arbitration_id=0x100 + n, is_extended_id=False, data=bytes(range(n)))
      for n in range(9)],
]


# --- against the project's server ----------------------------------------------------------
def test_frames_both_ways_byte_exact(rig: Rig) -> None:
    bus = rig.client()
    device = rig.device["swerve"]
    for m in FRAMES:
        bus.send(m, timeout=1.0)
    assert [wire(m) for m in recv_n(device, len(FRAMES))] == [wire(m) for m in FRAMES]
    sent = []
    for i, m in enumerate(FRAMES):
        stamped = can.Message(timestamp=1_766_000_000 + i * 1.000001,
                              arbitration_id=m.arbitration_id, is_extended_id=m.is_extended_id,
                              data=m.data)
        device.send(stamped)
        sent.append(stamped)
    got = recv_n(bus, len(FRAMES))
    assert [wire(m) for m in got] == [wire(m) for m in sent]
    for g, s in zip(got, sent, strict=True):
        assert g.is_rx and g.channel == "swerve" and not g.is_fd
        assert g.timestamp == pytest.approx(s.timestamp, abs=1.5e-6)  # SECS.USECS on the wire
    assert bus.stats()["frames_received"] == len(FRAMES)
    assert bus.stats()["frames_sent"] == len(FRAMES)
    assert bus.stats()["malformed_lines"] == 0


def test_remote_request_goes_out_as_the_servers_convention(rig: Rig) -> None:
    bus = rig.client()
    bus.send(can.Message(arbitration_id=0x02050180, is_remote_frame=True, dlc=8))
    (got,) = recv_n(rig.device["swerve"], 1)
    assert got.is_remote_frame and got.dlc == 8 and got.arbitration_id == 0x02050180


def test_channels_are_separate(rig: Rig) -> None:
    base, arm = rig.client("swerve"), rig.client("arm_left")
    rig.device["arm_left"].send(can.Message(arbitration_id=0x2A5, is_extended_id=False,
                                            data=b"\x01"))
    assert [m.arbitration_id for m in recv_n(arm, 1)] == [0x2A5]
    assert base.recv(timeout=0.05) is None


def test_burst_of_10k_frames_none_lost_in_order(rig: Rig) -> None:
    bus = rig.client()
    device = rig.device["swerve"]
    n = 10_000
    for i in range(n):
        device.send(can.Message(arbitration_id=0x0205B800 | (i & 0x3F), is_extended_id=True,
                                data=i.to_bytes(4, "big")))
    got = recv_n(bus, n, timeout=20.0)
    assert [int.from_bytes(m.data, "big") for m in got] == list(range(n))
    assert rig.server.stats("swerve")["frames_dropped"] == 0
    for i in range(n):
        bus.send(can.Message(arbitration_id=0x123, is_extended_id=False,
                             data=i.to_bytes(2, "big")), timeout=1.0)
    back = recv_n(device, n, timeout=20.0)
    assert [int.from_bytes(m.data, "big") for m in back] == list(range(n))


def test_timeout_zero_never_blocks_and_a_timeout_waits(rig: Rig) -> None:
    bus = rig.client()
    t0 = time.monotonic()
    for _ in range(200):
        assert bus.recv(timeout=0.0) is None
    assert time.monotonic() - t0 < 0.5  # 200 non-blocking reads, even on a loaded machine
    t0 = time.monotonic()
    assert bus.recv(timeout=0.15) is None
    assert 0.14 <= time.monotonic() - t0 < 2.0
    # A frame arriving while waiting ends the wait at once.
    threading.Timer(0.05, lambda: rig.device["swerve"].send(
        can.Message(arbitration_id=0x55, is_extended_id=False))).start()
    t0 = time.monotonic()
    m = bus.recv(timeout=3.0)
    assert m is not None and m.arbitration_id == 0x55
    assert time.monotonic() - t0 < 2.5


def test_server_gone_raises_naming_server_and_channel() -> None:
    r = Rig()
    try:
        bus = r.client("arm_left")
        port = r.server.port
        r.server.stop()
        with pytest.raises(can.CanOperationError,
                           match=rf"127\.0\.0\.1:{port}.*'arm_left'.*closed the connection"):
            bus.recv(timeout=2.0)
        with pytest.raises(can.CanOperationError, match=rf"127\.0\.0\.1:{port}"):
            bus.recv(timeout=0.0)  # and every time after
        with pytest.raises(can.CanOperationError, match=rf"127\.0\.0\.1:{port}"):
            bus.send(can.Message(arbitration_id=1))
        assert "closed the connection" in bus.stats()["connection"]
    finally:
        r.close()


def test_unknown_channel_and_no_server_are_clear_errors(rig: Rig) -> None:
    port = rig.server.port
    with pytest.raises(can.CanInitializationError, match=r"'nope'.*unknown channel"):
        SocketcandBus("nope", "127.0.0.1", port)
    with pytest.raises(BusOpenError, match=r"socketcand://127\.0\.0\.1:\d+/nope"):
        open_bus(f"socketcand://127.0.0.1:{port}/nope")
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        free = s.getsockname()[1]
    t0 = time.monotonic()
    with pytest.raises(can.CanInitializationError, match=rf"127\.0\.0\.1:{free}.*connect"):
        SocketcandBus("swerve", "127.0.0.1", free, connect_timeout_s=0.2)
    assert time.monotonic() - t0 < 3.0


@pytest.mark.parametrize(("msg", "field"), [
    (can.Message(arbitration_id=1, is_fd=True, data=b"\x00" * 12), "is_fd"),
    (can.Message(arbitration_id=1, data=bytearray(9)), "data length 9 > 8"),
    (can.Message(arbitration_id=1, is_error_frame=True), "is_error_frame"),
    (can.Message(arbitration_id=1, is_remote_frame=True, dlc=0), "dlc 0 out of range 1..8"),
    (can.Message(arbitration_id=0x800, is_extended_id=False), "0x7FF"),
    (can.Message(arbitration_id=0x20000000, is_extended_id=True), "0x1FFFFFFF"),
])
def test_unsendable_frames_refused_naming_the_field(rig: Rig, msg: can.Message,
                                                    field: str) -> None:
    bus = rig.client()
    with pytest.raises(can.CanOperationError, match=re.escape(field)):
        bus.send(msg)
    bus.send(can.Message(arbitration_id=0x42, is_extended_id=False))  # still works after
    assert [m.arbitration_id for m in recv_n(rig.device["swerve"], 1)] == [0x42]
    assert bus.stats()["frames_sent"] == 1


def test_open_bus_uses_it_and_python_can_on_request(rig: Rig,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    url = rig.server.url("swerve")
    bus = open_bus(url)
    try:
        assert isinstance(bus, SocketcandBus)
    finally:
        bus.shutdown()
    monkeypatch.setenv(SOCKETCAND_CLIENT_ENV, "python-can")
    ref = open_bus(url)
    try:
        assert type(ref).__name__ == "SocketCanDaemonBus"
    finally:
        ref.shutdown()


# --- python-can's client, the reference ----------------------------------------------------
def test_decodes_as_python_can_does(rig: Rig) -> None:
    ours, ref = rig.client(), rig.python_can()
    device = rig.device["swerve"]
    frames = [*FRAMES, can.Message(arbitration_id=0x20000004, is_error_frame=True,
                                   is_extended_id=True, data=b"\x00\x04")]
    for m in frames:
        device.send(m)
    got_ours, got_ref = recv_n(ours, len(frames)), recv_n(ref, len(frames))
    assert len(got_ours) == len(frames)
    assert [key(m) for m in got_ours] == [key(m) for m in got_ref]
    assert got_ours[-1].is_error_frame


def test_sends_what_python_can_sends(rig: Rig) -> None:
    ours, ref = rig.client(), rig.python_can()
    device = rig.device["swerve"]
    frames = [*FRAMES, can.Message(arbitration_id=0x02050180, is_remote_frame=True, dlc=8),
              can.Message(arbitration_id=0x123, is_extended_id=False, is_remote_frame=True,
                          dlc=2)]
    for m in frames:
        ours.send(m)
    from_ours = recv_n(device, len(frames))
    for m in frames:
        ref.send(m)
    from_ref = recv_n(device, len(frames))
    assert [wire(m) for m in from_ours] == [wire(m) for m in from_ref]
    assert len(from_ours) == len(frames)
    # ... and the server's parser reads our lines as the same frames.
    for m in frames:
        parsed = parse_send(format_send(m).decode()[1:-1].split())
        assert wire(parsed) == wire(m)


# --- a raw TCP peer: split reads, garbage, a server that does not read -----------------------
class RawServer:
    """Accepts one client on 127.0.0.1, does the handshake; the test writes ``conn``."""

    def __init__(self, greeting: bytes = b"") -> None:
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # fills quickly
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(1)
        self.port = self.listener.getsockname()[1]
        self.conn: socket.socket | None = None
        self.received = b""
        self._greeting = greeting
        self._ready = threading.Event()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        conn, _ = self.listener.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.sendall(b"< hi >")
        for _ in range(2):  # < open ... >, < rawmode >
            buf = b""
            while b">" not in buf:
                buf += conn.recv(256)
            conn.sendall(b"< ok >" + (self._greeting if b"rawmode" in buf else b""))
        self.conn = conn
        self._ready.set()

    def client(self, **kwargs: object) -> SocketcandBus:
        bus = SocketcandBus("raw", "127.0.0.1", self.port, **kwargs)  # type: ignore[arg-type]
        assert self._ready.wait(5.0)
        return bus

    def write(self, data: bytes) -> None:
        assert self.conn is not None
        self.conn.sendall(data)

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
        self.listener.close()


@pytest.fixture
def raw() -> Iterator[RawServer]:
    r = RawServer(greeting=b"< frame 123 1.000001 AB >")  # in the rawmode reply's segment
    try:
        yield r
    finally:
        r.close()


def test_frame_behind_the_rawmode_reply(raw: RawServer) -> None:
    bus = raw.client()
    try:
        m = bus.recv(timeout=1.0)
        assert m is not None and (m.arbitration_id, bytes(m.data)) == (0x123, b"\xab")
    finally:
        bus.shutdown()


def test_frame_split_across_reads_at_every_byte(raw: RawServer) -> None:
    bus = raw.client()
    try:
        assert bus.recv(timeout=1.0) is not None  # the greeting frame
        line = b"< frame 0205B801 1766000000.123456 0011223344556677 >"
        for cut in range(1, len(line)):
            raw.write(line[:cut])
            assert wait_for(lambda c=cut: bus.recv(timeout=0.0) is None
                            and bus.rx_pending_bytes == c)  # type: ignore[misc]
            raw.write(line[cut:])
            m = bus.recv(timeout=2.0)
            assert m is not None, cut
            assert (m.arbitration_id, bytes(m.data), m.timestamp) == (
                0x0205B801, bytes.fromhex("0011223344556677"), 1766000000.123456)
            assert bus.rx_pending_bytes == 0
        assert bus.stats()["malformed_lines"] == 0
    finally:
        bus.shutdown()


def test_malformed_lines_skipped_and_counted(raw: RawServer) -> None:
    bus = raw.client()
    try:
        assert bus.recv(timeout=1.0) is not None
        bad = [
            b"< frame XYZ 1.0 00 >",  # not a hex ID
            b"< frame 12 1.0 00 >",  # neither 3 nor 8 digits
            b"< frame 800 1.0 00 >",  # 11-bit ID out of range
            b"< frame 2FFFFFFF 1.0 00 >",  # 29-bit ID out of range
            b"< frame 123 1.0 0 >",  # odd hex
            b"< frame 123 1.0 001122334455667788 >",  # 9 bytes
            b"< frame 123 one 00 >",  # no timestamp
            b"< bogus >",
            b"< >",
            b"< ok >",
            b"x" * 40,  # garbage up to the next '>', then a good line
        ]
        raw.write(b"".join(bad) + b"< frame 124 2.5 01 >< frame 125 2.5 02 >")
        got = recv_n(bus, 2)
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(0x124, b"\x01"),
                                                                   (0x125, b"\x02")]
        assert bus.stats()["malformed_lines"] == len(bad)
        # An unterminated line longer than the bound: discarded and counted, never stuck.
        raw.write(b"< frame " + b"1" * (3 * MAX_LINE))
        assert wait_for(lambda: bus.recv(timeout=0.0) is None
                        and bus.stats()["discarded_bytes"] > 0)
        assert bus.rx_pending_bytes <= MAX_LINE
        raw.write(b" >< frame 126 3.0 03 >")
        m = bus.recv(timeout=2.0)
        assert m is not None and m.arbitration_id == 0x126
        # A server's error reply is counted, not raised.
        raw.write(b"< error data byte count differs from DLC >< frame 127 3.0 >")
        m = bus.recv(timeout=2.0)
        assert m is not None and m.arbitration_id == 0x127 and m.dlc == 0
        s = bus.stats()
        assert s["server_errors"] == 1 and s["last_server_error"].startswith("data byte count")
    finally:
        bus.shutdown()


def test_frames_before_close_are_handed_out_then_the_error(raw: RawServer) -> None:
    bus = raw.client()
    try:
        assert bus.recv(timeout=1.0) is not None
        raw.write(b"< frame 001 1.0 01 >< frame 002 1.0 02 >")
        assert raw.conn is not None
        raw.conn.close()
        raw.conn = None
        assert [m.arbitration_id for m in recv_n(bus, 2)] == [1, 2]
        with pytest.raises(can.CanOperationError, match=rf"127\.0\.0\.1:{raw.port}.*'raw'"):
            bus.recv(timeout=2.0)
    finally:
        bus.shutdown()


def test_recv_batch_hands_over_every_waiting_frame_in_order_up_to_its_bound(
        raw: RawServer) -> None:
    """A driver's drain takes what the socket holds in one call: every frame, in order, none
    lost or repeated across calls, at most ``max_frames`` a call; nothing waiting is []."""
    bus = raw.client()
    try:
        assert [m.arbitration_id for m in bus.recv_batch(8)] == [0x123]  # the greeting's
        assert bus.recv_batch(8) == []
        raw.write(b"".join(b"< frame %03X 1.0 %02X >" % (n, n) for n in range(1, 41)))
        got: list[can.Message] = []
        assert wait_for(lambda: got.extend(bus.recv_batch(16)) or len(got) >= 40)
        assert [m.arbitration_id for m in got] == list(range(1, 41))
        assert [bytes(m.data) for m in got] == [bytes([n]) for n in range(1, 41)]
        raw.write(b"".join(b"< frame %03X 1.0 >" % n for n in range(50, 60)))
        # One write of 10 short lines: one segment on loopback, all there once readable.
        assert select.select([bus._sock], [], [], 5.0)[0]
        first = bus.recv_batch(3)
        assert len(first) == 3  # the bound, with more waiting
        rest = bus.recv_batch(100) + bus.recv_batch(100)
        assert [m.arbitration_id for m in first + rest] == list(range(50, 60))
    finally:
        bus.shutdown()


def test_recv_batch_hands_out_the_frames_before_a_close_then_the_error(
        raw: RawServer) -> None:
    bus = raw.client(recv_chunk=20)  # one line per read: the close is met in the same call
    try:
        assert bus.recv(timeout=1.0) is not None
        raw.write(b"< frame 001 1.0 01 >< frame 002 1.0 02 >")
        assert raw.conn is not None
        raw.conn.close()
        raw.conn = None
        got: list[can.Message] = []
        err: list[Exception] = []

        def take() -> bool:
            try:
                got.extend(bus.recv_batch(8))
            except can.CanOperationError as e:
                err.append(e)
            return bool(err)

        assert wait_for(take)
        assert [m.arbitration_id for m in got] == [1, 2]
        assert re.search(rf"127\.0\.0\.1:{raw.port}.*'raw'", str(err[0]))
    finally:
        bus.shutdown()


def test_a_drain_hands_over_at_most_its_bound_and_the_rest_next_time_in_order(
        raw: RawServer) -> None:
    """A flooded bus cannot hold a control loop: one drain takes at most ``max_frames``."""
    from yor_host.hal.canbus import BusCounters, drain

    bus = raw.client()
    try:
        assert bus.recv(timeout=1.0) is not None  # the greeting's frame
        raw.write(b"".join(b"< frame %03X 1.0 01 >" % (n % 0x800) for n in range(300)))
        got: list[int] = []
        stats = BusCounters()
        assert wait_for(lambda: select.select([bus._sock], [], [], 0)[0] != [])
        time.sleep(0.05)  # the rest of the write on its way (loopback)
        assert drain(bus, lambda m: got.append(m.arbitration_id), 100, stats) == 100
        assert got == list(range(100))
        assert wait_for(lambda: drain(bus, lambda m: got.append(m.arbitration_id), 100,
                                      stats) == 0 and len(got) == 300)
        assert got == list(range(300)) and stats.rx_frames == 300
    finally:
        bus.shutdown()


def test_send_with_full_buffer_times_out_and_never_splits_a_line(raw: RawServer) -> None:
    bus = raw.client()
    try:
        assert raw.conn is not None
        with socket.socket(fileno=socket.dup(bus.fileno())) as same:  # the bus's own socket
            same.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
        msg = can.Message(arbitration_id=0x0205B801, data=bytes(range(8)))
        sent = 0
        t_fail = 0.0
        for _ in range(2_000_000):  # until the socket buffers are full
            t0 = time.monotonic()
            try:
                bus.send(msg, timeout=0.02)
            except can.CanOperationError as exc:
                t_fail = time.monotonic() - t0
                assert "send buffer full" in str(exc) and f"127.0.0.1:{raw.port}" in str(exc)
                break
            sent += 1
        else:
            pytest.fail("the socket never filled")
        assert t_fail < 1.0
        with pytest.raises(can.CanOperationError, match="send buffer full"):
            bus.send(msg, timeout=0.0)
        # The peer reads everything: whole lines only, each one a frame that was sent.
        conn = raw.conn
        conn.settimeout(0.2)
        data = b""
        while True:
            try:
                chunk = conn.recv(1 << 20)
            except TimeoutError:
                break
            if not chunk:
                break
            data += chunk
            bus.recv(timeout=0.0)  # finishes a line the last send wrote in part
        assert data.endswith(b">")
        lines = data[:-1].split(b">")
        assert len(lines) == sent
        for line in lines:
            assert wire(parse_send(line.decode()[1:].split())) == wire(msg)
        bus.send(msg, timeout=1.0)  # room again
    finally:
        bus.shutdown()


def test_a_line_written_in_part_is_finished_first(raw: RawServer) -> None:
    """The state a send leaves when its time ran out mid-line (rare on loopback, so made here:
    the first bytes written on the bus's own socket, the rest left pending)."""
    bus = raw.client()
    try:
        assert raw.conn is not None
        first = format_send(can.Message(arbitration_id=0x0205B801, data=bytes(range(8))))
        with socket.socket(fileno=socket.dup(bus.fileno())) as same:
            same.sendall(first[:11])
        bus._tx_pending = first[11:]
        bus.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x01"), 1.0)
        first_again = format_send(can.Message(arbitration_id=0x7FF, is_extended_id=False))
        with socket.socket(fileno=socket.dup(bus.fileno())) as same:
            same.sendall(first_again[:5])
        bus._tx_pending = first_again[5:]
        assert bus.recv(timeout=0.2) is not None  # the greeting frame; recv flushes too
        assert bus.recv(timeout=0.0) is None
        raw.conn.settimeout(2.0)
        data = b""
        while data.count(b">") < 3:
            data += raw.conn.recv(4096)
        lines = [parse_send(line.decode()[1:].split()) for line in data[:-1].split(b">")]
        assert [(m.arbitration_id, bytes(m.data)) for m in lines] == [
            (0x0205B801, bytes(range(8))), (0x123, b"\x01"), (0x7FF, b"")]
    finally:
        bus.shutdown()


# --- the parser alone: random frames, random chunking ---------------------------------------
def slots(m: can.Message) -> dict[str, object]:
    return {k: getattr(m, k) for k in can.Message.__slots__ if k != "__weakref__"}


def test_frames_built_fast_are_python_cans_messages(monkeypatch: pytest.MonkeyPatch) -> None:
    """Received frames skip Message.__init__ when python-can's slots are the known ones: every
    field equals what python-can's own decoder makes, and the fallback makes the same."""
    assert socketcand_bus._FAST_MESSAGE  # python-can as pinned: the fast path is what runs
    lines = [format_frame(can.Message(timestamp=1_766_000_000.25 + i,
                                      arbitration_id=m.arbitration_id,
                                      is_extended_id=m.is_extended_id, data=m.data))
             for i, m in enumerate(FRAMES)]
    stream = b"".join(line for line in lines if line is not None)
    fast: list[can.Message] = []
    FrameParser("swerve").feed(stream, fast)
    monkeypatch.setattr(socketcand_bus, "_FAST_MESSAGE", False)
    slow: list[can.Message] = []
    FrameParser("swerve").feed(stream, slow)
    ref = []
    for line in lines:
        assert line is not None
        m = convert_ascii_message_to_can_message(line.decode())
        m.channel = "swerve"
        ref.append(m)
    assert [slots(m) for m in fast] == [slots(m) for m in ref] == [slots(m) for m in slow]
    assert all(type(m.data) is bytearray and m.equals(r) for m, r in zip(fast, ref, strict=True))


frames_st = st.builds(
    lambda ext, ident, data, ts: can.Message(
        arbitration_id=ident & (0x1FFFFFFF if ext else 0x7FF), is_extended_id=ext, data=data,
        timestamp=ts),
    st.booleans(), st.integers(0, 0x1FFFFFFF), st.binary(max_size=8),
    st.integers(1, 2_000_000_000_000_000).map(lambda us: us / 1e6))


@settings(max_examples=60)
@given(st.lists(frames_st, max_size=40), st.lists(st.integers(1, 64), max_size=60),
       st.lists(st.integers(0, 40), max_size=5))
def test_parser_random_frames_random_chunks(frames: list[can.Message], cuts: list[int],
                                            junk_at: list[int]) -> None:
    lines = [format_frame(m) for m in frames]
    assert all(line is not None for line in lines)
    stream_lines: list[bytes] = [line for line in lines if line is not None]
    for pos in sorted(junk_at, reverse=True):
        stream_lines.insert(min(pos, len(stream_lines)), b"< junk line >")
    stream = b"".join(stream_lines)
    parser = FrameParser("ch")
    out: list[can.Message] = []
    i = 0
    for c in cuts:
        parser.feed(stream[i:i + c], out)
        i += c
    parser.feed(stream[i:], out)
    assert [wire(m) for m in out] == [wire(m) for m in frames]
    assert [m.timestamp for m in out] == [float(line.split()[3]) for line in stream_lines
                                          if line.startswith(b"< frame")]
    assert parser.malformed_lines == len(junk_at)
    assert parser.pending_bytes == 0
