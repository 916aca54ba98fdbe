"""The navigation demos: the paper's tally-mark loop (``yor demo tally``) and the dynamic obstacle
avoidance (``yor demo avoid``), in lock-step simulation.

Everything the robot runs is the host's: the `NavStack` (pose fusion of wheel odometry and the
SLAM pose, voxel map, floor, static and live cost maps fused at 10 Hz, the event-driven
replanner and Pure Pursuit at 50 Hz) submits `Source.NAVIGATION` commands to the safety
supervisor, which drives the swerve driver, whose CAN frames move eight emulated SPARKs and the
base's physical plant (`hil_sim.base_demo.BaseSim`). The simulator supplies what the ZED 2i
would: a SLAM pose at 120 Hz with noise, drift, loop closures and latency
(`hil_sim.slam_sim`), and depth clouds ray-cast from the MuJoCo scene at the head camera
(`hil_sim.depth_camera`), with a walking person in the avoid demo (`hil_sim.nav_world`).
Ground truth (the plant's pose, the scene's geometry) is only used for the report: return
errors, clearance, collisions.

Rates: base loop 100 Hz (the supervisor, the driver, odometry), tracking 50 Hz, live depth
cloud 15 Hz (the fuser keeps 10 Hz), voxel map 5 Hz, SLAM 120 Hz.

Both demos start with a mapping pass: the robot turns once in place at its start, the voxel map
integrating what the camera sees. The tally demo keeps mapping as it drives (a static room: the
loop shows the obstacles' far sides); the avoid demo freezes the static map after the pass, so
the walking person only ever enters the live layer and fades from it when gone.
"""

from __future__ import annotations

import itertools
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from hil_sim.base_demo import BaseSim
from hil_sim.depth_camera import DepthCameraParams
from hil_sim.nav_world import (
    AVOID_GOAL,
    AVOID_START,
    TALLY_ORDER,
    Circle2D,
    NavWorld,
    Walker,
    avoid_walker,
    footprint_distance,
)
from hil_sim.slam_sim import SimulatedSlam, SlamNoise
from yor_host.commands import Source
from yor_host.config import RobotConfig
from yor_host.kinematics.odometry import SwerveOdometry
from yor_host.kinematics.se2 import SE2, wrap_angle
from yor_host.kinematics.swerve import ChassisSpeeds
from yor_host.nav.planner import GridGeometry
from yor_host.nav.render import DRIVEN, OBSTACLE_TRAIL, PLANNED, Marker, Polyline, save_map_png
from yor_host.nav.stack import NavStack

# The planner's grid: the 6 x 6 m room (walls' inner faces at +-3.0 m) plus a margin.
GRID = GridGeometry(origin_x_m=-3.2, origin_y_m=-3.2, resolution_m=0.05)
GRID_SHAPE = (128, 128)
# The emulated SPARKs and the plant tick at 500 Hz here instead of the SPARK's 1 kHz (project
# choice: half the cost for minutes of driving; the base's own tests keep 1 kHz).
EMULATOR_PERIOD_S = 0.002
MAPPING_SPIN_RADPS = 0.9  # the mapping pass's turn rate (project choice: under the 1.0 cap)

Say = Callable[[str], None]


@dataclass
class Trace:
    """What happened, from the ground truth and the stack's records."""

    true_xy: list[tuple[float, float]] = field(default_factory=list)
    est_xy: list[tuple[float, float]] = field(default_factory=list)
    walker_xy: list[tuple[float, float]] = field(default_factory=list)
    min_clearance_m: float = math.inf
    min_clearance_obstacle: str = ""
    max_cmd_speed_mps: float = 0.0
    max_cmd_yaw_rate_radps: float = 0.0
    max_true_speed_mps: float = 0.0
    slam_rejected: dict[str, int] = field(default_factory=dict)


