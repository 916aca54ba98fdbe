"""The grippers as supervised subsystems (host/yor_host/safety/gripper.py): both on one emulated
U2D2 (hil_sim.dynamixel over a pty, the official dynamixel_sdk on the host side), built from the
shipped configuration by ``build_grippers``, stepped by the supervisor on a virtual clock that
the emulated servos share (their physics, Realtime Tick and Bus Watchdog), so a loaded test
machine's pauses are not a silent host; the SDK's timeouts stay on the wall clock."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil_sim import dynamixel as emu
from yor_host.commands import GRIPPER_HOLD, GripperCommand, Source
from yor_host.config import ceilings, load_config
from yor_host.config.loader import with_overrides
from yor_host.core.errors import CommandError, ConfigError
from yor_host.hal import gripper as g
from yor_host.safety.gripper import (
    SILENT_AFTER,
    SILENT_PROBE_S,
    GripperSubsystem,
    build_grippers,
)
from yor_host.safety.supervisor import State, Supervisor, SupervisorConfig

CFG = load_config()
ARMS = CFG.arms
LEFT, RIGHT = "gripper_left", "gripper_right"
OBJECT_RAD = 0.5  # an object between the left jaws at this angle
GRIP_MA = 450.0


class Clock:
    """Virtual time; ``wall``: the wall clock (advancing is then sleeping)."""

    def __init__(self, wall: bool = False) -> None:
        self.wall = wall
        self._t = 1000.0

    @property
    def t(self) -> float:
        return time.monotonic() if self.wall else self._t

    @t.setter
    def t(self, value: float) -> None:
        if self.wall:
            time.sleep(max(0.0, value - time.monotonic()))
        else:
            self._t = value

    def __call__(self) -> float:
        return self.t


@dataclass
class Rig:
    bus: emu.EmulatedDynamixelBus
    subs: dict[str, GripperSubsystem]
    sup: Supervisor
    clock: Clock

    @property
    def now(self) -> float:
        return self.clock.t

    def servo(self, name: str) -> emu.EmulatedServo:
        return self.bus.servo(self.subs[name].driver.dxl_id)

    def run(self, seconds: float, cmds: dict[str, GripperCommand] | None = None,
            dt: float = 0.01) -> None:
        for _ in range(max(1, round(seconds / dt))):
            self.clock.t += dt
            self.bus.advance(self.clock.t)
            for name, cmd in (cmds or {}).items():
                self.sup.submit(Source.TELEOP, name, cmd, self.now)
            self.sup.step(self.now)

    def host_dead(self, seconds: float, dt: float = 0.001) -> None:
        """Nothing from the host: only the servos' time goes on."""
        for _ in range(round(seconds / dt)):
            self.clock.t += dt
            self.bus.advance(self.clock.t)


def make_rig(wall: bool) -> Iterator[Rig]:
    servos = {i: "XM430-W350" for i in (ARMS.left_gripper_id, ARMS.right_gripper_id)}
    clock = Clock(wall)
    with emu.EmulatedDynamixelBus(servos, boot_time_s=0.05, clock=clock) as bus:
        _shared, subs = build_grippers(ARMS, bus.port)
        for s in subs.values():
            s.driver.connect()
        sup = Supervisor(list(subs.values()), SupervisorConfig())
        r = Rig(bus, subs, sup, clock)
        r.run(0.05)
        sup.enable(None, r.now)
        yield r
        for s in subs.values():
            s.driver.disconnect()


@pytest.fixture
def rig() -> Iterator[Rig]:
    yield from make_rig(wall=False)


@pytest.fixture
def wall_rig() -> Iterator[Rig]:
    """On the wall clock: where the SDK's timeouts on the shared bus matter."""
    yield from make_rig(wall=True)


def grip_left(rig: Rig) -> None:
    """Close the left jaw on an object and squeeze (through the supervisor)."""
    rig.bus.place_object(ARMS.left_gripper_id, OBJECT_RAD)
    rig.run(0.6, {LEFT: GripperCommand.position(ARMS.gripper_closed_rad, GRIP_MA)})
    st_ = rig.subs[LEFT].state
    assert st_ is not None and st_.gripping, st_


