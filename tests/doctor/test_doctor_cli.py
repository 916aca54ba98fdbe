"""``yor doctor`` as a command (in-process): device selection, ``--sim`` against an endpoints
file, the per-device overrides, and the refusal while ``yor supervise`` holds the devices."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest

from hil_sim import dynamixel as emu
from yor_host.cli import main
from yor_host.config import load_config
from yor_host.doctor import run_doctor, select_devices
from yor_host.runtime.endpoints import SIM_ENDPOINTS_ENV, write_sim_endpoints
from yor_host.runtime.lock import SingleInstanceLock


@pytest.fixture
def grippers() -> Iterator[emu.EmulatedDynamixelBus]:
    with emu.EmulatedDynamixelBus({1: "XM430-W350", 2: "XM430-W350"}, boot_time_s=0.05) as b:
        yield b


def test_device_selection() -> None:
    assert select_devices(["arms"]) == ("arm_left", "arm_right")
    assert select_devices(["grippers", "lift", "base"]) == ("lift", "base", "grippers")
    with pytest.raises(ValueError, match="unknown device 'wheels'; choose from lift, base"):
        select_devices(["wheels"])


def test_an_unknown_device_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["doctor", "--only", "base,wheels"]) == 2
    assert "--only: unknown device 'wheels'" in capsys.readouterr().err


def test_while_yor_supervise_runs_nothing_is_opened(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    lock = tmp_path / "supervise.lock"
    cfg = load_config()
    port = str(tmp_path / "ttyACM9")  # would be a port_present problem if it were looked at
    cfg = replace(cfg, lift=replace(cfg.lift, port=port))
    with SingleInstanceLock(lock):
        report = run_doctor(cfg, lock_path=lock)
        assert main(["doctor", "--lock", str(lock), "--port", port, "--json"]) == 1
    assert [(p.device, p.check) for p in report.problems] == [("supervise", "devices_free")]
    p = report.problems[0]
    assert f"yor supervise is running (PID {os.getpid()}, lock {lock})" in p.message
    assert "opened none of lift, base, arm_left, arm_right, grippers" in p.message
    assert "yor state" in p.fix and "systemctl stop yor-supervise" in p.fix
    assert [c.device for c in report.checks] == ["supervise"]
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] is False and out["problems"][0]["check"] == "devices_free"


def test_sim_checks_the_simulators_devices(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                           grippers: emu.EmulatedDynamixelBus,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "sim.json"
    monkeypatch.setenv(SIM_ENDPOINTS_ENV, str(path))
    write_sim_endpoints({"grippers": {"kind": "serial", "endpoint": grippers.port}},
                        pid=os.getpid(), path=path)
    assert main(["doctor", "--sim", "--json"]) == 0, capsys.readouterr()
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] is True
    checked = {c["device"] for c in out["checks"] if c["status"] != "skipped"}
    assert checked == {"grippers", "gripper_left", "gripper_right"}
    skipped = {c["device"]: c["detail"] for c in out["checks"] if c["check"] == "present"}
    assert skipped == dict.fromkeys(("lift", "base", "arm_left", "arm_right"),
                                    "not in the running yor sim")
    assert out["devices"]["grippers"]["port"] == grippers.port


def test_overrides_and_the_text_form(grippers: emu.EmulatedDynamixelBus,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["doctor", "--only", "grippers,base", "--gripper-port", grippers.port,
               "--bus", "socketcand://127.0.0.1:9/swerve"])
    text = capsys.readouterr().out
    assert rc == 1
    lines = text.splitlines()
    assert lines[0] == "yor doctor: 1 problem"
    assert any(line.split()[:3] == ["base", "bus_opens", "problem"] for line in lines)
    assert any(line.split()[:3] == ["gripper_left", "model", "ok"] for line in lines)
    assert lines[-1].startswith("  base: cannot open CAN bus 'socketcand://127.0.0.1:9/swerve'")
    assert lines[-1].endswith("is yor sim running? start it, then yor doctor --sim")
