"""``yor demo remote`` (hil_sim.remote_demo): its pure helpers here (ports, configuration, stop
times, the frame classifier, the result checks, the fault-matrix rows); the whole three-process
run behind ``-m slow``, each result against its tolerance."""

from __future__ import annotations

import json
import math
import os
import random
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


def test_free_ports_are_outside_the_ephemeral_range_and_skip_ports_in_use() -> None:
    lo, hi = rd.ephemeral_range()
    for _ in range(20):
        assert all(not lo <= p <= hi for p in rd.free_ports(3))
    held = socket.socket()  # a port of the fixed range in use: the first one tried, skipped
    for port in range(rd.FIXED_PORTS[0], rd.FIXED_PORTS[1]):
        try:
            held.bind(("127.0.0.1", port))
            break
        except OSError:
            continue

    class HeldFirst(random.Random):
        def sample(self, population: Any, k: int, **_: Any) -> list[int]:
            return [port, *(p for p in population if p != port)][:k]

    try:
        ports = rd.free_ports(3, rng=HeldFirst())
        assert port not in ports and len(set(ports)) == 3
    finally:
        held.close()
    with pytest.raises(ValueError, match="ephemeral range"):
        rd.free_ports(3, ephemeral=(1, 65535))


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
            "supervise_kill": {"lift_duty_zero_s": 0.2, "arm_left_ee_drift_1s_mm": 1.0,
                               "arm_right_ee_drift_1s_mm": 1.5,
                               "gripper_left_jaw_drift_1s_rad": 0.001,
                               "gripper_right_jaw_drift_1s_rad": 0.0,
                               "gripper_left_torque_on_1s": True,
                               "gripper_right_torque_on_1s": True},
            "unauthenticated_frames_on_bus": 0, "unauthenticated_refused": True,
            "unauthenticated": {
                "baseline_motion_frames_by_bus": {"before": {"base": 0, "arm_left": 0},
                                                  "after": {"base": 0, "arm_left": 0}},
                "moved_on_truth": {"before": [], "attack": [], "after": []},
                "authorized_control_motion_frames_by_bus": {"base": 40, "arm_left": 6}}}


def _patched(path: str, value: object) -> dict[str, Any]:
    r = json.loads(json.dumps(_good()))
    *head, last = path.split(".")
    d = r
    for k in head:
        d = d[k]
    if value is _DROP:
        del d[last]
    else:
        d[last] = value
    return r


_DROP = object()


@pytest.mark.parametrize(("path", "bad", "says"), [
    ("base_error_mm", 31.0, "base_error_mm = 31.0 (limit 30)"),
    ("base_error_mm", None, "base_error_mm = None"),
    ("lift_error_mm", 5.5, "lift_error_mm"),
    ("ee_error_mm", {"left": 2.0, "right": 11.0}, "ee_error_mm.right = 11.0"),
    ("ee_error_mm", {"left": 2.0}, "ee_error_mm.right = None"),
    ("grip_succeeded", False, "grip_succeeded = False"),
    ("nav_reached_goal", False, "nav_reached_goal = False"),
    ("client_killed_to_stop_s.base", 1.6, "client_killed_to_stop_s.base = 1.6"),
    ("client_killed_to_stop_s.lift", None, "client_killed_to_stop_s.lift = None"),
    ("client_killed_to_stop_s.arm_left", _DROP, "arm_left: not measured"),
    ("client_killed_to_stop_s", {}, "client_killed_to_stop_s: not measured"),
    # Each device against its own watchdog: the lift's link timeout 0.25 s + coast 0.1 s + 0.05.
    ("supervise_killed_to_stop_s.lift", 0.41, "supervise_killed_to_stop_s.lift = 0.41 (limit 0.4)"),
    ("supervise_killed_to_stop_s.base", 0.51, "supervise_killed_to_stop_s.base = 0.51 (limit 0.5)"),
    ("supervise_killed_to_stop_s.gripper_right", 0.21, "gripper_right = 0.21 (limit 0.2)"),
    ("supervise_killed_to_stop_s.arm_right", None, "arm_right = None"),
    ("supervise_killed_to_stop_s.gripper_left", _DROP, "gripper_left: not measured"),
    ("supervise_kill.lift_duty_zero_s", 0.31, "lift_duty_zero_s = 0.31 (limit 0.3)"),
    ("supervise_kill.arm_left_ee_drift_1s_mm", 3.5, "arm_left_ee_drift_1s_mm = 3.5 (limit 3)"),
    ("supervise_kill.arm_right_ee_drift_1s_mm", None, "arm_right_ee_drift_1s_mm = None"),
    ("supervise_kill.gripper_right_jaw_drift_1s_rad", 0.03, "gripper_right_jaw_drift_1s_rad"),
    ("supervise_kill.gripper_left_torque_on_1s", False, "gripper_left_torque_on_1s = False"),
    ("unauthenticated_frames_on_bus", 1, "unauthenticated_frames_on_bus = 1"),
    ("unauthenticated_frames_on_bus", None, "unauthenticated_frames_on_bus = None"),
    ("unauthenticated_refused", False, "not refused"),
    ("unauthenticated.baseline_motion_frames_by_bus.after", {"base": 0, "arm_left": 2},
     "not quiet after the attempts"),
    ("unauthenticated.moved_on_truth.attack", ["lift"], "moved on ground truth attack the "
     "attempts: lift"),
    ("unauthenticated.authorized_control_motion_frames_by_bus", {"base": 0, "arm_left": 0},
     "control counted"),
    ("unauthenticated.authorized_control_motion_frames_by_bus", None, "control counted None"),
])
def test_check_result_names_each_result_out_of_tolerance(path: str, bad: object,
                                                         says: str) -> None:
    assert rd.check_result(_good()) == []
    assert rd.check_processes(_good()) == []
    r = _patched(path, bad)
    problems = rd.check_result(r)
    assert len(problems) == 1 and says in problems[0], problems
    kill_only = rd.check_processes(r)
    assert kill_only == (problems if "kill" in path else [])


