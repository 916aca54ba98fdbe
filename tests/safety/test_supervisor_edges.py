"""Supervisor requests the other tests leave out (found by mutation testing, scripts/mutation.py):
disabling one subsystem or all, resetting one subsystem, releasing a teleop takeover, the
feedback ages and device faults the runtime reports, and when the lift session calls a move
settled. Real lifts on the lock-step simulator."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest
from supervisor_rig import make_rig

from hil_sim.lift_demo import home, supervised
from hil_sim.lockstep import LiftLockstep
from yor_host.commands import Feedback, LiftCommand, Source
from yor_host.config import load_config
from yor_host.hal.lift import LiftDriver
from yor_host.safety.lift import LiftSubsystem
from yor_host.safety.session import supervisor_config
from yor_host.safety.supervisor import State, Supervisor, SupervisorError


@dataclass
class TwoLifts:
    """Two supervised lifts (each its own simulated Pico, on one clock) under one supervisor."""

    sims: tuple[LiftLockstep, LiftLockstep]
    drivers: tuple[LiftDriver, LiftDriver]
    sup: Supervisor

    @property
    def now(self) -> float:
        return self.sims[0].now()

    def tick(self) -> None:
        for sim in self.sims:
            sim.sleep(0.02)
        for drv in self.drivers:
            drv.service(self.now)
        self.sup.step(self.now)


def two_lifts() -> TwoLifts:
    cfg = load_config()
    sims = (LiftLockstep({"initial_position_m": 0.03}, seed=0),
            LiftLockstep({"initial_position_m": 0.03}, seed=1))
    drivers = tuple(LiftDriver(cfg.lift, open_transport=s.link.host_end) for s in sims)
    subs = [LiftSubsystem(cfg.lift, d, cfg.safety.serial_bad_frames_per_s_max) for d in drivers]
    subs[1].name = "lift_b"  # a second supervised device of the same kind
    rig = TwoLifts(sims, (drivers[0], drivers[1]), Supervisor(subs, supervisor_config(cfg)))
    for _ in range(5):
        rig.tick()
    return rig


def test_disable_one_subsystem_leaves_the_other_enabled() -> None:
    rig = two_lifts()
    rig.sup.enable(None, rig.now)
    assert [rig.sup.state(n) for n in ("lift", "lift_b")] == [State.ENABLED] * 2
    rig.sup.disable("lift", rig.now)
    assert rig.sup.state("lift") is State.DISABLED
    assert rig.sup.state("lift_b") is State.ENABLED
    tr = rig.sup.transitions[-1]
    assert (tr.subsystem, tr.old, tr.new, tr.reason, tr.t_s) == (
        "lift", State.ENABLED, State.DISABLED, "disabled by request", rig.now)
    rig.sup.disable(None, rig.now)
    assert [rig.sup.state(n) for n in ("lift", "lift_b")] == [State.DISABLED] * 2
    assert sorted(rig.sup.subsystems()) == ["lift", "lift_b"]


def test_disable_is_never_refused_and_an_earlier_time_counts_as_the_last() -> None:
    rig = make_rig(homed=False)
    rig.sup.enable("lift", rig.now)
    last = rig.now
    rig.sup.disable(None, last - 5.0)  # a clock running backwards is no reason not to disable
    assert rig.sup.state("lift") is State.DISABLED
    assert rig.sup.transitions[-1].t_s == last
    assert rig.sup.transitions[-1].reason == "disabled by request"
    assert rig.sup.now_s == last


def test_feedback_age_is_inf_before_any_feedback_and_measured_from_arrival() -> None:
    cfg = load_config()
    sim = LiftLockstep({"initial_position_m": 0.03}, seed=0)
    driver = LiftDriver(cfg.lift, open_transport=sim.link.host_end)
    sup = Supervisor([LiftSubsystem(cfg.lift, driver)], supervisor_config(cfg))
    sup.step(5.0)
    assert sup.feedback_age_s("lift") == {"lift_pico": math.inf}
    sup.feedback("lift", Feedback("lift_pico", 10.0, 1.0, boot_id=3), 10.0)
    assert sup.feedback_age_s("lift") == {"lift_pico": 0.0}
    assert sup.feedback_age_s("lift", 10.25) == {"lift_pico": pytest.approx(0.25)}


def test_device_faults_report_the_last_samples_faults_and_notices() -> None:
    rig = make_rig(homed=False)
    t = rig.now
    fb = Feedback("lift_pico", t, 1e9, boot_id=99, notices=("host silent",))
    rig.sup.feedback("lift", fb, t)
    assert rig.sup.device_faults("lift") == {"lift_pico": ("host silent",)}
    assert rig.sup.state("lift") is State.DISABLED  # a notice is not latched


def test_reset_subsystem_clears_its_own_fault_once_its_feedback_is_fresh() -> None:
    rig = two_lifts()
    rig.sup.enable(None, rig.now)
    rig.sims[0].link.rx_filter = lambda data: b""  # the first lift's board goes silent
    for _ in range(20):
        rig.tick()
    assert rig.sup.state("lift") is State.FAULT
    assert rig.sup.state("lift_b") is State.ENABLED
    with pytest.raises(SupervisorError, match="lift: cannot reset: lift_pico feedback still stale"):
        rig.sup.reset_subsystem("lift", rig.now)
    assert rig.sup.state("lift") is State.FAULT and rig.sup.latched_reason("lift")
    rig.sims[0].link.rx_filter = None
    for _ in range(3):
        rig.tick()
    rig.sup.reset_subsystem("lift", rig.now)
    assert rig.sup.state("lift") is State.DISABLED
    assert rig.sup.latched_reason("lift") == ""
    assert rig.sup.transitions[-1].reason == "reset"
    assert rig.sup.state("lift_b") is State.ENABLED  # the other one untouched
    rig.sup.enable("lift", rig.now)
    assert rig.sup.state("lift") is State.ENABLED


def test_reset_subsystem_is_refused_while_the_estop_is_latched() -> None:
    rig = two_lifts()
    rig.sup.enable(None, rig.now)
    rig.sup.request_estop("test", rig.now)
    rig.tick()
    with pytest.raises(SupervisorError, match="lift_b: cannot reset alone: e-stop latched"):
        rig.sup.reset_subsystem("lift_b", rig.now)
    assert rig.sup.state("lift_b") is State.ESTOPPED
    assert rig.sup.estop.latched


def test_released_takeover_lets_navigation_drive_at_once() -> None:
    rig = make_rig()
    rig.sup.enable("lift", rig.now)
    rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.0), rig.now)
    rig.tick()
    rig.sim.sleep(0.3)  # teleop silent past its timeout, still within the takeover hold
    rig.sup.submit(Source.NAVIGATION, "lift", LiftCommand.velocity(0.01), rig.now)
    assert rig.tick()["lift"].source is None  # type: ignore[attr-defined]
    rig.sup.release_takeover("lift")
    rig.sup.submit(Source.NAVIGATION, "lift", LiftCommand.velocity(0.01), rig.now)
    assert rig.tick()["lift"].source is Source.NAVIGATION  # type: ignore[attr-defined]


def test_a_reset_clears_the_latched_reason_and_a_held_press_says_how_to_reset() -> None:
    rig = make_rig(homed=False)
    rig.sup.enable("lift", rig.now)
    rig.sim.link.rx_filter = lambda data: b""  # silent board: a latched fault
    for _ in range(10):
        rig.tick()
    assert rig.sup.latched_reason("lift")
    rig.sim.link.rx_filter = None
    for _ in range(10):
        rig.tick()
    rig.sup.reset(rig.now, Source.TELEOP)
    assert rig.sup.latched_reason("lift") == ""
    with pytest.raises(SupervisorError) as e:
        rig.sup.reset(rig.now, Source.TELEOP)  # the same press, still held
    assert str(e.value).endswith("a held press acts once); release and press again")


def test_the_session_calls_the_lift_settled_only_idle_at_its_target() -> None:
    cfg = load_config()
    sim = LiftLockstep({"initial_position_m": 0.03}, seed=0)
    session = supervised(cfg, sim)
    driver = session.driver
    session.connect()
    session.enable()
    home(session)
    session.spin(0.1)
    assert session.telemetry_settled()  # idle, no height asked
    tel = driver.telemetry
    assert tel is not None
    goal = tel.height_m + 0.03
    assert not session.telemetry_settled(goal)  # idle, but not there
    session.run(LiftCommand.move_to(goal))
    session.spin(0.1)
    assert driver.telemetry is not None and driver.telemetry.state == "moving"
    assert not session.telemetry_settled() and not session.telemetry_settled(goal)
    session.wait_until(lambda: session.telemetry_settled(goal), 5.0, "the move")
    assert not session.telemetry_settled(goal + 0.02)  # at its target, not at that height
