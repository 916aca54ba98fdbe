"""SE(2) algebra and swerve odometry: straight line, rotation, circles, angle wrap, gyro."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from yor_host.kinematics.odometry import SwerveOdometry, module_deltas
from yor_host.kinematics.se2 import SE2, KinematicsError, Twist2d
from yor_host.kinematics.swerve import ChassisSpeeds, ModulePosition, SwerveKinematics

KIN = SwerveKinematics.default()

coord = st.floats(min_value=-10.0, max_value=10.0, allow_nan=False, allow_infinity=False)
heading = st.floats(min_value=-math.pi, max_value=math.pi, allow_nan=False, allow_infinity=False)
poses = st.builds(SE2, coord, coord, heading)
twists = st.builds(Twist2d, coord, coord, st.floats(min_value=-3.1, max_value=3.1))


def close(a: SE2, b: SE2, tol: float = 1e-9) -> bool:
    return (
        abs(a.x - b.x) <= tol
        and abs(a.y - b.y) <= tol
        and abs(math.remainder(a.theta - b.theta, 2 * math.pi)) <= tol
    )


# -- SE(2) -----------------------------------------------------------------------------------------


@given(poses, poses, poses)
def test_compose_is_associative_and_inverse_cancels(a: SE2, b: SE2, c: SE2) -> None:
    assert close((a @ b) @ c, a @ (b @ c), tol=1e-8)
    assert close(a @ a.inverse(), SE2())
    assert close(a.inverse() @ a, SE2())
    assert close(b.relative_to(a), a.inverse() @ b)


@given(twists)
def test_log_inverts_exp(t: Twist2d) -> None:
    back = SE2.exp(t).log()
    assert back.dx_m == pytest.approx(t.dx_m, abs=1e-9)
    assert back.dy_m == pytest.approx(t.dy_m, abs=1e-9)
    assert back.dtheta_rad == pytest.approx(t.dtheta_rad, abs=1e-12)


@given(poses)
def test_exp_inverts_log(p: SE2) -> None:
    if abs(p.theta) > math.pi - 1e-6:  # log is singular-free but ill-conditioned at a half turn
        return
    assert close(SE2.exp(p.log()), p)


def test_exp_of_a_quarter_arc() -> None:
    # Driving forward 1 m/s while turning left pi/2 rad/s for 1 s: a quarter circle of radius 2/pi.
    r = 2.0 / math.pi
    assert close(SE2.exp(Twist2d(1.0, 0.0, math.pi / 2)), SE2(r, r, math.pi / 2), tol=1e-15)


def test_heading_is_wrapped_and_non_finite_rejected() -> None:
    assert SE2(0.0, 0.0, 3 * math.pi).theta == pytest.approx(math.pi)
    assert SE2(0.0, 0.0, -math.pi).theta == math.pi
    with pytest.raises(KinematicsError) as err:
        SE2(math.nan, 0.0, 0.0)
    assert err.value.field == "SE2.x"


# -- odometry helpers ------------------------------------------------------------------------------


def module_positions_after(
    speeds: ChassisSpeeds, t_s: float, start: tuple[ModulePosition, ...] | None = None
) -> tuple[ModulePosition, ...]:
    """Module readings after holding `speeds` for t_s: module i rolls |v_i| t at a fixed angle."""
    states = KIN.to_module_states(speeds)
    base = start or tuple(ModulePosition(0.0, s.angle_rad) for s in states)
    return tuple(
        ModulePosition(b.distance_m + s.speed_mps * t_s, s.angle_rad)
        for b, s in zip(base, states, strict=True)
    )


def drive(odo: SwerveOdometry, speeds: ChassisSpeeds, dt_s: float, steps: int) -> SE2:
    last = module_positions_after(speeds, 0.0)
    odo.reset(odo.pose, last)
    for _ in range(steps):
        last = module_positions_after(speeds, dt_s, last)
        odo.update(last)
    return odo.pose


def fresh() -> SwerveOdometry:
    return SwerveOdometry(KIN, [ModulePosition(0.0, 0.0)] * 4)


# -- odometry --------------------------------------------------------------------------------------


def test_straight_line() -> None:
    odo = fresh()
    for k in range(1, 101):
        odo.update([ModulePosition(0.01 * k, 0.0)] * 4)
    assert close(odo.pose, SE2(1.0, 0.0, 0.0), tol=1e-12)


def test_straight_line_sideways_from_a_rotated_start() -> None:
    odo = SwerveOdometry(KIN, [ModulePosition(0.0, math.pi / 2)] * 4, pose=SE2(1.0, 2.0, math.pi))
    odo.update([ModulePosition(0.5, math.pi / 2)] * 4)  # 0.5 m to the robot's left = world -y
    assert close(odo.pose, SE2(1.0, 1.5, math.pi), tol=1e-12)


def test_pure_rotation_in_place_through_the_wrap() -> None:
    odo = fresh()
    # 1 rad/s for 5 s at 50 Hz: heading passes +pi, position stays at the origin.
    pose = drive(odo, ChassisSpeeds(0.0, 0.0, 1.0), 0.02, 250)
    assert close(pose, SE2(0.0, 0.0, 5.0), tol=1e-9)


@pytest.mark.parametrize("radius_m", [0.5, 1.0, 3.0])
def test_circle_of_known_radius_heading_tangent(radius_m: float) -> None:
    """Forward at v with omega = v / R: after half the circle the base is 2R to the left, facing
    back; after the whole circle it is back home. Exact, because each module's path is an arc along
    a fixed body direction, which the SE(2) exponential integrates without error."""
    v = 0.25
    speeds = ChassisSpeeds(v, 0.0, v / radius_m)
    period = 2 * math.pi * radius_m / v
    steps = 500
    odo = fresh()
    half = drive(odo, speeds, period / (2 * steps), steps)
    assert close(half, SE2(0.0, 2 * radius_m, math.pi), tol=1e-9)
    full = drive(odo, speeds, period / (2 * steps), steps)
    assert close(full, SE2(), tol=1e-9)


def test_circle_strafing_with_fixed_heading() -> None:
    """Translate around a circle of radius R while the heading stays 0: the module angles sweep the
    whole range (through +-pi), each update sees a small change of angle."""
    radius, steps = 1.0, 720
    odo = fresh()
    positions = [ModulePosition(0.0, math.pi / 2)] * 4
    odo.reset(SE2(), positions)
    dist = 0.0
    for k in range(1, steps + 1):
        phi = 2 * math.pi * k / steps  # position angle on the circle; velocity angle = phi + pi/2
        dist += 2 * math.pi * radius / steps
        heading = math.remainder(phi + math.pi / 2, 2 * math.pi)
        odo.update([ModulePosition(dist, heading)] * 4)
        if k == steps // 2:
            # The start is at angle 0 seen from the centre (-R, 0): halfway is (-2R, 0).
            assert close(odo.pose, SE2(-2 * radius, 0.0, 0.0), tol=1e-4)
    assert close(odo.pose, SE2(), tol=1e-4)


def test_module_angle_wrap_averages_across_pi() -> None:
    """Driving backwards with readings either side of +-pi (and one unwrapped by a whole turn):
    the mean direction is pi, so the base moves -x; a naive mean (0) would send it +x."""
    eps = 1e-3
    prev = [ModulePosition(0.0, math.pi - eps)] * 3 + [
        ModulePosition(0.0, math.pi - eps + 4 * math.pi)
    ]
    cur = [ModulePosition(0.1, -math.pi + eps)] * 4
    for d in module_deltas(prev, cur):
        assert abs(abs(d.angle_rad) - math.pi) < 1e-12 and d.distance_m == pytest.approx(0.1)
    odo = SwerveOdometry(KIN, prev)
    odo.update(cur)
    assert close(odo.pose, SE2(-0.1, 0.0, 0.0), tol=1e-9)


def test_gyro_yaw_replaces_the_wheel_heading() -> None:
    odo = SwerveOdometry(KIN, [ModulePosition(0.0, 0.0)] * 4, gyro_yaw=10.0)
    # The wheels say "straight", the gyro says the base turned 0.2 rad left (its zero is arbitrary).
    odo.update([ModulePosition(0.3, 0.0)] * 4, gyro_yaw=10.2)
    expected = SE2.exp(Twist2d(0.3, 0.0, 0.2))
    assert close(odo.pose, expected, tol=1e-12)
    # Later readings keep the same offset (here the gyro has wrapped by a whole turn).
    odo.update([ModulePosition(0.3, 0.0)] * 4, gyro_yaw=10.0 + 2 * math.pi)
    assert odo.pose.theta == pytest.approx(0.0, abs=1e-12)


def test_first_gyro_reading_aligns_to_the_odometry_heading() -> None:
    odo = SwerveOdometry(KIN, [ModulePosition(0.0, 0.0)] * 4, pose=SE2(0.0, 0.0, 1.0))
    odo.update([ModulePosition(0.1, 0.0)] * 4, gyro_yaw=-2.0)
    assert close(odo.pose, SE2(0.1 * math.cos(1.0), 0.1 * math.sin(1.0), 1.0), tol=1e-12)
    odo.update([ModulePosition(0.1, 0.0)] * 4, gyro_yaw=-1.5)
    assert odo.pose.theta == pytest.approx(1.5)


def test_reset_sets_the_pose_and_keeps_or_replaces_the_reference() -> None:
    odo = fresh()
    odo.update([ModulePosition(1.0, 0.0)] * 4)
    odo.reset(SE2(5.0, 5.0, 0.0))
    odo.update([ModulePosition(1.5, 0.0)] * 4)  # 0.5 m past the last reading
    assert close(odo.pose, SE2(5.5, 5.0, 0.0), tol=1e-12)
    odo.reset(SE2(), [ModulePosition(100.0, 0.0)] * 4)  # encoders re-zeroed elsewhere
    odo.update([ModulePosition(100.2, 0.0)] * 4)
    assert close(odo.pose, SE2(0.2, 0.0, 0.0), tol=1e-12)


def test_wrong_module_count_and_non_finite_gyro_rejected() -> None:
    odo = fresh()
    with pytest.raises(KinematicsError):
        odo.update([ModulePosition(0.0, 0.0)] * 3)
    with pytest.raises(KinematicsError) as err:
        odo.update([ModulePosition(0.0, 0.0)] * 4, gyro_yaw=math.inf)
    assert err.value.field == "gyro_yaw"
    assert odo.pose == SE2()


@given(st.floats(-0.35, 0.35), st.floats(-0.35, 0.35), st.floats(-1.0, 1.0), st.integers(1, 50))
def test_constant_twist_integrates_to_its_exponential(
    vx: float, vy: float, w: float, steps: int
) -> None:
    """Any constant twist held for 1 s, in any number of updates, ends at exp(twist)."""
    speeds = ChassisSpeeds(vx, vy, w)
    odo = fresh()
    pose = drive(odo, speeds, 1.0 / steps, steps)
    # 1e-8: the helper's IK commands 0 below ZERO_SPEED_TOL_MPS (1e-9 m/s), a 1e-8 rad/s effect.
    assert close(pose, SE2.exp(Twist2d(vx, vy, w)), tol=1e-8)
