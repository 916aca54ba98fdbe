"""The navigator: goals in, base velocity commands out, planning on every cost-map update.

One object ties the planner and the tracker together as step functions with explicit time:

* `on_cost_map(cost, pose, now)` -- call on every fused cost-map update (10 Hz). The `Replanner`
  checks the current path against the new map and searches again at once when an obstacle landed
  on the remaining path (not on a timer), or when the goal changed.
* `step(pose, now, pose_stamp)` -- call at the tracking rate (50 Hz). Pure Pursuit follows the
  path's waypoints (spacing ~2x the cell size), the heading on its own PID toward the goal's yaw.
  A docking goal switches, once within ``arrive_radius_m`` of the goal (the paper: "planning
  terminates once the robot is within 0.02 m of the goal"), to the two-stage docking
  (translation to 2 cm, then heading to 0.04 rad).

The output is a `ChassisSpeeds` for the supervisor, submitted as `Source.NAVIGATION` (the
navigation caps, acceleration limits, watchdog and teleop takeover apply there; the tracker's own
caps are the paper's 0.35 m/s and 1.0 rad/s). The navigator stops the base -- a zero command, which
the supervisor turns into its deceleration -- whenever it cannot vouch for the motion: no path,
a cost map older than ``map_timeout_s``, or a pose older than ``pose_timeout_s``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
import numpy.typing as npt

from yor_host.config.nav_params import NavigatorError, NavigatorParams
from yor_host.kinematics.se2 import SE2
from yor_host.kinematics.swerve import ChassisSpeeds
from yor_host.nav.planner import GridGeometry, Path, PlannerParams, Reason, ReplanEvent, Replanner
from yor_host.nav.tracker import Docking, PurePursuit, TrackerParams

FloatMap = npt.NDArray[np.float32]


class NavPhase(Enum):
    IDLE = "idle"  # no goal
    WAITING_FOR_MAP = "waiting_for_map"  # goal set, no cost map since
    FOLLOWING = "following"  # tracking a path
    DOCKING = "docking"  # two-stage docking at the goal
    ARRIVED = "arrived"
    NO_PATH = "no_path"  # the goal is unreachable on the current map (retried on every update)


@dataclass(frozen=True)
class NavGoal:
    pose: SE2
    dock: bool = False
    name: str = ""


@dataclass
class NavStatus:
    phase: NavPhase
    goal: NavGoal | None
    path: Path | None
    waypoints: npt.NDArray[np.float64] | None
    plans: int
    replan_events: list[ReplanEvent] = field(default_factory=list)
    stop_reason: str = ""


def _finite_time(name: str, t: float) -> float:
    if not math.isfinite(t):
        raise NavigatorError(f"{name} = {t!r} must be finite")
    return t


class Navigator:
    """Plans on cost-map updates, tracks at the tracker rate; see the module docstring."""

    def __init__(self, geometry: GridGeometry, tracker: TrackerParams | None = None,
                 planner: PlannerParams | None = None, params: NavigatorParams | None = None,
                 clock: Callable[[], float] | None = None) -> None:
        self.tracker_params = tracker if tracker is not None else TrackerParams()
        self.planner_params = planner if planner is not None else PlannerParams()
        self.params = params if params is not None else NavigatorParams()
        if abs(geometry.resolution_m - self.planner_params.resolution_m) > 1e-12:
            raise NavigatorError(
                f"grid resolution {geometry.resolution_m} m differs from the planner's "
                f"resolution_m {self.planner_params.resolution_m} m")
        self.geometry = geometry
        self.replanner = Replanner(self.planner_params, geometry, clock)
        self.pursuit = PurePursuit(self.tracker_params)
        self._docking: Docking | None = None
        self._goal: NavGoal | None = None
        self._phase = NavPhase.IDLE
        self._waypoints: npt.NDArray[np.float64] | None = None
        self._map_at: float | None = None
        self._last_step: float | None = None
        self.stop_reason = ""

    # -- goals -------------------------------------------------------------------------------

    @property
    def phase(self) -> NavPhase:
        return self._phase

    @property
    def goal(self) -> NavGoal | None:
        return self._goal

    @property
    def path(self) -> Path | None:
        return self.replanner.path

    @property
    def waypoints(self) -> npt.NDArray[np.float64] | None:
        return self._waypoints

    @property
    def arrived(self) -> bool:
        return self._phase is NavPhase.ARRIVED

    def set_goal(self, goal: SE2, dock: bool = False, name: str = "") -> None:
        """A new goal (REP-103 world pose). The path is planned on the next cost-map update."""
        self._goal = NavGoal(goal, dock, name)
        self._phase = NavPhase.WAITING_FOR_MAP
        self._docking = None
        self._waypoints = None
        self.pursuit.reset()
        old = self.replanner  # a fresh replanner: a plan even if the goal cell is the same
        self.replanner = Replanner(old.params, old.geometry, old.clock, events=old.events,
                                   plans=old.plans)

    def cancel(self) -> None:
        self._goal = None
        self._phase = NavPhase.IDLE
        self._docking = None
        self._waypoints = None
        self.pursuit.reset()

    def status(self) -> NavStatus:
        return NavStatus(self._phase, self._goal, self.replanner.path, self._waypoints,
                         self.replanner.plans, list(self.replanner.events), self.stop_reason)

    # -- cost-map updates ---------------------------------------------------------------------

    def on_cost_map(self, cost_map: FloatMap, pose: SE2, now: float) -> Reason | None:
        """Check (and if needed re-plan) the path on a new fused cost map. Returns the
        replanner's reason, or None when there is no goal to plan for."""
        _finite_time("now", now)
        self._map_at = now
        if self._goal is None or self._phase in (NavPhase.DOCKING, NavPhase.ARRIVED):
            return None
        g = self._goal.pose
        path, replanned, reason = self.replanner.update(cost_map, (pose.x, pose.y),
                                                        (g.x, g.y), now)
        if path is None:
            self._phase = NavPhase.NO_PATH
            self._waypoints = None
            return reason
        if replanned or self._waypoints is None:
            wp = path.waypoints(self.planner_params.waypoint_spacing_m)
            # The search ends in the goal's cell centre; the last waypoint is the goal itself.
            wp[-1] = (g.x, g.y)
            self._waypoints = wp
        self._phase = NavPhase.FOLLOWING
        return reason

    # -- tracking ---------------------------------------------------------------------------

    def _dt(self, now: float) -> float:
        if self._last_step is None or now <= self._last_step:
            dt = self.tracker_params.dt_s
        else:
            dt = min(now - self._last_step, self.params.max_dt_s)
        self._last_step = now
        return dt

    def _stop(self, reason: str) -> ChassisSpeeds:
        self.stop_reason = reason
        self.pursuit.reset()
        return ChassisSpeeds()

    def step(self, pose: SE2, now: float, pose_stamp: float | None = None) -> ChassisSpeeds:
        """One tracking step: the body-frame command for the supervisor."""
        _finite_time("now", now)
        dt = self._dt(now)
        goal = self._goal
        if goal is None or self._phase in (NavPhase.IDLE, NavPhase.ARRIVED):
            return self._stop("")
        if pose_stamp is not None and now - pose_stamp > self.params.pose_timeout_s:
            return self._stop(f"pose is {now - pose_stamp:.3f} s old "
                              f"(> pose_timeout_s {self.params.pose_timeout_s} s)")
        if self._phase is NavPhase.DOCKING:
            assert self._docking is not None
            cmd = self._docking.step(pose, dt)
            if self._docking.done:
                self._phase = NavPhase.ARRIVED
                return self._stop("")
            return _command(cmd)
        if self._map_at is None or now - self._map_at > self.params.map_timeout_s:
            return self._stop("no cost map" if self._map_at is None else
                              f"cost map is {now - self._map_at:.3f} s old "
                              f"(> map_timeout_s {self.params.map_timeout_s} s)")
        if self._phase is not NavPhase.FOLLOWING or self._waypoints is None:
            return self._stop(self._phase.value)
        g = goal.pose
        if goal.dock and math.hypot(g.x - pose.x, g.y - pose.y) <= self.params.arrive_radius_m:
            self._phase = NavPhase.DOCKING
            n = self.params
            self._docking = Docking(g, self.tracker_params, settle_m=n.dock_settle_m,
                                    settle_rad=n.dock_settle_rad,
                                    settle_timeout_s=n.dock_settle_timeout_s)
            return _command(self._docking.step(pose, dt))
        cmd = self.pursuit.step(pose, self._waypoints.tolist(), dt, goal_yaw=g.theta)
        if self.pursuit.done and not goal.dock:
            self._phase = NavPhase.ARRIVED
            return self._stop("")
        self.stop_reason = ""
        return _command(cmd)


def _command(speeds: ChassisSpeeds) -> ChassisSpeeds:
    return ChassisSpeeds(speeds.vx_mps, speeds.vy_mps, speeds.omega_radps)


__all__ = ["NavGoal", "NavPhase", "NavStatus", "Navigator", "NavigatorError", "NavigatorParams"]
