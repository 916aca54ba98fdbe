"""``yor supervise``: the robot's runtime and its network interface, until SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
from typing import Any

from yor_host.cli.common import EXIT_FAIL, EXIT_OK, Subparsers, progress, robot_with_port


def cmd_supervise(args: argparse.Namespace) -> int:
    from yor_host.runtime.endpoints import read_sim_endpoints
    from yor_host.supervise import run_supervise

    robot = robot_with_port(args)
    say = progress(True)
    endpoints = None
    if args.sim:
        # No running `yor sim` is a YorError naming the file it looked for: main reports it.
        endpoints = read_sim_endpoints()
        say("--sim: devices of the running `yor sim`: " + ", ".join(
            f"{k} {v}" for k, v in endpoints.to_dict().items() if v))
    # -- yor supervise --rerun (begin): the runtime's state to a Rerun viewer (yor_host.viewer) --
    rec, feeds = None, []
    if args.rerun is not None:  # without the extra: a one-line error naming its install command
        from yor_host.viewer.rerun_log import announce, open_recording

        rec, where = open_recording(args.rerun, "yor supervise", long_running=True)
        say(announce(args.rerun, where))

    def on_start(rt: Any) -> None:
        from yor_host.runtime.endpoints import read_sim_devices
        from yor_host.viewer.feed import camera_urls, runtime_feed

        feeds.append(runtime_feed(rec, rt, camera_urls(robot, read_sim_devices()
                                                        if args.sim else None)))
    # -- yor supervise --rerun (end) --
    # Another instance holding the lock is a YorError: main reports it.
    try:
        result = run_supervise(robot, lock_path=args.lock, status_every_s=args.status_every,
                               max_run_s=args.max_run, say=say, endpoints=endpoints,
                               serve_api=not args.no_api, estop_file=args.estop_file,
                               on_start=on_start if rec is not None else None)
    finally:
        for feed in feeds:  # -- yor supervise --rerun --
            feed.stop()
            say(feed.summary())
        if rec is not None and not feeds:  # refused before the runtime ran (the lock held)
            rec.disconnect()
    for name, st in result.loops.items():
        say(f"loop {name}: {st['iterations']} iterations, {st['overruns']} overruns, period "
            f"p99 {(st['period_p99_s'] or 0) * 1000:.2f} ms, max "
            f"{(st['period_max_s'] or 0) * 1000:.2f} ms")
    return EXIT_OK if result.ok else EXIT_FAIL


def register(sub: Subparsers) -> None:
    sv = sub.add_parser("supervise", help="the robot's runtime: every device under the safety "
                                          "supervisor (runs until SIGTERM)")
    sv.add_argument("--config", metavar="FILE", help="robot.toml")
    sv.add_argument("--port", help="lift serial port (default: lift.port in robot.toml)")
    sv.add_argument("--sim", action="store_true",
                    help="use the devices of the running `yor sim` (its endpoints file)")
    sv.add_argument("--lock", metavar="PATH", help="single-instance lock file "
                                                    "(default: $XDG_RUNTIME_DIR or /tmp)")
    sv.add_argument("--status-every", type=float, default=5.0, metavar="S",
                    help="status line period on stderr (default 5 s)")
    sv.add_argument("--no-api", action="store_true",
                    help="do not serve the network interface ([api] in robot.toml)")
    sv.add_argument("--estop-file", metavar="PATH",
                    help="where the e-stop latch is kept across restarts (default: "
                         "$YOR_STATE_DIR, $XDG_STATE_HOME/yor or ~/.local/state/yor, "
                         "estop_latch.json)")
    sv.add_argument("--max-run", type=float, default=None, metavar="S",
                    help="exit after S seconds (tests)")
    # -- yor supervise --rerun (begin) --
    from yor_host.viewer.rerun_log import RerunTarget, target_arg

    sv.add_argument("--rerun", nargs="?", const=RerunTarget("serve"), type=target_arg,
                    metavar="WHERE",
                    help="log the state, cost map, paths, EE targets, faults and camera images "
                         "to Rerun: serve (default: a relay on 127.0.0.1 for rerun --connect), "
                         "FILE.rrd, or a viewer's URL rerun+http://HOST:9876/relay (needs "
                         "pip install 'yor[rerun]')")
    # -- yor supervise --rerun (end) --
    sv.set_defaults(func=cmd_supervise, json=False)
