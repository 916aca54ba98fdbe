"""The navigation scene: YOR's room with obstacles, a walking person, and ground-truth clearance.

`NavWorld` takes the simulator's scene (`hil_sim.scene.scene_spec`: the room, the robot, the
box), adds the navigation demos' static obstacles and (optionally) a mocap-driven walker, and
puts every scene geom in the depth camera's geom group
(`hil_sim.depth_camera.assign_camera_groups`) so the head camera sees the room but never the
robot. Nothing is stepped here: the demos own the base's truth (`hil_sim.swerve_plant`) and
write it with `set_robot`; `set_time` moves the walker. Both run mj_kinematics, so the camera
site and every geom are current for a capture afterwards.

The room (models/room.xml): 6 x 6 m, inner wall faces at x, y = +-3.0 m; the table's top covers
x 0.30..0.90, y -0.60..0.60 (its footprint counts as an obstacle: the lift and the arms do not
fit under a 0.72 m top). Obstacles "tally" [project choice], each 1.0 m tall:

=========  ==========================  ======================================================
name       shape (m)                   what it does
=========  ==========================  ======================================================
pillar_a   cylinder r 0.15 at (-1.10, 0.95)   on the straight line HOME -> P1
crate_b    box 0.50 x 0.50 at (0.00, 1.70)    on the straight line P1 -> P2
crate_c    box 0.40 x 0.80 at (1.75, 0.00)    on the straight line P2 -> P3
pillar_d   cylinder r 0.15 at (0.90, -1.06)   on the straight line P3 -> HOME; the gap to the
                                              table (0.31 m) is too narrow for the base
=========  ==========================  ======================================================

so every leg of the tally loop needs a planned detour. ``obstacles="none"`` keeps the room and
the table only. The avoid demo uses the same room: ``AVOID_START`` -> ``AVOID_GOAL`` is a clear
straight line along y = -2.0, and `avoid_walker` returns a person who steps onto it in front
of the robot.

Clearance: the robot's footprint is the chassis rectangle (``chassis_col``: 0.345 x 0.43 m),
the obstacles' are the xy shapes of every scene geom (boxes as rectangles, vertical cylinders
and capsules as circles; the floor excluded) plus the walker's circle; `clearance_m` is the
signed distance between them (negative: penetration depth).
"""

from __future__ import annotations

import bisect
import functools
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Final, Literal

import mujoco
import numpy as np

from hil_sim.depth_camera import (
    DEFAULT_CAMERA_SITE,
    DepthCamera,
    DepthCameraParams,
    assign_camera_groups,
)
from hil_sim.scene import compile_scene, scene_spec
from yor_host.core.errors import RefusedError
from yor_host.kinematics.se2 import SE2

ROBOT_BODY: Final[str] = "base"
CHASSIS_GEOM: Final[str] = "chassis_col"
WALKER_BODY: Final[str] = "walker"
WALKER_GEOM: Final[str] = "walker"
# Where the walker's body waits while it is not in the room: far outside the walls, beyond any
# camera range.
_WALKER_PARKED: Final[tuple[float, float, float]] = (100.0, 100.0, 0.0)
# A person [project choice]: ~0.45 m shoulder width (a capsule of that diameter), 1.7 m tall.
WALKER_RADIUS_M: Final[float] = 0.225
WALKER_HEIGHT_M: Final[float] = 1.7
# Typical comfortable walking speed of adults 1.2-1.4 m/s (gait literature, e.g. Bohannon 1997,
# "Comfortable and maximum walking speed of adults aged 20-79 years") [as recalled].
WALKER_SPEED_MPS: Final[float] = 1.2
OBSTACLE_HEIGHT_M: Final[float] = 1.0

# name, kind, (x, y), half sizes (box: hx, hy; cylinder: r)
_TALLY_OBSTACLES: Final[tuple[tuple[str, str, tuple[float, float], tuple[float, ...]], ...]] = (
    ("pillar_a", "cylinder", (-1.10, 0.95), (0.15,)),
    ("crate_b", "box", (0.00, 1.70), (0.25, 0.25)),
    ("crate_c", "box", (1.75, 0.00), (0.20, 0.40)),
    ("pillar_d", "cylinder", (0.90, -1.06), (0.15,)),
)
OBSTACLE_SETS: Final[tuple[str, ...]] = ("tally", "none")

