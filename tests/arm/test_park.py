"""The park definition (yor_host.safety.park) against the model: poses inside the limits and clear
of the stops, the rest touched only where meant, gravity pushing the arm onto the rest, the
workspace clear of the rest, and the at-rest check's messages."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from yor_host.arm.model import YorModel, default_model_path
from yor_host.config.arms import JointLimits
from yor_host.safety import park as pk

LIM = JointLimits.piper()
HOME = np.array([0.0, 1.57, -1.3485, 0.0, 0.0, 0.0])
MIRROR = np.array(pk.MIRROR)
# The arms demo's target configurations (left; right mirrored).
DEMO = [(0.0, 1.2, -1.0, 0.0, 0.3, 0.0), (0.4, 1.6, -1.4, 0.2, -0.2, 0.3),
        (-0.3, 1.0, -0.9, -0.3, 0.4, -0.2)]


@pytest.fixture(scope="module")
def ym() -> YorModel:
    return YorModel.load()


@pytest.fixture(scope="module")
def ym_touch() -> YorModel:
    return YorModel.load(collision_margin_m=0.0)


@pytest.mark.parametrize("side", ["left", "right"])
def test_park_targets_inside_the_limits_and_clear_of_the_j2_j3_stops(side: str) -> None:
    for q in (pk.park_pose(side), pk.approach_pose(side), pk.seat_pose(side)):
        assert np.all(q >= np.array(LIM.q_min)) and np.all(q <= np.array(LIM.q_max))
        # >= 50 mrad inside the stops (at a stop the arm's joint-limit flag latches a fault)
        assert q[1] - LIM.q_min[1] >= 0.05 and LIM.q_max[2] - q[2] >= 0.05
    np.testing.assert_allclose(pk.park_pose("right"), pk.park_pose("left") * MIRROR)
    assert pk.park_pose(side)[0] == pytest.approx(-math.pi / 2 if side == "left" else math.pi / 2)


def test_tolerance_is_below_the_seat_preload() -> None:
    """Without a rest the seat would carry the arm to the seat target: out of tolerance."""
    preload = np.abs(np.array(pk.SEAT_PRELOAD_RAD))
    assert pk.PARK_TOLERANCE_RAD < preload[preload > 0].min()


def test_the_park_pose_touches_only_the_arms_own_rest(ym: YorModel,
                                                      ym_touch: YorModel) -> None:
    ql, qr = pk.park_pose("left"), pk.park_pose("right")
    pairs = ym.check_self_collision(ql, qr, 0.3)  # within the 1 cm margin: the rests, by design
    assert pairs and all(p.endswith("|left_park_rest") or p.endswith("|right_park_rest")
                         for p in pairs)
    assert all(p.startswith(p.rsplit("|")[1].split("_")[0]) for p in pairs)  # own rest only
    assert pk.allowed_rest_contacts("left", pk.allowed_rest_contacts("right", pairs)) == []
    assert ym_touch.check_self_collision(ql, qr, 0.3) == []  # touching, not penetrating


def test_the_approach_and_the_working_poses_are_clear_of_the_rests(ym: YorModel) -> None:
    assert ym.check_self_collision(pk.approach_pose("left"), pk.approach_pose("right"), 0.3) == []
    for q in (HOME, *map(np.array, DEMO)):
        for lift in (0.0, 0.3, 0.64):
            assert ym.check_self_collision(q, q * MIRROR, lift) == [], (q, lift)


def potential_gradient(side: str, q_arm: np.ndarray, lift_m: float = 0.0,
                       h: float = 1e-6) -> np.ndarray:
    """dV/dq [N*m] of the arm's joints by central differences of the potential energy
    V = -sum(m_b * g . com_b) over every body: the torques that hold the arm against gravity.

    An independent route to YorModel.gravity_torques (which uses MuJoCo's recursive
    Newton-Euler, mj_rne): a fresh MjModel from the same MJCF, only forward kinematics
    (mj_kinematics) and the model's body masses and centres of mass."""
    m = mujoco.MjModel.from_xml_path(str(default_model_path()))
    d = mujoco.MjData(m)

    def qadr(joint: str) -> int:
        return int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint)])

    arm = [qadr(f"{side}_joint{k}") for k in range(1, 7)]
    d.qpos[qadr("lift")] = lift_m

    def energy(q: np.ndarray) -> float:
        d.qpos[arm] = q
        mujoco.mj_kinematics(m, d)
        return float(-np.sum(m.body_mass * (d.xipos @ m.opt.gravity)))

    grad = np.empty(6)
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        grad[j] = (energy(q_arm + dq) - energy(q_arm - dq)) / (2.0 * h)
    return grad


@pytest.mark.parametrize("side", ["left", "right"])
def test_gravity_at_the_park_pose_is_what_the_rest_carries(ym: YorModel, side: str) -> None:
    """g(q) [N*m] at the park pose: J2, J3, J5 load the pads; J1, J4, J6 carry < 0.15 N*m.

    The expectation is the gradient of the potential energy (above), not the implementation's
    own numbers: they agree within 1e-5 N*m (the differences' rounding is ~1e-8 N*m)."""
    q = pk.park_pose(side)
    g = ym.gravity_torques(side, q)
    np.testing.assert_allclose(g, potential_gradient(side, q), rtol=0, atol=1e-5)
    assert np.all(np.abs(g[[1, 2, 4]]) > 0.5)  # the rest carries these
    assert np.all(np.abs(g[[0, 3, 5]]) < 0.15)
    # The same for any lift travel (the rest moves with the lift).
    np.testing.assert_allclose(ym.gravity_torques(side, q, 0.6), g, atol=1e-9)
    np.testing.assert_allclose(potential_gradient(side, q, 0.6), g, rtol=0, atol=1e-5)


@pytest.mark.parametrize("side", ["left", "right"])
def test_gravity_torques_are_the_potential_gradient_at_the_working_poses(ym: YorModel,
                                                                        side: str) -> None:
    mirror = MIRROR if side == "right" else np.ones(6)
    for q in (HOME, *map(np.array, DEMO)):
        qs = q * mirror
        np.testing.assert_allclose(ym.gravity_torques(side, qs), potential_gradient(side, qs),
                                   rtol=0, atol=1e-5, err_msg=str(qs))


def test_allowed_rest_contacts_keeps_everything_else() -> None:
    pairs = ["left_link2|left_park_rest", "left_park_rest|right_link6", "left_link3|lift",
             "right_link2|right_park_rest"]
    assert pk.allowed_rest_contacts("left", pairs) == pairs[1:]
    assert pk.allowed_rest_contacts("right", pairs) == pairs[:3]
    with pytest.raises(ValueError):
        pk.allowed_rest_contacts("middle", pairs)


def test_park_error_names_the_joint_and_the_tolerance() -> None:
    q = pk.park_pose("left")
    assert pk.park_error("left", q, np.zeros(6)) == ""
    off = q.copy()
    off[2] += 0.02
    msg = pk.park_error("left", off, np.zeros(6))
    assert "joint 3" in msg and "0.0200 rad from its park pose" in msg and "tolerance 0.0120" in msg
    moving = np.zeros(6)
    moving[4] = 0.05
    assert "joint 5 still moving" in pk.park_error("left", q, moving)
    assert "no valid measurement" in pk.park_error("left", [math.nan] * 6, np.zeros(6))
    assert "joint 1" in pk.park_error("right", q, np.zeros(6))  # the left pose is not the right's
