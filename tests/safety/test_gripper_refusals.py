"""Every refusal of a gripper command names the subsystem, the field, the value and the limit (the
claim in docs/safety.md, "Grippers"), and a hold is always accepted (found by mutation testing,
scripts/mutation.py). No bus: ``check`` runs before any driver sees a command."""

from __future__ import annotations

import math

import pytest

from yor_host.commands import GRIPPER_HOLD, GripperCommand
from yor_host.config import load_config
from yor_host.core.errors import CommandError
from yor_host.safety.gripper import build_grippers

ARMS = load_config().arms
_, SUBS = build_grippers(ARMS, "/dev/null-not-opened")
LIM = SUBS["gripper_right"].limits
CASES = [
    (("position", 0.1, 100.0), "command", ("position", 0.1, 100.0), "not a GripperCommand"),
    (GripperCommand("open"), "kind", "open", "one of position, hold"),  # type: ignore[arg-type]
    (GripperCommand.position(LIM.open_rad + 0.01, 100.0), "position_rad", LIM.open_rad + 0.01,
     f"outside the jaw's travel [{LIM.closed_rad:.3f}, {LIM.open_rad:.3f}] rad "
     "(arms.gripper_closed_rad / arms.gripper_open_rad)"),
    (GripperCommand.position(0.1, LIM.current_max_ma + 1.0), "current_ma",
     LIM.current_max_ma + 1.0,
     f"must be in (0, {LIM.current_max_ma:g}] mA, the grip force limit (arms.grip_current_ma)"),
]


@pytest.mark.parametrize(("command", "field", "value", "limit"), CASES,
                         ids=["type", "kind", "position", "current"])
def test_a_refusal_names_subsystem_field_value_and_limit(command: object, field: str,
                                                         value: object, limit: str) -> None:
    with pytest.raises(CommandError) as e:
        SUBS["gripper_right"].check(command)
    err = e.value
    assert (err.subsystem, err.field, err.value, err.limit) == (
        "gripper_right", field, value, limit)


def test_the_hold_and_the_limits_themselves_are_accepted() -> None:
    sub = SUBS["gripper_left"]
    sub.check(GRIPPER_HOLD)
    sub.check(GripperCommand("hold", math.nan, math.nan))  # a hold carries no values to check
    sub.check(GripperCommand.position(LIM.closed_rad, LIM.current_max_ma))
    sub.check(GripperCommand.position(LIM.open_rad, LIM.current_max_ma))


def test_the_builder_opens_the_bus_at_the_baud_rate_it_is_given() -> None:
    shared, subs = build_grippers(ARMS, "/dev/null-not-opened", baudrate=1_000_000)
    assert shared.baudrate == 1_000_000
    assert subs["gripper_left"].driver.bus is shared
