"""The project's one way to open a CAN bus: from a configuration string.

Drivers take a bus URL from configuration and never know whether the bus is real or simulated:

``socketcan:CHANNEL``
    A kernel SocketCAN interface (the robot: ``socketcan:can0``). Needs Linux with SocketCAN.
``virtual:NAME``
    python-can's in-process ``virtual`` channel NAME (unit tests, lock-step simulation).
``socketcand://HOST:PORT/CHANNEL``
    A socketcand server (the simulator, ``hil_sim.socketcand.SocketcandServer``) serving CHANNEL,
    for buses shared between processes on this machine. HOST must be ``127.0.0.1`` or
    ``localhost`` (opened as 127.0.0.1): simulated CAN traffic never leaves the machine.
    ``::1`` is refused too (the socketcand clients speak IPv4 only). Opened with the project's
    lean client, :class:`yor_host.hal.socketcand_bus.SocketcandBus`; with the environment
    variable ``YOR_SOCKETCAND_CLIENT=python-can``, with python-can's own (for comparisons).

Anything else, or a URL with a missing or malformed part, raises :class:`BusUrlError` naming the
URL; a well-formed URL python-can cannot open (no SocketCAN in this kernel, no such interface)
raises :class:`BusOpenError` naming the URL, chained to python-can's own exception.

Once open, every driver reads with :func:`drain` (never blocks) and sends with
:func:`send_counted` (bounded wait), both counting into the driver's :class:`BusCounters`:
failures are counted and described, never raised into a control loop.
"""

from __future__ import annotations

import errno
import logging
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can

from yor_host.core.errors import ConfigError, DeviceError

SOCKETCAND_HOSTS = {"127.0.0.1": "127.0.0.1", "localhost": "127.0.0.1"}
# can.Message's fields (python-can 4.x). With exactly these slots (checked here, at import) a
# frame can be built without Message.__init__'s keyword handling (data_frame; the socketcand
# client's received frames): the same object for a fraction of the CPU.
MESSAGE_SLOTS = frozenset({"__weakref__", "arbitration_id", "bitrate_switch", "channel", "data",
                           "dlc", "error_state_indicator", "is_error_frame", "is_extended_id",
                           "is_fd", "is_remote_frame", "is_rx", "timestamp"})
FAST_MESSAGE = set(getattr(can.Message, "__slots__", ())) == MESSAGE_SLOTS
FORMS = "socketcan:CHANNEL, virtual:NAME or socketcand://127.0.0.1:PORT/CHANNEL"
SOCKETCAND_CLIENT_ENV = "YOR_SOCKETCAND_CLIENT"  # "python-can": python-can's socketcand client

# Network interface names are at most 15 characters (IFNAMSIZ 16 with the terminator).
_IFNAME = re.compile(r"[A-Za-z0-9_.\-]{1,15}")
# socketcand channel names travel inside "< open NAME >": no spaces, no angle brackets.
_CHANNEL = re.compile(r"[A-Za-z0-9_.\-]{1,64}")
_SOCKETCAND = re.compile(r"socketcand://(?P<host>\[[^\]]*\]|[^:/]*)(?::(?P<port>[^/]*))?(?P<rest>/.*)?")


class BusUrlError(ConfigError):
    """A CAN bus URL that is malformed, of an unknown kind, or refused (non-loopback host).

    A configuration error (the URL is a configuration value) whose one problem is keyed
    ``bus_url``; ``str()`` is the message."""

    def __init__(self, message: str) -> None:
        super().__init__([("bus_url", message)])


class BusOpenError(DeviceError):
    """A well-formed CAN bus URL that python-can failed to open."""


@dataclass
class BusCounters:
    """What a driver counts on its bus (see :func:`drain` and :func:`send_counted`)."""

    rx_frames: int = 0
    tx_frames: int = 0
    tx_errors: int = 0
    rx_errors: int = 0
    foreign_frames: int = 0  # frames on the bus that are not this driver's
    last_error: str = ""


