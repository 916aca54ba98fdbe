"""``yor demo recycle``: the paper's recycling task in simulation, a scripted expert recording
LeRobot demonstrations through the robot's network interface.

Each episode is a fresh pair of processes as on the robot -- ``yor sim --scene recycle
--scene-seed S`` (the layout of :mod:`hil_sim.recycle_scene`: the box moved and turned on the
table, the bin and the pillar placed) and ``yor supervise --sim`` -- and this process as their
client (:class:`hil_sim.remote_demo.RemoteDemo`'s start-up: private ports, configuration and
endpoints file). The lift is homed and raised to the grasp height first (not recorded); then the
episode runs at 30 Hz, each tick:

1. the expert (:class:`RecycleExpert`, a step function with explicit time) looks at the
   runtime's measured state and returns its current target as a **19-D action**
   (:mod:`yor_host.record.action`: both EE poses relative to the top of the lift, the jaws, the
   base pose in the episode's world frame, the lift's height);
2. the action is executed by :class:`yor_host.record.execute.Executor` -- the same path a replay
   and a remote policy take (``arm_pose``, ``gripper``, ``base_move_to`` in odometry, the paper's
   position controller, ``lift_height``; through the lease and the supervisor);
3. :class:`yor_host.record.recorder.Recorder` takes the frame: the measured state, that action,
   and ``observation.environment_state`` (:data:`ENVIRONMENT_NAMES`: the box's, the bin's and the
   pillar's poses in the episode's world frame from the simulator's ground truth at the
   episode's start -- privileged: in the simulator only; on the robot a detector would provide
   it).

The expert's phases: jaws open; both EEs beside and above the box's side walls, then over them
(turned with the box); down; jaws closed; raised by the arms (4 cm: with the EE pointing down
the PiPER reaches little higher) and the lift (8 cm); the base backs away from the table, side-
steps past the pillar on its roomier side, goes along it and side-steps in front of the bin,
square to it; jaws open (the box drops); a second's wait. Each phase ends on the measured state
(EE within a tolerance, the base within one of its target) or fails the episode at its timeout.
The episode succeeds when the box lies inside the bin below its rim on ground truth 2 s after
the release; only successful episodes are written to the dataset (a failed demonstration would
teach failure), the others are reported with their reason.

The images: none here (``yor sim --cameras`` renders ~40 ms per 256 x 256 frame on this
machine's software renderer, which three cameras at 30 Hz cannot keep up with in real time):
the dataset has the state, the action and the environment state.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Final

import mujoco
import numpy as np
import numpy.typing as npt

from hil_sim import recycle_scene as rs
from hil_sim.remote_demo import LIFT_GRASP_M, SUPERVISED, RemoteDemo
from hil_sim.remote_procs import (
    RemoteDemoError,
    acquire,
    ee_distances,
    quat_down,
    world_t_lift_top,
)
from yor_host.kinematics.se2 import SE2

FloatArray = npt.NDArray[np.float64]

TASK: Final[str] = ("pick the cardboard box from the table with both grippers, carry it around "
                    "the pillar and drop it into the bin")
FPS: Final[int] = 30
ENVIRONMENT_NAMES: Final[tuple[str, ...]] = (
    "box.x_m", "box.y_m", "box.yaw_rad", "bin.x_m", "bin.y_m", "bin.yaw_rad",
    "pillar.x_m", "pillar.y_m")
LEASE_S: Final[float] = 5.0
# The grasp (hil_sim.grip_demo's geometry; its pre-grasp 5 mm higher), the raise: the arms by
# RAISE_M (EE pointing down, the PiPER reaches ~6 cm above the grasp), the lift by LIFT_RAISE_M.
GRASP_DEPTH_M: Final[float] = 0.02  # EE site below the wall's top edge (as the grip demo; with
# the world's elliptic friction cones a 2 cm pinch holds the box over a carry: 1.9 mm in 20 s)
# The pre-grasp: the EE site 45 mm above the wall's top edge (the jaws' tips reach ~15 mm past the
# site: 15 mm, as before, swept them along the wall's top and pushed the box 1-2 cm)
PREGRASP_M: Final[float] = 0.045 + GRASP_DEPTH_M
APPROACH_M: Final[tuple[float, float]] = (0.04, PREGRASP_M - 0.005)  # outward, above the grasp

RAISE_M: Final[float] = 0.04
LIFT_RAISE_M: Final[float] = 0.08
DETOUR_M: Final[float] = 0.50  # the path's side-step from the line through the pillar
EE_TOL_M: Final[float] = 0.004
EE_RAISED_TOL_M: Final[float] = 0.012  # the box's weight keeps an arm a few mm short
WAYPOINT_TOL_M: Final[float] = 0.06  # passing a via point
DROP_TOL_M: Final[float] = 0.02
DROP_TOL_RAD: Final[float] = 0.04
JAW_CLOSE_S: Final[float] = 1.5
JAW_OPEN_S: Final[float] = 1.0
DROP_SETTLE_S: Final[float] = 2.0


def _qmul(a: FloatArray, b: FloatArray) -> FloatArray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    return out


def _not_enabled(st: Any) -> str:
    """The supervised subsystems not ENABLED in a state, each with its latched fault (or its
    state), as one line; "" when all are."""
    return ", ".join(f"{n} ({st.subsystems[n].latched or st.subsystems[n].state})"
                     for n in SUPERVISED if n in st.subsystems
                     and st.subsystems[n].state != "enabled")


def _qz(yaw: float) -> FloatArray:
    return np.array([math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)])


def _yaw_of(quat_wxyz: Any) -> float:
    w, x, y, z = (float(v) for v in quat_wxyz)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def environment_state(lay: rs.RecycleLayout, start: SE2, box_xy_yaw: tuple[float, float, float]
                      ) -> FloatArray:
    """:data:`ENVIRONMENT_NAMES` in the episode's world frame (``start``: the base's true pose at
    the episode's first frame; the box as ground truth has it then)."""
    box = SE2(*box_xy_yaw).relative_to(start)
    bin_ = SE2(lay.bin_x_m, lay.bin_y_m, lay.bin_yaw_rad).relative_to(start)
    pil = SE2(lay.pillar_x_m, lay.pillar_y_m, 0.0).relative_to(start)
    return np.array([box.x, box.y, box.theta, bin_.x, bin_.y, bin_.theta, pil.x, pil.y])


