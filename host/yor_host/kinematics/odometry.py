"""Wheel odometry on SE(2) from swerve module position deltas (REP-103 frame, m and rad)."""

from __future__ import annotations

from collections.abc import Sequence

from yor_host.kinematics.se2 import SE2, KinematicsError, Twist2d, finite, wrap_angle
from yor_host.kinematics.swerve import ModulePosition, SwerveKinematics


def module_deltas(
    previous: Sequence[ModulePosition], current: Sequence[ModulePosition]
) -> tuple[ModulePosition, ...]:
    """Per module: distance rolled since `previous`, along the mean of the two azimuth readings.

    The mean is taken across the shorter arc, so readings on either side of +-pi (or unwrapped
    readings that differ by whole turns) average to the right direction, not the opposite one.
    """
    if len(previous) != len(current):
        raise KinematicsError(
            f"{len(current)} module positions, expected {len(previous)}", field="module_positions"
        )
    return tuple(
        ModulePosition(
            c.distance_m - p.distance_m,
            wrap_angle(p.angle_rad + 0.5 * wrap_angle(c.angle_rad - p.angle_rad)),
        )
        for p, c in zip(previous, current, strict=True)
    )


class SwerveOdometry:
    """Integrates module position deltas into a pose on SE(2).

    Each update: deltas -> body twist (least-squares forward kinematics) -> pose *= exp(twist).
    With `gyro_yaw` the heading comes from the gyro (or SLAM) instead of the wheels: the rotation of
    the twist is the gyro's change, and the pose's heading follows the gyro reading plus an offset
    fixed at `reset` (or at the first reading, against the wheel-integrated heading).
    Not thread-safe; the caller's loop owns it.
    """

    __slots__ = ("_kinematics", "_last", "_pose", "_yaw_offset")

    def __init__(
        self,
        kinematics: SwerveKinematics,
        module_positions: Sequence[ModulePosition],
        pose: SE2 | None = None,
        gyro_yaw: float | None = None,
    ) -> None:
        self._kinematics = kinematics
        self._pose = SE2()
        self._last: tuple[ModulePosition, ...] = ()
        self._yaw_offset: float | None = None
        self.reset(SE2() if pose is None else pose, module_positions, gyro_yaw)

    @property
    def pose(self) -> SE2:
        return self._pose

    def reset(
        self,
        pose: SE2,
        module_positions: Sequence[ModulePosition] | None = None,
        gyro_yaw: float | None = None,
    ) -> None:
        """Set the pose. `module_positions` becomes the new reference (default: keep the last
        readings); `gyro_yaw` [rad] ties the gyro's zero to `pose.theta` (default: at the next
        reading)."""
        if module_positions is not None:
            if len(module_positions) != self._kinematics.num_modules:
                raise KinematicsError(
                    f"{len(module_positions)} module positions, expected "
                    f"{self._kinematics.num_modules}",
                    field="module_positions",
                )
            self._last = tuple(module_positions)
        self._pose = pose
        self._yaw_offset = (
            None if gyro_yaw is None else wrap_angle(pose.theta - finite("gyro_yaw", gyro_yaw))
        )

    def update(
        self, module_positions: Sequence[ModulePosition], gyro_yaw: float | None = None
    ) -> SE2:
        """Advance by the modules' motion since the last update; returns the new pose."""
        deltas = module_deltas(self._last, module_positions)
        twist = self._kinematics.to_twist(deltas)
        if gyro_yaw is not None:
            yaw = finite("gyro_yaw", gyro_yaw)
            if self._yaw_offset is None:
                self._yaw_offset = wrap_angle(self._pose.theta + twist.dtheta_rad - yaw)
            heading = wrap_angle(yaw + self._yaw_offset)
            twist = Twist2d(twist.dx_m, twist.dy_m, wrap_angle(heading - self._pose.theta))
        self._pose = self._pose.compose(SE2.exp(twist))
        self._last = tuple(module_positions)
        return self._pose
