"""``yor supervise --sim``: the endpoints file ``yor sim`` writes, the runtime on it, and its
network interface driven by a client in another process (``yor state --json`` reading it)."""

from __future__ import annotations

import json
import math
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
                            # 12 s: the base's verification is retried every 5 s when its
                            # parameter reads lose replies at start-up on a loaded machine.
                            "--lock", str(tmp_path / "l.lock"), "--max-run", "12",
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


# -- the network interface of `yor supervise --sim` ------------------------------------------------

SUBSYSTEMS = ("lift", "base", "arm_left", "arm_right", "gripper_left", "gripper_right", "nav")
SUPERVISED = SUBSYSTEMS[:-1]

# The client that is killed: acquires a lease (lift, base), enables as the operator, homes the lift,
# moves it to LIFT_1, reports, then drives the base and moves the lift toward LIFT_2 and waits to be
# killed (its lease renewed in the background; the server re-submits its standing commands).
MOVER = r"""
import json, sys, time
from yor_client.client import RobotClient
ports = json.loads(sys.argv[1]); h1, h2 = float(sys.argv[2]), float(sys.argv[3])
def say(**kw):
    print(json.dumps(kw), flush=True)
with RobotClient("127.0.0.1", ports=ports, timeout_s=2.0) as c:
    c.acquire("cli", ["lift", "base"])
    c.enable(["lift", "base"], source="cli")
    c.lift_home()
    c.wait_for(lambda s: s.lift is not None and s.lift.homed and not s.lift.moving, 30.0, "home")
    c.lift_height(h1)
    s = c.wait_for(lambda s: abs(s.lift.height_m - h1) < 0.002 and not s.lift.moving, 30.0, "h1")
    say(event="at_h1", height_m=s.lift.height_m)
    input()  # the test has read `yor state --json`
    c.base_velocity(0.2, 0.0, 0.0)
    c.lift_height(h2)
    c.wait_for(lambda s: s.base.vx_mps > 0.1 and s.lift.moving, 5.0, "moving")
    say(event="moving")
    time.sleep(600)
"""


def _free_ports(n: int) -> list[int]:
    """Ports outside the kernel's ephemeral range (hil_sim.remote_checks.free_ports): the
    simulator started next binds its own sockets to port 0 and could be given one of ours."""
    from hil_sim.remote_checks import free_ports

    return free_ports(n)


def _config_dir(tmp_path: Path) -> tuple[Path, dict[str, int]]:
    """robot.toml with free [api] ports and base.toml calibrated to the simulated base's modules
    (their "as assembled" encoder offsets: the shipped 0.0 are for an uncalibrated robot)."""
    import re

    from hil_sim.swerve_plant import SwervePlantParams
    from yor_host.config.loader import default_config_path
    from yor_host.hal.swerve_config import default_swerve_config_path, load_swerve_config

    cfg_dir = tmp_path / "config"
    cfg_dir.mkdir()
    ports = dict(zip(("request", "state", "estop"), _free_ports(3), strict=True))
    text = default_config_path().read_text()
    for name, port in ports.items():
        text, n = re.subn(rf"(?m)^{name}_port = \d+$", f"{name}_port = {port}", text)
        assert n == 1, name
    (cfg_dir / "robot.toml").write_text(text)
    offsets = [(-o) % math.tau for o in SwervePlantParams().azimuth_encoder_offset_rad]
    parts = default_swerve_config_path().read_text().split("azimuth_offset_rad = 0.0")
    assert len(parts) == 5
    (cfg_dir / "base.toml").write_text(parts[0] + "".join(
        f"azimuth_offset_rad = {o!r}" + rest for o, rest in zip(offsets, parts[1:], strict=True)))
    assert [m.azimuth_offset_rad for m in load_swerve_config(cfg_dir / "base.toml").modules] \
        == pytest.approx(offsets)
    return cfg_dir, ports