@dataclass(frozen=True)
class BusSpec:
    """A parsed bus URL: the python-can interface and its arguments."""

    url: str
    interface: str  # "socketcan", "virtual" or "socketcand"
    channel: str
    host: str | None = None  # socketcand only (always "127.0.0.1")
    port: int | None = None  # socketcand only

    def kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``can.Bus``."""
        kw: dict[str, Any] = {"interface": self.interface, "channel": self.channel}
        if self.interface == "socketcand":
            kw["host"] = self.host
            kw["port"] = self.port
        return kw


def _loopback(host: str, url: str) -> str:
    h = host.strip()
    if h.startswith("[") and h.endswith("]"):
        h = h[1:-1]
    mapped = SOCKETCAND_HOSTS.get(h.lower())
    if mapped is not None:
        return mapped
    if h in ("::1", "0:0:0:0:0:0:0:1"):
        raise BusUrlError(
            f"CAN bus URL {url!r}: python-can's socketcand client is IPv4-only; use 127.0.0.1")
    raise BusUrlError(
        f"CAN bus URL {url!r}: socketcand host {host!r} refused; only 127.0.0.1 or localhost "
        "(simulated CAN traffic never leaves this machine)")


def socketcand_url(host: str, port: int, channel: str) -> str:
    """``socketcand://127.0.0.1:PORT/CHANNEL``; refuses a non-loopback host, bad port/channel."""
    url = f"socketcand://{host}:{port}/{channel}"
    h = _loopback(host, url)
    if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
        raise BusUrlError(f"CAN bus URL {url!r}: port must be an integer 1..65535")
    if not _CHANNEL.fullmatch(channel):
        raise BusUrlError(f"CAN bus URL {url!r}: channel must match {_CHANNEL.pattern}")
    return f"socketcand://{h}:{port}/{channel}"


def parse_bus_url(url: str) -> BusSpec:
    """Parse a bus URL (see the module docstring) without opening anything."""
    if not isinstance(url, str) or not url.strip():
        raise BusUrlError(f"CAN bus URL {url!r} is empty; expected {FORMS}")
    text = url.strip()
    if text.startswith("socketcand:"):
        m = _SOCKETCAND.fullmatch(text)
        if m is None or not m.group("host"):
            raise BusUrlError(f"CAN bus URL {url!r}: expected socketcand://127.0.0.1:PORT/CHANNEL")
        host = _loopback(m.group("host"), url)
        port_text = m.group("port")
        if port_text is None or not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
            raise BusUrlError(f"CAN bus URL {url!r}: port must be an integer 1..65535")
        rest = m.group("rest") or ""
        channel = rest[1:]
        if not _CHANNEL.fullmatch(channel):
            raise BusUrlError(
                f"CAN bus URL {url!r}: channel {channel!r} must match {_CHANNEL.pattern}")
        return BusSpec(url, "socketcand", channel, host, int(port_text))
    kind, sep, channel = text.partition(":")
    if not sep:
        raise BusUrlError(f"CAN bus URL {url!r} has no interface; expected {FORMS}")
    if kind == "socketcan":
        if not _IFNAME.fullmatch(channel):
            raise BusUrlError(
                f"CAN bus URL {url!r}: {channel!r} is not a network interface name (e.g. can0)")
        return BusSpec(url, "socketcan", channel)
    if kind == "virtual":
        if not channel or any(c.isspace() for c in channel):
            raise BusUrlError(f"CAN bus URL {url!r}: virtual channel name empty or with spaces")
        return BusSpec(url, "virtual", channel)
    raise BusUrlError(f"CAN bus URL {url!r}: unknown interface {kind!r}; expected {FORMS}")


def open_bus(url: str, **bus_kwargs: Any) -> can.BusABC:
    """Open the CAN bus a configuration string names (extra keyword arguments go to ``can.Bus``)."""
    spec = parse_bus_url(url)
    kw = spec.kwargs()
    clash = set(kw) & set(bus_kwargs)
    if clash:
        raise BusUrlError(f"CAN bus URL {url!r}: {sorted(clash)} come from the URL, not kwargs")
    # --- socketcand client (hal/socketcand_bus.py); YOR_SOCKETCAND_CLIENT=python-can for
    # python-can's own client (comparisons) ---
    if spec.interface == "socketcand":
        if os.environ.get(SOCKETCAND_CLIENT_ENV, "") != "python-can":
            from yor_host.hal.socketcand_bus import SocketcandBus

            assert spec.host is not None and spec.port is not None
            try:
                return SocketcandBus(spec.channel, spec.host, spec.port, **bus_kwargs)
            except (can.CanError, OSError, ValueError) as exc:
                raise BusOpenError(f"cannot open CAN bus {url!r} (socketcand): {exc}") from exc
        # python-can's client warns whenever a TCP read ends mid-frame, which is normal at
        # high frame rates; real trouble still surfaces as errors.
        logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)
    # --- end socketcand client ---
    try:
        return can.Bus(**kw, **bus_kwargs)
    except (can.CanError, OSError, ImportError, ValueError) as exc:
        raise BusOpenError(f"cannot open CAN bus {url!r} ({spec.interface}): {exc}"
                           + _socketcan_hint(spec, exc)) from exc


def _socketcan_hint(spec: BusSpec, exc: BaseException) -> str:
    """The cause and the fix of the two SocketCAN failures a builder meets first."""
    code = getattr(exc, "errno", None)
    if spec.interface != "socketcan" or code not in (errno.EAFNOSUPPORT, errno.ENODEV):
        return ""
    if code == errno.EAFNOSUPPORT:
        return ("; this kernel has no SocketCAN: on the robot load it (sudo modprobe can_raw; "
                "docs/can.md); off the robot run yor sim and use the bus URL it prints "
                f"(socketcand://127.0.0.1:PORT/{spec.channel})")
    return (f"; no network interface {spec.channel!r}: plug in its USB-CAN adapter and bring "
            f"it up (sudo scripts/can-up.sh {spec.channel}; ip -br link; docs/can.md)")


