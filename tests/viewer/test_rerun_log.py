"""``--rerun``: the logger writes an .rrd that Rerun's own reader (``rerun.chunk.RrdReader``) reads
back with the entities, values and the ``robot_time`` timeline; from synthetic frames, from a real
runtime (base and navigation over an emulated base, lock-step) and from the simulator's ground
truth; and ``--rerun`` without the package is a clear error naming ``pip install 'yor[rerun]'``."""

from __future__ import annotations

import builtins
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "runtime"))
from base_rig import BaseNavRig
from rrd_rows import read_rrd, texts, values

from yor_host.config import load_config
from yor_host.viewer.feed import RuntimeSampler
from yor_host.viewer.rerun_log import (
    CostMapView,
    RerunLog,
    RerunTarget,
    ViewFrame,
    open_recording,
    parse_target,
)


def _synthetic(t: float, k: int) -> ViewFrame:
    """A full state dict as RobotRuntime.state() gives it, moving with ``k``."""
    pose = {"x_m": 0.1 * k, "y_m": 0.0, "theta_rad": 0.05 * k}
    common = {"state": "enabled" if k else "disabled", "latched": "", "device_faults": {},
              "feedback_age_s": 0.01, "device": {"present": True, "error": ""}}
    state: dict[str, Any] = {
        "t_s": t, "estop": {"latched": k == 2, "reason": "button" if k == 2 else "",
                            "inputs": {}},
        "lift": {**common, "height_m": 0.2 + 0.01 * k, "velocity_mps": 0.01, "homed": True,
                 "lift_state": "IDLE"},
        "base": {**common, "odometry": pose,
                 "fused_pose": {**pose, "y_m": 0.002 * k}, "verified": True,
                 "verification_problem": "",
                 "last_output": {"vx_mps": 0.1, "vy_mps": 0.0, "omega_radps": 0.05}},
        "nav": {"configured": True, "mode": "navigate_to", "phase": "following",
                "goal": {"x_m": 1.0, "y_m": 0.5, "theta_rad": 0.0, "dock": False, "name": ""},
                "frame": "map", "stop_reason": ""},
        "loops": {},
    }
    for side in ("left", "right"):
        state[f"arm_{side}"] = {
            **common, "q_rad": [0.01 * k + j for j in range(6)], "qd_radps": [0.0] * 6,
            "current_a": [0.1] * 6, "tau_nm": None,
            "ee_pose": {"position_m": [0.3, 0.2 if side == "left" else -0.2, 0.1 * k],
                        "quat_wxyz": [1.0, 0.0, 0.0, 0.0] if side == "left"
                        else [0.6, 0.0, 0.8, 0.0]},  # right: turned about y
            "enabled": True, "park_phase": ""}
        state[f"gripper_{side}"] = {**common, "position_rad": 0.5 * k, "effort_ma": 20.0,
                                    "goal_position_rad": 1.0, "gripping": False}
    if k == 2:  # the right arm faults: state fault, a latched reason
        state["arm_right"].update(state="fault", latched="feedback stale")
    cost = np.zeros((20, 30), dtype=np.float32)
    cost[5, 7] = 1.0  # one lethal cell: row 5 (y), column 7 (x)
    return ViewFrame(
        state, lift_top_in_base_m=[0.0, 0.0, 0.5 + 0.01 * k],
        cost_map=CostMapView(cost, -1.0, -0.5, 0.05, seq=1),
        planned_path=_PLAN if k >= 1 else None,
        ee_targets={"left": ((0.35, 0.2, 0.15), (1.0, 0.0, 0.0, 0.0))} if k >= 1 else {},
        images={"head": np.full((8, 8, 3), 40 * k, dtype=np.uint8)},
        events=[(t - 0.01, "grippers", "a note")] if k == 1 else [])


_PLAN = np.array([[0.0, 0.0], [0.5, 0.25], [1.0, 0.5]])


