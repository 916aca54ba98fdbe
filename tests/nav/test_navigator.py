"""The navigator on synthetic cost maps with an ideal holonomic base (commands integrated exactly):
reaching goals, docking, replanning when the path is blocked, and stopping when its inputs go
stale. The full stack against the emulated base is tested in tests/sim/test_nav_demo.py."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from yor_host.kinematics.se2 import SE2
from yor_host.kinematics.swerve import ChassisSpeeds
from yor_host.nav.mapping import FREE, OCCUPIED, MappingParams, cost_map
from yor_host.nav.navigator import Navigator, NavigatorError, NavPhase
from yor_host.nav.planner import GridGeometry, PlannerParams
from yor_host.nav.tracker import TrackerParams

RES = 0.05
GEOM = GridGeometry(0.0, 0.0, RES)
N = 80  # 4 m x 4 m


def empty_map() -> np.ndarray:
    return np.zeros((N, N), dtype=np.float32)


def inflated(occupied: np.ndarray) -> np.ndarray:
    """The mapping's cost map (0.3 m lethal inflation, Nav2-style decay) of a boolean grid."""
    occ = np.where(occupied, OCCUPIED, FREE).astype(np.uint8)
    return cost_map(occ, MappingParams())


def wall_occupancy(gap_row: int | None = 20) -> np.ndarray:
    """A wall along x = 2 m with a 1.2 m gap (rows gap_row..gap_row+24) unless None."""
    occ = np.zeros((N, N), dtype=bool)
    occ[:, 39:41] = True
    if gap_row is not None:
        occ[gap_row:gap_row + 24, 39:41] = False
    return occ


def wall_map(gap_row: int | None = 20) -> np.ndarray:
    return inflated(wall_occupancy(gap_row))


def clearance_m(occ: np.ndarray, p: SE2) -> float:
    """Distance from the robot's centre to the nearest occupied cell centre."""
    rows, cols = np.nonzero(occ)
    xs, ys = (cols + 0.5) * RES, (rows + 0.5) * RES
    return float(np.min(np.hypot(xs - p.x, ys - p.y)))


def integrate(pose: SE2, cmd: ChassisSpeeds, dt: float) -> SE2:
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    return SE2(pose.x + (c * cmd.vx_mps - s * cmd.vy_mps) * dt,
               pose.y + (s * cmd.vx_mps + c * cmd.vy_mps) * dt,
               pose.theta + cmd.omega_radps * dt)


def drive(nav: Navigator, pose: SE2, cost: np.ndarray, seconds: float,
          on_map: object = None) -> tuple[SE2, list[SE2]]:
    dt = 0.02
    trail = [pose]
    t = 0.0
    for k in range(int(seconds / dt)):
        t = k * dt
        if k % 5 == 0:  # 10 Hz cost-map updates
            if callable(on_map):
                cost = on_map(t, cost)
            nav.on_cost_map(cost, pose, t)
        cmd = nav.step(pose, t, pose_stamp=t)
        pose = integrate(pose, cmd, dt)
        trail.append(pose)
        if nav.arrived:
            break
    return pose, trail


def cost_at(cost: np.ndarray, p: SE2) -> float:
    r, c = GEOM.cell_of(p.x, p.y)
    return float(cost[r, c])


def test_reaches_goal_through_the_gap_and_never_enters_lethal_cells() -> None:
    cost = wall_map()
    nav = Navigator(GEOM)
    nav.set_goal(SE2(3.5, 3.0, 0.5))
    pose, trail = drive(nav, SE2(0.5, 0.5, 0.0), cost, 60.0)
    assert nav.arrived
    p = TrackerParams()
    assert math.hypot(pose.x - 3.5, pose.y - 3.0) <= p.pos_tolerance_m * 2
    assert abs(pose.theta - 0.5) <= p.yaw_tolerance_rad * 2
    # The base (0.345 x 0.43 m, half-diagonal 0.28 m) never touches the wall.
    assert min(clearance_m(wall_occupancy(), q) for q in trail) > 0.28
    path = nav.path
    assert path is not None
    assert np.all(cost[path.cells[1:, 0], path.cells[1:, 1]] < 1.0)


