"""The supervisor with the real lift driver and firmware (lock-step): what reaches the port."""

from __future__ import annotations

import math

import pytest
from supervisor_rig import make_rig

from yor_host.commands import LIFT_STOP, Feedback, LiftCommand, Source
from yor_host.core.errors import CommandError
from yor_host.safety.supervisor import State, SupervisorError


def test_starts_disabled_and_nothing_moves_until_enabled() -> None:
    rig = make_rig()
    rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.02), rig.now)
    rig.run(0.3)
    assert rig.sup.state("lift") is State.DISABLED
    assert not [f for f in rig.sent if f.kind in ("velocity", "move", "home")]
    assert rig.sim.duty == 0


def test_enable_then_velocity_is_capped_ramped_and_reported() -> None:
    rig = make_rig()
    rig.sup.enable("lift", rig.now)
    outs = []
    for _ in range(30):
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(1.0), rig.now)
        outs.append(rig.tick()["lift"])
    vel = [f.value for f in rig.sent if f.kind == "velocity"]
    cap = rig.cfg.lift.speed_max_mps
    assert vel and max(vel) <= cap + 1e-9
    assert vel[0] <= rig.cfg.lift.accel_mps2 * rig.cfg.safety.control_period_s + 1e-6  # from rest
    first = outs[0]
    fields = {c.field for c in first.changes}  # type: ignore[attr-defined]
    assert "velocity_mps" in fields
    assert any("speed cap" in c.limit for c in first.changes)  # type: ignore[attr-defined]
    assert rig.sim.max_abs_velocity_mps <= 0.035


def test_within_limits_passes_unchanged_in_steady_state() -> None:
    rig = make_rig()
    rig.sup.enable("lift", rig.now)
    v = 0.01
    out = None
    for _ in range(40):
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(v), rig.now)
        out = rig.tick()["lift"]
    assert out is not None
    assert out.sent == LiftCommand.velocity(v) and out.changes == []  # type: ignore[attr-defined]


def test_non_finite_and_out_of_range_are_refused_naming_the_field_and_stop() -> None:
    rig = make_rig()
    rig.sup.enable("lift", rig.now)
    for _ in range(10):
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.02), rig.now)
        rig.tick()
    with pytest.raises(CommandError, match="velocity_mps") as e:
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(math.nan), rig.now)
    assert e.value.field == "velocity_mps" and "finite" in e.value.limit
    out = rig.tick()["lift"]
    assert out.sent == LIFT_STOP  # type: ignore[attr-defined]
    before = len([f for f in rig.sent if f.kind == "move"])
    with pytest.raises(CommandError, match=r"height_m = 1\.5.*operating range"):
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand.move_to(1.5), rig.now)
    rig.run(0.2)
    assert len([f for f in rig.sent if f.kind == "move"]) == before
    assert rig.sup.state("lift") is State.ENABLED  # refused input is not a fault


def test_silent_source_gets_the_stop_within_its_timeout() -> None:
    rig = make_rig()
    rig.sup.enable("lift", rig.now)
    for _ in range(20):
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.02), rig.now)
        rig.tick()
    t_last = rig.now
    out = rig.tick()["lift"]
    while out.sent != LIFT_STOP:  # type: ignore[attr-defined]
        out = rig.tick()["lift"]
    timeout = rig.cfg.safety.teleop_timeout_s
    assert rig.now - t_last <= timeout + rig.cfg.safety.control_period_s + 1e-9
    assert out.stopped_because == "no fresh command"  # type: ignore[attr-defined]
    rig.run(0.5)
    assert rig.sim.duty == 0 and rig.sup.state("lift") is State.ENABLED
    # A fresh command resumes from rest.
    rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.03), rig.now)
    rig.tick()
    vel = [f for f in rig.sent if f.kind == "velocity"]
    assert vel[-1].value <= rig.cfg.lift.accel_mps2 * rig.cfg.safety.control_period_s + 1e-6


