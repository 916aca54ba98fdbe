"""Tests for the base tracker: EMA, PID, Pure Pursuit, move_to, paper adapters and docking."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from yor_host.kinematics.se2 import SE2, Twist2d, wrap_angle
from yor_host.kinematics.swerve import ChassisSpeeds
from yor_host.nav.tracker import (
    Docking,
    DockStage,
    Ema,
    MoveTo,
    Pid,
    PurePursuit,
    TrackerError,
    TrackerParams,
    paper_to_rep103_pose,
    rep103_to_paper_pose,
)

P = TrackerParams()
DT = P.dt_s
EPS = 1e-9


def integrate(pose: SE2, cmd: ChassisSpeeds, dt: float) -> SE2:
    """Simulated holonomic point robot: hold the body twist for dt."""
    return pose.compose(SE2.exp(Twist2d(cmd.vx_mps * dt, cmd.vy_mps * dt, cmd.omega_radps * dt)))


def within_caps(cmd: ChassisSpeeds) -> bool:
    return (
        math.hypot(cmd.vx_mps, cmd.vy_mps) <= P.v_max_mps + EPS
        and abs(cmd.omega_radps) <= P.omega_max_radps + EPS
    )


# -- parameters ------------------------------------------------------------------------------------


def test_params_are_the_papers() -> None:
    assert (P.lookahead_min_m, P.lookahead_max_m) == (0.2, 0.4)
    assert (P.pos_kp, P.pos_ki, P.pos_kd) == (1.5, 0.02, 0.15)
    assert (P.yaw_kp, P.yaw_ki, P.yaw_kd) == (2.1, 0.01, 0.2)
    assert P.rate_hz == 50.0 and DT == pytest.approx(0.02)
    assert (P.pos_tolerance_m, P.yaw_tolerance_rad) == (0.015, 0.03)
    assert (P.v_max_mps, P.omega_max_radps, P.ema_alpha) == (0.35, 1.0, 0.2)
    with pytest.raises(TrackerError):
        TrackerParams(ema_alpha=1.0)
    with pytest.raises(TrackerError):
        TrackerParams(lookahead_min_m=0.5)


# -- EMA -------------------------------------------------------------------------------------------


def test_ema_is_exactly_the_papers_formula() -> None:
    ema = Ema(0.2, size=1)
    # v_filt(t) = (1 - a) v_cmd(t) + a v_filt(t-1): the new command weighs 0.8, not 0.2.
    assert ema.update([1.0]) == pytest.approx((0.8,))
    assert ema.update([1.0]) == pytest.approx((0.8 + 0.2 * 0.8,))
    assert ema.update([0.0]) == pytest.approx((0.2 * 0.96,))
    ema.reset([2.0])
    assert ema.update([-1.0]) == pytest.approx((0.8 * -1.0 + 0.2 * 2.0,))


@given(
    st.floats(0.0, 0.99),
    st.lists(st.floats(-10, 10), min_size=1, max_size=20),
)
def test_ema_recurrence_property(alpha: float, cmds: list[float]) -> None:
    ema = Ema(alpha, size=1)
    prev = 0.0
    for c in cmds:
        (out,) = ema.update([c])
        assert out == pytest.approx((1 - alpha) * c + alpha * prev, abs=1e-12)
        prev = out


# -- PID -------------------------------------------------------------------------------------------


def test_pid_anti_windup() -> None:
    pid = Pid(kp=1.0, ki=1.0, kd=0.0, output_limit=1.0, integral_limit=10.0)
    for _ in range(1000):  # large error, output saturated for 20 s
        assert pid.update(5.0, DT) == 1.0
    # Conditional integration: the integral did not grow while saturated.
    assert abs(pid.integral) < 0.1
    # So when the error reverses, the output reverses at once (no wound-up integral to unwind).
    assert pid.update(-0.5, DT) < 0.0


def test_pid_integral_clamped() -> None:
    pid = Pid(kp=0.0, ki=1.0, kd=0.0, output_limit=100.0, integral_limit=0.3)
    for _ in range(1000):
        pid.update(1.0, DT)
    assert pid.integral == pytest.approx(0.3)
    assert pid.update(1.0, DT) == pytest.approx(0.3)


def test_pid_derivative_and_angular_wrap() -> None:
    pid = Pid(kp=0.0, ki=0.0, kd=1.0, output_limit=100.0, integral_limit=1.0, angular=True)
    assert pid.update(math.pi - 0.01, DT) == 0.0  # no derivative kick on the first step
    # Crossing +-pi is a small change, not a 2 pi jump.
    assert pid.update(-math.pi + 0.01, DT) == pytest.approx(0.02 / DT)


# -- Pure Pursuit ----------------------------------------------------------------------------------

L_PATH = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)]


def run_pursuit(
    pose: SE2, path: list[tuple[float, float]], goal_yaw: float | None, steps: int = 3000
) -> tuple[PurePursuit, list[SE2], list[ChassisSpeeds]]:
    pp = PurePursuit()
    poses, cmds = [pose], []
    for _ in range(steps):
        cmd = pp.step(pose, path, DT, goal_yaw=goal_yaw)
        cmds.append(cmd)
        if pp.done:
            break
        pose = integrate(pose, cmd, DT)
        poses.append(pose)
    return pp, poses, cmds


@pytest.mark.parametrize("goal_yaw", [None, math.pi / 2, -2.5])
def test_pure_pursuit_follows_l_path(goal_yaw: float | None) -> None:
    start = SE2(0.0, 0.0, 0.0)
    pp, poses, cmds = run_pursuit(start, L_PATH, goal_yaw)
    assert pp.done
    end = poses[-1]
    target_yaw = 0.0 if goal_yaw is None else goal_yaw
    assert math.hypot(end.x - 1.0, end.y - 1.0) <= P.pos_tolerance_m
    assert abs(wrap_angle(end.theta - target_yaw)) <= P.yaw_tolerance_rad
    assert all(within_caps(c) for c in cmds)
    assert max(math.hypot(c.vx_mps, c.vy_mps) for c in cmds) > 0.3  # it does go at speed
    assert cmds[-1] == ChassisSpeeds()
    # Follows the L: never far from it (corner cutting bounded by the look-ahead).
    for q in poses:
        d_leg1 = abs(q.y) if q.x <= 1.0 else math.hypot(q.x - 1.0, q.y)
        d_leg2 = abs(q.x - 1.0) if q.y >= 0.0 else math.hypot(q.x - 1.0, q.y)
        assert min(d_leg1, d_leg2) < 0.15
    # Monotone approach at the end: once within 0.1 m of the goal, never farther again.
    dists = [math.hypot(q.x - 1.0, q.y - 1.0) for q in poses]
    first = next(i for i, d in enumerate(dists) if d < 0.1)
    tail = dists[first:]
    assert all(b <= a + 1e-9 for a, b in itertools.pairwise(tail))
    # The heading does not oscillate: once within tolerance it stays there, and the signed error
    # changes sign at most once (a single small overshoot) outside a 1 mrad band.
    yerr = [wrap_angle(q.theta - target_yaw) for q in poses]
    settled = next(i for i, e in enumerate(yerr) if abs(e) <= P.yaw_tolerance_rad)
    assert all(abs(e) <= P.yaw_tolerance_rad for e in yerr[settled:])
    signs = [math.copysign(1.0, e) for e in yerr if abs(e) > 1e-3]
    assert sum(a != b for a, b in itertools.pairwise(signs)) <= 1
    # Time to goal sane: 2 m of path at <= 0.35 m/s plus settling.
    assert len(poses) * DT < 20.0


def test_pure_pursuit_stays_done_and_resets_on_new_path() -> None:
    pp, poses, _ = run_pursuit(SE2(), L_PATH, 0.0)
    end = poses[-1]
    assert pp.step(end, L_PATH, DT, goal_yaw=0.0) == ChassisSpeeds()
    assert pp.done
    cmd = pp.step(end, [(1.0, 1.0), (2.0, 1.0)], DT, goal_yaw=0.0)
    assert not pp.done and cmd.vx_mps > 0.0


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-3, 3), st.floats(-3, 3), st.floats(-math.pi, math.pi),
    st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=1, max_size=5),
    st.one_of(st.none(), st.floats(-math.pi, math.pi)),
)  # fmt: skip
# Found by hypothesis: a segment so short that its squared length underflows to 0 divided by zero.
@example(0.0, 0.0, 0.0, [(0.0, 1.0), (1.289124628012617e-285, 1.0)], None)
@example(0.0, 0.0, 0.0, [(0.0, 1.0), (0.0, 1.0), (1.0, 1.0)], None)  # a repeated point
def test_pure_pursuit_output_never_exceeds_caps(
    x: float, y: float, th: float, path: list[tuple[float, float]], goal_yaw: float | None
) -> None:
    pp = PurePursuit()
    pose = SE2(x, y, th)
    for _ in range(60):
        cmd = pp.step(pose, path, DT, goal_yaw=goal_yaw)
        assert within_caps(cmd)
        pose = integrate(pose, cmd, DT)


def test_pure_pursuit_rejects_bad_input() -> None:
    pp = PurePursuit()
    with pytest.raises(TrackerError):
        pp.step(SE2(), [], DT)
    with pytest.raises(TrackerError):
        pp.step(SE2(), [(0.0, 0.0)], 0.0)


# -- paper adapters --------------------------------------------------------------------------------


def test_paper_axes_adapter() -> None:
    # psi = 0 faces +Z (REP-103 +x); psi = pi/2 faces +X (camera right = REP-103 -y).
    for psi, facing_paper in [(0.0, (0.0, 1.0)), (math.pi / 2, (1.0, 0.0))]:
        pose = paper_to_rep103_pose(0.0, 0.0, psi)
        fx, fy = math.cos(pose.theta), math.sin(pose.theta)  # REP-103 facing vector
        ahead = rep103_to_paper_pose(SE2(fx, fy, 0.0))
        assert (ahead.x_m, ahead.z_m) == pytest.approx(facing_paper, abs=1e-12)
    assert paper_to_rep103_pose(0.0, 0.0, math.pi / 2).theta == pytest.approx(-math.pi / 2)
    p = paper_to_rep103_pose(0.3, 2.0, 0.1)
    assert (p.x, p.y, p.theta) == pytest.approx((2.0, -0.3, -0.1))


@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi + 1e-6, math.pi))
def test_paper_adapter_round_trip(x: float, z: float, psi: float) -> None:
    back = rep103_to_paper_pose(paper_to_rep103_pose(x, z, psi))
    assert back.x_m == pytest.approx(x, abs=1e-12)
    assert back.z_m == pytest.approx(z, abs=1e-12)
    assert abs(wrap_angle(back.psi_rad - psi)) < 1e-12


# -- move_to ---------------------------------------------------------------------------------------


def run_move(mv: MoveTo, pose: SE2, steps: int = 2000) -> tuple[SE2, list[ChassisSpeeds]]:
    cmds = []
    for _ in range(steps):
        cmd = mv.step(pose, DT)
        cmds.append(cmd)
        if mv.done:
            break
        pose = integrate(pose, cmd, DT)
    return pose, cmds


def test_move_to_absolute_in_paper_convention() -> None:
    mv = MoveTo()
    target = mv.set_absolute(0.5, 0.8, math.pi / 2)  # 0.5 m right, 0.8 m ahead, facing +X
    end, cmds = run_move(mv, SE2())
    assert mv.done and all(within_caps(c) for c in cmds)
    got = rep103_to_paper_pose(end)
    assert math.hypot(got.x_m - 0.5, got.z_m - 0.8) <= P.pos_tolerance_m
    assert abs(wrap_angle(got.psi_rad - math.pi / 2)) <= P.yaw_tolerance_rad
    assert (target.x, target.y, target.theta) == pytest.approx((0.8, -0.5, -math.pi / 2))


def test_move_to_delta_in_robot_frame() -> None:
    start = SE2(1.0, 2.0, math.pi / 2)  # REP-103: facing +y
    mv = MoveTo()
    # Paper-axis delta in the robot's frame: 0.4 m forward (+z), 0.1 m right (+x), turn 0.3 rad
    # clockwise (+psi).
    target = mv.set_delta(0.1, 0.4, 0.3, start)
    # Forward is world +y, right is world +x.
    assert (target.x, target.y, target.theta) == pytest.approx((1.1, 2.4, math.pi / 2 - 0.3))
    end, cmds = run_move(mv, start)
    assert mv.done and all(within_caps(c) for c in cmds)
    assert math.hypot(end.x - 1.1, end.y - 2.4) <= P.pos_tolerance_m
    assert abs(wrap_angle(end.theta - target.theta)) <= P.yaw_tolerance_rad


def test_move_to_without_target_is_still() -> None:
    assert MoveTo().step(SE2(), DT) == ChassisSpeeds()


# -- docking ---------------------------------------------------------------------------------------


def test_docking_two_stages_in_order() -> None:
    home = SE2(0.0, 0.0, 0.0)
    dock = Docking(home)
    pose = SE2(0.3, -0.2, 0.6)
    stages: list[DockStage] = []
    for _ in range(3000):
        stage_before = dock.stage
        cmd = dock.step(pose, DT)
        assert within_caps(cmd)
        stages.append(dock.stage)
        if stage_before is DockStage.TRANSLATE and dock.stage is DockStage.TRANSLATE:
            assert cmd.omega_radps == 0.0  # stage 1 translates only
        if dock.stage is DockStage.ROTATE:
            assert (cmd.vx_mps, cmd.vy_mps) == (0.0, 0.0)  # stage 2 rotates in place
            assert math.hypot(pose.x, pose.y) <= 0.02  # entered only within 2 cm
        if dock.done:
            break
        pose = integrate(pose, cmd, DT)
    assert dock.done
    order = [s for i, s in enumerate(stages) if i == 0 or s is not stages[i - 1]]
    assert order == [DockStage.TRANSLATE, DockStage.ROTATE, DockStage.DONE]
    assert math.hypot(pose.x, pose.y) <= 0.02
    assert abs(wrap_angle(pose.theta)) <= 0.04
    assert pose.theta != pytest.approx(0.6)
    assert dock.step(pose, DT) == ChassisSpeeds()


def test_docking_from_paper_home() -> None:
    dock = Docking.from_paper(0.2, 1.0, math.pi / 2)
    assert (dock.home.x, dock.home.y, dock.home.theta) == pytest.approx((1.0, -0.2, -math.pi / 2))


def _dock_until_done(dock: Docking, pose: SE2, slip: float) -> tuple[SE2, float]:
    """A base that moves only `slip` of what it is asked (low-speed drive friction)."""
    t = 0.0
    while not dock.done and t < 60.0:
        cmd = dock.step(pose, DT)
        pose = integrate(pose, ChassisSpeeds(slip * cmd.vx_mps, slip * cmd.vy_mps,
                                             cmd.omega_radps), DT)
        t += DT
    assert dock.done
    return pose, t


def test_docking_settles_inside_the_papers_tolerance() -> None:
    """With settle tolerances each stage keeps converging after entering the paper's 2 cm /
    0.04 rad, and ends at the settle tolerance or after the settle time within the paper's."""
    start = SE2(0.3, -0.2, 0.6)
    plain, _ = _dock_until_done(Docking(SE2()), start, 1.0)
    settled, _ = _dock_until_done(
        Docking(SE2(), settle_m=0.005, settle_rad=0.01, settle_timeout_s=3.0), start, 1.0)
    assert math.hypot(settled.x, settled.y) <= 0.005 + 1e-3 < math.hypot(plain.x, plain.y)
    assert abs(wrap_angle(settled.theta)) <= 0.01 + 1e-3
    # A base that barely moves: the settle time ends the stage, still within the paper's 2 cm.
    slow, _ = _dock_until_done(
        Docking(SE2(), settle_m=0.001, settle_rad=0.01, settle_timeout_s=1.0), start, 0.05)
    assert 0.001 < math.hypot(slow.x, slow.y) <= 0.02 + 1e-9
