"""The lift's 35 mm/s cap is a firmware ceiling on the *measured* speed, not only on the reference:
gains the firmware accepts (``kp_pos_per_s = 30``, ``kp_vel_duty_per_mm_s = 0.2``, which once
saturated the duty and drove the plant at 57 mm/s) keep the plant's true speed within a stated
margin of the cap, on steps up and down through the supervisor (``yor lift step``'s
``step_response``), in lock-step against the motor-and-screw plant; the shipped gains' step
responses stay as docs/lift_tuning.md's table has them. Every speed here is the plant's own."""

from __future__ import annotations

from yor_lift_fw import control

from hil_sim.lift_demo import home, supervised
from hil_sim.lockstep import LiftLockstep
from yor_host.config import load_config, with_overrides
from yor_host.hal import lift_calibrate as lc
from yor_host.hal.lift import fault_names
from yor_host.safety.lift import LATCHED_FAULT_NAMES
from yor_host.safety.session import SupervisedLift

CAP_MM_S = 35.0
# The true speed may exceed the cap by at most this: the firmware's windowed speed resolves one
# count in 35 ms (1.4 mm/s at 20 counts/mm) and lags the column by ~20 ms, and the duty may grow
# 0.05 per period meanwhile. Measured worst over plant seeds 0-3 and gains at the bounds: 1.2.
MARGIN_MM_S = 3.0
HOT = {"kp_pos_per_s": 30.0, "kp_vel_duty_per_mm_s": 0.2}


def rig(overrides: dict[str, float]) -> tuple[LiftLockstep, SupervisedLift]:
    robot = with_overrides(load_config(), {f"lift.{k}": v for k, v in
                                           {"telemetry_period_ms": 5, **overrides}.items()})
    sim = LiftLockstep({"initial_position_m": 0.03}, seed=1)
    session = supervised(robot, sim)
    session.connect()
    session.enable()
    home(session)
    return sim, session


def steps(sim: LiftLockstep, session: SupervisedLift, heights: tuple[float, ...],
          true_max_mm_s: float) -> list[tuple[lc.StepResponse, float]]:
    """Each step's response and the plant's true peak speed, which must stay <= true_max_mm_s
    (checked first, also when a step does not settle)."""
    out = []
    for h in heights:
        sim.max_abs_velocity_mps = 0.0
        try:
            r = lc.step_response(session, session.cfg.lift, h)
        finally:
            true_peak = sim.max_abs_velocity_mps * 1000.0
            assert true_peak <= true_max_mm_s, (h, true_peak)
        out.append((r, true_peak))
    return out


def test_accepted_hot_gains_keep_the_true_speed_within_the_margin_of_the_cap() -> None:
    sim, session = rig(HOT)  # accepted: with_overrides and the firmware's bounds took them
    tel = session.driver.telemetry
    assert tel is not None and tel.params_set and tel.homed
    # Up the whole travel once (verified: moves at cruise after), then steps down and up.
    for r, _ in steps(sim, session, (1.22, 0.90, 0.91, 0.90, 1.10, 0.90), CAP_MM_S + MARGIN_MM_S):
        assert abs(r.overshoot_mm) <= 0.5, r.line()
    tel = session.driver.telemetry
    assert tel is not None and tel.faults == () and tel.state == "idle"


def test_the_shipped_gains_step_as_the_tuning_table_says() -> None:
    sim, session = rig({})
    results = steps(sim, session, (1.22, 0.90, 0.91, 0.90, 1.10, 0.90), CAP_MM_S)
    for r, true_peak in results[2:]:
        # docs/lift_tuning.md: rise within 0.02 s of the reference's (as before the governor, on
        # this seed: 0.28/0.30 s for 10 mm, 5.32-5.34 s for 200 mm), no overshoot beyond one
        # count, the encoder's peak at cruise, the plant's under the cap.
        assert r.rise_time_s is not None, r.line()
        assert abs(r.rise_time_s - r.profile_rise_time_s) <= 0.025, r.line()
        assert r.settle_time_s is not None and abs(r.steady_state_error_mm) <= 0.3 + 1e-9
        assert r.overshoot_mm <= 0.05 + 1e-9, r.line()
        assert r.peak_duty < 0.7 and r.peak_speed_mm_s <= 33.0, r.line()
        assert true_peak <= 34.0, (true_peak, r.line())


def test_overspeed_is_a_latched_fault_the_host_names() -> None:
    assert fault_names(control.F_OVERSPEED) == ("overspeed",)
    assert "overspeed" in LATCHED_FAULT_NAMES
