"""End to end over a pty: the unchanged main.py under the MicroPython unix port, the host driver and
the ``yor`` CLI, exactly as on the robot (only ``machine`` and ``rp2`` are simulated)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from hil_sim.pico import EmulatedPico
from yor_host.commands import LiftCommand
from yor_host.config import load_config
from yor_host.core.clock import RealClock
from yor_host.hal.lift import LiftClient, LiftDriver
from yor_host.safety.session import SupervisedLift

REPO = Path(__file__).resolve().parents[2]
FIRMWARE = REPO / "firmware" / "pico_lift"


def _truth(path: Path) -> dict[str, float]:
    for _ in range(50):
        try:
            return dict(json.loads(path.read_text()))
        except (OSError, ValueError):
            time.sleep(0.02)
    raise AssertionError("the simulator wrote no ground truth")


@pytest.fixture
def pico(tmp_path: Path):  # type: ignore[no-untyped-def]
    truth = tmp_path / "truth.json"
    env = {"YOR_SIM_PLANT": json.dumps({"initial_position_m": 0.025}), "YOR_SIM_SEED": "3",
           "YOR_SIM_TRUTH_PATH": str(truth)}
    p = EmulatedPico(env=env)
    p.install_firmware(FIRMWARE)
    with p:
        p.truth_path = truth  # type: ignore[attr-defined]
        yield p


@pytest.mark.slow  # ~8 s; the lift over the pty: test_supervise_sim.py, test_faults.py
def test_home_and_move_over_the_pty_through_the_supervisor(pico: EmulatedPico) -> None:
    robot = load_config()
    robot = replace(robot, lift=replace(robot.lift, port=pico.port))
    cfg = robot.lift
    driver = LiftDriver(cfg)
    session = SupervisedLift(robot, driver, RealClock())
    try:
        session.connect(timeout_s=10.0)
        assert driver.implementation.startswith("micropython")
        assert driver.firmware_version == "0.1.0"
        session.enable()
        session.run(LiftCommand.home())
        session.wait_until(lambda: driver.telemetry is not None and driver.telemetry.homed
                           and driver.telemetry.state == "idle", 15.0, "homing")
        session.run(LiftCommand.move_to(0.66))
        start = session.clock.now()
        session.wait_until(lambda: driver.telemetry is not None
                           and driver.telemetry.stamp_s > start
                           and session.telemetry_settled(0.66), 15.0, "the target")
        session.stop()
        session.spin(0.2)
        tel = driver.telemetry
        assert tel is not None and abs(tel.height_m - 0.66) <= 0.001
        truth = _truth(pico.truth_path)  # type: ignore[attr-defined]
        true_travel = truth["position_m"]
        assert abs(true_travel - cfg.height_to_travel_m(0.66)) <= 0.001
        assert session.supervisor.state("lift").value == "enabled"
    finally:
        driver.close()


def test_host_silence_stops_the_real_firmware(pico: EmulatedPico) -> None:
    cfg = replace(load_config().lift, port=pico.port)
    driver = LiftDriver(cfg)
    client = LiftClient(driver, RealClock())
    client.connect(timeout_s=10.0)
    client.command(driver.home)
    client.spin(0.5)
    assert driver.telemetry is not None and driver.telemetry.state == "homing"
    driver.close()  # the host goes silent mid-motion
    t0 = time.monotonic()
    moving = True
    last = _truth(pico.truth_path)["position_m"]  # type: ignore[attr-defined]
    while time.monotonic() - t0 < 2.0:
        time.sleep(0.05)
        now = _truth(pico.truth_path)["position_m"]  # type: ignore[attr-defined]
        moving = abs(now - last) > 1e-6
        last = now
        if not moving and time.monotonic() - t0 > 0.3:
            break
    assert not moving, "the lift kept moving after the host went silent"


def _yor(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "yor_host.cli", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=REPO)


def test_cli_against_yor_sim() -> None:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    sim = subprocess.Popen([sys.executable, "-m", "yor_host.cli", "sim", "--json"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                           cwd=REPO)
    try:
        assert sim.stdout is not None
        line = sim.stdout.readline()
        obj = json.loads(line)
        port = obj["devices"]["lift"]["endpoint"]
        status = _yor("lift", "status", "--port", port, "--json")
        assert status.returncode == 0, status.stderr
        st = json.loads(status.stdout)
        assert st["ok"] and not st["homed"] and st["implementation"].startswith("micropython")
        base_url = obj["devices"]["base"]["endpoint"]
        assert base_url.startswith("socketcand://127.0.0.1:")
        ver = _yor("swerve", "verify", "--bus", base_url, "--json")
        assert ver.returncode == 0, ver.stdout + ver.stderr
        vobj = json.loads(ver.stdout)
        assert vobj["ok"] and len(vobj["controllers"]) == 8
        _arms_and_grippers_answer(obj["devices"])
        bad = _yor("lift", "move", "--to", "1.5", "--port", port, "--json")
        assert bad.returncode != 0
        err = json.loads(bad.stdout)
        assert "operating range" in err["error"] and "height_m = 1.5" in err["error"]
    finally:
        sim.terminate()
        sim.wait(timeout=10)
    assert sim.returncode == 0


def test_a_gain_changed_in_the_toml_reaches_the_micropython_firmware(pico: EmulatedPico) -> None:
    from yor_host.config import with_overrides
    from yor_host.hal.lift import firmware_params

    base = replace(load_config().lift, port=pico.port)
    changed = replace(with_overrides(load_config(), {"lift.kp_pos_per_s": 3.5}).lift,
                      port=pico.port)
    driver = LiftDriver(changed)
    client = LiftClient(driver, RealClock())
    try:
        client.connect(timeout_s=10.0)
        tel = driver.telemetry
        assert tel is not None and tel.params_set
        # The hash is computed by the firmware over the set it now runs on.
        assert tel.param_hash == driver.expected_hash
        assert driver.expected_hash != LiftDriver(base).expected_hash
        assert firmware_params(changed)["kp_pos_per_s"] == 3.5
    finally:
        driver.close()


def test_estop_bring_up_flow_with_the_cli(tmp_path: Path) -> None:
    """What a builder does: status shows the e-stop; clear refuses while pressed; release; clear."""
    ctrl = tmp_path / "ctrl.json"
    ctrl.write_text(json.dumps({"estop_open": True, "maint_held": False}))
    p = EmulatedPico(env={"YOR_SIM_CTRL_PATH": str(ctrl)})
    p.install_firmware(FIRMWARE)
    with p:
        st = _yor("lift", "status", "--port", p.port, "--json")
        obj = json.loads(st.stdout)
        assert obj["estop_input"] and "estop" in obj["faults"]
        assert obj["supervisor_state"] == "estopped"
        refused = _yor("lift", "clear", "--port", p.port, "--json")
        assert refused.returncode == 1 and "still pressed" in json.loads(refused.stdout)["error"]
        ctrl.write_text(json.dumps({"estop_open": False, "maint_held": False}))
        time.sleep(0.3)
        ok = _yor("lift", "clear", "--port", p.port, "--json")
        assert ok.returncode == 0, ok.stdout + ok.stderr
        after = json.loads(_yor("lift", "status", "--port", p.port, "--json").stdout)
        assert after["faults"] == [] and not after["estop_input"]


def _arms_and_grippers_answer(devices: dict[str, dict[str, str]]) -> None:
    """The arms' buses and the grippers' port that `yor sim` prints work from this process."""
    import math

    from yor_host.config.arms import JointLimits
    from yor_host.hal.canbus import open_bus
    from yor_host.hal.gripper import GripperDriver
    from yor_host.hal.piper import PiperDriver

    lim = JointLimits.piper()
    bus = open_bus(devices["arm_left"]["endpoint"])
    try:
        drv = PiperDriver(bus, "left arm", list(zip(lim.q_min, lim.q_max, strict=True)))
        end = time.monotonic() + 5.0
        while time.monotonic() < end and not all(math.isfinite(q) for q in drv.state.q):
            drv.service(time.monotonic())
            time.sleep(0.01)
        assert all(math.isfinite(q) for q in drv.state.q), drv.state.q
    finally:
        bus.shutdown()
    grip = GripperDriver(devices["grippers"]["endpoint"], 1)
    try:
        grip.connect()
        assert grip.read_state().temperature_c > 0
    finally:
        grip.disconnect()


def test_a_sim_wiring_fault_is_named_when_malformed() -> None:
    """``yor sim --swap-motors`` takes two controllers of the same role."""
    for bad, says in (("FL:drive", "expected MODULE:ROLE,MODULE:ROLE"),
                      ("FL:drive,XX:drive", "expected MODULE:ROLE,MODULE:ROLE"),
                      ("FL:drive,RR:azimuth", "same role")):
        r = _yor("sim", "--swap-motors", bad, "--json", timeout=60)
        assert r.returncode == 2 and says in r.stderr, r.stderr


@pytest.mark.slow  # a real-time yor sim and the motion check: ~20 s
def test_yor_sim_on_blocks_with_crossed_drives_fails_the_motion_check_only() -> None:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    sim = subprocess.Popen([sys.executable, "-m", "yor_host.cli", "sim", "--json", "--no-sensors",
                            "--on-blocks", "--swap-motors", "FL:drive,RR:drive"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                           cwd=REPO)
    try:
        assert sim.stdout is not None
        base_url = json.loads(sim.stdout.readline())["devices"]["base"]["endpoint"]
        ver = _yor("swerve", "verify", "--bus", base_url, "--json")
        assert ver.returncode == 0, ver.stdout + ver.stderr
        motion = _yor("swerve", "verify", "--motion", "--yes", "--bus", base_url, "--json",
                      timeout=120)
        assert motion.returncode == 1, motion.stdout + motion.stderr
        text = motion.stdout
        assert "drives of FL and RR swapped" in text, text
        assert "on blocks" not in json.loads(text).get("error", ""), text
    finally:
        sim.terminate()
        sim.wait(timeout=10)
