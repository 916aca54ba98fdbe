"""Simulated VIO SLAM: schedule, latency, noise, drift growth, loop closure, tracking loss."""

from __future__ import annotations

import dataclasses
import itertools
import math
import statistics
from collections.abc import Callable

import pytest

from hil_sim.slam_sim import SimulatedSlam, SlamNoise, SlamPose, SlamSimError
from yor_host.kinematics.se2 import SE2

Truth = Callable[[float], SE2]


def linear(t: float) -> SE2:
    """Constant body motion in the world, linear in t in every coordinate (interpolation exact)."""
    return SE2(0.3 * t, -0.1 * t, 0.2 * t)


def circle(radius: float, speed: float) -> Truth:
    """Counter-clockwise circle through the origin, heading along the path."""
    w = speed / radius

    def f(t: float) -> SE2:
        a = w * t
        return SE2(radius * math.sin(a), radius * (1.0 - math.cos(a)), a)

    return f


def run(slam: SimulatedSlam, truth: Truth, seconds: float, dt: float,
        t0: float = 0.0) -> list[SlamPose]:
    out: list[SlamPose] = []
    for i in range(round(seconds / dt) + 1):
        t = t0 + i * dt
        out.extend(slam.step(t, truth(t)))
    return out


def test_zero_noise_is_the_truth_late_by_the_latency() -> None:
    noise = SlamNoise.perfect(latency_s=0.03)
    for dt in (0.001, 0.01):  # 1 kHz and 100 Hz with catch-up
        poses = run(SimulatedSlam(noise, seed=0), linear, 3.0, dt)
        assert poses
        for p in poses:
            assert p.published_at - p.stamp == pytest.approx(0.03, abs=1e-12)
            want = linear(p.stamp)
            assert p.ok and not p.loop_closure
            assert p.pose.x == pytest.approx(want.x, abs=1e-9)
            assert p.pose.y == pytest.approx(want.y, abs=1e-9)
            assert p.pose.theta == pytest.approx(want.theta, abs=1e-9)
        assert poses[0].stamp >= 0.0  # never a pose from before the first truth


def test_origin_expresses_poses_in_the_map_frame() -> None:
    origin = SE2(1.0, 2.0, 0.5)
    slam = SimulatedSlam(SlamNoise.perfect(), seed=0, origin=origin)
    for p in run(slam, linear, 1.0, 0.01):
        want = origin.inverse().compose(linear(p.stamp))
        assert (p.pose.x, p.pose.y) == pytest.approx((want.x, want.y), abs=1e-9)
        assert p.pose.theta == pytest.approx(want.theta, abs=1e-9)


def test_publish_rate_is_120_hz_whatever_the_call_rate() -> None:
    noise = SlamNoise()
    fast = run(SimulatedSlam(noise, seed=3), circle(1.0, 0.35), 5.0, 0.001)
    slow = run(SimulatedSlam(noise, seed=3), circle(1.0, 0.35), 5.0, 0.01)
    for poses in (fast, slow):
        gaps = [b.published_at - a.published_at for a, b in itertools.pairwise(poses)]
        assert all(g == pytest.approx(1.0 / 120.0, abs=1e-9) for g in gaps)
        # 5 s at 120 Hz, less the first latency (no truth before t = 0)
        assert len(poses) == pytest.approx(120 * (5.0 - 0.03), abs=1.5)
    # same stream, same draws: only the truth interpolation differs (1 kHz vs 100 Hz samples)
    assert len(fast) == len(slow)
    for a, b in zip(fast, slow, strict=True):
        assert a.published_at == b.published_at
        assert a.pose.x == pytest.approx(b.pose.x, abs=1e-4)


def test_deterministic_for_a_seed() -> None:
    a = run(SimulatedSlam(SlamNoise(), seed=5), circle(1.0, 0.5), 3.0, 0.01)
    b = run(SimulatedSlam(SlamNoise(), seed=5), circle(1.0, 0.5), 3.0, 0.01)
    c = run(SimulatedSlam(SlamNoise(), seed=6), circle(1.0, 0.5), 3.0, 0.01)
    assert a == b
    assert a != c


def test_white_noise_has_its_sigma() -> None:
    noise = dataclasses.replace(SlamNoise.perfect(), sigma_xy_m=0.004, sigma_theta_rad=0.003)
    still = SE2(0.5, -0.2, 0.1)
    poses = run(SimulatedSlam(noise, seed=2), lambda t: still, 20.0, 0.01)
    xs = [p.pose.x - still.x for p in poses]
    ths = [p.pose.theta - still.theta for p in poses]
    assert statistics.pstdev(xs) == pytest.approx(0.004, rel=0.1)
    assert statistics.pstdev(ths) == pytest.approx(0.003, rel=0.1)
    assert abs(statistics.fmean(xs)) < 0.0005