def test_stale_feedback_latches_and_never_resumes_by_itself() -> None:
    rig = make_rig()
    rig.sup.enable("lift", rig.now)
    rig.sim.link.rx_filter = lambda data: b""  # the board goes silent
    t0 = rig.now
    while rig.sup.state("lift") is State.ENABLED:
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.01), rig.now)
        rig.tick()
        assert rig.now - t0 < 1.0
    assert rig.sup.state("lift") is State.FAULT
    assert "stale" in rig.sup.latched_reason("lift")
    assert rig.now - t0 <= rig.cfg.lift.telemetry_timeout_s + 2 * rig.cfg.safety.control_period_s
    rig.sim.link.rx_filter = None  # feedback is back ...
    for _ in range(20):
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.01), rig.now)
        rig.tick()
    assert rig.sup.state("lift") is State.FAULT  # ... but nothing resumes without a reset
    rig.sup.reset(rig.now, Source.TELEOP)
    assert rig.sup.state("lift") is State.DISABLED
    rig.sup.enable("lift", rig.now)
    assert rig.sup.state("lift") is State.ENABLED


def test_estop_latches_until_release_and_reset() -> None:
    rig = make_rig()
    rig.sup.enable("lift", rig.now)
    rig.sim.estop = True  # the hardware loop opens; the Pico reads it and reports it
    for _ in range(10):
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.02), rig.now)
        rig.tick()
    assert rig.sup.state("lift") is State.ESTOPPED and rig.sup.estop.latched
    with pytest.raises(SupervisorError, match="still pressed"):
        rig.sup.reset(rig.now, Source.TELEOP)
    with pytest.raises(SupervisorError, match="e-stop latched"):
        rig.sup.enable("lift", rig.now)
    rig.sim.estop = False
    rig.run(0.2)
    assert rig.sup.state("lift") is State.ESTOPPED  # released is not reset
    rig.sup.reset(rig.now, Source.TELEOP)
    rig.run(0.3)  # the firmware's own latch is cleared by the supervisor's reset
    rig.sup.enable("lift", rig.now)
    for _ in range(10):
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.02), rig.now)
        rig.tick()
    assert rig.sim.duty != 0


def test_software_estop_stops_everything() -> None:
    rig = make_rig()
    rig.sup.enable("lift", rig.now)
    for _ in range(10):
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.02), rig.now)
        rig.tick()
    rig.sup.request_estop("operator button", rig.now)
    n = len(rig.sent)
    for _ in range(10):
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.02), rig.now)
        rig.tick()
    assert all(f.kind == "stop" for f in rig.sent[n:])
    assert rig.sim.duty == 0
    rig.sup.reset(rig.now, Source.TELEOP)
    assert rig.sup.state("lift") is State.DISABLED


def test_teleop_takes_over_from_navigation() -> None:
    rig = make_rig()
    rig.sup.enable("lift", rig.now)
    out = None
    for _ in range(5):
        rig.sup.submit(Source.NAVIGATION, "lift", LiftCommand.velocity(0.02), rig.now)
        out = rig.tick()["lift"]
    assert out is not None and out.source is Source.NAVIGATION  # type: ignore[attr-defined]
    rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(-0.01), rig.now)
    rig.sup.submit(Source.NAVIGATION, "lift", LiftCommand.velocity(0.02), rig.now)
    out = rig.tick()["lift"]
    assert out.source is Source.TELEOP  # type: ignore[attr-defined]
    # Teleop goes quiet: navigation stays locked out for the takeover hold (the lift stops).
    for _ in range(int(0.5 / rig.cfg.safety.control_period_s)):
        rig.sup.submit(Source.NAVIGATION, "lift", LiftCommand.velocity(0.02), rig.now)
        out = rig.tick()["lift"]
    assert out.sent == LIFT_STOP  # type: ignore[attr-defined]
    rig.run(rig.cfg.safety.takeover_hold_s)
    rig.sup.submit(Source.NAVIGATION, "lift", LiftCommand.velocity(0.02), rig.now)
    out = rig.tick()["lift"]
    assert out.source is Source.NAVIGATION  # type: ignore[attr-defined]


def test_reordered_or_duplicate_feedback_never_moves_state_back() -> None:
    rig = make_rig()
    fb = Feedback("lift_pico", rig.now, 100.0, boot_id=7)
    assert rig.sup.feedback("lift", fb, rig.now)
    assert not rig.sup.feedback("lift", fb, rig.now)  # duplicate
    older = Feedback("lift_pico", rig.now, 99.0, boot_id=7, estop_input=True)
    assert not rig.sup.feedback("lift", older, rig.now)  # reordered: ignored entirely
    assert not rig.sup.estop.latched


