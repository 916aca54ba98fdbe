"""The EE held in the world: exact under base translation, yaw and lift motion; the paper's filter
(alpha = 1 - exp(-dt / tau)) on the SLAM's correction of the odometry, so the base's own motion is
followed at once and a correction (noise, a jump) is smoothed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from yor_client.poses import pq_to_pose

from yor_host.arm.world_hold import ODOMETRY_ANCHORED, HoldSmoothing, WorldHold, world_t_base
from yor_host.kinematics.se2 import SE2


def lift_top(travel: float) -> np.ndarray:
    return np.array([0.05, -0.02, 0.60 + travel])  # an off-centre lift: the offset matters


EE_POS = np.array([0.30, 0.20, -0.05])
EE_QUAT = np.array([0.0, 0.7071067811865476, 0.7071067811865476, 0.0])
poses = st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi))
travels = st.floats(0.0, 0.64)


def world_of(base: tuple[float, float, float], travel: float, pos: np.ndarray,
             quat: np.ndarray) -> np.ndarray:
    b_l = np.eye(4)
    b_l[:3, 3] = lift_top(travel)
    return world_t_base(*base) @ b_l @ pq_to_pose(pos, quat)


@given(poses, poses, travels, st.lists(st.tuples(poses, travels), min_size=1, max_size=5))
def test_a_base_moving_by_its_odometry_keeps_the_ee_exactly_where_it_was_in_the_world(
        start: tuple[float, float, float], odom0: tuple[float, float, float], travel0: float,
        moves: list[tuple[tuple[float, float, float], float]]) -> None:
    """Whatever the odometry frame (``odom0``), a motion the odometry and the fused pose agree
    on is compensated at once, smoothing or not."""
    h = WorldHold(lift_top)
    h.start(0.0, start, odom0, travel0, EE_POS, EE_QUAT)
    want = world_of(start, travel0, EE_POS, EE_QUAT)
    corr = SE2(*start).compose(SE2(*odom0).inverse())  # world_T_odom, unchanged by the motion
    for k, (base, travel) in enumerate(moves, 1):
        odom = corr.inverse().compose(SE2(*base))
        pos, quat = h.step(0.01 * k, base, (odom.x, odom.y, odom.theta), travel)
        assert world_of(base, travel, pos, quat) == pytest.approx(want, abs=1e-9)


def test_a_slam_correction_sideways_moves_the_target_by_alpha_then_settles() -> None:
    h = WorldHold(lift_top)
    h.start(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.1, EE_POS, EE_QUAT)
    dt = 1 / 120
    # The fused pose jumps 10 cm to the left, the odometry did not move: a correction.
    pos, _ = h.step(dt, (0.0, 0.10, 0.0), (0.0, 0.0, 0.0), 0.1)
    alpha = 1.0 - math.exp(-dt / 0.20)
    assert pos - EE_POS == pytest.approx([0.0, -0.10 * alpha, 0.0], abs=1e-12)
    for k in range(2, 600):  # 5 s: settled
        pos, quat = h.step(k * dt, (0.0, 0.10, 0.0), (0.0, 0.0, 0.0), 0.1)
    assert pos == pytest.approx(EE_POS - [0.0, 0.10, 0.0], abs=1e-6)
    assert quat == pytest.approx(EE_QUAT, abs=1e-9)


def test_a_yaw_correction_turns_the_target_by_its_own_time_constant() -> None:
    h = WorldHold(lift_top, HoldSmoothing(0.0, 0.30))
    h.start(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, EE_POS, EE_QUAT)
    pos, quat = h.step(0.01, (0.0, 0.0, 0.2), (0.0, 0.0, 0.0), 0.0)
    used = 0.2 * (1.0 - math.exp(-0.01 / 0.30))
    want_pos, want_quat = h.target_for((0.0, 0.0, used), 0.0)
    assert pos == pytest.approx(want_pos, abs=1e-12) and quat == pytest.approx(want_quat)
    # The same turn by odometry is compensated at once.
    h2 = WorldHold(lift_top, HoldSmoothing(0.0, 0.30))
    h2.start(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, EE_POS, EE_QUAT)
    pos2, quat2 = h2.step(0.01, (0.0, 0.0, 0.2), (0.0, 0.0, 0.2), 0.0)
    want2 = h2.target_for((0.0, 0.0, 0.2), 0.0)
    assert pos2 == pytest.approx(want2[0], abs=1e-12) and quat2 == pytest.approx(want2[1])


def test_without_odometry_the_whole_pose_is_smoothed_as_the_papers_target() -> None:
    h = WorldHold(lift_top)
    h.start(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, EE_POS, EE_QUAT)
    pos, _ = h.step(0.05, (0.04, 0.0, 0.0), (0.04, 0.0, 0.0), 0.0)  # with odometry: at once
    assert pos == pytest.approx(EE_POS - [0.04, 0.0, 0.0], abs=1e-12)
    g = WorldHold(lift_top)
    g.start(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, EE_POS, EE_QUAT)
    pos, _ = g.step(0.05, (0.04, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)  # none: smoothed
    assert pos[0] == pytest.approx(EE_POS[0] - 0.04 * (1.0 - math.exp(-0.05 / 0.20)))


def test_anchored_on_the_odometry_a_slam_drift_during_a_hold_is_followed_only_slowly() -> None:
    """The fused pose drifting 10 mm sideways over 2 s from the odometry (a SLAM drift, the base
    still): with the paper's time constants the target follows nearly all of it, anchored on
    the odometry (10 s) about a tenth; given time, the anchored hold comes back to the SLAM's
    world too."""
    dt = 1 / 120
    moved = {}
    for name, sm in (("paper", None), ("anchored", ODOMETRY_ANCHORED)):
        h = WorldHold(lift_top, sm)
        h.start(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.1, EE_POS, EE_QUAT)
        for k in range(1, 241):
            pos, _ = h.step(k * dt, (0.0, 0.010 * k / 240, 0.0), (0.0, 0.0, 0.0), 0.1)
        moved[name] = float(EE_POS[1] - pos[1])
        if name == "anchored":
            for k in range(241, 241 + 120 * 60):  # a minute later
                pos, _ = h.step(k * dt, (0.0, 0.010, 0.0), (0.0, 0.0, 0.0), 0.1)
            assert EE_POS[1] - pos[1] == pytest.approx(0.010, abs=1e-4)
    assert moved["paper"] > 0.008, moved
    assert moved["anchored"] < 0.0015, moved


def test_the_lift_rising_lowers_the_target_by_as_much() -> None:
    h = WorldHold(lift_top)
    h.start(0.0, (1.0, 2.0, 0.5), (0.0, 0.0, 0.0), 0.10, EE_POS, EE_QUAT)
    pos, _ = h.step(0.01, (1.0, 2.0, 0.5), (0.0, 0.0, 0.0), 0.15)
    assert pos == pytest.approx(EE_POS - [0.0, 0.0, 0.05], abs=1e-12)


def test_bad_inputs_are_refused_and_the_hold_needs_a_start() -> None:
    h = WorldHold(lift_top)
    zero = (0.0, 0.0, 0.0)
    with pytest.raises(RuntimeError, match="start"):
        h.step(0.0, zero, zero, 0.0)
    h.start(1.0, zero, zero, 0.0, EE_POS, EE_QUAT)
    with pytest.raises(ValueError, match="not finite"):
        h.step(1.01, (math.nan, 0.0, 0.0), zero, 0.0)
    with pytest.raises(ValueError, match="not finite"):
        h.step(1.01, zero, zero, math.inf)
    with pytest.raises(ValueError, match="not after"):
        h.step(0.5, zero, zero, 0.0)
    with pytest.raises(ValueError, match="tau_rotation_s"):
        HoldSmoothing(0.2, -1.0)


def test_the_models_lift_top_is_above_the_base_by_the_lift_height() -> None:
    from yor_host.arm.model import ModelError, YorModel

    m = YorModel.load()
    a, b = m.lift_top_in_base_m(0.0), m.lift_top_in_base_m(0.3)
    assert b - a == pytest.approx([0.0, 0.0, 0.3])
    assert a[2] == pytest.approx(0.60)
    with pytest.raises(ModelError, match="lift_travel_m"):
        m.lift_top_in_base_m(0.9)


twists = st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-1.0, 1.0))


@given(poses, travels, twists, st.floats(-0.05, 0.05))
def test_the_target_twist_is_the_rate_at_which_the_world_fixed_target_moves_in_the_lift_top(
        start: tuple[float, float, float], travel: float, tw: tuple[float, float, float],
        lift_rate: float) -> None:
    """``twist`` against the target itself, differentiated: the base moved along its body twist
    (exactly, SE(2) exponential) and the lift raised for a short dt."""
    h = WorldHold(lift_top)
    h.start(0.0, start, start, travel, EE_POS, EE_QUAT)
    pos, quat = h.target_for(start, travel)
    got = h.twist(pos, travel, tw, lift_rate)
    dt = 1e-5
    vx, vy, w = tw
    if abs(w) > 1e-12:  # the body motion over dt: the SE(2) exponential
        s, c = math.sin(w * dt), math.cos(w * dt)
        dx, dy = (vx * s - vy * (1 - c)) / w, (vx * (1 - c) + vy * s) / w
    else:
        dx, dy = vx * dt, vy * dt
    moved = SE2(*start).compose(SE2(dx, dy, w * dt))
    pos2, quat2 = h.target_for((moved.x, moved.y, moved.theta), travel + lift_rate * dt)
    assert np.asarray(got[:3]) == pytest.approx((pos2 - pos) / dt, abs=1e-4)
    assert got[3:5] == (0.0, 0.0)
    assert got[5] == pytest.approx(-w)
    # the orientation turns about the lift top's z by -w dt
    d = float(np.dot(quat, quat2))
    assert 2 * math.acos(min(1.0, abs(d))) == pytest.approx(abs(w) * dt, abs=1e-7)


def test_a_non_finite_base_twist_is_refused_naming_it() -> None:
    h = WorldHold(lift_top)
    h.start(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.1, EE_POS, EE_QUAT)
    with pytest.raises(ValueError, match="base twist"):
        h.twist(EE_POS, 0.1, (float("nan"), 0.0, 0.0))
