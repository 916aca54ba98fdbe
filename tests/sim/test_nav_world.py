"""The navigation world: walker motion, ground-truth clearance, routes, and what the camera sees."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from hil_sim.nav_world import (
    AVOID_CROSSING,
    AVOID_GOAL,
    AVOID_START,
    TALLY_ORDER,
    TALLY_ROUTE,
    Box2D,
    Circle2D,
    NavWorld,
    NavWorldError,
    Walker,
    avoid_walker,
    footprint_distance,
)
from yor_host.kinematics.se2 import SE2
from yor_host.nav.mapping import transform_points
from yor_host.nav.stack import planar_matrix

HALF_X, HALF_Y = 0.1725, 0.215  # chassis_col


@pytest.fixture(scope="module")
def tally() -> NavWorld:
    return NavWorld(obstacles="tally")


@pytest.fixture(scope="module")
def empty() -> NavWorld:
    return NavWorld(obstacles="none")


# -- walker ------------------------------------------------------------------------------------


def speeds(walker: Walker, t0: float, t1: float, dt: float = 0.01) -> list[float]:
    out = []
    t = t0
    while t + dt <= t1:
        a, b = walker.position(t), walker.position(t + dt)
        assert a is not None and b is not None
        out.append(math.dist(a, b) / dt)
        t += dt
    return out


def test_walker_walks_its_path_at_its_speed() -> None:
    w = Walker(((0.0, 0.0), (3.0, 0.0), (3.0, 2.0)), speed_mps=1.3, start_time_s=2.0)
    assert w.position(1.99) is None  # not yet in the room
    assert w.position(2.0) == (0.0, 0.0)
    assert w.duration_s == pytest.approx(5.0 / 1.3)
    s = speeds(w, 2.0, 2.0 + w.duration_s - 0.02)
    assert all(v == pytest.approx(1.3, rel=1e-6) for v in s[:200]) and max(s) <= 1.3 + 1e-9
    assert w.position(2.0 + 3.0 / 1.3) == pytest.approx((3.0, 0.0))
    assert w.arrival_time_s(1) == pytest.approx(2.0 + 3.0 / 1.3)
    assert w.position(2.0 + w.duration_s) == pytest.approx((3.0, 2.0))
    assert w.position(2.0 + w.duration_s + 0.01) is None  # it left
    stays = Walker(w.waypoints, speed_mps=1.3, stay_at_end=True)
    assert stays.position(100.0) == (3.0, 2.0)


def test_walker_pauses_loops_and_goes_back_and_forth() -> None:
    paused = Walker(((0.0, 0.0), (1.2, 0.0), (1.2, 1.2)), speed_mps=1.2, pauses_s=(0.0, 2.0, 0.0))
    assert paused.position(1.0) == pytest.approx((1.2, 0.0))
    assert paused.position(2.9) == pytest.approx((1.2, 0.0))  # standing
    assert paused.position(3.5) == pytest.approx((1.2, 0.6))
    assert paused.arrival_time_s(2) == pytest.approx(4.0)

    loop = Walker(((0.0, 0.0), (1.0, 0.0), (1.0, 1.0)), speed_mps=1.0, mode="loop")
    period = 2.0 + math.sqrt(2.0)
    assert loop.duration_s == pytest.approx(period)
    for t in (0.3, 1.7, 2.9):
        assert loop.position(t + 3 * period) == pytest.approx(loop.position(t))
    assert all(v == pytest.approx(1.0, rel=1e-6) for v in speeds(loop, 0.01, 1.9))

    bf = Walker(((0.0, 0.0), (2.0, 0.0)), speed_mps=1.0, mode="back_and_forth")
    assert bf.position(1.0) == pytest.approx((1.0, 0.0))
    assert bf.position(3.0) == pytest.approx((1.0, 0.0))  # on the way back
    assert bf.position(4.0) == pytest.approx((0.0, 0.0))
    assert bf.position(5.0) == pytest.approx((1.0, 0.0))


def test_walker_validation() -> None:
    with pytest.raises(NavWorldError, match="speed_mps"):
        Walker(((0.0, 0.0), (1.0, 0.0)), speed_mps=0.0)
    with pytest.raises(NavWorldError, match="waypoints"):
        Walker(())
    with pytest.raises(NavWorldError, match="pauses_s"):
        Walker(((0.0, 0.0), (1.0, 0.0)), pauses_s=(1.0,))


# -- clearance ---------------------------------------------------------------------------------


def test_clearance_to_a_wall(empty: NavWorld) -> None:
    # 1 m from the front wall's inner face (x = 3.0): 1 m less the half-depth
    assert empty.robot_half_x_m == HALF_X and empty.robot_half_y_m == HALF_Y
    assert empty.clearance_m(2.0, 0.0, 0.0) == pytest.approx(1.0 - HALF_X)
    assert empty.nearest_obstacle(2.0, 0.0, 0.0)[0] == "wall_front"
    assert empty.clearance_m(2.0, 0.0, 0.5 * math.pi) == pytest.approx(1.0 - HALF_Y)
    diag = HALF_X * math.cos(math.pi / 4) + HALF_Y * math.sin(math.pi / 4)
    assert empty.clearance_m(2.0, 0.0, math.pi / 4) == pytest.approx(1.0 - diag)
    assert empty.clearance_m(-2.0, 0.0, 0.0) == pytest.approx(1.0 - HALF_X)  # back wall
    assert empty.clearance_m(0.0, 2.0, 0.0) == pytest.approx(1.0 - HALF_Y)  # left wall
    # penetrating: negative by the overlap
    assert empty.clearance_m(2.9, 0.0, 0.0) == pytest.approx(-(HALF_X - 0.1))
    # the corner: nearest of the two walls
    assert empty.clearance_m(2.5, 2.6, 0.0) == pytest.approx(3.0 - 2.6 - HALF_Y)


def test_clearance_to_the_table_and_round_obstacles(tally: NavWorld) -> None:
    # facing the table's near edge (x = 0.30) from 0.6 m
    assert tally.clearance_m(-0.3, 0.0, 0.0) == pytest.approx(0.6 - HALF_X)
    assert tally.nearest_obstacle(-0.3, 0.0, 0.0)[0].startswith("table")
    # beside pillar_d (r 0.15 at (0.90, -1.06)), its flank 0.5 m from the pillar's centre
    c = tally.clearance_m(0.9, -1.06 - 0.5, 0.0)
    assert c == pytest.approx(0.5 - HALF_Y - 0.15)
    # towards the corner of a rectangle: the corner-to-circle distance
    robot = Box2D("r", 0.0, 0.0, 0.0, HALF_X, HALF_Y)
    d = footprint_distance(robot, Circle2D("c", 1.0, 1.0, 0.1))
    assert d == pytest.approx(math.hypot(1.0 - HALF_X, 1.0 - HALF_Y) - 0.1)
    inside = footprint_distance(robot, Circle2D("c", 0.05, 0.0, 0.01))
    assert inside == pytest.approx(-(HALF_X - 0.05) - 0.01)
    # rectangle to rotated rectangle, corner first
    other = Box2D("o", 1.0, 0.0, math.pi / 4, 0.1, 0.1)
    assert footprint_distance(robot, other) == pytest.approx(1.0 - 0.1 * math.sqrt(2) - HALF_X)


def test_obstacle_sets(tally: NavWorld, empty: NavWorld) -> None:
    names = {s.name for s in tally.obstacle_footprints(0.0)}
    assert {"pillar_a", "crate_b", "crate_c", "pillar_d", "wall_front", "table_top"} <= names
    assert "floor" not in names
    empty_names = {s.name for s in empty.obstacle_footprints(0.0)}
    assert "pillar_a" not in empty_names and "table_top" in empty_names
    with pytest.raises(NavWorldError, match="obstacles"):
        NavWorld(obstacles="forest")


def segment_clearance(world: NavWorld, a: tuple[float, float, float],
                      b: tuple[float, float, float], t: float = 0.0) -> float:
    yaw = math.atan2(b[1] - a[1], b[0] - a[0])
    return min(world.clearance_m(a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1]), yaw, t)
               for s in np.linspace(0.0, 1.0, 101))


def test_tally_route_is_reachable_and_every_leg_needs_a_detour(tally: NavWorld) -> None:
    assert set(tally.route) == set(TALLY_ROUTE) == {"HOME", "P1", "P2", "P3"}
    for name, pose in tally.route.items():
        assert tally.clearance_m(pose.x, pose.y, pose.theta) >= 0.35, name
        # and room to turn in place there
        assert min(tally.clearance_m(pose.x, pose.y, a)
                   for a in np.linspace(0, math.pi, 13)) >= 0.3, name
    for a, b in itertools.pairwise(TALLY_ORDER):
        leg = segment_clearance(tally, TALLY_ROUTE[a], TALLY_ROUTE[b])
        assert leg < 0.0, f"{a}->{b} is not blocked"  # the straight line hits an obstacle


def test_avoid_line_is_clear_until_the_walker_steps_onto_it() -> None:
    walker = avoid_walker(robot_speed_mps=0.35, robot_start_s=1.0)
    world = NavWorld(walker=walker)
    assert segment_clearance(world, AVOID_START, AVOID_GOAL, t=-100.0) >= 0.35  # no walker
    # where the robot would be, driving straight at 0.35 m/s, when it reaches the crossing
    d = math.dist(AVOID_START[:2], AVOID_CROSSING)
    t_there = 1.0 + d / 0.35
    p = walker.position(t_there)
    assert p == pytest.approx(AVOID_CROSSING)
    assert world.clearance_m(AVOID_CROSSING[0], AVOID_CROSSING[1], 0.0, t_there) < 0.0
    # it is standing there when the robot is 1.5 m short of it, and has left afterwards
    assert walker.position(t_there - 1.5 / 0.35) == pytest.approx(AVOID_CROSSING)
    assert walker.position(t_there + 1.9) == pytest.approx(AVOID_CROSSING)
    assert walker.position(t_there + 60.0) is None
    assert all(v <= walker.speed_mps + 1e-9 for v in speeds(walker, walker.start_time_s,
                                                             walker.start_time_s + 3.0))
    # the walker's own path never runs through the static obstacles
    for t in np.arange(walker.start_time_s, walker.start_time_s + walker.duration_s, 0.05):
        q = walker.position(float(t))
        assert q is not None
        body = Circle2D("w", q[0], q[1], walker.radius_m)
        for shape in world.obstacle_footprints(-1e9):  # static ones only
            if isinstance(shape, Box2D):
                # circle vs rectangle, via a degenerate robot rectangle at the circle's centre
                dist = footprint_distance(Box2D("p", q[0], q[1], 0.0, 1e-9, 1e-9), shape)
            else:
                dist = math.dist(q, (shape.x, shape.y)) - shape.radius
            assert dist - body.radius > 0.0, (t, shape.name)


# -- the scene in MuJoCo -----------------------------------------------------------------------


def test_set_robot_moves_the_camera_site() -> None:
    world = NavWorld(obstacles="none")
    cam = world.camera()
    for x, y, yaw, lift in ((0.0, 0.0, 0.0, 0.0), (1.0, -0.5, 2.0, 0.4), (-2.0, 1.0, -1.0, 0.64)):
        world.set_robot(x, y, yaw, lift)
        t = cam.pose(world.data)
        want = (x + 0.05 * math.cos(yaw), y + 0.05 * math.sin(yaw), 0.60 + lift + 0.15)
        np.testing.assert_allclose(t[:3, 3], want, atol=1e-9)
        pitch = math.radians(20.0)
        axis = (math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch), -math.sin(pitch))
        np.testing.assert_allclose(t[:3, 2], axis, atol=1e-9)  # optical axis: forward, down
        np.testing.assert_allclose(t[:3, 0], (math.sin(yaw), -math.cos(yaw), 0.0), atol=1e-9)
        # extrinsics relative to the base: the estimated base pose times them gives the camera
        base_t_cam = cam.pose_in_body(world.data)
        np.testing.assert_allclose(base_t_cam[:3, 3], (0.05, 0.0, 0.75 + lift), atol=1e-9)
        np.testing.assert_allclose(planar_matrix(SE2(x, y, yaw)) @ base_t_cam, t, atol=1e-9)
    with pytest.raises(NavWorldError, match="lift_travel_m"):
        world.set_robot(0.0, 0.0, 0.0, 0.7)
    with pytest.raises(NavWorldError, match="yaw"):
        world.set_robot(0.0, 0.0, math.nan)


def test_the_camera_sees_the_walker_in_front_and_not_after_it_leaves() -> None:
    walker = Walker(((0.5, -1.5), (2.0, -1.5)), speed_mps=1.2, start_time_s=1.0,
                    pauses_s=(3.0, 0.0))
    world = NavWorld(walker=walker, obstacles="none")
    cam = world.camera()
    world.set_robot(-1.5, -1.5, 0.0, 0.3)  # facing +x, 2 m behind the walker

    def walker_points(t: float) -> np.ndarray:
        world.set_time(t)
        points, world_t_cam = cam.capture(world.data, None)
        pw = transform_points(points, world_t_cam)
        near = np.hypot(pw[:, 0] - 0.5, pw[:, 1] + 1.5) < 0.3
        return pw[near & (pw[:, 2] > 0.01)]  # not the floor under it

    assert walker_points(0.5).size == 0  # not there yet
    seen = walker_points(2.0)  # standing at (0.5, -1.5)
    assert seen.shape[0] > 50
    # its near surface: 2 m ahead less the radius, up to its height
    assert float(seen[:, 0].min()) == pytest.approx(0.5 - walker.radius_m, abs=0.02)
    side = seen[(seen[:, 2] > walker.radius_m) & (seen[:, 2] < 1.7 - walker.radius_m)]
    assert side.shape[0] > 50  # on the capsule's cylinder: exactly its radius from its axis
    np.testing.assert_allclose(np.hypot(side[:, 0] - 0.5, side[:, 1] + 1.5), walker.radius_m,
                               atol=1e-6)
    assert float(seen[:, 2].max()) > 1.0
    assert walker_points(10.0).size == 0  # it left the room
    assert walker.position(10.0) is None
    assert all(s.name != "walker" for s in world.obstacle_footprints(10.0))
    assert any(s.name == "walker" for s in world.obstacle_footprints(2.0))


def test_the_route_is_plannable_from_what_the_head_camera_sees(tally: NavWorld) -> None:
    """Survey the room with the depth camera, map it with the host's pipeline, plan every leg:
    each needs a detour, and the planned path keeps the real footprint clear of everything."""
    from yor_host.nav.mapping import (
        MappingParams,
        VoxelMap,
        cost_map,
        floor_height,
        occupancy_grid,
    )
    from yor_host.nav.planner import GridGeometry, plan

    cam = tally.camera()
    vmap = VoxelMap()
    rng = np.random.default_rng(0)
    for x, y in ((-0.4, 0.0), (-1.8, 1.8), (1.8, 1.8), (1.8, -1.8), (-2.0, -2.0), (0.0, -2.2),
                 (0.0, 2.3), (2.3, 0.0), (-2.3, 0.0)):
        for yaw in np.linspace(0.0, 2.0 * math.pi, 8, endpoint=False):
            tally.set_robot(x, y, float(yaw), 0.0)
            points, world_t_cam = cam.capture(tally.data, rng)
            vmap.integrate(points, world_t_cam, True)
    params = MappingParams()
    centres = vmap.voxel_centers()
    floor = floor_height(centres[:, 2], params)
    assert floor is not None and abs(floor) < 0.02
    occ, origin, res = occupancy_grid(centres, floor, params)
    costs = cost_map(occ, params)
    geo = GridGeometry(origin[0], origin[1], res)
    legs = [(TALLY_ROUTE[a], TALLY_ROUTE[b]) for a, b in itertools.pairwise(TALLY_ORDER)]
    for a, b in [*legs, (AVOID_START, AVOID_GOAL)]:
        path = plan(costs, geo.cell_of(a[0], a[1]), geo.cell_of(b[0], b[1]), geometry=geo)
        assert path is not None, (a, b)
        pts = path.points_m
        for p, q in itertools.pairwise(pts):
            yaw = math.atan2(q[1] - p[1], q[0] - p[0])
            assert tally.clearance_m(float(p[0]), float(p[1]), yaw) > 0.15, (a, b, p)
        length = float(np.sum(np.hypot(*np.diff(pts, axis=0).T)))
        if (a, b) in legs:
            assert length > math.dist(a[:2], b[:2]) + 0.3  # a detour
