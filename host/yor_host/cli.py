"""The ``yor`` command: bring-up tools, the simulator, demos and firmware checks.

Every ``--json`` prints exactly one JSON object on stdout; progress and logs go to stderr. The exit
status is non-zero whenever the command did not do what was asked.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from yor_host import __version__
from yor_host.config import ConfigError, LiftConfig, RobotConfig, load_config

EXIT_OK = 0
EXIT_FAIL = 1
EXIT_USAGE = 2


class CliError(Exception):
    """A failure to report as one line (and in the JSON object) with a non-zero exit."""


def _progress(enabled: bool) -> Callable[[str], None]:
    def say(text: str) -> None:
        if enabled:
            print(text, file=sys.stderr, flush=True)

    return say


def _emit(args: argparse.Namespace, obj: dict[str, Any], text: str) -> None:
    if args.json:
        print(json.dumps(obj, sort_keys=True))
    else:
        print(text)


def _load(args: argparse.Namespace) -> RobotConfig:
    return load_config(args.config)


def _lift_cfg(args: argparse.Namespace) -> LiftConfig:
    from dataclasses import replace

    cfg = _load(args).lift
    if getattr(args, "port", None):
        cfg = replace(cfg, port=args.port)
    return cfg



# -- yor demo lift -----------------------------------------------------------------------------
def cmd_demo_lift(args: argparse.Namespace) -> int:
    from hil_sim.lift_demo import run_lift_demo

    robot = _load(args)
    cfg = robot.lift
    seeds = list(range(args.seed, args.seed + args.seeds))
    say = _progress(not args.json)
    runs = []
    for seed in seeds:
        runs.append(run_lift_demo(robot, seed=seed, progress=say))
    ok = all(r.ok for r in runs)
    obj = {
        "ok": ok,
        "encoder_resolution_mm": runs[0].encoder_resolution_mm,
        "speed_cap_mm_s": cfg.speed_max_mm_s,
        "runs": [
            {
                "seed": r.seed,
                "ok": r.ok,
                "homing_time_s": round(r.homing_time_s, 3),
                "max_speed_mm_s": round(r.max_speed_mm_s, 3),
                "soft_limit_violations": r.soft_limit_violations,
                "targets": [
                    {
                        "target_height_m": t.target_height_m,
                        "final_error_mm": round(t.final_error_mm, 3),
                        "overshoot_mm": round(t.overshoot_mm, 3),
                        "max_speed_mm_s": round(t.max_speed_mm_s, 3),
                        "settle_time_s": round(t.settle_time_s, 3),
                        "reached": t.reached,
                    }
                    for t in r.targets
                ],
            }
            for r in runs
        ],
    }
    res = runs[0].encoder_resolution_mm
    lines = [f"lift demo ({len(runs)} seed(s), encoder {res:.3f} mm/count)"]
    for r in runs:
        worst = max(abs(t.final_error_mm) for t in r.targets)
        lines.append(f"  seed {r.seed}: worst final error {worst:.2f} mm, max speed "
                     f"{r.max_speed_mm_s:.1f} mm/s (cap {cfg.speed_max_mm_s:.0f}), soft-limit "
                     f"violations {r.soft_limit_violations}: {'ok' if r.ok else 'FAILED'}")
    _emit(args, obj, "\n".join(lines))
    return EXIT_OK if ok else EXIT_FAIL


def cmd_demo_base(args: argparse.Namespace) -> int:
    from hil_sim.base_demo import run_base_demo

    robot = _load(args)
    r = run_base_demo(robot, seed=args.seed, progress=_progress(not args.json))
    obj = {
        "ok": r.ok, "seed": r.seed, "duration_s": round(r.duration_s, 3),
        "path": "1 m square at heading 0, then one spin in place",
        "odometry_final_error_mm": round(r.final_position_error_mm, 3),
        "odometry_final_yaw_error_rad": round(r.final_yaw_error_rad, 5),
        "odometry_max_error_mm": round(r.max_position_error_mm, 3),
        "max_commanded_speed_mps": round(r.max_commanded_speed_mps, 4),
        "speed_cap_mps": r.cap_mps, "max_true_speed_mps": round(r.max_true_speed_mps, 4),
        "can_bus_load": round(r.bus_load, 4), "can_frames_per_s": round(r.frames_per_s, 1),
        "completed": r.completed,
    }
    text = (f"base demo (seed {r.seed}): {'completed' if r.completed else 'NOT completed'} in "
            f"{r.duration_s:.1f} s; odometry error {r.final_position_error_mm:.1f} mm / "
            f"{r.final_yaw_error_rad:.4f} rad at the end (max {r.max_position_error_mm:.1f} mm); "
            f"max commanded {r.max_commanded_speed_mps:.3f} m/s (cap {r.cap_mps:.2f}); CAN bus "
            f"load {r.bus_load * 100:.1f} % of 1 Mbit/s: {'ok' if r.ok else 'FAILED'}")
    _emit(args, obj, text)
    return EXIT_OK if r.ok else EXIT_FAIL


def cmd_demo_tally(args: argparse.Namespace) -> int:
    from hil_sim.nav_demo import run_tally

    r = run_tally(_load(args), loops=args.loops, seed=args.seed, png=args.png,
                  progress=_progress(not args.json))
    errs = ", ".join(f"{lp.return_error_mm:.1f}" for lp in r.loops)
    text = (f"tally demo (seed {r.seed}, {len(r.loops)} loops): return error per loop [mm] "
            f"{errs}; max {r.max_return_error_mm:.1f} mm (returns within "
            f"{r.return_spread_mm:.1f} mm of their centroid), max yaw error "
            f"{max(lp.yaw_error_rad for lp in r.loops):.4f} rad; min clearance "
            f"{r.min_clearance_m:.3f} m ({r.min_clearance_obstacle}); max commanded "
            f"{r.max_commanded_speed_mps:.3f} m/s (cap {r.speed_cap_mps:.2f})"
            + (f"; picture {r.png}" if r.png else "") + f": {'ok' if r.ok else 'FAILED'}")
    _emit(args, json.loads(r.to_json()), text)
    return EXIT_OK if r.ok else EXIT_FAIL


def cmd_demo_avoid(args: argparse.Namespace) -> int:
    from hil_sim.nav_demo import run_avoid

    r = run_avoid(_load(args), seed=args.seed, png=args.png, progress=_progress(not args.json))
    lat = r.max_replan_latency_s
    text = (f"avoid demo (seed {r.seed}): goal {'reached' if r.reached_goal else 'NOT reached'}"
            f" in {r.duration_s:.1f} s; {len(r.replan_latencies_s)} replans on a blocked path, "
            f"obstacle-to-new-path latency max "
            f"{'-' if lat is None else f'{lat * 1000:.1f} ms'}; min clearance "
            f"{r.min_clearance_m:.3f} m ({r.min_clearance_obstacle}), to the walker "
            f"{r.min_walker_clearance_m:.3f} m; {'COLLISION' if r.collided else 'no collision'}"
            + (f"; picture {r.png}" if r.png else "") + f": {'ok' if r.ok else 'FAILED'}")
    _emit(args, json.loads(r.to_json()), text)
    return EXIT_OK if r.ok else EXIT_FAIL


def cmd_map(args: argparse.Namespace) -> int:
    from hil_sim.nav_demo import run_map

    r = run_map(_load(args), png=args.out, seed=args.seed, progress=_progress(not args.json))
    text = (f"map (seed {r.seed}): {r.voxels} voxels, {100 * r.observed_fraction:.0f} % of the "
            f"grid observed; {sum(leg['path_found'] for leg in r.legs)}/{len(r.legs)} tally "
            f"legs planned; picture {r.png}")
    _emit(args, json.loads(r.to_json()), text)
    return EXIT_OK if r.ok else EXIT_FAIL


def cmd_demo_arms(args: argparse.Namespace) -> int:
    from hil_sim.arms_demo import run_arms_demo
    from hil_sim.grip_demo import run_grip

    say = _progress(not args.json)
    r = run_arms_demo(_load(args), progress=say)
    say("bimanual grip: both grippers pinch the box's walls and the arms raise it")
    g = run_grip(progress=say)
    obj = {
        "ok": r.ok,
        "targets": [{"arm": t.arm, "ee_position_error_mm": round(t.pos_error_mm, 3),
                     "ee_orientation_error_deg": round(t.rot_error_deg, 3),
                     "joint_limit_margin_min_rad": round(t.min_limit_margin_rad, 4),
                     "peak_joint_speed_radps": round(t.peak_joint_speed_radps, 3),
                     "reached": t.reached} for t in r.targets],
        "joint_speed_limit_radps": r.joint_speed_limit_radps,
        "unreachable_target_refused": r.unreachable_refused,
        "unreachable_target_error": r.unreachable_message,
        "push_peak_deviation_mm": round(r.push_peak_deviation_mm, 2),
        "push_return_error_mm": round(r.push_return_error_mm, 3),
        "joint_limits_exceeded": r.limits_exceeded,
        "grip_succeeded": g.ok,
        "grip_both_jaws_in_contact": g.both_in_contact,
        "box_raised_mm": round(g.box_height_gain_m * 1000.0, 2),
        "box_held_s": round(g.held_s, 3),
        "box_slip_mm": round(g.slip_m * 1000.0, 2),
        "disable_refused_before_park": r.disable_refused_unparked,
        "parks": [{"arm": p.arm, "seated": p.seated, "park_time_s": round(p.park_time_s, 3),
                   "disabled": p.disabled, "ee_drift_after_disable_mm": round(p.ee_drift_mm, 3),
                   "watched_s": p.watch_s} for p in r.parks],
    }
    obj["ok"] = r.ok and g.ok
    worst = max(t.pos_error_mm for t in r.targets)
    worst_rot = max(t.rot_error_deg for t in r.targets)
    text = (f"arms demo: {len(r.targets)} targets, worst EE error {worst:.2f} mm / "
            f"{worst_rot:.2f} deg; unreachable target refused: "
            f"{'yes' if r.unreachable_refused else 'NO'}; push yielded "
            f"{r.push_peak_deviation_mm:.1f} mm and returned to {r.push_return_error_mm:.2f} mm; "
            f"box raised {g.box_height_gain_m * 1000:.1f} mm by both grippers and held "
            f"{g.held_s:.1f} s (slip {g.slip_m * 1000:.1f} mm); parked and disabled: "
            + ", ".join(f"{p.arm} EE moved {p.ee_drift_mm:.2f} mm in {p.watch_s:.0f} s"
                        if p.disabled else f"{p.arm} NOT disabled" for p in r.parks)
            + f": {'ok' if obj['ok'] else 'FAILED'}")
    _emit(args, obj, text)
    return EXIT_OK if obj["ok"] else EXIT_FAIL


# -- yor arms park -----------------------------------------------------------------------------
def cmd_arms(args: argparse.Namespace) -> int:
    from yor_host.arm.session import park_arms
    from yor_host.hal.canbus import BusOpenError, BusUrlError, open_bus

    robot = _load(args)
    sides = ("left", "right") if args.side == "both" else (args.side,)
    urls = {"left": args.left_bus or robot.arms.left_bus,
            "right": args.right_bus or robot.arms.right_bus}
    buses = {}
    try:
        for side in sides:
            buses[side] = open_bus(urls[side])
    except (BusUrlError, BusOpenError) as e:
        for b in buses.values():
            b.shutdown()
        _fail(args, str(e), action=args.action)
        return EXIT_FAIL
    try:
        outcomes = park_arms(robot.arms, buses, timeout_s=args.timeout,
                             lift_travel_m=args.lift_travel, say=_progress(not args.json))
    finally:
        for b in buses.values():
            b.shutdown()
    ok = all(o.disabled for o in outcomes)
    obj = {"ok": ok, "action": args.action, "buses": {s: urls[s] for s in sides},
           "arms": [o.to_dict() for o in outcomes]}
    text = "; ".join(f"{o.side} arm " + ("parked on its rest and disabled" if o.disabled
                                          else f"NOT disabled (holding): {o.error}")
                     for o in outcomes)
    _emit(args, obj, text)
    return EXIT_OK if ok else EXIT_FAIL


# -- yor lift ... ------------------------------------------------------------------------------
def _lift_status_obj(session: Any) -> dict[str, Any]:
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
        "faults": list(tel.faults),
        "estop_input": tel.estop_input,
        "supervisor_state": sup.state("lift").value,
        "supervisor_latched": sup.latched_reason("lift") or sup.estop.reason,
        "firmware_version": drv.firmware_version,
        "implementation": drv.implementation,
        "param_hash": f"{tel.param_hash:08x}",
        "uptime_s": round(tel.uptime_s, 3),
    }


def _status_text(o: dict[str, Any]) -> str:
    faults = ", ".join(o["faults"]) or "none"
    height = f"{o['height_m']:.4f} m" if o["height_m"] is not None else "unknown (not homed)"
    return (f"lift on {o['port']}: height {height}, state {o['state']}, "
            f"homed {'yes' if o['homed'] else 'no'}, faults {faults}, firmware "
            f"{o['firmware_version']} ({o['implementation']})")


def cmd_lift(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from yor_host.core.clock import RealClock
    from yor_host.hal.lift import LiftDriver, LiftError
    from yor_host.safety.lift import LiftCommand
    from yor_host.safety.session import SupervisedLift
    from yor_host.safety.supervisor import CommandError, SupervisorError

    robot = _load(args)
    if args.port:
        robot = replace(robot, lift=replace(robot.lift, port=args.port))
    cfg = robot.lift
    driver = LiftDriver(cfg)
    session = SupervisedLift(robot, driver, RealClock())
    say = _progress(not args.json)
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
            session.supervisor.reset(session.clock.now())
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
            timeout = dist / cfg.cruise_speed_mps + 5.0
            session.wait_until(lambda: driver.telemetry is not None
                               and driver.telemetry.stamp_s > start
                               and session.telemetry_settled(args.to), timeout,
                               "the target height")
        session.stop()
        session.spin(2 * cfg.telemetry_period_s)
        obj = _lift_status_obj(session)
        obj["ok"] = True
        obj["action"] = action
        _emit(args, obj, _status_text(obj))
        return EXIT_OK
    except (CommandError, SupervisorError, LiftError, CliError) as e:
        session.stop()
        driver.stop(session.clock.now())
        _fail(args, str(e), action=action)
        return EXIT_FAIL
    finally:
        driver.close()


# -- yor swerve ... ----------------------------------------------------------------------------
def cmd_swerve(args: argparse.Namespace) -> int:
    from yor_host.hal import swerve_tools
    from yor_host.hal.canbus import BusOpenError, BusUrlError, open_bus
    from yor_host.hal.swerve_config import load_swerve_config

    robot = _load(args)
    url = args.bus or robot.base.bus
    swerve_cfg = load_swerve_config(args.controllers)
    try:
        bus = open_bus(url)
    except (BusUrlError, BusOpenError) as e:
        _fail(args, str(e), action=args.action)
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
    _emit(args, obj, "\n".join(report.lines()))
    return EXIT_OK if report.ok else EXIT_FAIL


# -- yor sim -----------------------------------------------------------------------------------
def cmd_sim(args: argparse.Namespace) -> int:
    import can

    from hil_sim.dynamixel_emulator import EmulatedDynamixelBus
    from hil_sim.pico import EmulatedPico
    from hil_sim.piper_emulator import EmulatedArms, EmulatedArmsThread
    from hil_sim.socketcand import SocketcandServer
    from hil_sim.spark_emulator import EmulatedBase, EmulatedBaseThread
    from hil_sim.swerve_plant import SwervePlant
    from yor_host.hal.swerve_config import load_swerve_config

    firmware = Path(__file__).resolve().parent.parent.parent / "firmware" / "pico_lift"
    if not (firmware / "main.py").exists():
        import yor_firmware  # type: ignore[import-not-found]

        firmware = Path(yor_firmware.__file__).resolve().parent / "pico_lift"
    env = {"YOR_SIM_SEED": str(args.seed)}
    stop = {"now": False}

    def on_signal(_sig: int, _frame: object) -> None:
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    def pair(name: str) -> tuple[can.BusABC, can.BusABC]:
        ch = f"yor-sim-{name}-{os.getpid()}"
        return (can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch))

    buses = {name: pair(name) for name in ("swerve", "arm_left", "arm_right")}
    swerve_cfg = load_swerve_config()
    base = EmulatedBase(buses["swerve"][0], SwervePlant(seed=args.seed), swerve_cfg)
    arms = EmulatedArms(buses["arm_left"][0], buses["arm_right"][0])
    pico = EmulatedPico(env=env)
    pico.install_firmware(firmware)
    served = {name: b[1] for name, b in buses.items()}
    with pico, SocketcandServer(buses=served) as server, EmulatedBaseThread(base), \
            EmulatedArmsThread(arms), \
            EmulatedDynamixelBus({1: "XM430-W350", 2: "XM430-W350"}) as grippers:
        url = server.url("swerve")
        devices = {
            "lift": {"kind": "serial", "endpoint": pico.port,
                     "emulates": "Raspberry Pi Pico running firmware/pico_lift/main.py under "
                                 "the MicroPython unix port"},
            "base": {"kind": "can", "endpoint": url,
                     "emulates": "8 SPARK MAX/Flex controllers (firmware/swerve_can/base.toml) "
                                 "moving the swerve base plant; --bus accepts this URL"},
            "arm_left": {"kind": "can", "endpoint": server.url("arm_left"),
                         "emulates": "AgileX PiPER (left) in YOR's MuJoCo world"},
            "arm_right": {"kind": "can", "endpoint": server.url("arm_right"),
                          "emulates": "AgileX PiPER (right) in YOR's MuJoCo world"},
            "grippers": {"kind": "serial", "endpoint": grippers.port,
                         "emulates": "U2D2 with two XM430-W350 Dynamixels (IDs 1 left, 2 right)"},
        }
        if args.json:
            print(json.dumps({"devices": devices, "log": str(pico.log_path)}), flush=True)
        else:
            print(f"lift: {pico.port}  (yor lift status --port {pico.port})", flush=True)
            print(f"base: {url}  (yor swerve verify --bus {url})", flush=True)
            for name in ("arm_left", "arm_right", "grippers"):
                print(f"{name}: {devices[name]['endpoint']}", flush=True)
            print(f"log:  {pico.log_path}; Ctrl-C to stop", flush=True)
        try:
            while not stop["now"]:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
    for b in (bb for p in buses.values() for bb in p):
        b.shutdown()
    return EXIT_OK


# -- yor firmware ... --------------------------------------------------------------------------
def cmd_firmware(args: argparse.Namespace) -> int:
    from yor_host import firmware_tools

    say = _progress(not args.json)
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
        _emit(args, obj, "\n".join(lines))
        return EXIT_OK if result.passed else EXIT_FAIL
    cfg = _lift_cfg(args)
    try:
        flashed = firmware_tools.flash(cfg.port, progress=say)
    except firmware_tools.FirmwareToolError as e:
        _fail(args, str(e), action="flash")
        return EXIT_FAIL
    obj = flashed.to_dict()
    obj["ok"] = True
    _emit(args, obj, f"flashed the lift firmware to {cfg.port}")
    return EXIT_OK


# -- yor doctor / supervise / faults -----------------------------------------------------------
def _robot_with_port(args: argparse.Namespace) -> RobotConfig:
    from dataclasses import replace

    robot = _load(args)
    if getattr(args, "port", None):
        robot = replace(robot, lift=replace(robot.lift, port=args.port))
    return robot


def cmd_doctor(args: argparse.Namespace) -> int:
    from yor_host.doctor import run_doctor

    report = run_doctor(_robot_with_port(args))
    _emit(args, report.to_dict(), report.text())
    return EXIT_OK if report.ok else EXIT_FAIL


def cmd_supervise(args: argparse.Namespace) -> int:
    from yor_host.runtime.lock import LockHeldError
    from yor_host.supervise import run_supervise

    robot = _robot_with_port(args)
    say = _progress(True)
    try:
        result = run_supervise(robot, lock_path=args.lock, status_every_s=args.status_every,
                               max_run_s=args.max_run, say=say)
    except LockHeldError as e:
        _fail(args, str(e))
        return EXIT_FAIL
    for name, st in result.loops.items():
        say(f"loop {name}: {st['iterations']} iterations, {st['overruns']} overruns, period "
            f"p99 {(st['period_p99_s'] or 0) * 1000:.2f} ms, max "
            f"{(st['period_max_s'] or 0) * 1000:.2f} ms")
    return EXIT_OK if result.ok else EXIT_FAIL


def cmd_faults(args: argparse.Namespace) -> int:
    from hil_sim.fault_matrix import run_matrix, run_soak
    from hil_sim.fault_matrix_arms import run_arms_matrix
    from hil_sim.fault_matrix_base import run_base_matrix

    robot = _load(args)
    say = _progress(not args.json)
    if not args.verbose:  # hundreds of deliberate transitions: the table says what matters
        logging.getLogger("yor_host.safety").setLevel(logging.ERROR)
    if args.soak:
        r = run_soak(robot, sim_s=args.soak_seconds, seed=args.seed, progress=say)
        obj = {"ok": r.ok, "simulated_s": r.sim_s, "control_steps": r.ticks,
               "commands": r.commands, "refused_commands": r.refused,
               "faults_injected": r.faults_injected, "estops": r.estops, "resets": r.resets,
               "unsafe_frames": len(r.unsafe), "unsafe_examples": r.unsafe[:5],
               "peak_memory_mb": round(r.peak_memory_mb, 2),
               "memory_growth_mb": round(r.memory_growth_mb, 2), "crashed": r.crashed}
        text = (f"soak: {r.sim_s:.0f} s simulated, {r.ticks} control steps, {r.commands} "
                f"commands ({r.refused} refused), {r.faults_injected} faults, {r.resets} resets; "
                f"unsafe frames {len(r.unsafe)}, peak memory {r.peak_memory_mb:.1f} MB, growth "
                f"{r.memory_growth_mb:.2f} MB{', CRASHED: ' + r.crashed if r.crashed else ''}: "
                f"{'ok' if r.ok else 'FAILED'}")
        _emit(args, obj, text)
        return EXIT_OK if r.ok else EXIT_FAIL
    rows = run_matrix(robot, trials=args.trials, seed=args.seed, progress=say)
    rows += run_base_matrix(robot, trials=args.trials, seed=args.seed, progress=say)
    rows += run_arms_matrix(robot, trials=args.trials, seed=args.seed, progress=say)
    dicts = [r.to_dict() for r in rows]
    ok = all(r.ok for r in rows)

    def f(v: object) -> str:
        return "-" if v is None else f"{v:g}" if isinstance(v, float) else str(v)

    head = (f"{'fault':<26} {'subsystem':<9} {'detect p50/max ms':>18} {'motor off max':>13} "
            f"{'stop p50/max ms':>16} {'recovered':>9} {'latched':>7} {'unsafe':>6}")
    lines = [head, "-" * len(head)]
    for d in dicts:
        lines.append(
            f"{d['fault']:<26} {d['subsystem']:<9} "
            f"{f(d['detection_p50_ms']) + '/' + f(d['detection_max_ms']):>18} "
            f"{f(d['motor_off_max_ms']):>13} "
            f"{f(d['stop_p50_ms']) + '/' + f(d['stop_max_ms']):>16} "
            f"{'yes' if d['recovered'] else 'NO':>9} {'yes' if d['latched'] else 'no':>7} "
            f"{d['unsafe_frames']:>6}")
    lines.append(f"{len(rows)} faults x {args.trials} trials: {'all ok' if ok else 'FAILURES'}")
    _emit(args, {"ok": ok, "trials_per_fault": args.trials, "faults": dicts}, "\n".join(lines))
    return EXIT_OK if ok else EXIT_FAIL


def _fail(args: argparse.Namespace, message: str, **extra: Any) -> None:
    if getattr(args, "json", False):
        print(json.dumps({"ok": False, "error": message, **extra}, sort_keys=True))
    print(f"yor: error: {message}", file=sys.stderr)


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {n}")
    return n


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="yor", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"yor {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="log to stderr")
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--json", action="store_true", help="print one JSON object on stdout")
        sp.add_argument("--config", metavar="FILE", help="robot.toml (default: $YOR_CONFIG or "
                                                           "the shipped config/robot.toml)")

    demo = sub.add_parser("demo", help="demos in simulation")
    dsub = demo.add_subparsers(dest="demo", required=True)
    dl = dsub.add_parser("lift", help="home, then a sequence of heights; measured on the plant")
    common(dl)
    dl.add_argument("--seed", type=int, default=0, help="plant variation seed (default 0)")
    dl.add_argument("--seeds", type=int, default=1, metavar="N",
                    help="run N consecutive seeds (default 1)")
    dl.set_defaults(func=cmd_demo_lift)

    db = dsub.add_parser("base", help="a closed path under the teleop profile; odometry vs truth")
    common(db)
    db.add_argument("--seed", type=int, default=0, help="plant variation seed (default 0)")
    db.set_defaults(func=cmd_demo_base)

    da = dsub.add_parser("arms", help="task-space targets for both arms, a refusal, a push")
    common(da)
    da.add_argument("--seed", type=int, default=0, help="reserved: the arms demo is deterministic")
    da.set_defaults(func=cmd_demo_arms)

    dt = dsub.add_parser("tally", help="the paper's tally-mark loop HOME->P1->P2->P3->HOME with "
                                       "docking; return error per loop")
    common(dt)
    dt.add_argument("--loops", type=_positive_int, default=10, metavar="N",
                    help="loops (default 10)")
    dt.add_argument("--seed", type=int, default=0, help="sensor noise and plant seed (default 0)")
    dt.add_argument("--png", metavar="FILE", help="save the cost map with the driven path")
    dt.set_defaults(func=cmd_demo_tally)

    dv = dsub.add_parser("avoid", help="a walker crosses the planned path; replan latency, "
                                       "clearance, goal reached")
    common(dv)
    dv.add_argument("--seed", type=int, default=0, help="sensor noise and plant seed (default 0)")
    dv.add_argument("--png", metavar="FILE", help="save the cost map with the paths")
    dv.set_defaults(func=cmd_demo_avoid)

    mp = sub.add_parser("map", help="map the simulated room and save the cost map with the "
                                    "planned tally legs (PNG)")
    common(mp)
    mp.add_argument("--out", default="yor_map.png", metavar="FILE",
                    help="picture to write (default yor_map.png)")
    mp.add_argument("--seed", type=int, default=0, help="sensor noise seed (default 0)")
    mp.set_defaults(func=cmd_map)

    arms = sub.add_parser("arms", help="arms: park on the rests, then disable (the supported "
                                        "power-down)")
    arms.add_argument("action", choices=["park"])
    common(arms)
    arms.add_argument("--side", choices=["left", "right", "both"], default="both")
    arms.add_argument("--left-bus", help="CAN bus URL (default: arms.left_bus in robot.toml), "
                                         "e.g. socketcand://127.0.0.1:PORT/arm_left from yor sim")
    arms.add_argument("--right-bus", help="CAN bus URL (default: arms.right_bus in robot.toml)")
    arms.add_argument("--timeout", type=float, default=20.0, metavar="S",
                      help="time allowed to seat on the rest (default 20 s)")
    arms.add_argument("--lift-travel", type=float, default=0.0, metavar="M",
                      help="lift travel for the collision checks (default 0: the lowest)")
    arms.set_defaults(func=cmd_arms)

    lift = sub.add_parser("lift", help="lift bring-up: status, home, move, stop, clear")
    lift.add_argument("action", choices=["status", "home", "move", "stop", "clear"])
    common(lift)
    lift.add_argument("--port", help="serial port (default: lift.port in robot.toml)")
    lift.add_argument("--to", type=float, metavar="METRES", help="target shoulder height (move)")
    lift.set_defaults(func=cmd_lift)

    sw = sub.add_parser("swerve", help="the base's eight SPARK controllers: verify, configure")
    sw.add_argument("action", choices=["verify", "configure"])
    common(sw)
    sw.add_argument("--bus", help="CAN bus URL (default: base.bus in robot.toml), e.g. "
                                  "socketcan:can0 or socketcand://127.0.0.1:PORT/swerve")
    sw.add_argument("--controllers", metavar="FILE",
                    help="controller settings (default: firmware/swerve_can/base.toml)")
    sw.add_argument("--timeout", type=float, default=2.0, help="verify timeout (s)")
    sw.add_argument("--no-persist", action="store_true", help="configure without persisting")
    sw.add_argument("--clear-faults", action="store_true",
                    help="configure: clear the controllers' sticky faults too")
    sw.set_defaults(func=cmd_swerve)

    sim = sub.add_parser("sim", help="run the emulated devices until interrupted")
    common(sim)
    sim.add_argument("--seed", type=int, default=0, help="plant variation seed")
    sim.set_defaults(func=cmd_sim)

    doc = sub.add_parser("doctor", help="pre-flight check: devices, firmware, faults, feedback")
    common(doc)
    doc.add_argument("--port", help="lift serial port (default: lift.port in robot.toml)")
    doc.set_defaults(func=cmd_doctor)

    sv = sub.add_parser("supervise", help="the robot's supervisor process (runs until SIGTERM)")
    sv.add_argument("--config", metavar="FILE", help="robot.toml")
    sv.add_argument("--port", help="lift serial port (default: lift.port in robot.toml)")
    sv.add_argument("--lock", metavar="PATH", help="single-instance lock file "
                                                    "(default: $XDG_RUNTIME_DIR or /tmp)")
    sv.add_argument("--status-every", type=float, default=5.0, metavar="S",
                    help="status line period on stderr (default 5 s)")
    sv.add_argument("--max-run", type=float, default=None, metavar="S",
                    help="exit after S seconds (tests)")
    sv.set_defaults(func=cmd_supervise, json=False)

    fl = sub.add_parser("faults", help="run every fault against every subsystem in simulation")
    common(fl)
    fl.add_argument("--trials", type=int, default=5, help="trials per fault (default 5)")
    fl.add_argument("--seed", type=int, default=0)
    fl.add_argument("--soak", action="store_true",
                    help="instead: randomized commands and faults for --soak-seconds")
    fl.add_argument("--soak-seconds", type=float, default=3600.0, metavar="S",
                    help="simulated duration of the soak (default one hour)")
    fl.set_defaults(func=cmd_faults)

    fw = sub.add_parser("firmware", help="firmware checks and flashing")
    fw.add_argument("action", choices=["check", "flash"])
    fw.add_argument("target", nargs="?", default="lift", choices=["lift"])
    common(fw)
    fw.add_argument("--port", help="serial port (default: lift.port in robot.toml)")
    fw.set_defaults(func=cmd_firmware)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        stream=sys.stderr, format="%(levelname)s %(name)s: %(message)s")
    if getattr(args, "command", None) == "lift" and args.action == "move" and args.to is None:
        parser.error("lift move needs --to METRES")
    try:
        rc: int = args.func(args)
        return rc
    except ConfigError as e:
        _fail(args, f"configuration: {e}")
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
