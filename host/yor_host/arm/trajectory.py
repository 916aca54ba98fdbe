"""Ruckig online trajectory generation for one arm: jerk-limited joint references at the loop rate.

`JointTrajectory` turns a joint target into references (q_ref, qd_ref, qdd_ref) that respect the
`JointLimits` velocity, acceleration and jerk limits. A new target may arrive at any time: the
trajectory is recomputed from the current reference state (position, velocity and acceleration),
so references stay continuous in acceleration. Time is explicit: each `step()` advances by `dt`;
nothing reads a clock.

Position limits. Ruckig's community edition ignores position limits, and a target inside the
limits can still be overshot when a new target arrives while the joint moves fast towards a limit.
So every new trajectory's position extrema (Ruckig computes them exactly) are checked against the
joint range before it is accepted; a trajectory that would leave the range is refused with a
`TrajectoryError` and the previous one continues. A target with a non-zero velocity is followed by
a Ruckig brake to rest, checked the same way, so the references always end at rest in the range.

Streamed targets (`stream_to`): a target that a caller replaces every ``period_s`` (the
whole-body reach's joint targets, one IK step ahead). A plan to rest at each one lags behind the
stream (the arm brakes for a target that is then moved on); a streamed target is instead
approached so as to arrive when the next is due, with velocity and acceleration within the
limits (jerk unbounded), braking in time for the target and for the joint range, and it ends at
rest on the last target when the stream stops.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Final

import numpy as np
import numpy.typing as npt
import ruckig

from yor_host.config.arms import JointLimits
from yor_host.core.errors import RefusedError

FloatArray = npt.NDArray[np.float64]

_RAD_TO_DEG: Final[float] = 180.0 / math.pi
# Speed samples per segment for the path check's spacing (see _peak_speed).
_SPEED_SAMPLES: Final[int] = 16
# Re-aims at a moving target when its join takes longer than planned (see set_target).
_JOIN_ITERATIONS: Final[int] = 4
# Slack on the range check [rad]: Ruckig's profiles carry rounding (up to ~1e-9 rad seen when
# re-planning onto a target on a limit); such a target must not be refused because of it, and the
# references may pass a limit by that much (the supervisor's limiter clamps exactly).
_RANGE_EPS_RAD: Final[float] = 1e-8
# A path is checked (collisions) at samples no joint moves more than this between (~1 cm at the
# PiPER's reach of ~0.6 m).
PATH_RESOLUTION_RAD: Final[float] = 0.02
# A streamed reference this close to its target, and this slow, lands on it (rad, rad/s).
_STREAM_ARRIVED_RAD: Final[float] = 1e-6


class TrajectoryError(RefusedError):
    """A target or trajectory the generator refuses; the message names the joint and the limit."""

    def __init__(self, message: str, joint: int | None = None) -> None:
        self.joint = joint  # 0-based joint index, when one joint is at fault
        super().__init__(message)


class JointTrajectory:
    """Jerk-limited references for n joints (Ruckig, time-synchronised), one `step()` per `dt` [s].

    Limits come from `limits` (default `JointLimits.piper()`): position range [rad], v_max
    [rad/s], a_max [rad/s^2], j_max [rad/s^3], shape (n,) each. Call `reset(q_measured)` before
    the first `step()` and whenever control resumes (e.g. after a stop): the reference starts at
    rest at the measured pose, so the arm does not lurch towards a stale reference.
    """

    def __init__(self, dt: float = 0.005, limits: JointLimits | None = None) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise TrajectoryError(f"dt = {dt} s must be finite and > 0")
        self.limits = JointLimits.piper() if limits is None else limits
        self.dt = dt
        n = self.limits.n
        self.n = n
        self._q_min = np.array(self.limits.q_min)
        self._q_max = np.array(self.limits.q_max)
        self._v_max = np.array(self.limits.v_max)
        self._a_max = np.array(self.limits.a_max)
        self._otg = ruckig.Ruckig(n)  # used for `calculate` only: the trajectory is sampled below
        self._inp = ruckig.InputParameter(n)
        self._inp.max_velocity = list(self.limits.v_max)
        self._inp.max_acceleration = list(self.limits.a_max)
        self._inp.max_jerk = list(self.limits.j_max)
        self._brake_inp = ruckig.InputParameter(n)
        self._brake_inp.control_interface = ruckig.ControlInterface.Velocity
        self._brake_inp.max_velocity = list(self.limits.v_max)
        self._brake_inp.max_acceleration = list(self.limits.a_max)
        self._brake_inp.max_jerk = list(self.limits.j_max)
        self._brake_inp.target_velocity = [0.0] * n
        self._brake_inp.target_acceleration = [0.0] * n
        # Current reference state and the plan: segments (trajectory, duration) sampled in order.
        self._q: FloatArray = np.zeros(n)
        self._qd: FloatArray = np.zeros(n)
        self._qdd: FloatArray = np.zeros(n)
        self._segments: list[ruckig.Trajectory] = []
        self._t = 0.0  # time into self._segments[0] [s]
        self._target: FloatArray = np.zeros(n)
        self._requested: FloatArray = np.zeros(n)
        self._initialised = False
        self._stream_left: float | None = None  # a streamed target: time until it is due [s]

    # -- state -------------------------------------------------------------------------------

    @property
    def done(self) -> bool:
        """True when the reference is at rest at the last target (or at the reset pose)."""
        return not self._segments and self._stream_left is None

    @property
    def target(self) -> FloatArray:
        """The position the references end at [rad], shape (n,)."""
        return self._target.copy()

    @property
    def requested(self) -> FloatArray:
        """The last target asked for [rad], shape (n,): where the references end for a target at
        rest; for a moving one, where it was when asked (the references run on past it, then
        brake)."""
        return self._requested.copy()

    def state(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The current reference (q_ref [rad], qd_ref [rad/s], qdd_ref [rad/s^2]), copies."""
        return self._q.copy(), self._qd.copy(), self._qdd.copy()

    def _vec(self, name: str, x: npt.ArrayLike) -> FloatArray:
        a = np.array(x, dtype=np.float64)
        if a.shape != (self.n,):
            raise TrajectoryError(f"{name} must have shape ({self.n},). Got: {a.shape}")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            j = int(bad[0])
            raise TrajectoryError(f"{name}[{j}] = {a[j]} is not finite", j)
        return a

    def reset(self, q_now: npt.ArrayLike) -> None:
        """Start at rest at the measured pose q_now [rad]; any plan is dropped.

        q_now may lie (slightly) outside the range (an arm resting on its support); the reference
        then holds it there until a target inside the range is set.
        """
        q = self._vec("q_now", q_now)
        self._q, self._qd, self._qdd = q, np.zeros(self.n), np.zeros(self.n)
        self._target = q.copy()
        self._requested = q.copy()
        self._segments = []
        self._t = 0.0
        self._stream_left = None
        self._initialised = True

    # -- targets -----------------------------------------------------------------------------

    def check_target(self, q_target: npt.ArrayLike) -> FloatArray:
        """q_target as an array if inside the joint range, else TrajectoryError naming the joint."""
        q = self._vec("q_target", q_target)
        for j in range(self.n):
            lo, hi = self._q_min[j], self._q_max[j]
            if not (lo <= q[j] <= hi):
                side, lim = ("lower", lo) if q[j] < lo else ("upper", hi)
                raise TrajectoryError(
                    f"joint {j + 1} target {q[j]:.4f} rad ({q[j] * _RAD_TO_DEG:.2f} deg) is "
                    f"outside its {side} limit {lim:.4f} rad ({lim * _RAD_TO_DEG:.2f} deg); "
                    f"range [{lo:.4f}, {hi:.4f}] rad",
                    j,
                )
        return q

    def set_target(self, q_target: npt.ArrayLike, qd_target: npt.ArrayLike | None = None, *,
                   check_path: Callable[[FloatArray], str] | None = None,
                   horizon_s: float = 0.0) -> None:
        """Plan from the current reference state to q_target [rad] with velocity qd_target [rad/s].

        qd_target defaults to zero (arrive at rest). Raises TrajectoryError, keeping the current
        plan, if the target is outside the range, |qd_target| exceeds v_max, or the trajectory
        (including the brake to rest after a moving target) would leave the range. With
        ``check_path``, the planned path is sampled so that no joint moves more than
        ``PATH_RESOLUTION_RAD`` between samples (the end included), and a sample for which
        ``check_path(q)`` returns a reason (a collision) refuses the target the same way.

        ``horizon_s`` > 0 with a ``qd_target``: the target is a moving one, at q_target now and
        moving at qd_target (a target streamed along a path). The plan then reaches where it
        will be ``horizon_s`` from now, ``q_target + qd_target * horizon_s``, at that velocity and
        in no less than ``horizon_s`` (Ruckig's minimum duration), so a reference already on the
        moving target stays on it instead of trailing behind it (a time-optimal plan to the
        target's present position arrives after the target has moved on). A join that needs
        longer aims at where the target will be by then. Where that point is outside the
        range, the plan is to q_target itself.
        """
        if not self._initialised:
            raise TrajectoryError("reset(q_measured) must be called before set_target")
        q_t = q_asked = self.check_target(q_target)
        qd_t = np.zeros(self.n) if qd_target is None else self._vec("qd_target", qd_target)
        if not (math.isfinite(horizon_s) and horizon_s >= 0.0):
            raise TrajectoryError(f"horizon_s = {horizon_s} s must be finite and >= 0")
        for j in range(self.n):
            if abs(qd_t[j]) > self._v_max[j]:
                raise TrajectoryError(
                    f"joint {j + 1} target velocity {qd_t[j]:.4f} rad/s exceeds its velocity "
                    f"limit {self._v_max[j]:.4f} rad/s",
                    j,
                )
        inp = self._inp
        inp.current_position = self._q.tolist()
        inp.current_velocity = self._qd.tolist()
        inp.current_acceleration = self._qdd.tolist()
        inp.target_velocity = qd_t.tolist()
        inp.target_acceleration = [0.0] * self.n
        segments: list[ruckig.Trajectory] = []
        if horizon_s > 0.0 and np.any(qd_t != 0.0):
            # Where the moving target will be after T, reached at T (T >= the horizon). When a
            # joint cannot make it in T (a joint behind the target), Ruckig's synchronised plan
            # takes its next feasible duration (measured: 0.31 s for a 50 ms horizon), by which
            # time the target has moved on: aim again at where it will be then (converges in a
            # step or two: the joints on the target move at its velocity whatever T).
            t_join = horizon_s
            for _ in range(_JOIN_ITERATIONS):
                ahead = q_asked + qd_t * t_join
                if not np.all((ahead >= self._q_min) & (ahead <= self._q_max)):
                    break  # past a limit: the last plan stands (none yet: to q_target itself)
                inp.target_position = ahead.tolist()
                inp.minimum_duration = t_join
                segments, q_t = [self._calculate(inp)], ahead
                if segments[0].duration <= t_join * (1.0 + 1e-6) + 1e-9:
                    break
                t_join = segments[0].duration
        if not segments:
            inp.target_position = q_t.tolist()
            inp.minimum_duration = None
            segments = [self._calculate(inp)]
        if np.any(qd_t != 0.0):
            b = self._brake_inp
            b.current_position = q_t.tolist()
            b.current_velocity = qd_t.tolist()
            b.current_acceleration = [0.0] * self.n
            segments.append(self._calculate(b))
        self._check_extrema(segments)
        if check_path is not None:
            self._check_path(segments, check_path)
        self._segments = segments
        self._t = 0.0
        self._stream_left = None
        self._requested = q_asked
        if len(segments) == 2:
            end, _, _ = segments[1].at_time(segments[1].duration)
            self._target = np.array(end)
        else:
            self._target = q_t

    def stream_to(self, q_target: npt.ArrayLike, period_s: float, *,
                  check_path: Callable[[FloatArray], str] | None = None) -> None:
        """A streamed target (module docstring): q_target [rad], the next one due in
        ``period_s`` [s]. From the current reference state, each step moves towards it at the
        velocity that arrives when it is due, capped at v_max and at sqrt(2 a_max d) (it can
        still stop on the target, d away) and at what stops before each end of the range,
        changed by at most a_max dt per step; at rest on it once there.

        The reference stays within the box spanned by where it is, where it would stop braking
        at a_max from its present velocity (q + qd |qd| / (2 a_max), per joint) and the target:
        ``check_path`` is asked about that box's middle when no joint spans more than twice
        ``PATH_RESOLUTION_RAD`` of it, otherwise about samples every ``PATH_RESOLUTION_RAD``
        along the straight lines from here to the stopping point and on to the target. Raises
        TrajectoryError (the current motion goes on) for a target outside the range, a bad
        period, or a refused sample."""
        if not self._initialised:
            raise TrajectoryError("reset(q_measured) must be called before stream_to")
        q_t = self.check_target(q_target)
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise TrajectoryError(f"period_s = {period_s} s must be finite and > 0")
        if check_path is not None:
            stop = np.clip(self._q + self._qd * np.abs(self._qd) / (2.0 * self._a_max),
                           np.minimum(self._q_min, self._q), np.maximum(self._q_max, self._q))
            lo = np.minimum(np.minimum(self._q, stop), q_t)
            hi = np.maximum(np.maximum(self._q, stop), q_t)
            if float(np.max(hi - lo)) <= 2.0 * PATH_RESOLUTION_RAD:
                self._refuse_if(check_path, (lo + hi) / 2.0, f"near the start of the motion "
                                f"(within {PATH_RESOLUTION_RAD} rad of every pose on it)")
            else:
                for a, b in ((self._q, stop), (stop, q_t)):
                    n = max(1, math.ceil(float(np.max(np.abs(b - a))) / PATH_RESOLUTION_RAD))
                    for k in range(1, n + 1):
                        self._refuse_if(check_path, a + (b - a) * (k / n), "on a streamed step")
        self._segments = []
        self._t = 0.0
        self._stream_left = period_s
        self._target = q_t
        self._requested = q_t

    def _stream_step(self) -> None:
        dt = self.dt
        a = self._a_max
        q, v = self._q, self._qd
        d = self._target - q
        left = max(self._stream_left or 0.0, dt)
        cap = np.minimum(np.sqrt(2.0 * a * np.abs(d)), self._v_max)
        v_des = np.clip(d / left, -cap, cap)
        v_des = np.clip(v_des, -np.sqrt(2.0 * a * np.maximum(q - self._q_min, 0.0)),
                        np.sqrt(2.0 * a * np.maximum(self._q_max - q, 0.0)))
        dv = np.clip(v_des - v, -a * dt, a * dt)
        v_new = v + dv
        q_new = np.clip(q + (v + v_new) * (dt / 2.0), np.minimum(self._q_min, q),
                        np.maximum(self._q_max, q))
        self._stream_left = left - dt
        if (float(np.max(np.abs(self._target - q_new))) <= _STREAM_ARRIVED_RAD
                and float(np.max(np.abs(v_new))) <= float(np.min(a)) * dt):
            self._q, self._qd, self._qdd = self._target.copy(), np.zeros(self.n), np.zeros(self.n)
            self._stream_left = None  # arrived, at rest
            return
        self._q, self._qd, self._qdd = q_new, v_new, dv / dt

    def _calculate(self, inp: ruckig.InputParameter) -> ruckig.Trajectory:
        traj = ruckig.Trajectory(self.n)
        result = self._otg.calculate(inp, traj)
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise TrajectoryError(f"Ruckig could not plan this target: {result}")
        return traj

    def _check_path(self, segments: list[ruckig.Trajectory],
                    check: Callable[[FloatArray], str]) -> None:
        # Samples such that every pose on the path is within PATH_RESOLUTION_RAD (each joint)
        # of a checked one: spaced by the resolution over a bound on the joints' speed over the
        # segment (_peak_speed; v_max at most). A planned segment no joint spans more than twice
        # the resolution of (Ruckig's exact extrema: a streamed target a few mm from the last)
        # has every pose within the resolution of the middle of that box, so that one pose is
        # checked. Both keep the guarantee; they spare a short or slow motion ~30 checks. (Not
        # for the brake after a moving target: Ruckig 0.19's extrema of a velocity-interface
        # segment always include 0 rad.)
        elapsed = 0.0
        for i, seg in enumerate(segments):
            if i == 0:
                ext = seg.position_extrema
                if max(e.max - e.min for e in ext) <= 2.0 * PATH_RESOLUTION_RAD:
                    mid = np.array([(e.max + e.min) / 2.0 for e in ext])
                    self._refuse_if(check, mid, f"near the start of the motion (within "
                                                f"{PATH_RESOLUTION_RAD} rad of every pose on it)")
                    elapsed += seg.duration
                    continue
            n = max(1, math.ceil(seg.duration * self._peak_speed(seg) / PATH_RESOLUTION_RAD))
            for k in range(1, n + 1):
                t = seg.duration * k / n
                q, _, _ = seg.at_time(t)
                self._refuse_if(check, np.asarray(q, dtype=np.float64),
                                f"{elapsed + t:.2f} s into the motion")
            elapsed += seg.duration

    def _peak_speed(self, seg: ruckig.Trajectory) -> float:
        """A bound on every joint's speed over a segment [rad/s]: its speed sampled at
        ``_SPEED_SAMPLES`` + 1 instants dt apart, plus a_max * dt / 2 (no joint can exceed its
        sampled speeds by more between two samples), and never above v_max."""
        dt = seg.duration / _SPEED_SAMPLES
        peak = np.zeros(self.n)
        for k in range(_SPEED_SAMPLES + 1):
            peak = np.maximum(peak, np.abs(np.asarray(seg.at_time(k * dt)[1])))
        bound = np.minimum(peak + self._a_max * (dt / 2.0), self._v_max)
        return float(np.max(bound))

    @staticmethod
    def _refuse_if(check: Callable[[FloatArray], str], q: FloatArray, where: str) -> None:
        why = check(q)
        if why:
            raise TrajectoryError(
                f"the path to this target would collide {where}, at q = "
                f"[{', '.join(f'{v:.3f}' for v in q)}] rad: {why} (checked every "
                f"{PATH_RESOLUTION_RAD} rad): target refused")

    def _check_extrema(self, segments: list[ruckig.Trajectory]) -> None:
        # A reference found outside the range (after a reset there) may stay where it is, never
        # go further out.
        lo = np.minimum(self._q_min, self._q) - _RANGE_EPS_RAD
        hi = np.maximum(self._q_max, self._q) + _RANGE_EPS_RAD
        for seg in segments:
            for j, ext in enumerate(seg.position_extrema):
                if ext.min < lo[j] or ext.max > hi[j]:
                    side, lim, val = (
                        ("lower", self._q_min[j], ext.min) if ext.min < lo[j]
                        else ("upper", self._q_max[j], ext.max)
                    )
                    raise TrajectoryError(
                        f"joint {j + 1} would overshoot its {side} limit {lim:.4f} rad "
                        f"({lim * _RAD_TO_DEG:.2f} deg), reaching {val:.4f} rad, on the way to "
                        "this target from the current motion: target refused",
                        j,
                    )

    # -- the loop ----------------------------------------------------------------------------

    def step(self) -> tuple[FloatArray, FloatArray, FloatArray, bool]:
        """Advance by dt: (q_ref [rad], qd_ref [rad/s], qdd_ref [rad/s^2], done), copies.

        `done` is True once the reference has come to rest at the target; it then stays there.
        """
        if not self._initialised:
            raise TrajectoryError("reset(q_measured) must be called before step")
        if self._stream_left is not None:
            self._stream_step()
        elif self._segments:
            self._t += self.dt
            while self._segments and self._t >= self._segments[0].duration:
                if len(self._segments) == 1:
                    break
                self._t -= self._segments[0].duration
                self._segments.pop(0)
            seg = self._segments[0]
            if self._t >= seg.duration:
                # Finished: land exactly on the end state (the target, at rest).
                self._q = self._target.copy()
                self._qd = np.zeros(self.n)
                self._qdd = np.zeros(self.n)
                self._segments = []
            else:
                p, v, a = seg.at_time(self._t)
                self._q, self._qd, self._qdd = np.array(p), np.array(v), np.array(a)
        return self._q.copy(), self._qd.copy(), self._qdd.copy(), self.done