def route(env: FloatArray) -> list[tuple[str, SE2, float]]:
    """The base's via points in the episode's frame from the environment state: (name, pose,
    tolerance) -- backed away from the table, side-stepped, along the pillar, in front of the bin,
    at the drop pose (see the module docstring)."""
    bx, by, byaw, px, py = (float(v) for v in env[3:8])
    dx, dy, dyaw = rs.drop_pose(bx, by, byaw)
    p0 = np.array(rs.BACKUP)
    d = np.array([dx, dy])
    u = (d - p0) / float(np.linalg.norm(d - p0))
    n = np.array([-u[1], u[0]])
    off = float(np.dot(np.array([px, py]) - p0, n))  # the pillar's side of the line
    side = -1.0 if off > 0.0 else 1.0
    w1 = p0 + side * DETOUR_M * n
    w2 = d + side * DETOUR_M * n
    return [("backup", SE2(float(p0[0]), float(p0[1]), 0.0), WAYPOINT_TOL_M),
            ("side_step", SE2(float(w1[0]), float(w1[1]), dyaw), WAYPOINT_TOL_M),
            ("past_pillar", SE2(float(w2[0]), float(w2[1]), dyaw), WAYPOINT_TOL_M),
            ("drop_pose", SE2(dx, dy, dyaw), DROP_TOL_M)]


def grasp_poses(box_lt: FloatArray, yaw: float) -> dict[str, tuple[FloatArray, FloatArray]]:
    """Per side the grasp (EE position and quaternion relative to the top of the lift) of a box
    whose origin is at ``box_lt`` in that frame, turned by ``yaw`` about its vertical: the EE
    pointing down over the side wall, ``GRASP_DEPTH_M`` below its top edge."""
    from hil_sim import grip_demo as gd

    c, s_ = math.cos(yaw), math.sin(yaw)
    rz = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    out = {}
    for s in ("left", "right"):
        sign = 1.0 if s == "left" else -1.0
        p = np.asarray(box_lt, dtype=np.float64) + rz @ np.array(
            [0.0, sign * (gd.WALL_Y_M + gd.GRASP_OUTWARD_M), gd.WALL_TOP_M - GRASP_DEPTH_M])
        out[s] = (p, _qmul(_qz(yaw), np.asarray(quat_down(s))))
    return out


# -- the expert -----------------------------------------------------------------------------------
@dataclass
class Phase:
    name: str
    timeout_s: float
    started_s: float = math.nan


