"""``yor supervise`` against the emulated Pico: one instance, status lines, clean SIGTERM."""

from __future__ import annotations

import json
import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

from hil_sim.pico import EmulatedPico

REPO = Path(__file__).resolve().parents[2]


def _read_until(proc: subprocess.Popen[str], needle: str, timeout_s: float) -> list[str]:
    assert proc.stderr is not None
    sel = selectors.DefaultSelector()
    sel.register(proc.stderr, selectors.EVENT_READ)
    lines: list[str] = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if sel.select(timeout=0.2):
            line = proc.stderr.readline()
            if not line:
                break
            lines.append(line)
            if needle in line:
                return lines
    raise AssertionError(f"{needle!r} not seen in {timeout_s} s; got {lines}")


def test_supervise_runs_refuses_a_second_instance_and_stops_cleanly(tmp_path: Path) -> None:
    import can

    from hil_sim.socketcand import SocketcandServer
    from hil_sim.spark import EmulatedBase, EmulatedBaseThread
    from hil_sim.swerve_plant import SwervePlant

    channel = f"supervise-test-{os.getpid()}"
    device_bus = can.Bus(interface="virtual", channel=channel)
    server_bus = can.Bus(interface="virtual", channel=channel)
    base = EmulatedBase(device_bus, SwervePlant(seed=0))
    server = SocketcandServer(buses={"swerve": server_bus}).start()
    base_thread = EmulatedBaseThread(base).start()
    config = tmp_path / "robot.toml"
    config.write_text((REPO / "config" / "robot.toml").read_text().replace(
        'bus = "socketcan:swerve"', f'bus = "{server.url("swerve")}"'))
    try:
        _supervise(tmp_path, config)
    finally:
        base_thread.stop()
        server.stop()
        device_bus.shutdown()
        server_bus.shutdown()


def _supervise(tmp_path: Path, config: Path) -> None:
    truth = tmp_path / "truth.json"
    pico = EmulatedPico(env={"YOR_SIM_TRUTH_PATH": str(truth),
                             "YOR_SIM_PLANT": json.dumps({"initial_position_m": 0.05})})
    pico.install_firmware(REPO / "firmware" / "pico_lift")
    lock = tmp_path / "supervise.lock"
    with pico:
        argv = [sys.executable, "-m", "yor_host.cli", "supervise", "--port", pico.port,
                "--lock", str(lock), "--status-every", "0.5", "--config", str(config),
                "--no-api"]  # the network interface has its own tests, on free ports
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        proc = subprocess.Popen(argv, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                text=True, env=env, cwd=REPO)
        try:
            # The base is verified on its loop, which may come after the first status line on
            # a loaded machine: wait for each in turn.
            lines = _read_until(proc, "base: controllers verified", 20.0)
            lines += _read_until(proc, "telemetry age", 5.0)
            assert any("lift: disabled" in ln for ln in lines)
            assert not any("verification FAILED" in ln for ln in lines), lines
            assert any("base: disabled" in ln for ln in lines)
            second = subprocess.run(argv, capture_output=True, text=True, timeout=20, env=env,
                                    cwd=REPO)
            assert second.returncode == 1
            assert f"PID {proc.pid}" in second.stderr
            proc.send_signal(signal.SIGTERM)
            rest = proc.communicate(timeout=5)[1]
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 0, rest
        assert "every device left in its stop" in rest
        assert "loop lift:" in rest and "loop base:" in rest and "overruns" in rest
        state = json.loads(truth.read_text())
        assert abs(state["velocity_mps"]) < 1e-6


def test_a_missing_base_bus_is_reported_and_the_rest_keeps_running(tmp_path: Path) -> None:
    pico = EmulatedPico()
    pico.install_firmware(REPO / "firmware" / "pico_lift")
    config = tmp_path / "robot.toml"
    config.write_text((REPO / "config" / "robot.toml").read_text().replace(
        'bus = "socketcan:swerve"', 'bus = "socketcan:yor-no-such-if"'))
    with pico:
        r = subprocess.run([sys.executable, "-m", "yor_host.cli", "supervise", "--port",
                            pico.port, "--lock", str(tmp_path / "l.lock"), "--config",
                            str(config), "--max-run", "1.5", "--status-every", "0.5",
                            "--no-api"],
                           capture_output=True, text=True, timeout=30, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert "base: not available" in r.stderr and "yor-no-such-if" in r.stderr
    assert "lift: disabled" in r.stderr and "loop lift:" in r.stderr