class NavSim:
    """The base's lock-step simulation with the navigation stack and the simulated sensors."""

    def __init__(self, cfg: RobotConfig, world: NavWorld, start: SE2, seed: int = 0,
                 slam_noise: SlamNoise | None = None,
                 camera: DepthCameraParams | None = None) -> None:
        self.cfg = cfg
        self.world = world
        self.base = BaseSim(cfg, seed, meter=False, emulator_period_s=EMULATOR_PERIOD_S)
        self.base.calibrate()
        report = self.base.verify()
        if not report.ok:
            raise RuntimeError("emulated base failed verification: " + "; ".join(report.problems))
        self.base.plant.reset((start.x, start.y, start.theta))
        for _ in range(20):
            self.base.step()
        self.t0 = self.base.t
        positions = self.base.driver.module_positions()
        if positions is None:
            raise RuntimeError("no module positions from the emulated base")
        self.odom = SwerveOdometry(self.base.kin, positions, start)
        self.camera = world.camera(camera)
        self.rng = np.random.default_rng(seed + 7)
        # The SLAM map frame is the world frame (origin = identity); its stamps are sim time.
        self.slam = SimulatedSlam(slam_noise if slam_noise is not None else SlamNoise(), seed)
        self._wall_at_update: float | None = None
        self._t_at_update = 0.0
        self.stack = NavStack(cfg.nav, GRID, GRID_SHAPE, start, self.base.t,
                              clock=self._latency_clock)
        self.trace = Trace()
        self._cam_period = 1.0 / self.camera.params.rate_hz
        self._next_cam = self.base.t
        self._nav_period = cfg.nav.tracker.dt_s
        self._next_nav = self.base.t
        self._cmd = ChassisSpeeds()
        self.base.sup.enable("base", self.base.t)
        self.rrd: NavRrd | None = None  # --rrd: the run as a Rerun recording

    def _latency_clock(self) -> float:
        """Sim time plus the wall time spent since this cost-map update began: a replan's
        latency is the computing it took, as it would be on a robot this fast."""
        if self._wall_at_update is None:
            return self.base.t
        return self._t_at_update + (time.perf_counter() - self._wall_at_update)

    @property
    def t(self) -> float:
        return self.base.t

    def true_pose(self) -> SE2:
        x, y, yaw = self.base.plant.pose
        return SE2(x, y, yaw)

    def tick(self, command: ChassisSpeeds | None = None) -> None:
        """One 10 ms base period. `command` overrides the navigator (the mapping pass)."""
        sim = self.base
        t = sim.t + sim.period
        if t + 1e-9 >= self._next_nav:
            self._next_nav += self._nav_period
            self._cmd = command if command is not None else self.stack.step(t)
            out = sim.step(self._cmd, Source.NAVIGATION)
        else:
            out = sim.step()
        sent = out.sent
        if isinstance(sent, ChassisSpeeds):
            tr = self.trace
            tr.max_cmd_speed_mps = max(tr.max_cmd_speed_mps, math.hypot(sent.vx_mps, sent.vy_mps))
            tr.max_cmd_yaw_rate_radps = max(tr.max_cmd_yaw_rate_radps, abs(sent.omega_radps))
        truth = self.true_pose()
        # Odometry into the fusion (the driver's module positions, as on the robot).
        pos = sim.driver.module_positions()
        if pos is not None:
            prev = self.odom.pose
            self.stack.on_odometry(prev.inverse().compose(self.odom.update(pos)), t)
        for sp in self.slam.step(t, truth):
            verdict = self.stack.on_slam(sp.pose, sp.stamp, sp.ok, sp.loop_closure)
            if verdict != "ok":
                self.trace.slam_rejected[verdict] = self.trace.slam_rejected.get(verdict, 0) + 1
        if t + 1e-9 >= self._next_cam:
            self._next_cam += self._cam_period
            self._capture(t, truth)
        self._record(t, truth)
        if self.rrd is not None:
            self.rrd.sample(self, t, truth)

    def _capture(self, t: float, truth: SE2) -> None:
        w = self.world
        w.set_time(t)
        w.set_robot(truth.x, truth.y, truth.theta)
        points, _ = self.camera.capture(w.data, self.rng)
        base_t_cam = self.camera.pose_in_body(w.data)
        self._wall_at_update = time.perf_counter()
        self._t_at_update = t
        self.stack.on_cloud(points, base_t_cam, t)
        self._wall_at_update = None

    def _record(self, t: float, truth: SE2) -> None:
        tr = self.trace
        k = len(tr.true_xy)
        if k == 0 or math.dist(tr.true_xy[-1], (truth.x, truth.y)) >= 0.01:
            tr.true_xy.append((truth.x, truth.y))
            est = self.stack.pose
            tr.est_xy.append((est.x, est.y))
        name, clearance = self.world.nearest_obstacle(truth.x, truth.y, truth.theta, t)
        if clearance < tr.min_clearance_m:
            tr.min_clearance_m, tr.min_clearance_obstacle = clearance, name
        tw = self.base.plant.twist_world
        tr.max_true_speed_mps = max(tr.max_true_speed_mps, math.hypot(tw[0], tw[1]))
        if self.world.walker is not None:
            p = self.world.walker.position(t)
            if p is not None and (not tr.walker_xy or math.dist(tr.walker_xy[-1], p) >= 0.05):
                tr.walker_xy.append(p)

    # -- phases -----------------------------------------------------------------------------

    def mapping_pass(self, say: Say, freeze: bool) -> None:
        """Turn once in place, mapping; then freeze the static map if `freeze`."""
        turned = 0.0
        last = self.stack.pose.theta
        deadline = self.t + 2 * math.pi / MAPPING_SPIN_RADPS + 10.0
        while turned < 2 * math.pi + 0.3 and self.t < deadline:
            self.tick(ChassisSpeeds(0.0, 0.0, MAPPING_SPIN_RADPS))
            th = self.stack.pose.theta
            turned += abs(wrap_angle(th - last))
            last = th
        for _ in range(int(1.0 / self.base.period)):  # come to rest
            self.tick(ChassisSpeeds())
        self.stack.rebuild_global()
        self.stack.mapping = not freeze
        say(f"mapped the room in {self.t - self.t0:.1f} s: {len(self.stack.voxels)} voxels, "
            f"{100 * self.stack.observed_fraction():.0f} % of the grid observed, floor at "
            f"{self.stack.floor.estimate if self.stack.floor.estimate is not None else 0:.3f} m")

    def go_to(self, goal: SE2, dock: bool, timeout_s: float, name: str = "") -> bool:
        """Navigate to `goal`; True if the navigator arrived within `timeout_s`."""
        nav = self.stack.navigator
        nav.set_goal(goal, dock=dock, name=name)
        deadline = self.t + timeout_s
        while not nav.arrived and self.t < deadline:
            self.tick()
        arrived = nav.arrived
        nav.cancel()
        for _ in range(int(0.5 / self.base.period)):  # settle: the supervisor's deceleration
            self.tick(ChassisSpeeds())
        return arrived

    def close(self) -> None:
        self.base.close()

    def save_png(self, path: str | FsPath, title: str, markers: list[Marker]) -> FsPath:
        st = self.stack
        paths = [Polyline(self.trace.true_xy, DRIVEN, 2, "driven (truth, blue)")]
        if st.navigator.waypoints is not None:
            paths.insert(0, Polyline(st.navigator.waypoints, PLANNED, 2, "last plan (green)"))
        if self.trace.walker_xy:
            paths.append(Polyline(self.trace.walker_xy, OBSTACLE_TRAIL, 1, "walker (red)"))
        return save_map_png(path, st.cost, GRID, occupancy=st.occupancy, paths=paths,
                            markers=markers, title=title, scale=5)


