"""A lean socketcand client: a python-can bus over a socketcand server's raw mode, as a client.

:func:`yor_host.hal.canbus.open_bus` opens every ``socketcand://`` URL with :class:`SocketcandBus`
(the simulator's buses, served by ``hil_sim.socketcand.SocketcandServer``). It speaks the same
rawmode subset as python-can's own ``socketcand`` interface and decodes frames to the same
``can.Message`` values, with less work per frame (``bench/bench_socketcand.py`` measures both)::

    server: < hi >
    client: < open CHANNEL >        server: < ok >      (or < error REASON >)
    client: < rawmode >             server: < ok >
    client: < send ID DLC B0 .. >   (ID: 3 hex digits = 11-bit, 8 = 29-bit; DLC 0..8; a remote
                                     request is DLC > 0 with no bytes, the server's convention)
    server: < frame ID SECS.USECS HEXDATA >   (a CAN frame on the bus; HEXDATA maybe empty)
    server: < error ID SECS.USECS >           (a CAN error frame, decoded as python-can does)

Receiving: the socket is non-blocking; each ``recv`` syscall reads up to ``recv_chunk`` bytes
(64 KiB) and every complete line in it is parsed in one pass over bytes into a deque (a run of
well-formed frame lines is checked by one regular-expression match and split by one
``findall``; anything else goes line by line), so a control loop draining with
``recv(timeout=0.0)`` pays one ``recv`` syscall per burst and one that finds nothing, not a
``select`` + ``recv`` per ~25 frames. ``recv`` hands out a parsed frame without python-can's
per-call bookkeeping unless filters are set. ``recv(0.0)`` never blocks; a positive timeout
waits in ``select`` at most that long. Nothing is logged per read.

Robustness: a line that is not a frame (garbage, an unknown command, a bad ID, odd hex, more than
8 data bytes) is counted in ``malformed_lines`` and skipped; bytes with no ``>`` beyond
``max_line`` (256) are discarded and counted, so the buffer can neither grow nor get stuck. A
``< error REASON >`` reply (the server rejected a command) is counted in ``server_errors`` and
logged, not raised into the control loop. A connection the server closed (or reset) raises
``can.CanOperationError`` naming the server and the channel, on every later ``recv`` and ``send``
too (after the frames already received are handed out).

Sending: ``send(msg, timeout)`` writes one ``< send ... >`` line; ``send_many(msgs, timeout)``
writes the lines of several frames at once (one syscall; a driver's tick, through
:func:`yor_host.hal.canbus.send_all_counted`). With the socket's buffer full it
waits at most ``timeout`` (None: for ever, 0: not at all) and then raises
``can.CanOperationError``, as python-can's interfaces do; the frame is then not sent. A line
written only in part when the time ran out is finished first by the next ``send`` or ``recv`` (the
stream never carries half a command followed by another). Frames socketcand cannot carry (CAN FD,
more than 8 bytes, error frames, a remote request with DLC 0, an ID out of its range) raise
``can.CanOperationError`` naming the field and the limit, and nothing is sent.

TCP_NODELAY is set (python-can's ``tcp_tune``; the server sets it too, so no TCP_QUICKACK
is needed). A refused connection fails at once (nothing listens on that loopback port; python-can's
client retries it for 10 s); other connect errors are retried for ``connect_timeout_s``; the
handshake must finish within ``handshake_timeout_s``.
"""

from __future__ import annotations

import binascii
import logging
import re
import select
import socket
import threading
import time
from collections import deque
from typing import Any

import can

from yor_host.hal.canbus import FAST_MESSAGE, recv_each

log = logging.getLogger(__name__)

MAX_LINE = 256  # bytes without '>' before they are discarded (a frame line is at most ~60)
RECV_CHUNK = 65536

# Frame lines as socketcand and the project's server write them, IDs and data in range: the
# fast path checks a whole chunk of them with one match and extracts them with one findall.
_EXACT = (rb"< frame ([0-7][0-9A-Fa-f]{2}|[01][0-9A-Fa-f]{7}) (\d{1,20}\.\d{1,9}) "
          rb"((?:[0-9A-Fa-f]{2}){0,8}) >")
