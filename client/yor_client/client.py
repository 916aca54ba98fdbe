"""``RobotClient``: connect to a robot's network interface, read its state, command it.

::

    from yor_client.client import RobotClient

    with RobotClient("127.0.0.1") as robot:          # CURVE: server_key=..., client_key=...
        robot.acquire("cli", ["lift"])                # a lease, renewed in the background
        robot.lift_height(0.9)
        print(robot.state().lift)
    # leaving the block: the leased subsystems get their stop, the lease is released

Every request waits at most ``timeout_s`` for its reply (:class:`ClientTimeout` names the request
and the time waited); a refusal raises :class:`RefusedError` with the robot's subsystem, field,
value and limit. Sensor inputs (:meth:`RobotClient.send_slam`, :meth:`RobotClient.send_cloud`)
need no lease, only a sender name the robot's ``[api] sensor_sources`` lists. The state arrives
on a SUB socket in a background thread that keeps only the latest (ZeroMQ's CONFLATE cannot
carry multipart messages, so the thread drains instead).
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import zmq
import zmq.auth

from yor_client import messages as m
from yor_client.errors import ClientError, ClientTimeout, MessageError, RefusedError

__all__ = ["DEFAULT_PORTS", "RobotClient"]

DEFAULT_PORTS = {"request": 5750, "state": 5751, "estop": 5752}


class RobotClient:
    """A connection to one robot (see the module docstring).

    ``host`` and ``ports`` make the endpoints (``endpoints`` overrides them: ``{"request":
    "tcp://…", "state": …, "estop": …}``). With CURVE: ``server_key`` is the server's public key
    file (``server.key``), ``client_key`` this client's secret key file (``NAME.key_secret``).
    """

    def __init__(self, host: str = "127.0.0.1", *, ports: dict[str, int] | None = None,
                 endpoints: dict[str, str] | None = None, server_key: str | Path | None = None,
                 client_key: str | Path | None = None, timeout_s: float = 1.0,
                 context: zmq.Context[Any] | None = None) -> None:
        p = {**DEFAULT_PORTS, **(ports or {})}
        h = f"[{host}]" if ":" in host else host
        self.endpoints = {k: f"tcp://{h}:{v}" for k, v in p.items()}
        self.endpoints.update(endpoints or {})
        self.timeout_s = timeout_s
        self._curve: tuple[bytes, bytes, bytes] | None = None
        if (server_key is None) != (client_key is None):
            raise ClientError("CURVE needs both server_key (server.key) and client_key "
                              "(NAME.key_secret)")
        if server_key is not None and client_key is not None:
            server_public, _ = zmq.auth.load_certificate(str(server_key))
            public, secret = zmq.auth.load_certificate(str(client_key))
            if secret is None:
                raise ClientError(f"{client_key} holds no secret key (use NAME.key_secret)")
            self._curve = (server_public, public, secret)
        self._ctx: zmq.Context[Any] = context or zmq.Context.instance()
        self._seq = itertools.count(1)
        self._req_lock = threading.Lock()
        self._estop_lock = threading.Lock()
        self._state_cv = threading.Condition()
        self._latest: m.RobotState | None = None
        self.states_received = 0
        self.state_errors = 0
        self.lease: str = ""
        self.source: str = ""
        self.subsystems: tuple[str, ...] = ()
        self.lease_timeout_s = 0.0
        self.renew_error: BaseException | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._req: zmq.Socket[Any] | None = None
        self._estop: zmq.Socket[Any] | None = None
        self._renewer: threading.Thread | None = None
        self._renew_stop = threading.Event()

    # -- connection ----------------------------------------------------------------------------
    def _socket(self, kind: int, endpoint: str) -> zmq.Socket[Any]:
        s: zmq.Socket[Any] = self._ctx.socket(kind)
        s.linger = 0
        if self._curve is not None:
            s.curve_serverkey, s.curve_publickey, s.curve_secretkey = self._curve
        if endpoint.startswith("tcp://["):
            s.ipv6 = True
        s.connect(endpoint)
        return s

    def connect(self) -> RobotClient:
        if self._req is not None:
            return self
        self._stop.clear()
        self._req = self._socket(zmq.DEALER, self.endpoints["request"])
        self._estop = self._socket(zmq.DEALER, self.endpoints["estop"])
        t = threading.Thread(target=self._receive_state, name="yor-client-state", daemon=True)
        t.start()
        self._threads.append(t)
        return self

    def close(self) -> None:
        self._stop_renewal()
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads.clear()
        for s in (self._req, self._estop):
            if s is not None:
                s.close(linger=0)
        self._req = self._estop = None

    def __enter__(self) -> RobotClient:
        return self.connect()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        try:
            if self.lease:
                try:
                    self.stop()
                finally:
                    self.release()
        except ClientError:
            pass  # leaving anyway: the lease's timeout stops the robot if these did not land
        finally:
            self.close()

    # -- requests ------------------------------------------------------------------------------
    def request(self, msg: m.Request, *, on: str = "request", check: bool = True,
                timeout_s: float | None = None) -> m.Reply:
        """Send one request and wait for its reply (matched by ``seq``)."""
        sock = self._req if on == "request" else self._estop
        lock = self._req_lock if on == "request" else self._estop_lock
        if sock is None:
            raise ClientError("not connected: call connect() (or use the client as a context "
                              "manager)")
        wait = self.timeout_s if timeout_s is None else timeout_s
        name = type(msg).__name__
        with lock:
            deadline = time.monotonic() + wait
            # No connected robot (or a handshake it refused): the send would block. Wait for the
            # socket to be writable within the same time limit as the reply.
            frames = m.encode(msg)
            while True:
                left = deadline - time.monotonic()
                if left <= 0 or not sock.poll(_ms(left), zmq.POLLOUT):
                    raise ClientTimeout(f"{name} (seq {msg.seq}) not sent: no connection",
                                        wait, self.endpoints[on])
                try:
                    sock.send_multipart(frames, zmq.NOBLOCK)
                    break
                except zmq.Again:  # the peer went away between the poll and the send
                    time.sleep(0.001)
            while True:
                left = deadline - time.monotonic()
                if left <= 0 or not sock.poll(_ms(left)):
                    raise ClientTimeout(f"{name} (seq {msg.seq})", wait, self.endpoints[on])
                try:
                    reply = m.decode_reply(sock.recv_multipart())
                except MessageError:
                    continue
                if reply.seq == msg.seq or (reply.seq == -1 and not reply.ok):
                    break  # -1: the robot could not read the request's seq
        if check and not reply.ok:
            raise RefusedError(name, reply.subsystem, reply.field, reply.value, reply.limit,
                               reply.message)
        return reply

    def _next(self) -> dict[str, Any]:
        return {"seq": next(self._seq), "stamp_s": time.monotonic()}

    def _cmd(self) -> dict[str, Any]:
        if not self.lease:
            raise ClientError("no lease: call acquire(source, subsystems) first")
        return {**self._next(), "lease": self.lease}

    # -- leases --------------------------------------------------------------------------------
    def acquire(self, source: str, subsystems: Sequence[str], timeout_s: float = 0.0,
                renew: bool = True) -> str:
        """A lease for ``subsystems`` as ``source``; renewed in a background thread (``renew``)
        at a third of its timeout until released."""
        reply = self.request(m.LeaseAcquire(**self._next(), source=source,
                                            subsystems=list(subsystems), timeout_s=timeout_s))
        self.lease, self.source, self.subsystems = reply.lease, source, tuple(subsystems)
        self.lease_timeout_s = timeout_s
        if renew:
            self._start_renewal(timeout_s or 0.5)
        return reply.lease

    def _start_renewal(self, timeout_s: float) -> None:
        self._stop_renewal()
        self._renew_stop = threading.Event()
        stop, lease = self._renew_stop, self.lease

        def loop() -> None:
            while not stop.wait(timeout_s / 3.0):
                try:
                    self.request(m.LeaseRenew(**self._next(), lease=lease))
                except ClientError as e:
                    self.renew_error = e
                    if isinstance(e, RefusedError) and e.field == "lease":
                        return  # the lease is gone: renewing cannot bring it back
                    # Anything else (a renewal refused as stale after a stall, a timeout):
                    # the lease may still be live, so the next renewal is tried on time.

        self._renewer = threading.Thread(target=loop, name="yor-client-lease", daemon=True)
        self._renewer.start()

    def _stop_renewal(self) -> None:
        self._renew_stop.set()
        if self._renewer is not None:
            self._renewer.join(timeout=2.0)
            self._renewer = None

    def renew(self) -> m.Reply:
        return self.request(m.LeaseRenew(**self._cmd()))

    def release(self) -> None:
        """Release the lease (the robot stops its subsystems)."""
        self._stop_renewal()
        if self.lease:
            try:
                self.request(m.LeaseRelease(**self._cmd()))
            finally:
                self.lease = ""

    # -- commands ------------------------------------------------------------------------------
    def base_velocity(self, vx_mps: float, vy_mps: float, omega_radps: float) -> m.Reply:
        return self.request(m.BaseVelocity(**self._cmd(), vx_mps=vx_mps, vy_mps=vy_mps,
                                           omega_radps=omega_radps))

    def base_move_to(self, x_m: float, y_m: float, yaw_rad: float,
                     frame: str = "map") -> m.Reply:
        return self.request(m.BaseMoveTo(**self._cmd(), x_m=x_m, y_m=y_m, yaw_rad=yaw_rad,
                                         frame=frame))  # type: ignore[arg-type]

    def navigate_to(self, x_m: float, y_m: float, yaw_rad: float) -> m.Reply:
        return self.request(m.NavigateTo(**self._cmd(), x_m=x_m, y_m=y_m, yaw_rad=yaw_rad))

    def lift_height(self, height_m: float) -> m.Reply:
        return self.request(m.LiftHeight(**self._cmd(), height_m=height_m))

    def lift_velocity(self, v_mps: float) -> m.Reply:
        return self.request(m.LiftVelocity(**self._cmd(), v_mps=v_mps))

    def lift_home(self) -> m.Reply:
        return self.request(m.LiftHome(**self._cmd()))

    def arm_joints(self, arm: str, q: Sequence[float]) -> m.Reply:
        return self.request(m.ArmJoints(**self._cmd(), arm=arm,  # type: ignore[arg-type]
                                        q=np.asarray(q, dtype=float)))

    def arm_pose(self, arm: str, pos: Sequence[float], quat_wxyz: Sequence[float],
                 slack_m: float = 0.0, slack_rad: float = 0.0) -> m.Reply:
        """The EE to a pose relative to the lift top; ``slack_m`` / ``slack_rad``: the nearest
        pose within them is taken when the pose itself is out of reach (:class:`m.ArmPose`)."""
        return self.request(m.ArmPose(**self._cmd(), arm=arm,  # type: ignore[arg-type]
                                      pos=np.asarray(pos, dtype=float),
                                      quat=np.asarray(quat_wxyz, dtype=float),
                                      slack_m=float(slack_m), slack_rad=float(slack_rad)))

    def arm_park(self, arm: str) -> m.Reply:
        return self.request(m.ArmPark(**self._cmd(), arm=arm))  # type: ignore[arg-type]

    def arm_disable_parked(self, arm: str) -> m.Reply:
        return self.request(m.ArmDisableParked(**self._cmd(), arm=arm))  # type: ignore[arg-type]

    def arm_stiffness(self, arm: str, kp: Sequence[float], kd: Sequence[float]) -> m.Reply:
        return self.request(m.ArmStiffness(**self._cmd(), arm=arm,  # type: ignore[arg-type]
                                           kp=np.asarray(kp, dtype=float),
                                           kd=np.asarray(kd, dtype=float)))

    def arm_hold_world(self, arm: str, hold: bool = True) -> m.Reply:
        """Keep the arm's EE still in the world while the base and the lift move (False ends
        it: the arm then holds where it is)."""
        return self.request(m.ArmHoldWorld(**self._cmd(), arm=arm, hold=hold))  # type: ignore[arg-type]

    def arm_pose_world(self, arm: str, pos: Sequence[float], quat: Sequence[float]) -> m.Reply:
        """The arm's EE to a pose in the world (map frame; quat wxyz) by the whole body: base,
        lift and both arms (the lease holds base, lift, arm_left and arm_right)."""
        return self.request(m.ArmPoseWorld(**self._cmd(), arm=arm,  # type: ignore[arg-type]
                                           pos=np.asarray(pos, dtype=float),
                                           quat=np.asarray(quat, dtype=float)))

    def gripper(self, side: str, position_rad: float, current_ma: float) -> m.Reply:
        return self.request(m.GripperCommand(**self._cmd(), side=side,  # type: ignore[arg-type]
                                             position_rad=position_rad, current_ma=current_ma))

    def stop(self, subsystems: Sequence[str] = ()) -> m.Reply:
        """The stop of the named subsystems of the lease (all of them by default)."""
        return self.request(m.Stop(**self._cmd(), subsystems=list(subsystems)))

    def enable(self, subsystems: Sequence[str] = (), source: str = "") -> m.Reply:
        return self.request(m.Enable(**self._next(), source=source or self.source or "cli",
                                     subsystems=list(subsystems)))

    def reset(self, source: str = "") -> m.Reply:
        return self.request(m.Reset(**self._next(), source=source or self.source or "cli"))

    def estop(self, reason: str = "e-stop from a client") -> m.Reply:
        """E-stop the robot, on its own socket (no lease needed)."""
        return self.request(m.EStop(**self._next(), reason=reason), on="estop")

    # -- sensor inputs (no lease) --------------------------------------------------------------
    def send_slam(self, position_m: Sequence[float], quat_wxyz: Sequence[float], *,
                  age_s: float = 0.0, ok: bool = True, loop_closure: bool = False,
                  source: str = "slam") -> m.Reply:
        """A SLAM base pose in the map frame: ``position_m`` (x, y, z), ``quat_wxyz`` (the base's
        orientation; navigation uses its yaw). ``age_s``: how long before sending the pose was
        true (the SLAM's latency); the robot stamps it with its own clock on arrival minus
        ``age_s``. ``ok``: tracking is good; ``loop_closure``: the pose jumped by a loop
        closure. The reply's ``message`` says what became of it ("queued" for fusion)."""
        return self.request(m.SlamPose(**self._next(), source=source, age_s=age_s,
                                       position_m=np.asarray(position_m, dtype=np.float64),
                                       quat_wxyz=np.asarray(quat_wxyz, dtype=np.float64),
                                       ok=ok, loop_closure=loop_closure))

    def send_cloud(self, points_camera: Any, base_t_camera: Any, *, age_s: float = 0.0,
                   source: str = "camera") -> m.Reply:
        """One depth frame: ``points_camera`` (N, 3) in the camera's optical frame (m; sent as
        float32), ``base_t_camera`` the 4x4 camera pose on the base at capture time. ``age_s``
        as for :meth:`send_slam`."""
        pts = np.ascontiguousarray(points_camera, dtype=np.float32)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ClientError(f"points_camera must be (N, 3), got {pts.shape}")
        tf = np.asarray(base_t_camera, dtype=np.float64)
        if tf.shape != (4, 4):
            raise ClientError(f"base_t_camera must be (4, 4), got {tf.shape}")
        return self.request(m.DepthCloud(**self._next(), source=source, age_s=age_s,
                                         points_camera=pts, base_t_camera=tf))

    # -- state ---------------------------------------------------------------------------------
    def _receive_state(self) -> None:
        sub = self._socket(zmq.SUB, self.endpoints["state"])
        sub.rcvhwm = 16
        sub.setsockopt(zmq.SUBSCRIBE, b"state")
        try:
            while not self._stop.is_set():
                if not sub.poll(50):
                    continue
                last: list[bytes] | None = None
                while True:  # keep only the latest
                    try:
                        last = sub.recv_multipart(zmq.NOBLOCK)
                        self.states_received += 1
                    except zmq.Again:
                        break
                if last is None or len(last) < 2:
                    continue
                try:
                    state = m.decode_state(last[1:])
                except MessageError:
                    self.state_errors += 1
                    continue
                with self._state_cv:
                    self._latest = state
                    self._state_cv.notify_all()
        finally:
            sub.close(linger=0)

    def state(self, timeout_s: float | None = None, newer_than: int = -1) -> m.RobotState:
        """The latest state (waiting up to ``timeout_s`` for one newer than ``newer_than``)."""
        wait = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + wait
        with self._state_cv:
            while self._latest is None or self._latest.seq <= newer_than:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise ClientTimeout("state", wait, self.endpoints["state"])
                self._state_cv.wait(left)
            return self._latest

    @property
    def latest(self) -> m.RobotState | None:
        return self._latest

    def stream(self, timeout_s: float | None = None) -> Iterator[m.RobotState]:
        """Every new state as it arrives (skipping those a slow reader missed)."""
        seq = -1
        while True:
            s = self.state(timeout_s, newer_than=seq)
            seq = s.seq
            yield s

    def wait_for(self, pred: Any, timeout_s: float, what: str) -> m.RobotState:
        """The first state for which ``pred(state)`` holds. After ``timeout_s``, ClientTimeout:
        "no reply" when no state came, else "not reached" with how many states were seen."""
        deadline = time.monotonic() + timeout_s
        seq = -1
        seen = 0
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ClientTimeout(what, timeout_s, self.endpoints["state"], states_seen=seen)
            try:
                s = self.state(min(left, self.timeout_s), newer_than=seq)
            except ClientTimeout:
                continue
            seq = s.seq
            seen += 1
            if pred(s):
                return s


def _ms(seconds: float) -> int:
    """A poll timeout in whole milliseconds, never shorter than asked."""
    return max(0, math.ceil(seconds * 1000.0))
