"""The recycling task's scene (hil_sim.recycle_scene) and its expert's route (hil_sim.recycle_demo):
layouts that are feasible, a bin that catches the box and not the robot."""

from __future__ import annotations

import itertools
import math

import mujoco
import numpy as np
import pytest

from hil_sim import recycle_scene as rs
from hil_sim.nav_world import chassis_half_extents_m
from hil_sim.piper import ArmWorld
from hil_sim.recycle_demo import DETOUR_M, environment_state, route
from yor_host.kinematics.se2 import SE2

ROBOT_HALF_WIDTH_M = chassis_half_extents_m()[1]  # the robot MJCF's chassis


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = float(np.clip(np.dot(p - a, ab) / float(np.dot(ab, ab)), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def test_a_layout_is_the_same_for_the_same_seed_and_differs_between_seeds() -> None:
    assert rs.layout(3) == rs.layout(3)
    assert rs.layout(3) != rs.layout(4)
    lays = [rs.layout(i) for i in range(50)]
    assert max(abs(lay.box_y_m) for lay in lays) > 0.5 * rs.BOX_DY_M  # it does vary


@pytest.mark.parametrize("seed", range(0, 200, 7))
def test_the_experts_route_keeps_the_robot_clear_of_the_pillar(seed: int) -> None:
    lay = rs.layout(seed)
    env = environment_state(lay, SE2(), (lay.box_x_m, lay.box_y_m, lay.box_yaw_rad))
    pts = [np.zeros(2)] + [np.array([p.x, p.y]) for _, p, _ in route(env)]
    pillar = np.array([lay.pillar_x_m, lay.pillar_y_m])
    # Every leg after the backup passes the pillar with the chassis' half width and a margin.
    closest = min(_segment_distance(pillar, a, b) for a, b in itertools.pairwise(pts[1:]))
    assert closest >= rs.PILLAR_RADIUS_M + ROBOT_HALF_WIDTH_M + 0.1, (seed, closest)
    # ... and the straight line the route replaces would not.
    assert _segment_distance(pillar, pts[1], pts[-1]) < rs.PILLAR_RADIUS_M + ROBOT_HALF_WIDTH_M
    # The drop pose puts the held box's centre over the bin's centre.
    _, drop, _ = route(env)[-1]
    ahead = (drop.x + rs.HOLD_REACH_M * math.cos(drop.theta),
             drop.y + rs.HOLD_REACH_M * math.sin(drop.theta), 0.1)
    assert lay.inside_bin(ahead, margin_m=0.2)
    assert DETOUR_M > rs.PILLAR_RADIUS_M + ROBOT_HALF_WIDTH_M


def test_the_environment_state_is_in_the_episodes_frame() -> None:
    lay = rs.layout(1)
    start = SE2(0.1, -0.2, 0.3)
    env = environment_state(lay, start, (0.5, 0.0, 0.0))
    back = start.compose(SE2(float(env[3]), float(env[4]), float(env[5])))
    assert back.x == pytest.approx(lay.bin_x_m)
    assert back.y == pytest.approx(lay.bin_y_m)
    assert math.remainder(back.theta - lay.bin_yaw_rad, 2 * math.pi) == pytest.approx(0.0)
    assert env[2] == pytest.approx(-0.3)


def _drop(lay: rs.RecycleLayout, dx: float, dy: float) -> np.ndarray:
    w = ArmWorld(scene_extra=lambda sp: rs.add_bin(sp, lay))
    m, d = w.model, w.data
    b = int(m.jnt_qposadr[m.joint("box").id])
    d.qpos[b:b + 3] = [lay.bin_x_m + dx, lay.bin_y_m + dy, 0.80]
    d.qpos[b + 3:b + 7] = [math.cos(0.2), 0.0, 0.0, math.sin(0.2)]
    d.qvel[:] = 0.0
    for _ in range(int(1.5 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    return np.array(d.xpos[m.body("box").id])


def test_the_bin_catches_a_box_dropped_over_it_and_not_one_dropped_beside_it() -> None:
    lay = rs.layout(0)
    inside = _drop(lay, 0.05, -0.03)
    assert lay.inside_bin(inside), inside
    assert inside[2] < 0.15  # on the bin's bottom, not on its rim
    beside = _drop(lay, 0.0, 0.75)
    assert not lay.inside_bin(beside), beside


def test_the_bin_touches_the_box_and_nothing_of_the_robot() -> None:
    lay = rs.layout(0)
    w = ArmWorld(scene_extra=lambda sp: rs.add_bin(sp, lay))
    m = w.model
    bin_body = m.body(rs.BIN_BODY).id
    box_body = m.body("box").id
    bin_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == bin_body]
    assert len(bin_geoms) == 5
    for g in range(m.ngeom):
        if m.geom_bodyid[g] in (bin_body, 0):
            continue
        touches = any(bool(m.geom_contype[g] & m.geom_conaffinity[h])
                      or bool(m.geom_contype[h] & m.geom_conaffinity[g]) for h in bin_geoms)
        root = m.body_rootid[m.geom_bodyid[g]]
        if m.geom_bodyid[g] == box_body:
            assert touches, m.geom(g).name
        elif root != box_body and m.geom_contype[g] | m.geom_conaffinity[g]:
            assert not touches, m.geom(g).name  # the robot's (and the table's) geoms


def test_every_arm_target_of_the_expert_is_reachable_over_the_box_ranges() -> None:
    """The box's ranges (recycle_scene.BOX_*) are ones the arms reach: the expert's targets, from
    the arms' home pose, each seeded by the one before as the runtime's IK is."""
    from hil_sim import recycle_demo as rd
    from yor_host.arm.controller import ArmController
    from yor_host.arm.ik import IKTarget
    from yor_host.arm.model import YorModel
    from yor_host.arm.setup import arm_limits
    from yor_host.arm.stiffness import StiffnessGains
    from yor_host.config import load_config

    cfg = load_config()
    model = YorModel.load()
    gains = StiffnessGains(np.array(cfg.arms.kp), np.array(cfg.arms.kd))
    ctrl = {s: ArmController.from_model(model, s, gains, dt=0.005, limits=arm_limits(cfg.arms))
            for s in ("left", "right")}
    w = ArmWorld()
    w.set_lift_travel(rd.LIFT_GRASP_M - cfg.lift.shoulder_height_min_m, teleport=True)
    mujoco.mj_forward(w.model, w.data)
    top = w.model.site("lift_top").id
    tp, tr = w.data.site_xpos[top].copy(), w.data.site_xmat[top].reshape(3, 3).copy()
    home = {s: np.asarray(w.q(s)) for s in ("left", "right")}
    # The ranges' far corners (the nearest boxes are the easier ones) and the nominal box.
    boxes = [(rs.BOX_X_M + rs.BOX_DX_M, dy * rs.BOX_DY_M, dyaw * rs.BOX_YAW_RAD)
             for dy in (-1.0, 1.0) for dyaw in (-1.0, 1.0)] + [(rs.BOX_X_M, 0.0, 0.0)]
    failures = []
    for bx, by, byaw in boxes:
        box_lt = tr.T @ (np.array([bx, by, rs.BOX_POS[2]]) - tp)
        expert = rd.RecycleExpert(rd.grasp_poses(box_lt, byaw), np.zeros(8), 1.0,
                                  {s: (np.zeros(3), np.array([1.0, 0, 0, 0])) for s in home})
        steps = [expert._arm_targets(rd.APPROACH_M[1], rd.APPROACH_M[0]),
                 expert._arm_targets(rd.PREGRASP_M), expert._arm_targets(0.0),
                 expert._arm_targets(rd.RAISE_M)]
        for s in ("left", "right"):
            q = home[s]
            for k, targets in enumerate(steps):
                p, quat = targets[s]
                r = ctrl[s].ik.solve(IKTarget(p, quat), q, ctrl[s].ik_max_iters)
                if not r.converged:
                    failures.append((bx, by, byaw, s, k, round(r.pos_err_m * 1000, 1)))
                    break
                q = r.q
    assert not failures, failures