# The tally loop HOME -> P1 -> P2 -> P3 -> HOME [project choice] (x, y, yaw): HOME faces the
# table (its front 0.53 m from the table's edge), P1..P3 face along the next leg; the loop runs
# clockwise seen from above. Each pose has >= 0.35 m of footprint clearance (a test checks it).
TALLY_ROUTE: Final[dict[str, tuple[float, float, float]]] = {
    "HOME": (-0.40, 0.00, 0.0),
    "P1": (-1.80, 1.80, 0.5 * math.pi),
    "P2": (1.80, 1.80, 0.0),
    "P3": (1.80, -1.80, -0.5 * math.pi),
}
TALLY_ORDER: Final[tuple[str, ...]] = ("HOME", "P1", "P2", "P3", "HOME")
AVOID_START: Final[tuple[float, float, float]] = (-2.30, -2.00, 0.0)
AVOID_GOAL: Final[tuple[float, float, float]] = (2.30, -2.00, 0.0)
# The walker's path for the avoid demo: from the north-west past pillar_a, onto the robot's line
# at AVOID_CROSSING (where it stands), then out through a (notional) door in the south wall.
AVOID_CROSSING: Final[tuple[float, float]] = (-0.30, -2.00)
_AVOID_APPROACH: Final[tuple[tuple[float, float], ...]] = ((-2.40, 2.50), (-0.90, -0.30))
_AVOID_EXIT: Final[tuple[float, float]] = (0.20, -2.75)


class NavWorldError(RefusedError):
    """A bad argument for the navigation world (unknown obstacle set, lift out of range...)."""


# -- 2D shapes ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Box2D:
    """A rectangle in the plane: centre (x, y), heading yaw, half extents along its own axes."""

    name: str
    x: float
    y: float
    yaw: float
    half_x: float
    half_y: float

    def corners(self) -> list[tuple[float, float]]:
        """The 4 corners (x, y), counter-clockwise."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        hx, hy = self.half_x, self.half_y
        return [(self.x + c * lx - s * ly, self.y + s * lx + c * ly)
                for lx, ly in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))]

    @property
    def circumradius(self) -> float:
        return math.hypot(self.half_x, self.half_y)


@dataclass(frozen=True)
class Circle2D:
    """A disc in the plane: centre (x, y), radius."""

    name: str
    x: float
    y: float
    radius: float


Footprint = Box2D | Circle2D


def _box_point_sdf(box: Box2D, px: float, py: float) -> float:
    """Signed distance from a point to a rectangle (negative inside)."""
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    dx, dy = px - box.x, py - box.y
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    qx, qy = abs(lx) - box.half_x, abs(ly) - box.half_y
    outside = math.hypot(max(qx, 0.0), max(qy, 0.0))
    inside = min(max(qx, qy), 0.0)
    return outside + inside


def _point_segment(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    abx, aby = bx - ax, by - ay
    t = ((px - ax) * abx + (py - ay) * aby) / (abx * abx + aby * aby)
    t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
    return math.hypot(px - ax - t * abx, py - ay - t * aby)


def _box_box_distance(a: Box2D, b: Box2D) -> float:
    """Signed distance between two rectangles: gap if apart, minus the penetration depth if not."""
    ca, cb = a.corners(), b.corners()
    separation = -math.inf
    for box in (a, b):
        c, s = math.cos(box.yaw), math.sin(box.yaw)
        for ax, ay in ((c, s), (-s, c)):
            pa = [x * ax + y * ay for x, y in ca]
            pb = [x * ax + y * ay for x, y in cb]
            separation = max(separation, min(pb) - max(pa), min(pa) - max(pb))
    if separation <= 0.0:
        return separation  # overlapping: the smallest push that separates them (SAT)
    best = math.inf
    for pts, poly in ((ca, cb), (cb, ca)):
        for px, py in pts:
            for i in range(4):
                (ax, ay), (bx, by) = poly[i], poly[(i + 1) % 4]
                best = min(best, _point_segment(px, py, ax, ay, bx, by))
    return best


def _bounding_radius(shape: Footprint) -> float:
    return shape.radius if isinstance(shape, Circle2D) else shape.circumradius


def footprint_distance(robot: Box2D, shape: Footprint) -> float:
    """Signed distance from the robot's rectangle to one obstacle shape (negative: overlap)."""
    if isinstance(shape, Circle2D):
        return _box_point_sdf(robot, shape.x, shape.y) - shape.radius
    return _box_box_distance(robot, shape)


