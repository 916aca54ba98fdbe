"""``yor lift status|home|move|stop|clear``: lift bring-up through the supervisor, the same against
the robot and the simulator."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from yor_host.cli.common import (
    EXIT_OK,
    CliError,
    Subparsers,
    add_common,
    emit,
    progress,
    robot_with_port,
)
from yor_host.core.errors import YorError

if TYPE_CHECKING:
    from yor_host.safety.session import SupervisedLift


def status_obj(session: SupervisedLift) -> dict[str, Any]:
    """The lift's telemetry and the supervisor's view of it, as the JSON object prints it."""
    drv = session.driver
    tel = drv.telemetry
    if tel is None:
        raise CliError("no telemetry from the lift")
    sup = session.supervisor
    return {
        "port": drv.cfg.port,
        # Until homed the encoder has no zero: a height would be a guess.
        "height_m": round(tel.height_m, 5) if tel.homed else None,
        "travel_m": round(tel.travel_m, 5) if tel.homed else None,
        "velocity_mps": round(tel.velocity_mps, 5),
        "state": tel.state,
        "homed": tel.homed,
        "travel_verified": tel.travel_verified,  # (firmware helper: homing evidence)
        "faults": list(tel.faults),
        "estop_input": tel.estop_input,
        "supervisor_state": sup.state("lift").value,
        "supervisor_latched": sup.latched_reason("lift") or sup.estop.reason,
        "firmware_version": drv.firmware_version,
        "implementation": drv.implementation,
        "param_hash": f"{tel.param_hash:08x}",
        "uptime_s": round(tel.uptime_s, 3),
    }


def status_text(o: dict[str, Any]) -> str:
    """One line from :func:`status_obj`'s object."""
    faults = ", ".join(o["faults"]) or "none"
    height = f"{o['height_m']:.4f} m" if o["height_m"] is not None else "unknown (not homed)"
    return (f"lift on {o['port']}: height {height}, state {o['state']}, "
            f"homed {'yes' if o['homed'] else 'no'}, faults {faults}, firmware "
            f"{o['firmware_version']} ({o['implementation']})")


def cmd_lift(args: argparse.Namespace) -> int:
    from yor_host.commands import LiftCommand, Source
    from yor_host.core.clock import RealClock
    from yor_host.hal.lift import LiftDriver
    from yor_host.runtime.lock import refuse_while_supervised
    from yor_host.safety.session import SupervisedLift

    refuse_while_supervised(f"yor lift {args.action}")
    robot = robot_with_port(args)
    cfg = robot.lift
    driver = LiftDriver(cfg)
    session = SupervisedLift(robot, driver, RealClock())
    say = progress(not args.json)
    action = args.action
    try:
        if action == "move":
            session.lift.check(LiftCommand.move_to(args.to))  # refuse before opening the port
        if not Path(cfg.port).exists():
            raise CliError(f"lift port {cfg.port} not found: is the Pico plugged in? "
                           "(yor doctor checks everything; yor sim starts a simulated lift)")
        session.connect()
        if action == "stop":
            session.spin(0.2)  # disabled: the supervisor sends the lift's stop
        elif action == "clear":
            session.supervisor.reset(session.clock.now(), Source.TELEOP)  # the operator's CLI
            session.spin(0.3)
        elif action == "home":
            say("homing (the lift drives down to its bottom end)")
            session.enable()
            session.run(LiftCommand.home())
            timeout = cfg.travel_m / cfg.homing_speed_mps * 1.5 + 5.0
            session.wait_until(lambda: driver.telemetry is not None and driver.telemetry.homed
                               and driver.telemetry.state == "idle", timeout, "homing")
        elif action == "move":
            say(f"moving to {args.to:.3f} m")
            session.enable()
            start = session.clock.now()
            session.run(LiftCommand.move_to(args.to))
            tel = driver.telemetry
            dist = abs(args.to - tel.height_m) if tel is not None else cfg.travel_m
            # Until the travel is verified the firmware enters unexplored travel at homing speed.
            speed = (cfg.cruise_speed_mps if tel is not None and tel.travel_verified
                     else cfg.homing_speed_mps)
            timeout = dist / speed + 5.0
            session.wait_until(lambda: driver.telemetry is not None
                               and driver.telemetry.stamp_s > start
                               and session.telemetry_settled(args.to), timeout,
                               "the target height")
        session.stop()
        session.spin(2 * cfg.telemetry_period_s)
        obj = status_obj(session)
        obj["ok"] = True
        obj["action"] = action
        emit(args, obj, status_text(obj))
        return EXIT_OK
    except YorError:  # refused, or the lift or the supervisor failed: stop it, main reports why
        session.stop()
        driver.stop(session.clock.now())
        raise
    finally:
        driver.close()


def register(sub: Subparsers) -> None:
    lift = sub.add_parser("lift", help="lift bring-up: status, home, move, stop, clear")
    lift.add_argument("action", choices=["status", "home", "move", "stop", "clear"])
    add_common(lift)
    lift.add_argument("--port", help="serial port (default: lift.port in robot.toml)")
    lift.add_argument("--to", type=float, metavar="METRES", help="target shoulder height (move)")
    lift.set_defaults(func=cmd_lift, check_args=_check_args)


def _check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    if args.action == "move" and args.to is None:
        parser.error("lift move needs --to METRES")