class RecycleExpert:
    """The scripted expert: :meth:`step` (time, measured state) -> the 19-D action to execute.

    ``grasp``: per side the grasp's EE position and quaternion relative to the top of the lift
    (from the box's ground-truth pose at the start); ``env``: the environment state (the base's
    route from it); ``lift_m``: the lift's height, held. ``done`` / ``failed`` end it."""

    def __init__(self, grasp: dict[str, tuple[FloatArray, FloatArray]], env: FloatArray,
                 lift_m: float, hold: dict[str, tuple[FloatArray, FloatArray]]) -> None:
        from hil_sim import grip_demo as gd

        self.gd = gd
        self.grasp = grasp
        self.route = route(env)
        self.lift_m = lift_m
        self.lift_target_m = lift_m
        self.arms = dict(hold)
        self.jaw = gd.OPEN_RAD
        self.base = SE2()
        self.phases = [Phase("open", 3.0), Phase("approach", 20.0), Phase("pregrasp", 10.0),
                       Phase("grasp", 10.0),
                       Phase("close", 5.0), Phase("raise", 10.0),
                       *(Phase(name, 40.0) for name, _, _ in self.route),
                       Phase("release", 5.0), Phase("clear", 5.0)]
        self.k = 0
        self.done = False
        self.failed = ""
        self.log: list[tuple[str, float]] = []  # (phase, time it began)

    @property
    def phase(self) -> str:
        return self.phases[self.k].name if self.k < len(self.phases) else "done"

    def _arm_targets(self, dz: float, out_m: float = 0.0
                     ) -> dict[str, tuple[FloatArray, FloatArray]]:
        """The grasp poses raised by ``dz`` and moved ``out_m`` outward, away from the box
        (along each wall's normal: the box's turn is in the grasp's orientation)."""
        out = {}
        for s, (p, q) in self.grasp.items():
            w, x, y, z = q  # the EE's x axis points outward (hil_sim.remote_procs.quat_down)
            ex = np.array([1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z), 0.0])
            ex /= max(float(np.linalg.norm(ex)), 1e-9)
            out[s] = (p + out_m * ex + np.array([0.0, 0.0, dz]), q)
        return out

    def _ee_at(self, st: Any, tol: float) -> bool:
        return all(s in st.arms and float(np.linalg.norm(np.asarray(st.arms[s].ee_pos)
                                                         - self.arms[s][0])) < tol
                   for s in self.arms)

    def _base_at(self, st: Any, world: SE2, target: SE2, tol_m: float, tol_rad: float) -> bool:
        if st.base is None:
            return False
        o = st.base.odom
        here = SE2(float(o.x_m), float(o.y_m), float(o.yaw_rad)).relative_to(world)
        return (math.hypot(here.x - target.x, here.y - target.y) < tol_m
                and abs(math.remainder(here.theta - target.theta, 2 * math.pi)) < tol_rad)

    def action(self) -> FloatArray:
        from yor_host.record.action import ArmTarget, Target, encode

        return encode(Target(arms={s: ArmTarget(p, q, self.jaw) for s, (p, q) in
                                   self.arms.items()}, base=self.base,
                             lift_height_m=self.lift_target_m))

    def step(self, t: float, st: Any, world: SE2) -> FloatArray:
        """This tick's action (the phase advanced first when its end condition holds)."""
        gd = self.gd
        while not self.done and not self.failed:
            ph = self.phases[self.k]
            if math.isnan(ph.started_s):
                ph.started_s = t
                self.log.append((ph.name, t))
                self._enter(ph.name)
            el = t - ph.started_s
            if not self._finished(ph.name, el, st, world):
                if el > ph.timeout_s:
                    self.failed = (f"{ph.name}: not done within {ph.timeout_s:g} s "
                                   f"({ee_distances(st, self.arms)})")
                break
            self.k += 1
            if self.k == len(self.phases):
                self.done = True
        del gd
        return self.action()

    def _enter(self, name: str) -> None:
        gd = self.gd
        if name == "open":
            self.jaw = gd.OPEN_RAD
        elif name == "approach":
            self.arms = self._arm_targets(APPROACH_M[1], APPROACH_M[0])
        elif name == "pregrasp":
            self.arms = self._arm_targets(PREGRASP_M)
        elif name == "grasp":
            self.arms = self._arm_targets(0.0)
        elif name == "close":
            self.jaw = gd.CLOSED_RAD
        elif name == "raise":
            self.arms = self._arm_targets(RAISE_M)
            self.lift_target_m = self.lift_m + LIFT_RAISE_M
        elif name == "release":
            self.jaw = gd.OPEN_RAD
        else:
            for rname, pose, _ in self.route:
                if rname == name:
                    self.base = pose

    def _finished(self, name: str, el: float, st: Any, world: SE2) -> bool:
        if name == "open":
            return el >= JAW_OPEN_S
        if name in ("approach", "pregrasp", "grasp"):
            return el >= 0.5 and self._ee_at(st, EE_TOL_M)
        if name == "close":
            return el >= JAW_CLOSE_S
        if name == "raise":
            return (el >= 1.0 and self._ee_at(st, EE_RAISED_TOL_M) and st.lift is not None
                    and abs(float(st.lift.height_m) - self.lift_target_m) < 0.003)
        if name == "release":
            return el >= JAW_OPEN_S
        if name == "clear":
            return el >= 1.0
        for rname, pose, tol in self.route:
            if rname == name:
                tol_rad = DROP_TOL_RAD if rname == "drop_pose" else 0.15
                return self._base_at(st, world, pose, tol, tol_rad)
        raise AssertionError(name)


