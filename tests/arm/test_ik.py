"""Mink IK per arm on YOR's model: reaches FK targets of in-limit poses, reports failure."""

from __future__ import annotations

import math

import numpy as np
import pytest

from yor_host.arm.ik import ArmIK, IKError, IKTarget, quat_angle
from yor_host.arm.model import YorModel
from yor_host.config.arms import JointLimits

LIM = JointLimits.piper()
LO, HI = np.array(LIM.q_min), np.array(LIM.q_max)
TOL_POS, TOL_ROT = 1e-3, math.radians(0.5)


@pytest.fixture(scope="module")
def yor() -> YorModel:
    return YorModel.load()


@pytest.fixture(scope="module", params=["left", "right"])
def ik(request: pytest.FixtureRequest, yor: YorModel) -> ArmIK:
    return ArmIK(yor, request.param)


def test_chain_fk_equals_the_full_models_ee_pose_relative_to_lift_top(yor, ik):
    rng = np.random.default_rng(7)
    for _ in range(30):
        q = rng.uniform(LO, HI)
        lift = float(rng.uniform(0.0, 0.64))
        pos, quat = yor.ee_pose(ik.arm, q, lift)
        t = ik.fk(q)
        np.testing.assert_allclose(t.pos, pos, atol=1e-12)
        assert quat_angle(t.quat_wxyz, np.asarray(quat)) < 1e-7


def test_reaches_fk_targets_of_random_in_limit_configurations(ik):
    """Targets from the model's own FK; seeds within 0.3 rad per joint of the true configuration
    (a new target near the current plan, as in use)."""
    rng = np.random.default_rng(11)
    n, worst_pos, worst_rot = 100, 0.0, 0.0
    for _ in range(n):
        q_true = rng.uniform(LO, HI)
        target = ik.fk(q_true)
        seed = np.clip(q_true + rng.uniform(-0.3, 0.3, 6), LO, HI)
        r = ik.solve(target, seed, max_iters=50)
        assert r.converged, r.describe()
        assert np.all(r.q >= LO) and np.all(r.q <= HI)
        # Independent check of the residual through FK of the returned q.
        reached = ik.fk(r.q)
        pos_err = float(np.linalg.norm(reached.pos - target.pos))
        rot_err = quat_angle(reached.quat_wxyz, target.quat_wxyz)
        assert pos_err <= TOL_POS and rot_err <= TOL_ROT
        assert pos_err == pytest.approx(r.pos_err_m, abs=1e-12)
        worst_pos, worst_rot = max(worst_pos, pos_err), max(worst_rot, rot_err)
    assert worst_pos <= TOL_POS and worst_rot <= TOL_ROT


def test_target_2_m_away_is_reported_as_not_converged(ik):
    q0 = np.array([0.0, 1.57, -1.3485, 0.0, 0.0, 0.0])
    home = ik.fk(q0)
    far = IKTarget(home.pos + np.array([2.0, 0.0, 0.0]), home.quat_wxyz)
    r = ik.solve(far, q0, max_iters=50)
    assert not r.converged
    assert r.pos_err_m > 1.0  # the PiPER reaches ~0.65 m: most of the 2 m remains
    assert np.all(r.q >= LO) and np.all(r.q <= HI)
    assert r.iterations <= 50
    assert r.reason == "beyond reach"
    assert "NOT reached (beyond reach)" in r.describe()


def test_target_within_the_reach_bound_but_unreachable_stalls(ik):
    """0.1 m inside the links' reach bound, but joint limits and link offsets keep it out."""
    direction = np.array([0.0, 0.0, -1.0])  # straight down through the lift: out of range
    target = IKTarget(ik.anchor0 + direction * (ik.reach_max_m - 0.1), np.array([1.0, 0, 0, 0]))
    r = ik.solve(target, np.array([0.0, 1.57, -1.3485, 0.0, 0.0, 0.0]), max_iters=200)
    assert not r.converged
    assert r.reason in ("stalled", "max_iters") and r.iterations > 0
    assert np.all(r.q >= LO) and np.all(r.q <= HI)


def test_tuple_target_and_bad_input(ik):
    q = np.array([0.2, 1.2, -1.0, 0.1, 0.2, 0.3])
    t = ik.fk(q)
    r = ik.solve((t.pos, t.quat_wxyz), q)
    assert r.converged and r.iterations == 0  # already there
    with pytest.raises(IKError, match="shape"):
        ik.solve((np.zeros(2), t.quat_wxyz), q)
    with pytest.raises(IKError, match="q_seed"):
        ik.solve(t, np.full(6, np.nan))
    with pytest.raises(IKError, match="quaternion"):
        IKTarget(np.zeros(3), np.zeros(4))


def test_ranges_are_the_tighter_of_model_and_sdk(ik):
    assert np.all(ik.q_min >= LO - 1e-12) and np.all(ik.q_max <= HI + 1e-12)


def test_seed_a_hair_outside_the_limits_is_clipped(ik):
    q = np.array([0.0, 0.5, -1.0, 0.0, 0.0, 0.0])
    target = ik.fk(q)
    seed = q.copy()
    seed[1] = -0.002  # J2 resting just below 0
    assert ik.solve(target, seed).converged


# -- task-space targets through the controller (IK once per target, then Ruckig) ---------------


def _controller(yor: YorModel, arm: str):
    from yor_host.arm.controller import ArmController
    from yor_host.arm.stiffness import StiffnessGains

    gains = StiffnessGains(np.array([20.0, 30.0, 25.0, 10.0, 10.0, 5.0]),
                           np.array([1.0, 1.5, 1.0, 0.5, 0.5, 0.3]))
    return ArmController.from_model(yor, arm, gains)


