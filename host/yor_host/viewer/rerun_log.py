"""The robot in a Rerun viewer: one state snapshot (and what goes with it) to a Rerun recording.

:class:`RerunLog` takes a :class:`ViewFrame` -- the runtime's state dict
(:meth:`yor_host.runtime.robot.RobotRuntime.state`, keys in :mod:`yor_host.runtime.state`) plus
what the state dict does not carry (the cost map, the planned path, the EE targets, camera
images, the runtime's events, where the top of the lift is) -- or one simulator ground-truth
snapshot (:meth:`RerunLog.log_truth`, any object with the fields of ``hil_sim.truth.Truth``), and
logs it on the ``robot_time`` timeline at the snapshot's own stamp (``t_s``: the runtime's
monotonic clock, the simulator's ``time.monotonic()``; the same clock on one machine). The logger
never reads a clock: everything it rate-limits (the paths, the cost map, the images) it limits by
those stamps. Entity paths: docs/viewer.md (and the ``ENTITY_*`` names below).

Where the recording goes, :func:`parse_target` / :func:`open_recording`: ``serve`` (a Rerun
relay on 127.0.0.1 in this process, memory-bounded, for ``rerun --connect``), ``FILE.rrd`` (a
file the viewer opens, written as it goes), or a viewer's URL (``rerun+http://HOST:9876/relay``:
pushed to a viewer running on a workstation).

Rerun is the optional extra ``rerun`` (``pip install 'yor[rerun]'``); :func:`require_rerun`
imports it or raises :class:`RerunMissingError` naming that command. Nothing here imports it at
module import time.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import timedelta
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import numpy.typing as npt

from yor_host.config.nav_params import LETHAL_COST
from yor_host.core.errors import ToolError

if TYPE_CHECKING:
    import rerun

__all__ = [
    "RERUN_HINT", "TIMELINE", "CostMapView", "RerunLog", "RerunMissingError", "RerunTarget",
    "TruthLike", "ViewFrame", "announce", "open_recording", "parse_target", "require_rerun",
    "state_from_client", "target_arg",
]

RERUN_HINT = "pip install 'yor[rerun]'"
"""The command that installs the optional extra (named in every error about a missing Rerun)."""
TIMELINE = "robot_time"
"""The timeline every entity is logged on: the state's stamp (s, the runtime's monotonic clock)."""
SIM_TIMELINE = "sim_time"
"""The simulator's own simulated time (ground truth only)."""
APPLICATION_ID = "yor"
SERVE_MEMORY_LIMIT = "256MiB"
"""``serve``: what the relay keeps for late viewers (the oldest data is dropped beyond it)."""
SUBSYSTEMS = ("lift", "base", "arm_left", "arm_right", "gripper_left", "gripper_right")
SIDES = ("left", "right")
JOINTS = [f"j{k}" for k in range(1, 7)]
PATH_STEP_M = 0.01  # a driven path gets a point when the base moved this far
PATH_MAX_POINTS = 4000  # beyond: every other point dropped (the shape stays)
PATH_EVERY_S = 1.0  # the path strips are logged this often (robot time)
MAP_EVERY_S = 1.0  # the cost map at most this often, and only when it changed
IMAGE_EVERY_S = 0.2  # each camera at most this often (5 Hz), JPEG
JPEG_QUALITY = 85
_EPS_S = 1e-6  # stamps 0.2 s apart by their float sum still count as 0.2 s apart


class RerunMissingError(ToolError):
    """``--rerun`` without the rerun-sdk package installed."""


def require_rerun() -> Any:
    """The ``rerun`` module, or :class:`RerunMissingError` naming ``pip install 'yor[rerun]'``."""
    try:
        import rerun as rr
    except ImportError as e:
        raise RerunMissingError(
            f"--rerun needs the Rerun SDK (the optional extra rerun): {RERUN_HINT} "
            f"(import rerun failed: {e})") from e
    return rr