# -- the demo -------------------------------------------------------------------------------------
@dataclass
class EpisodeOutcome:
    index: int
    scene_seed: int
    succeeded: bool
    reason: str = ""
    frames: int = 0  # recorded
    seconds: float = 0.0
    saved: bool = False
    saved_frames: int = 0  # in the dataset (the export drops static frames)
    box_final_m: list[float] = field(default_factory=list)
    min_pillar_clearance_m: float = math.nan
    phases_s: dict[str, float] = field(default_factory=dict)
    refusals: int = 0
    refused: dict[str, str] = field(default_factory=dict)  # the first refusal per component
    at_release: dict[str, list[float]] = field(default_factory=dict)  # ground truth then
    recoveries: list[str] = field(default_factory=list)  # subsystems enabled again meanwhile


@dataclass
class RecycleResult:
    episodes_recorded: int = 0
    episodes_succeeded: int = 0
    episodes_run: int = 0
    frames: int = 0  # in the dataset
    dataset: str = ""
    wall_time_s: float = 0.0
    episodes: list[dict[str, Any]] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# The episodes' configuration: the shipped robot.toml with the devices' feedback timeouts and
# watchdogs relaxed (section, key, value). On this 2-core machine four real-time processes
# (simulator, runtime, mapper, this client) share the cores with whatever else runs, and the
# shipped timeouts (arms 50 ms, base 100 ms, grippers' bus watchdog 100 ms, the lift's 200 ms)
# then trip now and then; each trip latches, and the operator's reset of the whole robot ends the
# demonstration. A demonstration is not a fault test (yor faults and the fault matrices test the
# shipped values); the shipped file is never changed.
RELAXED_TIMING: Final[tuple[tuple[str, str, str], ...]] = (
    # Not timing: the grip force for this box. With the shipped 600 mA the pinched wall crept
    # out of the jaws over a 20 s carry (a box fell in 3 of 7 episodes) while the simulated world
    # had MuJoCo's default pyramidal friction cones; with the elliptic cones since 2026-12-21 it
    # holds at 450 mA (tests/sim/test_grip_demo.py). Kept for the datasets recorded with it.
    ("arms", "grip_current_ma", "1000.0"),
    ("lift", "link_timeout_ms", "300"),  # the firmware's ceiling
    ("lift", "telemetry_timeout_s", "0.5"),
    ("base", "feedback_timeout_s", "0.3"),
    ("arms", "feedback_timeout_s", "0.15"),
    ("arms", "gripper_bus_watchdog_ms", "400"),
    ("arms", "gripper_feedback_timeout_s", "0.5"),
)


def relaxed_robot_toml(path: Path) -> Path:
    """Write the shipped robot.toml with :data:`RELAXED_TIMING` applied to ``path``."""
    import re

    from yor_host.core.resources import package_path

    text = package_path("yor_host", "data/robot.toml").read_text()
    for section, key, value in RELAXED_TIMING:
        m = re.search(rf"(?m)^\[{section}\]$", text)
        if m is None:
            raise RemoteDemoError(f"robot.toml has no [{section}] section")
        end = re.search(r"(?m)^\[", text[m.end():])
        stop = m.end() + (end.start() if end else len(text) - m.end())
        body, n = re.subn(rf"(?m)^{key} = .*$", f"{key} = {value}", text[m.end():stop], count=1)
        if n != 1:
            raise RemoteDemoError(f"robot.toml [{section}] has no line '{key} = ...'")
        text = text[:m.end()] + body + text[stop:]
    path.write_text(text)
    return path


