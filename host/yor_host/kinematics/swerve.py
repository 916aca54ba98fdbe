"""Swerve-drive kinematics in the REP-103 base frame, with an explicit adapter to the paper's eq. 1.

Frame: x forward, y left, yaw counter-clockwise seen from above (REP-103), origin at the base's
geometric centre. Units: m, m/s, rad, rad/s. Module order FL, FR, RR, RL.

A control tick is four separate, testable steps (WPILib-style)::

    speeds = discretize(speeds, dt_s)                      # twist correction for the held step
    states = kin.to_module_states(speeds, prev_angles)     # inverse kinematics
    states = desaturate(states, max_module_speed_mps)      # keep every wheel reachable
    states = [optimize(s, a) for s, a in zip(states, measured_angles)]  # shortest turn
    (optionally cosine_scale(s, a) on each, once the azimuth error is known)

The paper's axes (found by reading its eq. 1, Sec. "Kinematics and Control"): its matrix

    [1 0  W]        rows 1-4: v_x of FL, FR, RR, RL
    [1 0 -W]        rows 5-8: v_y of FL, FR, RR, RL
    [1 0 -W]        twist v_b = [v_x, v_y, omega]
    [1 0  W]
    [0 1  L]
    [0 1  L]
    [0 1 -L]
    [0 1 -L]

is the rigid-body map v_i = v + omega x r_i written in a frame with x forward and y to the
**right** (FL sits at (+L, -W), FR at (+L, +W)), with omega positive turning from +x towards +y,
i.e. **clockwise** seen from above (the x-forward, y-right, z-down convention). In REP-103 the same
matrix has -W where the paper has +W in the v_x rows; the v_y rows agree. So the change of axes
between the paper and REP-103 flips the lateral axis *and* the sign of the yaw rate: twists map by
diag(1, -1, -1), stacked module vectors by diag(1, 1, 1, 1, -1, -1, -1, -1), and module angles
(atan2(v_y, v_x), the paper's steering angles) change sign. Flipping the lateral axis alone, with
omega kept counter-clockwise, does *not* reproduce the paper's matrix (tests/nav/test_kinematics.py
shows both). The function names say which axes a value is in: `paper_*` vs everything else.

Forward kinematics is least squares over all modules, in closed form (the 3x3 normal equations are
inverted once per geometry), so no numpy is needed on the robot; the tests cross-check it against
numpy.linalg.lstsq.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

from yor_host.kinematics.se2 import (
    KinematicsError,
    Twist2d,
    finite,
    log_coefficient,
    wrap_angle,
)

# -- YOR's geometry (paper, Sec. "Kinematics and Control": "half-width W=0.152 m and half-length
# L=0.106 m"); mechanical facts of the frame, not tunables.
YOR_HALF_WIDTH_M: Final[float] = 0.152
YOR_HALF_LENGTH_M: Final[float] = 0.106
MODULE_NAMES: Final[tuple[str, ...]] = ("FL", "FR", "RR", "RL")

# A module slower than this has no defined heading: it keeps its previous angle and gets speed 0
# (1 nm/s: far below anything the drive can resolve, far above atan2's noise on rounding residue).
ZERO_SPEED_TOL_MPS: Final[float] = 1e-9

_TAU: Final[float] = 2.0 * math.pi
_HALF_PI: Final[float] = 0.5 * math.pi


# -- value types -----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ChassisSpeeds:
    """Base twist rate, REP-103 base frame: vx [m/s] forward, vy [m/s] left, omega [rad/s] CCW.

    The base's one velocity type: the command every source sends the supervisor, what the
    supervisor's limits return, and what the swerve driver turns into module states. A plain value:
    whoever consumes it checks it (the supervisor names the non-finite field and refuses it; the
    kinematics raise :class:`KinematicsError`).
    """

    vx_mps: float = 0.0
    vy_mps: float = 0.0
    omega_radps: float = 0.0

    def require_finite(self) -> None:
        """KinematicsError naming the first non-finite field (the kinematics refuse those)."""
        finite("ChassisSpeeds.vx_mps", self.vx_mps)
        finite("ChassisSpeeds.vy_mps", self.vy_mps)
        finite("ChassisSpeeds.omega_radps", self.omega_radps)

    def discretize(self, dt_s: float) -> ChassisSpeeds:
        """See `discretize`."""
        return discretize(self, dt_s)


@dataclass(frozen=True, slots=True)
class ModuleState:
    """One module's setpoint or measurement: wheel ground speed [m/s] (signed) and azimuth [rad].

    The azimuth is the wheel's rolling direction in the base frame, 0 = forward, CCW positive.
    """

    speed_mps: float
    angle_rad: float

    def __post_init__(self) -> None:
        finite("ModuleState.speed_mps", self.speed_mps)
        finite("ModuleState.angle_rad", self.angle_rad)

    def velocity_xy(self) -> tuple[float, float]:
        """The wheel's ground velocity vector (vx, vy) [m/s] in the base frame."""
        speed, angle = self.speed_mps, self.angle_rad
        return (speed * math.cos(angle), speed * math.sin(angle))


