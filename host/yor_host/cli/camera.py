"""``yor camera``: the ZED 2i's pose, depth clouds and images onto the network interface
(yor_host.camera), until SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
import signal
from typing import Any

from yor_host.cli.common import EXIT_OK, Subparsers, emit, load_robot, progress


def cmd_camera(args: argparse.Namespace) -> int:
    from yor_host.camera.process import CameraProcess, ImagePublisher, client_factory
    from yor_host.camera.zed import ZedCamera, load_sdk

    robot = load_robot(args)
    say = progress(True)
    load_sdk()  # no SDK: one line naming its install (ZedSdkMissingError), before anything binds
    connect = client_factory(robot)
    c = robot.camera
    images = ImagePublisher(c.image_bind, c.image_port) if c.image_rate_hz > 0 else None
    if images is not None:
        say(f"camera: images ({c.image_width_px}x{c.image_height_px} RGB, {c.image_rate_hz:g} "
            f"Hz) on {images.url}, topic 'image'")
    say(f"camera: pose {c.pose_rate_hz:g} Hz, clouds {c.cloud_rate_hz:g} Hz to the runtime "
        f"([api] port {robot.api.request_port}) as sensor source {c.source!r}")
    proc = CameraProcess(robot, ZedCamera(c, serial=args.serial), connect, images=images,
                         say=say)
    stop = {"now": False}

    def on_signal(_sig: int, _frame: Any) -> None:
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    deadline = None if args.max_run is None else proc.clock() + args.max_run
    try:
        proc.run(lambda: stop["now"] or (deadline is not None and proc.clock() >= deadline),
                 status_every_s=args.status_every)
    except KeyboardInterrupt:
        pass
    obj = {"ok": True, **proc.status()}
    emit(args, obj, proc.status_line())
    return EXIT_OK


def register(sub: Subparsers) -> None:
    cp = sub.add_parser("camera", help="the ZED 2i's SLAM pose, depth clouds and images to the "
                                       "running `yor supervise` (runs until SIGTERM)")
    cp.add_argument("--config", metavar="FILE", help="robot.toml")
    cp.add_argument("--json", action="store_true", help="the final status as one JSON object")
    cp.add_argument("--serial", type=int, default=None, metavar="N",
                    help="open the ZED with this serial number (default: the first found)")
    cp.add_argument("--status-every", type=float, default=10.0, metavar="S",
                    help="status line period on stderr (default 10 s; 0 = none)")
    cp.add_argument("--max-run", type=float, default=None, metavar="S",
                    help="exit after S seconds (tests)")
    cp.set_defaults(func=cmd_camera)
