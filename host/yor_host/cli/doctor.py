"""``yor doctor``: the pre-flight check, one line per problem with its fix."""

from __future__ import annotations

import argparse

from yor_host.cli.common import EXIT_FAIL, EXIT_OK, Subparsers, add_common, emit, robot_with_port


def cmd_doctor(args: argparse.Namespace) -> int:
    from yor_host.doctor import run_doctor

    report = run_doctor(robot_with_port(args))
    emit(args, report.to_dict(), report.text())
    return EXIT_OK if report.ok else EXIT_FAIL


def register(sub: Subparsers) -> None:
    doc = sub.add_parser("doctor", help="pre-flight check: devices, firmware, faults, feedback")
    add_common(doc)
    doc.add_argument("--port", help="lift serial port (default: lift.port in robot.toml)")
    doc.set_defaults(func=cmd_doctor)
