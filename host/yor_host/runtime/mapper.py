"""Mapping and the live cost map in a worker process of their own.

``yor supervise`` runs its control loops (arms 200 Hz, base 100 Hz, lift, grippers, navigation
tracking 50 Hz) in one Python process. The voxel map (5 Hz) and the live cost map (10 Hz) are tens
of milliseconds of numpy per depth frame; as threads of that process they hold its interpreter
lock (and the navigation's lock) meanwhile, and on a 2-core computer the control loops overran
their periods. With ``[nav] mapping_process = true`` they run here instead, in a worker process
the runtime starts, watches and restarts; the control process keeps only the pose fusion, the
navigator (planning on each new cost map, tracking) and a copy of each map the worker sends.

**One code path.** The worker's math is the :class:`~yor_host.nav.stack.NavStack`'s own
:meth:`~yor_host.nav.stack.NavStack.on_cloud` (voxel map, floor, occupancy grid, cost map, the
live layer fused into the planner's map, each at its configured rate by the frames' stamps), on
a NavStack whose pose is not fused here but given with each frame: the runtime's fused
world_T_base when the frame arrived (:class:`_GivenPoseStack`). Its navigator has no goal.

**Messages** (defined once, here; msgpack headers from msgspec Structs, arrays as raw frames,
never pickle), over ZeroMQ ``ipc://`` sockets in a private directory (mode 0700, made by
:func:`tempfile.mkdtemp`; only this user can connect) that the runtime binds:

* runtime -> worker, ``clouds`` (PUSH -> PULL), one per depth frame as it arrives:
  :class:`CloudFrame` (the runtime's stamp, base_T_camera, the fused world_T_base as
  ``[x_m, y_m, yaw_rad]``, ``slam_ok``, ``mapping``) and the points, float32 (N, 3), camera
  frame, metres;
* worker -> runtime, ``maps`` (PUSH -> PULL), after each frame that changed the planner's map:
  :class:`MapFrame` (the frame's seq and stamp, its pose, the counters ``map_updates`` and
  ``cost_updates``, the worker's drops and refusals), the fused cost map (float32, the grid's
  shape, in [0, LETHAL_COST]) and, after a voxel-map update (the mapping rate), the occupancy grid
  (uint8: 0 unknown, 1 free, 2 occupied).

Both ends check every message (frame count, header, sizes against the grid, finite values) and
refuse and count a malformed one, never crash on it. Queues are bounded: the worker takes the
newest frame waiting and drops (counts) older ones; a send that would block (the worker down or
behind) is dropped and counted by the runtime.

**Supervision** (:class:`MapperLink`, the runtime's side, polled by the ``nav`` loop): a worker
that exits is reported (``down: exit code -9, restarting in 1.0 s``) and started again after a
back-off that doubles up to ``RESTART_MAX_S`` while it keeps failing. Meanwhile no cost map
arrives, and the navigator stops the base once its map is older than
``nav.navigator.map_timeout_s`` (a zero command the supervisor turns into the base's
deceleration, the reason in the nav state). The new worker starts with an empty map. The worker
ends by itself when the runtime is gone (its parent process changed), and on SIGTERM.

**On the robot** the worker may run on the Jetson next to the camera: the same worker pointed at
TCP endpoints with CURVE keys (as the network interface uses) would do; not built.

Run by the runtime as ``python -m yor_host.runtime.mapper DIR`` (``DIR/setup.json``:
:class:`MapperSetup`).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import msgspec
import numpy as np
import numpy.typing as npt
import zmq

from yor_host.config import NavConfig
from yor_host.config.nav_params import LETHAL_COST
from yor_host.core.errors import ProtocolError, YorError
from yor_host.kinematics.se2 import SE2
from yor_host.nav.planner import GridGeometry
from yor_host.nav.stack import NavStack, planar_matrix

log = logging.getLogger(__name__)

SETUP_FILE = "setup.json"
RESTART_S = 1.0  # a worker that exited is started again after this long ...
RESTART_MAX_S = 30.0  # ... doubling while it keeps failing, up to this
HEALTHY_S = 30.0  # a worker that ran this long resets the back-off
TERM_WAIT_S = 1.0  # close(): SIGTERM, this long, then SIGKILL (systemd allows 3 s in all)
HEADER_MAX_BYTES = 4096
QUEUE_FRAMES = 2  # ZeroMQ high-water marks, in messages (bounded queues)
PARENT_CHECK_S = 0.2  # the worker looks for its parent this often

Count = Annotated[int, msgspec.Meta(ge=0)]


class MapperMessageError(ProtocolError):
    """A malformed message between the runtime and the mapping worker (field and limit)."""

    def __init__(self, field: str, limit: str) -> None:
        super().__init__(f"{field}: {limit}")
        self.field = field
        self.limit = limit


# -- the messages (one definition) ----------------------------------------------------------------
class MapperSetup(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """What the worker is started with (``DIR/setup.json``)."""

    nav: NavConfig
    origin_x_m: float
    origin_y_m: float
    resolution_m: float
    rows: int
    cols: int
    clouds_url: str
    maps_url: str
    parent_pid: int
    max_points: int


class CloudFrame(msgspec.Struct, tag="cloud", forbid_unknown_fields=True, kw_only=True):
    """Runtime -> worker header; frame 1: ``n_points`` x 3 float32 points (camera frame, m)."""

    seq: Count
    stamp_s: float  # the runtime's clock: arrival minus the sender's declared latency
    n_points: Count
    base_t_camera: list[float]  # 4x4, row-major
    world_t_base: list[float]  # [x_m, y_m, yaw_rad]: the runtime's fused pose at arrival
    slam_ok: bool
    mapping: bool  # integrate into the voxel map (False: the static map is frozen)


class MapFrame(msgspec.Struct, tag="map", forbid_unknown_fields=True, kw_only=True):
    """Worker -> runtime header; frame 1: the fused cost map (rows x cols float32); frame 2 when
    ``occupancy``: the occupancy grid (rows x cols uint8)."""

    seq: Count  # the CloudFrame it came from
    stamp_s: float
    pose: list[float]  # [x_m, y_m, yaw_rad]: that frame's world_T_base
    rows: Count
    cols: Count
    occupancy: bool
    map_updates: Count
    cost_updates: Count
    clouds: Count  # frames received
    clouds_dropped: Count  # older frames skipped for a newer one
    clouds_refused: Count
    maps_dropped: Count  # maps not sent (the runtime not reading)
    last_refusal: str = ""


_CLOUD_DECODER = msgspec.msgpack.Decoder(CloudFrame)
_MAP_DECODER = msgspec.msgpack.Decoder(MapFrame)
_ENCODER = msgspec.msgpack.Encoder()


def _finite(name: str, values: Sequence[float], n: int) -> None:
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise MapperMessageError(name, f"must be {n} finite numbers")


def _header(frames: Sequence[Any], n_frames: tuple[int, ...], decoder: Any) -> Any:
    if len(frames) not in n_frames:
        raise MapperMessageError("frames", f"{len(frames)} frames, expected "
                                 f"{' or '.join(map(str, n_frames))}")
    raw = _bytes(frames[0])
    if len(raw) > HEADER_MAX_BYTES:
        raise MapperMessageError("header", f"{len(raw)} bytes, at most {HEADER_MAX_BYTES}")
    try:
        return decoder.decode(raw)
    except msgspec.DecodeError as e:
        raise MapperMessageError("header", f"not a valid message ({e})") from None


def _bytes(frame: Any) -> memoryview:
    return memoryview(frame.buffer if isinstance(frame, zmq.Frame) else frame).cast("B")


def encode_cloud(msg: CloudFrame, points: npt.NDArray[np.float32]) -> list[Any]:
    return [_ENCODER.encode(msg), np.ascontiguousarray(points, dtype=np.float32)]


def decode_cloud(frames: Sequence[Any], max_points: int
                 ) -> tuple[CloudFrame, npt.NDArray[np.float32]]:
    msg: CloudFrame = _header(frames, (2,), _CLOUD_DECODER)
    if msg.n_points > max_points:
        raise MapperMessageError("n_points", f"{msg.n_points}, at most {max_points}")
    data = _bytes(frames[1])
    if len(data) != 12 * msg.n_points:
        raise MapperMessageError("points", f"{len(data)} bytes, expected 12 x n_points = "
                                 f"{12 * msg.n_points}")
    if not math.isfinite(msg.stamp_s):
        raise MapperMessageError("stamp_s", "must be finite")
    _finite("base_t_camera", msg.base_t_camera, 16)
    _finite("world_t_base", msg.world_t_base, 3)
    pts = np.frombuffer(data, dtype=np.float32).reshape(msg.n_points, 3)
    if not np.isfinite(pts).all():
        raise MapperMessageError("points", "must be finite")
    return msg, pts


def encode_map(msg: MapFrame, cost: npt.NDArray[np.float32],
               occupancy: npt.NDArray[np.uint8] | None) -> list[Any]:
    out = [_ENCODER.encode(msg), np.ascontiguousarray(cost, dtype=np.float32)]
    if occupancy is not None:
        out.append(np.ascontiguousarray(occupancy, dtype=np.uint8))
    return out


@dataclass
class MapUpdate:
    """A map from the worker, checked and copied (the arrays are the runtime's own)."""

    header: MapFrame
    pose: SE2
    cost: npt.NDArray[np.float32]
    occupancy: npt.NDArray[np.uint8] | None


def decode_map(frames: Sequence[Any], shape: tuple[int, int]) -> MapUpdate:
    msg: MapFrame = _header(frames, (2, 3), _MAP_DECODER)
    if len(frames) != 2 + int(msg.occupancy):
        raise MapperMessageError("frames", f"{len(frames)} frames with occupancy="
                                 f"{msg.occupancy}, expected {2 + int(msg.occupancy)}")
    if (msg.rows, msg.cols) != shape:
        raise MapperMessageError("rows, cols", f"({msg.rows}, {msg.cols}), the grid is {shape}")
    if not math.isfinite(msg.stamp_s):
        raise MapperMessageError("stamp_s", "must be finite")
    _finite("pose", msg.pose, 3)
    cells = shape[0] * shape[1]
    data = _bytes(frames[1])
    if len(data) != 4 * cells:
        raise MapperMessageError("cost", f"{len(data)} bytes, expected 4 x {cells} cells")
    cost = np.frombuffer(data, dtype=np.float32).reshape(shape).copy()
    if not (np.isfinite(cost).all() and cost.min() >= 0.0 and cost.max() <= LETHAL_COST):
        raise MapperMessageError("cost", f"values must be finite, in [0, {LETHAL_COST}]")
    occ = None
    if msg.occupancy:
        data = _bytes(frames[2])
        if len(data) != cells:
            raise MapperMessageError("occupancy", f"{len(data)} bytes, expected {cells} cells")
        occ = np.frombuffer(data, dtype=np.uint8).reshape(shape).copy()
        if occ.max() > 2:
            raise MapperMessageError("occupancy", "values must be 0, 1 or 2")
    return MapUpdate(msg, SE2(*msg.pose), cost, occ)


# -- the worker -----------------------------------------------------------------------------------
class _GivenPoseStack(NavStack):
    """The NavStack, its clouds placed with a pose given per frame (the runtime's fusion)."""

    given_pose: SE2 = SE2()

    def world_t_camera(self, base_t_camera: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        out: npt.NDArray[np.float64] = planar_matrix(self.given_pose) @ np.asarray(
            base_t_camera, float)
        return out


class MapWorker:
    """The worker's state and its step (no I/O): a frame in, a map message out (or None)."""

    def __init__(self, setup: MapperSetup) -> None:
        self.setup = setup
        geometry = GridGeometry(setup.origin_x_m, setup.origin_y_m, setup.resolution_m)
        self.stack = _GivenPoseStack(setup.nav, geometry, (setup.rows, setup.cols), SE2(), 0.0)
        self.clouds = 0
        self.clouds_dropped = 0
        self.clouds_refused = 0
        self.maps_dropped = 0
        self.last_refusal = ""

    def refuse(self, why: str) -> None:
        self.clouds_refused += 1
        self.last_refusal = why
        log.warning("mapper: cloud refused: %s", why)

    def on_frames(self, frames: Sequence[Any]) -> list[Any] | None:
        """One cloud message: the map message to send, or None (nothing changed, or refused)."""
        self.clouds += 1
        try:
            msg, pts = decode_cloud(frames, self.setup.max_points)
        except MapperMessageError as e:
            self.refuse(str(e))
            return None
        st = self.stack
        before = (st.map_updates, st.cost_updates)
        st.given_pose = SE2(*msg.world_t_base)
        st.slam_ok = msg.slam_ok
        st.mapping = msg.mapping
        try:
            st.on_cloud(pts, np.asarray(msg.base_t_camera, float).reshape(4, 4), msg.stamp_s)
        except (ValueError, YorError) as e:  # the mapping's own checks (a MappingError)
            self.refuse(f"{type(e).__name__}: {e}")
            return None
        if (st.map_updates, st.cost_updates) == before:
            return None
        mapped = st.map_updates != before[0]
        head = MapFrame(seq=msg.seq, stamp_s=msg.stamp_s, pose=list(msg.world_t_base),
                        rows=st.shape[0], cols=st.shape[1], occupancy=mapped,
                        map_updates=st.map_updates, cost_updates=st.cost_updates,
                        clouds=self.clouds, clouds_dropped=self.clouds_dropped,
                        clouds_refused=self.clouds_refused, maps_dropped=self.maps_dropped,
                        last_refusal=self.last_refusal)
        return encode_map(head, st.fuser.fused, st.occupancy if mapped else None)


def run_worker(setup: MapperSetup) -> int:
    """The worker's loop: the newest cloud waiting (older ones dropped), its map sent. Returns
    0 when the runtime (its parent process) is gone; SIGTERM ends it by SystemExit."""
    worker = MapWorker(setup)
    ctx = zmq.Context()
    clouds = ctx.socket(zmq.PULL)
    maps = ctx.socket(zmq.PUSH)
    for s in (clouds, maps):
        s.setsockopt(zmq.LINGER, 0)
        s.setsockopt(zmq.RCVHWM, QUEUE_FRAMES)
        s.setsockopt(zmq.SNDHWM, QUEUE_FRAMES)
    clouds.setsockopt(zmq.MAXMSGSIZE, 12 * setup.max_points + 2 * HEADER_MAX_BYTES)
    clouds.connect(setup.clouds_url)
    maps.connect(setup.maps_url)
    try:
        while os.getppid() == setup.parent_pid:
            if not clouds.poll(int(PARENT_CHECK_S * 1000)):
                continue
            newest = None
            while True:
                try:
                    frames = clouds.recv_multipart(zmq.NOBLOCK, copy=False)
                except zmq.Again:
                    break
                if newest is not None:
                    worker.clouds_dropped += 1
                newest = frames
            if newest is None:
                continue
            out = worker.on_frames(newest)
            if out is not None:
                try:
                    maps.send_multipart(out, zmq.NOBLOCK, copy=False)
                except zmq.Again:
                    worker.maps_dropped += 1
        return 0
    finally:
        clouds.close(0)
        maps.close(0)
        ctx.term()


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m yor_host.runtime.mapper",
                                 description="yor supervise's mapping worker (started by it)")
    ap.add_argument("dir", help=f"the runtime's private directory (holding {SETUP_FILE})")
    args = ap.parse_args(argv)
    setup = msgspec.json.decode(Path(args.dir, SETUP_FILE).read_bytes(), type=MapperSetup)
    # Ctrl-C in a terminal reaches the whole process group: the runtime stops this worker.
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def _term(_sig: int, _frame: Any) -> None:
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, _term)
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    code = run_worker(setup)
    # The runtime is gone (killed: it could not clean up): its private directory too.
    shutil.rmtree(args.dir, ignore_errors=True)
    return code