def test_watchdog_limits_follow_the_configuration() -> None:
    lim = rd.config_watchdog_limits(load_config())
    assert lim == pytest.approx(rd.watchdog_limits())  # the shipped configuration's defaults
    assert lim["lift"] == pytest.approx(0.25 + rd.LIFT_COAST_S + rd.TRUTH_SLACK_S)
    assert lim["lift_motor_off"] == pytest.approx(0.25 + rd.TRUTH_SLACK_S)
    from hil_sim.spark import DEFAULT_HEARTBEAT_TIMEOUT_S

    assert rd.SPARK_HEARTBEAT_TIMEOUT_S == DEFAULT_HEARTBEAT_TIMEOUT_S  # what the emulator does
    assert lim["base"] == pytest.approx(0.1 + 0.35 + rd.TRUTH_SLACK_S)
    assert lim["gripper_left"] == lim["gripper_right"] == pytest.approx(0.2)
    assert rd.watchdog_limits(0.5, 0.35, 0.1)["lift"] == pytest.approx(0.65)


def _truth(t: float, **kw: Any) -> Any:
    from hil_sim.truth import Truth

    pose = [0.3, 0.2, -0.05, 0.0, 0.7071, 0.7071, 0.0]
    base: dict[str, Any] = {
        "t_s": t, "base_pose": [0.0, 0.0, 0.0], "base_twist": [0.0, 0.0, 0.0],
        "lift_height_m": 0.2, "ee_world": {"left": pose, "right": pose},
        "ee_lift_top": {"left": pose, "right": pose},
        "arm_qd_max_radps": {"left": 0.0, "right": 0.0}, "gripper_rad": {"left": 0.5,
                                                                          "right": 0.5},
        "gripper_torque_on": {"left": True, "right": True}, "box_pos_m": [0.6, 0.0, 0.8],
        "frames_received": {"base": 0, "arm_left": 0, "arm_right": 0}, "lift_pwm_duty": 0.0,
        "base_drive_speed_mps": 0.0}
    base.update(kw)
    return Truth(**base)