_ONE_EXACT = re.compile(_EXACT)
_ALL_EXACT = re.compile(rb"(?:< frame (?:[0-7][0-9A-Fa-f]{2}|[01][0-9A-Fa-f]{7}) \d{1,20}\.\d{1,9} "
                        rb"(?:[0-9A-Fa-f]{2}){0,8} >)+")
# One frame line with any whitespace, from its '<' up to (not including) its '>'.
_FRAME = re.compile(
    rb"\s*<\s*frame\s+([0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})\s+(\d+(?:\.\d*)?)\s+([0-9A-Fa-f]*)\s*")
_ERROR_FRAME = re.compile(rb"\s*<\s*error\s+([0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})\s+(\d+(?:\.\d*)?)\s*")


# A received frame is built without Message.__init__'s keyword handling when can.Message has
# exactly python-can 4.x's slots (yor_host.hal.canbus checks, at import): the same object, for
# about half the CPU; otherwise through __init__.
_FAST_MESSAGE = FAST_MESSAGE


def received_frame(timestamp: float, ident: int, data: bytearray, extended: bool,
                   channel: Any) -> can.Message:
    """The ``can.Message`` python-can's socketcand client makes for a ``< frame >`` line."""
    if not _FAST_MESSAGE:
        return can.Message(timestamp=timestamp, arbitration_id=ident, data=data, dlc=len(data),
                           is_extended_id=extended, is_rx=True, channel=channel)
    m = _new(can.Message)
    m.timestamp = timestamp
    m.arbitration_id = ident
    m.is_extended_id = extended
    m.is_remote_frame = False
    m.is_error_frame = False
    m.channel = channel
    m.is_fd = False
    m.is_rx = True
    m.bitrate_switch = False
    m.error_state_indicator = False
    m.data = data
    m.dlc = len(data)
    return m


_new = object.__new__


def _log_count(n: int) -> bool:
    """Whether the ``n``-th occurrence of a problem is worth a log line."""
    return n in (1, 10, 100) or n % 10_000 == 0