class RecycleEpisode(RemoteDemo):
    """One episode's processes and run (see the module docstring)."""

    def __init__(self, workdir: Path, say: Callable[[str], None], seed: int,
                 scene_seed: int, sensors: bool = True) -> None:
        workdir.mkdir(parents=True, exist_ok=True)
        super().__init__(workdir, say, seed=seed,
                         template=relaxed_robot_toml(workdir / "relaxed_robot.toml"))
        self.sensors = sensors
        self.scene_seed = scene_seed
        self.layout = rs.layout(scene_seed)
        self.sim_args = ["--scene", "recycle", "--scene-seed", str(scene_seed)]
        self.lift_target_m = LIFT_GRASP_M

    def prepare(self, c: Any) -> None:
        """Processes up, every subsystem enabled, the lease taken, the lift at the grasp
        height (not recorded)."""
        self.start_sim(sensors=self.sensors)
        self.start_supervise()
        try:
            self.enable_all(c)
        except RemoteDemoError as e:
            self.say(f"not every subsystem enabled yet: {e}")
        self.keeper = acquire(c, [*SUPERVISED, "nav"], LEASE_S)
        self.step_lift(c)

    def grasp_targets(self) -> tuple[dict[str, tuple[FloatArray, FloatArray]], Any]:
        """Per side the grasp pose relative to the top of the lift, from the box's true pose."""
        assert self.truth is not None
        tr = self.world_lift_at_rest()
        w_lt = world_t_lift_top(tr)
        box_w = np.array([*tr.box_pos_m, 1.0])
        box_lt = (np.linalg.inv(w_lt) @ box_w)[:3]
        yaw = _yaw_of(tr.box_quat_wxyz) - math.atan2(w_lt[1, 0], w_lt[0, 0])
        return grasp_poses(box_lt, yaw), tr

    def run_episode(self, c: Any, index: int, writer: Any) -> EpisodeOutcome:
        from yor_host.record.action import odom_pose
        from yor_host.record.dataset import ENVIRONMENT_KEY
        from yor_host.record.execute import Executor
        from yor_host.record.recorder import Recorder

        out = EpisodeOutcome(index, self.scene_seed, False)
        assert self.truth is not None
        grasp, tr0 = self.grasp_targets()
        st0 = c.state()
        start = SE2(*tr0.base_pose)
        env = environment_state(self.layout, start,
                                (tr0.box_pos_m[0], tr0.box_pos_m[1], _yaw_of(tr0.box_quat_wxyz)))
        hold = {s: (np.asarray(st0.arms[s].ee_pos, dtype=np.float64),
                    np.asarray(st0.arms[s].ee_quat, dtype=np.float64)) for s in ("left", "right")}
        expert = RecycleExpert(grasp, env, float(st0.lift.height_m), hold)
        world = odom_pose(st0) or SE2()
        ex = Executor(c, world, grip_current_ma=self.cfg.arms.grip_current_ma,
                      gripper_travel_rad=self.cfg.arms.gripper_travel_rad)
        rec = Recorder(fps=FPS, extra={ENVIRONMENT_KEY: len(ENVIRONMENT_NAMES)})
        period = 1.0 / FPS
        t0 = time.monotonic()
        rec.start(t0, TASK)
        said = ""
        clearance = math.inf
        k = 0
        release_t = math.nan
        try:
            while not expert.done and not expert.failed:
                self._check()
                now = time.monotonic()
                st = c.latest
                if st is None:
                    raise RemoteDemoError("no state from the runtime")
                down = _not_enabled(st)
                if down:  # a dropout on a loaded machine: the operator resets and enables
                    out.recoveries.append(f"{now - t0:.1f} s: {down}")
                    self.say(f"episode {index}: {out.recoveries[-1]}: enabling again")
                    self.enable_all(c)
                    ex.resend()
                    continue
                act = expert.step(now - t0, st, rec.world if rec.frames else world)
                if expert.phase != said:
                    said = expert.phase
                    box = self.truth.latest(1.0).box_pos_m
                    self.say(f"episode {index}: {said} at {now - t0:.1f} s (box at "
                             f"{', '.join(f'{v:.3f}' for v in box)} m)")
                    if said == "release":
                        release_t = now
                        trr = self.truth.latest(1.0)
                        out.at_release = {
                            "base_pose": [round(float(v), 4) for v in trr.base_pose],
                            "box_pos_m": [round(float(v), 4) for v in trr.box_pos_m],
                            "drop_pose_episode": [round(v, 4) for v in (
                                expert.route[-1][1].x, expert.route[-1][1].y,
                                expert.route[-1][1].theta)],
                            "odom": [round(float(v), 4) for v in (
                                st.base.odom.x_m, st.base.odom.y_m, st.base.odom.yaw_rad)]
                            if st.base is not None else []}
                res = ex.execute(act)
                out.refusals += len(res.refusals)
                for r in res.refusals:
                    if r.component not in out.refused:
                        out.refused[r.component] = r.message
                        self.say(f"episode {index}: {r.component} refused: {r.message}")
                rec.step(now, st, action=act, extra={ENVIRONMENT_KEY: env})
                tr = self.truth.latest(1.0)
                clearance = min(clearance, self._pillar_clearance(tr))
                k += 1
                time.sleep(max(0.0, t0 + k * period - time.monotonic()))
        finally:
            ep = rec.stop()
        out.frames = ep.length
        out.seconds = time.monotonic() - t0
        out.min_pillar_clearance_m = clearance
        out.phases_s = {n: round(t, 2) for n, t in expert.log}
        if expert.failed:
            out.reason = expert.failed
            return out
        time.sleep(max(0.0, DROP_SETTLE_S - (time.monotonic() - release_t)))
        tr = self.truth.next()
        out.box_final_m = [round(float(v), 4) for v in tr.box_pos_m]
        out.succeeded = self.layout.inside_bin(tr.box_pos_m)
        if not out.succeeded:
            out.reason = f"the box ended at {out.box_final_m}, not inside the bin"
            return out
        if ep.discard_reason:
            out.reason = ep.discard_reason
        if writer is not None:
            r = writer.add_episode(ep)
            out.saved = r.saved
            out.saved_frames = r.length
            if not r.saved:
                out.reason = r.reason
        return out

    def _pillar_clearance(self, tr: Any) -> float:
        """The base footprint's distance to the pillar on ground truth (m)."""
        from hil_sim.nav_world import Box2D, Circle2D, chassis_half_extents_m, footprint_distance

        x, y, yaw = tr.base_pose
        robot = Box2D("robot", x, y, yaw, *chassis_half_extents_m())
        pil = Circle2D("pillar", self.layout.pillar_x_m, self.layout.pillar_y_m,
                       rs.PILLAR_RADIUS_M)
        return float(footprint_distance(robot, pil))


