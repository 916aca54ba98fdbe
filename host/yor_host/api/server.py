"""The robot's network interface: ZeroMQ sockets in front of a :class:`SupervisorLink`.

Three sockets, bound on ``api.bind`` (loopback by default):

- requests (ROUTER, ``api.request_port``): every request (yor_client.messages) is answered with a
  ``Reply``, accepted or refused naming the subsystem, field, value and limit. The server thread
  handles a request as it arrives, so the answer is bounded by the link's lock wait
  (``api.reply_timeout_s``) plus decoding; nothing queues behind a busy runtime.
- state (PUB, ``api.state_port``): ``RobotState`` from ``link.state()`` at ``api.state_rate_hz``,
  topic ``state``.
- e-stop (ROUTER, ``api.estop_port``): ``EStop`` from any authenticated client at any time, no
  lease needed; its own socket so a flood of requests never delays it.

Sensor inputs (``slam_pose``, ``depth_cloud``) arrive on the request socket like every request,
from a source named in ``api.sensor_sources``, without a lease (under CURVE, as the key's name),
and are answered like every request. Replays and stale messages are refused per connection and
source (a :class:`~yor_client.messages.CommandGuard`, as for a lease). A depth cloud is held to
its own limits (``api.max_cloud_points``, ``api.max_cloud_message_bytes``; every other request to
``api.max_array_elements`` and ``api.max_message_bytes``); the link stamps it with the robot's
clock on arrival minus the sender's ``age_s``.

Leases: a named source (``api.*_sources`` map names to the supervisor's teleop / navigation /
policy) acquires a lease on a set of subsystems with a timeout. Commands name their lease; the
server re-submits each lease's last command per subsystem to the supervisor every state period
(a target or a velocity stands while the lease lives), so the supervisor's command watchdog
(``safety.*_timeout_s``) stops a subsystem only if this server stops. A lease with no command or
renewal for its timeout expires: the server submits each of its subsystems' ``stop_command()``
through the supervisor from the lease's source (and cancels navigation), then forgets it. Standing
commands of a subsystem that leaves ENABLED (e-stop, fault, disable) are dropped: after a reset
nothing resumes by itself.

Security: a bind address other than loopback requires CURVE (``api.curve = true``); the server's
keypair is ``keys/server.key_secret`` and the authorized clients' public keys ``keys/authorized/
*.key`` in the configuration directory (``yor keys``), enforced by pyzmq's ThreadAuthenticator on
all three sockets. A client without an authorized key never completes the handshake: its requests
are never read. Under CURVE a client speaks only as its key's name: ``authorized/cli.key``'s holder
may acquire leases, enable and reset as the source ``cli`` and as no other, so a policy's key can
never claim an operator's name.
"""

from __future__ import annotations

import logging
import math
import secrets
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, cast

import zmq
import zmq.auth
from yor_client import messages as m
from yor_client.errors import MessageError
from zmq.auth.thread import ThreadAuthenticator

from yor_host.api.link import BusyError, SupervisorLink
from yor_host.commands import ArmCommand, GripperCommand, LiftCommand, Source
from yor_host.config.api import ApiConfig
from yor_host.core import resources
from yor_host.core.errors import (
    CommandError,
    ConfigError,
    ProtocolError,
    ResourceNotFoundError,
    YorError,
)
from yor_host.kinematics.swerve import ChassisSpeeds
from yor_host.runtime.reach import REACH_SUBSYSTEMS

__all__ = ["ApiServer", "Lease", "WireError", "keys_dir"]

log = logging.getLogger(__name__)

MAX_FRAMES = 17  # a header and at most 16 array frames per request
# pyzmq's flags are enums: send_multipart / recv_multipart combine them per frame (an enum `|`
# each, ~20 us a state message of 12 frames); the server's own loops pass these plain ints.
_NOBLOCK: Final[int] = int(zmq.NOBLOCK)
_MORE: Final[int] = int(zmq.SNDMORE | zmq.NOBLOCK)
_RCVMORE: Final[int] = int(zmq.RCVMORE)
_EVENTS: Final[int] = int(zmq.EVENTS)
_POLLIN: Final[int] = int(zmq.POLLIN)
MAX_SENSOR_GUARDS = 64  # (connection, sensor source) pairs remembered for replay / stale checks
BUSY_LOG_S = 5.0  # a state message skipped while the runtime is busy: said at most this often
_SENSORS: Final = (m.SlamPose, m.DepthCloud)