class FrameParser:
    """Turns the bytes a socketcand server sends in raw mode into ``can.Message`` values.

    :meth:`feed` takes any chunk of the stream (a frame may be split at any byte) and appends
    every frame completed by it. Counts what it skips: ``malformed_lines`` (lines that are not a
    frame, each also in ``last_malformed``), ``discarded_bytes`` (an unterminated line beyond
    ``max_line``), ``server_errors`` (``< error REASON >`` replies, ``last_server_error``)."""

    def __init__(self, channel: Any = None, max_line: int = MAX_LINE) -> None:
        self.channel = channel
        self.max_line = max_line
        self.frames = 0
        self.malformed_lines = 0
        self.discarded_bytes = 0
        self.server_errors = 0
        self.last_malformed = b""
        self.last_server_error = ""
        self._tail = b""

    @property
    def pending_bytes(self) -> int:
        """Bytes of an unfinished line held for the next chunk."""
        return len(self._tail)

    def feed(self, data: bytes, out: deque[can.Message] | list[can.Message]) -> int:
        """Parse ``data`` (after what is held from earlier chunks); append the frames to
        ``out``; return how many were appended."""
        buf = self._tail + data if self._tail else data
        end = buf.rfind(b">")
        if end < 0:
            self._tail = self._bounded(buf)
            return 0
        rest = buf[end + 1:]
        self._tail = self._bounded(rest) if rest else b""
        channel = self.channel
        unhex = binascii.a2b_hex
        append = out.append
        n = 0
        region = buf[: end + 1]
        if _ALL_EXACT.fullmatch(region) is not None:  # only well-formed frames: the usual case
            if _FAST_MESSAGE:  # received_frame, inlined
                new, message = _new, can.Message
                for ident_s, stamp_s, hex_s in _ONE_EXACT.findall(region):
                    f = new(message)
                    f.timestamp = float(stamp_s)
                    f.arbitration_id = int(ident_s, 16)
                    f.is_extended_id = len(ident_s) == 8
                    f.is_remote_frame = f.is_error_frame = f.is_fd = False
                    f.bitrate_switch = f.error_state_indicator = False
                    f.channel = channel
                    f.is_rx = True
                    payload = f.data = bytearray(unhex(hex_s))
                    f.dlc = len(payload)
                    append(f)
            else:
                for ident_s, stamp_s, hex_s in _ONE_EXACT.findall(region):
                    append(received_frame(float(stamp_s), int(ident_s, 16),
                                          bytearray(unhex(hex_s)), len(ident_s) == 8, channel))
            n = region.count(b">")  # one per line, every line a frame
            self.frames += n
            return n
        lax = _FRAME.fullmatch
        for piece in buf[:end].split(b">"):
            m = lax(piece)
            if m is None:
                msg = self._other(piece)
                if msg is None:
                    continue
            else:
                ident_s, stamp_s, hex_s = m.groups()
                ident = int(ident_s, 16)
                extended = len(ident_s) == 8
                if len(hex_s) > 16 or len(hex_s) & 1 or ident > (0x1FFFFFFF if extended
                                                                   else 0x7FF):
                    self._malformed(piece)
                    continue
                msg = received_frame(float(stamp_s), ident, bytearray(unhex(hex_s)), extended,
                                     channel)
            append(msg)
            n += 1
        self.frames += n
        return n

    def _bounded(self, tail: bytes) -> bytes:
        if len(tail) <= self.max_line:
            return tail
        # Keep a line that may still be starting near the end; drop the rest, counted.
        start = tail.rfind(b"<")
        keep = tail[start:] if start >= 0 and len(tail) - start <= self.max_line else b""
        self.discarded_bytes += len(tail) - len(keep)
        self._malformed(tail[: self.max_line])
        return keep

    def _malformed(self, piece: bytes) -> None:
        self.malformed_lines += 1
        self.last_malformed = piece[:80]
        if _log_count(self.malformed_lines):
            log.warning("socketcand channel %s: malformed line %r skipped (%d so far)",
                        self.channel, piece[:80], self.malformed_lines)

    def _other(self, piece: bytes) -> can.Message | None:
        """Anything but a well-formed frame line: garbage before a line, an error frame, a
        server reply; None when nothing is to be handed out."""
        start = piece.rfind(b"<")
        if start < 0:
            if piece.strip():
                self._malformed(piece)
            return None
        if start > 0 and piece[:start].strip():
            self._malformed(piece[:start])  # garbage, then (maybe) a good line
            piece = piece[start:]
            out: list[can.Message] = []
            tail, self._tail = self._tail, b""
            self.frames -= self.feed(piece + b">", out)  # counted again by the caller
            self._tail = tail
            return out[0] if out else None
        m = _ERROR_FRAME.fullmatch(piece)
        if m is not None:
            ident_s, stamp_s = m.groups()
            # As python-can's client: socketcand carries no error details; one zero byte.
            return can.Message(timestamp=float(stamp_s),
                               arbitration_id=int(ident_s, 16) & 0x1FFFFFFF, is_error_frame=True,
                               data=bytearray([0]), dlc=1, is_extended_id=True, is_rx=True,
                               channel=self.channel)
        words = piece.split()
        if len(words) >= 2 and words[0] == b"<" and words[1] == b"error":
            self.server_errors += 1
            self.last_server_error = b" ".join(words[2:]).decode("ascii", "replace")
            if _log_count(self.server_errors):
                log.warning("socketcand channel %s: server error %r (%d so far)", self.channel,
                            self.last_server_error, self.server_errors)
            return None
        self._malformed(piece)
        return None


def format_send(msg: can.Message) -> bytes:
    """The ``< send ... >`` line for ``msg``; ``can.CanOperationError`` (naming the field and
    the limit) for a frame socketcand cannot carry."""
    ident = msg.arbitration_id
    if msg.is_fd:
        raise can.CanOperationError("socketcand carries classic CAN only: is_fd must be False")
    if msg.is_error_frame:
        raise can.CanOperationError("socketcand cannot send error frames: is_error_frame")
    if msg.is_extended_id:
        if not 0 <= ident <= 0x1FFFFFFF:
            raise can.CanOperationError(
                f"arbitration_id {ident:#x} out of range 0..0x1FFFFFFF (extended)")
        ident_b = b"%08X" % ident
    else:
        if not 0 <= ident <= 0x7FF:
            raise can.CanOperationError(
                f"arbitration_id {ident:#x} out of range 0..0x7FF (standard)")
        ident_b = b"%03X" % ident
    if msg.is_remote_frame:
        dlc = msg.dlc
        if not 1 <= dlc <= 8:
            raise can.CanOperationError(
                f"remote frame dlc {dlc} out of range 1..8 (socketcand tells a remote request "
                "from a data frame only by DLC > 0 with no data bytes)")
        return b"< send %s %d >" % (ident_b, dlc)
    data = msg.data
    n = len(data)
    if n > 8:
        raise can.CanOperationError(f"data length {n} > 8 (socketcand carries classic CAN)")
    if n == 0:
        return b"< send %s 0 >" % ident_b
    return b"< send %s %d %s >" % (ident_b, n, binascii.b2a_hex(bytes(data), b" ").upper())


