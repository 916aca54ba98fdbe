"""``yor doctor``'s gripper checks against the emulated Dynamixel bus on a pty, through the real
dynamixel_sdk: healthy servos pass, a missing ID, a wrong model, a hardware error and a missing
port fail the right check with its fix; the doctor only pings and reads."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest

from hil_sim import dynamixel as emu
from yor_host.config import RobotConfig, load_config
from yor_host.doctor import DoctorReport, run_doctor
from yor_host.hal import gripper as g
from yor_host.hal.gripper import GripperDriver

SERVO_CHECKS = ("ping", "model", "hardware_error", "bus_watchdog", "operating_mode", "supply")
PING, READ = 0x01, 0x02  # Protocol 2.0 instructions


def _cfg(port: str) -> RobotConfig:
    cfg = load_config()
    return replace(cfg, arms=replace(cfg.arms, gripper_port=port))


def _doctor(port: str) -> DoctorReport:
    return run_doctor(_cfg(port), only=["grippers"])


@pytest.fixture
def servos() -> Iterator[emu.EmulatedDynamixelBus]:
    with emu.EmulatedDynamixelBus({1: "XM430-W350", 2: "XM430-W350"}, boot_time_s=0.05) as b:
        yield b


def statuses(report: DoctorReport, device: str) -> dict[str, str]:
    return {c.check: c.status for c in report.checks if c.device == device}


def test_healthy_grippers_pass_and_are_only_read(servos: emu.EmulatedDynamixelBus) -> None:
    tables = {i: bytes(servos.servo(i).table[:120]) for i in (1, 2)}
    report = _doctor(servos.port)
    assert report.ok, report.text()
    assert statuses(report, "grippers") == {"port_present": "ok", "port_opens": "ok"}
    for side, dxl_id in (("left", 1), ("right", 2)):
        st = statuses(report, f"gripper_{side}")
        assert st == {**dict.fromkeys(SERVO_CHECKS, "ok"), "operating_mode": "info"}, st
        d = report.devices[f"gripper_{side}"]
        assert d["id"] == dxl_id and d["model"] == "XM430-W350"
        assert d["hardware_errors"] == [] and d["bus_watchdog_raw"] == 0
        assert d["operating_mode"] == g.MODE_POSITION and d["voltage_v"] == 12.0
    assert "position (3); yor supervise sets current-based position (5)" in report.text()
    assert set(servos.stats.instructions) <= {PING, READ}, servos.stats.instructions
    assert {i: bytes(servos.servo(i).table[:120]) for i in (1, 2)} == tables
    assert report.duration_s < 2.0


def test_a_missing_id_names_the_id_and_its_key() -> None:
    with emu.EmulatedDynamixelBus({1: "XM430-W350"}, boot_time_s=0.05) as bus:
        report = _doctor(bus.port)
    assert [(p.device, p.check) for p in report.problems] == [("gripper_right", "ping")]
    p = report.problems[0]
    assert p.message == "no answer from Dynamixel ID 2 (arms.right_gripper_id) at 57600 baud"
    assert "12 V power" in p.fix and "Dynamixel Wizard" in p.fix and "57600" in p.fix
    assert all(s == "skipped" for c, s in statuses(report, "gripper_right").items() if c != "ping")
    assert statuses(report, "gripper_left")["model"] == "ok"


@pytest.mark.parametrize(("model", "said"), [
    ("XL330-M288", "ID 2 is a XL330-M288 (model 1200), expected an XM430-W350"),
    ("XL430-W250", "has no current sensing"),
])
def test_a_wrong_model(model: str, said: str) -> None:
    with emu.EmulatedDynamixelBus({1: "XM430-W350", 2: model}, boot_time_s=0.05) as bus:
        report = _doctor(bus.port)
    assert [(p.device, p.check) for p in report.problems] == [("gripper_right", "model")], \
        report.text()
    assert said in report.problems[0].message
    assert "XM430-W350" in report.problems[0].fix


def test_a_hardware_error_is_named_with_its_fix(servos: emu.EmulatedDynamixelBus) -> None:
    servos.inject_hardware_error(1, g.HW_OVERLOAD | g.HW_OVERHEATING)
    report = _doctor(servos.port)
    assert [(p.device, p.check) for p in report.problems] == [("gripper_left",
                                                                "hardware_error")]
    p = report.problems[0]
    assert p.message == "ID 1 latched hardware error(s) overheating, overload (its torque is off)"
    assert "yor reset" in p.fix and "power-cycle" in p.fix


def test_the_bus_watchdog_left_by_a_host_that_went_away(servos: emu.EmulatedDynamixelBus
                                                        ) -> None:
    # The runtime's own driver configures the servo (mode 5, watchdog 100 ms) and goes silent.
    host = GripperDriver(servos.port, 1, bus_watchdog_ms=100)
    host.connect()
    host.disconnect()
    servos.advance(servos.clock() + 0.3)
    report = _doctor(servos.port)
    assert report.ok, report.text()
    left = {c.check: c for c in report.checks if c.device == "gripper_left"}
    assert left["bus_watchdog"].status == "info" and "fired" in left["bus_watchdog"].detail
    assert left["operating_mode"].status == "ok"
    assert report.devices["gripper_left"]["torque_enabled"] is True


def test_a_missing_port(tmp_path: Path) -> None:
    port = str(tmp_path / "ttyUSB9")
    report = _doctor(port)
    assert [(p.device, p.check) for p in report.problems] == [("grippers", "port_present")]
    assert port in report.problems[0].message and "U2D2" in report.problems[0].fix
    assert statuses(report, "gripper_left")["ping"] == "skipped"
