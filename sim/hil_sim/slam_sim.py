"""Simulated visual-inertial SLAM: the ZED 2i's base pose at 120 Hz, late, noisy, drifting.

What the host sees from the Jetson's SLAM (paper, "SLAM and Navigation"): a pose stream at
120 fps with a timestamp, produced by VIO with loop closure, whose positional accuracy the paper
quotes as 50 mm. This module turns the simulator's ground truth into such a stream.

Model (each published pose)
---------------------------
* Schedule: poses are published at ``k / rate_hz`` (k = 1, 2, ...). A pose published at
  ``published_at`` describes the robot at ``stamp = published_at - latency_s``; the truth at the
  stamp is interpolated from a short history of the `step` calls (linear in x, y, shortest arc
  in yaw). Call `step` at least as often as ``rate_hz`` or slower with catch-up (e.g. 100 Hz):
  every pose whose publication time falls in ``(previous t, t]`` is returned, so the stream is
  the same whatever the call rate.
* Estimate ``= drift o truth``: ``drift`` is an SE(2) transform in the world frame. Between two
  stamps it takes a random-walk increment proportional to the motion (variance linear in the
  distance travelled and the rotation turned, so its spread grows as sqrt(distance)): a
  translation ``N(0, drift_xy_per_m^2 ds)`` per axis and a heading error
  ``N(0, drift_theta_per_m^2 ds + drift_theta_per_rad^2 |dpsi|)``. The heading error rotates the
  frame about the current estimate, so it bends the motion that follows instead of making the
  pose jump.
* Keyframes: one is laid every ``keyframe_spacing_m`` of path where no earlier keyframe lies
  within ``keyframe_spacing_m`` (the SLAM re-uses its map where it has one), remembering the
  drift of that moment. A loop closure: the robot (truly) within ``loop_closure_radius_m`` of a
  keyframe laid at least ``loop_min_path_m`` of path ago, and at least ``loop_cooldown_m`` of path
  since the previous closure. The oldest such keyframe wins; the drift moves
  ``loop_closure_fraction`` of the way back to that keyframe's drift (1.0: exactly), i.e. the
  closure removes the drift accumulated since the keyframe, never the drift the keyframe itself
  was laid with. The first pose after a closure carries ``loop_closure=True`` and jumps.
* White noise ``N(0, sigma_xy_m^2)`` on x and y and ``N(0, sigma_theta_rad^2)`` on the heading of
  each published pose (it does not accumulate).
* Tracking loss: for stamps inside a ``tracking_loss`` window ``[start_s, end_s)`` the pose is
  published with ``ok=False`` and frozen at the last good estimate (as the ZED SDK's tracking
  state "searching"); drift keeps accumulating with the motion, no closure happens, and tracking
  resumes at ``end_s`` with whatever drift the motion produced.
* Frames: published poses are the *base* pose (camera-to-base already applied, as the host
  receives it), in the SLAM map frame: ``map_T_base = origin^-1 o estimate`` where ``origin`` is
  the map frame's pose in the simulator's world (``SE2()``: map = world; the truth at start: the
  ZED convention that the map starts where the camera started).

Deterministic for a seed: each published pose draws the same six normals whatever the noise
settings and the `step` call rate.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from yor_host.core.errors import RefusedError
from yor_host.kinematics.se2 import SE2

# How much truth history `step` keeps beyond the latency [project choice]: enough for any stamp
# the next call can ask for at a >= 10 Hz call rate.
_HISTORY_MARGIN_S = 0.2


class SlamSimError(RefusedError):
    """A bad SLAM noise parameter or a bad `step` call (time going backwards, non-finite pose)."""


@dataclass(frozen=True)
class SlamNoise:
    """Noise, drift and loop-closure model of the simulated SLAM (SI units, rad).

    Sources: ``rate_hz`` is the paper's ("streams the base pose ... at 120 fps"). Everything else
    is a project choice or estimate, sized against two published figures: the paper's "positional
    accuracy (50 mm) of our SLAM pipeline" and the ZED 2i datasheet's visual-odometry drift of
    about 0.35 % of distance in translation and 0.005 deg/m in rotation (as recalled, not
    re-verified here). A random walk of 0.01 m/sqrt(m) gives 28 mm after an 8 m loop without
    closure (0.35 % of 8 m), and 0.09 m after 80 m: the loop closures keep it within 50 mm.
    """

    rate_hz: float = 120.0  # paper: pose at 120 fps
    latency_s: float = 0.03  # [estimate] ZED capture-to-pose (~1 frame at 60 fps) + transport
    sigma_xy_m: float = 0.002  # [project choice] white jitter per pose, each axis
    sigma_theta_rad: float = 0.002  # [project choice] white heading jitter per pose
    # random-walk drift: std after 1 m (after d metres: x sqrt(d / 1 m)), each axis [project
    # choice, sized to the datasheet's 0.35 % over an 8 m loop; see the class docstring]
    drift_xy_per_m: float = 0.01
    # heading drift: std after turning 1 rad (rad/sqrt(rad)) and after 1 m of path (rad/sqrt(m))
    # [project choice; the datasheet's 0.005 deg/m is ~1e-4 rad/m, the turn term dominates]
    drift_theta_per_rad: float = 0.002
    drift_theta_per_m: float = 0.0005
    loop_closure_radius_m: float = 0.3  # [project choice] revisit distance that closes a loop
    loop_closure_fraction: float = 1.0  # [project choice] 1.0: back to the keyframe's drift
    keyframe_spacing_m: float = 0.5  # [project choice] path between keyframes
    loop_min_path_m: float = 3.0  # [project choice] path since a keyframe before it can close
    loop_cooldown_m: float = 1.0  # [project choice] path between two closures
    tracking_loss: tuple[tuple[float, float], ...] = ()  # (start_s, end_s) windows, ok=False

    def __post_init__(self) -> None:
        for name in ("rate_hz", "keyframe_spacing_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise SlamSimError(f"SlamNoise.{name} must be finite and > 0, got {value!r}")
        for name in ("latency_s", "sigma_xy_m", "sigma_theta_rad", "drift_xy_per_m",
                     "drift_theta_per_rad", "drift_theta_per_m", "loop_closure_radius_m",
                     "loop_min_path_m", "loop_cooldown_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise SlamSimError(f"SlamNoise.{name} must be finite and >= 0, got {value!r}")
        if not 0.0 <= self.loop_closure_fraction <= 1.0:
            raise SlamSimError(
                f"SlamNoise.loop_closure_fraction must be in [0, 1], got "
                f"{self.loop_closure_fraction!r}"
            )
        for window in self.tracking_loss:
            if (len(window) != 2 or not all(math.isfinite(v) for v in window)
                    or window[0] >= window[1]):
                raise SlamSimError(
                    f"SlamNoise.tracking_loss windows are (start_s, end_s) with start < end, "
                    f"got {window!r}"
                )

    @staticmethod
    def perfect(latency_s: float = 0.03, rate_hz: float = 120.0) -> SlamNoise:
        """No noise, no drift, no closures: the truth, late by `latency_s`."""
        return SlamNoise(rate_hz=rate_hz, latency_s=latency_s, sigma_xy_m=0.0,
                         sigma_theta_rad=0.0, drift_xy_per_m=0.0, drift_theta_per_rad=0.0,
                         drift_theta_per_m=0.0, loop_closure_radius_m=0.0)


@dataclass(frozen=True)
class SlamPose:
    """One published SLAM pose: the base in the map frame at `stamp`, received at `published_at`."""

    stamp: float  # s, the time the pose refers to (published_at - latency)
    published_at: float  # s, the time it is published
    pose: SE2  # map_T_base
    ok: bool  # tracking good (False inside a tracking-loss window)
    loop_closure: bool  # the first pose after a loop closure (the estimate jumped)


@dataclass
class _Keyframe:
    x: float
    y: float
    path_m: float  # path length when laid
    drift: tuple[float, float, float]


@dataclass
class _TruthHistory:
    t: deque[float] = field(default_factory=deque)
    x: deque[float] = field(default_factory=deque)
    y: deque[float] = field(default_factory=deque)
    yaw: deque[float] = field(default_factory=deque)

    def append(self, t: float, pose: SE2) -> None:
        self.t.append(t)
        self.x.append(pose.x)
        self.y.append(pose.y)
        self.yaw.append(pose.theta)

    def trim(self, keep_from: float) -> None:
        # keep one sample at or before keep_from so interpolation there still has a left side
        while len(self.t) >= 2 and self.t[1] <= keep_from:
            self.t.popleft()
            self.x.popleft()
            self.y.popleft()
            self.yaw.popleft()

    def at(self, t: float) -> tuple[float, float, float]:
        ts = self.t
        if t <= ts[0]:
            return self.x[0], self.y[0], self.yaw[0]
        if t >= ts[-1]:
            return self.x[-1], self.y[-1], self.yaw[-1]
        i = bisect.bisect_right(ts, t)  # ts[i-1] <= t < ts[i]
        t0, t1 = ts[i - 1], ts[i]
        a = (t - t0) / (t1 - t0)
        x = self.x[i - 1] + a * (self.x[i] - self.x[i - 1])
        y = self.y[i - 1] + a * (self.y[i] - self.y[i - 1])
        dyaw = math.remainder(self.yaw[i] - self.yaw[i - 1], 2.0 * math.pi)
        return x, y, self.yaw[i - 1] + a * dyaw


class SimulatedSlam:
    """The SLAM pose stream for one run: feed it the truth with `step`, get the published poses."""

    def __init__(self, noise: SlamNoise, seed: int, origin: SE2 | None = None) -> None:
        self.noise = noise
        self.origin = SE2() if origin is None else origin
        self._origin_inv = self.origin.inverse()
        self._rng = np.random.default_rng(seed)
        self._history = _TruthHistory()
        self._last_t: float | None = None
        self._t_first = 0.0
        self._next_k = 1
        # drift (world frame), path integrals, last truth at a stamp
        self._dx = 0.0
        self._dy = 0.0
        self._dtheta = 0.0
        self._path_m = 0.0
        self._turn_rad = 0.0
        self._prev_truth: tuple[float, float, float] | None = None
        self._keyframes: list[_Keyframe] = []
        self._path_at_last_keyframe = -math.inf
        self._path_at_last_closure = -math.inf
        self._last_ok_pose: SE2 | None = None
        self._closures = 0
        self._loss = sorted(noise.tracking_loss)

    # -- read-outs (tests, reports) ---------------------------------------------------------------

    @property
    def drift(self) -> SE2:
        """The accumulated drift D (world frame): estimate = D o truth (noise excluded)."""
        return SE2(self._dx, self._dy, self._dtheta)

    def error(self, true_pose: SE2) -> SE2:
        """The drift's effect at `true_pose`: (estimate - truth) in x, y [m] and heading [rad]."""
        est = self.drift.compose(true_pose)
        return SE2(est.x - true_pose.x, est.y - true_pose.y, est.theta - true_pose.theta)

    @property
    def path_length_m(self) -> float:
        """Path travelled (truth, at the stamps so far)."""
        return self._path_m

    @property
    def rotation_rad(self) -> float:
        """Rotation turned (|dyaw| summed, truth at the stamps so far)."""
        return self._turn_rad

    @property
    def loop_closures(self) -> int:
        """How many loop closures happened so far."""
        return self._closures

    @property
    def keyframe_count(self) -> int:
        return len(self._keyframes)

    def tracking_ok(self, stamp: float) -> bool:
        """False when `stamp` lies in a tracking-loss window [start_s, end_s)."""
        return not any(start <= stamp < end for start, end in self._loss)

    # -- the stream -------------------------------------------------------------------------------

    def step(self, t: float, true_pose: SE2) -> list[SlamPose]:
        """Record the truth at `t`; return the poses published in (previous t, t], oldest first."""
        if not math.isfinite(t):
            raise SlamSimError(f"SimulatedSlam.step: t must be finite, got {t!r}")
        if self._last_t is not None and t < self._last_t:
            raise SlamSimError(
                f"SimulatedSlam.step: time went backwards ({t!r} < {self._last_t!r})"
            )
        if self._last_t is None:
            self._t_first = t
            # the first publication whose stamp has truth: published_at - latency >= t_first
            first = math.ceil((t + self.noise.latency_s) * self.noise.rate_hz - 1e-9)
            self._next_k = max(1, first)
        self._history.append(t, true_pose)
        self._last_t = t

        out: list[SlamPose] = []
        period_k = self.noise.rate_hz
        while True:
            published_at = self._next_k / period_k
            if published_at > t + 1e-12:
                break
            self._next_k += 1
            stamp = published_at - self.noise.latency_s
            out.append(self._publish(stamp, published_at))
        self._history.trim(t - self.noise.latency_s - _HISTORY_MARGIN_S)
        return out

    def _publish(self, stamp: float, published_at: float) -> SlamPose:
        n = self.noise
        x, y, yaw = self._history.at(stamp)
        z = self._rng.standard_normal(6).tolist()
        ok = self.tracking_ok(stamp)

        # motion since the previous stamp drives the random walk
        if self._prev_truth is not None:
            px, py, pyaw = self._prev_truth
            ds = math.hypot(x - px, y - py)
            dpsi = abs(math.remainder(yaw - pyaw, 2.0 * math.pi))
            self._path_m += ds
            self._turn_rad += dpsi
            self._random_walk(x, y, yaw, ds, dpsi, z[0], z[1], z[2])
        self._prev_truth = (x, y, yaw)

        closure = False
        if ok:
            closure = self._maybe_close(x, y)
            self._maybe_keyframe(x, y)

        if ok:
            est = SE2(self._dx, self._dy, self._dtheta).compose(SE2(x, y, yaw))
            noisy = SE2(est.x + n.sigma_xy_m * z[3], est.y + n.sigma_xy_m * z[4],
                        est.theta + n.sigma_theta_rad * z[5])
            pose = self._origin_inv.compose(noisy)
            self._last_ok_pose = pose
        elif self._last_ok_pose is not None:
            pose = self._last_ok_pose
        else:  # lost from the start: the map origin, as the ZED before it initialises
            pose = SE2()
        return SlamPose(stamp=stamp, published_at=published_at, pose=pose, ok=ok,
                        loop_closure=closure)

    def _random_walk(self, x: float, y: float, yaw: float, ds: float, dpsi: float,
                     z0: float, z1: float, z2: float) -> None:
        n = self.noise
        if ds == 0.0 and dpsi == 0.0:
            return
        sxy = n.drift_xy_per_m * math.sqrt(ds)
        sth = math.sqrt(n.drift_theta_per_m ** 2 * ds + n.drift_theta_per_rad ** 2 * dpsi)
        ex, ey, eth = sxy * z0, sxy * z1, sth * z2
        # current estimate's position: the heading increment rotates about it
        c, s = math.cos(self._dtheta), math.sin(self._dtheta)
        px = self._dx + c * x - s * y
        py = self._dy + s * x + c * y
        ce, se = math.cos(eth), math.sin(eth)
        tx = ex + px - (ce * px - se * py)
        ty = ey + py - (se * px + ce * py)
        # D <- delta o D, delta = (tx, ty, eth)
        dx, dy = self._dx, self._dy
        self._dx = tx + ce * dx - se * dy
        self._dy = ty + se * dx + ce * dy
        self._dtheta = math.remainder(self._dtheta + eth, 2.0 * math.pi)

    def _maybe_close(self, x: float, y: float) -> bool:
        n = self.noise
        if n.loop_closure_radius_m <= 0.0:
            return False
        if self._path_m - self._path_at_last_closure < n.loop_cooldown_m:
            return False
        r2 = n.loop_closure_radius_m ** 2
        for kf in self._keyframes:  # laid in order: the first match is the oldest
            if self._path_m - kf.path_m < n.loop_min_path_m:
                break  # later keyframes are more recent still
            if (kf.x - x) ** 2 + (kf.y - y) ** 2 <= r2:
                f = n.loop_closure_fraction
                kx, ky, kth = kf.drift
                self._correct_loop(kf, f)
                self._dx += f * (kx - self._dx)
                self._dy += f * (ky - self._dy)
                self._dtheta = math.remainder(
                    self._dtheta + f * math.remainder(kth - self._dtheta, 2.0 * math.pi),
                    2.0 * math.pi,
                )
                self._path_at_last_closure = self._path_m
                self._closures += 1
                return True
        return False

    def _correct_loop(self, anchor: _Keyframe, f: float) -> None:
        """What a pose-graph optimisation does on a closure, to first order: the keyframes laid
        since the trajectory was last pinned -- by the previous closure, or by `anchor` if that
        is more recent -- take a share of the correction that grows linearly with the path from
        there (none at the pin, the whole closure at the current pose), so a later visit to one
        of them closes on a corrected map rather than on the drift it was laid with. Keyframes
        laid before the pin were corrected by an earlier closure and are left alone."""
        start = max(anchor.path_m, self._path_at_last_closure)
        span = self._path_m - start
        if span <= 0.0:
            return
        ax, ay, ath = anchor.drift
        cx, cy = ax - self._dx, ay - self._dy
        cth = math.remainder(ath - self._dtheta, 2.0 * math.pi)
        for kf in self._keyframes:
            if kf.path_m <= start:
                continue
            w = f * (kf.path_m - start) / span
            dx, dy, dth = kf.drift
            kf.drift = (dx + w * cx, dy + w * cy, math.remainder(dth + w * cth, 2.0 * math.pi))

    def _maybe_keyframe(self, x: float, y: float) -> None:
        spacing = self.noise.keyframe_spacing_m
        if self._path_m - self._path_at_last_keyframe < spacing:
            return
        s2 = spacing * spacing
        if any((kf.x - x) ** 2 + (kf.y - y) ** 2 < s2 for kf in self._keyframes):
            return
        self._keyframes.append(
            _Keyframe(x, y, self._path_m, (self._dx, self._dy, self._dtheta))
        )
        self._path_at_last_keyframe = self._path_m
