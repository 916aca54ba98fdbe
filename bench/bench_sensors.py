"""Sensor inputs on the network interface: what a depth cloud and a SLAM pose cost the robot.

    python bench/bench_sensors.py [--iterations N] [--points N] [--json]

A depth frame as the simulator's camera makes it (96 x 54 = 5184 points, float32 on the wire:
sim/hil_sim/depth_camera.py), against a RobotRuntime with navigation on the configured grid (no
devices) and its ApiServer:

- ``reference_frombuffer``: ``np.frombuffer(raw, "<f4").astype(float64)`` of the frame's bytes,
  the floor of any decoder that converts;
- ``reference_decode_arm_joints``: decoding a 6-element command, the interface's usual request;
- ``decode_cloud``: ``decode_request`` of the cloud (its header's type, then the checks: shapes,
  finiteness, the cloud's limits);
- ``handle_cloud`` / ``handle_slam``: the server's whole handling of one message, in the server's
  thread as it runs it (decode, the sensor source, the replay / stale guard, the link's checks
  and stamp, the runtime's ``feed_cloud`` / the SLAM queue) up to the Reply, without the
  sockets;
- ``round_trip_cloud`` / ``round_trip_slam``: ``RobotClient.send_cloud`` / ``send_slam`` over
  tcp://127.0.0.1 to the started server: the client's encode, both sockets, the handling and the
  reply decoded.

Median and p99 per call (bench/timing.py). The cost-map and mapping loops' work on each frame is
bench/bench_mapping.py's. A benchmark: nothing is asserted.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "bench"))

from timing import measure  # noqa: E402
from yor_client import messages as m  # noqa: E402
from yor_client.client import RobotClient  # noqa: E402

from yor_host.api.runtime_link import api_for  # noqa: E402
from yor_host.config import load_config  # noqa: E402
from yor_host.runtime.endpoints import Endpoints  # noqa: E402
from yor_host.runtime.robot import NavSetup, RobotRuntime  # noqa: E402


def _camera() -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
    t[:3, 3] = (0.2, 0.0, 1.0)
    return t


def run(iterations: int, points: int) -> dict[str, Any]:
    cfg = load_config()
    cfg = dataclasses.replace(cfg, api=dataclasses.replace(
        cfg.api, request_port=0, state_port=0, estop_port=0))
    rt = RobotRuntime(cfg, subsystems=(), endpoints=Endpoints(None, None, {}, None),
                      nav=NavSetup.from_config(cfg))
    server = api_for(rt, cfg)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1.0, 1.0, (points, 3)).astype(np.float32)
    pts[:, 2] += 2.0
    cam = _camera()
    out: dict[str, Any] = {"points": points, "iterations": iterations}
    try:
        frames = m.encode(m.DepthCloud(seq=1, stamp_s=0.0, source="camera", points_camera=pts,
                                       base_t_camera=cam))
        out["cloud_message_bytes"] = sum(len(f) for f in frames)
        raw = frames[1]
        out["reference_frombuffer"] = measure(
            lambda _i: np.frombuffer(raw, "<f4").astype(np.float64), iterations, 50)
        arm = m.encode(m.ArmJoints(seq=1, stamp_s=0.0, lease="x", arm="left", q=np.zeros(6)))
        out["reference_decode_arm_joints"] = measure(lambda _i: m.decode_request(arm),
                                                     iterations, 50)
        out["decode_cloud"] = measure(lambda _i: m.decode_request(frames), iterations, 50)

        # The server's handling, each message its own sequence number (the replay guard).
        t0 = time.monotonic()
        clouds = [m.encode(m.DepthCloud(seq=i + 1, stamp_s=t0 + i * 1e-6, source="camera",
                                        points_camera=pts, base_t_camera=cam))
                  for i in range(iterations + 50)]
        def handle_cloud(i: int) -> None:
            # Each its own connection's guard (pre-encoded stamps would grow stale in the run).
            server._ident = b"%d" % (i % 2)
            server.sensor_guards.clear()
            reply = server._handle_request(clouds[i])
            assert reply.ok, reply.message

        # Warm-up by hand (measure() would reuse the timed indices: replays).
        for i in range(50):
            handle_cloud(i)
        out["handle_cloud"] = measure(lambda i: handle_cloud(50 + i), iterations, 0)
        quat = np.array([1.0, 0.0, 0.0, 0.0])
        slams = [m.encode(m.SlamPose(seq=i + 1, stamp_s=t0 + i * 1e-6, source="slam",
                                     position_m=np.zeros(3), quat_wxyz=quat))
                 for i in range(iterations + 50)]

        def handle_slam(i: int) -> None:
            server.sensor_guards.clear()
            reply = server._handle_request(slams[i])
            assert reply.ok, reply.message
            if len(rt._slam_queue) > 200:
                rt._slam_queue.clear()  # the nav loop would have fused them

        for i in range(50):
            handle_slam(i)
        out["handle_slam"] = measure(lambda i: handle_slam(50 + i), iterations, 0)

        server.start()
        ports = {k: int(v.rsplit(":", 1)[1]) for k, v in server.endpoints.items()}
        with RobotClient("127.0.0.1", ports=ports, timeout_s=2.0) as c:
            out["round_trip_cloud"] = measure(lambda _i: c.send_cloud(pts, cam), iterations, 50)

            def slam(_i: int) -> None:
                c.send_slam((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
                if len(rt._slam_queue) > 200:
                    rt._slam_queue.clear()

            out["round_trip_slam"] = measure(slam, iterations, 50)
    finally:
        server.stop()
        rt.stop()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--iterations", type=int, default=500)
    ap.add_argument("--points", type=int, default=96 * 54)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    res = run(args.iterations, args.points)
    if args.json:
        print(json.dumps(res, indent=2))
        return
    print(f"{res['points']} points, {res['cloud_message_bytes']} bytes per cloud message")
    for k, v in res.items():
        if isinstance(v, dict):
            print(f"{k:30s} median {v['median_us']:8.1f} us  p99 {v['p99_us']:8.1f} us")


if __name__ == "__main__":
    main()