def assert_squeezing(rig: Rig, seconds: float) -> None:
    """The left jaw keeps the object: torque on, on the object, the squeeze near the grip
    current, the goal still beyond the object. Fails if the stop released the jaw in any way
    (torque off, a goal at the object or opening, the current dropped)."""
    servo = rig.servo(LEFT)
    for _ in range(max(1, round(seconds / 0.03))):
        with rig.bus.lock:
            assert servo.torque_enabled
            assert abs(servo.theta_rad - OBJECT_RAD) < 0.05, servo.theta_rad
            assert servo.current_ma > 0.8 * GRIP_MA, servo.current_ma
            goal = (servo.register(g.ADDR_GOAL_POSITION) - 2048) * g.RAD_PER_TICK
        assert goal < OBJECT_RAD - 0.2, goal
        rig.run(0.03)


# -- check -----------------------------------------------------------------------------------------
def test_the_builder_makes_one_bus_for_both_ids_and_checks_its_config() -> None:
    shared, subs = build_grippers(ARMS, "/dev/null-not-opened")
    assert set(subs) == {LEFT, RIGHT}
    assert subs[LEFT].driver.bus is subs[RIGHT].driver.bus is shared
    assert subs[LEFT].driver.dxl_id == ARMS.left_gripper_id
    assert subs[LEFT].devices == ("left_gripper",)
    assert subs[LEFT].feedback_timeout_s == ARMS.gripper_feedback_timeout_s
    assert subs[LEFT].driver.bus_watchdog_request_ms == ARMS.gripper_bus_watchdog_ms
    with pytest.raises(ConfigError, match="gripper_open_rad"):
        build_grippers(with_overrides(CFG, {"arms.gripper_open_rad": -0.2}).arms, "x")
    with pytest.raises(ConfigError, match="right_gripper_id"):
        build_grippers(with_overrides(CFG, {"arms.right_gripper_id": 1}).arms, "x")


def test_config_only_tightens_the_gripper_ceilings() -> None:
    with pytest.raises(ConfigError, match="GRIPPER_CURRENT_MAX_MA"):
        with_overrides(CFG, {"arms.grip_current_ma": ceilings.GRIPPER_CURRENT_MAX_MA + 1})
    with pytest.raises(ConfigError, match="GRIPPER_JAW_SPEED_MAX_RADPS"):
        with_overrides(CFG, {"arms.gripper_speed_max_radps": 5.0})
    for bad in (0, 2560):  # the watchdog cannot be switched off or set beyond 127 x 20 ms
        with pytest.raises(ConfigError, match="gripper_bus_watchdog_ms"):
            with_overrides(CFG, {"arms.gripper_bus_watchdog_ms": bad})


_, _SUBS = build_grippers(ARMS, "/dev/null-not-opened")
_SUP = Supervisor(list(_SUBS.values()), SupervisorConfig())
_BAD = st.one_of(st.just(math.nan), st.just(math.inf), st.just(-math.inf))


@settings(max_examples=60)
@given(pos=st.one_of(_BAD, st.floats(allow_nan=False), st.floats(-0.1, 1.2)),
       cur=st.one_of(_BAD, st.floats(allow_nan=False), st.floats(1.0, 600.0)))
def test_check_refuses_naming_the_field_and_the_limit(pos: float, cur: float) -> None:
    cmd = GripperCommand.position(pos, cur)
    lim = _SUBS[LEFT].limits
    pos_bad = not (math.isfinite(pos) and lim.closed_rad <= pos <= lim.open_rad)
    cur_bad = not (math.isfinite(cur) and 0.0 < cur <= lim.current_max_ma)
    if not (pos_bad or cur_bad):
        _SUP.submit(Source.TELEOP, LEFT, cmd, 0.0)  # accepted
        return
    with pytest.raises(CommandError) as e:
        _SUP.submit(Source.TELEOP, LEFT, cmd, 0.0)
    err = e.value
    assert err.subsystem == LEFT
    # Non-finite values first (position, then current), then the ranges in the same order.
    if not math.isfinite(pos) or (math.isfinite(cur) and pos_bad):
        assert err.field == "position_rad"
        assert ("finite" in err.limit) if not math.isfinite(pos) else (
            "[-0.100, 1.200] rad" in err.limit and "arms.gripper_closed_rad" in err.limit)
    else:
        assert err.field == "current_ma"
        assert ("finite" in err.limit) if not math.isfinite(cur) else (
            "(0, 600] mA" in err.limit and "arms.grip_current_ma" in err.limit)
    assert _SUP._subs[LEFT].slots[Source.TELEOP].command == GRIPPER_HOLD  # the slot: the stop