def test_stop_details_time_each_device_to_its_own_stop() -> None:
    samples = []
    for i in range(300):  # 3 s at 100 Hz after the kill
        t = i * 0.01
        v = max(0.0, 0.15 - t * 0.5)  # the base at rest at 0.3 s
        jaw = 0.5 + min(t, 0.12) * 0.5  # the jaw at rest from 0.12 s
        ee = [0.3 + 0.01 * min(t, 0.4), 0.2, -0.05, 0.0, 0.7071, 0.7071, 0.0]
        samples.append((t, _truth(
            t, base_twist=[v, 0.0, 0.0], base_drive_speed_mps=v,
            lift_pwm_duty=0.4 if t < 0.2 else 0.0, lift_velocity_mps=0.02 if t < 0.22 else 0.0,
            arm_qd_max_radps={"left": max(0.0, 1.0 - 2.5 * t), "right": 0.0},
            ee_lift_top={"left": ee, "right": ee},
            gripper_rad={"left": jaw, "right": 0.5},
            gripper_torque_on={"left": True, "right": t < 0.5})))
    stops, d = rd.stop_details(samples, [*rd.SUPERVISE_KILL_DEVICES])
    assert stops["base"] == pytest.approx(0.28, abs=0.011)  # the first at or below 0.01 m/s
    assert stops["lift"] == pytest.approx(0.22) and d["lift_duty_zero_s"] == pytest.approx(0.2)
    assert stops["arm_left"] == pytest.approx(0.4, abs=0.011)
    assert d["arm_left_ee_travel_after_kill_mm"] == pytest.approx(4.0, abs=0.11)
    assert d["arm_left_ee_drift_1s_mm"] == pytest.approx(0.0, abs=1e-9)
    assert stops["arm_right"] == 0.0  # at rest throughout
    assert stops["gripper_left"] == pytest.approx(0.13, abs=0.011)
    assert d["gripper_left_torque_on_1s"] is True and d["gripper_left_jaw_drift_1s_rad"] == 0.0
    assert d["gripper_right_torque_on_1s"] is False  # torque off 0.5 s after its stop at 0
    assert d["base_speed_at_kill_mps"] == pytest.approx(0.15)
    # Only the devices asked; a device still moving at the end has no stop; a stop too late
    # for a whole second of watch has no drift.
    late = [(t, _truth(t, arm_qd_max_radps={"left": 1.0 if t < 2.5 else 0.0, "right": 0.0}))
            for t, _ in samples]
    stops, d = rd.stop_details(late, ["arm_left"])
    assert set(stops) == {"arm_left"} and d["arm_left_ee_drift_1s_mm"] is None
    moving = [(t, _truth(t, base_twist=[0.1, 0.0, 0.0])) for t, _ in samples]
    assert rd.stop_details(moving, ["base"])[0] == {"base": None}


def test_truth_motion_says_what_moved() -> None:
    still = [_truth(i * 0.01) for i in range(20)]
    assert rd.moved(rd.truth_motion(still)) == []
    duty = [*still[:10], _truth(0.1, lift_pwm_duty=0.05), *still[11:]]
    assert rd.moved(rd.truth_motion(duty)) == ["lift"]  # any duty: the motor was driven
    jaw = [_truth(i * 0.01, gripper_rad={"left": 0.5 + 0.001 * i, "right": 0.5})
           for i in range(20)]  # 0.1 rad/s
    assert rd.moved(rd.truth_motion(jaw)) == ["gripper_left"]
    arm = [_truth(0.0, arm_qd_max_radps={"left": 0.0, "right": 0.2})]
    assert rd.moved(rd.truth_motion(arm)) == ["arm_right"]
    base = [_truth(0.0, base_drive_speed_mps=0.02)]
    assert rd.moved(rd.truth_motion(base)) == ["base"]