# -- where the recording goes ------------------------------------------------------------------
@dataclass(frozen=True)
class RerunTarget:
    """``kind``: ``serve`` (a relay here on 127.0.0.1), ``save`` (``where`` = the .rrd path) or
    ``connect`` (``where`` = a viewer's URL)."""

    kind: str
    where: str = ""

    def describe(self) -> str:
        return {"serve": "a Rerun relay on 127.0.0.1", "save": f"the file {self.where}",
                "connect": f"the viewer at {self.where}"}[self.kind]


_URL_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")


def parse_target(text: str) -> RerunTarget:
    """``serve``, ``FILE.rrd`` or a viewer URL (``rerun+http://HOST:PORT/relay``); anything else
    a ValueError naming the accepted forms (argparse reports it as a usage error)."""
    t = text.strip()
    if t == "serve":
        return RerunTarget("serve")
    if t.startswith(_URL_SCHEMES):
        return RerunTarget("connect", t)
    if t.endswith(".rrd") and len(t) > len(".rrd"):
        return RerunTarget("save", t)
    raise ValueError(f"--rerun {text!r}: expected serve, a FILE.rrd to write, or a viewer URL "
                     f"({', '.join(s + '...' for s in _URL_SCHEMES)}, e.g. "
                     "rerun+http://127.0.0.1:9876/relay)")


def announce(target: RerunTarget, where: str) -> str:
    """One line saying where the recording goes (and, serving, how to look at it)."""
    if target.kind == "serve":
        return (f"rerun: serving on {where} (rerun --connect {where}; from a workstation "
                "through an SSH tunnel to this port)")
    return f"rerun: writing {where}" if target.kind == "save" else f"rerun: sending to {where}"


def open_recording(target: RerunTarget, name: str, recording_id: str | None = None, *,
                   long_running: bool = False) -> tuple[Any, str]:
    """A new recording (application ``yor``, named ``name``) sent to ``target``; returns it
    and where it goes (the relay's URI for ``serve``). Raises RerunMissingError without Rerun and
    ToolError when the sink cannot be opened (a port in use, a directory that is not there).

    ``long_running`` (``yor supervise``, ``yor sim``: hours) with a file: no footer (Rerun keeps
    every chunk's metadata in memory until it writes the footer; a file without one is still
    whole, read by ``RrdReader(...).stream()``, and ``rerun rrd optimize`` adds it), and the
    batcher writes once a second instead of every 200 ms (fewer, larger chunks; a live viewer
    keeps the 200 ms)."""
    rr = require_rerun()
    to_file = long_running and target.kind == "save"
    batcher = rr.ChunkBatcherConfig(flush_tick=timedelta(seconds=1)) if to_file else None
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id, batcher_config=batcher)
    # Only the state's own stamps: no wall-clock log_time, no per-call log_tick timelines.
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    try:
        if target.kind == "save":
            file = Path(target.where).expanduser()
            if not file.resolve().parent.is_dir():
                raise ToolError(f"--rerun {target.where}: the directory "
                                f"{file.resolve().parent} does not exist")
            rec.save(file, write_footer=not to_file)
            where = str(file)
        elif target.kind == "connect":
            rec.connect_grpc(target.where)
            where = target.where
        else:
            where = rec.serve_relay(bind_ip="127.0.0.1", server_memory_limit=SERVE_MEMORY_LIMIT)
    except (RuntimeError, OSError, ValueError) as e:
        raise ToolError(f"--rerun: cannot open {target.describe()}: {e}") from e
    rec.send_recording_name(name)
    return rec, str(where)


# -- what is logged ----------------------------------------------------------------------------
@dataclass(frozen=True)
class CostMapView:
    """The planner's cost map (rows = y, cols = x; values in [0, LETHAL_COST]) and its grid:
    the corner of cell (0, 0) and the cell size. ``seq``: changes when the map does."""

    cost: npt.NDArray[Any]
    origin_x_m: float
    origin_y_m: float
    resolution_m: float
    seq: int = 0


