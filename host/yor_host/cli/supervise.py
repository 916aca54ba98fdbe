"""``yor supervise``: the robot's runtime and its network interface, until SIGINT/SIGTERM."""

from __future__ import annotations

import argparse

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
    # Another instance holding the lock is a YorError: main reports it.
    result = run_supervise(robot, lock_path=args.lock, status_every_s=args.status_every,
                           max_run_s=args.max_run, say=say, endpoints=endpoints,
                           serve_api=not args.no_api, estop_file=args.estop_file)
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
    sv.set_defaults(func=cmd_supervise, json=False)
