"""The Pico's hardware watchdog at the loop's budget, and a hung firmware cut off by it.

Fast: the budget itself (lib/lift/app.py, used by main.py), the simulated board's hang hook under
CPython on the real clock, and the lift fault matrix's ``firmware_hang`` row in lock-step. Slow
(``-m slow``): the unchanged main.py under the MicroPython unix port hung mid-move on the emulated
Pico, with the time from the hang to the motor off and the loop's worst period measured.
"""

from __future__ import annotations

import ast
import importlib
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from yor_lift_fw import app as fwapp

from hil_sim.fault_matrix import FIRMWARE_HANG, LIFT_FAULTS, Row, run_trial
from yor_host.config import load_config
from yor_host.core.resources import package_path

REPO = Path(__file__).resolve().parents[2]
FW_DIR = REPO / "firmware" / "pico_lift"
MP_DIR = package_path("hil_sim", "mp")
CFG = load_config()


def test_the_watchdog_budget_is_within_the_loop_budget_and_below_the_link_timeout() -> None:
    assert 100 <= fwapp.WDT_TIMEOUT_MS <= 200
    assert fwapp.WDT_TIMEOUT_MS < CFG.lift.link_timeout_ms
    assert fwapp.WDT_TIMEOUT_MS >= 20 * fwapp.PERIOD_MS  # room for a slow step, not a hang


def test_main_py_starts_the_watchdog_with_the_cores_budget() -> None:
    tree = ast.parse((FW_DIR / "main.py").read_text())
    defined = {t.id for n in ast.walk(tree) if isinstance(n, ast.Assign)
               for t in n.targets if isinstance(t, ast.Name)}
    assert "WDT_TIMEOUT_MS" not in defined and "PERIOD_MS" not in defined  # one definition
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
                and n.module == "lift.app" for a in n.names}
    assert {"WDT_TIMEOUT_MS", "PERIOD_MS"} <= imported
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
             and isinstance(n.func, ast.Attribute) and n.func.attr == "start_watchdog"]
    assert len(calls) == 1
    arg = calls[0].args[0]
    assert isinstance(arg, ast.Name) and arg.id == "WDT_TIMEOUT_MS"


def _simhw() -> Any:
    if str(MP_DIR) in sys.path:
        sys.path.remove(str(MP_DIR))
    sys.path.insert(0, str(MP_DIR))
    return importlib.import_module("simhw")