def test_check_refuses_other_types_and_kinds() -> None:
    sub = _SUBS[LEFT]
    with pytest.raises(CommandError, match="not a GripperCommand"):
        sub.check(("position", 0.1, 100.0))
    with pytest.raises(CommandError, match="kind"):
        sub.check(GripperCommand("open"))  # type: ignore[arg-type]
    with pytest.raises(CommandError, match="must be a number"):
        sub.check(GripperCommand("position", "0.1", 100.0))  # type: ignore[arg-type]
    with pytest.raises(CommandError, match="current_ma"):
        sub.check(GripperCommand.position(0.1, 0.0))  # no force is no grip command


# -- through the supervisor, on the emulated bus ----------------------------------------------
def test_a_grip_through_the_supervisor_and_the_bus_watchdog_is_set(rig: Rig) -> None:
    assert rig.servo(LEFT).register(g.ADDR_BUS_WATCHDOG) == ARMS.gripper_bus_watchdog_ms // 20
    assert rig.sup.state(LEFT) is State.ENABLED
    out = rig.sup.step(rig.now)
    assert out[LEFT].sent == GRIPPER_HOLD  # enabled but no command yet: the hold
    grip_left(rig)
    with rig.bus.lock:
        goal_current = rig.servo(LEFT).register(g.ADDR_GOAL_CURRENT) * 2.69
    assert abs(goal_current - GRIP_MA) < 3.0
    assert rig.servo(LEFT).watchdog_fired_s is None  # the supervisor's reads keep it fed


def test_the_stop_holds_the_grip_when_the_stream_stops(rig: Rig) -> None:
    grip_left(rig)
    rig.run(0.4)  # no command: past the teleop timeout -> the stop
    assert rig.sup.step(rig.now)[LEFT].stopped_because == "no fresh command"
    assert_squeezing(rig, 0.3)


def test_the_stop_of_a_moving_jaw_stops_it_where_it_is(rig: Rig) -> None:
    rig.run(0.05, {RIGHT: GripperCommand.position(1.2, 300.0)})
    rig.run(0.05, {RIGHT: GripperCommand.position(ARMS.gripper_closed_rad, 300.0)})
    rig.sup.disable(RIGHT, rig.now)
    rig.run(0.05)
    servo = rig.servo(RIGHT)
    theta = servo.theta_rad
    rig.run(0.3)
    assert servo.torque_enabled
    assert abs(servo.theta_rad - theta) < 0.05  # stopped, not closing on to the goal
    assert servo.theta_rad > 0.2


def test_estop_holds_the_grip_never_a_torque_off(rig: Rig) -> None:
    grip_left(rig)
    rig.sup.request_estop("test", rig.now)
    rig.run(0.05)
    assert rig.sup.state(LEFT) is State.ESTOPPED
    assert_squeezing(rig, 0.4)
    with pytest.raises(Exception, match="e-stop"):
        rig.sup.enable(LEFT, rig.now)


def test_silent_feedback_latches_fault_and_the_other_gripper_runs_on(rig: Rig) -> None:
    """A silent servo blocks the shared bus for the SDK's timeout per try (wall time): it is read
    without a retry, then only probed every SILENT_PROBE_S with one single-try ping, and sent
    nothing, so the other gripper's reads (every 20 ms) wait at most one timeout (about 50 ms)
    and stay inside its own 100 ms Bus Watchdog."""
    left = rig.subs[LEFT]
    rig.servo(LEFT).responsive = False
    n0 = left.driver.stats.transactions
    rig.run(1.0, {RIGHT: GripperCommand.position(0.8, 300.0)})
    assert rig.sup.state(LEFT) is State.FAULT
    assert "left_gripper feedback stale" in rig.sup.latched_reason(LEFT)
    assert rig.sup.state(RIGHT) is State.ENABLED
    assert left.silent
    tries = left.driver.stats.transactions - n0
    assert tries <= SILENT_AFTER + 1.0 / SILENT_PROBE_S + 1, tries  # not one per step
    assert left.driver.stats.retries == 0
    assert all("(1 tries" in e for e in left.errors), left.errors  # one timeout per try
    rig.servo(LEFT).responsive = True
    rig.run(0.3)
    assert not left.silent  # found again by a probe
    assert rig.sup.state(LEFT) is State.FAULT  # never resumes by itself
    rig.sup.reset(rig.now, Source.TELEOP)
    rig.sup.enable(LEFT, rig.now)