def test_the_kill_rows_join_the_fault_matrix_one_per_device() -> None:
    good = _good()
    r = rd.RemoteResult(client_killed_to_stop_s={"base": 0.8, "lift": 0.5, "arm_left": None},
                        client_kill={"recovered": True, "lift_duty_zero_s": 0.45},
                        supervise_killed_to_stop_s={**good["supervise_killed_to_stop_s"],
                                                    "base": 0.6},
                        supervise_kill={**good["supervise_kill"], "recovered": True,
                                        "arm_right_ee_drift_1s_mm": 4.0},
                        lease_timeout_s=0.5)
    del r.supervise_killed_to_stop_s["gripper_right"]  # not moving at the kill
    rows = {(row.fault, row.subsystem): row for row in rd.process_rows(r)}
    assert set(rows) == {("client_killed", d) for d in rd.CLIENT_KILL_DEVICES} | {
        ("supervise_killed", d) for d in rd.SUPERVISE_KILL_DEVICES}
    d = rows["client_killed", "lift"].to_dict()
    assert d["stop_max_ms"] == 500.0 and d["motor_off_max_ms"] == 450.0 and d["ok"]
    assert not rows["client_killed", "arm_left"].ok  # not stopped within the watch
    assert "arm_left not stopped" in rows["client_killed", "arm_left"].trials[0].error
    # Each device against its own watchdog: the base over 0.5 s, the right arm's drift, the
    # right gripper not measured; the others pass.
    assert "limit 0.5" in rows["supervise_killed", "base"].trials[0].error
    assert "arm_right_ee_drift_1s_mm = 4.0" in rows["supervise_killed", "arm_right"].trials[
        0].error
    assert "not measured" in rows["supervise_killed", "gripper_right"].trials[0].error
    assert {dev for (f, dev), row in rows.items() if f == "supervise_killed" and row.ok} == {
        "lift", "arm_left", "gripper_left"}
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
                   "motion frames on the buses 0 (the same count without a client: before 0, "
                   "after 0; the authorized operator's commands: 46)", "(limit 0.50 s)",
                   "remote demo: ok"):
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
    control = obj["unauthenticated"]["authorized_control_motion_frames_by_bus"]
    assert control["base"] > 0 and control["arm_left"] > 0, control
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


def test_motion_frames_count_what_could_move_and_never_a_repeated_hold() -> None:
    """The count of ``unauthenticated_frames_on_bus`` on frames as the runtime's drivers encode
    them: a DISABLED runtime's traffic (empty heartbeats, one hold repeated) counts 0; what an
    authorized command puts on the buses (an enabling heartbeat, setpoints, a new MIT target, a
    mode or enable frame) counts."""
    from yor_host.hal import piper_frames as pf
    from yor_host.hal.spark import heartbeat_message

    def mit(q: float) -> list[tuple[int, bytes]]:
        data, _ = pf.encode_mit_arm([q] * 6, [0.0] * 6, [10.0] * 6, [1.0] * 6, [0.5] * 6)
        return [(i, bytes(d)) for i, d in zip(pf.ID_MIT_CTRL, data, strict=True)]

    m = rd.MotionFrames()
    empty = heartbeat_message(())
    t = 0.0
    for _ in range(50):  # before the window: the hold seen, the disabled base's heartbeat
        t += 0.01
        m.feed("base", empty.arbitration_id, bytes(empty.data), t)
        for arb, d in mit(0.2):
            m.feed("arm_left", arb, d, t)
    t_window = t
    for _ in range(50):  # the same traffic in the window: nothing counted
        t += 0.01
        m.feed("base", empty.arbitration_id, bytes(empty.data), t)
        for arb, d in mit(0.2):
            assert not m.feed("arm_left", arb, d, t)
        m.feed("base", sf.arbitration_id("STATUS_0", 3), bytes(8), t)  # a device's reply
        m.feed("arm_left", 0x2A5, bytes(8), t)
    assert m.count(t_window, t + 1.0, ["base", "arm_left", "arm_right"]) == {
        "base": 0, "arm_left": 0, "arm_right": 0}
    # The positive control: what a command that got through sends.
    t_cmd = t + 0.01
    enable = heartbeat_message([1, 2, 3, 4])
    assert m.feed("base", enable.arbitration_id, bytes(enable.data), t_cmd)
    assert m.feed("base", sf.arbitration_id("VELOCITY_SETPOINT", 1), bytes(8), t_cmd)
    assert m.feed("base", sf.arbitration_id("VELOCITY_SETPOINT", 1), bytes(8), t_cmd)  # again
    assert [m.feed("arm_left", arb, d, t_cmd) for arb, d in mit(0.3)] == [True] * 6
    assert not any(m.feed("arm_left", arb, d, t_cmd + 0.005) for arb, d in mit(0.3))
    assert m.feed("arm_right", 0x471, bytes(8), t_cmd)  # an enable/disable, never seen before
    assert m.count(t_window, t_cmd + 1.0) == {"base": 3, "arm_left": 6, "arm_right": 1}
    assert m.count(t_window, t_cmd) == {"base": 0, "arm_left": 0, "arm_right": 0}
