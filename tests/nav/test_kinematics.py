"""Swerve kinematics: IK/FK round trip, least squares, optimize, cosine scaling, desaturation,
discretization, zero-speed headings, non-finite rejection, and the paper's eq. 1 under its axes."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from yor_host.kinematics.se2 import SE2, KinematicsError, Twist2d, wrap_angle
from yor_host.kinematics.swerve import (
    YOR_HALF_LENGTH_M,
    YOR_HALF_WIDTH_M,
    ZERO_SPEED_TOL_MPS,
    ChassisSpeeds,
    ModulePosition,
    ModuleState,
    SwerveKinematics,
    cosine_scale,
    desaturate,
    discretize,
    optimize,
    paper_eq1_matrix,
    paper_to_rep103,
    rep103_to_paper,
)

KIN = SwerveKinematics.default()
W, L = YOR_HALF_WIDTH_M, YOR_HALF_LENGTH_M

speed = st.floats(min_value=-2.0, max_value=2.0, allow_nan=False, allow_infinity=False)
omega = st.floats(min_value=-6.0, max_value=6.0, allow_nan=False, allow_infinity=False)
angle = st.floats(min_value=-20.0, max_value=20.0, allow_nan=False, allow_infinity=False)
module_speed = st.floats(min_value=-3.0, max_value=3.0, allow_nan=False, allow_infinity=False)
chassis = st.builds(ChassisSpeeds, speed, speed, omega)
states4 = st.lists(st.builds(ModuleState, module_speed, angle), min_size=4, max_size=4)
non_finite = st.sampled_from([math.nan, math.inf, -math.inf])
# IK commands 0 to a module slower than ZERO_SPEED_TOL_MPS, so a round trip is exact only up to
# that: an error of at most 2 * tol in the stacked 8-vector, times |pinv(A)| = 1 / (2 r) ~ 2.7.
ROUND_TRIP_TOL = 1e-12 + 10 * ZERO_SPEED_TOL_MPS


def angle_diff(a: float, b: float) -> float:
    return abs(math.remainder(a - b, 2.0 * math.pi))


def close_speeds(a: ChassisSpeeds, b: ChassisSpeeds, tol: float = 1e-9) -> bool:
    return (
        abs(a.vx_mps - b.vx_mps) <= tol
        and abs(a.vy_mps - b.vy_mps) <= tol
        and abs(a.omega_radps - b.omega_radps) <= tol
    )


# -- geometry --------------------------------------------------------------------------------------


def test_default_geometry_is_yors_modules_in_order_fl_fr_rr_rl() -> None:
    assert KIN.module_positions_xy == ((L, W), (L, -W), (-L, -W), (-L, W))
    assert KIN.num_modules == 4


def test_coincident_modules_rejected() -> None:
    with pytest.raises(KinematicsError):
        SwerveKinematics(((0.1, 0.2), (0.1, 0.2), (0.1, 0.2)))
    with pytest.raises(KinematicsError):
        SwerveKinematics(((0.1, 0.2),))


# -- inverse and forward kinematics ----------------------------------------------------------------


def test_pure_translation_points_every_module_the_same_way() -> None:
    for s in KIN.to_module_states(ChassisSpeeds(0.0, 0.25, 0.0)):
        assert s.speed_mps == pytest.approx(0.25)
        assert s.angle_rad == pytest.approx(math.pi / 2)


def test_pure_rotation_is_tangent_to_the_circle_through_the_modules() -> None:
    r = math.hypot(L, W)
    states = KIN.to_module_states(ChassisSpeeds(0.0, 0.0, 1.0))
    for (x, y), s in zip(KIN.module_positions_xy, states, strict=True):
        assert s.speed_mps == pytest.approx(r)
        # CCW rotation: the velocity is the position turned by +90 deg.
        assert angle_diff(s.angle_rad, math.atan2(y, x) + math.pi / 2) < 1e-12


@given(chassis)
@example(ChassisSpeeds(0.0, 0.0, 0.0))
@example(ChassisSpeeds(0.25, 0.0, 0.0))
@example(ChassisSpeeds(0.0, 0.0, 1.0))
def test_ik_then_fk_returns_the_twist(speeds: ChassisSpeeds) -> None:
    states = KIN.to_module_states(speeds)
    assert close_speeds(KIN.to_chassis_speeds(states), speeds, tol=ROUND_TRIP_TOL)
    for s in states:
        assert s.speed_mps >= 0.0 and -math.pi < s.angle_rad <= math.pi


@given(chassis, st.lists(st.floats(-0.05, 0.05), min_size=8, max_size=8))
def test_fk_is_the_least_squares_twist(speeds: ChassisSpeeds, noise: list[float]) -> None:
    """With inconsistent (noisy) module vectors FK is the least-squares fit, as numpy's lstsq."""
    v = np.array(KIN.to_module_velocities(speeds)) + np.array(noise)
    states = [
        ModuleState(math.hypot(vx, vy), math.atan2(vy, vx))
        for vx, vy in zip(v[:4], v[4:], strict=True)
    ]
    expected, *_ = np.linalg.lstsq(np.array(KIN.matrix), v, rcond=None)
    got = KIN.to_chassis_speeds(states)
    assert np.allclose([got.vx_mps, got.vy_mps, got.omega_radps], expected, atol=1e-12)


