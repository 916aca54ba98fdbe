"""``yor demo remote`` (hil_sim.remote_demo): its pure helpers here (ports, configuration, stop
times, the frame classifier, the result checks, the fault-matrix rows); the whole three-process
run behind ``-m slow``, each result against its tolerance."""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from hil_sim import remote_checks as rd
from yor_host.config import load_config
from yor_host.hal import spark_frames as sf
from yor_host.hal.swerve_config import load_swerve_config

REPO = Path(__file__).resolve().parents[2]


def test_free_ports_are_distinct_and_bindable_on_both_loopback_addresses() -> None:
    for host in ("127.0.0.1", "127.0.0.2"):
        ports = rd.free_ports(3, host)
        assert len(set(ports)) == 3 and all(1024 <= p <= 65535 for p in ports)
        socks = [socket.socket() for _ in ports]
        try:
            for s, p in zip(socks, ports, strict=True):
                s.bind((host, p))
        finally:
            for s in socks:
                s.close()
    with pytest.raises(ValueError, match=r"1\.\.64"):
        rd.free_ports(0)


def test_the_config_dir_has_its_own_api_ports_bind_curve_and_a_calibrated_base(
        tmp_path: Path) -> None:
    from hil_sim.swerve_plant import SwervePlantParams

    ports = {"request": 41001, "state": 41002, "estop": 41003}
    d = rd.write_config_dir(tmp_path / "a", ports)
    cfg = load_config(d / "robot.toml")
    assert (cfg.api.request_port, cfg.api.state_port, cfg.api.estop_port) == (41001, 41002, 41003)
    assert cfg.api.bind == "127.0.0.1" and not cfg.api.curve
    want = [(-o) % math.tau for o in SwervePlantParams().azimuth_encoder_offset_rad]
    got = [m.azimuth_offset_rad for m in load_swerve_config(d / "base.toml").modules]
    assert got == pytest.approx(want) and any(abs(g) > 0.1 for g in got)
    c = load_config(rd.write_config_dir(tmp_path / "b", ports, bind="127.0.0.2", curve=True)
                    / "robot.toml")
    assert c.api.bind == "127.0.0.2" and c.api.curve


def test_robot_toml_text_refuses_a_template_without_the_key() -> None:
    with pytest.raises(ValueError, match="request_port"):
        rd.robot_toml_text("[api]\nbind = \"127.0.0.1\"\n", {"request": 1})
    out = rd.robot_toml_text("bind = \"x\"\ncurve = true\nstate_port = 5\n", {"state": 7})
    assert out == "bind = \"127.0.0.1\"\ncurve = false\nstate_port = 7\n"


def test_settle_time_is_when_the_value_stays_below_the_threshold() -> None:
    s = [(0.0, 1.0), (0.1, 0.5), (0.2, 0.0), (0.3, 0.2), (0.4, 0.0), (0.5, 0.0)]
    assert rd.settle_time(s, 0.1) == pytest.approx(0.4)  # 0.2 dipped, 0.3 rose again
    assert rd.settle_time(s, 0.3) == pytest.approx(0.2)
    assert rd.settle_time(s, 2.0) == 0.0
    assert rd.settle_time([*s, (0.6, 0.5)], 0.1) is None  # still moving at the end
    assert rd.settle_time([], 0.1) is None
    assert rd.rates([(0.0, 0.0), (0.5, 1.0), (0.5, 3.0), (1.0, 0.0)]) == [(0.5, 2.0), (1.0, 6.0)]


def test_command_frames_are_setpoints_enabling_heartbeats_and_piper_commands() -> None:
    vel = sf.arbitration_id("VELOCITY_SETPOINT", 3)
    assert rd.command_frame("base", vel, bytes(8))
    assert rd.command_frame("base", sf.arbitration_id("PARAMETER_WRITE", 5), bytes(8))
    hb = sf.arbitration_id(sf.HEARTBEAT_FRAME, None)
    assert not rd.command_frame("base", hb, bytes(8))  # every controller disabled
    assert rd.command_frame("base", hb, (sf.enabled_bitfield([2])).to_bytes(8, "little"))
    assert not rd.command_frame("base", sf.arbitration_id("STATUS_0", 3), bytes(8))
    assert not rd.command_frame("base", 0x123, bytes(8))  # no SPARK frame
    for arb in (0x150, 0x151, 0x155, 0x159, 0x15A, 0x15F, 0x471):
        assert rd.command_frame("arm_left", arb, bytes(8))
    for arb in (0x2A1, 0x2A5, 0x251, 0x261):
        assert not rd.command_frame("arm_right", arb, bytes(8))
    with pytest.raises(ValueError, match="unknown bus"):
        rd.command_frame("lift", 0x150, b"")


