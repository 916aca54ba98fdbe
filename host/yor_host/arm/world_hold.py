"""An end effector held still in the world while the base and the lift move: a step function.

At the start of a hold the EE's world pose is fixed from the world-to-base pose (the fused SLAM
pose), the base-to-lift-top transform (the lift's height) and the measured EE pose relative to
the lift top:

    world_T_ee* = world_T_base(0) . base_T_lift(h0) . lift_T_ee(0)

Each step gives the EE target relative to the lift top that keeps it there under base
translation, yaw and lift motion,

    lift_T_ee_target = (world_T_base(t) . base_T_lift(h(t)))^-1 . world_T_ee*

The SLAM pose is noisy, so YOR's paper smooths: an exponential low-pass on the translation
(tau 0.20 s) and SLERP on the orientation (tau 0.30 s), alpha = 1 - exp(-dt / tau). The paper
smooths the EE target itself, which also delays the compensation of the base's own motion: at
8 cm/s a 0.20 s low-pass lags 16 mm. Here the same filter (the same time constants and alpha)
smooths only what carries the noise: the correction from the odometry frame to the world,
``world_T_odom = world_T_base . (odom_T_base)^-1``, which a moving base leaves unchanged; the
base's motion enters through the odometry (smooth, no lag):

    world_T_base_used = smoothed(world_T_odom) . odom_T_base

Where there is no odometry (no base) pass a fixed odometry pose (the origin): the correction is
then the whole pose, smoothed as the paper's target.

With a base, the runtime follows the correction far more slowly (``ODOMETRY_ANCHORED``, 10 s):
over the tens of centimetres of a hold the wheel odometry measures the base's motion to a few
mm (measured in the simulator: 2-6 mm over 16 cm), while the SLAM pose drifts with the path
(the simulator's model: 0.01 m/sqrt(m), ~8 mm over a hold's 0.3 m; the paper quotes 50 mm for
its SLAM's accuracy), and an EE that follows the SLAM follows its drift. Measured in ``yor demo
hold``: at rest after the moves, 10-12 mm from where it was with the paper's time constants on
the correction, 1-5 mm with the slow one. The paper's smoothing still applies where there is
no odometry; a long hold still comes back to the SLAM's world over tens of seconds.

The target moves while the base and the lift do; ``twist`` gives its velocity relative to the
lift top (from the measured base velocity and lift rate), which the arm follows as a
feed-forward instead of coming to rest at each target. A point fixed in the world, at ``p`` in
the lift top's frame whose origin sits at ``r`` in the base (axes the base's), with the base's
body velocity (vx, vy) and yaw rate w and the lift rising at h':

    p' = -(vx, vy, 0) - w z x (r + p) - (0, 0, h'),    its orientation turning at -w z.

The lift top's axes are the base's (yor_host.arm.model):
base_T_lift is a translation, ``lift_top_in_base_m(travel)``.

Pure: explicit time (``step(now, ...)``), no devices; numpy.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from yor_client.poses import pose_to_pq, pq_to_pose

from yor_host.kinematics.se2 import SE2, wrap_angle

__all__ = ["ODOMETRY_ANCHORED", "HoldSmoothing", "WorldHold", "world_t_base"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class HoldSmoothing:
    """Time constants of the correction's smoothing (s; module docstring); 0 turns that part
    off. The default is the paper's (translation 0.20 s, orientation 0.30 s)."""

    tau_translation_s: float = 0.20
    tau_rotation_s: float = 0.30

    def __post_init__(self) -> None:
        for name in ("tau_translation_s", "tau_rotation_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"hold smoothing: {name} = {v!r} must be >= 0")


# The correction's time constants when the odometry carries the base's motion (module docstring).
ODOMETRY_ANCHORED = HoldSmoothing(tau_translation_s=10.0, tau_rotation_s=10.0)


def _alpha(dt: float, tau: float) -> float:
    return 1.0 if tau <= 0.0 else 1.0 - math.exp(-dt / tau)


def world_t_base(x_m: float, y_m: float, yaw_rad: float) -> FloatArray:
    """The base's planar pose as a 4x4 (the world's z up, the base on the floor)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    t = np.eye(4)
    t[:2, :2] = ((c, -s), (s, c))
    t[0, 3], t[1, 3] = x_m, y_m
    return t


class WorldHold:
    """One arm's EE held in the world (module docstring).

    ``lift_top_in_base_m(travel)``: the lift top's position in the base frame at a lift travel.
    ``start(now, base_pose, odom_pose, travel, ee_pos, ee_quat)`` fixes the world pose;
    ``step(now, base_pose, odom_pose, travel)`` returns the target ``(pos, quat_wxyz)`` relative
    to the lift top. ``base_pose``: (x, y, yaw) in the world (the map frame, the fused pose);
    ``odom_pose``: the same instant's odometry pose (any fixed frame)."""

    def __init__(self, lift_top_in_base_m: Callable[[float], npt.ArrayLike],
                 smoothing: HoldSmoothing | None = None) -> None:
        self.lift_top_in_base_m = lift_top_in_base_m
        self.smoothing = smoothing or HoldSmoothing()
        self.world_ee: FloatArray | None = None
        self._corr: tuple[float, float, float] | None = None  # world_T_odom, smoothed
        self._last: float | None = None
        self._top: tuple[float, FloatArray] | None = None  # see _lift_top

    def _lift_top(self, travel: float) -> FloatArray:
        """``lift_top_in_base_m(travel)``, kept for the last travel (a step and its twist ask
        for the same one)."""
        if self._top is None or self._top[0] != travel:
            self._top = (travel, np.asarray(self.lift_top_in_base_m(travel), dtype=np.float64))
        return self._top[1]

    def _world_t_lift(self, base_pose: tuple[float, float, float], travel: float) -> FloatArray:
        b_l = np.eye(4)
        b_l[:3, 3] = self._lift_top(travel)
        out: FloatArray = world_t_base(*base_pose) @ b_l
        return out

    @staticmethod
    def _check(base_pose: tuple[float, float, float], odom_pose: tuple[float, float, float],
               travel: float) -> None:
        for v in (*base_pose, *odom_pose, travel):
            if not math.isfinite(v):
                raise ValueError(f"world hold: base pose {base_pose} / odometry {odom_pose} / "
                                 f"lift travel {travel} not finite")

    @staticmethod
    def _correction(base_pose: tuple[float, float, float], odom_pose: tuple[float, float, float]
                    ) -> tuple[float, float, float]:
        c = SE2(*base_pose).compose(SE2(*odom_pose).inverse())
        return (c.x, c.y, c.theta)

    def start(self, now: float, base_pose: tuple[float, float, float],
              odom_pose: tuple[float, float, float], travel: float, ee_pos: npt.ArrayLike,
              ee_quat: npt.ArrayLike) -> None:
        self._check(base_pose, odom_pose, travel)
        self.world_ee = self._world_t_lift(base_pose, travel) @ pq_to_pose(ee_pos, ee_quat)
        self._corr = self._correction(base_pose, odom_pose)
        self._last = now

    @property
    def active(self) -> bool:
        return self.world_ee is not None

    def target_for(self, base_pose: tuple[float, float, float], travel: float
                   ) -> tuple[FloatArray, FloatArray]:
        """The target relative to the lift top with the base at ``base_pose`` (no smoothing)."""
        if self.world_ee is None:
            raise RuntimeError("world hold: start() first")
        return pose_to_pq(np.linalg.inv(self._world_t_lift(base_pose, travel)) @ self.world_ee)

    def step(self, now: float, base_pose: tuple[float, float, float],
             odom_pose: tuple[float, float, float], travel: float
             ) -> tuple[FloatArray, FloatArray]:
        if self._last is None or self._corr is None:
            raise RuntimeError("world hold: start() first")
        if not math.isfinite(now) or now < self._last:
            raise ValueError(f"world hold: now = {now} s is not after {self._last} s")
        self._check(base_pose, odom_pose, travel)
        dt = now - self._last
        self._last = now
        cx, cy, cth = self._correction(base_pose, odom_pose)
        sx, sy, sth = self._corr
        sm = self.smoothing
        at = _alpha(dt, sm.tau_translation_s)
        ar = _alpha(dt, sm.tau_rotation_s)  # SLERP about the vertical: the yaw's arc
        self._corr = (sx + at * (cx - sx), sy + at * (cy - sy),
                      wrap_angle(sth + ar * wrap_angle(cth - sth)))
        used = SE2(*self._corr).compose(SE2(*odom_pose))
        return self.target_for((used.x, used.y, used.theta), travel)

    def twist(self, pos: npt.ArrayLike, travel: float, base_twist: tuple[float, float, float],
              lift_rate_mps: float = 0.0) -> tuple[float, ...]:
        """The velocity of a world-fixed target at ``pos`` (m, the lift top's frame) relative to
        the lift top: (vx, vy, vz) m/s, (wx, wy, wz) rad/s in its axes (module docstring), with
        the base moving at ``base_twist`` (vx, vy m/s, yaw rate rad/s; the base's frame) and the
        lift rising at ``lift_rate_mps``."""
        vx, vy, w = base_twist
        for v in (vx, vy, w, lift_rate_mps, travel):
            if not math.isfinite(v):
                raise ValueError(f"world hold: base twist {base_twist} / lift rate "
                                 f"{lift_rate_mps} / travel {travel} not finite")
        r = self._lift_top(travel)
        p = np.asarray(pos, dtype=np.float64)
        px, py = float(p[0] + r[0]), float(p[1] + r[1])
        return (-vx + w * py, -vy - w * px, -lift_rate_mps, 0.0, 0.0, -w)

    def stop(self) -> None:
        self.world_ee = self._corr = self._last = None
