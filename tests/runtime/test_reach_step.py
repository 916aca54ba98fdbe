"""The whole-body reach's decision (yor_host.runtime.reach.ReachStep) on the real whole-body IK,
the body following its commands exactly: a world target beyond the arm's reach is reached by
moving the base, the step says when it is done and stops commanding; it gives up on a timeout
and when the arms would collide, naming why; bad targets are refused naming the field."""

from __future__ import annotations

import math

import numpy as np
import pytest
from yor_client.teleop.mapping import quat_down

from yor_host.arm.ik import ArmIK, IKTarget
from yor_host.arm.model import YorModel
from yor_host.arm.wholebody import WholeBodyIK, WholeBodyState
from yor_host.core.errors import CommandError
from yor_host.runtime.reach import (
    REACH_RATE_HZ,
    REACHED_POSITION_M,
    REST_SPEED_MPS,
    REST_YAW_RATE_RADPS,
    ReachDecision,
    ReachStep,
    check_target,
)

DT = 1.0 / REACH_RATE_HZ


@pytest.fixture(scope="module")
def model() -> YorModel:
    return YorModel.load()


def _home(model: YorModel) -> WholeBodyState:
    q = {s: ArmIK(model, s).solve(IKTarget(np.array([0.30, 0.25 if s == "left" else -0.25,
                                                      -0.10]), np.array(quat_down(s))),
                                  np.zeros(6), 300).q for s in ("left", "right")}
    return WholeBodyState(base=(0.0, 0.0, 0.0), lift_travel_m=0.2, q=q)


def _advance(s: WholeBodyState, d: ReachDecision) -> WholeBodyState:
    assert d.base is not None and d.lift_mps is not None and d.q_target is not None
    yaw = s.base[2]
    vx = math.cos(yaw) * d.base.vx_mps - math.sin(yaw) * d.base.vy_mps
    vy = math.sin(yaw) * d.base.vx_mps + math.cos(yaw) * d.base.vy_mps
    return WholeBodyState(base=(s.base[0] + vx * DT, s.base[1] + vy * DT,
                                s.base[2] + d.base.omega_radps * DT),
                          lift_travel_m=s.lift_travel_m + d.lift_mps * DT, q=d.q_target)


def test_a_target_beyond_reach_is_reached_by_the_whole_body_then_the_commands_end(
        model: YorModel) -> None:
    ik = WholeBodyIK(model)
    s = _home(model)
    p, q = ik.ee_world(s, "left")
    other, _ = ik.ee_world(s, "right")
    step = ReachStep(ik, started_s=0.0)
    targets = {"left": check_target("arm_left", p + np.array([0.45, 0.0, 0.05]), q)}
    t = 0.0
    for _ in range(800):
        d = step(s, targets, t, DT)
        if d.done:
            break
        assert not d.why, d.why
        s = _advance(s, d)
        t += DT
    assert d.done and d.base is None and d.q_target is None  # nothing more commanded
    assert d.errors["left"][0] <= REACHED_POSITION_M
    assert math.hypot(s.base[0], s.base[1]) > 0.1  # the base moved for it
    assert np.linalg.norm(ik.ee_world(s, "right")[0] - other) < 3e-3  # the other EE stayed


def test_it_is_done_only_with_the_base_at_rest(model: YorModel) -> None:
    """On its target but the base still rolling (the base's stop would carry the EE off it,
    42 mm seen in `yor demo hold --reach`): the steps go on; with the base at rest, done."""
    ik = WholeBodyIK(model)
    s = _home(model)
    p, q = ik.ee_world(s, "left")
    on = {"left": check_target("arm_left", p, q)}
    step = ReachStep(ik, started_s=0.0)
    for moving in ((REST_SPEED_MPS * 2, 0.0, 0.0), (0.0, REST_SPEED_MPS * 1.5, 0.0),
                   (0.0, 0.0, REST_YAW_RATE_RADPS * 2)):
        d = step(s, on, 0.1, DT, moving)
        assert not d.done and not d.why and d.base is not None, moving
    slow = (REST_SPEED_MPS * 0.6, REST_SPEED_MPS * 0.6, REST_YAW_RATE_RADPS * 0.5)
    d = step(s, on, 0.1, DT, slow)
    assert d.done and d.base is None


def test_it_gives_up_on_a_timeout_and_on_a_collision_naming_why(model: YorModel) -> None:
    ik = WholeBodyIK(model)
    s = _home(model)
    p, q = ik.ee_world(s, "left")
    far = {"left": check_target("arm_left", p + np.array([0.3, 0.0, 0.0]), q)}
    d = ReachStep(ik, started_s=0.0, timeout_s=1.0)(s, far, 1.5, DT)
    assert not d.done and d.why.startswith("not reached within 1 s") and d.base is None
    pl, ql = ik.ee_world(s, "left")
    pr, qr = ik.ee_world(s, "right")
    crossing = {"left": check_target("arm_left", pr, ql),
                "right": check_target("arm_right", pl, qr)}
    step = ReachStep(ik, started_s=0.0)
    why = ""
    for k in range(400):
        d = step(s, crossing, k * DT, DT)
        if d.why:
            why = d.why
            break
        s = _advance(s, d)
    assert why.startswith("the whole body would collide"), why


@pytest.mark.parametrize(("pos", "quat", "field"), [
    ([0.1, math.nan, 0.2], [1, 0, 0, 0], "pos"), ([0.1, 0.2], [1, 0, 0, 0], "pos"),
    ([0.1, 0.2, 0.3], [0, 0, 0, 0], "quat"), ([0.1, 0.2, 0.3], [1, 0, math.inf, 0], "quat")])
def test_a_bad_world_target_is_refused_naming_the_field(pos: list[float], quat: list[float],
                                                        field: str) -> None:
    with pytest.raises(CommandError) as e:
        check_target("arm_left", pos, quat)
    assert e.value.field == field


def test_a_runtime_without_the_whole_body_refuses_a_world_target_naming_what_it_lacks() -> None:
    from yor_host.commands import Source
    from yor_host.config import load_config
    from yor_host.runtime.endpoints import Endpoints
    from yor_host.runtime.robot import NavSetup, RobotRuntime

    cfg = load_config()
    rt = RobotRuntime(cfg, subsystems=(), endpoints=Endpoints(None, None, {}, None),
                      nav=NavSetup.from_config(cfg))
    with pytest.raises(CommandError, match="needs the base, the lift and both arms"):
        rt.reach.reach(Source.TELEOP, "arm_left", [1.0, 0.0, 0.9], [0.0, 1.0, 0.0, 0.0])
    assert rt.reach.active == ()
    rt.reach.cancel("nothing to end")  # no goal: nothing submitted, no error