@dataclass
class ViewFrame:
    """One sample of the robot: ``state`` (the runtime's state dict, ``t_s`` its stamp) and what
    the state dict does not carry, each optional: ``lift_top_in_base_m`` (the ``lift_top`` frame's
    origin in the base frame, for placing the EEs), the cost map, the planned path ((N, 2) x, y
    in the map frame), EE targets (side -> (position (3,), quaternion wxyz (4,)) relative to the
    top of the lift), new camera images (name -> (H, W, 3) uint8), runtime events since the last
    frame ((t_s, name, text))."""

    state: Mapping[str, Any]
    lift_top_in_base_m: Sequence[float] | None = None
    cost_map: CostMapView | None = None
    planned_path: npt.NDArray[Any] | None = None
    ee_targets: dict[str, tuple[Sequence[float], Sequence[float]]] = field(default_factory=dict)
    images: dict[str, npt.NDArray[Any]] = field(default_factory=dict)
    events: list[tuple[float, str, str]] = field(default_factory=list)


class TruthLike(Protocol):
    """The fields of ``hil_sim.truth.Truth`` the logger reads (the robot never imports it)."""

    t_s: float
    sim_time_s: float
    base_pose: list[float]
    base_twist: list[float]
    lift_height_m: float
    lift_velocity_mps: float
    ee_world: dict[str, list[float]]
    ee_lift_top: dict[str, list[float]]
    gripper_rad: dict[str, float]
    box_pos_m: list[float]
    box_quat_wxyz: list[float]


def _finite(values: Sequence[Any] | None) -> list[float] | None:
    """``values`` as floats when every one is a finite number, else None (not logged)."""
    if values is None:
        return None
    out: list[float] = []
    for v in values:
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            return None
        out.append(float(v))
    return out


def _xyzw(quat_wxyz: Sequence[float]) -> list[float]:
    w, x, y, z = quat_wxyz
    return [x, y, z, w]


class _Path:
    """A driven path: a point when the pose moved ``PATH_STEP_M``, thinned beyond the cap."""

    def __init__(self) -> None:
        self.points: list[tuple[float, float]] = []
        self.logged_at = -math.inf
        self.changed = False

    def add(self, x: float, y: float) -> None:
        p = self.points
        if p and math.hypot(x - p[-1][0], y - p[-1][1]) < PATH_STEP_M:
            return
        p.append((x, y))
        if len(p) > PATH_MAX_POINTS:
            self.points = [*p[:-1:2], p[-1]]
        self.changed = True

    def due(self, t_s: float) -> bool:
        return self.changed and len(self.points) >= 2 and (
            t_s - self.logged_at >= PATH_EVERY_S - _EPS_S or t_s < self.logged_at)


