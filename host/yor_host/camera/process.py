"""The camera process's loop: grab, convert, publish at the configured rates; tracking loss and
reconnects (``yor camera``).

Each :meth:`CameraProcess.step` grabs one frame from the :class:`~yor_host.camera.source.
CameraSource` (the ZED SDK on the robot, :mod:`yor_host.camera.zed`) and publishes what is due:

* **Pose** (``[camera] pose_rate_hz``): the base's pose in the map frame as ``slam_pose``
  (yor_client's ``send_slam``, the message `yor sim` sends), with the tracking state as ``ok``
  and loop closures (:mod:`yor_host.camera.frames`). A closure on a frame whose pose is not due
  is carried to the next pose sent. A pose the session is not anchored for yet (no good frame
  since it opened) is not sent.
* **Cloud** (``cloud_rate_hz``): the SDK's XYZ cloud, cropped to the depth range, decimated to the
  cloud limits, in the optical frame, with the optical frame's pose on the base, as
  ``depth_cloud`` (``send_cloud``). With the camera on the lift's top a cloud waits for the
  lift's height in the runtime's state (``lift.height_m``): without it the cloud would land at
  the wrong height in the map.
* **Image** (``image_rate_hz``, 0 = off): the left image as RGB on the camera's own ZeroMQ PUB
  socket (:class:`ImagePublisher`, topic ``image``).

Due-ness is decided on the frames' own stamps (the camera's clock), so a recorded or synthetic
stream gives the same messages whatever the wall clock does. ``age_s`` is the SDK's (capture
to grab) plus the time since the grab; a message older than ``api.sensor_age_max_s`` is not sent
(``stale``).

The runtime: a ``RobotClient`` from ``connect`` (a fresh one per connection, as `yor sim`'s sensor
feed; under CURVE with the sensor source's key pair). Its state stream gives the lift's height
and the base's pose at which a tracking session is anchored in the map frame. A refused message
is counted (one line per 30 s at most); a timeout drops the connection and retries after 1 s;
nothing queues for a later runtime.

The camera: a source that fails to open or drops out (``CameraGoneError``) is closed and opened
again after ``reconnect_min_s``, doubling per failure up to ``reconnect_max_s``, reset by the
first frame of a session; each reopened session is anchored afresh (at the runtime's pose of the
base, or without one at the last pose sent).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Final

import msgspec
import numpy as np
import numpy.typing as npt
import zmq

from yor_host.camera.frames import (
    Mount,
    PoseFrames,
    TrackingQuality,
    cloud_limit,
    cloud_points,
    planar,
    rgb_image,
    slam_message,
)
from yor_host.camera.source import CameraGoneError, CameraInfo, CameraSource, Grab
from yor_host.config import RobotConfig
from yor_host.core.errors import RefusedError

RUNTIME_RETRY_S: Final[float] = 1.0
REFUSAL_NOTE_S: Final[float] = 30.0
IMAGE_TOPIC: Final[bytes] = b"image"


class CameraSetupError(RefusedError):
    """The camera process cannot start as configured (keys missing under CURVE, a port in use)."""


@dataclass
class CameraStats:
    opens: int = 0
    open_failures: int = 0
    drops: int = 0
    grabs: int = 0
    no_frame: int = 0
    poses_sent: int = 0
    poses_not_ok: int = 0
    closures_sent: int = 0
    clouds_sent: int = 0
    cloud_points_sent: int = 0
    clouds_no_lift: int = 0
    images_sent: int = 0
    unanchored: int = 0
    stale: int = 0
    refused: int = 0
    timeouts: int = 0
    runtime_connections: int = 0
    tracking_losses: int = 0
    last_error: str = ""
    camera: dict[str, Any] = field(default_factory=dict)


class Rate:
    """Due-ness at ``rate_hz`` on a stream's own stamps: due when the stamp reaches the next slot
    within ``slack_s`` (half a frame period: frames jitter), then the next slot is a period on (a
    gap longer than a period resynchronizes instead of bursting)."""

    def __init__(self, rate_hz: float, slack_s: float) -> None:
        self.period_s = math.inf if rate_hz <= 0 else 1.0 / rate_hz
        self.slack_s = slack_s
        self.next_s = -math.inf

    def due(self, stamp_s: float) -> bool:
        if math.isinf(self.period_s) or stamp_s < self.next_s - self.slack_s:
            return False
        self.next_s = (self.next_s + self.period_s if stamp_s - self.next_s < self.period_s
                       else stamp_s + self.period_s)
        return True

    def reset(self) -> None:
        self.next_s = -math.inf


class ImagePublisher:
    """The left image on a ZeroMQ PUB socket: frames ``[b"image", header, pixels]``, the header a
    msgpack map ``{"type": "image", "seq", "stamp_s" (the camera's clock), "age_s", "encoding":
    "rgb8", "image": {"frame": 2, "dtype": "|u1", "shape": [H, W, 3]}}`` (the network
    interface's framing: arrays as raw frames, never pickle)."""

    def __init__(self, bind: str, port: int, context: zmq.Context[Any] | None = None) -> None:
        self._ctx: zmq.Context[Any] = context or zmq.Context.instance()
        self._sock: zmq.Socket[Any] = self._ctx.socket(zmq.PUB)
        self._sock.linger = 0
        self._sock.sndhwm = 4  # a slow subscriber loses images, never delays the camera
        host = f"[{bind}]" if ":" in bind else bind
        try:
            if port:
                self._sock.bind(f"tcp://{host}:{port}")
                self.url = f"tcp://{host}:{port}"
            else:
                got = self._sock.bind_to_random_port(f"tcp://{host}")
                self.url = f"tcp://{host}:{got}"
        except zmq.ZMQError as e:
            self._sock.close(linger=0)
            raise CameraSetupError(f"camera.image_port: cannot bind tcp://{host}:{port} for the "
                                   f"image topic: {e}") from e
        self.seq = 0

    def publish(self, rgb: npt.NDArray[np.uint8], stamp_s: float, age_s: float) -> None:
        self.seq += 1
        header = {"type": "image", "seq": self.seq, "stamp_s": stamp_s, "age_s": age_s,
                  "encoding": "rgb8",
                  "image": {"frame": 2, "dtype": "|u1", "shape": list(rgb.shape)}}
        self._sock.send_multipart([IMAGE_TOPIC, msgspec.msgpack.encode(header),
                                   np.ascontiguousarray(rgb).data], copy=False)

    def close(self) -> None:
        self._sock.close(linger=0)


def decode_image(frames: list[bytes]) -> tuple[dict[str, Any], npt.NDArray[np.uint8]]:
    """An image message's header and pixels (for subscribers and the tests)."""
    header = msgspec.msgpack.decode(frames[1])
    shape = tuple(header["image"]["shape"])
    return header, np.frombuffer(frames[2], dtype=np.uint8).reshape(shape)


def client_factory(cfg: RobotConfig) -> Callable[[], Any]:
    """Makes the ``RobotClient`` the camera process sends with: ``[api]``'s host and ports; under
    CURVE the key pair of the camera's source (``keys/server.key``, ``keys/SOURCE.key_secret``
    in the configuration directory: a client speaks as its key's name), as `yor sim` does."""
    from yor_client.client import RobotClient

    from yor_host.api.server import keys_dir

    api = cfg.api
    host = "127.0.0.1" if api.bind in ("0.0.0.0", "::") else api.bind
    server_key = client_key = None
    if api.curve:
        k = keys_dir()
        server_key, client_key = k / "server.key", k / f"{cfg.camera.source}.key_secret"
        missing = [str(p) for p in (server_key, client_key) if not p.is_file()]
        if missing:
            raise CameraSetupError(
                f"api.curve is on and {', '.join(missing)} is missing: on the robot `yor keys "
                f"client {cfg.camera.source}` into that directory, then `yor keys authorize "
                f"{cfg.camera.source}.key` and restart `yor supervise`")

    def make() -> Any:
        return RobotClient(host, ports={"request": api.request_port, "state": api.state_port,
                                        "estop": api.estop_port}, timeout_s=0.5,
                           server_key=server_key, client_key=client_key)

    return make


class CameraProcess:
    """See the module docstring. ``source``: the camera; ``connect``: a new ``RobotClient`` (not
    connected); ``images``: where images go (None: not published); ``clock``: monotonic seconds
    for the back-off and the ages; ``say``: status lines."""

    def __init__(self, cfg: RobotConfig, source: CameraSource, connect: Callable[[], Any], *,
                 images: ImagePublisher | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 say: Callable[[str], None] = lambda s: None) -> None:
        c = cfg.camera
        self.cfg = cfg
        self.source = source
        self.connect = connect
        self.images = images
        self.clock = clock
        self.say = say
        self.mount = Mount.from_config(c)
        self.frames = PoseFrames(self.mount)
        self.quality = TrackingQuality()
        slack = 0.5 / c.camera_fps
        self.pose_rate = Rate(c.pose_rate_hz, slack)
        self.cloud_rate = Rate(c.cloud_rate_hz, slack)
        self.image_rate = Rate(c.image_rate_hz if images is not None else 0.0, slack)
        self.max_points = cloud_limit(c.cloud_max_points, cfg.api.max_cloud_points,
                                      cfg.api.max_cloud_message_bytes)
        self.age_max_s = cfg.api.sensor_age_max_s
        # The pose's base_t_eye before the runtime reports the lift's height: its lowest (only
        # the pose's z depends on it; x, y and yaw do not while the lift is vertical).
        self.fallback_height_m = cfg.lift.shoulder_height_min_m
        self.stats = CameraStats()
        self.open = False
        self.backoff_s = c.reconnect_min_s
        self.next_open_s = -math.inf
        self._pending_closure = False
        self._client: Any = None
        self._next_try_s = -math.inf
        self._next_refusal_note_s = -math.inf
        self._said_no_lift = False
        self._runtime_lost = False
        self._fresh_session = False
        self._last_map_t_base: npt.NDArray[np.float64] | None = None
        self.info: CameraInfo | None = None

    # -- the runtime -------------------------------------------------------------------------
    def _drop_client(self) -> None:
        c, self._client = self._client, None
        if c is not None:
            c.close()

    def _runtime(self) -> Any:
        """The connected client, or None while waiting to retry."""
        if self._client is None:
            now = self.clock()
            if now < self._next_try_s:
                return None
            self._client = self.connect()
            self._client.connect()
        return self._client

    def _send(self, fn: Callable[[Any], object]) -> bool:
        from yor_client.errors import ClientError, ClientTimeout
        from yor_client.errors import RefusedError as Refused

        client = self._runtime()
        if client is None:
            return False
        st = self.stats
        try:
            fn(client)
        except Refused as e:
            st.refused += 1
            st.last_error = str(e)
            now = self.clock()
            if now >= self._next_refusal_note_s:
                self._next_refusal_note_s = now + REFUSAL_NOTE_S
                self.say(f"camera: the runtime refused ({st.refused} so far): {e}")
            return False
        except ClientTimeout as e:
            st.timeouts += 1
            st.last_error = str(e)
            self._drop_client()  # a fresh socket next time: nothing queued for a later runtime
            self._next_try_s = self.clock() + RUNTIME_RETRY_S
            if st.runtime_connections and not self._runtime_lost:
                self._runtime_lost = True
                self.say(f"camera: the runtime's API went away ({e}); retrying every "
                         f"{RUNTIME_RETRY_S:g} s")
            return False
        except ClientError as e:
            st.last_error = str(e)
            self._drop_client()
            self._next_try_s = self.clock() + RUNTIME_RETRY_S
            return False
        if st.runtime_connections == 0 or self._runtime_lost:
            self._runtime_lost = False
            st.runtime_connections += 1
            self.say(f"camera: sending to the runtime at {client.endpoints['request']} as "
                     f"sensor source {self.cfg.camera.source!r}")
        return True

    def _state(self) -> Any:
        return None if self._client is None else self._client.latest

    # -- the camera --------------------------------------------------------------------------
    def _gone(self, e: BaseException) -> None:
        self.stats.last_error = str(e)
        self.next_open_s = self.clock() + self.backoff_s
        self.say(f"camera: {e}; opening again in {self.backoff_s:g} s")
        self.backoff_s = min(self.backoff_s * 2.0, self.cfg.camera.reconnect_max_s)

    def _open(self) -> bool:
        if self.clock() < self.next_open_s:
            return False
        try:
            info = self.source.open()
        except CameraGoneError as e:
            self.stats.open_failures += 1
            self.source.close()
            self._gone(e)
            return False
        self.open = True
        self.info = info
        self.stats.opens += 1
        self.stats.camera = asdict(info)
        self.frames.reset()
        self.quality = TrackingQuality()
        for r in (self.pose_rate, self.cloud_rate, self.image_rate):
            r.reset()
        self._fresh_session = True
        self.say(f"camera: {info.model} S/N {info.serial} open, {info.resolution} at "
                 f"{info.fps:g} fps" + (f", firmware {info.firmware}" if info.firmware else ""))
        return True

    def close(self) -> None:
        self.open = False
        self.source.close()
        self._drop_client()
        if self.images is not None:
            self.images.close()

    # -- one step ----------------------------------------------------------------------------
    def step(self) -> Grab | None:
        """Open the camera if due, grab one frame and publish what is due; the frame (None when
        there was none)."""
        if not self.open and not self._open():
            return None
        try:
            g = self.source.grab()
        except CameraGoneError as e:
            self.open = False
            self.stats.drops += 1
            self.source.close()
            self._gone(e)
            return None
        if g is None:
            self.stats.no_frame += 1
            return None
        grabbed_at = self.clock()
        self.stats.grabs += 1
        if self._fresh_session:
            self._fresh_session = False
            self.backoff_s = self.cfg.camera.reconnect_min_s
        self._frame(g, grabbed_at)
        return g

    def _age(self, g: Grab, grabbed_at: float) -> float:
        return g.age_s + max(0.0, self.clock() - grabbed_at)

    def _lift_height(self) -> float | None:
        s = self._state()
        return None if s is None or s.lift is None else float(s.lift.height_m)

    def _frame(self, g: Grab, grabbed_at: float) -> None:
        ok, closure = self.quality.update(g.stamp_s, g.tracking, g.odometry, g.spatial_memory)
        self.stats.tracking_losses = self.quality.losses
        for e in self.quality.events:
            self.say(f"camera: {e}")
        self.quality.events.clear()
        self._pending_closure |= closure
        self._runtime()  # connect early: the state stream (lift, base pose) starts flowing
        height = self._lift_height()
        if self.pose_rate.due(g.stamp_s):
            self._pose(g, ok, height, grabbed_at)
        if self.cloud_rate.due(g.stamp_s):
            self._cloud(g, height, grabbed_at)
        if self.image_rate.due(g.stamp_s) and self.images is not None:
            rgb = rgb_image(self.source.image(self.cfg.camera.image_width_px,
                                              self.cfg.camera.image_height_px))
            self.images.publish(rgb, g.stamp_s, self._age(g, grabbed_at))
            self.stats.images_sent += 1

    def _anchor(self, g: Grab, base_t_eye: Any) -> None:
        s = self._state()
        where = "the map's origin (no runtime state yet)"
        map_t_base = planar(0.0, 0.0, 0.0)
        if self._last_map_t_base is not None:
            map_t_base = self._last_map_t_base
            where = "the last pose sent (the runtime's state has no base pose)"
        if s is not None and s.base is not None:
            p = s.base.fused if s.base.fused is not None else s.base.odom
            map_t_base = planar(p.x_m, p.y_m, p.yaw_rad)
            where = (f"the runtime's {'fused' if s.base.fused is not None else 'odometry'} pose "
                     f"({p.x_m:.3f}, {p.y_m:.3f}, {p.yaw_rad:.3f})")
        self.frames.anchor(g.world_t_camera, base_t_eye, map_t_base)
        self._pending_closure = True  # the first pose of a session may jump
        self.say(f"camera: tracking session anchored at {where}")

    def _pose(self, g: Grab, ok: bool, height: float | None, grabbed_at: float) -> None:
        base_t_eye = self.mount.base_t_eye(height if height is not None
                                           else self.fallback_height_m)
        if self.frames.map_t_world is None:
            if not ok:
                self.stats.unanchored += 1
                return
            self._anchor(g, base_t_eye)
        map_t_base = self.frames.map_t_base(g.world_t_camera, base_t_eye)
        if ok:
            self._last_map_t_base = map_t_base
        pos, quat = slam_message(map_t_base)
        age = self._age(g, grabbed_at)
        if age > self.age_max_s:
            self.stats.stale += 1
            return
        closure = self._pending_closure and ok
        src = self.cfg.camera.source
        if self._send(lambda c: c.send_slam(pos, quat, age_s=age, ok=ok, loop_closure=closure,
                                            source=src)):
            self.stats.poses_sent += 1
            self.stats.poses_not_ok += int(not ok)
            self.stats.closures_sent += int(closure)
            if closure:
                self._pending_closure = False

    def _cloud(self, g: Grab, height: float | None, grabbed_at: float) -> None:
        c = self.cfg.camera
        if self.mount.on_lift and height is None:
            self.stats.clouds_no_lift += 1
            if not self._said_no_lift:
                self._said_no_lift = True
                self.say("camera: clouds wait for the lift's height in the runtime's state "
                         "(the camera is on the lift's top)")
            return
        self._said_no_lift = False
        base_t_optical = self.mount.base_t_optical(height)
        pts = cloud_points(self.source.cloud(c.cloud_width_px, c.cloud_height_px),
                           c.depth_min_m, c.depth_max_m, self.max_points)
        age = self._age(g, grabbed_at)
        if age > self.age_max_s:
            self.stats.stale += 1
            return
        if self._send(lambda cl: cl.send_cloud(pts, base_t_optical, age_s=age, source=c.source)):
            self.stats.clouds_sent += 1
            self.stats.cloud_points_sent += int(pts.shape[0])

    # -- running -----------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        out = asdict(self.stats)
        out["open"] = self.open
        out["tracking_ok"] = bool(self.quality.was_ok)
        out["lift_height_m"] = self._lift_height()
        return out

    def status_line(self) -> str:
        s = self.stats
        track = ("ok" if self.quality.was_ok else "LOST" if self.quality.was_ok is False
                 else "no frame yet")
        h = self._lift_height()
        return (f"camera: {'open' if self.open else 'closed'}, tracking {track}; sent "
                f"{s.poses_sent} poses ({s.poses_not_ok} not ok, {s.closures_sent} closures), "
                f"{s.clouds_sent} clouds, {s.images_sent} images; {s.refused} refused, "
                f"{s.timeouts} timeouts, {s.drops} drops; lift "
                + ("unknown" if h is None else f"{h:.3f} m"))

    def run(self, stop: Callable[[], bool], status_every_s: float = 10.0,
            idle_sleep_s: float = 0.005) -> CameraStats:
        """Step until ``stop()``; a status line every ``status_every_s`` (0: none). Sleeps only
        while the camera is closed (waiting to reopen) or gave no frame: the SDK's grab paces
        the loop."""
        next_status = self.clock() + status_every_s
        try:
            while not stop():
                g = self.step()
                if g is None:
                    time.sleep(idle_sleep_s)
                if status_every_s > 0 and self.clock() >= next_status:
                    next_status += status_every_s
                    self.say(self.status_line())
        finally:
            self.close()
        return self.stats
