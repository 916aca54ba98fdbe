"""``yor faults`` for the arms: every left-arm fault ends in a hold (stiffness + gravity) with a
bounded EE drift, no unsafe frame leaves the host, latched faults stay latched, and the arm moves
again after reset + enable.

Measured (seed 0, 3 trials, the arm at ~1.4 rad/s peak joint speed at the fault; the arm's
inertial feed-forward on): max EE drift from the pose at the fault 9.5 mm (error status, e-stop),
27.7 mm (feedback loss: the host holds the last pose it measured, the arm goes back to it),
19.0 mm (host killed: the PiPER keeps the last MIT command, holding 15.9 mm from the pose at the
fault); creep once at rest (below 0.02 rad/s for 50 ms) <= 1.1 mm. Before the feed-forward:
10.7, 29.4, 20.4 / 16.4 mm, creep <= 1.6 mm; with "at rest" taken at the first instant below
0.02 rad/s, the feed-forward's feedback-loss trial read 4.4 mm of creep: the arm's turning point
as it swung back to the held pose.
"""

from __future__ import annotations

from typing import Any

import pytest
from background import background

from hil_sim.fault_matrix_arms import ARM_FAULTS, ArmRow, ArmTap, run_arms_matrix
from yor_host.config import load_config
from yor_host.config.arms import JointLimits
from yor_host.hal import piper_frames as pf

CFG = load_config()
HOLDS = ("feedback_loss", "error_status", "estop_software")  # the supervisor trips and holds
# Bounds over what was measured (see the module docstring), per fault: max drift, settled drift.
DRIFT_MAX_MM = {"feedback_loss": 40.0, "error_status": 15.0, "estop_software": 15.0,
                "host_killed": 25.0}
SETTLED_MAX_MM = {"feedback_loss": 5.0, "error_status": 5.0, "estop_software": 5.0,
                  "host_killed": 20.0}
CREEP_MAX_MM = 3.0


MATRIX = background("arms_matrix", run_arms_matrix, CFG, trials=1, seed=0)  # tests/background.py


@pytest.fixture(scope="module")
def rows() -> dict[str, dict[str, Any]]:
    result = MATRIX.result()
    assert all(isinstance(r, ArmRow) and r.subsystem == "arm_left" for r in result)
    return {r.fault: r.to_dict() for r in result}


def test_every_arm_fault_is_in_the_matrix(rows: dict[str, dict[str, Any]]) -> None:
    assert {f.name for f in ARM_FAULTS} == set(rows) == {
        "feedback_loss", "error_status", "frame_loss", "host_killed", "estop_software"}
    for d in rows.values():  # the same columns as the lift's and the base's rows
        for key in ("detection_p50_ms", "detection_max_ms", "stop_p50_ms", "stop_max_ms",
                    "recovered", "latched", "unsafe_frames", "ok", "max_drift_mm"):
            assert key in d


def test_every_row_passes(rows: dict[str, dict[str, Any]]) -> None:
    assert {n: d["errors"] for n, d in rows.items() if not d["ok"]} == {}


def test_no_unsafe_frame_leaves_the_host(rows: dict[str, dict[str, Any]]) -> None:
    assert {n: d["unsafe_frames"] for n, d in rows.items() if d["unsafe_frames"]} == {}
    for name, d in rows.items():
        assert not d["errors"], (name, d["errors"])
        assert not d["limits_exceeded"], name
        assert d["speed_at_fault_radps"] > 0.1, name  # injected mid-motion


@pytest.mark.parametrize("name", HOLDS)
def test_the_supervisor_trips_and_the_arm_holds(rows: dict[str, dict[str, Any]],
                                                name: str) -> None:
    d = rows[name]
    assert d["tripped_trials"] == d["trials"], d
    assert d["detection_max_ms"] is not None and d["detection_max_ms"] <= 60.0, d
    assert d["stopped_every_trial"], d
    assert d["latched"] and not d["resumed_without_reset"], d
    assert d["recovered"], d


@pytest.mark.parametrize("name", [*HOLDS, "host_killed"])
def test_the_hold_drift_is_bounded(rows: dict[str, dict[str, Any]], name: str) -> None:
    d = rows[name]
    assert d["stopped_every_trial"], d
    assert d["max_drift_mm"] < DRIFT_MAX_MM[name], d
    assert d["settled_drift_mm"] < SETTLED_MAX_MM[name], d
    assert d["creep_mm"] < CREEP_MAX_MM, d


def test_a_killed_host_leaves_the_arm_holding(rows: dict[str, dict[str, Any]]) -> None:
    d = rows["host_killed"]
    assert d["detection_max_ms"] is None  # no host left to notice; the PiPER has no watchdog
    assert d["latched"] and not d["resumed_without_reset"], d  # restarted host is DISABLED
    assert d["recovered"], d


def test_frame_loss_is_safe_or_latched(rows: dict[str, dict[str, Any]]) -> None:
    d = rows["frame_loss"]
    assert d["ok"], d
    if d["tripped_trials"]:
        assert d["latched"] and not d["resumed_without_reset"], d
        assert d["stopped_every_trial"], d


# -- the tap itself --------------------------------------------------------------------------


def _tap() -> ArmTap:
    lim = JointLimits.piper()
    return ArmTap("left", lambda: 0.0, lambda: "fault", lim.q_min, lim.q_max)


def test_the_tap_flags_zero_torque_disable_estop_and_out_of_limit_refs() -> None:
    tap = _tap()
    lim = JointLimits.piper()
    tap.record(pf.encode_mit(2, 1.0, 0.0, 150.0, 4.0, 1.5).message())  # a hold: fine
    tap.record(pf.encode_enable(True).message())
    tap.record(pf.encode_mode_mit().message())
    assert tap.violations == []
    tap.record(pf.encode_mit(3, -1.0, 0.0, 0.0, 0.0, 0.0).message())
    tap.record(pf.encode_enable(False).message())
    tap.record(pf.encode_estop(pf.EStop.STOP).message())
    tap.record(pf.encode_mit(1, lim.q_max[0] + 0.1, 0.0, 120.0, 3.0, 0.0).message())
    v = tap.violations
    assert len(v) == 4, v
    assert "zero-torque" in v[0] and "joint 3" in v[0]
    assert "0x471 disable" in v[1]
    assert "0x150 e-stop" in v[2]
    assert "joint 1 q_ref" in v[3]