def test_synthetic_and_real_runtime_frames_round_trip_through_an_rrd(tmp_path: Path) -> None:
    path = tmp_path / "robot.rrd"
    rec, where = open_recording(RerunTarget("save", str(path)), "test")
    assert where == str(path)
    rlog = RerunLog(rec)
    for k, t in enumerate((10.0, 10.1, 10.2)):
        rlog.log(_synthetic(t, k))
    # A real runtime's frame: the base and navigation over an emulated base, lock-step.
    cfg = load_config()
    rig = BaseNavRig(cfg, "viewer")
    try:
        for _ in range(20):  # fresh feedback from every controller, odometry started
            rig.tick()
        rig.rt.enable("base")
        rig.rt.move_to(_se2(0.3, 0.0, 0.0), "odom")
        for _ in range(60):  # 0.6 s of driving
            rig.tick()
        real = RuntimeSampler(rig.rt).frame()
    finally:
        rig.close()
    real_t = float(real.state["t_s"])
    assert 0.0 < real_t < 10.0
    real_t += 20.0  # after the synthetic frames on the timeline (its clock starts at 0)
    real.state = {**real.state, "t_s": real_t}
    rlog.log(real)
    rlog.close()
    assert rlog.frames == 4

    rows, timelines = read_rrd(path)
    assert timelines == {"robot_time"}  # no wall-clock log_time, no log_tick
    assert values(rows, "/robot/lift/height_m", "Scalars:scalars") == [
        (10.0, [0.2]), (pytest.approx(10.1), [pytest.approx(0.21)]),
        (pytest.approx(10.2), [pytest.approx(0.22)])]
    base = values(rows, "/world/base", "Transform3D:translation")
    # The fused pose is the one shown (y 0.002 k), the odometry its own frame.
    assert base[1] == (pytest.approx(10.1), [[pytest.approx(0.1), pytest.approx(0.002), 0.0]])
    odom = values(rows, "/world/odometry", "Transform3D:translation")
    assert odom[2][1] == [[pytest.approx(0.2), 0.0, 0.0]]
    rot = values(rows, "/world/base", "Transform3D:rotation_axis_angle")
    assert rot[2][1][0]["angle"] == pytest.approx(0.1)
    q = values(rows, "/robot/arm_left/q_rad", "Scalars:scalars")
    assert q[1][1] == pytest.approx([0.01 + j for j in range(6)])
    names = values(rows, "/robot/arm_left/q_rad", "SeriesLines:names")
    assert names == [(None, ["j1", "j2", "j3", "j4", "j5", "j6"])]
    ee = values(rows, "/world/base/lift_top/ee_right", "Transform3D:translation")
    assert ee[2][1] == [[pytest.approx(0.3), pytest.approx(-0.2), pytest.approx(0.2)]]
    quat = values(rows, "/world/base/lift_top/ee_right", "Transform3D:quaternion")
    assert quat[0][1] == [pytest.approx([0.0, 0.8, 0.0, 0.6])]  # Rerun's xyzw
    top = values(rows, "/world/base/lift_top", "Transform3D:translation")
    assert top[0][1] == [[0.0, 0.0, pytest.approx(0.5)]]
    assert values(rows, "/robot/gripper_left/position_rad", "Scalars:scalars")[2][1] == [1.0]
    target = values(rows, "/world/base/lift_top/target_left", "Transform3D:translation")
    assert [t for t, _ in target] == [pytest.approx(10.1), pytest.approx(10.2)]
    # Supervisor states and faults as text, on change only.
    sup = [text for _, text in texts(rows, "/robot/supervisor")]
    assert "lift: disabled" in sup and "lift: disabled -> enabled" in sup
    assert "arm_right: enabled -> fault" in sup
    subs = ("lift", "base", "arm_left", "arm_right", "gripper_left", "gripper_right")
    assert sup == ([f"{n}: disabled" for n in subs] + [f"{n}: disabled -> enabled" for n in subs]
                   + ["arm_right: enabled -> fault"])  # the real runtime's base: enabled too
    faults = texts(rows, "/robot/faults")
    assert faults == [(pytest.approx(10.2), "arm_right: latched: feedback stale")]
    assert [v for _, v in texts(rows, "/robot/faults", "TextLog:level")] == ["ERROR"]
    estop = [text for _, text in texts(rows, "/robot/estop")]
    assert estop[:2] == ["e-stop clear", "e-stop latched: button"]
    events = texts(rows, "/robot/events")
    assert events == [(pytest.approx(10.09), "grippers: a note")]
    # The cost map once (its seq did not change), +y up: the lethal cell (row 5) in row 14.
    cost = rows["/map/cost"]
    assert len([r for r in cost if r.get("Image:buffer")]) == 1
    fmt = cost[0]["Image:format"][0]
    assert (fmt["height"], fmt["width"]) == (20, 30)
    img = np.asarray(cost[0]["Image:buffer"][0], dtype=np.uint8).reshape(20, 30)
    assert img[14, 7] == 255 and int(img.sum()) == 255
    planned = values(rows, "/world/nav/planned_path", "LineStrips3D:strips")
    # Logged when it changes: the plan at 10.1, then the real runtime's (none yet: no map).
    assert [t for t, _ in planned] == [pytest.approx(10.1), pytest.approx(real_t)]
    assert [p[:2] for p in planned[0][1][0]] == [[0.0, 0.0], [0.5, 0.25], [1.0, 0.5]]
    assert planned[1][1] == []
    px = values(rows, "/map/planned_path", "LineStrips2D:strips")
    assert px[0][1][0][0] == [pytest.approx(20.0), pytest.approx(10.0)]  # (0, 0) m -> u, v
    goal = values(rows, "/world/nav/goal", "Points3D:positions")
    assert goal[0][1] == [[1.0, 0.5, 0.0]]
    # Camera images as JPEG, at most every 0.2 s of robot time: 10.0 and 10.2, not 10.1.
    cam = values(rows, "/camera/head", "EncodedImage:blob")
    assert [t for t, _ in cam] == [10.0, pytest.approx(10.2)]
    assert bytes(cam[0][1][0][:2]) == b"\xff\xd8"
    # The real runtime's frame: its base odometry, supervisor state and navigation goal.
    t_real = pytest.approx(real_t)
    odom_real = values(rows, "/world/odometry", "Transform3D:translation")[-1]
    assert odom_real[0] == t_real
    o = real.state["base"]["odometry"]
    assert o["x_m"] > 0.01  # it drove
    assert odom_real[1] == [[pytest.approx(o["x_m"], abs=1e-6), pytest.approx(o["y_m"], abs=1e-6),
                             0.0]]
    fb = values(rows, "/robot/base/feedback_age_s", "Scalars:scalars")[-1]
    assert fb[0] == t_real
    nav = texts(rows, "/robot/nav")[-1]
    assert nav[0] == t_real and "mode move_to" in nav[1] and "(0.300, 0.000" in nav[1]
    assert values(rows, "/world/nav/goal", "Points3D:positions")[-1][1] == [[
        pytest.approx(0.3), 0.0, 0.0]]
    fused = real.state["base"]["fused_pose"]
    shown = values(rows, "/world/base", "Transform3D:translation")[-1]
    assert shown == (t_real, [[pytest.approx(fused["x_m"], abs=1e-6),
                               pytest.approx(fused["y_m"], abs=1e-6), 0.0]])


