"""Base path tracking: Pure Pursuit on the holonomic swerve base, move_to and two-stage docking.

Everything here works in REP-103 (x forward, y left, yaw counter-clockwise, m and rad); the paper's
camera-style (x, z, psi) convention -- psi = 0 faces +Z, psi = pi/2 faces +X -- only appears at the
explicit adapters `paper_to_rep103_pose` / `rep103_to_paper_pose`.

All controllers are step functions: the caller passes the pose and the time step `dt_s` explicitly;
nothing here reads a clock. Not thread-safe; the caller's loop owns each instance.

Parameter sources (the YOR paper, appendix table "Base Controller Params"):
  Pure Pursuit look-ahead distance range 0.2 - 0.4 m; velocity smoothing factor 0.2;
  position PID kp 1.5 / ki 0.02 / kd 0.15; yaw PID kp 2.1 / ki 0.01 / kd 0.2;
  position tolerance 0.015 m; yaw tolerance 0.03 rad; velocity max 0.35 m/s; omega max 1.0 rad/s.
  Control rate 50 Hz (paper, navigation section: "track a look-ahead point ... at 50 Hz").
  EMA: v_filt(t) = (1 - alpha) v_cmd(t) + alpha v_filt(t - 1), alpha = 0.2 (appendix, Velocity
  Filtering) -- implemented exactly as written, so the new command weighs 1 - alpha = 0.8.
  Docking: absolute move_to with 2 cm translational tolerance, then in-place heading alignment to
  0.04 rad (appendix, Odometry and Loop-Closure Experiment).
Choices of ours (not in the paper) are marked as such on their fields.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from enum import Enum
from typing import NamedTuple

from yor_host.config.nav_params import TrackerError as TrackerError
from yor_host.config.nav_params import TrackerParams as TrackerParams
from yor_host.kinematics.se2 import SE2, wrap_angle
from yor_host.kinematics.swerve import ChassisSpeeds


def _check_dt(dt_s: float) -> float:
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise TrackerError(f"dt_s = {dt_s!r} must be finite and > 0")
    return dt_s


def _clamp(value: float, low: float, high: float) -> float:
    return low if value < low else high if value > high else value


# -- building blocks -------------------------------------------------------------------------------


class Pid:
    """Scalar PID on an error signal with anti-windup.

    Anti-windup is two-fold: the integral is clamped to +-integral_limit, and it is not advanced
    while the output is saturated in the direction the error would push it further (conditional
    integration). The derivative is of the error (zero on the first step after a reset); with
    `angular=True` error differences are wrapped to (-pi, pi].
    """

    __slots__ = ("_angular", "_integral", "_prev_error", "integral_limit", "kd", "ki", "kp",
                 "output_limit")  # fmt: skip

    def __init__(
        self,
        kp: float,
        ki: float,
        kd: float,
        output_limit: float,
        integral_limit: float,
        angular: bool = False,
    ) -> None:
        if not (math.isfinite(output_limit) and output_limit > 0.0):
            raise TrackerError(f"output_limit = {output_limit!r} must be finite and > 0")
        self.kp, self.ki, self.kd = kp, ki, kd
        self.output_limit = output_limit
        self.integral_limit = integral_limit
        self._angular = angular
        self._integral = 0.0
        self._prev_error: float | None = None

    @property
    def integral(self) -> float:
        return self._integral

    def reset(self) -> None:
        self._integral = 0.0
        self._prev_error = None

    def update(self, error: float, dt_s: float) -> float:
        """One step: the output, clamped to +-output_limit."""
        _check_dt(dt_s)
        if not math.isfinite(error):
            raise TrackerError(f"error = {error!r} is not finite")
        if self._prev_error is None:
            derivative = 0.0
        else:
            diff = error - self._prev_error
            derivative = (wrap_angle(diff) if self._angular else diff) / dt_s
        self._prev_error = error
        candidate = _clamp(self._integral + error * dt_s, -self.integral_limit, self.integral_limit)
        unsat = self.kp * error + self.ki * candidate + self.kd * derivative
        saturated = abs(unsat) > self.output_limit
        if not (saturated and error * unsat > 0.0):
            self._integral = candidate
        out = self.kp * error + self.ki * self._integral + self.kd * derivative
        return _clamp(out, -self.output_limit, self.output_limit)


class Ema:
    """The paper's velocity filter, exactly: v_filt(t) = (1 - alpha) v_cmd(t) + alpha v_filt(t-1).

    Note the weighting: with alpha = 0.2 the new command weighs 0.8 and the memory 0.2. The state
    starts at zero (the base starts at rest) and `reset` sets it again.
    """

    __slots__ = ("_state", "alpha")

    def __init__(self, alpha: float, size: int = 3) -> None:
        if not 0.0 <= alpha < 1.0:
            raise TrackerError(f"alpha = {alpha!r} not in [0, 1)")
        self.alpha = alpha
        self._state: tuple[float, ...] = (0.0,) * size

    @property
    def value(self) -> tuple[float, ...]:
        return self._state

    def reset(self, value: Sequence[float] | None = None) -> None:
        self._state = (0.0,) * len(self._state) if value is None else tuple(value)

    def update(self, command: Sequence[float]) -> tuple[float, ...]:
        if len(command) != len(self._state):
            raise TrackerError(f"{len(command)} values, expected {len(self._state)}")
        a = self.alpha
        self._state = tuple(
            (1.0 - a) * c + a * f for c, f in zip(command, self._state, strict=True)
        )
        return self._state


# -- shared holonomic point controller -------------------------------------------------------------


class _HolonomicCore:
    """Position PID along the vector to a target point + yaw PID + approach slowdown, caps, EMA."""

    __slots__ = ("ema", "params", "pos_pid", "yaw_pid")

    def __init__(self, params: TrackerParams) -> None:
        self.params = params
        self.pos_pid = Pid(params.pos_kp, params.pos_ki, params.pos_kd, params.v_max_mps,
                           params.pos_integral_limit)  # fmt: skip
        self.yaw_pid = Pid(params.yaw_kp, params.yaw_ki, params.yaw_kd, params.omega_max_radps,
                           params.yaw_integral_limit, angular=True)  # fmt: skip
        self.ema = Ema(params.ema_alpha, 3)

    def reset(self) -> None:
        self.pos_pid.reset()
        self.yaw_pid.reset()
        self.ema.reset()

    def stop(self) -> ChassisSpeeds:
        self.reset()
        return ChassisSpeeds()

    def command(
        self,
        pose: SE2,
        target_xy: tuple[float, float] | None,
        goal_distance_m: float,
        yaw_target: float | None,
        dt_s: float,
    ) -> ChassisSpeeds:
        """Twist toward `target_xy` (None: no translation) and `yaw_target` (None: no rotation)."""
        p = self.params
        ux = uy = 0.0
        if target_xy is not None:
            ex, ey = target_xy[0] - pose.x, target_xy[1] - pose.y
            dist = math.hypot(ex, ey)
            speed = max(0.0, self.pos_pid.update(dist, dt_s))
            # Slow on approach: the cap falls linearly to zero at the goal.
            cap = p.v_max_mps * min(1.0, goal_distance_m / p.slowdown_radius_m)
            speed = min(speed, cap)
            if dist > 1e-12:
                wx, wy = speed * ex / dist, speed * ey / dist
                c, s = math.cos(pose.theta), math.sin(pose.theta)
                ux, uy = c * wx + s * wy, -s * wx + c * wy  # world -> body
        omega = 0.0
        if yaw_target is not None:
            omega = self.yaw_pid.update(wrap_angle(yaw_target - pose.theta), dt_s)
        vx, vy, w = self.ema.update((ux, uy, omega))
        return _cap(vx, vy, w, p)


def _cap(vx: float, vy: float, omega: float, p: TrackerParams) -> ChassisSpeeds:
    speed = math.hypot(vx, vy)
    if speed > p.v_max_mps:
        k = p.v_max_mps / speed
        vx, vy = vx * k, vy * k
    return ChassisSpeeds(vx, vy, _clamp(omega, -p.omega_max_radps, p.omega_max_radps))


# -- pure pursuit ----------------------------------------------------------------------------------


def _as_path(path_xy: Sequence[Sequence[float]]) -> tuple[tuple[float, float], ...]:
    path: list[tuple[float, float]] = []
    for pt in path_xy:
        if len(pt) != 2 or not all(math.isfinite(v) for v in pt):
            raise TrackerError(f"path point {pt!r} is not a finite (x, y)")
        xy = (float(pt[0]), float(pt[1]))
        if not path or xy != path[-1]:
            path.append(xy)
    if not path:
        raise TrackerError("empty path")
    return tuple(path)


class PurePursuit:
    """Pure Pursuit on a holonomic base.

    Each step: project the pose onto the path (never moving back past the progress already made on
    the same path), walk the look-ahead distance along the path from there (the goal if the path
    ends first), command the vector to that point as (vx, vy) in the body frame from the position
    PID, the heading from the yaw PID, slow down within `slowdown_radius_m` of the goal, cap and
    EMA-smooth. The look-ahead distance grows with the commanded speed across 0.2 - 0.4 m.

    `done` becomes true within the position and yaw tolerances of the goal; the output is then
    zero. It stays true until the error exceeds twice a tolerance (hysteresis) or the path changes.
    Without `goal_yaw` the heading held is the one at the first step on this path.
    """

    __slots__ = ("_core", "_done", "_path", "_progress", "_yaw_hold", "params")

    def __init__(self, params: TrackerParams | None = None) -> None:
        self.params = TrackerParams() if params is None else params
        self._core = _HolonomicCore(self.params)
        self._path: tuple[tuple[float, float], ...] = ()
        self._progress = 0
        self._done = False
        self._yaw_hold: float | None = None

    @property
    def done(self) -> bool:
        return self._done

    def reset(self) -> None:
        self._core.reset()
        self._path = ()
        self._progress = 0
        self._done = False
        self._yaw_hold = None

    def lookahead_m(self) -> float:
        """The current look-ahead distance: min + (max - min) * |v_filt| / v_max."""
        p = self.params
        vx, vy, _ = self._core.ema.value
        frac = min(1.0, math.hypot(vx, vy) / p.v_max_mps)
        return p.lookahead_min_m + (p.lookahead_max_m - p.lookahead_min_m) * frac

    def step(
        self,
        pose: SE2,
        path_xy: Sequence[Sequence[float]],
        dt_s: float,
        goal_yaw: float | None = None,
    ) -> ChassisSpeeds:
        _check_dt(dt_s)
        path = _as_path(path_xy)
        if path != self._path:
            self._path, self._progress, self._done, self._yaw_hold = path, 0, False, None
        if self._yaw_hold is None:
            self._yaw_hold = pose.theta
        yaw_target = self._yaw_hold if goal_yaw is None else wrap_angle(goal_yaw)
        goal = path[-1]
        goal_dist = math.hypot(goal[0] - pose.x, goal[1] - pose.y)
        yaw_err = abs(wrap_angle(yaw_target - pose.theta))
        p = self.params
        if self._done:
            self._done = (
                goal_dist <= 2.0 * p.pos_tolerance_m and yaw_err <= 2.0 * p.yaw_tolerance_rad
            )
        else:
            self._done = goal_dist <= p.pos_tolerance_m and yaw_err <= p.yaw_tolerance_rad
        if self._done:
            return self._core.stop()
        target = self._lookahead_point(pose)
        return self._core.command(pose, target, goal_dist, yaw_target, dt_s)

    def _lookahead_point(self, pose: SE2) -> tuple[float, float]:
        path = self._path
        if len(path) == 1:
            return path[0]
        # Closest point on segments from the progress index on.
        best = (math.inf, self._progress, 0.0)
        for i in range(self._progress, len(path) - 1):
            (ax, ay), (bx, by) = path[i], path[i + 1]
            dx, dy = bx - ax, by - ay
            l2 = dx * dx + dy * dy  # 0 for a repeated point (or one 1e-160 m away: underflow)
            t = 0.0 if l2 == 0.0 else _clamp(((pose.x - ax) * dx + (pose.y - ay) * dy) / l2,
                                             0.0, 1.0)
            d = math.hypot(ax + t * dx - pose.x, ay + t * dy - pose.y)
            if d < best[0]:
                best = (d, i, t)
        _, i, t = best
        self._progress = i
        # Walk the look-ahead distance along the path.
        remaining = self.lookahead_m()
        (ax, ay), (bx, by) = path[i], path[i + 1]
        px, py = ax + t * (bx - ax), ay + t * (by - ay)
        while True:
            bx, by = path[i + 1]
            seg = math.hypot(bx - px, by - py)
            if seg >= remaining:
                k = remaining / seg
                return (px + k * (bx - px), py + k * (by - py))
            remaining -= seg
            i += 1
            px, py = bx, by
            if i >= len(path) - 1:
                return path[-1]


# -- paper (x, z, psi) adapters --------------------------------------------------------------------


class PaperPose(NamedTuple):
    """A pose in the paper's camera-style convention: x right, z forward [m]; psi [rad], 0 facing
    +Z, pi/2 facing +X (clockwise seen from above)."""

    x_m: float
    z_m: float
    psi_rad: float


def paper_to_rep103_pose(x_m: float, z_m: float, psi_rad: float) -> SE2:
    """Paper (x, z, psi) -> REP-103 SE2: x_rep = z, y_rep = -x, yaw = -psi.

    The axis map (x_rep, y_rep, z_rep) = (z, -x, -y) of the camera frame (x right, y down,
    z forward) is a proper rotation, so psi measured from +Z toward +X is a clockwise turn seen
    from above: yaw = -psi. Works for world poses and for body-frame deltas alike.
    """
    return SE2(z_m, -x_m, -psi_rad)


def rep103_to_paper_pose(pose: SE2) -> PaperPose:
    """REP-103 SE2 -> paper (x, z, psi), psi wrapped to (-pi, pi]; inverse of the above."""
    return PaperPose(-pose.y, pose.x, wrap_angle(-pose.theta))


# -- move_to ---------------------------------------------------------------------------------------


class MoveTo:
    """Absolute and delta position controller for policies (no planner: straight to the target).

    Targets are given in the paper's (x, z, psi) convention and held internally in REP-103.
    `set_absolute` takes a world pose; `set_delta` a displacement in the robot's own frame at the
    time of the call (paper axes: z forward, x right, psi clockwise), composed onto that pose.
    `step` drives toward the target; `done` within the tolerances (default: the tracker's).
    """

    __slots__ = ("_core", "_done", "_target", "params", "pos_tolerance_m", "yaw_tolerance_rad")

    def __init__(
        self,
        params: TrackerParams | None = None,
        pos_tolerance_m: float | None = None,
        yaw_tolerance_rad: float | None = None,
    ) -> None:
        self.params = TrackerParams() if params is None else params
        self.pos_tolerance_m = (
            self.params.pos_tolerance_m if pos_tolerance_m is None else pos_tolerance_m
        )
        self.yaw_tolerance_rad = (
            self.params.yaw_tolerance_rad if yaw_tolerance_rad is None else yaw_tolerance_rad
        )
        self._core = _HolonomicCore(self.params)
        self._target: SE2 | None = None
        self._done = False

    @property
    def target(self) -> SE2 | None:
        """The target in REP-103 (None until set)."""
        return self._target

    @property
    def done(self) -> bool:
        return self._done

    def set_target(self, target: SE2) -> None:
        """Set the target directly in REP-103."""
        self._target = target
        self._done = False
        self._core.reset()

    def set_absolute(self, x_m: float, z_m: float, psi_rad: float) -> SE2:
        """move_to(x, z, psi) in the paper's world convention; returns the REP-103 target."""
        self.set_target(paper_to_rep103_pose(x_m, z_m, psi_rad))
        assert self._target is not None
        return self._target

    def set_delta(self, dx_m: float, dz_m: float, dpsi_rad: float, current: SE2) -> SE2:
        """Delta move_to in the robot's frame (paper axes); returns the REP-103 target."""
        self.set_target(current.compose(paper_to_rep103_pose(dx_m, dz_m, dpsi_rad)))
        assert self._target is not None
        return self._target

    def position_error_m(self, pose: SE2) -> float:
        if self._target is None:
            return 0.0
        return math.hypot(self._target.x - pose.x, self._target.y - pose.y)

    def yaw_error_rad(self, pose: SE2) -> float:
        if self._target is None:
            return 0.0
        return wrap_angle(self._target.theta - pose.theta)

    def step(
        self, pose: SE2, dt_s: float, translate: bool = True, rotate: bool = True
    ) -> ChassisSpeeds:
        """One step toward the target; `translate` / `rotate` select which axes are driven (and
        which count for `done`)."""
        _check_dt(dt_s)
        if self._target is None:
            return self._core.stop()
        d = self.position_error_m(pose)
        e = abs(self.yaw_error_rad(pose))
        pos_ok = not translate or d <= self.pos_tolerance_m
        yaw_ok = not rotate or e <= self.yaw_tolerance_rad
        self._done = pos_ok and yaw_ok
        if self._done:
            return self._core.stop()
        t = self._target
        return self._core.command(
            pose, (t.x, t.y) if translate else None, d, t.theta if rotate else None, dt_s
        )


# -- docking ---------------------------------------------------------------------------------------


class DockStage(Enum):
    TRANSLATE = "translate"
    ROTATE = "rotate"
    DONE = "done"


class Docking:
    """The paper's two-stage docking: translate to the saved HOME position within 2 cm (no
    rotation), then align the heading in place to the saved HOME direction within 0.04 rad.

    Optional settling (``settle_m`` / ``settle_rad``, ours): the tolerances above then only say
    when a stage *may* end; it keeps converging toward the tighter settle tolerance and ends on
    reaching it, or once it has been within the paper's tolerance for ``settle_timeout_s``
    (summed time steps). Without them each stage ends as soon as it is within tolerance."""

    __slots__ = ("_move", "_stage", "_within_s", "home", "pos_tolerance_m", "settle_timeout_s",
                 "yaw_tolerance_rad")

    def __init__(
        self,
        home: SE2,
        params: TrackerParams | None = None,
        pos_tolerance_m: float | None = None,  # default: params.dock_pos_tolerance_m (2 cm)
        yaw_tolerance_rad: float | None = None,  # default: params.dock_yaw_tolerance_rad (0.04)
        settle_m: float | None = None,
        settle_rad: float | None = None,
        settle_timeout_s: float = 0.0,
    ) -> None:
        p = params if params is not None else TrackerParams()
        self.home = home
        self.pos_tolerance_m = (p.dock_pos_tolerance_m if pos_tolerance_m is None
                                else pos_tolerance_m)
        self.yaw_tolerance_rad = (p.dock_yaw_tolerance_rad if yaw_tolerance_rad is None
                                  else yaw_tolerance_rad)
        self.settle_timeout_s = settle_timeout_s
        self._move = MoveTo(
            p,
            self.pos_tolerance_m if settle_m is None else min(settle_m, self.pos_tolerance_m),
            self.yaw_tolerance_rad if settle_rad is None else min(settle_rad,
                                                                  self.yaw_tolerance_rad),
        )
        self._move.set_target(home)
        self._stage = DockStage.TRANSLATE
        self._within_s = -1.0  # time within the paper's tolerance so far (< 0: not within)

    @classmethod
    def from_paper(
        cls, x_m: float, z_m: float, psi_rad: float, params: TrackerParams | None = None
    ) -> Docking:
        return cls(paper_to_rep103_pose(x_m, z_m, psi_rad), params)

    @property
    def stage(self) -> DockStage:
        return self._stage

    @property
    def done(self) -> bool:
        return self._stage is DockStage.DONE

    def _stage_over(self, within: bool, dt_s: float) -> bool:
        if self._move.done:
            return True
        if not within:
            self._within_s = -1.0  # outside: the clock restarts at the next step within
            return False
        # Time since the first step within (0 on that step itself).
        self._within_s = 0.0 if self._within_s < 0.0 else self._within_s + dt_s
        return self._within_s >= self.settle_timeout_s

    def step(self, pose: SE2, dt_s: float) -> ChassisSpeeds:
        _check_dt(dt_s)
        if self._stage is DockStage.TRANSLATE:
            cmd = self._move.step(pose, dt_s, translate=True, rotate=False)
            within = self._move.position_error_m(pose) <= self.pos_tolerance_m
            if not self._stage_over(within, dt_s):
                return cmd
            self._stage = DockStage.ROTATE
            self._within_s = -1.0
            self._move.set_target(self.home)
        if self._stage is DockStage.ROTATE:
            cmd = self._move.step(pose, dt_s, translate=False, rotate=True)
            within = abs(self._move.yaw_error_rad(pose)) <= self.yaw_tolerance_rad
            if not self._stage_over(within, dt_s):
                return cmd
            self._stage = DockStage.DONE
        return ChassisSpeeds()