def _yor_state(env: dict[str, str]) -> dict[str, object]:
    r = subprocess.run([sys.executable, "-m", "yor_host.cli", "state", "--json"],
                       capture_output=True, text=True, timeout=20, env=env, cwd=REPO)
    assert r.returncode == 0, r.stderr + r.stdout
    obj: dict[str, object] = json.loads(r.stdout)
    return obj


def _until(pred: object, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not pred():  # type: ignore[operator]
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.05)


@pytest.mark.slow
def test_a_client_drives_yor_supervise_sim_and_a_killed_client_stops_the_robot(
        tmp_path: Path) -> None:
    from yor_client.client import RobotClient

    from yor_host.config import load_config

    cfg_dir, ports = _config_dir(tmp_path)
    endpoints = tmp_path / "sim.json"
    env = dict(os.environ, PYTHONUNBUFFERED="1", YOR_CONFIG_DIR=str(cfg_dir),
               YOR_SIM_PLANT=json.dumps({"initial_position_m": 0.01}),
               **{SIM_ENDPOINTS_ENV: str(endpoints)})
    cfg = load_config(cfg_dir / "robot.toml")
    lease_s = cfg.api.lease_timeout_s
    h1 = cfg.lift.operating_height_min_m + 0.10
    h2 = cfg.lift.operating_height_max_m - 0.05
    sim = subprocess.Popen([sys.executable, "-m", "yor_host.cli", "sim", "--json"], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=REPO)
    sup_log = (tmp_path / "supervise.log").open("w+")
    sup = mover = None
    try:
        assert sim.stdout is not None
        json.loads(sim.stdout.readline())  # announced: its endpoints file is written
        sup = subprocess.Popen([sys.executable, "-m", "yor_host.cli", "supervise", "--sim",
                                "--lock", str(tmp_path / "l.lock"), "--status-every", "2"],
                               stdout=subprocess.DEVNULL, stderr=sup_log, text=True, env=env,
                               cwd=REPO)

        # Every device measured (polled with a client; `yor state` once it is).
        t0 = time.monotonic()
        with RobotClient("127.0.0.1", ports=ports, timeout_s=2.0) as probe:
            def ready() -> bool:
                try:
                    s = probe.state(timeout_s=0.5)
                except Exception:
                    return False
                return (s.lift is not None and s.base is not None and len(s.arms) == 2
                        and len(s.grippers) == 2 and all(
                            s.subsystems[n].state == "disabled" for n in ("lift", "base")))
            _until(ready, 40.0, "every device measured, lift and base disabled")
        # The base may be enabled once its controllers are verified (retried every 5 s when a
        # verification failed, e.g. replies lost on a loaded machine).
        _until(lambda: "base: controllers verified" in (tmp_path / "supervise.log").read_text(),
               30.0, "the base's controllers verified")
        ready_s = time.monotonic() - t0
        # `yor state --json`: one object, a member per subsystem, each with its supervisor state.
        obj = _yor_state(env)
        assert set(SUBSYSTEMS) <= set(obj)
        for name in SUPERVISED:
            member = obj[name]
            assert member["state"] in ("disabled", "fault"), (name, member)  # type: ignore[index]
            # A latched fault is named exactly when the subsystem is in FAULT (under load the
            # simulator's arms drift while disabled and may latch a joint limit).
            assert (member["state"] == "fault") == bool(member["latched"]), member  # type: ignore[index]
        for name, key in (("lift", "height_m"), ("base", "odom"), ("arm_left", "q"),
                          ("arm_right", "q"), ("gripper_left", "position_rad"),
                          ("gripper_right", "position_rad")):
            assert key in obj[name], (name, obj[name])  # type: ignore[operator]
        # Navigation runs on robot.toml's [nav.grid], no goal yet.
        assert obj["nav"]["state"] == "idle", obj["nav"]  # type: ignore[index]
        sup_text = (tmp_path / "supervise.log").read_text()
        assert "network interface: request tcp://127.0.0.1:" + str(ports["request"]) in sup_text

        # The client moves the lift to a height: what `yor state --json` reports.
        mover = subprocess.Popen([sys.executable, "-c", MOVER, json.dumps(ports), str(h1),
                                  str(h2)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)
        assert mover.stdout is not None and mover.stdin is not None
        line = mover.stdout.readline()
        assert line, mover.stderr.read() if mover.stderr else ""
        assert json.loads(line)["event"] == "at_h1"
        obj = _yor_state(env)
        assert obj["lift"]["state"] == "enabled" and obj["lift"]["homed"]  # type: ignore[index]
        assert abs(obj["lift"]["height_m"] - h1) < 0.002, obj["lift"]  # type: ignore[index]
        x0 = obj["base"]["odom"]["x_m"]  # type: ignore[index]
        mover.stdin.write("\n")
        mover.stdin.flush()
        line = mover.stdout.readline()
        assert line and json.loads(line)["event"] == "moving", (
            line, mover.stderr.read() if mover.stderr else "")
        obj = _yor_state(env)
        assert obj["base"]["vx_mps"] > 0.1 and obj["base"]["odom"]["x_m"] > x0, obj["base"]  # type: ignore[index]
        assert obj["lift"]["moving"], obj["lift"]  # type: ignore[index]

        # kill -9 of the client mid-motion: the lease expires, the base decelerates to rest and
        # the lift stops (read through a second client).
        with RobotClient("127.0.0.1", ports=ports, timeout_s=2.0) as watcher:
            watcher.state()
            mover.send_signal(signal.SIGKILL)
            t_kill = time.monotonic()
            mover.wait(5)
            base_rest = lift_stop = None
            samples = []
            for s in watcher.stream(timeout_s=2.0):
                t = time.monotonic() - t_kill
                assert s.base is not None and s.lift is not None
                speed = math.hypot(s.base.vx_mps, s.base.vy_mps)
                samples.append((t, speed, s.lift.velocity_mps))
                if base_rest is None and speed < 0.01:
                    base_rest = t
                if lift_stop is None and not s.lift.moving and abs(s.lift.velocity_mps) < 1e-3:
                    lift_stop = t
                if (base_rest is not None and lift_stop is not None) or t > 5.0:
                    break
            final = watcher.state()
        print(f"\nsupervise --sim ready (yor state --json, every device measured) after "
              f"{ready_s:.2f} s; after kill -9 of the client: base at rest (< 0.01 m/s) "
              f"{base_rest} s, lift stopped {lift_stop} s (lease timeout {lease_s} s); speed at "
              f"the kill {samples[0][1]:.3f} m/s")
        assert base_rest is not None and lift_stop is not None, samples[-5:]
        # The lease was last renewed at most a third of its timeout before the kill: nothing may
        # stop before two thirds of it (the standing commands held), and all is stopped within
        # the timeout plus the stop (the base from 0.2 m/s at its deceleration limit).
        earliest = lease_s * 2.0 / 3.0 - 0.05
        assert all(v > 0.1 for t, v, _ in samples if t < earliest), samples
        assert earliest < base_rest < lease_s + 1.0, samples
        assert earliest < lift_stop < lease_s + 0.5, samples
        assert abs(final.lift.height_m - h2) > 0.02  # stopped on the way, not at the target
        obj = _yor_state(env)
        for name in ("lift", "base"):
            assert obj[name]["state"] == "enabled", obj[name]  # stopped, not faulted
        sup.send_signal(signal.SIGTERM)
        assert sup.wait(20) == 0, (tmp_path / "supervise.log").read_text()[-3000:]
        sup_text = (tmp_path / "supervise.log").read_text()
        assert "every device left in its stop" in sup_text
    finally:
        for p in (mover, sup):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(5)
        sim.send_signal(signal.SIGTERM)
        try:
            sim.wait(15)
        except subprocess.TimeoutExpired:
            sim.kill()
        sup_log.close()