class RerunLog:
    """Logs :class:`ViewFrame` s and ground-truth snapshots to ``recording`` (a
    ``rerun.RecordingStream``), each at its own stamp on the ``robot_time`` timeline. One thread
    at a time (the time cursor is per thread). ``close()`` flushes and closes the sink."""

    def __init__(self, recording: rerun.RecordingStream) -> None:
        self.rr = require_rerun()
        self.rec = recording
        self.frames = 0
        self._static_done: set[str] = set()
        self._sub: dict[str, tuple[str, str]] = {}  # subsystem -> (state, latched) logged
        self._estop: tuple[bool, str] | None = None
        self._nav: tuple[str, str, str] | None = None
        self._paths = {k: _Path() for k in ("base", "odometry", "truth")}
        self._map_seq: int | None = None
        self._map_at = -math.inf
        self._planned: Any = None
        self._image_at: dict[str, float] = {}
        self._had_targets = False
        self._closed = False

    # -- the sink ------------------------------------------------------------------------------
    def _log(self, path: str, *what: Any, static: bool = False) -> None:
        self.rec.log(path, *what, static=static)

    def _time(self, t_s: float, sim_time_s: float | None = None) -> None:
        self.rec.set_time(TIMELINE, duration=float(t_s))
        if sim_time_s is not None:
            self.rec.set_time(SIM_TIMELINE, duration=float(sim_time_s))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.rec.flush()
        self.rec.disconnect()

    def _statics(self, truth: bool) -> None:
        """Once per recording: the world's axes (z up), the frames' axes, the series' names."""
        kind = "truth" if truth else "robot"
        if kind in self._static_done:
            return
        rr = self.rr
        if not self._static_done:
            self._log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._static_done.add(kind)
        pose_names = ["x_m", "y_m", "theta_rad"]
        twist_names = ["vx_mps", "vy_mps", "omega_radps"]
        if truth:
            axes = [("world/truth/base", 0.3), ("world/truth/ee_left", 0.08),
                    ("world/truth/ee_right", 0.08), ("world/truth/box", 0.15)]
            series = {"robot/truth/base_pose": pose_names, "robot/truth/base_twist": twist_names}
        else:
            axes = [("world/base", 0.3), ("world/odometry", 0.2)]
            series = {"robot/base/odometry": pose_names, "robot/base/fused_pose": pose_names,
                      "robot/base/command": twist_names}
            for side in SIDES:
                axes += [(f"world/base/lift_top/ee_{side}", 0.08),
                         (f"world/base/lift_top/target_{side}", 0.05)]
                for member in ("q_rad", "qd_radps", "current_a", "tau_nm"):
                    series[f"robot/arm_{side}/{member}"] = JOINTS
        for path, length in axes:
            self._log(path, rr.TransformAxes3D(length), static=True)
        for path, names in series.items():
            self._log(path, rr.SeriesLines(names=names), static=True)

    # -- the runtime's state -------------------------------------------------------------------
    def log(self, frame: ViewFrame) -> None:
        """Log one frame at ``frame.state["t_s"]``."""
        st = frame.state
        t = float(st["t_s"])
        self._statics(truth=False)
        self._time(t)
        self.frames += 1
        self._log_supervisor(st)
        self._log_lift(st.get("lift"))
        self._log_base(st.get("base"), t)
        self._log_arms(st, frame)
        self._log_grippers(st)
        self._log_nav(st.get("nav"), frame, t)
        for name, img in frame.images.items():
            self._log_image(t, name, img)
        for et, name, text in frame.events:
            self._time(et)
            self._log("robot/events", self.rr.TextLog(f"{name}: {text}"))
        if frame.events:
            self._time(t)

    def _scalars(self, path: str, values: Sequence[Any] | None) -> None:
        v = _finite(values)
        if v is not None and v:
            self._log(path, self.rr.Scalars(v))

    def _log_supervisor(self, st: Mapping[str, Any]) -> None:
        rr = self.rr
        est = st.get("estop")
        if isinstance(est, Mapping):
            now = (bool(est.get("latched")), str(est.get("reason") or ""))
            if now != self._estop:
                text = f"e-stop latched: {now[1]}" if now[0] else "e-stop clear"
                level = rr.TextLogLevel.ERROR if now[0] else rr.TextLogLevel.INFO
                self._log("robot/estop", rr.TextLog(text, level=level))
                self._estop = now
        for name in SUBSYSTEMS:
            s = st.get(name)
            if not isinstance(s, Mapping) or "state" not in s:
                continue
            state, latched = str(s["state"]), str(s.get("latched") or "")
            old = self._sub.get(name)
            if old is None or old[0] != state:
                level = (rr.TextLogLevel.WARN if state in ("fault", "estopped")
                         else rr.TextLogLevel.INFO)
                was = "" if old is None else f"{old[0]} -> "
                self._log("robot/supervisor", rr.TextLog(f"{name}: {was}{state}", level=level))
            if latched and (old is None or old[1] != latched):
                self._log("robot/faults", rr.TextLog(f"{name}: latched: {latched}",
                                                     level=rr.TextLogLevel.ERROR))
            elif not latched and old is not None and old[1]:
                self._log("robot/faults", rr.TextLog(f"{name}: cleared ({old[1]})",
                                                     level=rr.TextLogLevel.INFO))
            self._sub[name] = (state, latched)
            age = s.get("feedback_age_s")
            if age is not None:
                self._scalars(f"robot/{name}/feedback_age_s", [age])

    def _log_lift(self, lift: Any) -> None:
        if not isinstance(lift, Mapping):
            return
        for member in ("height_m", "velocity_mps"):
            if lift.get(member) is not None:
                self._scalars(f"robot/lift/{member}", [lift[member]])

    @staticmethod
    def _pose(p: Any) -> tuple[float, float, float] | None:
        if not isinstance(p, Mapping):
            return None
        v = _finite([p.get("x_m"), p.get("y_m"), p.get("theta_rad")])
        return None if v is None else (v[0], v[1], v[2])

    def _se2(self, path: str, pose: tuple[float, float, float]) -> None:
        rr = self.rr
        self._log(path, rr.Transform3D(translation=[pose[0], pose[1], 0.0],
                                       rotation=rr.RotationAxisAngle(axis=[0.0, 0.0, 1.0],
                                                                     radians=pose[2])))

    def _strip(self, key: str, path: str, t: float, z: float = 0.0) -> None:
        p = self._paths[key]
        if p.due(t):
            pts = [[x, y, z] for x, y in p.points]
            self._log(path, self.rr.LineStrips3D([pts]))
            p.logged_at, p.changed = t, False

    def _log_base(self, base: Any, t: float) -> None:
        if not isinstance(base, Mapping):
            return
        odom, fused = self._pose(base.get("odometry")), self._pose(base.get("fused_pose"))
        if odom is not None:
            self._se2("world/odometry", odom)
            self._scalars("robot/base/odometry", list(odom))
            self._paths["odometry"].add(odom[0], odom[1])
            self._strip("odometry", "world/odometry_path", t)
        if fused is not None:
            self._scalars("robot/base/fused_pose", list(fused))
        shown = fused if fused is not None else odom
        if shown is not None:
            self._se2("world/base", shown)
            self._paths["base"].add(shown[0], shown[1])
            self._strip("base", "world/driven_path", t)
        out = base.get("last_output")
        if isinstance(out, Mapping):
            self._scalars("robot/base/command",
                          [out.get("vx_mps"), out.get("vy_mps"), out.get("omega_radps")])

    def _log_arms(self, st: Mapping[str, Any], frame: ViewFrame) -> None:
        rr = self.rr
        top = _finite(frame.lift_top_in_base_m)
        if top is not None and len(top) == 3:
            self._log("world/base/lift_top", rr.Transform3D(translation=top))
        ee_points: list[list[float]] = []
        for side in SIDES:
            arm = st.get(f"arm_{side}")
            if not isinstance(arm, Mapping):
                continue
            for member in ("q_rad", "qd_radps", "current_a", "tau_nm"):
                self._scalars(f"robot/arm_{side}/{member}", arm.get(member))
            ee = arm.get("ee_pose")
            if isinstance(ee, Mapping):
                pos, quat = _finite(ee.get("position_m")), _finite(ee.get("quat_wxyz"))
                if pos is not None and quat is not None and len(pos) == 3 and len(quat) == 4:
                    self._log(f"world/base/lift_top/ee_{side}", rr.Transform3D(
                        translation=pos, quaternion=rr.Quaternion(xyzw=_xyzw(quat))))
                    ee_points.append(pos)
        if ee_points:
            self._log("world/base/lift_top/ee_points", rr.Points3D(ee_points, radii=0.015))
        targets: list[list[float]] = []
        for side, (tpos, tquat) in sorted(frame.ee_targets.items()):
            pos, quat = _finite(tpos), _finite(tquat)
            if pos is None or quat is None or len(pos) != 3 or len(quat) != 4:
                continue
            self._log(f"world/base/lift_top/target_{side}", rr.Transform3D(
                translation=pos, quaternion=rr.Quaternion(xyzw=_xyzw(quat))))
            targets.append(pos)
        if targets or self._had_targets:  # logged while there are targets, once more empty
            self._log("world/base/lift_top/ee_targets",
                      rr.Points3D(targets, radii=0.02, colors=[255, 160, 0]))
        self._had_targets = bool(targets)

    def _log_grippers(self, st: Mapping[str, Any]) -> None:
        for side in SIDES:
            g = st.get(f"gripper_{side}")
            if not isinstance(g, Mapping):
                continue
            for member in ("position_rad", "effort_ma", "goal_position_rad"):
                if g.get(member) is not None:
                    self._scalars(f"robot/gripper_{side}/{member}", [g[member]])

    def _log_nav(self, nav: Any, frame: ViewFrame, t: float) -> None:
        rr = self.rr
        if isinstance(nav, Mapping) and nav.get("configured"):
            now = (str(nav.get("mode") or ""), str(nav.get("phase") or ""),
                   str(nav.get("stop_reason") or ""))
            if now != self._nav:
                goal = nav.get("goal")
                g = self._pose(goal)
                text = (f"mode {now[0] or '-'}, phase {now[1]}"
                        + (f", goal ({g[0]:.3f}, {g[1]:.3f}, {g[2]:.3f}) in "
                           f"{nav.get('frame', 'map')}" if g is not None else "")
                        + (f", stopped: {now[2]}" if now[2] else ""))
                self._log("robot/nav", rr.TextLog(text))
                self._log("world/nav/goal", rr.Points3D([[g[0], g[1], 0.0]], radii=0.05,
                                                        colors=[0, 200, 0])
                          if g is not None else rr.Points3D([]))
                self._nav = now
        cm = frame.cost_map
        if cm is not None and (cm.seq != self._map_seq) and (
                t - self._map_at >= MAP_EVERY_S - _EPS_S or t < self._map_at):
            self._log_cost_map(cm)
            self._map_seq, self._map_at = cm.seq, t
        wp = frame.planned_path
        if wp is not self._planned:  # a new plan (or none any more)
            self._planned = wp
            if wp is None or len(wp) < 2:
                self._log("world/nav/planned_path", rr.LineStrips3D([]))
                self._log("map/planned_path", rr.LineStrips2D([]))
            else:
                pts = np.asarray(wp, dtype=np.float64)[:, :2]
                self._log("world/nav/planned_path", rr.LineStrips3D(
                    [np.column_stack([pts, np.full(len(pts), 0.01)])], colors=[0, 200, 0]))
                if cm is not None:
                    self._log("map/planned_path", rr.LineStrips2D(
                        [self._pixels(cm, pts)], colors=[0, 200, 0]))

    @staticmethod
    def _pixels(cm: CostMapView, xy: npt.NDArray[Any]) -> npt.NDArray[np.float64]:
        """Map-frame (x, y) as pixel (u, v) of the cost-map image (+y up: row 0 is the top)."""
        rows = cm.cost.shape[0]
        u = (xy[:, 0] - cm.origin_x_m) / cm.resolution_m
        v = rows - (xy[:, 1] - cm.origin_y_m) / cm.resolution_m
        return np.column_stack([u, v])

    def _log_cost_map(self, cm: CostMapView) -> None:
        c = np.nan_to_num(np.asarray(cm.cost, dtype=np.float32), nan=0.0, posinf=LETHAL_COST)
        img = (np.clip(c / LETHAL_COST, 0.0, 1.0) * 255.0).astype(np.uint8)
        self._log("map/cost", self.rr.Image(np.ascontiguousarray(np.flipud(img))))

    def _log_image(self, t: float, name: str, img: npt.NDArray[Any]) -> None:
        last = self._image_at.get(name, -math.inf)
        if t - last < IMAGE_EVERY_S - _EPS_S and t >= last:
            return
        a = np.asarray(img)
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
            return  # not an RGB image: skipped
        self._log(f"camera/{name}", self.rr.Image(a).compress(jpeg_quality=JPEG_QUALITY))
        self._image_at[name] = t

    # -- the simulator's ground truth ----------------------------------------------------------
    def log_true_base(self, t_s: float, x_m: float, y_m: float, yaw_rad: float) -> None:
        """The base's true pose (and its path) alone at ``t_s`` (the lock-step demos)."""
        self._statics(truth=True)
        self._time(t_s)
        self._true_base(float(t_s), (float(x_m), float(y_m), float(yaw_rad)))

    def _true_base(self, t: float, pose: tuple[float, float, float]) -> None:
        self._se2("world/truth/base", pose)
        self._scalars("robot/truth/base_pose", list(pose))
        self._paths["truth"].add(pose[0], pose[1])
        self._strip("truth", "world/truth/driven_path", t)

    def log_truth(self, truth: TruthLike, images: Mapping[str, npt.NDArray[Any]] | None = None
                  ) -> None:
        """Log one ground-truth snapshot at ``truth.t_s`` (and ``sim_time`` at its simulated
        time): the base's true pose and path, the EE sites in the world, the box, the lift's
        travel, the jaws; ``images``: the simulator's rendered cameras."""
        rr = self.rr
        t = float(truth.t_s)
        self._statics(truth=True)
        self._time(t, truth.sim_time_s)
        self.frames += 1
        bp = _finite(truth.base_pose)
        if bp is not None and len(bp) == 3:
            self._true_base(t, (bp[0], bp[1], bp[2]))
        self._scalars("robot/truth/base_twist", truth.base_twist)
        self._scalars("robot/truth/lift_height_m", [truth.lift_height_m])
        self._scalars("robot/truth/lift_velocity_mps", [truth.lift_velocity_mps])
        pts: list[list[float]] = []
        for side in SIDES:
            ee = _finite(truth.ee_world.get(side))
            if ee is not None and len(ee) == 7:
                self._log(f"world/truth/ee_{side}", rr.Transform3D(
                    translation=ee[:3], quaternion=rr.Quaternion(xyzw=_xyzw(ee[3:]))))
                pts.append(ee[:3])
            if side in truth.gripper_rad:
                self._scalars(f"robot/truth/gripper_{side}_rad", [truth.gripper_rad[side]])
        if pts:
            self._log("world/truth/ee_points", rr.Points3D(pts, radii=0.015))
        box, bq = _finite(truth.box_pos_m), _finite(truth.box_quat_wxyz)
        if box is not None and bq is not None and len(box) == 3 and len(bq) == 4:
            self._log("world/truth/box", rr.Transform3D(translation=box,
                                                        quaternion=rr.Quaternion(xyzw=_xyzw(bq))))
        for name, img in (images or {}).items():
            self._log_image(t, name, img)


