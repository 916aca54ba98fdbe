"""``yor lift status|home|move|stop|clear|calibrate|step``: lift bring-up through the
supervisor, the same against the robot and the simulator."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from yor_host.cli.common import (
    EXIT_FAIL,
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
    from yor_host.hal.lift import PORT_FIX, LiftDriver, not_a_serial_port
    from yor_host.runtime.lock import refuse_while_supervised
    from yor_host.safety.session import SupervisedLift

    refuse_while_supervised(f"yor lift {args.action}")
    if args.action == "calibrate":
        return _calibrate(args)
    robot = robot_with_port(args)
    if args.set:  # yor lift step --set KEY=VALUE: try gains without editing robot.toml
        from yor_host.config import with_overrides
        robot = with_overrides(robot, dict(_setting(kv) for kv in args.set))
    cfg = robot.lift
    driver = LiftDriver(cfg)
    step = None
    session = SupervisedLift(robot, driver, RealClock())
    say = progress(not args.json)
    action = args.action
    try:
        if action in ("move", "step"):
            session.lift.check(LiftCommand.move_to(args.to))  # refuse before opening the port
        if not Path(cfg.port).exists():
            raise CliError(f"lift port {cfg.port} not found: is the Pico plugged in? "
                           "(yor doctor checks everything; yor sim starts a simulated lift)")
        if kind := not_a_serial_port(cfg.port):  # at once, not as a handshake timeout
            raise CliError(f"lift port {cfg.port} is {kind}, not a serial port: {PORT_FIX}")
        session.connect()
        if action == "stop":
            session.spin(0.2)  # disabled: the supervisor sends the lift's stop
        elif action == "clear":
            session.supervisor.reset(session.clock.now(), Source.TELEOP)  # the operator's CLI
            session.spin(0.3)
        elif action == "home":
            say("homing (the lift drives down to its bottom end)")
            session.enable()
            session.home()  # waits for this homing, also on a lift homed before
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
        elif action == "step":  # the gain-tuning step (docs/lift_tuning.md)
            from yor_host.hal.lift_calibrate import step_response

            session.enable()
            step = step_response(session, cfg, args.to)
        session.stop()
        session.spin(2 * cfg.telemetry_period_s)
        obj = status_obj(session)
        obj["ok"] = True
        obj["action"] = action
        if step is not None:
            obj["step"] = step.to_dict()
        emit(args, obj, step.line() if step is not None else status_text(obj))
        return EXIT_OK
    except YorError:  # refused, or the lift or the supervisor failed: stop it, main reports why
        session.stop()
        driver.stop(session.clock.now())
        raise
    finally:
        driver.close()


def _setting(kv: str) -> tuple[str, float | int]:
    key, sep, value = kv.partition("=")
    if not sep:
        raise CliError(f"--set {kv!r}: expected KEY=VALUE, e.g. kp_pos_per_s=3.0")
    try:
        return f"lift.{key.strip()}", int(value) if value.strip().isdigit() else float(value)
    except ValueError:
        raise CliError(f"--set {kv!r}: {value!r} is not a number") from None


def _calibrate(args: argparse.Namespace) -> int:
    """``yor lift calibrate``: counts per mm over the travel (see hal/lift_calibrate.py)."""
    import sys

    from yor_host.config import RobotConfig, default_config_path
    from yor_host.core.clock import RealClock
    from yor_host.core.resources import config_dir
    from yor_host.hal import lift_calibrate as lc
    from yor_host.hal.lift import LiftDriver
    from yor_host.safety.session import SupervisedLift

    robot = robot_with_port(args)
    if not Path(robot.lift.port).exists():
        raise CliError(f"lift port {robot.lift.port} not found: is the Pico plugged in?")
    source = Path(args.config) if args.config else default_config_path()
    out = Path(args.out) if args.out else config_dir() / "robot.toml"
    ask = sys.stdin.isatty() and not args.json

    def prompt(text: str) -> float | None:
        reply = input(text).strip() if ask else ""
        try:
            return float(reply) if reply else None
        except ValueError:
            raise CliError(f"the measured rise {reply!r} is not a number of mm") from None

    def session(r: RobotConfig) -> lc.LiftSession:
        return SupervisedLift(r, LiftDriver(r.lift), RealClock())

    progress(not args.json)("homing, then up to the top of the operating range at homing speed")
    cal = lc.calibrate(
        session, robot, source.read_text(encoding="utf-8"), str(source), out,
        lambda _top: args.measured_mm if args.measured_mm is not None else prompt(
            "rise of the carriage above the bottom end stop [mm]: "),
        lambda mm: prompt(f"rise now, expected {mm:.1f} mm [mm] (Enter: skip): "),
        args.run_counts_per_mm)
    emit(args, {"action": "calibrate", "source": str(source), **cal.to_dict()},
         "\n".join(cal.lines()))
    return EXIT_OK if cal.ok else EXIT_FAIL


def register(sub: Subparsers) -> None:
    lift = sub.add_parser("lift", help="lift bring-up: status, home, move, stop, clear, "
                                     "calibrate (counts per mm), step (gain tuning)")
    lift.add_argument("action", choices=["status", "home", "move", "stop", "clear", "calibrate",
                                         "step"])
    add_common(lift)
    lift.add_argument("--port", help="serial port (default: lift.port in robot.toml)")
    lift.add_argument("--to", type=float, metavar="METRES",
                      help="target shoulder height (move, step)")
    lift.add_argument("--measured-mm", type=float, metavar="MM", help="calibrate: the carriage's "
                      "measured rise above the bottom end stop at the top of the run")
    lift.add_argument("--run-counts-per-mm", type=float, metavar="N", help="calibrate: the "
                      "scale of the run (default: lift.encoder_counts_per_mm)")
    lift.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                      help="a [lift] key for this run only, e.g. kp_pos_per_s=3 (repeatable)")
    lift.add_argument("--out", metavar="FILE", help="calibrate: where robot.toml goes "
                                                    "(default: the configuration directory)")
    lift.set_defaults(func=cmd_lift, check_args=_check_args)


def _check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    if args.action in ("move", "step") and args.to is None:
        parser.error(f"lift {args.action} needs --to METRES")