def test_a_hung_firmware_keeps_its_duty_until_the_watchdog_resets_the_board(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The hook on the simulated board (CPython, real clock): the PWM keeps its duty and the
    plant moves while hung; the watchdog's reset drops the drive."""
    simhw = _simhw()
    lift_plant = importlib.import_module("lift_plant")
    plant = lift_plant.LiftPlant({"initial_position_m": 0.2}, seed=1)
    simhw.init(plant=plant, estop_open=False, maint_held=False)
    try:
        for pin in (simhw.R_EN_PIN, simhw.L_EN_PIN):
            simhw.pin_write(pin, 1)
        simhw.pwm_config(simhw.RPWM_PIN, 20000)
        simhw.pwm_write(simhw.RPWM_PIN, 32768)  # 50 % up
        monkeypatch.setenv("YOR_SIM_WDT_EXACT", "1")
        simhw.watchdog_start(fwapp.WDT_TIMEOUT_MS)
        x0 = plant.position_m
        t0 = time.monotonic()
        with pytest.raises(SystemExit) as exc:
            simhw.hang()
        elapsed_ms = (time.monotonic() - t0) * 1000.0
        assert exc.value.code == simhw.RESET_EXIT_CODE
        truth = simhw.truth()
        assert truth["hung"] is True
        # watchdog time (wall time less the time the OS kept the process from a CPU, read from
        # /proc, a little coarse); the wall time itself is not bounded: the machine may be loaded
        assert abs(truth["hang_to_reset_ms"] - fwapp.WDT_TIMEOUT_MS) <= 3 * fwapp.PERIOD_MS
        assert elapsed_ms >= fwapp.WDT_TIMEOUT_MS - 3 * fwapp.PERIOD_MS  # never early
        assert truth["bridge_enabled"] is False and truth["duty_frac"] == 0.0  # motor off
        assert plant.position_m - x0 > 0.001  # it really was driven while hung
    finally:
        simhw.init()


@pytest.fixture(scope="module")
def hang_row() -> dict[str, Any]:
    trials = [run_trial(CFG, FIRMWARE_HANG, seed) for seed in (21,)]
    return Row(FIRMWARE_HANG.name, "lift", FIRMWARE_HANG.description, trials).to_dict()


def test_the_firmware_hang_is_a_row_of_the_lift_matrix() -> None:
    assert FIRMWARE_HANG in LIFT_FAULTS


def test_a_hung_firmware_is_stopped_by_the_watchdog_with_no_unsafe_frame(
        hang_row: dict[str, Any]) -> None:
    d = hang_row
    assert d["ok"], d
    assert d["unsafe_frames"] == 0
    period_ms = CFG.safety.control_period_s * 1000.0
    # motor off: the watchdog's timeout, to within the host's stepping of the trial
    assert d["motor_off_max_ms"] <= fwapp.WDT_TIMEOUT_MS + period_ms + 1e-6, d
    assert d["motor_off_max_ms"] < CFG.lift.link_timeout_ms
    assert d["latched"] and not d["resumed_without_reset"]


# --- the real main.py under the MicroPython unix port (slow: processes, real time) -----------

def _truth(path: Path) -> dict[str, Any]:
    for _ in range(100):
        try:
            return dict(json.loads(path.read_text()))
        except (OSError, ValueError):
            time.sleep(0.01)
    raise AssertionError("the emulated Pico wrote no ground truth")


@pytest.mark.slow
def test_the_emulated_pico_hung_mid_move_is_reset_by_its_watchdog(tmp_path: Path) -> None:
    from hil_sim.pico import EmulatedPico
    from yor_host.core.clock import RealClock
    from yor_host.hal.lift import LiftClient, LiftDriver

    truth = tmp_path / "truth.json"
    env = {"YOR_SIM_PLANT": json.dumps({"initial_position_m": 0.01}), "YOR_SIM_SEED": "2",
           "YOR_SIM_TRUTH_PATH": str(truth), "YOR_SIM_WDT_EXACT": "1",
           "YOR_SIM_RESET_CAUSE_FILE": str(tmp_path / "cause")}
    pico = EmulatedPico(env=env)
    pico.install_firmware(FW_DIR)
    with pico:
        cfg = replace(CFG.lift, port=pico.port)
        driver = LiftDriver(cfg)
        client = LiftClient(driver, RealClock())
        try:
            client.connect(timeout_s=15.0)
            client.command(driver.home)
            client.wait_until(lambda: driver.telemetry is not None and driver.telemetry.homed
                              and driver.telemetry.state == "idle", 30.0, "homing")
            client.command(lambda now: driver.move_to_travel(0.3, now))
            client.wait_until(lambda: _truth(truth)["duty_frac"] > 0.05
                              and _truth(truth)["velocity_mps"] > 0.005, 10.0, "the move")
            client.spin(0.5)
            gap_ms = _truth(truth)["wdt_feed_gap_max_ms"]
            assert pico.resets == 0, f"a reset before the hang (worst loop period {gap_ms} ms)"
            pico.hang_firmware()
            t0 = time.monotonic()
            assert pico.wait_for_resets(1, 5.0), "the watchdog never reset the board"
            seen_ms = (time.monotonic() - t0) * 1000.0
            after = _truth(truth)
            assert after["hung"] is True
            hang_ms = after["hang_to_reset_ms"]
            assert after["bridge_enabled"] is False
            client.wait_until(lambda: driver.telemetry is not None
                              and "watchdog_reset" in driver.telemetry.faults, 15.0,
                              "the new boot reporting watchdog_reset")
            assert not driver.telemetry.homed
        finally:
            driver.close()
    print(f"worst loop period before the hang {gap_ms:.1f} ms; hang to motor off "
          f"{hang_ms:.1f} ms (watchdog {fwapp.WDT_TIMEOUT_MS} ms); seen by the test "
          f"{seen_ms:.0f} ms after the request")
    # the hang starts up to one period (and a step) after the last feed; the check is every 1 ms
    assert fwapp.WDT_TIMEOUT_MS - 3 * fwapp.PERIOD_MS <= hang_ms <= fwapp.WDT_TIMEOUT_MS + 10
    assert gap_ms < fwapp.WDT_TIMEOUT_MS  # the budget is above the worst period seen
