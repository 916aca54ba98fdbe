"""The ``yor`` command as a user runs it: one JSON object on stdout, non-zero exit on failure."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hil_sim.pico import EmulatedPico

REPO = Path(__file__).resolve().parent.parent


def yor(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "yor_host.cli", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=REPO)


def test_firmware_check_passes_on_the_real_tree() -> None:
    r = yor("firmware", "check", "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    obj = json.loads(r.stdout)
    assert obj["ok"]
    counts = {c["name"]: c["counts"] for c in obj["checks"]}
    assert counts["test_counts"]["cpython"] == counts["test_counts"]["micropython"] > 40
    assert counts["compile"]["failed"] == 0 and counts["compile"]["files"] >= 10
    assert counts["mypy_board"]["errors"] == 0


def test_demo_lift_json_is_one_object_with_per_target_figures() -> None:
    r = yor("demo", "lift", "--json", "--seed", "2")
    assert r.returncode == 0, r.stderr
    obj = json.loads(r.stdout)
    run = obj["runs"][0]
    assert run["seed"] == 2 and run["ok"]
    assert len(run["targets"]) >= 5
    for t in run["targets"]:
        assert abs(t["final_error_mm"]) <= 1.0
        assert t["max_speed_mm_s"] <= 35.0
        assert set(t) >= {"overshoot_mm", "settle_time_s", "target_height_m"}


def test_bad_config_is_a_clear_error_naming_the_key(tmp_path: Path) -> None:
    text = (REPO / "config" / "robot.toml").read_text().replace(
        "speed_max_mm_s = 35.0", "speed_max_mm_s = 50.0")
    bad = tmp_path / "robot.toml"
    bad.write_text(text)
    r = yor("demo", "lift", "--json", "--config", str(bad))
    assert r.returncode == 2
    err = json.loads(r.stdout)["error"]
    assert err.startswith("configuration: ") and "lift.speed_max_mm_s" in err


def test_move_outside_the_operating_range_is_refused_without_a_port() -> None:
    r = yor("lift", "move", "--to", "0.2", "--port", "/dev/does-not-exist", "--json")
    assert r.returncode == 1
    obj = json.loads(r.stdout)
    assert obj == {"ok": False, "action": "move", "error": obj["error"]}
    assert "operating range" in obj["error"] and "height_m = 0.2" in obj["error"]
    assert r.stderr.strip().endswith(f"yor: error: {obj['error']}")


def test_move_without_a_target_is_a_usage_error() -> None:
    r = yor("lift", "move", "--port", "/dev/does-not-exist", "--json")
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.startswith("usage: yor ")
    assert r.stderr.strip().endswith("yor: error: lift move needs --to METRES")


def test_flash_command_deploys_to_the_emulated_pico(tmp_path: Path) -> None:
    with EmulatedPico() as pico:  # a blank board: REPL only
        r = yor("firmware", "flash", "lift", "--port", pico.port, "--json", timeout=60)
        assert r.returncode == 0, r.stdout + r.stderr
        for rel in ("main.py", "lib/board_rp2.py", "lib/lift/app.py"):
            assert (pico.flash_dir / rel).read_bytes() == (
                REPO / "firmware" / "pico_lift" / rel).read_bytes()


def test_doctor_names_a_missing_port_and_how_to_fix_it() -> None:
    r = yor("doctor", "--port", "/dev/ttyYOR-missing", "--json")
    assert r.returncode == 1
    obj = json.loads(r.stdout)
    assert not obj["ok"]
    text = json.dumps(obj["problems"])
    assert "/dev/ttyYOR-missing" in text and "yor sim" in text


# ~30 s: every matrix end to end through the CLI; the matrices themselves run in the default suite
# (tests/sim/test_fault_matrix*.py).
@pytest.mark.slow
def test_faults_table_and_json() -> None:
    r = yor("faults", "--trials", "1", "--json", timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    obj = json.loads(r.stdout)
    assert obj["ok"] and len(obj["faults"]) >= 13
    assert all(f["unsafe_frames"] == 0 for f in obj["faults"])


def test_swerve_verify_names_a_bad_bus_url() -> None:
    r = yor("swerve", "verify", "--bus", "socketcand://10.0.0.5:29536/swerve", "--json")
    assert r.returncode == 1
    obj = json.loads(r.stdout)
    assert not obj["ok"] and obj["action"] == "verify" and "10.0.0.5" in obj["error"]
    assert "Traceback" not in r.stderr


@pytest.mark.slow  # ~19 s; the base under the supervisor: tests/safety/test_base_supervised.py
def test_demo_base_reports_odometry_speed_and_bus_load() -> None:
    r = yor("demo", "base", "--json", timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    obj = json.loads(r.stdout)
    assert obj["completed"] and obj["max_commanded_speed_mps"] <= obj["speed_cap_mps"]
    assert obj["odometry_final_error_mm"] < 50.0
    assert 0.0 < obj["can_bus_load"] <= 0.5


def test_failures_are_one_line_with_the_action_and_exit_1() -> None:
    """Every project error (a YorError) reaches the user as one line and one JSON object."""
    cases = [
        (("firmware", "flash", "lift", "--port", "/dev/does-not-exist"), "flash",
         "/dev/does-not-exist"),
        (("arms", "park", "--left-bus", "bogus://x", "--side", "left"), "park", "bogus"),
    ]
    for argv, action, named in cases:
        r = yor(*argv, "--json", timeout=60)
        assert r.returncode == 1, r.stderr
        obj = json.loads(r.stdout)
        assert obj["ok"] is False and obj["action"] == action and named in obj["error"]
        assert r.stderr.strip().splitlines()[-1] == f"yor: error: {obj['error']}"
        assert "Traceback" not in r.stderr
