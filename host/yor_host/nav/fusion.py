"""Pose fusion: wheel odometry and the SLAM pose in one extended Kalman filter, latency-compensated.

State (x, y, theta) of the base in the REP-103 world frame (the SLAM map's), m and rad, with its
3 x 3 covariance. Odometry drives the prediction: each `PoseFusion.predict` is the body-frame
increment since the previous call, composed onto the pose exactly as `SE2.compose` does (with no
SLAM, the estimate *is* the odometry pose). SLAM poses are absolute measurements (H = I, the
heading residual wrapped) applied by `ekf_update`, the EKF measurement update in Joseph form (the
tests check it against filterpy's `ExtendedKalmanFilter.update`, which is not a robot dependency:
it would bring matplotlib onto the Pi for these few lines).

Latency: a SLAM pose arrives tens of ms after the instant it describes. The filter keeps the last
`FusionParams.history_s` of events -- odometry increments and SLAM measurements, each with the
state after it -- so a measurement stamped before the latest odometry is put at its stamp (the
increment it falls in is split at that instant by constant-velocity interpolation on SE(2)) and
everything after it is re-applied. The result is the same as if the measurement had arrived on
time. A SLAM pose stamped after the latest odometry is applied to the current state and moved to
its own instant once odometry reaches it.

Gating: an innovation farther than `gate_sigma` (Mahalanobis, 3 degrees of freedom) is refused
("gated") and kept in the history, so a replay re-judges it against the then-corrected state.
Loop closures bypass the gate and move the estimate to the closed-loop pose: the prior covariance
is inflated by the innovation's outer product first, so the update takes (almost) all of it and
the covariance afterwards is about the SLAM measurement's -- otherwise the next ordinary SLAM
poses, consistent with the corrected map, would all be gated.

Nothing here reads a clock; stamps [s] are the caller's. Not thread-safe: one owner calls it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from yor_host.config.nav_params import FusionError as FusionError
from yor_host.config.nav_params import FusionParams as FusionParams
from yor_host.kinematics.se2 import SE2, Twist2d, wrap_angle

FloatArray = npt.NDArray[np.float64]

OK: Final[str] = "ok"
POSE_QUALITY: Final[str] = "pose_quality"  # SLAM reported degraded tracking (ok=False): ignored
STALE: Final[str] = "stale"  # older than the history: cannot be placed
GATED: Final[str] = "gated"  # Mahalanobis distance beyond gate_sigma (not a loop closure)
INVALID: Final[str] = "invalid"  # non-finite stamp or pose

# A hard cap on the history's length, whatever the stamps do (e.g. a stuck clock).
_MAX_EVENTS: Final[int] = 4096
_I3: Final[FloatArray] = np.eye(3)


def split_increment(delta: SE2, fraction: float) -> tuple[SE2, SE2]:
    """Split a body-frame increment at `fraction` (0..1) of its duration, assuming a constant
    body velocity over it: (first, rest) with first = exp(fraction * log(delta)) and
    first.compose(rest) == delta (to rounding)."""
    if not (math.isfinite(fraction) and 0.0 <= fraction <= 1.0):
        raise FusionError(f"fraction = {fraction!r} must be in [0, 1]", field="fraction")
    tw = delta.log()
    first = SE2.exp(Twist2d(tw.dx_m * fraction, tw.dy_m * fraction, tw.dtheta_rad * fraction))
    return first, first.inverse().compose(delta)


def _finite_number(value: object) -> bool:
    """A real, finite number (bools and strings are not)."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        return False
    return math.isfinite(value)


def _hx(x: FloatArray) -> FloatArray:
    return x


def _h_jacobian(_x: FloatArray) -> FloatArray:
    return _I3


def _residual(z: FloatArray, hx: FloatArray) -> FloatArray:
    y = z - hx
    y[2] = wrap_angle(float(y[2]))
    return y