def test_map_from_world_moves_a_goal_with_the_frames_offset() -> None:
    assert rd.map_from_world((1.0, 2.0, 0.3), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) == \
        pytest.approx((1.0, 2.0, 0.3))
    # The map's origin where the base started, at (-0.4, 0) facing +x in the world.
    assert rd.map_from_world((-1.4, 0.0, 0.0), (0.0, 0.0, 0.0), (-0.4, 0.0, 0.0)) == \
        pytest.approx((-1.0, 0.0, 0.0))
    # A map frame turned by +90 degrees against the world.
    x, y, yaw = rd.map_from_world((1.0, 0.0, 0.0), (0.0, 0.0, math.pi / 2), (0.0, 0.0, 0.0))
    assert (x, y, yaw) == pytest.approx((0.0, 1.0, math.pi / 2))


def _good() -> dict[str, Any]:
    return {"base_error_mm": 12.0, "lift_error_mm": 0.4,
            "ee_error_mm": {"left": 2.0, "right": 3.0}, "grip_succeeded": True,
            "nav_reached_goal": True, "nav_reason": "",
            "client_killed_to_stop_s": {"base": 0.8, "lift": 0.5, "arm_left": 0.45},
            "supervise_killed_to_stop_s": {"base": 0.3, "lift": 0.3, "arm_left": 0.05,
                                           "arm_right": 0.05, "gripper_left": 0.1,
                                           "gripper_right": 0.1},
            "unauthenticated_frames_on_bus": 0, "unauthenticated_refused": True}


@pytest.mark.parametrize(("key", "bad", "says"), [
    ("base_error_mm", 31.0, "base_error_mm = 31.0 (limit 30)"),
    ("base_error_mm", None, "base_error_mm = None"),
    ("lift_error_mm", 5.5, "lift_error_mm"),
    ("ee_error_mm", {"left": 2.0, "right": 11.0}, "ee_error_mm.right = 11.0"),
    ("ee_error_mm", {"left": 2.0}, "ee_error_mm.right = None"),
    ("grip_succeeded", False, "grip_succeeded = False"),
    ("nav_reached_goal", False, "nav_reached_goal = False"),
    ("client_killed_to_stop_s", {"base": 1.6}, "client_killed_to_stop_s.base = 1.6"),
    ("client_killed_to_stop_s", {"lift": None}, "client_killed_to_stop_s.lift = None"),
    ("client_killed_to_stop_s", {}, "client_killed_to_stop_s: not measured"),
    ("supervise_killed_to_stop_s", {"lift": 1.2}, "supervise_killed_to_stop_s.lift = 1.2"),
    ("unauthenticated_frames_on_bus", 1, "unauthenticated_frames_on_bus = 1"),
    ("unauthenticated_frames_on_bus", None, "unauthenticated_frames_on_bus = None"),
    ("unauthenticated_refused", False, "not refused"),
])
def test_check_result_names_each_result_out_of_tolerance(key: str, bad: object,
                                                         says: str) -> None:
    assert rd.check_result(_good()) == []
    r = {**_good(), key: bad}
    problems = rd.check_result(r)
    assert len(problems) == 1 and says in problems[0], problems
    kill_only = rd.check_processes(r)
    assert kill_only == (problems if "killed" in key else [])


def test_the_kill_rows_join_the_fault_matrix_one_per_device() -> None:
    r = rd.RemoteResult(client_killed_to_stop_s={"base": 0.8, "lift": 0.5, "arm_left": None},
                        client_kill={"recovered": True, "lift_duty_zero_s": 0.45},
                        supervise_killed_to_stop_s={"lift": 0.28, "base": 0.3},
                        supervise_kill={"recovered": True})
    rows = {(row.fault, row.subsystem): row for row in rd.process_rows(r)}
    assert set(rows) == {("client_killed", "base"), ("client_killed", "lift"),
                         ("client_killed", "arm_left"), ("supervise_killed", "lift"),
                         ("supervise_killed", "base")}
    d = rows["client_killed", "lift"].to_dict()
    assert d["stop_max_ms"] == 500.0 and d["motor_off_max_ms"] == 450.0 and d["ok"]
    assert not rows["client_killed", "arm_left"].ok  # not stopped within the watch
    assert rows["supervise_killed", "base"].ok
    none = rd.process_rows(rd.RemoteResult(errors=["supervise_kill: a process ended"]))
    assert [(row.fault, row.ok) for row in none] == [("client_killed", False),
                                                      ("supervise_killed", False)]
    assert none[1].trials[0].error == "supervise_kill: a process ended"


def test_remote_lines_give_one_line_per_result() -> None:
    d = {**_good(), "lift_target_m": 1.0, "grip": {"box_raised_mm": 48.0, "box_slip_mm": 0.4},
         "wall_time_s": 190.0, "ok": True, "errors": [], "problems": []}
    text = "\n".join(rd.remote_lines(d))
    for needle in ("base 1 m drive: error 12.0 mm", "lift to 1.0 m: error 0.4 mm",
                   "left 2.0 mm, right 3.0 mm", "grip: succeeded (box raised 48.0 mm",
                   "navigate_to around pillar_a: reached", "client: stopped after base 0.8 s",
                   "command frames on the buses 0", "remote demo: ok"):
        assert needle in text, (needle, text)
    bad = rd.remote_lines({**d, "nav_reached_goal": False, "nav_reason": "nav status 'x'",
                           "ok": False, "errors": ["navigate: boom"]})
    assert "NOT reached (nav status 'x')" in "\n".join(bad) and bad[-1] == "remote demo: FAILED"


