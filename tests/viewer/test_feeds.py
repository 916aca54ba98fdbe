"""``--rerun`` end to end: ``yor supervise --rerun FILE.rrd`` (the command in-process, its own
thread sampling the running runtime) and the tally demo's ``--rrd`` recorder on the lock-step
navigation simulation (a goal, a plan, the cost map), each read back with Rerun's reader."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest
from rrd_rows import read_rrd, texts, values


def test_supervise_rerun_writes_the_running_runtime_to_an_rrd(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from yor_host.cli import main

    path = tmp_path / "supervise.rrd"
    # No devices here (they are reported and retried): the runtime, its loops and navigation run.
    rc = main(["supervise", "--rerun", str(path), "--no-api", "--max-run", "1.0",
               "--lock", str(tmp_path / "lock")])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert f"rerun: writing {path}" in err
    summary = next(line for line in err.splitlines() if line.startswith("rerun: ") and
                   "samples logged" in line)
    assert "0 errors" in summary
    rows, timelines = read_rrd(path)
    assert timelines == {"robot_time"}
    # Every subsystem's state as text once, at the first sample.
    sup = texts(rows, "/robot/supervisor")
    assert {text for _, text in sup} >= {"lift: disabled", "base: disabled",
                                          "arm_left: disabled", "arm_right: disabled"}
    # The fused pose at ~10 Hz on the runtime's clock, in order (no timing asserted: the
    # machine is loaded; the feed drops samples when behind).
    base = values(rows, "/world/base", "Transform3D:translation")
    times = [t for t, _ in base]
    assert len(times) >= 3 and all(b > a for a, b in itertools.pairwise(times))
    assert base[-1][1] == [[0.0, 0.0, 0.0]]  # no base: it stands at the odometry origin
    assert texts(rows, "/robot/nav")[0][1].startswith("mode -, phase idle")


def test_the_tally_recorder_logs_poses_paths_and_the_cost_map(tmp_path: Path) -> None:
    from hil_sim.nav_demo import RRD_PERIOD_S, NavRrd, NavSim
    from hil_sim.nav_world import NavWorld
    from yor_host.config import load_config

    world = NavWorld(0)
    sim = NavSim(load_config(), world, world.route["HOME"], 0)
    said: list[str] = []
    path = tmp_path / "tally.rrd"
    sim.rrd = NavRrd(path, "test", said.append)
    try:
        sim.stack.navigator.set_goal(world.route["P1"])
        for _ in range(300):  # 3 s of simulated time
            sim.tick()
        t_end = sim.t
        truth = sim.true_pose()
        assert sim.stack.navigator.waypoints is not None  # it planned
    finally:
        assert sim.rrd.close() == str(path)
        sim.close()
    assert said == [f"rerun: writing {path}"]
    rows, _ = read_rrd(path)
    true_base = values(rows, "/world/truth/base", "Transform3D:translation")
    times = [t for t, _ in true_base]
    assert len(times) == pytest.approx(3.0 / RRD_PERIOD_S, abs=2)
    assert all(b - a == pytest.approx(RRD_PERIOD_S, abs=0.011)
               for a, b in itertools.pairwise(times))
    assert times[-1] <= t_end
    last = true_base[-1][1][0]
    assert math.hypot(last[0] - truth.x, last[1] - truth.y) < 0.05  # within 0.1 s of driving
    fused = values(rows, "/world/base", "Transform3D:translation")[-1][1][0]
    assert math.hypot(fused[0] - last[0], fused[1] - last[1]) < 0.1  # the estimate near truth
    planned = values(rows, "/world/nav/planned_path", "LineStrips3D:strips")
    assert planned and len(planned[-1][1][0]) >= 2
    goal = world.route["P1"]
    assert planned[-1][1][0][-1][:2] == [pytest.approx(goal.x, abs=1e-5),
                                         pytest.approx(goal.y, abs=1e-5)]
    cost = [r for r in rows["/map/cost"] if r.get("Image:buffer")]
    assert 1 <= len(cost) <= 4  # at most once a second, when it changed
    fmt = cost[-1]["Image:format"][0]
    assert (fmt["height"], fmt["width"]) == (128, 128)
    assert max(cost[-1]["Image:buffer"][0]) == 255  # the room's walls are lethal
    driven = values(rows, "/world/truth/driven_path", "LineStrips3D:strips")
    assert driven and len(driven[-1][1][0]) >= 2


# Slow: both emulated PiPERs in MuJoCo and the runtime's loops in this interpreter in real time
# (as tests/runtime/test_world_hold_runtime.py). The logger's side of the EE targets is in the
# default suite (test_rerun_log.py's synthetic frames).
@pytest.mark.slow
def test_supervise_feed_logs_the_arms_ee_and_the_target_it_streams_to(tmp_path: Path) -> None:
    import sys
    import time

    import numpy as np
    from yor_client.teleop.mapping import quat_down

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "runtime"))
    from runtime_rig import start_devices

    from yor_host.commands import ArmCommand, Source
    from yor_host.config import load_config
    from yor_host.runtime.robot import RobotRuntime
    from yor_host.safety.supervisor import SupervisorError
    from yor_host.viewer.feed import runtime_feed
    from yor_host.viewer.rerun_log import RerunTarget, open_recording

    home = [0.30, 0.25, -0.10]
    go = ArmCommand.task(home, list(quat_down("left")))
    devs = start_devices()
    rt = RobotRuntime(load_config(), can_buses=devs.host_buses,
                      subsystems=("arm_left", "arm_right"))
    path = tmp_path / "arms.rrd"
    try:
        with rt:
            end = time.monotonic() + 20.0
            while rt.state()["arm_left"]["ee_pose"] is None:
                assert time.monotonic() < end, "the left arm never measured"
                time.sleep(0.05)
            end = time.monotonic() + 30.0
            while True:  # the bring-up (MIT mode, motors on) takes longer on a loaded machine
                try:
                    rt.enable(bring_up_timeout_s=5.0)
                    break
                except SupervisorError:
                    assert time.monotonic() < end, "the arms never came up"
            arm = rt.wiring.arms["left"]
            end = time.monotonic() + 30.0
            while getattr(arm, "_active", None) != go:  # a teleop stream: every 50 ms
                assert time.monotonic() < end, (
                    f"the arm never took the target: {rt.state()['arm_left']['state']}, "
                    f"{rt.state()['arm_left']['latched']!r}")
                rt.submit(Source.TELEOP, "arm_left", go)
                time.sleep(0.05)
            rec, _ = open_recording(RerunTarget("save", str(path)), "arms")
            feed = runtime_feed(rec, rt)
            try:
                end = time.monotonic() + 20.0
                while feed.log.frames < 5 and time.monotonic() < end:  # ~0.5 s at 10 Hz
                    rt.submit(Source.TELEOP, "arm_left", go)
                    time.sleep(0.05)
                still = (rt.state()["arm_left"]["state"], getattr(arm, "_active", None) == go)
            finally:
                feed.stop()
    finally:
        devs.close()
    assert still == ("enabled", True), f"the arm left its target meanwhile: {still}"
    assert feed.errors == 0, feed.summary()
    rows, _ = read_rrd(path)
    target = values(rows, "/world/base/lift_top/target_left", "Transform3D:translation")
    assert target and target[-1][1] == [pytest.approx(home, abs=1e-6)]
    assert "/world/base/lift_top/target_right" not in rows or not values(
        rows, "/world/base/lift_top/target_right", "Transform3D:translation")
    ee = values(rows, "/world/base/lift_top/ee_left", "Transform3D:translation")
    assert ee and np.all(np.isfinite(ee[-1][1][0]))
    top = values(rows, "/world/base/lift_top", "Transform3D:translation")  # no lift: at 0
    assert rt.wiring.arm_model is not None
    assert top[-1][1] == [pytest.approx(rt.wiring.arm_model.lift_top_in_base_m(0.0).tolist())]
    assert len(values(rows, "/robot/arm_left/q_rad", "Scalars:scalars")[-1][1]) == 6


# Slow: a whole `yor sim` (the Pico under MicroPython, the SPARKs, both PiPERs in MuJoCo) for a few
# seconds of real time.
@pytest.mark.slow
def test_sim_rerun_writes_the_ground_truth(tmp_path: Path) -> None:
    import os
    import signal
    import subprocess
    import sys
    import time

    path = tmp_path / "sim.rrd"
    env = {**os.environ, "XDG_RUNTIME_DIR": str(tmp_path)}  # its own endpoints file
    proc = subprocess.Popen([sys.executable, "-m", "yor_host.cli", "sim", "--rerun", str(path),
                             "--no-sensors"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    try:
        assert proc.stdout is not None
        end = time.monotonic() + 120.0
        for line in proc.stdout:  # the endpoints line: every device is up
            if line.startswith("endpoints:"):
                break
            assert time.monotonic() < end
        time.sleep(2.0)
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert f"rerun: writing {path}" in err
    assert " 0 errors" in next(x for x in err.splitlines() if "samples logged" in x)
    rows, timelines = read_rrd(path)
    assert timelines == {"robot_time", "sim_time"}
    base = values(rows, "/world/truth/base", "Transform3D:translation")
    assert len(base) >= 3 and all(b[0] > a[0] for a, b in itertools.pairwise(base))
    assert base[-1][1] == [[pytest.approx(0.0, abs=0.01), pytest.approx(0.0, abs=0.01), 0.0]]
    for side in ("left", "right"):
        ee = values(rows, f"/world/truth/ee_{side}", "Transform3D:translation")[-1][1][0]
        assert 0.2 < ee[2] < 1.5  # above the floor, below the ceiling
    box = values(rows, "/world/truth/box", "Transform3D:translation")[-1][1][0]
    assert box[2] > 0.3  # on the table
    assert values(rows, "/robot/truth/lift_height_m", "Scalars:scalars")


def test_camera_images_from_an_image_topic_reach_the_recording(tmp_path: Path) -> None:
    """The camera process's image topic (a real ImagePublisher on 127.0.0.1) -> the sampler's
    ImageTopics -> camera/head as JPEG; a navigation-only runtime's state beside it."""
    import io
    import time

    import numpy as np
    from PIL import Image

    from yor_host.camera.process import ImagePublisher
    from yor_host.config import load_config
    from yor_host.runtime.endpoints import Endpoints
    from yor_host.runtime.robot import NavSetup, RobotRuntime
    from yor_host.viewer.feed import ImageTopics, RuntimeSampler
    from yor_host.viewer.rerun_log import RerunLog, RerunTarget, open_recording

    cfg = load_config()
    rt = RobotRuntime(cfg, subsystems=(), nav=NavSetup.from_config(cfg),
                      endpoints=Endpoints(None, None, {}, None))
    pub = ImagePublisher("127.0.0.1", 0)
    images = ImageTopics({"head": pub.url})
    path = tmp_path / "cam.rrd"
    rec, _ = open_recording(RerunTarget("save", str(path)), "cam")
    rlog = RerunLog(rec)
    rgb = np.zeros((48, 64, 3), dtype=np.uint8)
    rgb[:, :, 0] = 200  # red
    try:
        sampler = RuntimeSampler(rt, images)
        end = time.monotonic() + 10.0
        frame = sampler.frame()
        while "head" not in frame.images:  # a SUB joins late: publish until one arrives
            assert time.monotonic() < end, "no image arrived"
            pub.publish(rgb, 1.0, 0.0)
            time.sleep(0.02)
            frame = sampler.frame()
        rlog.log(frame)
        assert sampler.frame().images == {}  # each image once
    finally:
        rlog.close()
        images.close()
        pub.close()
        rt.stop()
    rows, _ = read_rrd(path)
    (t, blob), = values(rows, "/camera/head", "EncodedImage:blob")
    assert t == pytest.approx(frame.state["t_s"])
    got = np.asarray(Image.open(io.BytesIO(bytes(blob[0]))).convert("RGB"))
    assert got.shape == (48, 64, 3)
    assert np.abs(got.astype(int) - rgb).max() <= 8  # JPEG: nearly the same red
    assert texts(rows, "/robot/nav")  # the runtime's own state beside it


