"""What every ``yor`` command shares: exit statuses, the ``--json``/``--config`` options, one JSON
object on stdout, progress and errors on stderr.

Command modules (the robot's in this package, the simulator's in ``hil_sim.cli``) build on these
so that every command reports the same way.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from dataclasses import replace
from typing import Any, TypeAlias

from yor_host.config import LiftConfig, RobotConfig, load_config
from yor_host.core.errors import YorError

EXIT_OK = 0
EXIT_FAIL = 1
EXIT_USAGE = 2

#: What ``add_subparsers()`` returns: a command module's ``register`` adds its commands to it.
Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"


class CliError(YorError):
    """A failure to report as one line (and in the JSON object) with a non-zero exit."""


def progress(enabled: bool) -> Callable[[str], None]:
    """A ``say(text)`` that prints progress to stderr when ``enabled`` (off under ``--json``)."""

    def say(text: str) -> None:
        if enabled:
            print(text, file=sys.stderr, flush=True)

    return say


def emit(args: argparse.Namespace, obj: dict[str, Any], text: str) -> None:
    """The command's result: ``obj`` as one JSON object under ``--json``, else ``text``."""
    if args.json:
        print(json.dumps(obj, sort_keys=True))
    else:
        print(text)


def fail(args: argparse.Namespace, message: str, **extra: Any) -> None:
    """Report a failure: ``{"ok": false, "error": ...}`` on stdout under ``--json``, and one
    ``yor: error:`` line on stderr."""
    if getattr(args, "json", False):
        print(json.dumps({"ok": False, "error": message, **extra}, sort_keys=True))
    print(f"yor: error: {message}", file=sys.stderr)


def load_robot(args: argparse.Namespace) -> RobotConfig:
    """The robot's configuration from ``--config`` (else the default lookup)."""
    return load_config(args.config)


def robot_with_port(args: argparse.Namespace) -> RobotConfig:
    """The configuration with the lift's port replaced by ``--port`` when given."""
    robot = load_robot(args)
    if getattr(args, "port", None):
        robot = replace(robot, lift=replace(robot.lift, port=args.port))
    return robot


def lift_config(args: argparse.Namespace) -> LiftConfig:
    """The lift's configuration with ``--port`` applied."""
    return robot_with_port(args).lift


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {n}")
    return n


def add_common(sp: argparse.ArgumentParser) -> None:
    """The options most commands take: ``--json`` and ``--config FILE``."""
    sp.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    sp.add_argument("--config", metavar="FILE", help="robot.toml (default: $YOR_CONFIG or "
                                                       "the shipped config/robot.toml)")
