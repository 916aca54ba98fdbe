"""Edges of the supervised session of the one-shot tools (host/yor_host/safety/session.py: the
CLI's ``yor lift``, the demos) found by mutation testing (scripts/mutation.py): connecting works on
a stopped robot and keeps to its timeout, a firmware refusal ends a wait with its reason,
``spin`` runs the loop for the time asked, and the supervisor takes ``[safety]`` as configured.

On the lock-step lift simulator (its clock is the session's): no wall-clock timing."""

from __future__ import annotations

import pytest

from hil_sim.lift_demo import supervised
from hil_sim.lockstep import LiftLockstep
from yor_host.commands import LiftCommand, Source
from yor_host.config import RobotConfig, load_config
from yor_host.config.loader import with_overrides
from yor_host.hal.lift import LiftError
from yor_host.safety.session import SupervisedLift, supervisor_config

CFG = load_config()


def session(cfg: RobotConfig = CFG) -> tuple[SupervisedLift, LiftLockstep]:
    sim = LiftLockstep({"initial_position_m": 0.03}, seed=0)
    return supervised(cfg, sim), sim


def test_connect_works_on_an_estopped_robot() -> None:
    """Connecting (and reporting status) must work while the robot is stopped: the e-stop keeps
    the lift from moving, not the tool from talking to it."""
    s, sim = session()
    s.supervisor.request_estop("test", sim.now())
    s.connect()
    assert s.driver.ready and s.driver.telemetry is not None
    assert s.driver.telemetry.params_set
    with pytest.raises(LiftError, match="e-stop"):
        s.enable()


def test_connect_keeps_to_the_timeout_it_is_given() -> None:
    s, sim = session()
    sim.link.tx_filter = lambda data: b""  # the host's bytes never reach the board
    t0 = sim.now()
    with pytest.raises(LiftError, match=r"timed out after 0\.3 s waiting for the lift handshake"):
        s.connect(timeout_s=0.3)
    assert 0.3 <= sim.now() - t0 < 0.3 + 2 * s.period_s
    assert CFG.lift.handshake_timeout_s + 1.0 > 0.3 + 2 * s.period_s  # the default differs


def test_a_firmware_refusal_ends_the_wait_with_its_reason() -> None:
    s, sim = session()
    s.connect()
    s.enable()
    assert not s.driver.telemetry.homed  # type: ignore[union-attr]
    s.run(LiftCommand.move_to(0.9))
    t0 = sim.now()
    with pytest.raises(LiftError, match=r"^the lift firmware refused move: not homed$"):
        s.wait_until(lambda: s.telemetry_settled(0.9), 5.0, "the move")
    assert sim.now() - t0 < 1.0  # at the refusal, not at the timeout


@pytest.mark.parametrize("duration_s", [0.0, 0.02, 0.05, 0.1])
def test_spin_runs_the_loop_for_the_time_asked_and_no_longer(duration_s: float) -> None:
    s, sim = session()
    s.connect()
    ticks: list[float] = []
    s.on_tick.append(lambda sess: ticks.append(sess.clock.now()))
    t0 = sim.now()
    s.spin(duration_s)
    elapsed = sim.now() - t0
    assert duration_s <= elapsed < duration_s + s.period_s
    assert len(ticks) == round(elapsed / s.period_s)
    assert len(ticks) == 0 if duration_s == 0.0 else len(ticks) >= 1


def test_the_takeover_hold_is_the_configured_one() -> None:
    """After a teleop command, navigation is ignored for ``safety.takeover_hold_s`` (here 0.5 s,
    not the supervisor's 1 s default), then it drives."""
    cfg = with_overrides(CFG, {"safety.takeover_hold_s": 0.5})
    assert supervisor_config(cfg).takeover_hold_s == 0.5
    s, sim = session(cfg)
    s.connect()
    s.enable()
    s.supervisor.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.0), sim.now())
    s.source = Source.NAVIGATION
    s.run(LiftCommand.velocity(0.0))
    s.spin(0.4)
    assert s.last_output is not None and s.last_output.source is None  # held: teleop is stale
    s.spin(0.2)
    assert s.last_output.source is Source.NAVIGATION