def _se2(x: float, y: float, th: float) -> Any:
    from yor_host.kinematics.se2 import SE2

    return SE2(x, y, th)


def test_ground_truth_round_trips_on_robot_and_sim_time(tmp_path: Path) -> None:
    from hil_sim.truth import Truth

    path = tmp_path / "sim.rrd"
    rec, _ = open_recording(RerunTarget("save", str(path)), "sim")
    rlog = RerunLog(rec)
    for k in range(3):
        rlog.log_truth(Truth(
            t_s=100.0 + k, sim_time_s=2.0 * k, base_pose=[0.5 * k, 0.0, 0.1],
            base_twist=[0.5, 0.0, 0.0],
            lift_height_m=0.3, ee_world={"left": [1.0, 0.2, 0.9, 1.0, 0.0, 0.0, 0.0]},
            ee_lift_top={}, arm_qd_max_radps={}, gripper_rad={"left": 0.4},
            gripper_torque_on={}, box_pos_m=[2.0, 0.0, 0.1 * k], frames_received={},
            lift_pwm_duty=0.0, base_drive_speed_mps=0.0), images={})
    rlog.close()
    rows, timelines = read_rrd(path)
    assert timelines == {"robot_time", "sim_time"}
    base = values(rows, "/world/truth/base", "Transform3D:translation")
    assert [(t, v[0][0]) for t, v in base] == [(100.0, 0.0), (101.0, 0.5), (102.0, 1.0)]
    assert values(rows, "/world/truth/box", "Transform3D:translation")[2][1] == [
        [2.0, 0.0, pytest.approx(0.2)]]
    assert values(rows, "/world/truth/ee_left", "Transform3D:translation")[0][1] == [
        [1.0, pytest.approx(0.2), pytest.approx(0.9)]]
    assert values(rows, "/robot/truth/lift_height_m", "Scalars:scalars")[0][1] == [
        pytest.approx(0.3)]
    assert values(rows, "/robot/truth/gripper_left_rad", "Scalars:scalars")[0][1] == [
        pytest.approx(0.4)]
    strip = values(rows, "/world/truth/driven_path", "LineStrips3D:strips")
    assert [t for t, _ in strip] == [101.0, 102.0]  # once it has two points, then each second
    assert [p[:2] for p in strip[1][1][0]] == [[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]]
    assert "/world/truth/ee_right" not in rows or not values(
        rows, "/world/truth/ee_right", "Transform3D:translation")


def test_the_target_forms_and_a_bad_one_names_the_accepted_forms() -> None:
    assert parse_target("serve") == RerunTarget("serve")
    assert parse_target("out/run.rrd") == RerunTarget("save", "out/run.rrd")
    assert parse_target("rerun+http://127.0.0.1:9876/relay") == RerunTarget(
        "connect", "rerun+http://127.0.0.1:9876/relay")
    for bad in ("run.mp4", ".rrd", "http://host:9876", ""):
        with pytest.raises(ValueError, match=r"--rerun .*expected serve, a FILE.rrd"):
            parse_target(bad)