# -- tally ---------------------------------------------------------------------------------------


@dataclass
class TallyLoop:
    loop: int
    return_error_mm: float
    dx_mm: float  # paper axes: x right of HOME's heading, z along it
    dz_mm: float
    yaw_error_rad: float
    duration_s: float
    slam_drift_mm: float
    loop_closures: int
    completed: bool


@dataclass
class TallyResult:
    seed: int
    loops: list[TallyLoop]
    max_return_error_mm: float
    # The returns among themselves: the largest distance of a return from their centroid (the
    # first mark's own SLAM error shifts every return alike; this does not contain it).
    return_spread_mm: float
    min_clearance_m: float
    min_clearance_obstacle: str
    collided: bool
    max_commanded_speed_mps: float
    speed_cap_mps: float
    max_commanded_yaw_rate_radps: float
    replans: int
    duration_s: float
    noise_model: dict[str, Any]
    png: str | None = None
    rrd: str | None = None

    @property
    def ok(self) -> bool:
        return (not self.collided and all(lp.completed for lp in self.loops)
                and self.max_commanded_speed_mps <= self.speed_cap_mps + 1e-9)

    def to_json(self) -> str:
        d = asdict(self)
        d["ok"] = self.ok
        return json.dumps(d, sort_keys=True)


LEG_TIMEOUT_S = 60.0
# Where the run starts, behind HOME along its heading. 0: as in the paper's experiment, the
# robot is placed at HOME and makes the first mark there (after the mapping turn and a docking
# that only squares the heading); the SLAM's first keyframe is then HOME itself, so every return
# within its 0.3 m loop-closure radius closes the loop. (A start behind HOME would make the
# first mark a docking from another direction than the returns', whose residuals differ.)
START_BACK_M = 0.0