@given(
    st.lists(
        st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)), min_size=2, max_size=6, unique=True
    ),
    chassis,
)
def test_ik_then_fk_for_any_geometry(xy: list[tuple[float, float]], speeds: ChassisSpeeds) -> None:
    xs, ys = zip(*xy, strict=True)
    if np.var(xs) + np.var(ys) < 1e-4:  # nearly coincident modules: omega ill-conditioned
        return
    kin = SwerveKinematics(xy)
    back = kin.to_chassis_speeds(kin.to_module_states(speeds))
    assert close_speeds(back, speeds, tol=1e-6)


def test_fk_of_the_wrong_number_of_states_is_an_error() -> None:
    with pytest.raises(KinematicsError) as err:
        KIN.to_chassis_speeds([ModuleState(0.0, 0.0)] * 3)
    assert err.value.field == "states"


# -- zero speed keeps the heading ------------------------------------------------------------------


@given(st.lists(angle, min_size=4, max_size=4))
def test_zero_speed_modules_keep_their_previous_heading(prev: list[float]) -> None:
    states = KIN.to_module_states(ChassisSpeeds(), prev_angles=prev)
    for s, a in zip(states, prev, strict=True):
        assert s.speed_mps == 0.0
        assert s.angle_rad == wrap_angle(a)  # the same heading, not snapped to 0


def test_zero_speed_without_previous_angles_is_zero() -> None:
    assert KIN.to_module_states(ChassisSpeeds()) == (ModuleState(0.0, 0.0),) * 4


def test_a_module_at_the_centre_of_rotation_keeps_its_heading() -> None:
    kin = SwerveKinematics(((0.0, 0.0), (0.3, 0.0), (-0.3, 0.0)))
    states = kin.to_module_states(ChassisSpeeds(0.0, 0.0, 1.0), prev_angles=(0.7, 0.0, 0.0))
    assert states[0] == ModuleState(0.0, 0.7)
    assert states[1].speed_mps == pytest.approx(0.3) and states[1].angle_rad == pytest.approx(
        math.pi / 2
    )


def test_prev_angles_must_match_the_modules() -> None:
    with pytest.raises(KinematicsError) as err:
        KIN.to_module_states(ChassisSpeeds(), prev_angles=(0.0, 0.0))
    assert err.value.field == "prev_angles"
    with pytest.raises(KinematicsError) as err:
        KIN.to_module_states(ChassisSpeeds(), prev_angles=(0.0, math.nan, 0.0, 0.0))
    assert err.value.field == "prev_angles[1]"


# -- optimize --------------------------------------------------------------------------------------


@given(st.builds(ModuleState, module_speed, angle), angle)
@example(ModuleState(1.0, math.pi / 2), 0.0)  # exactly 90 deg: no reversal
@example(ModuleState(1.0, math.pi), 0.0)  # 180 deg: reverse, no turn
@example(ModuleState(1.0, -math.pi + 1e-9), math.pi - 1e-9)  # across the wrap: no turn at all
def test_optimize_never_turns_more_than_90_deg_and_keeps_the_ground_velocity(
    desired: ModuleState, current: float
) -> None:
    out = optimize(desired, current)
    assert angle_diff(out.angle_rad, current) <= math.pi / 2 + 1e-12
    assert -math.pi < out.angle_rad <= math.pi
    assert abs(out.speed_mps) == abs(desired.speed_mps)
    assert np.allclose(out.velocity_xy(), desired.velocity_xy(), atol=1e-12)