def test_drift_spread_grows_as_the_square_root_of_distance() -> None:
    # straight line at 8 m/s (the drift depends on the path, not the speed), no closures
    noise = dataclasses.replace(SlamNoise(), sigma_xy_m=0.0, sigma_theta_rad=0.0,
                                drift_theta_per_m=0.0, loop_closure_radius_m=0.0)
    at_2m: list[float] = []
    at_8m: list[float] = []
    for seed in range(150):
        slam = SimulatedSlam(noise, seed=seed)
        for i in range(121):  # 1 s at 120 Hz calls: 8 m
            t = i / 120.0
            truth = SE2(8.0 * t, 0.0, 0.0)
            slam.step(t, truth)
            if i == 30:
                at_2m.append(slam.error(truth).y)
            elif i == 120:
                at_8m.append(slam.error(truth).y)
    s2, s8 = statistics.pstdev(at_2m), statistics.pstdev(at_8m)
    assert s8 / s2 == pytest.approx(2.0, rel=0.2)  # sqrt(8 / 2)
    assert s8 == pytest.approx(noise.drift_xy_per_m * math.sqrt(8.0 - 8.0 * 0.03), rel=0.2)


def test_rotation_alone_drifts_the_heading() -> None:
    noise = dataclasses.replace(SlamNoise.perfect(), drift_theta_per_rad=0.01)
    finals = []
    for seed in range(100):
        slam = SimulatedSlam(noise, seed=seed)
        run(slam, lambda t: SE2(0.0, 0.0, 1.0 * t), 4.0, 0.01)  # turn in place, ~4 rad
        finals.append(slam.drift.theta)
        assert math.hypot(slam.error(SE2()).x, slam.error(SE2()).y) < 1e-12  # no jump in place
    assert statistics.pstdev(finals) == pytest.approx(0.01 * math.sqrt(4.0 - 0.03), rel=0.25)


def closing_noise(fraction: float) -> SlamNoise:
    return dataclasses.replace(SlamNoise.perfect(), drift_xy_per_m=0.05, loop_closure_radius_m=0.3,
                               loop_closure_fraction=fraction)


def test_loop_closure_on_return_removes_the_drift_and_is_flagged() -> None:
    truth = circle(1.0, 0.5)  # 2 pi m around, back at the start after 12.6 s
    slam = SimulatedSlam(closing_noise(1.0), seed=11)
    before = after = None
    closure: SlamPose | None = None
    previous: SlamPose | None = None
    for i in range(1400):
        t = i * 0.01
        for p in slam.step(t, truth(t)):
            if p.loop_closure and closure is None:
                closure, before = p, previous
                after = slam.error(truth(p.stamp))
            previous = p
        if closure is not None and before is not None and i > 1300:
            break
    assert closure is not None and before is not None and after is not None
    assert slam.loop_closures >= 1
    # it closed against the first keyframe (laid at the start with no drift): back to the truth
    assert math.hypot(closure.pose.x - truth(closure.stamp).x,
                      closure.pose.y - truth(closure.stamp).y) < 1e-9
    err_before = math.hypot(before.pose.x - truth(before.stamp).x,
                            before.pose.y - truth(before.stamp).y)
    assert err_before > 0.01  # 0.05 m/sqrt(m) over ~6 m: the drift was there
    assert math.hypot(after.x, after.y) < 1e-9
    # the pose jumps at the closure by (about) the removed drift
    jump = math.hypot(closure.pose.x - before.pose.x, closure.pose.y - before.pose.y)
    assert jump > 0.5 * err_before
    # a closure happens near a keyframe laid >= loop_min_path_m ago
    assert slam.path_length_m >= slam.noise.loop_min_path_m
    assert math.hypot(truth(closure.stamp).x, truth(closure.stamp).y) <= 0.3 + 1e-9