def test_the_lift_top_frame_follows_the_lift_as_the_arm_model_has_it() -> None:
    """The sampler's lift_top origin (the model's two ends, interpolated) against the arm
    model's own at each height, clamped to the travel; a runtime with both arms' buses (virtual
    CAN, nothing answering) and no loops running."""
    import can

    from yor_host.config import load_config
    from yor_host.runtime.endpoints import Endpoints
    from yor_host.runtime.robot import RobotRuntime
    from yor_host.viewer.feed import RuntimeSampler

    buses = {side: can.Bus(interface="virtual", channel=f"viewer-lift-top-{side}")
             for side in ("left", "right")}
    rt = RobotRuntime(load_config(), subsystems=("arm_left", "arm_right"), can_buses=buses,
                      endpoints=Endpoints(None, None, {}, None))
    try:
        model = rt.wiring.arm_model
        assert model is not None
        sampler = RuntimeSampler(rt)
        lo, hi = model.lift_range_m
        for h in (lo, 0.2, 0.45, hi):
            assert sampler.lift_top_in_base_m(h) == pytest.approx(
                model.lift_top_in_base_m(h).tolist(), abs=1e-9)
        assert sampler.lift_top_in_base_m(lo - 0.1) == pytest.approx(
            model.lift_top_in_base_m(lo).tolist())
        assert sampler.lift_top_in_base_m(hi + 0.1) == pytest.approx(
            model.lift_top_in_base_m(hi).tolist())
        frame = sampler.frame()  # no lift: at the bottom of its travel; no arm measured yet
        assert frame.lift_top_in_base_m == pytest.approx(model.lift_top_in_base_m(0.0).tolist())
        assert frame.state["arm_left"]["ee_pose"] is None and frame.ee_targets == {}
    finally:
        rt.stop()
        for b in buses.values():
            b.shutdown()