class WireError(ProtocolError):
    """A request that does not decode (yor_client's MessageError, on the robot's error root)."""

    def __init__(self, e: MessageError) -> None:
        self.field = e.field
        self.limit = e.limit
        self.value = e.value
        super().__init__(str(e))


def keys_dir() -> Path:
    """Where the server's keypair and the authorized client keys live."""
    return resources.config_dir() / "keys"


@dataclass
class Lease:
    id: str
    name: str
    source: Source
    subsystems: tuple[str, ...]
    timeout_s: float
    last_s: float
    guard: m.CommandGuard
    standing: dict[str, Any] = field(default_factory=dict)
    holding: set[str] = field(default_factory=set)  # arms whose EE it holds in the world
    reaching: bool = False  # a whole-body goal in the world (ArmPoseWorld) is its command


class ApiServer:
    """The ZeroMQ server: ``start()`` binds (or refuses, naming the rule) and runs its thread."""

    def __init__(self, link: SupervisorLink, cfg: ApiConfig, *, keys: Path | None = None,
                 context: zmq.Context[Any] | None = None) -> None:
        self.link = link
        self.cfg = cfg
        self.keys = keys
        self.ctx: zmq.Context[Any] = context or zmq.Context.instance()
        self.request_limits = m.Limits(cfg.max_message_bytes, cfg.max_array_elements,
                                       "api.max_array_elements / api.max_message_bytes")
        self.cloud_limits = m.Limits(cfg.max_cloud_message_bytes, 3 * cfg.max_cloud_points,
                                     f"api.max_cloud_points = {cfg.max_cloud_points} points of "
                                     "3 / api.max_cloud_message_bytes")
        self.sensor_guards: dict[tuple[bytes, str], m.CommandGuard] = {}
        self.leases: dict[str, Lease] = {}
        self.expired: dict[str, str] = {}  # lease id -> why it ended (for the refusal's text)
        self.events: list[tuple[float, str]] = []
        self.stats = {"requests": 0, "refused": 0, "published": 0, "estops": 0, "sensor": 0,
                      "skipped_busy": 0}
        self._busy_logged_s = -math.inf
        self.endpoints: dict[str, str] = {}
        self.identities: dict[str, str] = {}  # CURVE: z85 public key -> its key file's name
        self._auth: ThreadAuthenticator | None = None
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self._sockets: list[zmq.Socket[Any]] = []
        self._peer: str | None = None  # the key name of the request being handled (CURVE)
        self._ident = b""  # the routing identity (connection) of the request being handled

    # -- life cycle ----------------------------------------------------------------------------
    def start(self) -> ApiServer:
        cfg = self.cfg
        if not cfg.loopback and not cfg.curve:
            raise ConfigError([("api.curve", f"api.bind = {cfg.bind!r} is not loopback: binding "
                                             "any other address requires api.curve = true "
                                             "(authorized client keys; yor keys)")])
        curve: tuple[bytes, bytes] | None = None
        if cfg.curve:
            curve = self._start_auth()
        try:
            # The request socket also takes depth clouds. The decoder holds each message type
            # to its own limits and refuses naming them; ZeroMQ's frame limit, twice the larger
            # one, drops (disconnects) only a sender far beyond them, unread.
            self.router = self._bind(zmq.ROUTER, "request", cfg.request_port, curve,
                                     2 * max(cfg.max_message_bytes, cfg.max_cloud_message_bytes))
            self.pub = self._bind(zmq.PUB, "state", cfg.state_port, curve)
            self.estop_sock = self._bind(zmq.ROUTER, "estop", cfg.estop_port, curve)
        except BaseException:
            self._close()
            raise
        self._running.set()
        self._thread = threading.Thread(target=self._run, name="yor-api", daemon=True)
        self._thread.start()
        return self

    def _start_auth(self) -> tuple[bytes, bytes]:
        base = self.keys or keys_dir()
        secret = base / "server.key_secret"
        authorized = base / "authorized"
        if not secret.is_file():
            raise ResourceNotFoundError(f"api.curve = true needs the server's keypair {secret}: "
                                        "make it with `yor keys server`")
        if not authorized.is_dir():
            raise ResourceNotFoundError(f"api.curve = true needs the authorized client keys in "
                                        f"{authorized}: `yor keys client NAME`, then `yor keys "
                                        "authorize NAME.key`")
        public, secret_key = zmq.auth.load_certificate(secret)
        if secret_key is None:
            raise ConfigError([("api.curve", f"{secret} holds no secret key")])
        # Each authorized key's name is the source name its holder speaks as.
        for path in sorted(authorized.glob("*.key")):
            key, _ = zmq.auth.load_certificate(path)
            self.identities[key.decode("ascii")] = path.stem  # z85 text, as User-Id
        auth = ThreadAuthenticator(self.ctx)
        auth.start()
        auth.configure_curve(domain="*", location=str(authorized))
        self._auth = auth
        return public, secret_key

    def _bind(self, kind: int, name: str, port: int, curve: tuple[bytes, bytes] | None,
              max_bytes: int | None = None) -> zmq.Socket[Any]:
        sock: zmq.Socket[Any] = self.ctx.socket(kind)
        self._sockets.append(sock)
        sock.linger = 0
        if kind == zmq.ROUTER:
            sock.setsockopt(zmq.MAXMSGSIZE, max_bytes or self.cfg.max_message_bytes)
        else:
            sock.sndhwm = 100
        if curve is not None:
            sock.curve_publickey, sock.curve_secretkey = curve
            sock.curve_server = True
        host = self.cfg.bind
        if ":" in host:
            sock.ipv6 = True
            host = f"[{host}]"
        try:
            sock.bind(f"tcp://{host}:{port or '*'}")
        except zmq.ZMQError as e:
            raise ConfigError([(f"api.{name}_port", f"cannot bind tcp://{host}:{port} for the "
                                                    f"{name} socket: {e}")]) from e
        self.endpoints[name] = sock.getsockopt_string(zmq.LAST_ENDPOINT)
        return sock

    def stop(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._close()

    def _close(self) -> None:
        for s in self._sockets:
            s.close(linger=0)
        self._sockets.clear()
        if self._auth is not None:
            self._auth.stop()
            self._auth = None

    def __enter__(self) -> ApiServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- the loop ------------------------------------------------------------------------------
    def _run(self) -> None:
        poller = zmq.Poller()
        poller.register(self.router, zmq.POLLIN)
        poller.register(self.estop_sock, zmq.POLLIN)
        period = 1.0 / self.cfg.state_rate_hz
        next_tick = time.monotonic()
        while self._running.is_set():
            wait_ms = max(0.0, (next_tick - time.monotonic()) * 1000.0)
            ready = dict(poller.poll(int(wait_ms) + 1 if wait_ms > 0 else 0))
            # The e-stop socket first, every time round.
            if self.estop_sock in ready:
                self._drain(self.estop_sock, self._handle_estop)
            if self.router in ready:
                self._drain(self.router, self._handle_request)
            now = time.monotonic()
            if now >= next_tick:
                try:
                    self._tick()
                except BusyError as e:  # the runtime's lock held long (a device connecting)
                    self._busy_tick(now, e)
                except Exception:  # the server must stay up: report and carry on
                    log.exception("api: state tick failed")
                next_tick += period
                if next_tick < now - period:  # fell far behind: don't burst to catch up
                    next_tick = now + period

    def _busy_tick(self, now: float, e: BusyError) -> None:
        """A state message skipped because the runtime held its lock past the reply bound:
        counted (``stats["skipped_busy"]``) and said once per ``BUSY_LOG_S``, not per tick."""
        self.stats["skipped_busy"] += 1
        if now - self._busy_logged_s >= BUSY_LOG_S:
            self._busy_logged_s = now
            log.warning("api: state message skipped (%d so far): %s",
                        self.stats["skipped_busy"], e)

    def _drain(self, sock: zmq.Socket[Any], handle: Any, budget: int = 64) -> None:
        """Up to ``budget`` messages of ``sock``, each answered. Called when the poller says one
        is waiting; after each, the socket's events say whether another is (no recv ending in
        an ``Again`` exception each time round)."""
        curve = self.cfg.curve
        for _ in range(budget):
            try:
                parts = _recv(sock, copy=not curve)  # under CURVE: frames, for their User-Id
            except zmq.Again:
                return
            if len(parts) >= 2:  # else no routing identity: nothing to answer
                if curve:
                    self._peer = self._peer_name(parts[1])
                    ident, frames = parts[0].bytes, [p.bytes for p in parts[1:]]
                else:
                    self._peer = None
                    ident, frames = parts[0], parts[1:]
                self._ident = ident
                reply = handle(frames)
                try:
                    _send(sock, [ident, *m.encode(reply)])
                except zmq.ZMQError as e:
                    log.warning("api: reply not sent: %s", e)
            if not cast(int, sock.get(_EVENTS)) & _POLLIN:
                return

    def _peer_name(self, frame: zmq.Frame) -> str:
        try:
            user = frame.get("User-Id")
        except zmq.ZMQError:
            return ""
        return self.identities.get(str(user), "")

    def _speaks_as(self, source: str) -> None:
        """Under CURVE a client speaks only as its key's name (authorized/NAME.key)."""
        if self._peer is not None and source != self._peer:
            raise CommandError("api", "source", source,
                               f"this client's key is authorized as {self._peer!r} "
                               f"(keys/authorized/{self._peer}.key): it speaks only as that "
                               "source")

    # -- requests ------------------------------------------------------------------------------
    def _decode(self, frames: Sequence[bytes]) -> m.Request:
        if len(frames) > MAX_FRAMES:
            raise WireError(MessageError("frames", f"{len(frames)} frames above the limit of "
                                                   f"{MAX_FRAMES}"))
        try:
            return m.decode_request(frames, self.request_limits, self.cloud_limits)
        except MessageError as e:
            raise WireError(e) from None

    def _refused(self, seq: int, e: BaseException, lease: str = "") -> m.Reply:
        self.stats["refused"] += 1
        if isinstance(e, CommandError):
            return m.Reply(seq=seq, status="refused", lease=lease, subsystem=e.subsystem,
                           field=e.field, value=_text(e.value), limit=e.limit, message=str(e),
                           robot_stamp_s=self._now())
        if isinstance(e, WireError):
            return m.Reply(seq=seq, status="refused", subsystem="api", field=e.field,
                           value="" if e.value is None else _text(e.value), limit=e.limit,
                           message=str(e), robot_stamp_s=self._now())
        return m.Reply(seq=seq, status="refused", lease=lease, message=str(e),
                       robot_stamp_s=self._now())

    def _now(self) -> float:
        try:
            return float(self.link.now())
        except Exception:
            return 0.0

    def _handle_estop(self, frames: Sequence[bytes]) -> m.Reply:
        try:
            req = self._decode(frames)
        except WireError as e:
            return self._refused(-1, e)
        if not isinstance(req, m.EStop):
            return self._refused(req.seq, CommandError("api", "type", type(req).__name__,
                                                       "the e-stop socket takes only estop"))
        try:
            self.link.estop(f"e-stop from a client: {req.reason}")
        except YorError as e:
            return self._refused(req.seq, e)
        self.stats["estops"] += 1
        self._drop_standing(None)
        return m.Reply(seq=req.seq, status="accepted", robot_stamp_s=self._now())

    def _handle_request(self, frames: Sequence[bytes]) -> m.Reply:
        self.stats["requests"] += 1
        try:
            req = self._decode(frames)
        except WireError as e:
            return self._refused(-1, e)
        lease_id = getattr(req, "lease", "")
        try:
            return self._dispatch(req)
        except YorError as e:
            return self._refused(req.seq, e, lease_id)
        except MessageError as e:
            return self._refused(req.seq, WireError(e), lease_id)
        except Exception as e:  # a bug must not take the robot's interface down
            log.exception("api: request failed")
            return self._refused(req.seq, e, lease_id)

    def _dispatch(self, req: m.Request) -> m.Reply:
        link = self.link
        now = link.now()
        if isinstance(req, _SENSORS):  # the most frequent (SLAM at 120 Hz): asked first
            return self._sensor(req, now)
        if isinstance(req, m.LeaseAcquire):
            return self._acquire(req, now)
        if isinstance(req, m.Reset):
            self._speaks_as(req.source)
            link.reset(req.source)
            self._drop_standing(None)
            return self._ok(req.seq)
        if isinstance(req, m.Enable):
            self._speaks_as(req.source)
            link.enable(req.source, req.subsystems)
            return self._ok(req.seq)
        if isinstance(req, m.EStop):
            return self._handle_estop(m.encode(req))
        lease = self._lease(req.lease)
        lease.guard.check(req.seq, req.stamp_s, now)
        if isinstance(req, m.LeaseRenew):
            lease.last_s = now
            return self._ok(req.seq, lease.id)
        if isinstance(req, m.LeaseRelease):
            self._end(lease, "released", now)
            return self._ok(req.seq, lease.id)
        self._command(lease, req, now)
        lease.last_s = now
        return self._ok(req.seq, lease.id)

    def _sensor(self, req: m.SlamPose | m.DepthCloud, now: float) -> m.Reply:
        """A sensor input: a configured sensor source (under CURVE its key's name), not a
        replay or stale on its connection, then to the link (which stamps it)."""
        self._speaks_as(req.source)
        self.link.sensor_source(req.source)
        key = (self._ident, req.source)
        guard = self.sensor_guards.get(key)
        if guard is None:
            guard = m.CommandGuard(self.cfg.command_age_max_s)
            self.sensor_guards[key] = guard
            while len(self.sensor_guards) > MAX_SENSOR_GUARDS:
                self.sensor_guards.pop(next(iter(self.sensor_guards)))
        guard.check(req.seq, req.stamp_s, now)
        message = ""
        if isinstance(req, m.SlamPose):
            message = self.link.feed_slam(req.source, req.position_m, req.quat_wxyz, req.age_s,
                                          req.ok, req.loop_closure)
        else:
            self.link.feed_cloud(req.source, req.points_camera, req.base_t_camera, req.age_s)
        self.stats["sensor"] += 1
        return m.Reply(seq=req.seq, status="accepted", message=message,
                       robot_stamp_s=self._now())

    def _ok(self, seq: int, lease: str = "") -> m.Reply:
        return m.Reply(seq=seq, status="accepted", lease=lease, robot_stamp_s=self._now())

    def _lease(self, lease_id: str) -> Lease:
        lease = self.leases.get(lease_id)
        if lease is None:
            why = self.expired.get(lease_id, "never granted")
            raise CommandError("api", "lease", lease_id, f"not a live lease ({why}): acquire one")
        return lease

    def _acquire(self, req: m.LeaseAcquire, now: float) -> m.Reply:
        cfg = self.cfg
        self._speaks_as(req.source)
        source = self.link.source(req.source)
        known = self.link.subsystems()
        subs = tuple(dict.fromkeys(req.subsystems))
        for s in subs:
            if s not in known:
                raise CommandError(s, "subsystems", s, f"unknown subsystem (known: "
                                                       f"{', '.join(known)})")
        timeout = req.timeout_s or cfg.lease_timeout_s
        if not 0.0 < timeout <= cfg.lease_timeout_max_s:
            raise CommandError("api", "timeout_s", req.timeout_s,
                               f"must be in (0, {cfg.lease_timeout_max_s}] s "
                               "(api.lease_timeout_max_s)")
        for other in self.leases.values():
            clash = set(other.subsystems) & set(subs)
            if clash and other.source is source:
                name = sorted(clash)[0]
                raise CommandError(name, "lease", req.source,
                                   f"already leased to {other.name!r} as "
                                   f"{source.name.lower()}; one lease per subsystem and source")
        lease = Lease(id=secrets.token_hex(8), name=req.source, source=source, subsystems=subs,
                      timeout_s=timeout, last_s=now, guard=m.CommandGuard(cfg.command_age_max_s))
        lease.guard.check(req.seq, req.stamp_s, now)
        self.leases[lease.id] = lease
        self._event(now, f"lease {lease.id} granted to {req.source} for {', '.join(subs)} "
                         f"({timeout:g} s)")
        return self._ok(req.seq, lease.id)

    def _event(self, now: float, text: str) -> None:
        log.info("api: %s", text)
        self.events.append((now, text))
        del self.events[:-1000]

    def _need(self, lease: Lease, subsystem: str) -> None:
        if subsystem not in lease.subsystems:
            raise CommandError(subsystem, "subsystem", subsystem,
                               f"not in lease {lease.id} ({', '.join(lease.subsystems)})")

    def _command(self, lease: Lease, req: m.Request, now: float) -> None:
        link = self.link
        if isinstance(req, m.Stop):
            names = req.subsystems or list(lease.subsystems)
            for n in names:
                self._need(lease, n)
            for n in names:
                self._stop(lease, n)
            return
        if isinstance(req, m.BaseMoveTo | m.NavigateTo):
            self._need(lease, "nav")
            kind = "navigate_to" if isinstance(req, m.NavigateTo) else "move_to"
            frame = req.frame if isinstance(req, m.BaseMoveTo) else "map"
            link.navigate(lease.name, kind, req.x_m, req.y_m, req.yaw_rad, frame)
            return
        if isinstance(req, m.ArmHoldWorld):
            arm = f"arm_{req.arm}"
            self._need(lease, arm)
            lease.standing.pop(arm, None)  # the hold's targets, not a re-submitted command
            link.hold_world(lease.name, arm, req.hold)
            if req.hold:
                lease.holding.add(arm)
            else:
                lease.holding.discard(arm)
            return
        if isinstance(req, m.ArmPoseWorld):
            for n in REACH_SUBSYSTEMS:
                self._need(lease, n)
            for n in REACH_SUBSYSTEMS:  # the whole body's commands, not re-submitted ones
                lease.standing.pop(n, None)
                self._end_hold(lease, n)
            link.reach_world(lease.name, f"arm_{req.arm}", req.pos, req.quat)
            lease.reaching = True
            return
        if isinstance(req, m.ArmStiffness):
            arm = f"arm_{req.arm}"
            self._need(lease, arm)
            link.set_stiffness(lease.name, arm, req.kp, req.kd)
            return
        subsystem, command = _supervisor_command(req)
        self._need(lease, subsystem)
        self._end_hold(lease, subsystem)  # a newer command for a held arm replaces the hold
        state = link.supervisor.state(subsystem).value if subsystem in link.subsystems() else ""
        if state and state != "enabled":
            latched = link.supervisor.latched_reason(subsystem)
            raise CommandError(subsystem, "state", state,
                               "not enabled: an operator enables it (yor enable)"
                               + (f"; latched: {latched}" if latched else ""))
        try:
            link.submit(lease.name, subsystem, command)
        except CommandError:
            lease.standing.pop(subsystem, None)  # the supervisor's slot is now the stop
            raise
        lease.standing[subsystem] = command

    def _end_hold(self, lease: Lease, subsystem: str) -> None:
        if lease.reaching and subsystem in REACH_SUBSYSTEMS:
            lease.reaching = False
            self.link.cancel_reach(f"{lease.name}: a newer {subsystem} command or its stop")
        if subsystem in lease.holding:
            lease.holding.discard(subsystem)
            self.link.hold_world(lease.name, subsystem, False)

    def _stop(self, lease: Lease, subsystem: str) -> None:
        lease.standing.pop(subsystem, None)
        self._end_hold(lease, subsystem)
        if subsystem == "nav":
            self.link.cancel_navigation()
            return
        self.link.submit(lease.name, subsystem, self.link.stop_command(subsystem))

    def _end(self, lease: Lease, why: str, now: float) -> None:
        self.leases.pop(lease.id, None)
        self.expired[lease.id] = f"{why} at {now:.3f} s"
        while len(self.expired) > 256:
            self.expired.pop(next(iter(self.expired)))
        for n in lease.subsystems:
            try:
                self._stop(lease, n)
            except YorError as e:
                self._event(now, f"lease {lease.id}: stop of {n} failed: {e}")
        self._event(now, f"lease {lease.id} ({lease.name}) {why}: stopped "
                         f"{', '.join(lease.subsystems)}")

    def _drop_standing(self, subsystem: str | None) -> None:
        for lease in self.leases.values():
            if subsystem is None:
                lease.standing.clear()
            else:
                lease.standing.pop(subsystem, None)

    # -- the periodic tick: leases, standing commands, state -----------------------------------
    def _tick(self) -> None:
        now = self.link.now()
        for lease in list(self.leases.values()):
            if now - lease.last_s > lease.timeout_s:
                self._end(lease, f"expired (no command or renewal for {lease.timeout_s:g} s)",
                          now)
        state = self.link.state()
        if self.leases:
            for name, status in state.subsystems.items():
                if status.state != "enabled":
                    self._drop_standing(name)
        for lease in self.leases.values():
            for subsystem, command in list(lease.standing.items()):
                try:
                    self.link.submit(lease.name, subsystem, command)
                except YorError as e:
                    lease.standing.pop(subsystem, None)
                    self._event(now, f"lease {lease.id}: standing {subsystem} command "
                                     f"dropped: {e}")
        try:
            _send(self.pub, [b"state", *m.encode(state)])
            self.stats["published"] += 1
        except zmq.Again:
            pass


def _send(sock: zmq.Socket[Any], frames: Sequence[bytes]) -> None:
    """``sock.send_multipart(frames, zmq.NOBLOCK)``, the same frames, with plain int flags."""
    last = len(frames) - 1
    for i, frame in enumerate(frames):
        sock.send(frame, _MORE if i < last else _NOBLOCK)


def _recv(sock: zmq.Socket[Any], copy: bool) -> list[Any]:
    """``sock.recv_multipart(zmq.NOBLOCK, copy=copy)`` with plain int flags (``zmq.Again`` when
    nothing waits): bytes, or ``zmq.Frame`` objects when ``copy`` is False."""
    parts = [sock.recv(_NOBLOCK, copy=copy)]
    while sock.get(_RCVMORE):
        parts.append(sock.recv(_NOBLOCK, copy=copy))
    return parts


def _text(value: object) -> str:
    text = repr(value) if not isinstance(value, str) else value
    return text if len(text) <= 200 else text[:197] + "..."


def _supervisor_command(req: m.Request) -> tuple[str, Any]:
    """The supervisor's subsystem and command value for a wire command."""
    if isinstance(req, m.BaseVelocity):
        return "base", ChassisSpeeds(req.vx_mps, req.vy_mps, req.omega_radps)
    if isinstance(req, m.LiftHeight):
        return "lift", LiftCommand.move_to(req.height_m)
    if isinstance(req, m.LiftVelocity):
        return "lift", LiftCommand.velocity(req.v_mps)
    if isinstance(req, m.LiftHome):
        return "lift", LiftCommand.home()
    if isinstance(req, m.ArmJoints):
        return f"arm_{req.arm}", ArmCommand.joint([float(x) for x in req.q])
    if isinstance(req, m.ArmPose):
        return f"arm_{req.arm}", ArmCommand.task([float(x) for x in req.pos],
                                                 [float(x) for x in req.quat],
                                                 slack_m=req.slack_m, slack_rad=req.slack_rad)
    if isinstance(req, m.ArmPark):
        return f"arm_{req.arm}", ArmCommand.park()
    if isinstance(req, m.ArmDisableParked):
        return f"arm_{req.arm}", ArmCommand.disable_parked()
    if isinstance(req, m.GripperCommand):
        return f"gripper_{req.side}", GripperCommand.position(req.position_rad, req.current_ma)
    raise CommandError("api", "type", type(req).__name__, "not a command")