def test_a_silent_servo_costs_the_bus_one_timeout_per_try(wall_rig: Rig) -> None:
    """Measured on the wall clock: the longest the silent servo's traffic holds the shared bus
    in one step."""
    left = wall_rig.subs[LEFT]
    wall_rig.servo(LEFT).responsive = False
    worst = 0.0
    for _ in range(30):
        t0 = time.monotonic()
        left.poll_feedback(time.monotonic())
        left.send_stop(time.monotonic(), hard=True)
        worst = max(worst, time.monotonic() - t0)
        time.sleep(0.01)
    assert left.silent
    assert worst < 0.08, worst  # one try (the SDK's ~50 ms read timeout), never two
    print(f"silent servo: at most {worst * 1000:.0f} ms of bus time per step")


def test_a_fired_bus_watchdog_latches_and_a_reset_clears_it(rig: Rig) -> None:
    rig.run(0.05, {RIGHT: GripperCommand.position(0.3, 300.0)})  # moving: the watchdog is on
    assert rig.servo(RIGHT).register(g.ADDR_BUS_WATCHDOG) == 5
    rig.host_dead(0.2)  # the host stalls past the 100 ms watchdog
    servo = rig.servo(RIGHT)
    assert servo.watchdog_fired_s is not None
    assert servo.torque_enabled  # stopped in place, torque on
    rig.run(0.1)
    assert rig.sup.state(RIGHT) is State.FAULT
    assert "bus_watchdog_expired" in rig.sup.latched_reason(RIGHT)
    rig.sup.reset(rig.now, Source.TELEOP)
    rig.run(0.1)
    assert not rig.subs[RIGHT].state.bus_watchdog_expired  # type: ignore[union-attr]
    assert servo.register(g.ADDR_BUS_WATCHDOG) == 5  # set again
    rig.sup.enable(None, rig.now)
    theta = servo.theta_rad
    rig.run(0.2, {RIGHT: GripperCommand.position(1.0, 300.0)})
    assert rig.sup.state(RIGHT) is State.ENABLED
    assert servo.theta_rad > theta + 0.1  # opening again: the goals are writable


def test_the_watchdog_is_off_only_while_squeezing_so_a_dead_host_keeps_the_grip(
        rig: Rig) -> None:
    """The watchdog's own stop (goal = where the jaw is) would relax the squeeze: off while
    gripping, on again before the jaw moves."""
    grip_left(rig)
    rig.run(0.05)
    servo = rig.servo(LEFT)
    assert servo.register(g.ADDR_BUS_WATCHDOG) == 0
    before = servo.current_ma
    rig.host_dead(0.5)  # the host dies holding the object
    assert servo.watchdog_fired_s is None
    assert servo.torque_enabled and servo.current_ma > 0.95 * before
    assert abs(servo.theta_rad - OBJECT_RAD) < 0.05


def test_the_watchdog_is_on_again_before_the_jaw_moves(rig: Rig) -> None:
    grip_left(rig)
    rig.run(0.05)
    servo = rig.servo(LEFT)
    assert servo.register(g.ADDR_BUS_WATCHDOG) == 0
    rig.run(0.01, {LEFT: GripperCommand.position(1.0, 300.0)})  # open: armed before the goal
    assert servo.register(g.ADDR_BUS_WATCHDOG) == 5
    rig.run(0.05, {LEFT: GripperCommand.position(1.0, 300.0)})
    assert servo.register(g.ADDR_BUS_WATCHDOG) == 5  # and stays on while it moves
    last = servo.last_instruction_s
    rig.host_dead(0.2)  # the host dies while the jaw opens
    assert servo.watchdog_fired_s is not None
    assert 0.100 <= servo.watchdog_fired_s - last <= 0.102
    with rig.bus.lock:
        goal = servo.register(g.ADDR_GOAL_POSITION)
        present = servo.register(g.ADDR_PRESENT_POSITION)
    assert abs(goal - present) <= 2 and servo.torque_enabled  # stopped in place
    assert OBJECT_RAD < servo.theta_rad < 1.0


def test_with_the_watchdog_on_while_gripping_a_dead_host_loosens_the_squeeze(rig: Rig) -> None:
    """What the choice above avoids, measured on the emulated servo: the watchdog's stop keeps
    about position_gain / (position_gain + contact_stiffness) of the squeeze (20 % here)."""
    rig.subs[LEFT].disarm_while_gripping = False
    grip_left(rig)
    servo = rig.servo(LEFT)
    before = servo.current_ma
    rig.host_dead(0.4)
    assert servo.watchdog_fired_s is not None and servo.torque_enabled
    assert servo.current_ma < 0.3 * before, (before, servo.current_ma)