def test_controller_task_target_reached_by_the_reference(yor, ik):
    ctl = _controller(yor, ik.arm)
    q0 = np.array([0.0, 1.2, -1.0, 0.0, 0.3, 0.0])
    ctl.hold(0.0, q0, np.zeros(6))
    q_goal = np.array([0.3, 1.5, -1.2, 0.2, -0.2, 0.4])
    pos, quat = yor.ee_pose(ik.arm, q_goal)
    result = ctl.set_task_target(pos, quat)
    assert result.converged
    q = q0
    for i in range(1, 1000):
        cmd = ctl.step(i * 0.005, q, np.zeros(6))
        q = cmd.q_des  # a perfect arm: the next measurement is this reference
        if ctl.status().done:
            break
    assert ctl.status().done
    reached_pos, reached_quat = yor.ee_pose(ik.arm, q)
    assert np.linalg.norm(reached_pos - pos) <= TOL_POS
    assert quat_angle(np.asarray(reached_quat), np.asarray(quat)) <= TOL_ROT
    cmd = ctl.step(1.0e3, q, np.zeros(6))  # at the target: the drive gives exactly g(q)
    np.testing.assert_allclose(cmd.drive_torque(q, np.zeros(6)),
                               yor.gravity_torques(ik.arm, q), atol=1e-9)


def test_controller_refuses_unreachable_task_target_and_holds(yor, ik):
    from yor_host.arm.controller import Mode, UnreachableTargetError

    ctl = _controller(yor, ik.arm)
    q0 = np.array([0.0, 1.2, -1.0, 0.0, 0.3, 0.0])
    ctl.hold(0.0, q0, np.zeros(6))
    pos, quat = yor.ee_pose(ik.arm, q0)
    with pytest.raises(UnreachableTargetError, match=r"target refused: .*NOT reached") as info:
        ctl.set_task_target(np.asarray(pos) + np.array([0.0, 0.0, 2.0]), quat)
    assert info.value.result.pos_err_m > 1.0
    assert ctl.mode is Mode.HOLD
    cmd = ctl.step(0.005, q0, np.zeros(6))
    np.testing.assert_array_equal(cmd.q_des, q0)


def _just_out_of_reach(yor: YorModel, arm: str, ctl):  # type: ignore[no-untyped-def]
    """A pose pointing down, pushed outward from a reachable one until the IK stops short of
    it by 2-25 mm: (pos, quat, the residual's (position m, rotation rad))."""
    from yor_host.arm.controller import UnreachableTargetError

    q0 = np.array([0.0, 1.9, -0.9, 0.0, 0.6, 0.0])
    pos0, quat = yor.ee_pose(arm, q0)
    out = np.array([1.0, 0.0, 0.0])
    for d in np.arange(0.0, 0.5, 0.005):
        ctl.hold(0.0, q0, np.zeros(6))
        pos = np.asarray(pos0) + d * out
        try:
            ctl.solve_task_target(pos, quat)
        except UnreachableTargetError as e:
            r = e.result
            if 0.002 < r.pos_err_m < 0.025:
                return pos, np.asarray(quat), (r.pos_err_m, r.rot_err_rad)
            if r.pos_err_m >= 0.025:
                break
    pytest.fail("no pose found 2-25 mm out of reach")


def test_a_task_target_just_out_of_reach_is_taken_as_the_nearest_pose_within_its_slack(yor, ik):
    """Refused when exact (the default) or when the slack is below the residual; within the
    slack, the nearest solution found: inside the joint limits, its EE that near the target."""
    from yor_host.arm.controller import UnreachableTargetError

    ctl = _controller(yor, ik.arm)
    pos, quat, (e_pos, e_rot) = _just_out_of_reach(yor, ik.arm, ctl)
    q0 = np.array([0.0, 1.9, -0.9, 0.0, 0.6, 0.0])
    ctl.hold(0.0, q0, np.zeros(6))
    with pytest.raises(UnreachableTargetError):
        ctl.solve_task_target(pos, quat)
    with pytest.raises(UnreachableTargetError):  # the position within, the rotation not
        ctl.solve_task_target(pos, quat, slack=(e_pos + 0.01, 0.0 if e_rot > 0 else -1.0))
    with pytest.raises(UnreachableTargetError):
        ctl.solve_task_target(pos, quat, slack=(0.5 * e_pos, math.pi))
    r = ctl.solve_task_target(pos, quat, slack=(e_pos + 0.002, e_rot + 0.01))
    assert not r.converged and r.pos_err_m <= e_pos + 0.002
    assert np.all(r.q >= LO) and np.all(r.q <= HI)
    reached, _ = yor.ee_pose(ik.arm, r.q)
    assert float(np.linalg.norm(np.asarray(reached) - pos)) == pytest.approx(r.pos_err_m,
                                                                            abs=1e-6)


def test_stretched_arm_saturates_j2_feed_forward_and_the_drive_still_gives_gravity(yor):
    ctl = _controller(yor, "left")
    # A stretched pose where the model's J2 gravity exceeds the +-8 N*m field.
    rng = np.random.default_rng(3)
    for _ in range(5000):
        q = rng.uniform(LO, HI)
        if abs(yor.gravity_torques("left", q)[1]) > 9.0:
            break
    else:
        pytest.fail("no configuration with |g2| > 9 N*m found")
    cmd = ctl.hold(0.0, q, np.zeros(6))
    assert 1 in [s.joint for s in cmd.saturation]
    assert np.all(np.abs(cmd.tau_ff) <= 8.0)
    np.testing.assert_allclose(cmd.drive_torque(q, np.zeros(6)),
                               yor.gravity_torques("left", q), atol=1e-9)