def test_a_save_into_a_missing_directory_is_a_clear_error(tmp_path: Path) -> None:
    from yor_host.core.errors import ToolError

    with pytest.raises(ToolError, match="does not exist"):
        open_recording(RerunTarget("save", str(tmp_path / "nope" / "a.rrd")), "t")


def _without_rerun(monkeypatch: pytest.MonkeyPatch) -> None:
    """As on a robot without the extra: ``import rerun`` fails (an import hook)."""
    real_import = builtins.__import__

    def fake_import(name: str, *args: Any, **kwargs: Any) -> Any:
        if name == "rerun" or name.startswith("rerun."):
            raise ModuleNotFoundError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    for mod in [m for m in sys.modules if m == "rerun" or m.startswith("rerun.")]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setattr(builtins, "__import__", fake_import)


def test_supervise_rerun_without_the_package_says_how_to_install_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    from yor_host.cli import main
    from yor_host.cli.common import EXIT_FAIL

    _without_rerun(monkeypatch)
    lock = tmp_path / "supervise.lock"
    rc = main(["supervise", "--rerun", str(tmp_path / "a.rrd"), "--no-api", "--max-run", "0.1",
               "--lock", str(lock)])
    err = capsys.readouterr().err
    assert rc == EXIT_FAIL
    assert "pip install 'yor[rerun]'" in err and "--rerun" in err
    assert not lock.exists() and not (tmp_path / "a.rrd").exists()  # refused before anything ran
    # The robot itself runs without it: the parser and the logger's module import fine.
    from yor_host.viewer import rerun_log

    assert rerun_log.parse_target("serve").kind == "serve"


def test_sim_rerun_without_the_package_says_how_to_install_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    from yor_host.cli import main
    from yor_host.cli.common import EXIT_FAIL

    _without_rerun(monkeypatch)
    rc = main(["sim", "--rerun", str(tmp_path / "a.rrd"), "--no-sensors"])
    err = capsys.readouterr().err
    assert rc == EXIT_FAIL and "pip install 'yor[rerun]'" in err


def test_a_non_finite_or_missing_value_is_not_logged(tmp_path: Path) -> None:
    path = tmp_path / "nan.rrd"
    rec, _ = open_recording(RerunTarget("save", str(path)), "nan")
    rlog = RerunLog(rec)
    f = _synthetic(1.0, 1)
    f.state["lift"]["height_m"] = None
    f.state["arm_left"]["q_rad"] = [math.nan] * 6
    f.state["base"]["odometry"] = None
    rlog.log(f)
    rlog.close()
    rows, _ = read_rrd(path)
    assert "/robot/lift/height_m" not in rows
    assert not values(rows, "/robot/arm_left/q_rad", "Scalars:scalars")
    assert "/world/odometry" not in rows or not values(rows, "/world/odometry",
                                                        "Transform3D:translation")
    assert values(rows, "/robot/arm_right/q_rad", "Scalars:scalars")  # the others are


def test_the_clients_state_message_logs_like_the_runtimes_state(tmp_path: Path) -> None:
    """What a client on a workstation receives (the runtime link's RobotState, through the wire
    format) -> state_from_client -> the same entities."""
    from yor_client.messages import RobotState, decode_state, encode

    from yor_host.api.runtime_link import link_for
    from yor_host.viewer.rerun_log import state_from_client

    cfg = load_config()
    rig = BaseNavRig(cfg, "viewer-client")
    try:
        for _ in range(20):
            rig.tick()
        rig.rt.enable("base")
        rig.rt.move_to(_se2(0.3, 0.0, 0.0), "odom")
        for _ in range(60):
            rig.tick()
        msg = decode_state(encode(link_for(rig.rt, cfg).state()))
    finally:
        rig.close()
    assert isinstance(msg, RobotState) and msg.base is not None and msg.base.odom.x_m > 0.01
    path = tmp_path / "client.rrd"
    rec, _ = open_recording(RerunTarget("save", str(path)), "client")
    rlog = RerunLog(rec)
    rlog.log(ViewFrame(state_from_client(msg)))
    rlog.close()
    rows, _ = read_rrd(path)
    t = pytest.approx(msg.stamp_s)
    odom = values(rows, "/world/odometry", "Transform3D:translation")
    assert odom == [(t, [[pytest.approx(msg.base.odom.x_m, abs=1e-6),
                          pytest.approx(msg.base.odom.y_m, abs=1e-6), 0.0]])]
    assert (t, "base: enabled") in texts(rows, "/robot/supervisor")
    nav = texts(rows, "/robot/nav")
    assert len(nav) == 1 and "mode move_to" in nav[0][1] and "(0.300, 0.000" in nav[0][1]
    assert texts(rows, "/robot/estop") == [(t, "e-stop clear")]