def run_recycle(episodes: int, out: Path, say: Callable[[str], None] = lambda s: None,
                seed: int = 0, keep: bool = False, sensors: bool = True) -> RecycleResult:
    """Record ``episodes`` episodes (scene seeds ``seed * 1000 + i``) into a new dataset at
    ``out``."""
    from yor_host.record.dataset import DatasetWriter, yor_features

    res = RecycleResult(dataset=str(out))
    writer = DatasetWriter(out, yor_features(environment=ENVIRONMENT_NAMES), fps=FPS)
    t0 = time.monotonic()
    from hil_sim.remote_demo import _sigterm_raises

    try:
        with _sigterm_raises():
            _record(episodes, seed, keep, sensors, writer, res, say)
    finally:
        writer.finalize()
        res.wall_time_s = time.monotonic() - t0
    return res


def _record(episodes: int, seed: int, keep: bool, sensors: bool, writer: Any,
            res: RecycleResult, say: Callable[[str], None]) -> None:
    from yor_client.client import RobotClient

    for i in range(episodes):
        wd = Path(tempfile.mkdtemp(prefix=f"yor-recycle-{i}-"))
        ep = RecycleEpisode(wd, say, seed=seed, scene_seed=seed * 1000 + i, sensors=sensors)
        o = EpisodeOutcome(i, ep.scene_seed, False)
        try:
            with RobotClient("127.0.0.1", ports=ep.ports, timeout_s=2.0) as c:
                ep.prepare(c)
                o = ep.run_episode(c, i, writer)
                with contextlib.suppress(Exception):
                    ep.keeper.stop()
                    c.stop()
        except Exception as e:  # this episode fails; the next one runs
            o.reason = f"{type(e).__name__}: {e}"
            say(f"episode {i}: `yor supervise`'s log ends:\n{ep.procs.log_tail('supervise')}")
        finally:
            ep.close()
            if not keep:
                shutil.rmtree(wd, ignore_errors=True)
        res.episodes_run += 1
        res.episodes_succeeded += int(o.succeeded)
        res.episodes_recorded += int(o.saved)
        res.frames += o.saved_frames
        res.episodes.append(asdict(o))
        say(f"episode {i} (scene {o.scene_seed}): "
            + ("succeeded" if o.succeeded else f"FAILED: {o.reason}")
            + f", {o.frames} frames, {o.seconds:.1f} s"
            + (", saved" if o.saved else ""))


# -- the trained policy's trials -------------------------------------------------------------------
TRIAL_SEED_OFFSET: Final[int] = 500_000  # trial layouts: never an expert episode's (seed*1000+i)
TRIAL_TIMEOUT_S: Final[float] = 120.0
PICKED_M: Final[float] = 0.03  # the box this far above the table: picked
SETTLED_S: Final[float] = 1.5  # inside the bin this long: success


@dataclass
class TrialOutcome:
    index: int
    scene_seed: int
    succeeded: bool
    failure: str = ""  # never_picked, dropped_outside, held_to_timeout, error
    detail: str = ""
    seconds: float = 0.0
    box_final_m: list[float] = field(default_factory=list)
    box_max_raise_m: float = 0.0
    min_pillar_clearance_m: float = math.nan
    summary: dict[str, Any] = field(default_factory=dict)
    recoveries: list[str] = field(default_factory=list)  # the operator's resets meanwhile


