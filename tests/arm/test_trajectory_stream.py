"""Streamed joint targets (JointTrajectory.stream_to): within the velocity and acceleration
limits and the joint range at every step whatever the stream does, at rest on the last target
when it stops, keeping up with a target that moves where a plan to rest at each one lags, and
refused like a plan (range, period, a collision on the way)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from yor_host.arm.controller import ArmController
from yor_host.arm.model import YorModel
from yor_host.arm.stiffness import StiffnessGains
from yor_host.arm.trajectory import JointTrajectory, TrajectoryError
from yor_host.config.arms import JointLimits

DT = 0.005
LIM = JointLimits.piper()
LO, HI = np.array(LIM.q_min), np.array(LIM.q_max)
V, A = np.array(LIM.v_max), np.array(LIM.a_max)
EPS = 1e-9

fractions = hnp.arrays(np.float64, 6, elements=st.floats(0.0, 1.0))


def _in_range(f: np.ndarray) -> np.ndarray:
    return LO + f * (HI - LO)


def _run(tr: JointTrajectory, seconds: float) -> list[tuple[np.ndarray, ...]]:
    out = []
    for _ in range(round(seconds / DT)):
        q, qd, qdd, _ = tr.step()
        out.append((q, qd, qdd))
    return out


def _within_limits(samples: list[tuple[np.ndarray, ...]]) -> None:
    for q, qd, qdd in samples:
        assert np.all(q >= LO - EPS) and np.all(q <= HI + EPS), q
        assert np.all(np.abs(qd) <= V + EPS), qd
        assert np.all(np.abs(qdd) <= A + 1e-6), qdd


@settings(max_examples=40, deadline=None)
@given(fractions, st.lists(fractions, min_size=1, max_size=6),
       st.floats(0.01, 0.2), st.integers(1, 12))
@example(np.full(6, 0.5), [np.ones(6), np.zeros(6), np.ones(6)], 0.02, 1)  # reversals at the ends
def test_the_stream_stays_within_every_limit_and_ends_at_rest_on_its_last_target(
        start: np.ndarray, targets: list[np.ndarray], period_s: float, steps_each: int) -> None:
    tr = JointTrajectory(DT, LIM)
    tr.reset(_in_range(start))
    samples = []
    for f in targets:
        tr.stream_to(_in_range(f), period_s)
        samples += _run(tr, steps_each * DT)
    samples += _run(tr, 4.0)  # the stream stopped: it comes to rest on the last target
    _within_limits(samples)
    assert tr.done
    q, qd, qdd = tr.state()
    np.testing.assert_array_equal(q, _in_range(targets[-1]))
    assert not qd.any() and not qdd.any()


def test_a_stream_keeps_up_with_a_moving_target_where_plans_to_rest_lag() -> None:
    """A target moving at 1 rad/s on J1, re-sent every 20 ms one step ahead (the reach's
    stream): once up to speed the streamed reference trails it by no more than it needs to be
    able to stop on it (v^2 / 2a: 0.05 rad; 0.040 measured); planning to rest at each one
    trails by more than twice that (0.097)."""
    q0 = np.array([-1.0, 1.0, -1.0, 0.0, 0.0, 0.0])
    period, speed = 0.02, 1.0
    lag = {}
    for mode in ("stream", "to rest"):
        tr = JointTrajectory(DT, LIM)
        tr.reset(q0)
        worst = 0.0
        for k in range(1, 76):  # 1.5 s
            target = q0 + np.array([speed * period * k, 0, 0, 0, 0, 0])
            if mode == "stream":
                tr.stream_to(target, period)
            else:
                tr.set_target(target)
            for _ in range(round(period / DT)):
                q, _, _, _ = tr.step()
            if k > 25:  # after the first 0.5 s (up to speed at 10 rad/s^2 in 0.1 s)
                worst = max(worst, float(target[0] - q[0]))
        lag[mode] = worst
    assert lag["stream"] <= speed ** 2 / (2 * A[0]) + 1e-6, lag
    assert lag["to rest"] > 2 * lag["stream"], lag


def test_a_stream_refuses_what_a_plan_refuses_and_keeps_moving() -> None:
    tr = JointTrajectory(DT, LIM)
    tr.reset(np.zeros(6) + (LO + HI) / 2)
    tr.stream_to((LO + HI) / 2 + 0.3, 0.02)
    _run(tr, 0.1)
    moving = tr.state()
    out = HI.copy()
    out[2] += 0.01
    with pytest.raises(TrajectoryError, match="joint 3 target"):
        tr.stream_to(out, 0.02)
    for bad in (0.0, -0.02, math.nan, math.inf):
        with pytest.raises(TrajectoryError, match="period_s"):
            tr.stream_to((LO + HI) / 2, bad)
    with pytest.raises(TrajectoryError, match=r"would collide on a streamed step.*: the wall"):
        tr.stream_to((LO + HI) / 2 - 0.5, 0.02, check_path=lambda q: "the wall")
    np.testing.assert_array_equal(tr.state()[0], moving[0])  # nothing was replaced
    _, qd, _, _ = tr.step()
    assert np.any(qd != 0.0)  # the stream before the refusals goes on


def test_the_stopping_point_is_checked_not_only_the_target() -> None:
    """Moving fast, a target behind the reference is reached by braking past where it is: the
    check sees the poses up to where it would stop (q + qd |qd| / 2a)."""
    tr = JointTrajectory(DT, LIM)
    mid = (LO + HI) / 2
    tr.reset(mid)
    for k in range(1, 40):
        tr.stream_to(mid + np.array([0.06 * k, 0, 0, 0, 0, 0]), 0.02)
        _run(tr, 0.02)
    q, qd, _ = tr.state()
    assert qd[0] > 2.0
    stop = q[0] + qd[0] ** 2 / (2 * A[0])
    seen: list[float] = []

    def check(p: np.ndarray) -> str:
        seen.append(float(p[0]))
        return ""

    tr.stream_to(q, 0.02, check_path=check)
    assert max(seen) == pytest.approx(stop, abs=1e-6)
    samples = _run(tr, 2.0)
    assert max(s[0][0] for s in samples) <= stop + 1e-6  # it never went beyond


def test_a_plan_after_a_stream_starts_from_where_the_stream_is() -> None:
    tr = JointTrajectory(DT, LIM)
    mid = (LO + HI) / 2
    tr.reset(mid)
    for k in range(1, 20):
        tr.stream_to(mid + np.array([0.0, 0.04 * k, 0, 0, 0, 0]), 0.02)
        _run(tr, 0.02)
    q0, qd0, _ = tr.state()
    tr.set_target(mid)
    q1, qd1, _, _ = tr.step()
    assert np.max(np.abs(q1 - (q0 + qd0 * DT))) < 1e-3  # no jump in position...
    assert np.max(np.abs(qd1 - qd0)) <= A.max() * DT + 1e-6  # ...nor in velocity


def test_the_controller_streams_and_its_feed_forward_carries_the_streams_acceleration() -> None:
    model = YorModel.load()
    gains = StiffnessGains(np.full(6, 100.0), np.full(6, 3.0))
    c = ArmController.from_model(model, "left", gains)
    q0 = np.array([0.017, 1.886, -0.96, 0.99, 1.008, 0.912])
    c.hold(0.0, q0, np.zeros(6), 0.3)
    c.set_streamed_target(q0 + np.array([0.05, 0, 0, 0, 0, 0]), 0.02)
    cmd = c.step(0.005, q0, np.zeros(6), 0.3)
    assert cmd.qd_ref[0] > 0.0 and not c.trajectory_done
    np.testing.assert_allclose(cmd.inertial, model.inertial_torques(
        "left", q0, c.traj.state()[2], 0.3))
    with pytest.raises(TrajectoryError, match=r"left arm: .*period_s"):
        c.set_streamed_target(q0, 0.0)
