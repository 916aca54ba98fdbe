"""``yor firmware check|flash lift``: the lift firmware's checks, and deploying it to the Pico."""

from __future__ import annotations

import argparse

from yor_host.cli.common import (
    EXIT_FAIL,
    EXIT_OK,
    Subparsers,
    add_common,
    emit,
    lift_config,
    progress,
)


def cmd_firmware(args: argparse.Namespace) -> int:
    from yor_host import firmware_tools
    from yor_host.runtime.lock import refuse_while_supervised

    if args.action == "flash":
        refuse_while_supervised("yor firmware flash")
    say = progress(not args.json)
    if args.action == "check":
        result = firmware_tools.check(progress=say)
        obj = result.to_dict()
        obj["ok"] = result.passed
        lines = [f"firmware check of {result.firmware_dir}: "
                 f"{'passed' if result.passed else 'FAILED'} in {result.duration_s:.1f} s"]
        for c in result.checks:
            counts = ", ".join(f"{k} {v}" for k, v in c.counts.items())
            lines.append(f"  {c.name}: {'ok' if c.passed else 'FAILED'}"
                         + (f" ({counts})" if counts else ""))
            lines.extend(f"    {m}" for m in c.messages if not c.passed)
        emit(args, obj, "\n".join(lines))
        return EXIT_OK if result.passed else EXIT_FAIL
    cfg = lift_config(args)
    flashed = firmware_tools.flash(cfg.port, progress=say)  # a failure: main reports it
    obj = flashed.to_dict()
    obj["ok"] = True
    emit(args, obj, f"flashed the lift firmware to {cfg.port}")
    return EXIT_OK


def register(sub: Subparsers) -> None:
    fw = sub.add_parser("firmware", help="firmware checks and flashing")
    fw.add_argument("action", choices=["check", "flash"])
    fw.add_argument("target", nargs="?", default="lift", choices=["lift"])
    add_common(fw)
    fw.add_argument("--port", help="serial port (default: lift.port in robot.toml)")
    fw.set_defaults(func=cmd_firmware)