def test_optimize_reverses_the_drive_beyond_90_deg() -> None:
    out = optimize(ModuleState(0.2, math.radians(135)), 0.0)
    assert out.speed_mps == -0.2
    assert out.angle_rad == pytest.approx(math.radians(-45))
    assert optimize(ModuleState(0.2, math.radians(80)), 0.0) == ModuleState(0.2, math.radians(80))


# -- cosine scaling --------------------------------------------------------------------------------


@given(st.builds(ModuleState, module_speed, angle), angle)
def test_cosine_scale_is_speed_times_cos_of_the_error(state: ModuleState, current: float) -> None:
    out = cosine_scale(state, current)
    assert out.angle_rad == state.angle_rad
    assert out.speed_mps == pytest.approx(
        state.speed_mps * math.cos(state.angle_rad - current), abs=1e-12
    )


@given(st.builds(ModuleState, module_speed, angle), angle)
def test_cosine_scale_after_optimize_only_slows_never_reverses(
    state: ModuleState, current: float
) -> None:
    opt = optimize(state, current)
    out = cosine_scale(opt, current)
    assert abs(out.speed_mps) <= abs(opt.speed_mps)
    assert out.speed_mps * opt.speed_mps >= 0.0 or abs(out.speed_mps) < 1e-12


def test_cosine_scale_aligned_passes_perpendicular_stops() -> None:
    assert cosine_scale(ModuleState(0.3, 1.0), 1.0) == ModuleState(0.3, 1.0)
    assert cosine_scale(ModuleState(0.3, math.pi / 2), 0.0).speed_mps == pytest.approx(0.0)
    assert cosine_scale(ModuleState(0.3, math.pi / 3), 0.0).speed_mps == pytest.approx(0.15)


# -- desaturation ----------------------------------------------------------------------------------


@given(states4, st.floats(min_value=1e-3, max_value=5.0))
@example([ModuleState(3.0, 0.0), ModuleState(-1.5, 1.0)] * 2, 0.1)
def test_desaturated_speeds_never_exceed_the_max_and_keep_ratios(
    states: list[ModuleState], v_max: float
) -> None:
    out = desaturate(states, v_max)
    assert all(abs(s.speed_mps) <= v_max for s in out)
    assert [s.angle_rad for s in out] == [s.angle_rad for s in states]
    peak = max(abs(s.speed_mps) for s in states)
    if peak <= v_max:
        assert out == tuple(states)
        return
    k = v_max / peak
    for a, b in zip(out, states, strict=True):
        assert a.speed_mps == pytest.approx(b.speed_mps * k, rel=1e-12, abs=1e-15)
        assert a.speed_mps * b.speed_mps >= 0.0


@given(chassis, st.floats(min_value=0.05, max_value=1.0))
def test_desaturating_a_twist_scales_the_twist(speeds: ChassisSpeeds, v_max: float) -> None:
    """One common factor: the desaturated states still describe the same motion, only slower."""
    states = KIN.to_module_states(speeds)
    out = desaturate(states, v_max)
    peak = max(s.speed_mps for s in states)
    k = 1.0 if peak <= v_max else v_max / peak
    back = KIN.to_chassis_speeds(out)
    expected = ChassisSpeeds(speeds.vx_mps * k, speeds.vy_mps * k, speeds.omega_radps * k)
    assert close_speeds(back, expected, tol=ROUND_TRIP_TOL)


def test_desaturate_rejects_a_bad_limit() -> None:
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(KinematicsError) as err:
            desaturate([ModuleState(1.0, 0.0)], bad)
        assert err.value.field == "max_module_speed_mps"


# -- discretization --------------------------------------------------------------------------------


def integrate_body_velocity(speeds: ChassisSpeeds, dt_s: float, steps: int = 4000) -> SE2:
    """Reference integration independent of SE2.exp: midpoint rule on the world-frame ODE."""
    x = y = th = 0.0
    h = dt_s / steps
    for _ in range(steps):
        mid = th + 0.5 * h * speeds.omega_radps
        c, s = math.cos(mid), math.sin(mid)
        x += h * (c * speeds.vx_mps - s * speeds.vy_mps)
        y += h * (s * speeds.vx_mps + c * speeds.vy_mps)
        th += h * speeds.omega_radps
    return SE2(x, y, th)