def test_docking_goal_ends_within_docking_tolerances() -> None:
    nav = Navigator(GEOM)
    home = SE2(2.0, 2.0, -1.0)
    nav.set_goal(home, dock=True, name="HOME")
    pose, _ = drive(nav, SE2(0.5, 1.0, 0.8), empty_map(), 60.0)
    assert nav.arrived
    assert math.hypot(pose.x - home.x, pose.y - home.y) <= 0.02 + 1e-3
    assert abs(math.remainder(pose.theta - home.theta, 2 * math.pi)) <= 0.04 + 1e-3


def test_blocked_path_is_replanned_on_the_next_update() -> None:
    """A blob lands on the path: the very next cost-map update replans around it."""
    nav = Navigator(GEOM)
    nav.set_goal(SE2(3.5, 2.0, 0.0))
    placed: dict[str, float] = {}
    blob = np.zeros((N, N), dtype=bool)
    blob[36:44, 46:54] = True

    def on_map(t: float, cost: np.ndarray) -> np.ndarray:
        if t >= 2.0 and not placed:
            cost = inflated(blob)  # straight ahead of the robot on the y = 2 m line
            placed["t"] = t
        return cost

    _pose, trail = drive(nav, SE2(0.5, 2.0, 0.0), empty_map(), 60.0, on_map)
    assert nav.arrived
    events = nav.status().replan_events
    assert len(events) == 1 and events[0].latency_s == 0.0
    assert events[0].blocked_at == pytest.approx(placed["t"])
    assert min(clearance_m(blob, q) for q in trail) > 0.28


def test_no_path_stops_and_retries_when_the_way_opens() -> None:
    nav = Navigator(GEOM)
    nav.set_goal(SE2(3.5, 2.0, 0.0))
    closed = wall_map(gap_row=None)
    nav.on_cost_map(closed, SE2(0.5, 2.0, 0.0), 0.0)
    assert nav.phase is NavPhase.NO_PATH
    assert nav.step(SE2(0.5, 2.0, 0.0), 0.02, 0.02) == ChassisSpeeds()
    nav.on_cost_map(wall_map(), SE2(0.5, 2.0, 0.0), 0.1)
    assert nav.phase is NavPhase.FOLLOWING


def test_stale_map_and_stale_pose_stop_the_base() -> None:
    nav = Navigator(GEOM)
    nav.set_goal(SE2(3.5, 2.0, 0.0))
    pose = SE2(0.5, 2.0, 0.0)
    assert nav.step(pose, 0.0, 0.0) == ChassisSpeeds()
    assert nav.stop_reason == "no cost map"
    nav.on_cost_map(empty_map(), pose, 0.0)
    moving = nav.step(pose, 0.02, 0.02)
    assert moving.vx_mps > 0.0
    assert nav.step(pose, 0.04, 0.04 - 0.2) == ChassisSpeeds()
    assert "pose_timeout_s" in nav.stop_reason
    assert nav.step(pose, 0.6, 0.6) == ChassisSpeeds()
    assert "map_timeout_s" in nav.stop_reason


def test_bad_inputs_are_named() -> None:
    with pytest.raises(NavigatorError, match="resolution_m"):
        Navigator(GridGeometry(0.0, 0.0, 0.1), planner=PlannerParams())
    nav = Navigator(GEOM)
    with pytest.raises(NavigatorError, match="now"):
        nav.step(SE2(), math.nan)


@settings(max_examples=60)
@given(st.floats(0.2, 3.8), st.floats(0.2, 3.8), st.floats(-math.pi, math.pi),
       st.floats(0.2, 3.8), st.floats(0.2, 3.8), st.floats(-math.pi, math.pi),
       st.booleans(), st.integers(1, 40))
def test_commands_never_exceed_the_tracker_caps(x: float, y: float, th: float, gx: float,
                                                gy: float, gth: float, dock: bool,
                                                steps: int) -> None:
    p = TrackerParams()
    nav = Navigator(GEOM)
    nav.set_goal(SE2(gx, gy, gth), dock=dock)
    pose = SE2(x, y, th)
    for k in range(steps):
        t = 0.02 * k
        if k % 5 == 0:
            nav.on_cost_map(empty_map(), pose, t)
        cmd = nav.step(pose, t, t)
        assert math.hypot(cmd.vx_mps, cmd.vy_mps) <= p.v_max_mps + 1e-9
        assert abs(cmd.omega_radps) <= p.omega_max_radps + 1e-9
        pose = integrate(pose, cmd, 0.02)
