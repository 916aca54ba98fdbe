"""``yor doctor``: the pre-flight check of every configured device, one line per check, one line
per problem with its fix; read-only."""

from __future__ import annotations

import argparse
from dataclasses import replace

from yor_host.cli.common import (
    EXIT_FAIL,
    EXIT_OK,
    EXIT_USAGE,
    Subparsers,
    add_common,
    emit,
    fail,
    robot_with_port,
)
from yor_host.config import RobotConfig


def _with_overrides(robot: RobotConfig, args: argparse.Namespace) -> RobotConfig:
    base = replace(robot.base, bus=args.bus) if args.bus else robot.base
    arms = robot.arms
    if args.left_bus:
        arms = replace(arms, left_bus=args.left_bus)
    if args.right_bus:
        arms = replace(arms, right_bus=args.right_bus)
    if args.gripper_port:
        arms = replace(arms, gripper_port=args.gripper_port)
    return replace(robot, base=base, arms=arms)


def cmd_doctor(args: argparse.Namespace) -> int:
    from yor_host.doctor import DEVICES, run_doctor, select_devices
    from yor_host.hal.swerve_config import load_swerve_config

    try:
        devices = select_devices(args.only.split(",")) if args.only else DEVICES
    except ValueError as e:
        fail(args, f"--only: {e}")
        return EXIT_USAGE
    robot = robot_with_port(args)
    skipped: dict[str, str] = {}
    if args.sim:
        from yor_host.runtime.endpoints import read_sim_endpoints

        # No running `yor sim` is a YorError naming the file it looked for: main reports it.
        endpoints = read_sim_endpoints()
        robot = endpoints.applied_to(robot)
        present = {"lift": endpoints.lift_port, "base": endpoints.base_bus,
                   "arm_left": endpoints.arm_buses.get("left"),
                   "arm_right": endpoints.arm_buses.get("right"),
                   "grippers": endpoints.gripper_port}
        skipped = {d: "not in the running yor sim" for d in devices if not present[d]}
        devices = tuple(d for d in devices if present[d])
    robot = _with_overrides(robot, args)
    swerve_cfg = load_swerve_config(args.controllers) if args.controllers else None
    report = run_doctor(robot, timeout_s=args.timeout, only=devices, swerve_cfg=swerve_cfg,
                        lock_path=args.lock, unavailable=skipped)
    emit(args, report.to_dict(), report.text())
    return EXIT_OK if report.ok else EXIT_FAIL


def register(sub: Subparsers) -> None:
    doc = sub.add_parser("doctor", help="pre-flight check of every device (lift, base, arms, "
                                        "grippers): firmware, IDs, faults, feedback; read-only")
    add_common(doc)
    doc.add_argument("--only", metavar="DEVICES",
                     help="comma-separated: lift, base, arms (arm_left, arm_right), grippers "
                          "(default: all)")
    doc.add_argument("--sim", action="store_true",
                     help="check the devices of the running `yor sim` (its endpoints file)")
    doc.add_argument("--port", help="lift serial port (default: lift.port in robot.toml)")
    doc.add_argument("--bus", help="base CAN bus URL (default: base.bus), e.g. socketcan:swerve "
                                   "or socketcand://127.0.0.1:PORT/swerve")
    doc.add_argument("--left-bus", help="left arm CAN bus URL (default: arms.left_bus)")
    doc.add_argument("--right-bus", help="right arm CAN bus URL (default: arms.right_bus)")
    doc.add_argument("--gripper-port", help="the grippers' U2D2 (default: arms.gripper_port)")
    doc.add_argument("--controllers", metavar="FILE",
                     help="the base's controller settings (default: firmware/swerve_can/base.toml)")
    doc.add_argument("--timeout", type=float, default=None, metavar="S",
                     help="bound per device (default: the lift's handshake timeout + 2 s; "
                          "the base's verify 5 s)")
    doc.add_argument("--lock", metavar="PATH", help="yor supervise's lock file (default: "
                                                    "$XDG_RUNTIME_DIR or /tmp)")
    doc.set_defaults(func=cmd_doctor)
