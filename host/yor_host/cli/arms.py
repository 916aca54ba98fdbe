"""``yor arms park``: bring the PiPER arms up, park them on their rests and disable them."""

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
    progress,
)
from yor_host.core.errors import YorError


def cmd_arms(args: argparse.Namespace) -> int:
    from yor_host.arm.session import park_arms
    from yor_host.hal.canbus import open_bus
    from yor_host.runtime.lock import refuse_while_supervised

    refuse_while_supervised("yor arms park")
    robot = load_robot(args)
    sides = ("left", "right") if args.side == "both" else (args.side,)
    urls = {"left": args.left_bus or robot.arms.left_bus,
            "right": args.right_bus or robot.arms.right_bus}
    buses = {}
    try:
        for side in sides:
            buses[side] = open_bus(urls[side])
    except YorError as e:  # a bad URL (a ConfigError, yet exit 1) or a bus that does not open
        for b in buses.values():
            b.shutdown()
        fail(args, str(e), action=args.action)
        return EXIT_FAIL
    try:
        outcomes = park_arms(robot, buses, timeout_s=args.timeout,
                             lift_travel_m=args.lift_travel, say=progress(not args.json))
    finally:
        for b in buses.values():
            b.shutdown()
    ok = all(o.disabled for o in outcomes)
    obj = {"ok": ok, "action": args.action, "buses": {s: urls[s] for s in sides},
           "arms": [o.to_dict() for o in outcomes]}
    text = "; ".join(f"{o.side} arm " + ("parked on its rest and disabled" if o.disabled
                                          else f"NOT disabled (holding): {o.error}")
                     for o in outcomes)
    emit(args, obj, text)
    return EXIT_OK if ok else EXIT_FAIL


def register(sub: Subparsers) -> None:
    arms = sub.add_parser("arms", help="arms: park on the rests, then disable (the supported "
                                        "power-down)")
    arms.add_argument("action", choices=["park"])
    add_common(arms)
    arms.add_argument("--side", choices=["left", "right", "both"], default="both")
    arms.add_argument("--left-bus", help="CAN bus URL (default: arms.left_bus in robot.toml), "
                                         "e.g. socketcand://127.0.0.1:PORT/arm_left from yor sim")
    arms.add_argument("--right-bus", help="CAN bus URL (default: arms.right_bus in robot.toml)")
    arms.add_argument("--timeout", type=float, default=20.0, metavar="S",
                      help="time allowed to seat on the rest (default 20 s)")
    arms.add_argument("--lift-travel", type=float, default=0.0, metavar="M",
                      help="lift travel for the collision checks (default 0: the lowest)")
    arms.set_defaults(func=cmd_arms)