@given(chassis, st.sampled_from([0.004, 0.01, 0.02, 0.1, 0.5]))
@example(ChassisSpeeds(0.25, 0.0, 1.0), 0.02)
@example(ChassisSpeeds(0.3, -0.2, 1e-9), 0.02)  # the series branch
def test_discretized_twist_held_for_dt_reaches_the_intended_displacement(
    speeds: ChassisSpeeds, dt_s: float
) -> None:
    out = discretize(speeds, dt_s)
    assert out.omega_radps == speeds.omega_radps
    end = SE2.exp(Twist2d(out.vx_mps * dt_s, out.vy_mps * dt_s, out.omega_radps * dt_s))
    intended = SE2(speeds.vx_mps * dt_s, speeds.vy_mps * dt_s, speeds.omega_radps * dt_s)
    assert end.x == pytest.approx(intended.x, abs=1e-12)
    assert end.y == pytest.approx(intended.y, abs=1e-12)
    assert angle_diff(end.theta, intended.theta) < 1e-12


@pytest.mark.parametrize(
    ("speeds", "dt_s"),
    [
        (ChassisSpeeds(0.25, 0.0, 1.0), 0.02),
        (ChassisSpeeds(0.25, 0.1, -1.0), 0.1),
        (ChassisSpeeds(0.35, -0.2, 3.0), 0.5),
    ],
)
def test_discretize_against_numerical_integration(speeds: ChassisSpeeds, dt_s: float) -> None:
    end = integrate_body_velocity(discretize(speeds, dt_s), dt_s)
    assert end.x == pytest.approx(speeds.vx_mps * dt_s, abs=1e-7)
    assert end.y == pytest.approx(speeds.vy_mps * dt_s, abs=1e-7)
    assert end.theta == pytest.approx(speeds.omega_radps * dt_s, abs=1e-12)
    # Without discretization the base ends off to the side.
    naive = integrate_body_velocity(speeds, dt_s)
    assert math.hypot(naive.x - speeds.vx_mps * dt_s, naive.y - speeds.vy_mps * dt_s) > 1e-5


def test_discretize_leaves_pure_translation_alone_and_rejects_bad_steps() -> None:
    s = ChassisSpeeds(0.2, -0.1, 0.0)
    assert discretize(s, 0.02) is s
    assert ChassisSpeeds(0.2, 0.0, 1.0).discretize(0.02) == discretize(
        ChassisSpeeds(0.2, 0, 1), 0.02
    )
    for bad in (0.0, -0.01, math.nan, math.inf):
        with pytest.raises(KinematicsError) as err:
            discretize(s, bad)
        assert err.value.field == "dt_s"
    with pytest.raises(KinematicsError):
        discretize(ChassisSpeeds(0.1, 0.0, 10.0), 1.0)  # more than a full turn in one step


# -- non-finite input ------------------------------------------------------------------------------


@given(non_finite, st.sampled_from(["vx_mps", "vy_mps", "omega_radps"]))
def test_non_finite_chassis_speeds_rejected_naming_the_field(bad: float, field: str) -> None:
    # ChassisSpeeds is a plain value (the supervisor names a non-finite field on submit); the
    # kinematics refuse it before any module state is computed, and so does discretize.
    kwargs = {"vx_mps": 0.1, "vy_mps": 0.0, "omega_radps": 0.0, field: bad}
    speeds = ChassisSpeeds(**kwargs)
    for call in (lambda: KIN.to_module_states(speeds), lambda: discretize(speeds, 0.01)):
        with pytest.raises(KinematicsError) as err:
            call()
        assert err.value.field == f"ChassisSpeeds.{field}"
        assert field in str(err.value)


