"""The supervisor's own clock (lock-step lift, real driver and firmware): commands and feedback are
stamped on arrival, client and device stamps only measure latency, and a clock running backwards
is refused with every subsystem stopped."""

from __future__ import annotations

import pytest
from supervisor_rig import make_rig

from yor_host.commands import LIFT_STOP, Feedback, LiftCommand, Source
from yor_host.safety.supervisor import CLOCK_RULE, State, SupervisorError


def _moving(rig, v: float = 0.02, ticks: int = 20) -> None:  # type: ignore[no-untyped-def]
    rig.sup.enable("lift", rig.now)
    for _ in range(ticks):
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(v), rig.now)
        rig.tick()
    assert rig.sim.duty != 0


def test_a_command_stamped_in_the_future_does_not_stay_live() -> None:
    rig = make_rig()
    _moving(rig)
    t_sub = rig.now
    # The client claims its command is from 100 s in the future: it lives from its arrival.
    rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.02), t_sub, stamp_s=t_sub + 100)
    assert rig.sup.command_latency_s("lift") == pytest.approx(-100.0)
    out = rig.tick()["lift"]
    while out.sent != LIFT_STOP:  # type: ignore[attr-defined]
        out = rig.tick()["lift"]
        assert rig.now - t_sub < 1.0
    assert out.stopped_because == "no fresh command"  # type: ignore[attr-defined]
    assert rig.now - t_sub <= rig.cfg.safety.teleop_timeout_s + 2 * rig.cfg.safety.control_period_s
    rig.run(0.5)
    assert rig.sim.duty == 0


def test_a_submit_in_the_future_then_the_real_time_is_refused_and_stops() -> None:
    rig = make_rig()
    _moving(rig)
    rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.02), rig.now + 100.0)
    with pytest.raises(SupervisorError, match=CLOCK_RULE):
        rig.tick()  # the real time is now "backwards" of the command's claimed arrival
    assert rig.sent[-1].kind == "stop"
    assert rig.sup.clock_refusals == 1


def test_now_going_backwards_is_refused_the_subsystems_stop_and_the_command_is_gone() -> None:
    rig = make_rig()
    _moving(rig)
    rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.02), rig.now)
    rig.tick()
    back = rig.now - 0.05
    n_sent = len(rig.sent)
    with pytest.raises(SupervisorError, match="earlier than the last time seen") as e:
        rig.sup.step(back)
    assert CLOCK_RULE in str(e.value)
    assert [f.kind for f in rig.sent[n_sent:]] == ["stop"]  # the lift got its stop at once
    with pytest.raises(SupervisorError, match=CLOCK_RULE):
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.02), back)
    with pytest.raises(SupervisorError, match=CLOCK_RULE):
        rig.sup.enable("lift", back)
    # Time moves on: the last command is not live (it was dropped), nothing moves again.
    out = rig.tick()["lift"]
    assert out.sent == LIFT_STOP and out.stopped_because == "no fresh command"  # type: ignore[attr-defined]
    rig.run(0.5)
    assert rig.sim.duty == 0
    assert all(f.kind not in ("velocity", "move") for f in rig.sent[n_sent:])
    assert rig.sup.state("lift") is State.ENABLED  # not latched: a fresh command resumes
    # The e-stop is never refused, whatever time it carries.
    rig.sup.request_estop("operator", rig.now - 10.0)
    assert rig.sup.state("lift") is State.ESTOPPED


def test_feedback_stamped_in_the_future_cannot_hold_the_watchdog_off() -> None:
    rig = make_rig()
    _moving(rig, v=0.01)
    tel = rig.driver.telemetry
    assert tel is not None
    # One sample whose stamps claim it arrives 1000 s from now (a device or driver clock gone
    # wrong); then the board goes silent.
    future = Feedback("lift_pico", arrival_s=rig.now + 1000.0, device_stamp=tel.uptime_s + 1000.0,
                      boot_id=tel.boot_id)
    assert rig.sup.feedback("lift", future, rig.now)
    assert rig.sup.feedback_age_s("lift")["lift_pico"] == pytest.approx(0.0)
    rig.sim.link.rx_filter = lambda data: b""
    t0 = rig.now
    while rig.sup.state("lift") is State.ENABLED:
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.01), rig.now)
        rig.tick()
        assert rig.now - t0 < 1.0
    assert rig.sup.state("lift") is State.FAULT
    assert "stale" in rig.sup.latched_reason("lift")
    assert rig.now - t0 <= rig.cfg.lift.telemetry_timeout_s + 2 * rig.cfg.safety.control_period_s
    rig.run(0.3)
    assert rig.sim.duty == 0


def test_feedback_freshness_is_never_later_than_the_supervisors_clock() -> None:
    rig = make_rig()
    tel = rig.driver.telemetry
    assert tel is not None
    late = Feedback("lift_pico", arrival_s=rig.now - 0.15, device_stamp=tel.uptime_s + 5.0,
                    boot_id=tel.boot_id)
    assert rig.sup.feedback("lift", late, rig.now)
    # A driver that received it 150 ms ago: it is 150 ms old, not fresh because it was polled now.
    assert rig.sup.feedback_age_s("lift")["lift_pico"] == pytest.approx(0.15)