def test_demo_remote_and_faults_processes_are_registered() -> None:
    from yor_host.cli import build_parser

    p = build_parser()
    a = p.parse_args(["demo", "remote", "--json", "--keep"])
    assert a.func.__name__ == "cmd_demo_remote" and a.json and a.keep
    assert p.parse_args(["faults", "--processes"]).processes
    assert not p.parse_args(["faults"]).processes


# -- the whole run -------------------------------------------------------------------------------
TOL = rd.Tolerances()


@pytest.mark.slow
def test_yor_demo_remote_json_meets_every_tolerance(tmp_path: Path) -> None:
    """The three processes (``yor demo remote --json`` starts and stops them), every result on
    the simulator's ground truth: base within 30 mm of 1 m, lift within 5 mm, each EE within
    10 mm of its target, the box gripped and lifted, the goal behind pillar_a reached, every
    device stopped within the lease timeout plus its stop after the client's kill -9 and within
    its own watchdog plus its stop after the runtime's, zero command frames from a client
    without an authorized key."""
    env = dict(os.environ, PYTHONUNBUFFERED="1", TMPDIR=str(tmp_path))
    r = subprocess.run([sys.executable, "-m", "yor_host.cli", "demo", "remote", "--json"],
                       capture_output=True, text=True, timeout=900, env=env, cwd=REPO)
    assert r.stdout.strip(), r.stderr[-3000:]
    obj = json.loads(r.stdout)
    print("\n" + json.dumps({k: v for k, v in obj.items() if k in (
        "base_error_mm", "lift_error_mm", "ee_error_mm", "grip_succeeded", "nav_reached_goal",
        "nav_reason", "client_killed_to_stop_s", "supervise_killed_to_stop_s",
        "unauthenticated_frames_on_bus", "wall_time_s", "recoveries", "errors")}, indent=1))
    problems = rd.check_result(obj, rd.Tolerances(lease_timeout_s=obj["lease_timeout_s"]))
    assert problems == [] and not obj["errors"], (problems, obj["errors"])
    assert obj["ok"] and r.returncode == 0
    # The lease held until it expired: nothing the killed client held stopped before two thirds
    # of its timeout (it was renewed at a third of it at the latest).
    earliest = obj["lease_timeout_s"] * 2.0 / 3.0 - 0.05
    for dev, t in obj["client_killed_to_stop_s"].items():
        assert t > earliest, (dev, t)
    # The authorized operator's commands were counted by the same tap: it can see a command.
    control = obj["unauthenticated"]["authorized_control_command_frames_by_bus"]
    assert control["base"] > 0, control
    assert not list(tmp_path.glob("yor-remote-*")), "the working directory is removed"


def test_the_kill_tests_drive_the_way_with_more_room() -> None:
    assert rd.room_clearance(0.0, 0.0) == pytest.approx(0.30)  # the table's edge at x 0.30
    assert rd.room_clearance(0.6, 0.0) < 0  # on the table
    assert rd.room_clearance(-1.10, 0.95) == pytest.approx(-0.15)  # pillar_a's centre
    assert rd.room_clearance(-2.9, -2.9) == pytest.approx(0.1)
    # Facing the table from just in front of it: backwards. Facing away: forwards.
    assert rd.roomier_direction((-0.1, 0.0, 0.0)) == -1.0
    assert rd.roomier_direction((-0.1, 0.0, math.pi)) == 1.0
    # Near the north wall facing it: backwards.
    assert rd.roomier_direction((-1.1, 2.5, math.pi / 2)) == -1.0


def test_only_command_frames_the_runtimes_own_traffic_never_carried_are_counted() -> None:
    hold = ("arm_left", 0x15A, b"\x01" * 8)  # the arm's hold stream while DISABLED
    new = ("arm_left", 0x15A, b"\x02" * 8)  # a different setpoint
    base = ("base", 0x2050080, b"\x00" * 8)
    pre, p1 = {hold: 10}, {hold: 20}
    p2 = {hold: 30, new: 3, base: 2}
    p3 = {hold: 40, new: 3, base: 2}
    before, after = rd.window(pre, p1), rd.window(p2, p3)
    assert before == {hold: 10} and after == {hold: 10}
    assert rd.new_command_frames(p1, p2, [before, after]) == {"arm_left": 3, "base": 2}
    # The same payload in a baseline is the runtime's own: not counted.
    assert rd.new_command_frames(p1, p2, [before, {new: 1, base: 1}]) == {"arm_left": 0,
                                                                          "base": 0}
    assert rd.new_command_frames(p1, {hold: 30}, [before, after]) == {"arm_left": 0}