# -- the runtime's side ---------------------------------------------------------------------------
class MapperLink:
    """The runtime's end: the sockets, the worker process, its supervision (see the module
    docstring). :meth:`send_cloud` from the thread feeding clouds, :meth:`poll` from the ``nav``
    loop; ``clock``: the runtime's (for the restart back-off)."""

    def __init__(self, nav: NavConfig, geometry: GridGeometry, shape: tuple[int, int], *,
                 clock: Callable[[], float], max_points: int,
                 on_event: Callable[[str], None] = lambda _s: None,
                 python: str = sys.executable) -> None:
        self.shape = (int(shape[0]), int(shape[1]))
        self.clock = clock
        self.on_event = on_event
        self.python = python
        self.dir = Path(tempfile.mkdtemp(prefix="yor-mapper-"))  # mode 0700
        self._ctx = zmq.Context()
        self._clouds = self._ctx.socket(zmq.PUSH)
        self._maps = self._ctx.socket(zmq.PULL)
        cells = self.shape[0] * self.shape[1]
        for s in (self._clouds, self._maps):
            s.setsockopt(zmq.LINGER, 0)
            s.setsockopt(zmq.SNDHWM, QUEUE_FRAMES)
            s.setsockopt(zmq.RCVHWM, QUEUE_FRAMES)
        # A memory backstop only (a larger message drops the connection); sizes are checked
        # exactly, and refusals counted, in decode_map.
        self._maps.setsockopt(zmq.MAXMSGSIZE, 4 * (5 * cells + HEADER_MAX_BYTES))
        self.clouds_url = f"ipc://{self.dir}/clouds"
        self.maps_url = f"ipc://{self.dir}/maps"
        self._clouds.bind(self.clouds_url)
        self._maps.bind(self.maps_url)
        setup = MapperSetup(nav=nav, origin_x_m=geometry.origin_x_m,
                            origin_y_m=geometry.origin_y_m, resolution_m=geometry.resolution_m,
                            rows=self.shape[0], cols=self.shape[1], clouds_url=self.clouds_url,
                            maps_url=self.maps_url, parent_pid=os.getpid(),
                            max_points=max_points)
        (self.dir / SETUP_FILE).write_bytes(msgspec.json.encode(setup))
        self._send_lock = threading.Lock()
        self.proc: subprocess.Popen[bytes] | None = None
        self._started_at = -math.inf
        self._restart_at: float | None = None
        self._backoff_s = RESTART_S
        self._closed = False
        self.status = "not started"
        self.restarts = 0
        self.clouds_sent = 0
        self.clouds_not_sent = 0  # the worker down or behind: the send would have blocked
        self.maps = 0
        self.refused = 0
        self.last_refusal = ""
        self.worker: MapFrame | None = None  # the newest map's header (the worker's counters)
        self.last: MapUpdate | None = None  # the newest map handed over
        self._pending: MapUpdate | None = None
        self._offsets = (0, 0)  # map_updates, cost_updates of the workers before this one

    @property
    def map_updates(self) -> int:
        """Voxel-map updates, every worker's since the runtime started."""
        return self._offsets[0] + (0 if self.worker is None else self.worker.map_updates)

    @property
    def cost_updates(self) -> int:
        """Planner cost-map updates, every worker's since the runtime started."""
        return self._offsets[1] + (0 if self.worker is None else self.worker.cost_updates)

    # -- the process ---------------------------------------------------------------------------
    def start(self) -> None:
        if self.proc is None and self._restart_at is None and not self._closed:
            self._spawn()

    def _spawn(self) -> None:
        now = self.clock()
        # One BLAS thread (unless set otherwise): its products are N x 3 by 3 x 3, and idle BLAS
        # threads spinning would take the control process's core.
        env = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", **os.environ}
        try:
            self.proc = subprocess.Popen([self.python, "-m", "yor_host.runtime.mapper",
                                          str(self.dir)], stdin=subprocess.DEVNULL, env=env)
        except OSError as e:  # never an error of the runtime's loop (that would e-stop)
            self._restart_at = now + self._backoff_s
            self.status = f"down: cannot start ({e}), retrying in {self._backoff_s:.1f} s"
            self.on_event(f"mapping worker: {self.status}")
            self._backoff_s = min(2.0 * self._backoff_s, RESTART_MAX_S)
            return
        self._started_at = now
        self._restart_at = None
        self.status = "running"

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def _supervise(self, now: float) -> None:
        proc = self.proc
        if self._closed or (proc is None and self._restart_at is None):
            return
        if self._restart_at is None and proc is not None:
            code = proc.poll()
            if code is None:
                if now - self._started_at >= HEALTHY_S:
                    self._backoff_s = RESTART_S
                return
            self._restart_at = now + self._backoff_s
            self.status = f"down: exit code {code}, restarting in {self._backoff_s:.1f} s"
            self.on_event(f"mapping worker (pid {proc.pid}) exited with code {code}; "
                          f"navigation stops when its cost map is stale; restarting in "
                          f"{self._backoff_s:.1f} s")
            self._backoff_s = min(2.0 * self._backoff_s, RESTART_MAX_S)
        elif self._restart_at is not None and now >= self._restart_at:
            self.restarts += 1
            if self.worker is not None:  # the counters go on from the last worker's
                self._offsets = (self.map_updates, self.cost_updates)
                self.worker = None
            self._spawn()
            if self._restart_at is None:
                self.on_event(f"mapping worker restarted (pid {self.pid}), its map empty")

    def close(self) -> None:
        """Stop the worker (SIGTERM, up to ``TERM_WAIT_S``, then SIGKILL), close the sockets,
        remove the directory."""
        if self._closed:
            return
        self._closed = True
        proc = self.proc
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(TERM_WAIT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(TERM_WAIT_S)
        self.status = "stopped"
        with self._send_lock:
            self._clouds.close(0)
        self._maps.close(0)
        self._ctx.term()
        shutil.rmtree(self.dir, ignore_errors=True)

    # -- messages ------------------------------------------------------------------------------
    def send_cloud(self, seq: int, points: npt.ArrayLike, base_t_camera: npt.ArrayLike,
                   stamp_s: float, world_t_base: SE2, slam_ok: bool, mapping: bool) -> bool:
        """Hand one frame to the worker; False (counted) when it would have to wait."""
        pts = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
        msg = CloudFrame(seq=seq, stamp_s=float(stamp_s), n_points=len(pts),
                         base_t_camera=[float(v) for v in np.asarray(base_t_camera).ravel()],
                         world_t_base=[world_t_base.x, world_t_base.y, world_t_base.theta],
                         slam_ok=bool(slam_ok), mapping=bool(mapping))
        with self._send_lock:
            if self._closed:
                return False
            try:
                self._clouds.send_multipart(encode_cloud(msg, pts), zmq.NOBLOCK, copy=False)
            except zmq.Again:
                self.clouds_not_sent += 1
                return False
        self.clouds_sent += 1
        return True

    def poll(self, now: float) -> bool:
        """Watch the worker (restart it when due) and read the maps waiting; True when a new
        checked map is pending for :meth:`take`."""
        self._supervise(now)
        if self._closed:
            return False
        while True:
            try:
                frames = self._maps.recv_multipart(zmq.NOBLOCK, copy=False)
            except zmq.Again:
                break
            try:
                upd = decode_map(frames, self.shape)
            except ValueError as e:  # a MapperMessageError, or numpy refusing the bytes
                self.refused += 1
                self.last_refusal = str(e)
                log.warning("mapper: map refused: %s", e)
                continue
            self.maps += 1
            self.worker = upd.header
            if upd.occupancy is None and self._pending is not None:
                upd.occupancy = self._pending.occupancy  # a newer cost map; keep the grid
            self._pending = upd
        return self._pending is not None

    def take(self) -> MapUpdate | None:
        """The newest checked map since the last take, or None."""
        upd, self._pending = self._pending, None
        if upd is not None:
            self.last = upd
        return upd

    def counts(self) -> dict[str, Any]:
        w = self.worker
        return {"pid": self.pid, "restarts": self.restarts, "clouds_sent": self.clouds_sent,
                "clouds_not_sent": self.clouds_not_sent, "maps": self.maps,
                "maps_refused": self.refused, "last_refusal": self.last_refusal,
                "worker_clouds_dropped": 0 if w is None else w.clouds_dropped,
                "worker_clouds_refused": 0 if w is None else w.clouds_refused,
                "worker_maps_dropped": 0 if w is None else w.maps_dropped}


if __name__ == "__main__":
    sys.exit(main())