@dataclass
class TrialsResult:
    trials: int = 0
    succeeded: int = 0
    success_rate: float = 0.0
    model: str = ""
    failures: dict[str, int] = field(default_factory=dict)
    round_trip_ms: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = 0.0
    runs: list[dict[str, Any]] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class _TrialJudge:
    """Watches ground truth while the policy runs: success once the box has stayed inside the
    bin ``SETTLED_S``; done (failed) when it lies outside the bin below the table top."""

    def __init__(self, ep: RecycleEpisode, z_table: float) -> None:
        self.ep = ep
        self.z0 = z_table
        self.inside_since = math.nan
        self.outcome = ""
        self.max_raise = 0.0
        self.clearance = math.inf
        self.last: Any = None

    def __call__(self) -> bool:
        assert self.ep.truth is not None
        tr = self.ep.truth.latest(1.0)
        self.last = tr
        z = float(tr.box_pos_m[2])
        self.max_raise = max(self.max_raise, z - self.z0)
        self.clearance = min(self.clearance, self.ep._pillar_clearance(tr))
        now = time.monotonic()
        if self.ep.layout.inside_bin(tr.box_pos_m):
            if math.isnan(self.inside_since):
                self.inside_since = now
            if now - self.inside_since >= SETTLED_S:
                self.outcome = "succeeded"
                return True
        else:
            self.inside_since = math.nan
            if z < self.z0 - 0.2:  # on the floor beside the bin
                self.outcome = "dropped_outside"
                return True
        return False


class _Operator:
    """The operator beside the robot during a trial: a subsystem that latched a fault (a device
    dropout on this loaded machine) is reset and enabled again, as in the expert's episodes
    (a policy source may not: resets are the operator's). Its own connection and thread."""

    def __init__(self, ep: RecycleEpisode, robot_client: Any) -> None:
        self.ep = ep
        self.client = robot_client("127.0.0.1", ports=ep.ports, timeout_s=2.0)
        self.recoveries: list[str] = []
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="trial-operator", daemon=True)

    def __enter__(self) -> _Operator:
        self.client.connect()
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(10.0)
        self.client.close()

    def _run(self) -> None:
        c = self.client
        while not self._stop.wait(0.2):
            st = c.latest
            if st is None:
                continue
            down = _not_enabled(st)
            if not down:
                continue
            self.recoveries.append(f"{time.monotonic() - self._t0:.1f} s: {down}")
            with contextlib.suppress(Exception):
                self.ep.enable_all(c)


def run_recycle_policy(model: Path, trials: int, say: Callable[[str], None] = lambda s: None,
                       seed: int = 0, keep: bool = False, sensors: bool = True) -> TrialsResult:
    """``trials`` trials of a model from ``yor policy train`` through the remote policy path:
    ``yor policy serve MODEL`` in a process of its own (the workstation's side), the robot's side
    (:class:`yor_host.record.policy_runner.PolicyRunner`, ``yor policy run``'s loop) here with
    the environment state from ground truth; layouts ``TRIAL_SEED_OFFSET + seed * 1000 + i``,
    none of them an expert episode's."""
    from yor_client.client import RobotClient
    from yor_client.policy import PolicyClient

    from hil_sim.remote_checks import free_ports
    from hil_sim.remote_demo import _sigterm_raises
    from hil_sim.remote_procs import Processes, until
    from yor_host.record.policy_runner import PolicyRunner

    if not model.is_file():
        raise RemoteDemoError(f"--policy {model}: no such model file (yor policy train makes one)")
    res = TrialsResult(model=str(model))
    t0 = time.monotonic()
    sw = Path(tempfile.mkdtemp(prefix="yor-recycle-policy-"))
    server = Processes(sw, say)
    url = f"tcp://127.0.0.1:{free_ports(1)[0]}"
    rtts: list[float] = []
    try:
        with _sigterm_raises():
            server.start("policy", [*_yor_argv(), "policy", "serve", str(model), "--bind", url,
                                    "--json"], dict(os.environ, PYTHONUNBUFFERED="1"))
            until(lambda: "serving" in server.log_tail("policy"), 60.0,
                  "`yor policy serve` to load the model", check=lambda: server.check("policy"))
            for i in range(trials):
                scene_seed = TRIAL_SEED_OFFSET + seed * 1000 + i
                o = _trial(i, scene_seed, url, say, keep, sensors, RobotClient, PolicyClient,
                           PolicyRunner)
                res.trials += 1
                res.succeeded += int(o.succeeded)
                if not o.succeeded:
                    res.failures[o.failure] = res.failures.get(o.failure, 0) + 1
                rt = o.summary.get("round_trip_ms", {})
                if rt.get("p99") is not None:
                    rtts.append(float(rt["p99"]))
                res.runs.append(asdict(o))
                say(f"trial {i} (scene {scene_seed}): "
                    + ("succeeded" if o.succeeded else f"FAILED ({o.failure}: {o.detail})")
                    + f" in {o.seconds:.1f} s")
    finally:
        server.stop_all()
        if not keep:
            shutil.rmtree(sw, ignore_errors=True)
        res.wall_time_s = time.monotonic() - t0
    res.success_rate = res.succeeded / res.trials if res.trials else 0.0
    res.round_trip_ms = {"p99_per_trial_max": max(rtts) if rtts else None}
    return res


