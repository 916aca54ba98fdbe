"""The camera process against a runtime with devices under its loops: the lift (the real
firmware core and plant, tests/runtime's real-time lift rig) gives the clouds their height from
the runtime's state stream; the base (emulated SPARKs) and its fusion give a session its anchor."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pytest
from camera_rig import ManualClock, SyntheticZed, camera_config

from yor_host.api.runtime_link import api_for
from yor_host.camera.process import CameraProcess
from yor_host.config import with_overrides
from yor_host.runtime.endpoints import Endpoints
from yor_host.runtime.robot import NavSetup, RobotRuntime

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "runtime"))
from runtime_rig import RealTimeLift


def test_clouds_on_the_lift_carry_the_height_the_runtime_reports() -> None:
    cfg = camera_config(with_overrides(camera_config(), {"nav.mapping_process": False}))
    lift = RealTimeLift(start_m=0.2).start()
    rt = RobotRuntime(cfg, subsystems=("lift",), lift_transport=lift.open,
                      endpoints=Endpoints(None, None, {}, None), nav=NavSetup.from_config(cfg))
    server = None
    proc = None
    try:
        rt.start()
        server = api_for(rt, cfg).start()
        ports = {k: int(v.rsplit(":", 1)[1]) for k, v in server.endpoints.items()}
        from yor_client.client import RobotClient

        clock = ManualClock()
        cam = SyntheticZed(cfg, clock, lift_height_m=0.8)  # the poses do not depend on it
        proc = CameraProcess(cfg, cam, lambda: RobotClient("127.0.0.1", ports=ports,
                                                           timeout_s=2.0), clock=clock)
        deadline = time.monotonic() + 20.0
        while proc.stats.clouds_sent == 0:
            assert time.monotonic() < deadline, proc.status_line()
            proc.step()
            time.sleep(0.005)
        height = proc._lift_height()
        tel = rt.wiring.lift_driver.telemetry  # the runtime's own reading of the lift
        assert tel is not None and height is not None
        assert height == pytest.approx(tel.height_m, abs=0.002)
        got, base_t_camera, _ = rt._cloud  # type: ignore[misc]
        assert np.allclose(base_t_camera, proc.mount.base_t_optical(height))
        assert base_t_camera[2, 3] == pytest.approx(height + cfg.camera.mount_z_m, abs=1e-9)
        assert got.shape[0] > 0 and np.allclose(got[:, 2], 2.0)
        # The runtime's nav loop (running) fuses the poses as they arrive.
        deadline = time.monotonic() + 10.0
        while rt.state()["nav"]["slam_poses"] < proc.stats.poses_sent // 2:
            assert time.monotonic() < deadline, rt.state()["nav"]
            time.sleep(0.02)
        assert proc.stats.poses_sent > 0 and proc.stats.refused == 0
    finally:
        if proc is not None:
            proc.close()
        if server is not None:
            server.stop()
        rt.stop()
        lift.stop()


def test_a_session_is_anchored_at_the_runtimes_fused_base_pose() -> None:
    """The runtime's base (eight emulated SPARKs on a virtual bus) and its fusion placed at F by
    SLAM poses from another sender: the camera's session starts at F, not at the map's origin."""
    import math

    import can
    from yor_client.client import RobotClient

    from hil_sim.spark import EmulatedBase, EmulatedBaseThread
    from hil_sim.swerve_plant import SwervePlant
    from yor_host.camera.frames import yaw_of

    cfg = camera_config(with_overrides(camera_config(), {"nav.mapping_process": False}),
                        mount_frame="base")
    ch = f"camera-anchor-{time.monotonic_ns()}"
    device, host = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual",
                                                                      channel=ch)
    emulated = EmulatedBaseThread(EmulatedBase(device, SwervePlant(seed=0))).start()
    rt = RobotRuntime(cfg, subsystems=("base",), can_buses={"base": host}, verify_base=False,
                      endpoints=Endpoints(None, None, {}, None), nav=NavSetup.from_config(cfg))
    server = None
    proc = None
    fx, fy, fyaw = 0.7, -0.4, 0.5
    try:
        rt.start()
        server = api_for(rt, cfg).start()
        ports = {k: int(v.rsplit(":", 1)[1]) for k, v in server.endpoints.items()}
        with RobotClient("127.0.0.1", ports=ports, timeout_s=2.0) as slam:
            deadline = time.monotonic() + 20.0
            while True:
                slam.send_slam([fx, fy, 0.0], [math.cos(fyaw / 2), 0, 0, math.sin(fyaw / 2)],
                               loop_closure=True, source="slam")
                s = slam.state(timeout_s=2.0)
                f = s.base.fused if s.base is not None else None
                if f is not None and abs(f.x_m - fx) < 0.01 and abs(f.y_m - fy) < 0.01:
                    break
                assert time.monotonic() < deadline, s.base
                time.sleep(0.02)
        clock = ManualClock()
        cam = SyntheticZed(cfg, clock, pose=lambda t: (0.0, 0.0, 0.0))  # standing still
        lines: list[str] = []
        proc = CameraProcess(cfg, cam, lambda: RobotClient("127.0.0.1", ports=ports,
                                                           timeout_s=2.0),
                             clock=clock, say=lines.append)
        deadline = time.monotonic() + 20.0
        while proc._client is None or proc._client.latest is None:  # the state stream is up
            assert time.monotonic() < deadline
            proc._runtime()
            time.sleep(0.02)
        while proc.stats.poses_sent == 0:
            assert time.monotonic() < deadline, proc.status_line()
            proc.step()
        assert any("anchored at the runtime's fused pose" in s for s in lines), lines
        first = proc._last_map_t_base
        assert first is not None
        assert first[:2, 3] == pytest.approx([fx, fy], abs=0.01)
        assert yaw_of(first) == pytest.approx(fyaw, abs=0.01)
    finally:
        if proc is not None:
            proc.close()
        if server is not None:
            server.stop()
        rt.stop()
        emulated.stop()
        for b in (device, host):
            b.shutdown()
