"""``yor doctor --sim`` against a real ``yor sim`` process: every device it serves is checked and
found, and the doctor leaves every device as it found it (slow: starts the simulator)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from yor_host.runtime.endpoints import SIM_ENDPOINTS_ENV

REPO = Path(__file__).resolve().parents[2]
# The checks that say each device was found and answered. The rest depend on how fast this
# machine runs the simulator in real time (a loaded machine slows the emulated base's status
# frames and replies, and the doctor says so); the fast suite checks them in lock-step.
FOUND = {
    "lift": ("port_opens", "handshake", "firmware_version"),
    "base": ("bus_opens", "sparks_answer"),
    "arm_left": ("bus_opens", "feedback", "arm_status", "mode"),
    "arm_right": ("bus_opens", "feedback", "arm_status", "mode"),
    "grippers": ("port_present", "port_opens"),
    "gripper_left": ("ping", "model"),
    "gripper_right": ("ping", "model"),
}


def doctor(env: dict[str, str], *args: str) -> dict[str, Any]:
    r = subprocess.run([sys.executable, "-m", "yor_host.cli", "doctor", "--json", *args],
                       env=env, capture_output=True, text=True, timeout=120, cwd=REPO)
    out: dict[str, Any] = json.loads(r.stdout)
    return out


def statuses(report: dict[str, Any]) -> dict[tuple[str, str], str]:
    status: dict[tuple[str, str], str] = {}
    for c in report["checks"]:
        if status.get((c["device"], c["check"])) != "problem":
            status[(c["device"], c["check"])] = c["status"]
    return status


@pytest.mark.slow
def test_doctor_sim_checks_every_device_of_a_running_yor_sim(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONUNBUFFERED="1",
               **{SIM_ENDPOINTS_ENV: str(tmp_path / "sim.json")})
    sim = subprocess.Popen([sys.executable, "-m", "yor_host.cli", "sim", "--json",
                            "--no-sensors"], env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.DEVNULL, text=True, cwd=REPO)
    try:
        assert sim.stdout is not None
        json.loads(sim.stdout.readline())  # announced: the endpoints file is written
        report = doctor(env, "--sim")
        status = statuses(report)
        if "problem" in (status[("gripper_left", "ping")], status[("gripper_right", "ping")]):
            # The simulator's servos answer in real time on a pty: on a loaded machine a reply
            # can miss the SDK's ~34 ms timeout three times. Once more, the grippers only.
            again = doctor(env, "--sim", "--only", "grippers")
            status.update(statuses(again))
            report["devices"].update(again["devices"])
        for device, checks in FOUND.items():
            for check in checks:
                assert status[(device, check)] == "ok", (device, check, [
                    c for c in report["checks"] if c["device"] == device])
        assert status[("lift", "homed")] == "problem"  # a fresh simulator's lift is not homed
        assert report["devices"]["arm_left"]["enabled"] == [False] * 6  # nothing enabled
        assert report["devices"]["gripper_left"]["torque_enabled"] is False
    finally:
        sim.send_signal(signal.SIGINT)
        try:
            sim.wait(timeout=30)
        except subprocess.TimeoutExpired:
            sim.kill()
            sim.wait()