def run_tally(cfg: RobotConfig, loops: int = 10, seed: int = 0,
              slam_noise: SlamNoise | None = None, png: str | FsPath | None = None,
              progress: Say | None = None, rrd: str | FsPath | None = None) -> TallyResult:
    """HOME -> P1 -> P2 -> P3 -> HOME, `loops` times, docking at HOME; the base's reference point
    (no arm marks in this simulation) at each docking against the first. ``rrd``: also write the
    run as a Rerun recording (:class:`NavRrd`)."""
    if loops < 1:
        raise ValueError(f"loops must be >= 1, got {loops}")
    say = progress or (lambda _s: None)
    recording = NavRrd(rrd, "yor demo tally", say) if rrd is not None else None  # before the run
    world = NavWorld(seed)
    home = world.route["HOME"]
    start = home.compose(SE2(-START_BACK_M, 0.0, 0.0))
    noise = slam_noise if slam_noise is not None else SlamNoise()
    sim = NavSim(cfg, world, start, seed, noise)
    sim.rrd = recording
    try:
        # No moving obstacles here: the voxel map keeps growing (at 5 Hz, gated by the pose
        # quality) as the loop shows the obstacles' far sides.
        sim.mapping_pass(say, freeze=False)
        if not sim.go_to(home, True, LEG_TIMEOUT_S, "HOME"):
            raise RuntimeError("could not dock at HOME for the first mark")
        first = sim.true_pose()
        say(f"first mark at HOME ({first.x:.4f}, {first.y:.4f}) m, t = {sim.t - sim.t0:.1f} s")
        results: list[TallyLoop] = []
        for k in range(1, loops + 1):
            t_loop = sim.t
            ok = True
            for name in TALLY_ORDER[1:]:
                goal = world.route[name]
                ok = sim.go_to(goal, name == "HOME", LEG_TIMEOUT_S, name) and ok
            p = sim.true_pose()
            rel = p.relative_to(first)  # in HOME's frame: x along its heading, y to its left
            err = math.hypot(rel.x, rel.y) * 1000.0
            drift = sim.slam.error(p)
            results.append(TallyLoop(
                loop=k, return_error_mm=err, dx_mm=-rel.y * 1000.0, dz_mm=rel.x * 1000.0,
                yaw_error_rad=abs(wrap_angle(p.theta - first.theta)),
                duration_s=sim.t - t_loop,
                slam_drift_mm=math.hypot(drift.x, drift.y) * 1000.0,
                loop_closures=sim.slam.loop_closures, completed=ok))
            say(f"loop {k}/{loops}: return error {err:.1f} mm, yaw "
                f"{results[-1].yaw_error_rad:.4f} rad, {results[-1].duration_s:.1f} s"
                + ("" if ok else " (a leg timed out)"))
        tr = sim.trace
        out = TallyResult(
            seed=seed, loops=results,
            max_return_error_mm=max(lp.return_error_mm for lp in results),
            return_spread_mm=_spread_mm(results),
            min_clearance_m=tr.min_clearance_m, min_clearance_obstacle=tr.min_clearance_obstacle,
            collided=tr.min_clearance_m <= 0.0,
            max_commanded_speed_mps=tr.max_cmd_speed_mps, speed_cap_mps=cfg.base.nav_v_max_mps,
            max_commanded_yaw_rate_radps=tr.max_cmd_yaw_rate_radps,
            replans=sim.stack.navigator.replanner.plans, duration_s=sim.t - sim.t0,
            noise_model=asdict(noise))
        if png is not None:
            marks = [Marker(v.x, v.y, k, yaw_rad=v.theta) for k, v in world.route.items()]
            out.png = str(sim.save_png(png, f"tally x{loops}, seed {seed}", marks))
        if recording is not None:
            out.rrd = recording.close()
        return out
    finally:
        sim.close()
        if recording is not None:
            recording.close()


