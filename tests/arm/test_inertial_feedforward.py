"""The arm's inertial feed-forward: M(q) qdd_ref carried in the MIT torque field.

The model's torques against MuJoCo's own mass matrix, the stiffness law's sum and saturation,
the controller's use of its reference's acceleration, and the closed loop: an arm in MuJoCo
driven by the drive's MIT law tracks a plan closer with the feed-forward than without.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from yor_host.arm.controller import ArmController
from yor_host.arm.model import ModelError, YorModel, default_model_path
from yor_host.arm.stiffness import (
    StiffnessError,
    StiffnessGains,
    drive_torque,
    hold_command,
    stiffness_command,
)
from yor_host.config import ceilings

TFF = ceilings.PIPER_MIT_TORQUE_FF_MAX_NM
# The shipped robot.toml's arm gains.
GAINS = StiffnessGains(np.array([120.0, 150.0, 120.0, 40.0, 40.0, 25.0]),
                       np.array([3.0, 4.0, 3.0, 1.0, 1.0, 0.6]))
HOME = np.array([0.017, 1.886, -0.96, 0.99, 1.008, 0.912])  # the teleop home, pointing down


@pytest.fixture(scope="module")
def model() -> YorModel:
    return YorModel.load()


def _mass_block(model: YorModel, arm: str, q: np.ndarray) -> np.ndarray:
    """The arm's block of MuJoCo's full joint-space inertia matrix (armature included)."""
    m = model.model
    d = mujoco.MjData(m)
    idx = model.joint_indices(arm)  # type: ignore[arg-type]
    d.qpos[list(idx.qpos)] = q
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    dof = list(idx.dof)
    return full[np.ix_(dof, dof)]


@settings(max_examples=25, deadline=None)
@given(st.sampled_from(["left", "right"]),
       hnp.arrays(np.float64, 6, elements=st.floats(-0.9, 0.9)),
       hnp.arrays(np.float64, 6, elements=st.floats(-10.0, 10.0)))
def test_inertial_torques_are_the_mass_matrix_times_the_acceleration(model, arm, dq, qdd):
    lo, hi = model.joint_limits(arm)
    q = np.clip((lo + hi) / 2 + dq * (hi - lo) / 2, lo, hi)
    got = model.inertial_torques(arm, q, qdd, 0.3)
    np.testing.assert_allclose(got, _mass_block(model, arm, q) @ qdd, rtol=1e-9, atol=1e-9)


def test_inertial_torques_are_zero_at_rest_and_do_not_disturb_gravity(model):
    g0 = model.gravity_torques("left", HOME, 0.3).copy()
    np.testing.assert_array_equal(model.inertial_torques("left", HOME, np.zeros(6), 0.3),
                                  np.zeros(6))
    model.inertial_torques("left", HOME, np.full(6, 5.0), 0.3)
    np.testing.assert_array_equal(model.gravity_torques("left", HOME, 0.3), g0)


def test_one_pass_gives_the_gravity_and_the_inertial_torques_of_the_separate_calls(model):
    qdd = np.array([1.0, -2.0, 3.0, 0.5, -0.5, 1.5])
    g, inertial = model.feedforward_torques("right", HOME, qdd, 0.3)
    np.testing.assert_allclose(g, model.gravity_torques("right", HOME, 0.3), atol=1e-12)
    np.testing.assert_allclose(inertial, model.inertial_torques("right", HOME, qdd, 0.3),
                               atol=1e-12)


def test_inertial_torques_refuse_bad_input_naming_it(model):
    with pytest.raises(ModelError, match="qdd_arm must have shape"):
        model.inertial_torques("left", HOME, np.zeros(5))
    with pytest.raises(ModelError, match="qdd_arm must be finite"):
        model.inertial_torques("left", HOME, [0, 0, math.nan, 0, 0, 0])
    with pytest.raises(ModelError, match="q_arm"):
        model.inertial_torques("left", [0, 0, math.inf, 0, 0, 0], np.zeros(6))


def test_the_feed_forward_carries_gravity_plus_the_inertial_term():
    q = np.zeros(6)
    g = np.array([1.0, -2.0, 3.0, 0.1, 0.0, -0.2])
    inertial = np.array([0.5, 0.25, -1.0, 0.02, 0.01, 0.0])
    cmd = stiffness_command(q, q, q, q, g, GAINS, inertial=inertial)
    np.testing.assert_allclose(cmd.tau_ff, g + inertial)
    np.testing.assert_array_equal(cmd.gravity, g)
    np.testing.assert_array_equal(cmd.inertial, inertial)
    np.testing.assert_array_equal(cmd.q_ref, q)  # nothing saturated, no shift
    np.testing.assert_allclose(drive_torque(cmd, q, q), g + inertial)
    plain = stiffness_command(q, q, q, q, g, GAINS)
    np.testing.assert_array_equal(plain.tau_ff, g)
    np.testing.assert_array_equal(plain.inertial, np.zeros(6))


def test_the_sum_saturates_and_the_spring_carries_the_remainder():
    q = np.zeros(6)
    g = np.array([7.0, 0, 0, 0, 0, 0])
    inertial = np.array([2.0, 0, 0, 0, 0, 0])  # 9 N*m requested: beyond the 8 N*m field
    cmd = stiffness_command(q, q, q, q, g, GAINS, inertial=inertial)
    assert cmd.tau_ff[0] == TFF
    assert cmd.q_ref[0] == pytest.approx((9.0 - TFF) / GAINS.kp[0])
    [sat] = cmd.saturation
    assert (sat.joint, sat.requested, sat.sent) == (0, 9.0, TFF)
    np.testing.assert_allclose(drive_torque(cmd, q, q)[0], 9.0)


@pytest.mark.parametrize("bad", [[0, 0, math.nan, 0, 0, 0], [0.0] * 5])
def test_a_bad_inertial_term_is_refused_naming_it(bad):
    q = np.zeros(6)
    with pytest.raises(StiffnessError, match="inertial"):
        stiffness_command(q, q, q, q, q, GAINS, inertial=bad)


def test_the_controller_sends_its_references_acceleration_as_torque(model):
    c = ArmController.from_model(model, "left", GAINS)
    hold = c.hold(0.0, HOME, np.zeros(6), 0.3)
    np.testing.assert_array_equal(hold.inertial, np.zeros(6))  # a hold accelerates nothing
    c.set_joint_target(HOME + np.array([0.3, -0.2, 0.2, 0.0, 0.0, 0.0]))
    cmd = c.step(0.005, HOME, np.zeros(6), 0.3)
    _q, _qd, qdd = c.traj.state()
    assert np.abs(qdd).max() > 0.1  # the plan's first sample accelerates
    np.testing.assert_allclose(cmd.inertial, model.inertial_torques("left", HOME, qdd, 0.3))
    np.testing.assert_allclose(cmd.tau_ff, cmd.gravity + cmd.inertial)
    # One step of the 8-bit torque field is 16/255 N*m: the first tick of the plan already
    # carries a change the drive sees (the position and velocity fields do ~15 ms later).
    assert np.abs(cmd.inertial).max() > 16.0 / 255.0
    without = ArmController.from_model(model, "left", GAINS, dynamics=None)
    without.hold(0.0, HOME, np.zeros(6), 0.3)
    without.set_joint_target(HOME + np.array([0.3, -0.2, 0.2, 0.0, 0.0, 0.0]))
    np.testing.assert_array_equal(without.step(0.005, HOME, np.zeros(6), 0.3).inertial,
                                  np.zeros(6))


def _track(model: YorModel, inertia: bool) -> np.ndarray:
    """The left arm in MuJoCo (the robot's own MJCF, contacts off) driven at 500 Hz by the
    drive's MIT law with the controller's 200 Hz commands along a plan of 0.2-0.8 rad per
    joint; the largest |q - q_des| per joint over the move."""
    m = mujoco.MjModel.from_xml_path(str(default_model_path()))
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    d = mujoco.MjData(m)
    c = ArmController.from_model(model, "left", GAINS, **({} if inertia else {"dynamics": None}))
    idx = model.joint_indices("left")
    qa, da = list(idx.qpos), list(idx.dof)
    d.qpos[qa] = HOME
    c.hold(0.0, HOME, np.zeros(6), 0.0)
    target = HOME + np.array([0.6, -0.4, 0.5, 0.6, -0.5, 0.8])
    c.set_joint_target(target)
    sub = round(0.005 / m.opt.timestep)
    worst = np.zeros(6)
    for k in range(200):
        q, qd = d.qpos[qa].copy(), d.qvel[da].copy()
        cmd = c.step(0.005 * (k + 1), q, qd, 0.0)
        worst = np.maximum(worst, np.abs(q - cmd.q_des))
        for _ in range(sub):
            d.qfrc_applied[da] = drive_torque(cmd, d.qpos[qa], d.qvel[da])
            mujoco.mj_step(m, d)
    # At rest the joints' friction (frictionloss 0.3 N*m in the MJCF) over their stiffness.
    assert c.trajectory_done and np.all(np.abs(d.qpos[qa] - target) <= 0.3 / GAINS.kp)
    return worst


def test_the_feed_forward_makes_the_arm_keep_up_with_its_reference(model):
    without = _track(model, inertia=False)
    with_ff = _track(model, inertia=True)
    # The heavy proximal joint's lag is mostly its inertia over the spring: roughly halved
    # (0.033 -> 0.018 rad measured); what remains is the joints' friction over their stiffness.
    assert with_ff[0] < 0.7 * without[0]
    assert np.all(with_ff <= without + 1e-3)


def test_hold_command_is_unchanged_by_the_feed_forward():
    g = np.array([1.0, 2.0, 3.0, 0.0, 0.0, 0.0])
    cmd = hold_command(HOME, g, GAINS)
    np.testing.assert_array_equal(cmd.tau_ff, g)
    np.testing.assert_array_equal(cmd.inertial, np.zeros(6))
