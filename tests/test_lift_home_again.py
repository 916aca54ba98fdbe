"""Homing an already-homed lift: ``yor lift home``'s wait (``SupervisedLift.home``) and the lift
demo's ``home`` return only once the board has taken this HOME and homed again, never on the
telemetry from before HOME reached it (which shows homed and idle). Lock-step: the firmware core,
the plant and the host driver on one simulated clock; every figure is the plant's true position."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from hil_sim.lift_demo import home as demo_home
from hil_sim.lift_demo import move_and_measure, supervised
from hil_sim.lockstep import LiftLockstep
from yor_host.config import load_config
from yor_host.safety.session import SupervisedLift

HomeFn = Callable[[SupervisedLift], object]
HOMES: dict[str, HomeFn] = {"session": SupervisedLift.home, "demo": demo_home}


def homed_rig() -> tuple[LiftLockstep, SupervisedLift]:
    robot = load_config()
    sim = LiftLockstep({"initial_position_m": 0.03}, seed=1)
    session = supervised(robot, sim)
    session.connect()
    session.enable()
    demo_home(session)
    session.stop()
    session.spin(0.1)
    assert sim.plant.position_m < 0.5e-3  # on the bottom end stop
    return sim, session


@pytest.mark.parametrize("which", sorted(HOMES))
def test_homing_again_from_up_the_column_goes_down_to_the_bottom(which: str) -> None:
    sim, session = homed_rig()
    lift = session.cfg.lift
    up = lift.travel_to_height_m(0.050)  # 50 mm above the bottom end
    assert move_and_measure(session, sim, up).reached
    assert sim.plant.position_m > 0.045
    tel = session.driver.telemetry
    assert tel is not None and tel.homed and tel.state == "idle"  # what a stale wait accepts
    t0 = sim.t_s
    HOMES[which](session)
    # Done means down on the bottom end again, homed there, which takes the 50 mm at homing speed.
    assert sim.plant.position_m < 0.5e-3, sim.plant.position_m
    assert sim.t_s - t0 >= 0.050 / lift.homing_speed_mps
    tel = session.driver.telemetry
    assert tel is not None and tel.homed and tel.state == "idle" and abs(tel.travel_m) < 1e-3


@pytest.mark.parametrize("which", sorted(HOMES))
def test_homing_again_on_the_bottom_backs_off_and_comes_back(which: str) -> None:
    sim, session = homed_rig()
    highest = [0.0]

    def watch(s: LiftLockstep) -> None:
        highest[0] = max(highest[0], s.plant.position_m)

    sim.on_step.append(watch)
    HOMES[which](session)
    sim.on_step.remove(watch)
    # The firmware's homing backs off 5 mm first (HOME_BACKOFF_UM), then stalls on the bottom end.
    assert highest[0] >= 4.5e-3, highest[0]
    assert sim.plant.position_m < 0.5e-3
    tel = session.driver.telemetry
    assert tel is not None and tel.homed and tel.state == "idle"