def test_low_supply_refuses_enable_and_a_brown_out_latches() -> None:
    from dataclasses import replace

    from yor_host.config import load_config

    cfg = load_config()
    cfg = replace(cfg, safety=replace(cfg.safety, min_supply_v=20.0))
    rig = make_rig(cfg)
    rig.sup.feedback("lift", Feedback("lift_pico", rig.now, 1e9, boot_id=1, supply_v=18.5),
                     rig.now)
    with pytest.raises(SupervisorError, match=r"18\.50 V below safety.min_supply_v"):
        rig.sup.enable("lift", rig.now)
    rig.sup.feedback("lift", Feedback("lift_pico", rig.now, 1e9 + 1, boot_id=1, supply_v=24.0),
                     rig.now)
    rig.sup.enable("lift", rig.now)
    rig.sup.feedback("lift", Feedback("lift_pico", rig.now, 1e9 + 2, boot_id=1, supply_v=17.0),
                     rig.now)
    assert rig.sup.state("lift") is State.FAULT
    assert "brown-out" in rig.sup.latched_reason("lift")


def test_transitions_are_logged_with_reasons() -> None:
    rig = make_rig()
    rig.sup.enable("lift", rig.now)
    rig.sup.request_estop("test", rig.now)
    rig.sup.reset(rig.now, Source.TELEOP)
    trail = [(t.old, t.new, t.reason) for t in rig.sup.transitions]
    assert trail == [(State.DISABLED, State.ENABLED, "enabled by request"),
                     (State.ENABLED, State.ESTOPPED, "software e-stop: test"),
                     (State.ESTOPPED, State.DISABLED, "reset")]


def test_a_stalled_host_resumes_from_rest_not_with_a_jump() -> None:
    """Regression (found by the soak): after a 0.4 s stall the rate limiter used the whole gap."""
    rig = make_rig()
    rig.sup.enable("lift", rig.now)
    for _ in range(20):
        rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.035), rig.now)
        rig.tick()
    rig.sim.sleep(0.4)  # the host is frozen; the firmware's watchdogs stop the lift
    rig.sup.submit(Source.TELEOP, "lift", LiftCommand.velocity(0.035), rig.now)
    n = len(rig.sent)
    rig.tick()
    vel = [f for f in rig.sent[n:] if f.kind == "velocity"]
    step = rig.cfg.lift.accel_mps2 * rig.cfg.safety.control_period_s
    assert vel and vel[0].value <= step + 1e-6


def test_a_refused_reset_changes_nothing() -> None:
    """Regression (hypothesis): a reset refused for stale feedback used to clear the e-stop
    latch anyway, and the next enable() then succeeded."""
    rig = make_rig()
    rig.sup.enable("lift", rig.now)
    rig.sim.sleep(0.3)  # the host stalls: feedback goes stale
    rig.sup.request_estop("test", rig.now)
    with pytest.raises(SupervisorError, match="stale"):
        rig.sup.reset(rig.now, Source.TELEOP)
    assert rig.sup.estop.latched
    with pytest.raises(SupervisorError, match="e-stop latched"):
        rig.sup.enable("lift", rig.now)
    rig.run(rig.sup.config.reset_release_s)  # fresh feedback; the press released
    rig.sup.reset(rig.now, Source.TELEOP)
    rig.sup.enable("lift", rig.now)
    assert rig.sup.state("lift") is State.ENABLED


def test_reset_only_by_an_operator_and_only_on_a_rising_edge() -> None:
    rig = make_rig()
    rig.sup.enable("lift", rig.now)
    rig.sup.request_estop("test", rig.now)
    for source in (Source.NAVIGATION, Source.POLICY):
        with pytest.raises(SupervisorError, match=f"only an operator.*not {source.name.lower()}"):
            rig.sup.reset(rig.now, source)
        assert rig.sup.estop.latched
    rig.sup.reset(rig.now, Source.TELEOP)  # the first press acts
    assert not rig.sup.estop.latched
    # A held press (a stream of requests) acts once: a new latch is not cleared by it.
    rig.sup.enable("lift", rig.now)
    rig.sup.request_estop("again", rig.now)
    for _ in range(30):  # 0.6 s of requests every 20 ms (50 Hz): all one held press
        rig.tick()
        with pytest.raises(SupervisorError, match="held press acts once"):
            rig.sup.reset(rig.now, Source.TELEOP)
        assert rig.sup.estop.latched
    rig.run(rig.sup.config.reset_release_s)  # released ...
    rig.sup.reset(rig.now, Source.TELEOP)  # ... and pressed again
    assert not rig.sup.estop.latched
