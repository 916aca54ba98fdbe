"""``yor supervise --sim``: the endpoints file ``yor sim`` writes, and the runtime on it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from yor_host.runtime.endpoints import (
    SIM_ENDPOINTS_ENV,
    SimNotRunningError,
    read_sim_endpoints,
    remove_sim_endpoints,
    write_sim_endpoints,
)

REPO = Path(__file__).resolve().parents[2]
DEVICES = {"lift": {"kind": "serial", "endpoint": "/dev/pts/77"},
           "base": {"kind": "can", "endpoint": "socketcand://127.0.0.1:5999/swerve"},
           "arm_left": {"kind": "can", "endpoint": "socketcand://127.0.0.1:5999/arm_left"},
           "arm_right": {"kind": "can", "endpoint": "socketcand://127.0.0.1:5999/arm_right"},
           "grippers": {"kind": "serial", "endpoint": "/dev/pts/78"}}


def test_endpoints_round_trip_and_a_dead_pid_or_no_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "sim.json"
    with pytest.raises(SimNotRunningError, match="does not exist"):
        read_sim_endpoints(path)
    write_sim_endpoints(DEVICES, path=path)  # this process: alive
    ep = read_sim_endpoints(path)
    assert ep.lift_port == "/dev/pts/77" and ep.gripper_port == "/dev/pts/78"
    assert ep.arm_buses == {"left": "socketcand://127.0.0.1:5999/arm_left",
                            "right": "socketcand://127.0.0.1:5999/arm_right"}
    assert ep.base_bus == "socketcand://127.0.0.1:5999/swerve"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    write_sim_endpoints(DEVICES, pid=dead.pid, path=path)
    with pytest.raises(SimNotRunningError, match=f"PID {dead.pid}, which is not running"):
        read_sim_endpoints(path)
    remove_sim_endpoints(path=path)  # not this process's file: left alone
    assert path.exists()
    remove_sim_endpoints(pid=dead.pid, path=path)
    assert not path.exists()


def test_supervise_sim_refuses_clearly_when_no_simulator_runs(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from yor_host.cli import main

    monkeypatch.setenv(SIM_ENDPOINTS_ENV, str(tmp_path / "none.json"))
    rc = main(["supervise", "--sim", "--lock", str(tmp_path / "l.lock"), "--max-run", "1"])
    err = capsys.readouterr().err
    assert rc != 0
    assert "no running `yor sim`" in err and "none.json" in err
    assert not (tmp_path / "l.lock").exists()  # refused before anything was opened


@pytest.mark.slow
def test_supervise_sim_runs_every_device_of_a_running_yor_sim(tmp_path: Path) -> None:
    endpoints = tmp_path / "sim.json"
    env = dict(os.environ, PYTHONUNBUFFERED="1", **{SIM_ENDPOINTS_ENV: str(endpoints)})
    sim = subprocess.Popen([sys.executable, "-m", "yor_host.cli", "sim", "--json"], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=REPO)
    try:
        assert sim.stdout is not None
        announced = json.loads(sim.stdout.readline())
        assert announced["endpoints_file"] == str(endpoints)
        body = json.loads(endpoints.read_text())
        assert body["pid"] == sim.pid
        assert body["devices"]["lift"]["endpoint"] == announced["devices"]["lift"]["endpoint"]
        r = subprocess.run([sys.executable, "-m", "yor_host.cli", "supervise", "--sim",
                            "--lock", str(tmp_path / "l.lock"), "--max-run", "6",
                            "--status-every", "1"], capture_output=True, text=True,
                           timeout=90, env=env, cwd=REPO)
        assert r.returncode == 0, r.stderr
        err = r.stderr
        assert "--sim: devices of the running `yor sim`" in err
        for name in ("lift", "base", "arm_left", "arm_right", "gripper_left", "gripper_right"):
            assert f"{name}: device connected" in err, (name, err[-3000:])
        assert "base: controllers verified" in err
        assert "every device left in its stop" in err
        for loop in ("lift", "base", "arms", "grippers"):
            assert f"loop {loop}:" in err
    finally:
        sim.send_signal(signal.SIGTERM)
        try:
            sim.wait(15)
        except subprocess.TimeoutExpired:
            sim.kill()
    time.sleep(0.1)
    assert not endpoints.exists(), "yor sim removes its endpoints file when it ends"