def _spread_mm(loops: list[TallyLoop]) -> float:
    cx = sum(lp.dx_mm for lp in loops) / len(loops)
    cz = sum(lp.dz_mm for lp in loops) / len(loops)
    return max(math.hypot(lp.dx_mm - cx, lp.dz_mm - cz) for lp in loops)


# -- avoid ---------------------------------------------------------------------------------------


@dataclass
class AvoidResult:
    seed: int
    reached_goal: bool
    final_error_mm: float
    replan_latencies_s: list[float]
    max_replan_latency_s: float | None
    walker_first_in_map_s: float | None
    first_replan_after_walker_s: float | None
    # Ground truth end to end: from the person truly stepping within the robot's inflation
    # radius of the remaining path to the new path (sensing at 15 Hz, fusion at 10 Hz, search).
    true_block_to_new_path_s: list[float]
    min_clearance_m: float
    min_clearance_obstacle: str
    min_walker_clearance_m: float
    collided: bool
    max_commanded_speed_mps: float
    speed_cap_mps: float
    duration_s: float
    png: str | None = None

    @property
    def ok(self) -> bool:
        return self.reached_goal and not self.collided and bool(self.replan_latencies_s)

    def to_json(self) -> str:
        d = asdict(self)
        d["ok"] = self.ok
        return json.dumps(d, sort_keys=True)


