"""When the gripper subsystem reads its servo (host/yor_host/safety/gripper.py): a state read is
due ``POLL_EARLY`` of a poll period early, so a loop ticking at the poll period (its ticks a
little early or late, as a loaded machine's are) reads at every tick -- every read also feeds the
servo's Bus Watchdog -- and a loop at twice that rate still reads at the poll period, not at
every tick. On the emulated U2D2 (a pty), on a virtual clock."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from hil_sim import dynamixel as emu
from yor_host.config import load_config
from yor_host.safety.gripper import POLL_EARLY, POLL_PERIOD_S, GripperSubsystem, build_grippers

ARMS = load_config().arms


@pytest.fixture
def left() -> Iterator[GripperSubsystem]:
    with emu.EmulatedDynamixelBus({ARMS.left_gripper_id: "XM430-W350",
                                   ARMS.right_gripper_id: "XM430-W350"}) as bus:
        _shared, subs = build_grippers(ARMS, bus.port)
        sub = subs["gripper_left"]
        sub.driver.connect()
        sub.driver.verify_state_block()
        yield sub
        sub.driver.disconnect()


def reads(sub: GripperSubsystem, times: list[float]) -> list[bool]:
    return [bool(sub.poll_feedback(t)) for t in times]


def test_a_read_is_due_a_quarter_period_early_and_not_before(left: GripperSubsystem) -> None:
    assert POLL_EARLY == 0.25 and POLL_PERIOD_S == 0.02
    assert reads(left, [10.0]) == [True]
    tx = left.driver.stats.transactions
    assert reads(left, [10.0149]) == [False]  # 0.75 of the period less a hair: not yet
    assert left.driver.stats.transactions == tx  # nothing on the bus
    assert reads(left, [10.0151]) == [True]


def test_a_loop_at_the_poll_period_reads_at_every_tick_even_jittered(
        left: GripperSubsystem) -> None:
    """The loop wakes at or after each deadline (yor_host.runtime.loop): a tick up to a quarter
    period late, the next one on time, is still a read."""
    late = [0.0, 0.0045, 0.0, 0.002, 0.0048, 0.001, 0.0, 0.0049]
    ticks = [10.0 + k * POLL_PERIOD_S + d for k, d in enumerate(late * 4)]
    assert all(reads(left, ticks))
    assert left.state is not None and left.state.torque_enabled


def test_a_loop_at_twice_the_rate_reads_at_the_poll_period(left: GripperSubsystem) -> None:
    ticks = [10.0 + k * POLL_PERIOD_S / 2 for k in range(20)]
    assert reads(left, ticks) == [True, False] * 10