class SocketcandBus(can.BusABC):
    """A CAN bus served by a socketcand server (see the module docstring).

    ``channel``: the server's channel name; ``host``/``port``: the server (IPv4).
    ``stats()`` reports the counters."""

    def __init__(self, channel: str, host: str, port: int, *, can_filters: Any = None,
                 connect_timeout_s: float = 10.0, handshake_timeout_s: float = 5.0,
                 tcp_nodelay: bool = True, recv_chunk: int = RECV_CHUNK,
                 max_line: int = MAX_LINE, **kwargs: Any) -> None:
        self.channel = channel
        self.server = f"{host}:{port}"
        self.channel_info = f"socketcand on {channel}@{host}:{port} (yor_host client)"
        self._where = f"socketcand server {self.server} (channel {channel!r})"
        self._recv_chunk = recv_chunk
        self._rx: deque[can.Message] = deque()
        self._parser = FrameParser(channel, max_line)
        self._tx_lock = threading.Lock()
        self._rx_lock = threading.Lock()
        self._tx_pending = b""
        self._lost: str = ""  # why the connection is gone ("" while it is up)
        self.frames_sent = 0
        self._sock = self._connect(host, port, connect_timeout_s)
        try:
            if tcp_nodelay:
                self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._handshake(channel, handshake_timeout_s)
            self._sock.setblocking(False)
        except BaseException:
            self._sock.close()
            raise
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    # --- connection ----------------------------------------------------------------------
    def _connect(self, host: str, port: int, timeout_s: float) -> socket.socket:
        deadline = time.monotonic() + timeout_s
        while True:
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.settimeout(max(0.05, min(1.0, deadline - time.monotonic())))
            try:
                sock.connect((host, port))
                return sock
            except OSError as exc:
                sock.close()
                if isinstance(exc, ConnectionRefusedError):  # nothing listens: nothing to wait for
                    raise can.CanInitializationError(
                        f"{self._where}: cannot connect: nothing listens on that port ({exc}): "
                        "is yor sim running? use the URL it prints (the port changes per "
                        "run)") from exc
                if time.monotonic() >= deadline:
                    raise can.CanInitializationError(
                        f"{self._where}: cannot connect within {timeout_s:g} s: {exc}") from exc
                time.sleep(0.05)

    def _handshake(self, channel: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        held = b""

        def expect(what: bytes, step: str) -> None:
            nonlocal held
            while b">" not in held:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise can.CanInitializationError(
                        f"{self._where}: no reply to {step} within {timeout_s:g} s")
                self._sock.settimeout(left)
                try:
                    data = self._sock.recv(4096)
                except OSError as exc:
                    raise can.CanInitializationError(f"{self._where}: {step}: {exc}") from exc
                if not data:
                    raise can.CanInitializationError(
                        f"{self._where}: closed the connection during {step}")
                held += data
                if len(held) > MAX_LINE and b">" not in held:
                    raise can.CanInitializationError(
                        f"{self._where}: {step}: reply longer than {MAX_LINE} bytes")
            end = held.index(b">")
            line, held = held[: end + 1], held[end + 1:]
            if line.split() != what.split():
                text = line.decode("ascii", "replace").strip()
                raise can.CanInitializationError(
                    f"{self._where}: {step}: expected {what.decode()!r}, got {text!r}")

        expect(b"< hi >", "greeting")
        self._sock.sendall(b"< open %s >" % channel.encode("ascii"))
        expect(b"< ok >", f"open {channel}")
        self._sock.sendall(b"< rawmode >")
        expect(b"< ok >", "rawmode")
        if held:  # frames right behind the rawmode reply
            self._parser.feed(held, self._rx)

    def _fail(self, why: str, exc: BaseException | None = None) -> can.CanOperationError:
        if not self._lost:
            self._lost = f"{self._where}: {why}"
            log.warning("%s", self._lost)
        err = can.CanOperationError(self._lost)
        if exc is not None:
            err.__cause__ = exc
        return err

    # --- receiving -----------------------------------------------------------------------
    def _read(self, timeout: float | None) -> can.Message | None:
        """The next frame, reading the socket when none is parsed yet; None after ``timeout``
        (0: one non-blocking read at most)."""
        rx = self._rx
        with self._rx_lock:
            if rx:
                return rx.popleft()
            deadline = None
            sock = self._sock
            while True:
                if self._lost:
                    raise can.CanOperationError(self._lost)
                self._finish_pending_send()
                try:
                    data = sock.recv(self._recv_chunk)
                except BlockingIOError:
                    if timeout is not None and timeout <= 0.0:
                        return None
                    if deadline is None:
                        wait = timeout
                        if timeout is not None:
                            deadline = time.monotonic() + timeout
                    else:
                        wait = deadline - time.monotonic()
                        if wait <= 0.0:
                            return None
                    try:
                        select.select([sock], [], [], wait)
                    except (OSError, ValueError) as exc:
                        raise self._fail(f"receive failed: {exc}", exc) from exc
                    continue
                except OSError as exc:
                    raise self._fail(f"receive failed: {exc}", exc) from exc
                if not data:
                    raise self._fail("closed the connection")
                if self._parser.feed(data, rx):
                    return rx.popleft()
                # part of a line only: the rest may be there already

    def _finish_pending_send(self) -> None:
        """A line a send left half written goes on now, without waiting (for room in the
        buffer or for a sender holding the lock): a reader must not wait on the writer."""
        if self._tx_pending and self._tx_lock.acquire(blocking=False):
            try:
                self._flush_pending(0.0)
            finally:
                self._tx_lock.release()

    def recv_batch(self, max_frames: int) -> list[can.Message]:
        """Every frame already waiting, at most ``max_frames``, never blocking: those parsed
        earlier first, then what the socket holds now (read until it has nothing more), so a
        driver draining its bus each period pays one call rather than one ``recv`` per frame.
        ``can.CanOperationError`` when the connection is gone (as :meth:`recv`). With filters
        set, :meth:`recv`'s own path frame by frame (python-can applies them)."""
        if self._filters is not None:
            return recv_each(self, max_frames)
        rx = self._rx
        with self._rx_lock:
            if len(rx) < max_frames and not self._lost:
                self._finish_pending_send()
                sock, chunk, feed = self._sock, self._recv_chunk, self._parser.feed
                while len(rx) < max_frames:
                    try:
                        data = sock.recv(chunk)
                    except BlockingIOError:
                        break
                    except OSError as exc:
                        err = self._fail(f"receive failed: {exc}", exc)
                        if rx:
                            break  # the frames read before it first; the error next call
                        raise err from exc
                    if not data:
                        err = self._fail("closed the connection")
                        if rx:
                            break
                        raise err
                    feed(data, rx)
                    if len(data) < chunk:
                        break  # the socket is empty (the next read would only say so)
            if not rx:
                if self._lost:
                    raise can.CanOperationError(self._lost)
                return []
            if len(rx) <= max_frames:
                out = list(rx)
                rx.clear()
                return out
            return [rx.popleft() for _ in range(max_frames)]

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self._read(timeout), False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """As ``can.BusABC.recv`` (which it uses when filters are set), without its per-call
        overhead otherwise: the frame parsed earliest, or one read of the socket."""
        if self._filters is not None:
            return super().recv(timeout)
        rx = self._rx
        if rx:
            try:
                return rx.popleft()
            except IndexError:  # another thread took it
                pass
        return self._read(timeout)

    # --- sending -------------------------------------------------------------------------
    def _write(self, data: bytes, timeout: float | None) -> int:
        """Write what fits within ``timeout``; return how many bytes went out."""
        view = memoryview(data)
        done = 0
        deadline = None if timeout is None else time.monotonic() + timeout
        sock = self._sock
        while True:
            try:
                done += sock.send(view[done:])
            except BlockingIOError:
                pass
            except OSError as exc:
                raise self._fail(f"send failed: {exc}", exc) from exc
            if done == len(data):
                return done
            if deadline is None:
                wait = None
            else:
                wait = deadline - time.monotonic()
                if wait <= 0:
                    return done
            try:
                select.select([], [sock], [], wait)
            except (OSError, ValueError) as exc:
                raise self._fail(f"send failed: {exc}", exc) from exc

    def _flush_pending(self, timeout: float | None) -> bool:
        if self._tx_pending:
            n = self._write(self._tx_pending, timeout)
            self._tx_pending = self._tx_pending[n:]
        return not self._tx_pending

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send ``msg``, waiting at most ``timeout`` s (None: no limit) for room in the socket's
        buffer; ``can.CanOperationError`` if there was none (the frame is not sent), the
        connection is gone, or socketcand cannot carry the frame."""
        self._send_lines(format_send(msg), 1, timeout)

    def send_many(self, msgs: list[can.Message], timeout: float | None = None) -> list[str]:
        """Send ``msgs`` in order as one write (one syscall where ``send`` would make one per
        frame); returns, per frame, "" if it went or why not. A frame socketcand cannot carry
        is refused (its reason) and the others go; a full buffer, a lost connection: every
        frame's reason, as ``send`` would raise it for each. A write that got out in part is
        finished before anything else is written (as ``send``'s)."""
        reasons = [""] * len(msgs)
        lines = []
        for k, msg in enumerate(msgs):
            try:
                lines.append(format_send(msg))
            except can.CanOperationError as exc:
                reasons[k] = str(exc)
        if lines:
            try:
                self._send_lines(b"".join(lines), len(lines), timeout)
            except can.CanOperationError as exc:
                reasons = [r or str(exc) for r in reasons]
        return reasons

    def _send_lines(self, line: bytes, frames: int, timeout: float | None) -> None:
        """Write ``line`` (``frames`` whole ``< send >`` commands) as :meth:`send` describes."""
        with self._tx_lock:
            if self._lost:
                raise can.CanOperationError(self._lost)
            if not self._tx_pending:
                try:  # the usual case: room in the buffer, the whole line in one syscall
                    n = self._sock.send(line)
                except BlockingIOError:
                    n = 0
                except OSError as exc:
                    raise self._fail(f"send failed: {exc}", exc) from exc
                if n == len(line):
                    self.frames_sent += frames
                    return
                line = line[n:]
                if n:  # this frame is on its way: the rest must follow before anything else
                    self._tx_pending = line
                    self._flush_pending(timeout)
                    self.frames_sent += frames
                    return
            deadline = None if timeout is None else time.monotonic() + timeout
            if not self._flush_pending(timeout):
                raise can.CanOperationError(
                    f"{self._where}: send buffer full for {timeout:g} s; frame not sent")
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            n = self._write(line, left)
            if n == 0:
                raise can.CanOperationError(
                    f"{self._where}: send buffer full for {timeout:g} s; frame not sent")
            if n < len(line):
                self._tx_pending = line[n:]  # finished before anything else is written
            self.frames_sent += frames

    # --- the rest ------------------------------------------------------------------------
    @property
    def rx_pending_bytes(self) -> int:
        """Bytes of a frame line received in part, waiting for the rest."""
        return self._parser.pending_bytes

    def fileno(self) -> int:
        return self._sock.fileno()

    def stats(self) -> dict[str, Any]:
        p = self._parser
        return {"frames_received": p.frames, "frames_sent": self.frames_sent,
                "malformed_lines": p.malformed_lines, "discarded_bytes": p.discarded_bytes,
                "server_errors": p.server_errors, "last_server_error": p.last_server_error,
                "connection": self._lost or "up"}

    def shutdown(self) -> None:
        """Close the connection (idempotent); later ``recv``/``send`` raise."""
        if self._is_shutdown:
            return
        super().shutdown()
        if not self._lost:
            self._lost = f"{self._where}: bus shut down"
        try:
            self._sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._sock.close()