def run_avoid(cfg: RobotConfig, seed: int = 0, slam_noise: SlamNoise | None = None,
              png: str | FsPath | None = None, progress: Say | None = None,
              timeout_s: float = 90.0) -> AvoidResult:
    """Drive AVOID_START -> AVOID_GOAL while a person steps onto the planned path."""
    say = progress or (lambda _s: None)
    start, goal = SE2(*AVOID_START), SE2(*AVOID_GOAL)
    # Map first (the walker is not in the room yet), then the walker is timed from the start of
    # the drive: it steps onto the straight line when the robot is 1.5 m short of it.
    sim_world = NavWorld(seed, walker=_deferred_walker(), obstacles="none")
    sim = NavSim(cfg, sim_world, start, seed, slam_noise)
    try:
        # Frozen after the pass: the person must not be burned into the static map.
        sim.mapping_pass(say, freeze=True)
        walker = avoid_walker(cfg.nav.tracker.v_max_mps, robot_start_s=sim.t)
        sim_world.walker = walker
        t_drive = sim.t
        nav = sim.stack.navigator
        static_lethal = sim.stack.fuser.global_cost >= 1.0
        walker_in_map: float | None = None
        min_walker = math.inf
        # Truly blocked: the person within the inflation radius of the remaining path, less one
        # cell (the map can only place the person's surface to within a cell).
        reach = (cfg.nav.mapping.inflation_radius + walker.radius_m
                 - cfg.nav.mapping.grid_cell_size)
        watched: object = None
        truly_blocked_at: float | None = None
        true_latency: list[float] = []
        nav.set_goal(goal, dock=False, name="GOAL")
        deadline = sim.t + timeout_s
        while not nav.arrived and sim.t < deadline:
            sim.tick()
            p = walker.position(sim.t)
            wp = nav.waypoints
            if nav.path is not watched:  # a new path
                if truly_blocked_at is not None and nav.path is not None:
                    true_latency.append(sim.t - truly_blocked_at)
                watched, truly_blocked_at = nav.path, None
            if p is not None and wp is not None and truly_blocked_at is None:
                tp = sim.true_pose()
                ahead = wp[int(np.argmin(np.hypot(wp[:, 0] - tp.x, wp[:, 1] - tp.y))):]
                if np.min(np.hypot(ahead[:, 0] - p[0], ahead[:, 1] - p[1])) < reach:
                    truly_blocked_at = sim.t
            if p is not None:
                tp = sim.true_pose()
                fp = sim_world.robot_footprint(tp.x, tp.y, tp.theta)
                min_walker = min(min_walker, footprint_distance(
                    fp, Circle2D("walker", p[0], p[1], walker.radius_m)))
                if walker_in_map is None:
                    r, c = GRID.cell_of(p[0], p[1])
                    if (0 <= r < GRID_SHAPE[0] and 0 <= c < GRID_SHAPE[1]
                            and sim.stack.cost[r, c] >= 1.0 and not static_lethal[r, c]):
                        walker_in_map = sim.t
        reached = nav.arrived
        tp = sim.true_pose()
        events = nav.status().replan_events
        lat = [e.latency_s for e in events]
        first_after = (min((e.path_at for e in events if walker_in_map is not None
                            and e.blocked_at >= walker_in_map - 1e-9), default=None))
        tr = sim.trace
        out = AvoidResult(
            seed=seed, reached_goal=reached,
            final_error_mm=math.hypot(tp.x - goal.x, tp.y - goal.y) * 1000.0,
            replan_latencies_s=lat, max_replan_latency_s=max(lat) if lat else None,
            walker_first_in_map_s=None if walker_in_map is None else walker_in_map - t_drive,
            first_replan_after_walker_s=(None if first_after is None or walker_in_map is None
                                         else first_after - walker_in_map),
            true_block_to_new_path_s=true_latency,
            min_clearance_m=tr.min_clearance_m, min_clearance_obstacle=tr.min_clearance_obstacle,
            min_walker_clearance_m=min_walker, collided=tr.min_clearance_m <= 0.0,
            max_commanded_speed_mps=tr.max_cmd_speed_mps, speed_cap_mps=cfg.base.nav_v_max_mps,
            duration_s=sim.t - t_drive)
        say(f"goal {'reached' if reached else 'NOT reached'} in {out.duration_s:.1f} s; "
            f"{len(lat)} replans on a blocked path, max latency "
            f"{(out.max_replan_latency_s or 0.0) * 1000:.1f} ms after the blocking map update, "
            f"max {max(true_latency, default=0.0):.2f} s after the person truly stepped in; "
            "min clearance "
            f"{out.min_clearance_m:.3f} m ({out.min_clearance_obstacle})")
        if png is not None:
            out.png = str(sim.save_png(png, f"avoid, seed {seed}",
                                       [Marker(start.x, start.y, "START", yaw_rad=start.theta),
                                        Marker(goal.x, goal.y, "GOAL", yaw_rad=goal.theta)]))
        return out
    finally:
        sim.close()


# -- map -----------------------------------------------------------------------------------------


@dataclass
class MapResult:
    seed: int
    voxels: int
    observed_fraction: float
    floor_z_m: float | None
    legs: list[dict[str, Any]]
    png: str

    @property
    def ok(self) -> bool:
        return all(leg["path_found"] for leg in self.legs)

    def to_json(self) -> str:
        d = asdict(self)
        d["ok"] = self.ok
        return json.dumps(d, sort_keys=True)