def _yor_argv() -> list[str]:
    import sys

    return [sys.executable, "-m", "yor_host.cli"]


def _trial(i: int, scene_seed: int, url: str, say: Callable[[str], None], keep: bool,
           sensors: bool, robot_client: Any, policy_client: Any, runner_cls: Any) -> TrialOutcome:
    o = TrialOutcome(i, scene_seed, False)
    wd = Path(tempfile.mkdtemp(prefix=f"yor-recycle-trial-{i}-"))
    ep = RecycleEpisode(wd, say, seed=0, scene_seed=scene_seed, sensors=sensors)
    t0 = time.monotonic()
    try:
        with robot_client("127.0.0.1", ports=ep.ports, timeout_s=2.0) as c:
            ep.prepare(c)
            _, tr0 = ep.grasp_targets()
            start = SE2(*tr0.base_pose)
            env = environment_state(ep.layout, start, (tr0.box_pos_m[0], tr0.box_pos_m[1],
                                                       _yaw_of(tr0.box_quat_wxyz)))
            ep.keeper.stop()
            c.release()  # the policy source takes its own lease
            judge = _TrialJudge(ep, float(tr0.box_pos_m[2]))
            pc = policy_client(url)
            operator = _Operator(ep, robot_client)
            try:
                operator.__enter__()
                runner = runner_cls(c, pc, task=TASK, grip_current_ma=ep.cfg.arms.grip_current_ma,
                                    gripper_travel_rad=ep.cfg.arms.gripper_travel_rad,
                                    environment=lambda: env,
                                    environment_names=list(ENVIRONMENT_NAMES),
                                    on_event=lambda _obj, text: say(f"trial {i}: {text}"))
                t0 = time.monotonic()
                o.summary = runner.run(TRIAL_TIMEOUT_S, stop=judge)
            finally:
                operator.__exit__()
                o.recoveries = operator.recoveries
                pc.close()
            o.seconds = time.monotonic() - t0
            tr = judge.last
            o.box_final_m = [round(float(v), 4) for v in tr.box_pos_m] if tr is not None else []
            o.box_max_raise_m = judge.max_raise
            o.min_pillar_clearance_m = judge.clearance
            o.succeeded = judge.outcome == "succeeded"
            if not o.succeeded:
                o.failure = judge.outcome or ("held_to_timeout" if judge.max_raise >= PICKED_M
                                              else "never_picked")
                o.detail = f"box at {o.box_final_m}, raised at most {judge.max_raise:.3f} m"
            with contextlib.suppress(Exception):
                c.stop()
    except Exception as e:
        o.failure, o.detail = "error", f"{type(e).__name__}: {e}"
        o.seconds = time.monotonic() - t0
    finally:
        ep.close()
        if not keep:
            shutil.rmtree(wd, ignore_errors=True)
    return o


def recycle_lines(obj: dict[str, Any]) -> list[str]:
    if "success_rate" in obj:
        fails = ", ".join(f"{k} {v}" for k, v in sorted(obj["failures"].items())) or "none"
        return [f"recycle policy {obj['model']}: {obj['succeeded']}/{obj['trials']} trials "
                f"succeeded ({100 * obj['success_rate']:.0f} %); failures: {fails}; "
                f"{obj['wall_time_s']:.0f} s"]
    return [f"recycle: {obj['episodes_succeeded']}/{obj['episodes_run']} episodes succeeded, "
            f"{obj['episodes_recorded']} recorded ({obj['frames']} frames) into "
            f"{obj['dataset']} in {obj['wall_time_s']:.0f} s"]


__all__ = ["ENVIRONMENT_NAMES", "TASK", "RecycleEpisode", "RecycleExpert", "RecycleResult",
           "TrialsResult", "environment_state", "recycle_lines", "route", "run_recycle",
           "run_recycle_policy"]

if __name__ == "__main__":  # a quick manual run: python -m hil_sim.recycle_demo N OUT
    import sys

    r = run_recycle(int(sys.argv[1]), Path(sys.argv[2]), say=lambda s: print(s, flush=True),
                    sensors="--no-sensors" not in sys.argv)
    print(json.dumps(r.to_dict(), indent=1))
