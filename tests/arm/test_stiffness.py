"""The joint stiffness law in MIT form: formula, feed-forward saturation, hold."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from yor_host.arm.stiffness import (
    REF_SHIFT_MAX_RAD,
    StiffnessError,
    StiffnessGains,
    drive_torque,
    hold_command,
    stiffness_command,
)
from yor_host.config import ceilings

GAINS = StiffnessGains(np.array([20.0, 30.0, 25.0, 10.0, 10.0, 5.0]),
                       np.array([1.0, 1.5, 1.0, 0.5, 0.5, 0.3]))
TFF = ceilings.PIPER_MIT_TORQUE_FF_MAX_NM

vec = hnp.arrays(np.float64, 6, elements=st.floats(-3.0, 3.0))
torques = hnp.arrays(np.float64, 6, elements=st.floats(-20.0, 20.0))
gains_st = st.builds(
    StiffnessGains,
    hnp.arrays(np.float64, 6, elements=st.floats(5.0, 500.0)),
    hnp.arrays(np.float64, 6, elements=st.floats(0.0, 5.0)),
)


def law(q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray, qd_ref: np.ndarray, g: np.ndarray,
        gains: StiffnessGains) -> np.ndarray:
    """tau = g(q) + Kp (q_ref - q) + Kd (qd_ref - qd)."""
    return g + gains.kp * (q_ref - q) + gains.kd * (qd_ref - qd)


@given(vec, vec, vec, vec, hnp.arrays(np.float64, 6, elements=st.floats(-TFF, TFF)), gains_st)
def test_unsaturated_command_is_the_law_in_mit_form(q, qd, q_ref, qd_ref, g, gains):
    cmd = stiffness_command(q, qd, q_ref, qd_ref, g, gains)
    assert cmd.saturation == []
    np.testing.assert_array_equal(cmd.q_ref, q_ref)
    np.testing.assert_array_equal(cmd.qd_ref, qd_ref)
    np.testing.assert_array_equal(cmd.tau_ff, g)
    np.testing.assert_array_equal(cmd.kp, gains.kp)
    np.testing.assert_array_equal(cmd.kd, gains.kd)
    np.testing.assert_allclose(drive_torque(cmd, q, qd), law(q, qd, q_ref, qd_ref, g, gains),
                               rtol=0, atol=1e-12)


@given(vec, vec, vec, vec, torques, gains_st)
def test_drive_torque_equals_the_law_even_when_saturated(q, qd, q_ref, qd_ref, g, gains):
    """The reference shift makes the drive's Kp term carry the remainder: same total torque at q
    (to rounding of the shift), as long as the shift is within its bound (kp >= 5 here: shift
    <= 12 / 5 < bound is not guaranteed, so compare against the reported unmet torque)."""
    cmd = stiffness_command(q, qd, q_ref, qd_ref, g, gains)
    assert np.all(np.abs(cmd.tau_ff) <= TFF)
    unmet = np.zeros(6)
    for s in cmd.saturation:
        unmet[s.joint] = s.unmet_nm
    np.testing.assert_allclose(drive_torque(cmd, q, qd) + unmet,
                               law(q, qd, q_ref, qd_ref, g, gains), rtol=0, atol=1e-9)
    # The drive's stiffness and damping are unchanged: the same slope in q and qd.
    dq = np.full(6, 1e-3)
    np.testing.assert_allclose(drive_torque(cmd, q, qd) - drive_torque(cmd, q + dq, qd),
                               gains.kp * dq, rtol=1e-9, atol=1e-9)


def test_saturation_above_8_nm_is_reported_and_kp_carries_the_remainder():
    q = np.array([0.0, 1.2, -0.4, 0.0, 0.3, 0.0])
    g = np.array([0.5, 11.0, -9.5, 0.1, 0.2, 0.0])  # J2, J3 beyond +-8 N*m
    cmd = stiffness_command(q, np.zeros(6), q, np.zeros(6), g, GAINS)
    assert [s.joint for s in cmd.saturation] == [1, 2]
    s2, s3 = cmd.saturation
    assert (s2.requested, s2.sent) == (11.0, 8.0)
    assert (s3.requested, s3.sent) == (-9.5, -8.0)
    assert s2.ref_shift_rad == pytest.approx(3.0 / 30.0)
    assert s3.ref_shift_rad == pytest.approx(-1.5 / 25.0)
    assert s2.unmet_nm == 0.0 and s3.unmet_nm == 0.0
    np.testing.assert_array_equal(cmd.tau_ff, [0.5, 8.0, -8.0, 0.1, 0.2, 0.0])
    np.testing.assert_array_equal(cmd.q_des, q)  # the law's own reference, before the shift
    # At the measured q (reference = q, at rest) the drive produces exactly g.
    np.testing.assert_allclose(drive_torque(cmd, q, np.zeros(6)), g, rtol=0, atol=1e-12)
    assert "joint 2" in str(s2) and "saturated" in str(s2)


def test_exactly_at_the_field_limit_is_not_saturated():
    g = np.array([8.0, -8.0, 0, 0, 0, 0])
    cmd = stiffness_command(np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), g, GAINS)
    assert cmd.saturation == []


def test_shift_is_bounded_and_the_unmet_torque_reported():
    gains = StiffnessGains(np.array([20.0, 2.0, 25.0, 10.0, 10.0, 5.0]), GAINS.kd)
    g = np.array([0.0, 11.0, 0.0, 0.0, 0.0, 0.0])  # remainder 3 N*m / kp 2 = 1.5 rad > bound
    cmd = stiffness_command(np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), g, gains)
    (s,) = cmd.saturation
    assert s.ref_shift_rad == REF_SHIFT_MAX_RAD
    assert s.unmet_nm == pytest.approx(3.0 - 2.0 * REF_SHIFT_MAX_RAD)
    assert "unmet" in str(s)


def test_zero_stiffness_joint_cannot_carry_a_remainder():
    gains = StiffnessGains(np.array([20.0, 0.0, 25.0, 10.0, 10.0, 5.0]), GAINS.kd)
    g = np.array([0.0, 10.0, 0.0, 0.0, 0.0, 0.0])
    (s,) = stiffness_command(np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), g,
                             gains).saturation
    assert s.ref_shift_rad == 0.0 and s.unmet_nm == pytest.approx(2.0)


@given(vec, torques, gains_st)
def test_hold_is_gravity_plus_stiffness_around_q_now(q_now, g, gains):
    cmd = hold_command(q_now, g, gains)
    np.testing.assert_array_equal(cmd.qd_ref, np.zeros(6))
    np.testing.assert_array_equal(cmd.q_des, q_now)
    np.testing.assert_array_equal(cmd.kp, gains.kp)
    assert np.all(cmd.kp > 0)  # never a limp arm
    unmet = np.zeros(6)
    for s in cmd.saturation:
        unmet[s.joint] = s.unmet_nm
    # Pushed away from q_now by dq with velocity v: the drive pulls back like the law says.
    dq = np.linspace(-0.05, 0.05, 6)
    v = np.linspace(0.2, -0.2, 6)
    np.testing.assert_allclose(drive_torque(cmd, q_now + dq, v) + unmet,
                               g - gains.kp * dq - gains.kd * v, rtol=0, atol=1e-9)


def test_hold_is_never_zero_torque_under_gravity():
    g = np.array([0.0, 5.0, -2.0, 0.0, 0.1, 0.0])
    cmd = hold_command(np.array([0.0, 1.0, -1.0, 0.0, 0.0, 0.0]), g, GAINS)
    np.testing.assert_array_equal(cmd.tau_ff, g)


def test_bad_inputs_are_refused_with_the_field_named():
    z = np.zeros(6)
    with pytest.raises(StiffnessError, match=r"q\[2\]"):
        stiffness_command(np.array([0, 0, np.nan, 0, 0, 0]), z, z, z, z, GAINS)
    with pytest.raises(StiffnessError, match="gravity must have shape"):
        stiffness_command(z, z, z, z, np.zeros(5), GAINS)
    with pytest.raises(StiffnessError, match="tau_ff_max"):
        stiffness_command(z, z, z, z, z, GAINS, tau_ff_max=9.0)
    with pytest.raises(StiffnessError, match=r"kp\[0\]"):
        StiffnessGains(np.array([600.0, 1, 1, 1, 1, 1]), z)
    with pytest.raises(StiffnessError, match=r"kd\[1\]"):
        StiffnessGains(z, np.array([0.0, -1, 0, 0, 0, 0]))


def test_command_arrays_are_read_only():
    cmd = hold_command(np.zeros(6), np.zeros(6), GAINS)
    with pytest.raises(ValueError):
        cmd.q_ref[0] = 1.0
    with pytest.raises(ValueError):
        GAINS.kp[0] = 1.0


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("which", ["q", "qd", "q_ref", "qd_ref", "gravity"])
def test_every_non_finite_input_is_refused_by_name(which, bad):
    vals = {n: np.zeros(6) for n in ("q", "qd", "q_ref", "qd_ref", "gravity")}
    vals[which] = vals[which].copy()
    vals[which][4] = bad
    with pytest.raises(StiffnessError, match=rf"{which}\[4\]"):
        stiffness_command(vals["q"], vals["qd"], vals["q_ref"], vals["qd_ref"], vals["gravity"],
                          GAINS)


def test_hold_refuses_a_non_finite_pose_or_gravity_by_name():
    with pytest.raises(StiffnessError, match=r"q_now\[1\]"):
        hold_command(np.array([0, np.nan, 0, 0, 0, 0]), np.zeros(6), GAINS)
    with pytest.raises(StiffnessError, match=r"gravity\[0\]"):
        hold_command(np.zeros(6), np.array([np.inf, 0, 0, 0, 0, 0]), GAINS)


def test_command_arrays_are_read_only_and_do_not_alias_the_inputs():
    q, g = np.full(6, 0.1), np.array([0.0, 9.0, 0.0, 0.0, 0.0, 0.0])
    cmd = stiffness_command(q, np.zeros(6), q, np.zeros(6), g, GAINS)
    for a in (cmd.q_ref, cmd.qd_ref, cmd.tau_ff, cmd.q_des, cmd.gravity):
        assert not a.flags.writeable
    q[:] = 5.0
    g[:] = 0.0
    assert cmd.q_des[0] == 0.1 and cmd.gravity[1] == 9.0 and cmd.tau_ff[1] == TFF
