"""``yor swerve verify|configure``: the base's eight SPARK controllers on their CAN bus."""

from __future__ import annotations

import argparse

from yor_host.cli.common import (
    EXIT_FAIL,
    EXIT_OK,
    Subparsers,
    add_common,
    emit,
    fail,
    load_robot,
)
from yor_host.core.errors import YorError


def cmd_swerve(args: argparse.Namespace) -> int:
    from yor_host.hal import swerve_tools
    from yor_host.hal.canbus import open_bus
    from yor_host.hal.swerve_config import load_swerve_config
    from yor_host.runtime.lock import refuse_while_supervised

    if args.action == "configure":
        refuse_while_supervised("yor swerve configure")
    robot = load_robot(args)
    url = args.bus or robot.base.bus
    swerve_cfg = load_swerve_config(args.controllers)
    try:
        bus = open_bus(url)
    except YorError as e:  # a bad URL (a ConfigError, yet exit 1) or a bus that does not open
        fail(args, str(e), action=args.action)
        return EXIT_FAIL
    try:
        if args.action == "verify":
            report = swerve_tools.verify(bus, swerve_cfg, timeout_s=args.timeout)
        else:
            report = swerve_tools.configure(bus, swerve_cfg, persist=not args.no_persist,
                                            clear_faults=args.clear_faults)
    finally:
        bus.shutdown()
    obj = report.to_dict()
    obj["bus"] = url
    emit(args, obj, "\n".join(report.lines()))
    return EXIT_OK if report.ok else EXIT_FAIL


def register(sub: Subparsers) -> None:
    sw = sub.add_parser("swerve", help="the base's eight SPARK controllers: verify, configure")
    sw.add_argument("action", choices=["verify", "configure"])
    add_common(sw)
    sw.add_argument("--bus", help="CAN bus URL (default: base.bus in robot.toml), e.g. "
                                  "socketcan:can0 or socketcand://127.0.0.1:PORT/swerve")
    sw.add_argument("--controllers", metavar="FILE",
                    help="controller settings (default: firmware/swerve_can/base.toml)")
    sw.add_argument("--timeout", type=float, default=2.0, help="verify timeout (s)")
    sw.add_argument("--no-persist", action="store_true", help="configure without persisting")
    sw.add_argument("--clear-faults", action="store_true",
                    help="configure: clear the controllers' sticky faults too")
    sw.set_defaults(func=cmd_swerve)
