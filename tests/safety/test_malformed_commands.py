"""A wrongly typed command field is refused like NaN/inf, naming the field, and the refusal replaces
the source's slot with the stop: the previous command does not run on until its timeout. Covers
the lift (the real driver and firmware core, lock-step) and the arms (the emulated PiPERs); the
base's and grippers' checks go through the same ``command_number`` (their own tests cover their
fields)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from supervisor_rig import make_rig

from yor_host.commands import LIFT_STOP, ArmCommand, LiftCommand, Source
from yor_host.core.errors import CommandError
from yor_host.safety.limits import command_number

WRONG = ["0.02", None, True, [0.02], {"v": 0.02}, b"\x00", complex(0.02, 0.0)]


@pytest.mark.parametrize("bad", WRONG, ids=lambda v: type(v).__name__)
def test_a_wrongly_typed_lift_field_is_refused_and_the_lift_stops(bad: Any) -> None:
    rig = make_rig()
    rig.sup.enable("lift", rig.now)
    for _ in range(10):
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.02), rig.now)
        rig.tick()
    with pytest.raises(CommandError, match=r"velocity_mps = .* must be a number") as e:
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand("velocity", v_mps=bad), rig.now)
    assert e.value.subsystem == "lift" and e.value.field == "velocity_mps"
    assert rig.tick()["lift"].sent == LIFT_STOP  # type: ignore[attr-defined]
    rig.run(0.3)
    assert abs(rig.sim.plant.velocity_mps) < 1e-4  # the previous 0.02 m/s did not run on
    with pytest.raises(CommandError, match="height_m"):
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand("move", height_m=bad), rig.now)


@settings(max_examples=60, deadline=None)
@given(st.one_of(st.text(max_size=3), st.none(), st.booleans(), st.lists(st.floats(), max_size=2),
                 st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**30, 10**30)))
def test_command_number_is_a_finite_float_or_a_named_refusal(value: Any) -> None:
    ok = (not isinstance(value, bool) and isinstance(value, (int, float))
          and math.isfinite(float(value)))
    if ok:
        assert command_number("lift", "v", value) == float(value)
    else:
        with pytest.raises(CommandError) as e:
            command_number("lift", "v", value)
        assert e.value.field == "v" and e.value.subsystem == "lift"


@pytest.fixture(scope="module")
def arms() -> Any:
    from hil_sim.arms_demo import ArmsSim

    sim = ArmsSim()
    sim.bring_up()
    yield sim
    sim.close()


@pytest.mark.parametrize("command", [
    ArmCommand("joint", q=5),  # type: ignore[arg-type]  # not a sequence: the generic refusal
    ArmCommand("task", pos=(0.3, None, 0.2), quat=(1.0, 0.0, 0.0, 0.0)),  # type: ignore[arg-type]
], ids=["q_not_a_sequence", "pos_none"])
def test_a_malformed_arm_command_is_refused_and_the_arm_holds(arms: Any,
                                                             command: ArmCommand) -> None:
    sim = arms
    q0 = np.asarray(sim.drivers["left"].state.q)
    target = tuple(float(x) for x in q0 + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0]))
    for _ in range(20):  # a good joint target streaming: the arm starts moving
        sim.tick({"left": ArmCommand.joint(target)})
    with pytest.raises(CommandError) as e:
        sim.sup.submit(Source.TELEOP, "arm_left", command, sim.t)
    assert e.value.subsystem == "arm_left"
    assert e.value.field in ("command", "q[0] (joint 1)", "pos")
    for _ in range(100):  # 0.5 s: the refusal is the stop, the arm comes to rest and holds
        sim.tick()
    q1 = np.asarray(sim.drivers["left"].state.q)
    for _ in range(20):
        sim.tick()
    assert np.max(np.abs(np.asarray(sim.drivers["left"].state.q) - q1)) < 2e-3
    assert np.max(np.abs(q1 - np.asarray(target))) > 0.05  # it did not go on to the target
    assert sim.sup.state("arm_left").value == "enabled"  # refused input is not a fault


def test_a_joint_target_outside_the_joint_limits_is_refused_naming_joint_and_limit(
        arms: Any) -> None:
    """Finite, well formed, and beyond a joint's limit (the tighter of the SDK's and the model's):
    refused at submission naming the joint and the limit; nothing of it reaches the arm."""
    sim = arms
    lim = sim.subs["left"].controller.limits
    q0 = [float(x) for x in sim.drivers["left"].state.q]
    for j, past in ((2, lim.q_max[2] + 0.05), (0, lim.q_min[0] - 0.05)):
        bad = list(q0)
        bad[j] = float(past)
        with pytest.raises(CommandError) as e:
            sim.sup.submit(Source.TELEOP, "arm_left", ArmCommand.joint(tuple(bad)), sim.t)
        assert e.value.field == f"q[{j}] (joint {j + 1})"
        assert "outside the joint limits" in str(e.value) and f"{lim.q_max[j]:.4f}" in str(e.value)
    inside = list(q0)
    inside[0] += 0.05  # a target within every limit, near where the arm is: accepted
    sim.sup.submit(Source.TELEOP, "arm_left", ArmCommand.joint(tuple(inside)), sim.t)