def recv_each(bus: can.BusABC, max_frames: int,
              out: list[can.Message] | None = None) -> list[can.Message]:
    """The frames waiting on ``bus``, at most ``max_frames``, one ``recv(0.0)`` at a time
    (never blocking), appended to ``out`` (a new list by default) and returned: a
    ``recv_batch`` for a bus that has none, or whose filters python-can's ``recv`` must apply.
    An error propagates; the frames read before it are in ``out``."""
    if out is None:
        out = []
    while len(out) < max_frames:
        msg = bus.recv(0.0)
        if msg is None:
            break
        out.append(msg)
    return out


def drain(bus: can.BusABC, handle: Callable[[can.Message], object], max_frames: int,
          stats: BusCounters, who: str = "") -> int:
    """Hand every frame already waiting on ``bus`` to ``handle``, never blocking; returns how
    many were read (added to ``stats.rx_frames``).

    A bus with ``recv_batch(max_frames)`` (the socketcand client, the runtime's reconnecting
    bus) hands over what it holds in one call rather than one ``recv`` per frame.
    At most ``max_frames`` per call, so a flooded bus cannot starve a control loop. A receive
    error ends the call: counted in ``stats.rx_errors``, its text (after ``who``) in
    ``stats.last_error``.
    """
    error = ""
    msgs: list[can.Message] = []
    try:
        batch = getattr(bus, "recv_batch", None)  # the socketcand client, the runtime's bus
        if batch is not None:
            msgs = batch(max_frames)
        else:
            recv_each(bus, max_frames, msgs)  # what it read before an error is in msgs
    except (can.CanError, OSError, ValueError) as exc:
        error = str(exc)
    for msg in msgs:
        handle(msg)
    count = len(msgs)
    stats.rx_frames += count
    if error:
        stats.rx_errors += 1
        stats.last_error = f"{who}receive failed: {error}"
    return count


def send_all_counted(bus: can.BusABC, msgs: list[can.Message], timeout_s: float,
                     stats: BusCounters, who: str = "") -> int:
    """:func:`send_counted` for each of ``msgs`` in order; returns how many were sent. A bus
    with ``send_many`` (the socketcand client) takes them in one write; any other, frame by
    frame. Each failure is counted and described as :func:`send_counted` does."""
    many = getattr(bus, "send_many", None)
    if many is None:
        return sum(send_counted(bus, m, timeout_s, stats, who) for m in msgs)
    try:
        reasons: list[str] = many(msgs, timeout=timeout_s)
    except (can.CanError, OSError, ValueError) as exc:
        reasons = [str(exc)] * len(msgs)
    sent = 0
    for msg, why in zip(msgs, reasons, strict=True):
        if not why:
            sent += 1
            continue
        stats.tx_errors += 1
        width = 10 if msg.is_extended_id else 5
        stats.last_error = f"{who}send {msg.arbitration_id:#0{width}x} failed: {why}"
    stats.tx_frames += sent
    return sent


def data_frame(arbitration_id: int, data: bytes) -> can.Message:
    """``can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=True)``, the
    same object (every field as __init__ sets it) without its keyword handling when
    :data:`FAST_MESSAGE`; the caller gives a valid 29-bit ID and at most 8 bytes (a driver's
    encoder made them: __init__ does not check them either)."""
    if not FAST_MESSAGE:
        return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=True)
    m = _new(can.Message)
    m.timestamp = 0.0
    m.arbitration_id = arbitration_id
    m.is_extended_id = True
    m.is_remote_frame = m.is_error_frame = m.is_fd = False
    m.bitrate_switch = m.error_state_indicator = False
    m.channel = None
    m.is_rx = True
    payload = m.data = bytearray(data)
    m.dlc = len(payload)
    return m


_new = object.__new__


def send_counted(bus: can.BusABC, msg: can.Message, timeout_s: float, stats: BusCounters,
                 who: str = "") -> bool:
    """Send one frame, waiting at most ``timeout_s``; True if sent (``stats.tx_frames``). A
    failure returns False, counted in ``stats.tx_errors`` and described (after ``who``) in
    ``stats.last_error``."""
    try:
        bus.send(msg, timeout=timeout_s)
    except (can.CanError, OSError, ValueError) as exc:
        stats.tx_errors += 1
        width = 10 if msg.is_extended_id else 5
        stats.last_error = f"{who}send {msg.arbitration_id:#0{width}x} failed: {exc}"
        return False
    stats.tx_frames += 1
    return True
