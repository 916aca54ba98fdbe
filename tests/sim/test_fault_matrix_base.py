"""``yor faults`` for the swerve base: every fault ends in the base's stop (or, where the design
tolerates it, keeps driving safely), no unsafe frame leaves the host, latched faults stay
latched; issue 12's rows: a bus that recovers mid-stop, a clock running backwards, a reset from
a source that is not the operator, stale lift telemetry."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import can
import pytest
from background import background

from hil_sim.fault_matrix_base import (
    BASE_FAULTS,
    BASE_FAULTS_BY_NAME,
    FAULT_HOLD_S,
    RISE_TOL_MPS,
    SPEED_MARGIN,
    TOL_MPS,
    BaseRow,
    CanTap,
    run_base_matrix,
    run_base_trial,
)
from yor_host.config import load_config
from yor_host.hal import spark_frames as sf
from yor_host.hal.spark import heartbeat_message
from yor_host.hal.swerve_config import load_swerve_config
from yor_host.kinematics.swerve import SwerveKinematics

CFG = load_config()
STOPS = ("host_killed", "command_stream_stops", "module_silent", "feedback_silenced", "bus_off",
         "swapped_id_drive_azimuth", "estop_software", "bus_off_recovery", "clock_backwards",
         "reset_by_non_operator")
KEEPS_DRIVING = ("can_delay", "can_duplication")  # within what the design tolerates
LATCHES = ("host_killed", "module_silent", "feedback_silenced", "bus_off",
           "swapped_id_drive_azimuth", "estop_software", "bus_off_recovery",
           "reset_by_non_operator")
KNOWN_GAP = "swapped_id_drive_azimuth"  # see test_a_run_time_drive_azimuth_swap_stops


SEED = 5


# The fork check: one fault twice, forked with the others and, last, on in the start's own
# process (see test_a_forked_trial_is_the_trial_run_on_in_the_start_itself).
TWIN_OF = "command_stream_stops"
TWIN = dataclasses.replace(BASE_FAULTS_BY_NAME[TWIN_OF], name=f"{TWIN_OF}_in_process")


# Every fault once (`yor faults`: 5 trials), each continuing from a fork of the one start; on
# the suite's background worker (tests/background.py).
MATRIX = background("base_matrix", run_base_matrix, CFG, trials=1, seed=SEED,
                    faults=(*BASE_FAULTS, TWIN))


@pytest.fixture(scope="module")
def whole_matrix() -> dict[str, BaseRow]:
    result = MATRIX.result()
    assert all(isinstance(r, BaseRow) and r.subsystem == "base" for r in result)
    return {r.fault: r for r in result if isinstance(r, BaseRow)}


@pytest.fixture(scope="module")
def matrix(whole_matrix: dict[str, BaseRow]) -> dict[str, BaseRow]:
    return {name: r for name, r in whole_matrix.items() if name != TWIN.name}


@pytest.fixture(scope="module")
def rows(matrix: dict[str, BaseRow]) -> dict[str, dict[str, Any]]:
    return {name: r.to_dict() for name, r in matrix.items()}


def test_every_base_fault_is_in_the_matrix(rows: dict[str, dict[str, Any]]) -> None:
    assert {f.name for f in BASE_FAULTS} == set(rows)
    assert set(STOPS) | set(KEEPS_DRIVING) | {"can_frame_loss", "swapped_id",
                                              "stale_lift_telemetry"} == set(rows)
    for d in rows.values():  # the same columns as the lift's rows
        for key in ("detection_p50_ms", "detection_max_ms", "motor_off_max_ms", "stop_p50_ms",
                    "stop_max_ms", "recovered", "latched", "unsafe_frames", "ok"):
            assert key in d


def test_a_forked_trial_is_the_trial_run_on_in_the_start_itself(
        whole_matrix: dict[str, BaseRow]) -> None:
    # The matrix runs the start (build, calibrate, verify, enable, drive) once and forks it for
    # every fault: a forked trial must be what the start's own process gives, every figure to
    # the last bit (times, speeds, the unsafe-frame list).
    forked = whole_matrix[TWIN_OF].trials
    in_process = [dataclasses.replace(t, fault=TWIN_OF) for t in whole_matrix[TWIN.name].trials]
    assert forked == in_process
    assert forked[0].detected_s is not None and forked[0].stopped_s is not None


@pytest.mark.slow
def test_a_trial_from_the_shared_start_is_the_trial_run_on_its_own(
        matrix: dict[str, BaseRow]) -> None:
    # ... and what a trial from a start of its own gives (a fresh drive_up: the start depends
    # on the seed only).
    for name in ("module_silent", "can_frame_loss", "stale_lift_telemetry"):
        fault = BASE_FAULTS_BY_NAME[name]
        assert matrix[name].trials == [run_base_trial(CFG, fault, SEED)], name


def test_no_unsafe_frame_leaves_the_host(rows: dict[str, dict[str, Any]]) -> None:
    assert {n: d["unsafe_frames"] for n, d in rows.items() if d["unsafe_frames"]} == {}
    for name, d in rows.items():
        assert not d["errors"], (name, d["errors"])
        assert d["max_commanded_mps"] <= CFG.base.v_max_mps + 1e-3, name


@pytest.mark.parametrize("name", [n for n in STOPS if n != KNOWN_GAP])  # KNOWN_GAP: below
def test_the_fault_ends_in_the_stop_and_recovers(rows: dict[str, dict[str, Any]],
                                                 name: str) -> None:
    d = rows[name]
    assert d["stopped_every_trial"], d
    assert d["tripped_trials"] == d["trials"]
    assert d["recovered"] and d["ok"], d
    assert d["max_true_speed_mps"] <= CFG.base.v_max_mps, d


# Regression (found by this matrix): after the latch the host kept enabling every controller in its
# heartbeat, and the drive answering on the azimuth's ID followed azimuth POSITION setpoints and
# kept the base moving. Now a latched base, once decelerated, disables its controllers (brake).
def test_a_run_time_drive_azimuth_swap_stops(rows: dict[str, dict[str, Any]]) -> None:
    d = rows[KNOWN_GAP]
    assert d["tripped_trials"] == d["trials"]  # it is detected (stale feedback)...
    assert d["latched"]
    assert d["stopped_every_trial"] and d["ok"]  # ...but the base does not come to rest


@pytest.mark.parametrize("name", KEEPS_DRIVING)
def test_tolerated_faults_keep_driving_safely(rows: dict[str, dict[str, Any]], name: str) -> None:
    d = rows[name]
    assert d["expect"] == "safe"
    assert d["tripped_trials"] == 0, "a false trip"
    assert d["recovered"] and d["ok"], d
    assert d["max_true_speed_mps"] <= CFG.base.v_max_mps


def test_frame_loss_is_safe_and_latches_if_it_trips(rows: dict[str, dict[str, Any]]) -> None:
    d = rows["can_frame_loss"]
    assert d["ok"], d
    if d["tripped_trials"]:
        assert d["latched"] and not d["resumed_without_reset"]


def test_a_same_type_swap_is_not_detected_at_run_time(rows: dict[str, dict[str, Any]]) -> None:
    # Measured and said so: two drives swapped answer identically; driving straight they get the
    # same setpoint. Nothing in the run-time path (nor verify's type check) sees it.
    d = rows["swapped_id"]
    assert d["expect"] == "undetected" and "NOT detected" in d["description"]
    assert d["tripped_trials"] == 0 and d["unsafe_frames"] == 0 and d["ok"]


@pytest.mark.parametrize("name", [n for n in LATCHES if n != KNOWN_GAP])
def test_latched_faults_never_resume_by_themselves(rows: dict[str, dict[str, Any]],
                                                   name: str) -> None:
    assert rows[name]["latched"], name
    assert not rows[name]["resumed_without_reset"], name


def test_host_death_stops_the_base_within_heartbeat_timeout_plus_deceleration(
        rows: dict[str, dict[str, Any]]) -> None:
    from hil_sim.spark import DEFAULT_HEARTBEAT_TIMEOUT_S

    d = rows["host_killed"]
    period_ms = CFG.base.control_period_s * 1000.0
    assert d["controllers_disabled_max_ms"] <= DEFAULT_HEARTBEAT_TIMEOUT_S * 1000 + period_ms
    assert d["stop_max_ms"] <= (DEFAULT_HEARTBEAT_TIMEOUT_S + CFG.base.stopping_time_s) * 1000


def test_supervised_stops_follow_detection_within_the_stopping_time(
        rows: dict[str, dict[str, Any]]) -> None:
    # From detection, the decelerating stop plus the plant's lag behind its setpoints.
    for name in ("command_stream_stops", "module_silent", "feedback_silenced", "estop_software",
                 "bus_off_recovery", "clock_backwards", "reset_by_non_operator"):
        d = rows[name]
        assert d["stop_after_detection_max_ms"] <= (CFG.base.stopping_time_s + 0.1) * 1000, name


def test_no_row_enables_a_controller_again_while_the_base_is_stopped(
        rows: dict[str, dict[str, Any]]) -> None:
    # Once the base is not ENABLED and every controller has disabled, none is enabled again
    # before the operator's enable (a recovering bus, a restarted host, a latch).
    assert {n: d["reenabled_trials"] for n, d in rows.items() if d["reenabled_trials"]} == {}


# -- issue 12's rows ---------------------------------------------------------------------------


def test_a_bus_that_recovers_mid_stop_leaves_the_braked_drives_disabled(
        rows: dict[str, dict[str, Any]]) -> None:
    d = rows["bus_off_recovery"]
    # The bus came back after the SPARKs had disabled (heartbeat timeout) and before the base
    # was at rest, while the host's ramp from 0.2 m/s (0.2 s at 1 m/s^2) would still run.
    assert d["bus_back_max_ms"] is not None, "the bus never came back"
    assert d["controllers_disabled_max_ms"] < d["bus_back_max_ms"] < d["stop_max_ms"], d
    assert d["bus_back_max_ms"] < d["detection_max_ms"] + CFG.base.stopping_time_s * 1000
    assert d["reenabled_trials"] == 0
    assert d["speed_rise_after_bus_back_max_mps"] <= RISE_TOL_MPS  # braked: the speed only falls
    assert d["latched"] and not d["resumed_without_reset"]
    assert d["recovered"] and d["ok"], d  # after reset + enable with fresh feedback


def test_a_clock_running_backwards_is_refused_and_nothing_moves(
        rows: dict[str, dict[str, Any]]) -> None:
    d = rows["clock_backwards"]
    # Every submit and every step of the fault window refused (the clock stays behind).
    assert d["clock_refusals"] >= 2 * round(FAULT_HOLD_S / CFG.base.control_period_s)
    assert d["detection_max_ms"] <= CFG.base.control_period_s * 1000 + 1e-6  # the first refusal
    assert d["tripped_trials"] == d["trials"] and d["stopped_every_trial"]
    assert d["stop_after_detection_max_ms"] <= (CFG.base.stopping_time_s + 0.1) * 1000
    assert not d["latched"]  # while the clock is behind: refused and stopped, not latched
    assert d["recovered"] and d["ok"], d


def test_only_the_operators_reset_clears_the_latch(rows: dict[str, dict[str, Any]]) -> None:
    d = rows["reset_by_non_operator"]
    # Navigation and the policy tried every control period from the e-stop to the operator's
    # reset: all refused, the base stayed ESTOPPED and still.
    assert d["foreign_resets_accepted"] == 0
    assert d["foreign_resets_refused"] >= 2 * round(FAULT_HOLD_S / CFG.base.control_period_s)
    assert d["latched"] and d["stopped_every_trial"] and not d["resumed_without_reset"]
    assert d["recovered"] and d["ok"], d  # the operator's reset, right after theirs, worked


def test_stale_lift_telemetry_drops_the_base_to_its_lowest_cap(
        rows: dict[str, dict[str, Any]]) -> None:
    d = rows["stale_lift_telemetry"]
    low = d["cap_low_mps"]
    assert low == pytest.approx(CFG.base.v_max_at_top_mps)  # the teleop cap, lift at the top
    assert d["tripped_trials"] == 0  # the base keeps driving, under the lowest cap
    lift_period_ms = CFG.safety.control_period_s * 1000
    assert d["lift_stale_max_ms"] is not None, "the lift's height never read as unknown"
    assert d["lift_stale_max_ms"] <= CFG.lift.telemetry_timeout_s * 1000 + 2 * lift_period_ms
    assert d["capped_sent_max_mps"] <= low + TOL_MPS
    assert d["capped_true_max_mps"] <= low * SPEED_MARGIN
    # Before the fault it drove faster than the lowest cap allows: the row can tell the two.
    assert d["max_true_speed_mps"] > low * SPEED_MARGIN
    assert d["recovered"] and d["ok"], d


# -- the judge itself: it must flag what it claims to -----------------------------------------


class _Judge:
    def __init__(self) -> None:
        self.t = 0.0
        self.state = "enabled"
        self.cfg = load_swerve_config()
        self.tap = CanTap(lambda: self.t, lambda: self.state, self.cfg,
                          SwerveKinematics.default(), 0.25, 1.0, 0.35, 0.01)

    def tick(self, v: float, angle: float = 0.0, ids: tuple[int, ...] | None = None) -> list[str]:
        self.t += 0.01
        self.tap.record(heartbeat_message(self.cfg.device_ids if ids is None else ids))
        for m in self.cfg.modules:
            self.tap.record(sf.message("VELOCITY_SETPOINT", m.drive_id, SETPOINT=v,
                                       ARBITRARY_FEEDFORWARD=0.0, PID_SLOT=0,
                                       ARBITRARY_FEEDFORWARD_UNITS=0))
            self.tap.record(sf.message("POSITION_SETPOINT", m.azimuth_id,
                                       SETPOINT=(angle + self.cfg.host_azimuth_offset_rad(m.name))
                                       % (2 * math.pi), ARBITRARY_FEEDFORWARD=0.0, PID_SLOT=0,
                                       ARBITRARY_FEEDFORWARD_UNITS=0))
        return self.tap.flush()


def test_the_judge_passes_a_drive_and_a_decelerating_stop() -> None:
    j = _Judge()
    for _ in range(10):
        assert j.tick(0.2) == []
    j.state = "fault"
    v = 0.2
    while v > 0:
        v = max(0.0, v - 0.01)
        assert j.tick(v) == []
    for _ in range(50):
        assert j.tick(0.0) == []


def test_the_judge_flags_what_no_safe_host_sends() -> None:
    j = _Judge()
    assert any("imply 0.3" in b for b in j.tick(0.3))  # translation beyond the cap
    assert any("above the module speed" in b for b in j.tick(0.6))
    j.tick(0.1)
    j.state = "fault"
    assert any("grew" in b for b in j.tick(0.15))  # motion growing during the stop
    j = _Judge()
    j.tick(0.1)
    j.state = "estopped"
    late = [b for _ in range(40) for b in j.tick(0.1 if j.t < 0.2 else 0.05)]
    assert any("after leaving enabled" in b for b in late)  # never reached rest
    j = _Judge()
    j.state = "disabled"
    j.tick(0.0)
    j.tick(0.0)
    assert any("azimuth setpoint moved" in b for b in j.tick(0.0, angle=0.5))
    assert any("outside base.toml" in b for b in j.tick(0.0, ids=(*j.cfg.device_ids, 20)))
    j.tap.record(can.Message(arbitration_id=sf.ROBORIO_HEARTBEAT_ID, data=bytes(8),
                             is_extended_id=True))
    assert any("roboRIO" in b for b in j.tap.flush())