# -- the walker --------------------------------------------------------------------------------

WalkerMode = Literal["once", "loop", "back_and_forth"]


@dataclass(frozen=True)
class Walker:
    """A person walking through `waypoints` (x, y) [m] at `speed_mps`, from `start_time_s`.

    ``mode``: "once" walks the waypoints and leaves the room at the last one (`position` is None
    afterwards; ``stay_at_end=True`` keeps the person standing there instead), "loop" returns
    to the first waypoint and repeats, "back_and_forth" walks back along the same waypoints and
    repeats. ``pauses_s``: time standing at each waypoint (one per waypoint, or empty: none), on
    every visit. `position` is None before ``start_time_s``. The person appears at the first
    waypoint (entering through a notional door).
    """

    waypoints: tuple[tuple[float, float], ...]
    speed_mps: float = WALKER_SPEED_MPS
    start_time_s: float = 0.0
    mode: WalkerMode = "once"
    pauses_s: tuple[float, ...] = ()
    stay_at_end: bool = False
    radius_m: float = WALKER_RADIUS_M
    _times: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _points: tuple[tuple[float, float], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        wps = tuple((float(x), float(y)) for x, y in self.waypoints)
        object.__setattr__(self, "waypoints", wps)
        if not wps or not all(math.isfinite(v) for p in wps for v in p):
            raise NavWorldError("Walker.waypoints must be one or more finite (x, y)")
        if not (math.isfinite(self.speed_mps) and self.speed_mps > 0.0):
            raise NavWorldError(f"Walker.speed_mps must be > 0, got {self.speed_mps!r}")
        if not math.isfinite(self.start_time_s):
            raise NavWorldError("Walker.start_time_s must be finite")
        if self.mode not in ("once", "loop", "back_and_forth"):
            raise NavWorldError(f"Walker.mode must be once, loop or back_and_forth, "
                                f"got {self.mode!r}")
        pauses = tuple(float(p) for p in self.pauses_s) or (0.0,) * len(wps)
        if len(pauses) != len(wps) or not all(math.isfinite(p) and p >= 0.0 for p in pauses):
            raise NavWorldError("Walker.pauses_s must be empty or one time >= 0 per waypoint")
        object.__setattr__(self, "pauses_s", pauses)
        n = len(wps)
        if self.mode == "once":
            visits = list(range(n))
        elif self.mode == "loop":
            visits = [*range(n), 0]
        else:
            visits = [*range(n), *range(n - 2, -1, -1)]
        if self.mode != "once" and self.cycle_length_m() == 0.0 and sum(pauses) == 0.0:
            raise NavWorldError("Walker: a repeating walk needs some length or a pause")
        # the timeline: (t, point) pairs, arriving at and leaving each visited waypoint
        times: list[float] = []
        points: list[tuple[float, float]] = []
        t = 0.0
        for k, i in enumerate(visits):
            if k > 0:
                t += math.dist(wps[visits[k - 1]], wps[i]) / self.speed_mps
            times.append(t)
            points.append(wps[i])
            last_of_cycle = self.mode != "once" and k == len(visits) - 1
            if not last_of_cycle:  # the cycle's closing visit is the next cycle's first
                t += pauses[i]
                times.append(t)
                points.append(wps[i])
        object.__setattr__(self, "_times", tuple(times))
        object.__setattr__(self, "_points", tuple(points))

    def cycle_length_m(self) -> float:
        """Length of one pass (once: the path; loop: the closed path; back_and_forth: both ways)."""
        wps = self.waypoints
        one_way = sum(math.dist(a, b) for a, b in itertools.pairwise(wps))
        if self.mode == "loop":
            return one_way + math.dist(wps[-1], wps[0])
        if self.mode == "back_and_forth":
            return 2.0 * one_way
        return one_way

    @property
    def duration_s(self) -> float:
        """Time of one pass including the pauses (once: until it leaves)."""
        return self._times[-1]

    def arrival_time_s(self, index: int) -> float:
        """When the walker first reaches waypoint `index` (absolute time)."""
        if not 0 <= index < len(self.waypoints):
            raise NavWorldError(f"Walker: no waypoint {index}")
        # the first visits are in waypoint order, two timeline entries (arrive, leave) each
        return self.start_time_s + self._times[2 * index]

    def position(self, t: float) -> tuple[float, float] | None:
        """Where the walker is at time `t` [s], or None when it is not in the room."""
        tau = t - self.start_time_s
        if tau < 0.0:
            return None
        end = self._times[-1]
        if self.mode == "once":
            if tau > end:
                return self.waypoints[-1] if self.stay_at_end else None
        elif end > 0.0:
            tau = math.fmod(tau, end)
        times = self._times
        i = bisect.bisect_right(times, tau)
        if i >= len(times):
            return self._points[-1]
        t0, t1 = times[i - 1], times[i]
        (x0, y0), (x1, y1) = self._points[i - 1], self._points[i]
        a = 0.0 if t1 <= t0 else (tau - t0) / (t1 - t0)
        return x0 + a * (x1 - x0), y0 + a * (y1 - y0)


def avoid_walker(robot_speed_mps: float = 0.35, robot_start_s: float = 0.0,
                 speed_mps: float = WALKER_SPEED_MPS, robot_distance_at_arrival_m: float = 1.5,
                 linger_s: float = 2.0) -> Walker:
    """The avoid demo's person: steps onto the straight line AVOID_START -> AVOID_GOAL.

    Timed for a robot leaving AVOID_START at `robot_start_s` at `robot_speed_mps` straight
    towards AVOID_GOAL: the person reaches `AVOID_CROSSING` when that robot is still
    `robot_distance_at_arrival_m` short of it, stands there until `linger_s` after the robot
    would have reached it (so the straight line is blocked exactly when the robot would be
    there), then walks out through the south wall's door and leaves.
    """
    if not (robot_speed_mps > 0.0 and speed_mps > 0.0 and robot_distance_at_arrival_m >= 0.0
            and linger_s >= 0.0):
        raise NavWorldError("avoid_walker: speeds must be > 0, distance and linger >= 0")
    d_cross = math.dist(AVOID_START[:2], AVOID_CROSSING)
    t_robot = robot_start_s + d_cross / robot_speed_mps
    t_arrive = t_robot - robot_distance_at_arrival_m / robot_speed_mps
    approach = (*_AVOID_APPROACH, AVOID_CROSSING)
    walk = sum(math.dist(a, b) for a, b in itertools.pairwise(approach))
    pause = t_robot + linger_s - t_arrive
    return Walker(
        waypoints=(*approach, _AVOID_EXIT),
        speed_mps=speed_mps,
        start_time_s=t_arrive - walk / speed_mps,
        mode="once",
        pauses_s=(0.0,) * len(_AVOID_APPROACH) + (pause, 0.0),
    )


# -- the world ---------------------------------------------------------------------------------


class NavWorld:
    """The scene + the navigation obstacles + an optional walker, kinematics only (no stepping)."""

    def __init__(self, seed: int = 0, walker: Walker | None = None,
                 obstacles: str = "tally",
                 scene_extra: Callable[[mujoco.MjSpec], None] | None = None) -> None:
        if obstacles not in OBSTACLE_SETS:
            raise NavWorldError(f"obstacles must be one of {OBSTACLE_SETS}, got {obstacles!r}")
        self.seed = seed
        self.rng = np.random.default_rng(seed)  # for the sensors' noise (e.g. capture(rng=...))
        self.walker = walker
        self.obstacles = obstacles
        spec = scene_spec()
        if obstacles == "tally":
            for name, kind, (x, y), half in _TALLY_OBSTACLES:
                _add_obstacle(spec, name, kind, x, y, half)
        if scene_extra is not None:  # e.g. the recycling task's bin and pillar
            scene_extra(spec)
        if walker is not None:
            body = spec.worldbody.add_body(name=WALKER_BODY, mocap=True,
                                           pos=list(_WALKER_PARKED))
            body.add_geom(
                name=WALKER_GEOM, type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                size=[walker.radius_m, 0.5 * WALKER_HEIGHT_M - walker.radius_m, 0.0],
                pos=[0.0, 0.0, 0.5 * WALKER_HEIGHT_M], rgba=[0.85, 0.35, 0.25, 1.0],
                contype=0, conaffinity=0,
            )
        assign_camera_groups(spec, ROBOT_BODY)
        self.spec = spec
        self.model: mujoco.MjModel = compile_scene(spec)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._qadr = {j: int(m.jnt_qposadr[m.joint(j).id])
                      for j in ("base_x", "base_y", "base_yaw", "lift")}
        self._mocap = int(m.body_mocapid[m.body(WALKER_BODY).id]) if walker is not None else -1
        self.camera_site = DEFAULT_CAMERA_SITE
        # The lift's travel as the robot's MJCF has it (the one definition of the column).
        self.lift_travel_max_m = float(m.jnt_range[m.joint("lift").id][1])
        size = m.geom(CHASSIS_GEOM).size
        self.robot_half_x_m = float(size[0])  # 0.1725
        self.robot_half_y_m = float(size[1])  # 0.215
        self.time = 0.0
        mujoco.mj_kinematics(m, self.data)
        self._static = self._static_footprints()
        self.route: dict[str, SE2] = {k: SE2(*v) for k, v in TALLY_ROUTE.items()}
        self.avoid_start = SE2(*AVOID_START)
        self.avoid_goal = SE2(*AVOID_GOAL)
        self.set_time(0.0)

    # -- moving things ----------------------------------------------------------------------------

    def set_robot(self, x: float, y: float, yaw: float, lift_travel_m: float = 0.0) -> None:
        """Place the base at (x, y, yaw), the lift at `lift_travel_m`; arms stay tucked (q = 0)."""
        for name, v in (("x", x), ("y", y), ("yaw", yaw), ("lift_travel_m", lift_travel_m)):
            if not math.isfinite(v):
                raise NavWorldError(f"set_robot: {name} must be finite, got {v!r}")
        if not 0.0 <= lift_travel_m <= self.lift_travel_max_m:
            raise NavWorldError(f"set_robot: lift_travel_m must be in "
                                f"[0, {self.lift_travel_max_m}], got {lift_travel_m!r}")
        q = self.data.qpos
        q[self._qadr["base_x"]] = x
        q[self._qadr["base_y"]] = y
        q[self._qadr["base_yaw"]] = yaw
        q[self._qadr["lift"]] = lift_travel_m
        mujoco.mj_kinematics(self.model, self.data)

    def set_time(self, t: float) -> None:
        """Move the walker to where it is at `t` (parked outside the room when it is not in it)."""
        if not math.isfinite(t):
            raise NavWorldError(f"set_time: t must be finite, got {t!r}")
        self.time = t
        if self.walker is not None:
            p = self.walker.position(t)
            self.data.mocap_pos[self._mocap] = _WALKER_PARKED if p is None else (p[0], p[1], 0.0)
        mujoco.mj_kinematics(self.model, self.data)

    def camera(self, params: DepthCameraParams | None = None) -> DepthCamera:
        """A depth camera at the head-camera site of this world."""
        return DepthCamera(self.model, params, self.camera_site)

    # -- ground truth -----------------------------------------------------------------------------

    def robot_footprint(self, x: float, y: float, yaw: float) -> Box2D:
        return Box2D("robot", x, y, yaw, self.robot_half_x_m, self.robot_half_y_m)

    def obstacle_footprints(self, t: float | None = None) -> list[Footprint]:
        """Every obstacle's 2D shape at `t` (default: the world's time): scene geoms + walker."""
        shapes: list[Footprint] = list(self._static)
        if self.walker is not None:
            p = self.walker.position(self.time if t is None else t)
            if p is not None:
                shapes.append(Circle2D(WALKER_GEOM, p[0], p[1], self.walker.radius_m))
        return shapes

    def clearance_m(self, x: float, y: float, yaw: float, t: float | None = None) -> float:
        """Signed distance from the robot's footprint at (x, y, yaw) to the nearest obstacle."""
        return self.nearest_obstacle(x, y, yaw, t)[1]

    def nearest_obstacle(self, x: float, y: float, yaw: float,
                         t: float | None = None) -> tuple[str, float]:
        """(name, signed distance) of the obstacle nearest to the robot's footprint."""
        robot = self.robot_footprint(x, y, yaw)
        r_robot = robot.circumradius
        # nearest bounding circles first; stop when no other shape can be nearer
        bounds = sorted(
            (math.hypot(s.x - x, s.y - y) - r_robot - _bounding_radius(s), i, s)
            for i, s in enumerate(self.obstacle_footprints(t))
        )
        best_name, best = "", math.inf
        for lower, _, shape in bounds:
            if lower >= best:
                break
            d = footprint_distance(robot, shape)
            if d < best:
                best_name, best = shape.name, d
        return best_name, best

    def _static_footprints(self) -> list[Footprint]:
        m, d = self.model, self.data
        robot_root = int(m.body_rootid[m.body(ROBOT_BODY).id])
        shapes: list[Footprint] = []
        for g in range(m.ngeom):
            body = int(m.geom_bodyid[g])
            if int(m.body_rootid[body]) == robot_root or int(m.body_mocapid[body]) >= 0:
                continue  # the robot itself, and the walker (added per time)
            gtype = int(m.geom_type[g])
            name = m.geom(g).name or f"geom{g}"
            pos = d.geom_xpos[g]
            rot = d.geom_xmat[g].reshape(3, 3)
            size = m.geom_size[g]
            if gtype == mujoco.mjtGeom.mjGEOM_PLANE:
                continue
            if gtype == mujoco.mjtGeom.mjGEOM_BOX:
                if abs(rot[2, 2]) > 1.0 - 1e-9:
                    yaw = math.atan2(rot[1, 0], rot[0, 0])
                    shapes.append(Box2D(name, float(pos[0]), float(pos[1]), yaw,
                                        float(size[0]), float(size[1])))
                else:  # tilted: its projection's bounding box (conservative)
                    half = np.abs(rot[:2, :]) @ size
                    shapes.append(Box2D(name, float(pos[0]), float(pos[1]), 0.0,
                                        float(half[0]), float(half[1])))
            elif gtype in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE,
                           mujoco.mjtGeom.mjGEOM_SPHERE):
                vertical = gtype == mujoco.mjtGeom.mjGEOM_SPHERE or abs(rot[2, 2]) > 1.0 - 1e-9
                if vertical:
                    shapes.append(Circle2D(name, float(pos[0]), float(pos[1]), float(size[0])))
                else:  # lying down: a bounding circle of its projection (conservative)
                    reach = float(size[0] + size[1])
                    shapes.append(Circle2D(name, float(pos[0]), float(pos[1]), reach))
            else:
                raise NavWorldError(f"scene geom {name!r}: no 2D footprint for its type")
        return shapes


@functools.cache
def chassis_half_extents_m() -> tuple[float, float]:
    """The chassis' half length and half width (m), from the robot's MJCF (the one definition
    :class:`NavWorld` reads too)."""
    from yor_host.arm.model import default_model_path

    m = mujoco.MjModel.from_xml_path(str(default_model_path()))
    size = m.geom(CHASSIS_GEOM).size
    return float(size[0]), float(size[1])


def _add_obstacle(spec: mujoco.MjSpec, name: str, kind: str, x: float, y: float,
                  half: Sequence[float]) -> None:
    h = 0.5 * OBSTACLE_HEIGHT_M
    if kind == "box":
        spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX,
                                size=[half[0], half[1], h], pos=[x, y, h],
                                rgba=[0.55, 0.6, 0.7, 1.0])
    else:
        spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                                size=[half[0], h, 0.0], pos=[x, y, h],
                                rgba=[0.55, 0.6, 0.7, 1.0])