def test_partial_closure_removes_that_fraction() -> None:
    truth = circle(1.0, 0.5)
    slam = SimulatedSlam(closing_noise(0.5), seed=11)
    last_drift = slam.drift
    for i in range(1700):
        t = i / 120.0  # one pose per call
        d_before = slam.drift
        poses = slam.step(t, truth(t))
        if any(p.loop_closure for p in poses):
            # the first keyframe has no drift: half of it is gone (up to one stamp's walk, 3 mm)
            d_after = slam.drift
            assert math.hypot(d_before.x, d_before.y) > 0.05
            assert math.hypot(d_after.x, d_after.y) == pytest.approx(
                0.5 * math.hypot(d_before.x, d_before.y), rel=0.05)
            break
        last_drift = slam.drift
    else:
        pytest.fail("no loop closure")
    assert math.hypot(last_drift.x, last_drift.y) > 0.01


def test_no_closure_without_revisiting() -> None:
    slam = SimulatedSlam(closing_noise(1.0), seed=1)
    poses = run(slam, lambda t: SE2(0.5 * t, 0.0, 0.0), 20.0, 0.01)  # 10 m straight
    assert not any(p.loop_closure for p in poses)
    assert slam.loop_closures == 0
    assert slam.keyframe_count == pytest.approx(10 / slam.noise.keyframe_spacing_m, abs=2)


def test_tracking_loss_windows_publish_not_ok_and_frozen() -> None:
    noise = dataclasses.replace(SlamNoise(), tracking_loss=((1.0, 1.5), (3.0, 3.2)))
    slam = SimulatedSlam(noise, seed=4)
    poses = run(slam, circle(1.0, 0.35), 4.0, 0.01)
    lost = [p for p in poses if not p.ok]
    assert lost
    assert all(1.0 <= p.stamp < 1.5 or 3.0 <= p.stamp < 3.2 for p in lost)
    assert len(lost) == pytest.approx(120 * 0.7, abs=2)
    # frozen at the last good pose; good again afterwards
    for window in ((1.0, 1.5), (3.0, 3.2)):
        last_ok = max((p for p in poses if p.ok and p.stamp < window[0]), key=lambda p: p.stamp)
        for p in poses:
            if window[0] <= p.stamp < window[1]:
                assert p.pose == last_ok.pose
    assert all(p.ok for p in poses if p.stamp >= 3.2)
    assert slam.tracking_ok(1.2) is False and slam.tracking_ok(1.5) is True


def test_bad_input_is_refused() -> None:
    with pytest.raises(SlamSimError, match="rate_hz"):
        SlamNoise(rate_hz=0.0)
    with pytest.raises(SlamSimError, match="loop_closure_fraction"):
        SlamNoise(loop_closure_fraction=1.5)
    with pytest.raises(SlamSimError, match="tracking_loss"):
        SlamNoise(tracking_loss=((2.0, 1.0),))
    with pytest.raises(SlamSimError, match="sigma_xy_m"):
        SlamNoise(sigma_xy_m=-1.0)
    slam = SimulatedSlam(SlamNoise(), seed=0)
    slam.step(1.0, SE2())
    with pytest.raises(SlamSimError, match="backwards"):
        slam.step(0.5, SE2())
    with pytest.raises(SlamSimError, match="finite"):
        slam.step(math.nan, SE2())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_repeated_loops_keep_closing_on_a_consistent_map(seed: int) -> None:
    """Each return to the start of a 2 m square, driven ten times with turns, closes back to near
    zero drift. (The tally's own regression -- closures re-correcting keyframes an earlier
    closure had pinned, ~5 cm of drift from loop 3 on -- needs the tally route: it is the
    ten-loop test in tests/sim/test_nav_demo.py, behind -m slow.)"""
    slam = SimulatedSlam(SlamNoise(), seed)
    corners = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0)]
    t, dt, v = 0.0, 0.01, 0.35
    returns = []
    for _ in range(10):
        for (x0, y0), (x1, y1) in itertools.pairwise(corners):
            yaw = math.atan2(y1 - y0, x1 - x0)  # facing along the leg (turns drift the heading)
            n = int(math.dist((x0, y0), (x1, y1)) / (v * dt))
            for k in range(1, n + 1):
                t += dt
                a = k / n
                slam.step(t, SE2(x0 + a * (x1 - x0), y0 + a * (y1 - y0), yaw))
        for k in range(1, 51):  # turn back to the start heading, standing at the start
            t += dt
            slam.step(t, SE2(0.0, 0.0, -0.5 * math.pi * (1.0 - k / 50)))
        e = slam.error(SE2(0.0, 0.0, 0.0))
        returns.append(math.hypot(e.x, e.y))
    assert slam.loop_closures >= 10
    assert max(returns) < 0.015, [round(r, 4) for r in returns]