@given(non_finite)
def test_non_finite_module_values_and_angles_rejected(bad: float) -> None:
    cases: list[tuple[Callable[[], object], str]] = [
        (lambda: ModuleState(bad, 0.0), "ModuleState.speed_mps"),
        (lambda: ModuleState(0.0, bad), "ModuleState.angle_rad"),
        (lambda: ModulePosition(bad, 0.0), "ModulePosition.distance_m"),
        (lambda: ModulePosition(0.0, bad), "ModulePosition.angle_rad"),
        (lambda: Twist2d(0.0, bad, 0.0), "Twist2d.dy_m"),
        (lambda: optimize(ModuleState(1.0, 0.0), bad), "current_angle"),
        (lambda: cosine_scale(ModuleState(1.0, 0.0), bad), "current_angle"),
        (lambda: SwerveKinematics(((0.0, 0.0), (bad, 1.0))), "module_positions_xy[1].x"),
        (lambda: rep103_to_paper([0.0, bad, 0.0]), "vector[1]"),
    ]
    for make, field in cases:
        with pytest.raises(KinematicsError) as err:
            make()
        assert err.value.field == field


def test_overflow_inside_ik_is_rejected_not_sent() -> None:
    with pytest.raises(KinematicsError):
        KIN.to_module_states(ChassisSpeeds(1.5e308, 1.5e308, 0.0))


# -- the paper's eq. 1 -----------------------------------------------------------------------------

# The change of axes found in the paper (see the kinematics module docstring): lateral axis and yaw
# rate both flip; as matrices acting on a twist and on the stacked 8-vector of module velocities.
P_TWIST = np.diag([1.0, -1.0, -1.0])
P_MODULES = np.diag([1.0] * 4 + [-1.0] * 4)


def test_paper_eq1_is_our_matrix_under_the_papers_axes() -> None:
    ours = np.array(KIN.matrix)
    paper = np.array(paper_eq1_matrix(W, L))
    assert paper.shape == (8, 3)
    assert paper[:, 2].tolist() == [W, -W, -W, W, L, L, -L, -L]  # as printed in eq. 1
    assert not np.array_equal(ours, paper)  # the axes do differ
    # C_paper = P_modules @ C_ours @ P_twist^-1 (P_twist is its own inverse): exactly, bit for bit.
    assert np.array_equal(P_MODULES @ ours @ P_TWIST, paper)


def test_flipping_only_the_lateral_axis_does_not_give_the_papers_matrix() -> None:
    """The yaw sense must flip too: with y right and omega still CCW the W-column signs disagree."""
    ours = np.array(KIN.matrix)
    paper = np.array(paper_eq1_matrix(W, L))
    assert not np.array_equal(P_MODULES @ ours @ np.diag([1.0, -1.0, 1.0]), paper)


@given(chassis)
def test_paper_eq1_maps_paper_twists_like_our_ik(speeds: ChassisSpeeds) -> None:
    twist = (speeds.vx_mps, speeds.vy_mps, speeds.omega_radps)
    paper_twist = rep103_to_paper(twist)
    assert paper_to_rep103(paper_twist) == twist
    paper_modules = np.array(paper_eq1_matrix(W, L)) @ np.array(paper_twist)
    ours = KIN.to_module_velocities(speeds)
    assert np.allclose(paper_modules, rep103_to_paper(ours), atol=1e-15)
    assert np.allclose(paper_to_rep103(paper_modules.tolist()), ours, atol=1e-15)
    # The paper's steering angles theta_i = atan2(v_iy, v_ix) are ours with the sign flipped.
    for i, s in enumerate(KIN.to_module_states(speeds)):
        if s.speed_mps > 1e-6:
            theta_paper = math.atan2(paper_modules[4 + i], paper_modules[i])
            assert angle_diff(theta_paper, -s.angle_rad) < 1e-9


def test_paper_adapter_rejects_vectors_of_the_wrong_size() -> None:
    for n in (0, 1, 2, 5, 7):
        with pytest.raises(KinematicsError):
            rep103_to_paper([0.0] * n)


def test_paper_left_turn_example() -> None:
    """A CCW (left) turn in place: in the paper's axes omega < 0, and FL's v_x is -W * |omega|."""
    paper_twist = rep103_to_paper((0.0, 0.0, 1.0))
    assert paper_twist == (0.0, -0.0, -1.0)
    fl = KIN.to_module_states(ChassisSpeeds(0.0, 0.0, 1.0))[0]
    assert fl.velocity_xy()[0] == pytest.approx(-W)  # REP-103: the front-left wheel rolls rearward
    assert (np.array(paper_eq1_matrix(W, L)) @ paper_twist)[0] == pytest.approx(-W)