def run_map(cfg: RobotConfig, png: str | FsPath, seed: int = 0,
            progress: Say | None = None) -> MapResult:
    """``yor map``: the tally room mapped by one turn in place at the start, then the planner's
    paths for the tally loop's legs on that map, saved as a picture."""
    from yor_host.nav.planner import plan

    say = progress or (lambda _s: None)
    world = NavWorld(seed)
    home = world.route["HOME"]
    sim = NavSim(cfg, world, home.compose(SE2(-START_BACK_M, 0.0, 0.0)), seed)
    try:
        sim.mapping_pass(say, freeze=True)
        st = sim.stack
        names = list(TALLY_ORDER)
        legs: list[dict[str, Any]] = []
        lines: list[Polyline] = []
        for a, b in itertools.pairwise(names):
            pa, pb = world.route[a], world.route[b]
            path = plan(st.cost, GRID.cell_of(pa.x, pa.y), GRID.cell_of(pb.x, pb.y),
                        cfg.nav.planner, GRID)
            length = (float(np.sum(np.linalg.norm(np.diff(path.points_m, axis=0), axis=1)))
                      if path is not None else None)
            legs.append({"from": a, "to": b, "path_found": path is not None,
                         "length_m": None if length is None else round(length, 3)})
            if path is not None:
                lines.append(Polyline(path.points_m, PLANNED, 2))
            say(f"{a} -> {b}: " + (f"{length:.2f} m" if length is not None else "no path"))
        marks = [Marker(v.x, v.y, k, yaw_rad=v.theta) for k, v in world.route.items()]
        out = save_map_png(png, st.cost, GRID, occupancy=st.occupancy, paths=lines,
                           markers=marks, title=f"map after one turn at the start, seed {seed};"
                           " planned tally legs (green)", scale=5)
        return MapResult(seed, len(st.voxels), st.observed_fraction(), st.floor.estimate, legs,
                         str(out))
    finally:
        sim.close()


def _deferred_walker() -> Walker:
    """A placeholder person far in the future: the scene needs the walker's body at load time;
    the real timing (`avoid_walker`) is set once the mapping pass is over."""
    return Walker(waypoints=((0.0, -2.75),), start_time_s=1e9)


__all__ = ["GRID", "GRID_SHAPE", "AvoidResult", "MapResult", "NavSim", "TallyLoop",
           "TallyResult", "run_avoid", "run_map", "run_tally"]


# -- yor demo tally --rrd (begin): the run as a Rerun recording (yor_host.viewer) --------------
RRD_PERIOD_S = 0.1  # a sample every 0.1 s of simulated time (10 Hz)


class NavRrd:
    """The lock-step run to ``path`` (.rrd) every ``RRD_PERIOD_S`` of simulated time, on the
    ``robot_time`` timeline at the simulated time: the stack's fused pose and the odometry (the
    robot's view, as `yor supervise --rerun` logs it), the base's true pose and driven path, the
    cost map, the planned path and the navigation's phase. Rerun (``pip install 'yor[rerun]'``)
    is checked when it is made: before the run."""

    def __init__(self, path: str | FsPath, name: str, say: Say) -> None:
        from yor_host.viewer.rerun_log import RerunLog, RerunTarget, open_recording

        rec, self.where = open_recording(RerunTarget("save", str(path)), name)
        self.log = RerunLog(rec)
        self.next_t = -math.inf
        self._closed = False
        say(f"rerun: writing {self.where}")

    def sample(self, sim: NavSim, t: float, truth: SE2) -> None:
        if t + 1e-9 < self.next_t:
            return
        self.next_t = t + RRD_PERIOD_S
        from yor_host.runtime.state import pose_dict
        from yor_host.viewer.rerun_log import CostMapView, ViewFrame

        st = sim.stack
        status = st.navigator.status()
        goal = status.goal
        cmd = sim._cmd
        state = {
            "t_s": t,
            "base": {"odometry": pose_dict(sim.odom.pose), "fused_pose": pose_dict(st.pose),
                     "last_output": {"vx_mps": cmd.vx_mps, "vy_mps": cmd.vy_mps,
                                     "omega_radps": cmd.omega_radps}},
            "nav": {"configured": True, "mode": "navigate_to" if goal is not None else "",
                    "phase": status.phase.value, "frame": "map",
                    "goal": None if goal is None else {**(pose_dict(goal.pose) or {}),
                                                       "dock": goal.dock, "name": goal.name},
                    "stop_reason": status.stop_reason}}
        self.log.log(ViewFrame(state, planned_path=st.navigator.waypoints, cost_map=CostMapView(
            st.cost, GRID.origin_x_m, GRID.origin_y_m, GRID.resolution_m, st.cost_updates)))
        self.log.log_true_base(t, truth.x, truth.y, truth.theta)

    def close(self) -> str:
        if not self._closed:
            self._closed = True
            self.log.close()
        return self.where
# -- yor demo tally --rrd (end) ----------------------------------------------------------------