def target_arg(text: str) -> RerunTarget:
    """:func:`parse_target` as an argparse ``type`` (a bad value is a usage error)."""
    import argparse

    try:
        return parse_target(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from e


def state_from_client(s: Any) -> dict[str, Any]:
    """The network interface's state message (``yor_client.messages.RobotState``, what a client
    on a workstation receives) as the runtime's state dict that :meth:`RerunLog.log` takes: the
    stamp, the e-stop, each subsystem's supervisor state and latched fault, the measured lift,
    base (odometry, fused pose; the commanded speed is not in the message and is
    left out), arms and grippers, and the navigation's mode, status and goal."""

    def pose(p: Any) -> dict[str, float] | None:
        return None if p is None else {"x_m": p.x_m, "y_m": p.y_m, "theta_rad": p.yaw_rad}

    out: dict[str, Any] = {"t_s": float(s.stamp_s),
                           "estop": {"latched": bool(s.estopped), "reason": s.estop_reason}}
    for name, st in s.subsystems.items():
        out[name] = {"state": st.state, "latched": st.latched}
    if s.lift is not None:
        out.setdefault("lift", {}).update(height_m=s.lift.height_m,
                                          velocity_mps=s.lift.velocity_mps)
    if s.base is not None:
        out.setdefault("base", {}).update(odometry=pose(s.base.odom),
                                          fused_pose=pose(s.base.fused))
    for side, arm in s.arms.items():
        out.setdefault(f"arm_{side}", {}).update(
            q_rad=[float(v) for v in arm.q], qd_radps=[float(v) for v in arm.qd],
            tau_nm=[float(v) for v in arm.tau],
            ee_pose={"position_m": [float(v) for v in arm.ee_pos],
                     "quat_wxyz": [float(v) for v in arm.ee_quat]})
    for side, g in s.grippers.items():
        out.setdefault(f"gripper_{side}", {}).update(position_rad=g.position_rad,
                                                     effort_ma=g.current_ma)
    if s.nav is not None:
        out["nav"] = {"configured": s.nav.status != "unavailable", "mode": s.nav.mode,
                      "phase": s.nav.status, "frame": s.nav.frame,
                      "goal": pose(s.nav.goal), "stop_reason": s.nav.message}
    return out