def ekf_update(x: FloatArray, p: FloatArray, z: FloatArray,
               r: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The EKF measurement update for a direct measurement of the state (h(x) = x, H = I) with
    the heading residual wrapped: K = P (P + R)^-1, x + K y, and the covariance in Joseph form
    (I - K) P (I - K)^T + K R K^T, which stays symmetric positive definite under rounding.
    Returns the new (x, P); the inputs are not changed."""
    y = _residual(z, _hx(x))
    h = _h_jacobian(x)
    pht = p @ h.T
    k = pht @ np.linalg.inv(h @ pht + r)
    i_kh = _I3 - k @ h
    x_new: FloatArray = x + k @ y
    p_new: FloatArray = i_kh @ p @ i_kh.T + k @ r @ k.T
    return x_new, p_new


def _vec(p: SE2) -> FloatArray:
    return np.array((p.x, p.y, p.theta), dtype=np.float64)


def _sym(m: FloatArray) -> FloatArray:
    out: FloatArray = 0.5 * (m + m.T)
    return out


@dataclass(slots=True)
class _Event:
    """One history entry: an odometry increment ending at `stamp` (delta set) or a SLAM pose
    measured at `stamp` (slam set), with the state right after it."""

    stamp: float
    delta: SE2 | None
    slam: SE2 | None
    loop_closure: bool
    pose: SE2
    cov: FloatArray
    result: str = OK


class PoseFusion:
    """EKF of the base pose from odometry increments and (delayed) SLAM poses.

    `predict(delta_body, stamp)`: the odometry increment in the body frame since the previous
    call (or `reset`), ending at `stamp` [s]; non-finite input or a stamp earlier than the
    previous one raise FusionError (a ValueError) naming the field.
    `update_slam(pose, stamp, ok, loop_closure)`: a SLAM world pose at `stamp`; returns "ok",
    "pose_quality" (ok False: ignored), "stale" (older than history_s before the latest
    odometry), "gated" (outlier, not applied) or "invalid" (non-finite: nothing changes).
    """

    def __init__(self, params: FusionParams, initial: SE2, stamp: float) -> None:
        self.params = params
        s_xy, s_th = params.slam_sigma_xy_m, params.slam_sigma_theta_rad
        self._r: FloatArray = np.diag((s_xy * s_xy, s_xy * s_xy, s_th * s_th))
        self._events: list[_Event] = []
        self._pose = initial
        self._cov: FloatArray = self._r.copy()
        self._base_pose = initial
        self._base_cov: FloatArray = self._r.copy()
        self._base_stamp = 0.0
        self._odom_stamp = 0.0
        self.results: dict[str, int] = {}
        self.reset(initial, stamp)

    # -- state ---------------------------------------------------------------------------------

    @property
    def pose(self) -> SE2:
        """The current estimate (at `stamp`, including every SLAM pose received)."""
        return self._pose

    @property
    def covariance(self) -> FloatArray:
        """The current 3 x 3 covariance of (x, y, theta) [m^2, m rad, rad^2] (a copy)."""
        return self._cov.copy()

    @property
    def stamp(self) -> float:
        """Stamp [s] of the latest odometry increment (or of the reset)."""
        return self._odom_stamp

    @property
    def history_len(self) -> int:
        """Number of events (odometry increments and SLAM poses) kept for latency compensation."""
        return len(self._events)

    @property
    def oldest_stamp(self) -> float:
        """The earliest instant a SLAM pose may still be placed at [s]."""
        return max(self._base_stamp, self._odom_stamp - self.params.history_s)

    def reset(self, pose: SE2, stamp: float) -> None:
        """Start over at `pose` (covariance: one SLAM measurement's) at `stamp`; history cleared."""
        if not isinstance(pose, SE2):
            raise FusionError(f"pose must be an SE2, got {type(pose).__name__}", field="pose")
        self._check_stamp(stamp)
        self._events.clear()
        self._pose = self._base_pose = pose
        self._cov = self._r.copy()
        self._base_cov = self._r.copy()
        self._base_stamp = self._odom_stamp = float(stamp)

    # -- the two steps -------------------------------------------------------------------------

    def _process_noise(self, delta: SE2) -> FloatArray:
        p = self.params
        d = math.hypot(delta.x, delta.y)
        var_xy = p.odom_sigma_xy_per_m ** 2 * d + p.odom_sigma_floor_xy_m ** 2
        var_th = (p.odom_sigma_theta_per_rad ** 2 * abs(delta.theta)
                  + p.odom_sigma_floor_theta_rad ** 2)
        # Isotropic in x, y: the same in the body and the world frame.
        return np.diag((var_xy, var_xy, var_th))

    def _propagate(self, pose: SE2, cov: FloatArray, delta: SE2) -> tuple[SE2, FloatArray]:
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        f = np.array((
            (1.0, 0.0, -s * delta.x - c * delta.y),
            (0.0, 1.0, c * delta.x - s * delta.y),
            (0.0, 0.0, 1.0),
        ))
        return pose.compose(delta), _sym(f @ cov @ f.T + self._process_noise(delta))

    def _measure(self, pose: SE2, cov: FloatArray, z: SE2,
                 loop_closure: bool) -> tuple[SE2, FloatArray, str]:
        zv = _vec(z)
        y = _residual(zv, _vec(pose))
        if not loop_closure:
            s = cov + self._r
            d2 = float(y @ np.linalg.solve(s, y))
            if not d2 <= self.params.gate_sigma ** 2:
                return pose, cov, GATED
        prior = cov + np.outer(y, y) if loop_closure else cov
        x, p = ekf_update(_vec(pose), prior, zv, self._r)
        return SE2(float(x[0]), float(x[1]), float(x[2])), _sym(p), OK

    def _state_before(self, index: int) -> tuple[SE2, FloatArray]:
        if index == 0:
            return self._base_pose, self._base_cov
        ev = self._events[index - 1]
        return ev.pose, ev.cov

    def _replay(self, index: int) -> None:
        """Recompute the states of events[index:] from the state before events[index]."""
        pose, cov = self._state_before(index)
        for ev in self._events[index:]:
            if ev.delta is not None:
                pose, cov = self._propagate(pose, cov, ev.delta)
            else:
                assert ev.slam is not None
                pose, cov, ev.result = self._measure(pose, cov, ev.slam, ev.loop_closure)
            ev.pose, ev.cov = pose, cov
        self._pose, self._cov = pose, cov

    def _prune(self) -> None:
        cutoff = self._odom_stamp - self.params.history_s
        n = 0
        while n < len(self._events) and (self._events[n].stamp < cutoff
                                         or len(self._events) - n > _MAX_EVENTS):
            n += 1
        if n:
            last = self._events[n - 1]
            self._base_pose, self._base_cov, self._base_stamp = last.pose, last.cov, last.stamp
            del self._events[:n]

    @staticmethod
    def _check_stamp(stamp: float) -> None:
        if not _finite_number(stamp):
            raise FusionError(f"stamp = {stamp!r} must be a finite number [s]", field="stamp")

    @staticmethod
    def _odom(stamp: float, delta: SE2) -> _Event:
        return _Event(stamp, delta, None, False, delta, _I3)  # pose/cov set by the replay

    def predict(self, delta_body: SE2, stamp: float) -> None:
        """Apply the odometry increment `delta_body` (body frame, since the previous call),
        ending at `stamp` [s]."""
        if not isinstance(delta_body, SE2):
            raise FusionError(f"delta_body must be an SE2, got {type(delta_body).__name__}",
                              field="delta_body")
        for name in ("x", "y", "theta"):
            value = getattr(delta_body, name)
            if not math.isfinite(value):
                raise FusionError(f"delta_body.{name} = {value!r} must be finite",
                                  field=f"delta_body.{name}")
        self._check_stamp(stamp)
        t = float(stamp)
        if t < self._odom_stamp:
            raise FusionError(f"stamp = {t!r} is earlier than the previous odometry stamp "
                              f"{self._odom_stamp!r}", field="stamp")
        events = self._events
        k = len(events)
        while k and events[k - 1].delta is None and events[k - 1].stamp > self._odom_stamp:
            k -= 1  # SLAM poses stamped after the previous odometry: this increment covers some
        if k == len(events):
            pose, cov = self._propagate(self._pose, self._cov, delta_body)
            events.append(_Event(t, delta_body, None, False, pose, cov))
            self._pose, self._cov = pose, cov
        else:
            trailing = events[k:]
            del events[k:]
            prev, rest = self._odom_stamp, delta_body
            covered = False
            for ev in trailing:
                if not covered:
                    if ev.stamp >= t:
                        events.append(self._odom(t, rest))
                        covered = True
                    elif ev.stamp > prev:
                        piece, rest = split_increment(rest, (ev.stamp - prev) / (t - prev))
                        events.append(self._odom(ev.stamp, piece))
                        prev = ev.stamp
                events.append(ev)
            if not covered:
                events.append(self._odom(t, rest))
            self._replay(k)
        self._odom_stamp = t
        self._prune()

    def update_slam(self, pose: SE2, stamp: float, ok: bool = True,
                    loop_closure: bool = False) -> str:
        """Fuse the SLAM world pose `pose` measured at `stamp` [s]; returns what happened."""
        if not isinstance(pose, SE2) or not all(
                math.isfinite(v) for v in (pose.x, pose.y, pose.theta)):
            return self._count(INVALID)
        if not _finite_number(stamp):
            return self._count(INVALID)
        if not ok:
            return self._count(POSE_QUALITY)
        t = float(stamp)
        if t < self.oldest_stamp:
            return self._count(STALE)
        events = self._events
        i = len(events)
        while i and events[i - 1].stamp > t:
            i -= 1
        ev = _Event(t, None, pose, loop_closure, pose, _I3)
        nxt = events[i] if i < len(events) else None
        start = events[i - 1].stamp if i else self._base_stamp
        if nxt is not None and nxt.delta is not None and start < t < nxt.stamp:
            first, rest = split_increment(nxt.delta, (t - start) / (nxt.stamp - start))
            events[i] = self._odom(t, first)
            events[i + 1:i + 1] = [ev, self._odom(nxt.stamp, rest)]
            self._replay(i)
        else:
            events.insert(i, ev)
            self._replay(i)
        if len(events) > _MAX_EVENTS:
            self._prune()
        return self._count(ev.result)

    def _count(self, result: str) -> str:
        self.results[result] = self.results.get(result, 0) + 1
        return result


__all__ = ["FusionError", "FusionParams", "PoseFusion", "split_increment"]