@dataclass(frozen=True, slots=True)
class ModulePosition:
    """One module's odometry reading: distance rolled [m] (signed, cumulative) and azimuth [rad].

    Also used for a *delta*: distance rolled since the last update and the azimuth it rolled along.
    """

    distance_m: float
    angle_rad: float

    def __post_init__(self) -> None:
        finite("ModulePosition.distance_m", self.distance_m)
        finite("ModulePosition.angle_rad", self.angle_rad)



# -- the kinematics --------------------------------------------------------------------------------


class SwerveKinematics:
    """Inverse and forward kinematics of N >= 2 steerable wheels at fixed base-frame positions.

    `module_positions_xy`: each module's contact point (x, y) [m] in the REP-103 base frame, in
    module order. Immutable once built.
    """

    __slots__ = ("_inv", "_n", "_xs", "_ys")

    def __init__(self, module_positions_xy: Sequence[tuple[float, float]]) -> None:
        n = len(module_positions_xy)
        if n < 2:
            raise KinematicsError(f"need at least 2 modules, got {n}", field="module_positions_xy")
        xs: list[float] = []
        ys: list[float] = []
        for i, (x, y) in enumerate(module_positions_xy):
            xs.append(float(finite(f"module_positions_xy[{i}].x", x)))
            ys.append(float(finite(f"module_positions_xy[{i}].y", y)))
        # Normal equations A^T A of the stacked IK matrix A (rows (1, 0, -y_i), then (0, 1, x_i)).
        sx, sy = sum(xs), sum(ys)
        sr2 = sum(x * x + y * y for x, y in zip(xs, ys, strict=True))
        m = ((float(n), 0.0, -sy), (0.0, float(n), sx), (-sy, sx, sr2))
        # det = n * (n * sr2 - sx^2 - sy^2) = n^3 * (spread of the positions about their centroid).
        spread = sr2 / n - (sx / n) ** 2 - (sy / n) ** 2
        if not spread > 1e-12:  # all modules (within 1 um) at one point: omega is unobservable
            raise KinematicsError(
                "module positions coincide: forward kinematics has no unique solution",
                field="module_positions_xy",
            )
        self._n = n
        self._xs = tuple(xs)
        self._ys = tuple(ys)
        self._inv = _inverse3(m)

    @classmethod
    def default(cls) -> SwerveKinematics:
        """YOR's base: FL=(+L,+W), FR=(+L,-W), RR=(-L,-W), RL=(-L,+W), W=0.152 m, L=0.106 m."""
        w, length = YOR_HALF_WIDTH_M, YOR_HALF_LENGTH_M
        return cls(((length, w), (length, -w), (-length, -w), (-length, w)))

    @property
    def num_modules(self) -> int:
        return self._n

    @property
    def module_positions_xy(self) -> tuple[tuple[float, float], ...]:
        return tuple(zip(self._xs, self._ys, strict=True))

    @property
    def matrix(self) -> tuple[tuple[float, float, float], ...]:
        """The IK matrix, shape (2N, 3), stacked like the paper: rows v_x1..v_xN, v_y1..v_yN."""
        rows_x = tuple((1.0, 0.0, -y) for y in self._ys)
        rows_y = tuple((0.0, 1.0, x) for x in self._xs)
        return rows_x + rows_y

    def to_module_velocities(self, speeds: ChassisSpeeds) -> tuple[float, ...]:
        """`matrix @ [vx, vy, omega]`: the stacked module velocities (v_x1..v_xN, v_y1..v_yN)."""
        vx, vy, w = speeds.vx_mps, speeds.vy_mps, speeds.omega_radps
        return tuple(vx - w * y for y in self._ys) + tuple(vy + w * x for x in self._xs)

    def to_module_states(
        self, speeds: ChassisSpeeds, prev_angles: Sequence[float] | None = None
    ) -> tuple[ModuleState, ...]:
        """Inverse kinematics: each module's speed and azimuth for the chassis twist `speeds`.

        A module that would not move (|v| <= ZERO_SPEED_TOL_MPS; every module when `speeds` is zero)
        gets speed 0 and keeps `prev_angles[i]` (wrapped), so stopping never snaps the wheels to 0;
        without `prev_angles` it gets 0. Angles are in (-pi, pi]; speeds are >= 0.
        """
        speeds.require_finite()
        n = self._n
        if prev_angles is not None:
            if len(prev_angles) != n:
                raise KinematicsError(
                    f"prev_angles has {len(prev_angles)} entries, expected {n}", field="prev_angles"
                )
            for i, a in enumerate(prev_angles):
                finite(f"prev_angles[{i}]", a)
        vx, vy, w = speeds.vx_mps, speeds.vy_mps, speeds.omega_radps
        xs, ys = self._xs, self._ys
        out: list[ModuleState] = []
        for i in range(n):
            mvx = vx - w * ys[i]
            mvy = vy + w * xs[i]
            speed = math.hypot(mvx, mvy)
            if speed <= ZERO_SPEED_TOL_MPS:
                angle = 0.0 if prev_angles is None else wrap_angle(prev_angles[i])
                out.append(ModuleState(0.0, angle))
            else:
                angle = math.atan2(mvy, mvx)  # [-pi, pi]; -pi only for a signed zero
                out.append(ModuleState(speed, math.pi if angle <= -math.pi else angle))
        return tuple(out)

    def _solve(self, vxs: Sequence[float], vys: Sequence[float]) -> tuple[float, float, float]:
        """Least-squares (vx, vy, omega) from per-module vectors: (A^T A)^-1 A^T v."""
        b0 = math.fsum(vxs)
        b1 = math.fsum(vys)
        b2 = math.fsum(x * v for x, v in zip(self._xs, vys, strict=True)) - math.fsum(
            y * v for y, v in zip(self._ys, vxs, strict=True)
        )
        (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = self._inv
        return (
            a00 * b0 + a01 * b1 + a02 * b2,
            a10 * b0 + a11 * b1 + a12 * b2,
            a20 * b0 + a21 * b1 + a22 * b2,
        )

    def _check_count(self, field: str, count: int) -> None:
        if count != self._n:
            raise KinematicsError(f"{field} has {count} entries, expected {self._n}", field=field)

    def to_chassis_speeds(self, states: Sequence[ModuleState]) -> ChassisSpeeds:
        """Forward kinematics: the twist that best explains the module states (least squares)."""
        self._check_count("states", len(states))
        vels = [s.velocity_xy() for s in states]
        vx, vy, w = self._solve([v[0] for v in vels], [v[1] for v in vels])
        return ChassisSpeeds(vx, vy, w)

    def to_twist(self, module_deltas: Sequence[ModulePosition]) -> Twist2d:
        """Forward kinematics of displacements (least squares): the body twist that best explains
        each module rolling `distance_m` along `angle_rad`. Exact for a constant twist over the
        interval (each module then rolls along a fixed body-frame direction)."""
        self._check_count("module_deltas", len(module_deltas))
        dxs = [d.distance_m * math.cos(d.angle_rad) for d in module_deltas]
        dys = [d.distance_m * math.sin(d.angle_rad) for d in module_deltas]
        dx, dy, dtheta = self._solve(dxs, dys)
        return Twist2d(dx, dy, dtheta)


def _inverse3(m: tuple[tuple[float, float, float], ...]) -> tuple[tuple[float, float, float], ...]:
    (a, b, c), (d, e, f), (g, h, k) = m
    c00, c01, c02 = e * k - f * h, -(d * k - f * g), d * h - e * g
    det = a * c00 + b * c01 + c * c02
    inv_det = 1.0 / det
    return (
        (c00 * inv_det, -(b * k - c * h) * inv_det, (b * f - c * e) * inv_det),
        (c01 * inv_det, (a * k - c * g) * inv_det, -(a * f - c * d) * inv_det),
        (c02 * inv_det, -(a * h - b * g) * inv_det, (a * e - b * d) * inv_det),
    )


# -- per-module steps ------------------------------------------------------------------------------


def optimize(desired: ModuleState, current_angle: float) -> ModuleState:
    """Shortest turn: if reaching `desired.angle_rad` from `current_angle` [rad] takes more than
    90 deg, reverse the drive and aim at the opposite angle (paper: v <- -v, theta <- theta + pi).
    The ground velocity vector is unchanged; the result's angle is wrapped to (-pi, pi]."""
    finite("current_angle", current_angle)
    if abs(wrap_angle(desired.angle_rad - current_angle)) > _HALF_PI:
        return ModuleState(-desired.speed_mps, wrap_angle(desired.angle_rad + math.pi))
    return ModuleState(desired.speed_mps, wrap_angle(desired.angle_rad))


def cosine_scale(state: ModuleState, current_angle: float) -> ModuleState:
    """Scale the speed by cos(angle error) so a module still turning does not drive off-direction.

    Apply after `optimize`: the error is then at most 90 deg and the factor in [0, 1] (never a
    reversal). The angle setpoint is unchanged.
    """
    finite("current_angle", current_angle)
    return ModuleState(state.speed_mps * math.cos(state.angle_rad - current_angle), state.angle_rad)


def desaturate(
    states: Sequence[ModuleState], max_module_speed_mps: float
) -> tuple[ModuleState, ...]:
    """Scale every module's speed by one factor so none exceeds `max_module_speed_mps` [m/s].

    Ratios between modules (hence the twist's direction and centre of rotation) are preserved;
    angles are unchanged; states already within the limit are returned as they are.
    """
    finite("max_module_speed_mps", max_module_speed_mps)
    if not max_module_speed_mps > 0.0:
        raise KinematicsError(
            f"max_module_speed_mps = {max_module_speed_mps!r} must be > 0",
            field="max_module_speed_mps",
        )
    peak = max((abs(s.speed_mps) for s in states), default=0.0)
    if peak <= max_module_speed_mps:
        return tuple(states)
    scale = max_module_speed_mps / peak
    lim = max_module_speed_mps
    # The clamp only removes the last-ulp overshoot of peak * (lim / peak), so no ratio moves.
    return tuple(ModuleState(min(lim, max(-lim, s.speed_mps * scale)), s.angle_rad) for s in states)


def discretize(speeds: ChassisSpeeds, dt_s: float) -> ChassisSpeeds:
    """The twist rate that, held constant in the body frame for `dt_s`, ends at the displacement
    (vx*dt, vy*dt, omega*dt) — where the naive "translate, then rotate" reading of `speeds` would
    put the base. Without it a base translating while it spins drifts sideways (WPILib's
    `ChassisSpeeds.discretize`). omega is unchanged; a pure translation is returned unchanged.

    Valid for |omega * dt_s| < 2 pi (the exponential is not invertible at a full turn).
    """
    speeds.require_finite()
    finite("dt_s", dt_s)
    if not dt_s > 0.0:
        raise KinematicsError(f"dt_s = {dt_s!r} must be > 0", field="dt_s")
    w = speeds.omega_radps * dt_s
    if w == 0.0:
        return speeds
    if not abs(w) < _TAU:
        raise KinematicsError(
            f"omega_radps * dt_s = {w!r} rad: a full turn or more in one step", field="dt_s"
        )
    a = log_coefficient(w)
    half = 0.5 * w
    vx, vy = speeds.vx_mps, speeds.vy_mps
    return ChassisSpeeds(a * vx + half * vy, -half * vx + a * vy, speeds.omega_radps)


# -- the paper's axes ------------------------------------------------------------------------------


def paper_eq1_matrix(
    half_width_m: float = YOR_HALF_WIDTH_M, half_length_m: float = YOR_HALF_LENGTH_M
) -> tuple[tuple[float, float, float], ...]:
    """The coupling matrix C (8x3) exactly as the paper prints eq. 1, in the paper's axes.

    Rows: v_x of FL, FR, RR, RL, then v_y of FL, FR, RR, RL; columns: v_x, v_y, omega. See the
    module docstring for the axes: y right, omega clockwise seen from above.
    """
    w = finite("half_width_m", half_width_m)
    length = finite("half_length_m", half_length_m)
    return (
        (1.0, 0.0, w),
        (1.0, 0.0, -w),
        (1.0, 0.0, -w),
        (1.0, 0.0, w),
        (0.0, 1.0, length),
        (0.0, 1.0, length),
        (0.0, 1.0, -length),
        (0.0, 1.0, -length),
    )


def rep103_to_paper(vector: Sequence[float]) -> tuple[float, ...]:
    """Change of axes REP-103 -> paper for a twist or a stacked module velocity vector.

    Length 3: a twist [vx, vy, omega] -> [vx, -vy, -omega]. Even length 2N: a module vector
    stacked as in eq. 1, [v_x1..v_xN, v_y1..v_yN] -> [v_x1..v_xN, -v_y1..-v_yN]. (The map is its
    own inverse; module angles change sign.)
    """
    n = len(vector)
    for i, v in enumerate(vector):
        finite(f"vector[{i}]", v)
    if n == 3:
        return (vector[0], -vector[1], -vector[2])
    if n >= 4 and n % 2 == 0:
        half = n // 2
        return tuple(vector[:half]) + tuple(-v for v in vector[half:])
    raise KinematicsError(
        f"vector has {n} entries: expected 3 (twist) or an even 2N >= 4 (module vector)",
        field="vector",
    )


def paper_to_rep103(vector: Sequence[float]) -> tuple[float, ...]:
    """Change of axes paper -> REP-103 (the same involution as `rep103_to_paper`)."""
    return rep103_to_paper(vector)
