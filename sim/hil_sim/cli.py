"""The simulator's ``yor`` commands: ``yor sim``, ``yor demo lift|base|arms|tally|avoid``,
``yor map`` and ``yor faults``.

The ``yor-sim`` distribution registers :func:`register` in the ``yor.commands`` entry-point group;
the robot's CLI (``yor_host.cli``) loads it when the simulator is installed, so the robot's own
install has none of these commands and never imports the simulator. Every command reports as the
robot's do (:mod:`yor_host.cli.common`): one JSON object under ``--json``, progress on stderr,
non-zero exit when it did not do what was asked.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import time
from collections.abc import Callable
from typing import Any

from yor_host.cli.common import (
    EXIT_FAIL,
    EXIT_OK,
    CliError,
    Subparsers,
    add_common,
    emit,
    load_robot,
    positive_int,
    progress,
)
from yor_host.core.resources import package_path

# `yor sim`'s grippers' bus thread waits at most this long for a packet (hil_sim.dynamixel: a
# packet wakes it at once; the physics still steps every millisecond): a quiet bus costs 200
# wakes a second instead of 1000, and the Bus Watchdog (in units of 20 ms) is looked at every
# 5 ms.
DXL_POLL_S = 0.005


# -- yor demo lift|base|tally|avoid|arms, yor map ----------------------------------------------
def cmd_demo_lift(args: argparse.Namespace) -> int:
    from hil_sim.lift_demo import run_lift_demo

    robot = load_robot(args)
    cfg = robot.lift
    seeds = list(range(args.seed, args.seed + args.seeds))
    say = progress(not args.json)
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
    emit(args, obj, "\n".join(lines))
    return EXIT_OK if ok else EXIT_FAIL


def cmd_demo_base(args: argparse.Namespace) -> int:
    from hil_sim.base_demo import run_base_demo

    robot = load_robot(args)
    r = run_base_demo(robot, seed=args.seed, progress=progress(not args.json))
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
    emit(args, obj, text)
    return EXIT_OK if r.ok else EXIT_FAIL


def cmd_demo_tally(args: argparse.Namespace) -> int:
    from hil_sim.nav_demo import run_tally

    r = run_tally(load_robot(args), loops=args.loops, seed=args.seed, png=args.png,
                  progress=progress(not args.json), rrd=args.rrd)  # --rrd: yor_host.viewer
    errs = ", ".join(f"{lp.return_error_mm:.1f}" for lp in r.loops)
    text = (f"tally demo (seed {r.seed}, {len(r.loops)} loops): return error per loop [mm] "
            f"{errs}; max {r.max_return_error_mm:.1f} mm (returns within "
            f"{r.return_spread_mm:.1f} mm of their centroid), max yaw error "
            f"{max(lp.yaw_error_rad for lp in r.loops):.4f} rad; min clearance "
            f"{r.min_clearance_m:.3f} m ({r.min_clearance_obstacle}); max commanded "
            f"{r.max_commanded_speed_mps:.3f} m/s (cap {r.speed_cap_mps:.2f})"
            + (f"; picture {r.png}" if r.png else "") + f": {'ok' if r.ok else 'FAILED'}")
    emit(args, json.loads(r.to_json()), text)
    return EXIT_OK if r.ok else EXIT_FAIL


def cmd_demo_avoid(args: argparse.Namespace) -> int:
    from hil_sim.nav_demo import run_avoid

    r = run_avoid(load_robot(args), seed=args.seed, png=args.png, progress=progress(not args.json))
    lat = r.max_replan_latency_s
    text = (f"avoid demo (seed {r.seed}): goal {'reached' if r.reached_goal else 'NOT reached'}"
            f" in {r.duration_s:.1f} s; {len(r.replan_latencies_s)} replans on a blocked path, "
            f"obstacle-to-new-path latency max "
            f"{'-' if lat is None else f'{lat * 1000:.1f} ms'}; min clearance "
            f"{r.min_clearance_m:.3f} m ({r.min_clearance_obstacle}), to the walker "
            f"{r.min_walker_clearance_m:.3f} m; {'COLLISION' if r.collided else 'no collision'}"
            + (f"; picture {r.png}" if r.png else "") + f": {'ok' if r.ok else 'FAILED'}")
    emit(args, json.loads(r.to_json()), text)
    return EXIT_OK if r.ok else EXIT_FAIL


def cmd_map(args: argparse.Namespace) -> int:
    from hil_sim.nav_demo import run_map

    r = run_map(load_robot(args), png=args.out, seed=args.seed, progress=progress(not args.json))
    text = (f"map (seed {r.seed}): {r.voxels} voxels, {100 * r.observed_fraction:.0f} % of the "
            f"grid observed; {sum(leg['path_found'] for leg in r.legs)}/{len(r.legs)} tally "
            f"legs planned; picture {r.png}")
    emit(args, json.loads(r.to_json()), text)
    return EXIT_OK if r.ok else EXIT_FAIL


def cmd_demo_arms(args: argparse.Namespace) -> int:
    from hil_sim.arms_demo import run_arms_demo
    from hil_sim.grip_demo import run_grip

    say = progress(not args.json)
    r = run_arms_demo(load_robot(args), progress=say)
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
    emit(args, obj, text)
    return EXIT_OK if obj["ok"] else EXIT_FAIL


# -- yor demo remote (begin) -------------------------------------------------------------------
def cmd_demo_remote(args: argparse.Namespace) -> int:
    from hil_sim.remote_demo import remote_lines, run_remote_demo

    r = run_remote_demo(say=progress(not args.json), seed=args.seed, keep=args.keep,
                        template=args.config)
    obj = r.to_dict()
    emit(args, obj, "\n".join(remote_lines(obj)))
    return EXIT_OK if r.ok else EXIT_FAIL
# -- yor demo remote (end) ---------------------------------------------------------------------


def cmd_demo_hold(args: argparse.Namespace) -> int:
    from hil_sim.hold_demo import hold_lines, run_hold_demo

    r = run_hold_demo(say=progress(not args.json), seed=args.seed, with_lift=args.with_lift,
                      keep=args.keep, reach=args.reach)
    obj = r.to_dict()
    emit(args, obj, "\n".join(hold_lines(obj)))
    return EXIT_OK if r.ok else EXIT_FAIL


def cmd_demo_teleop(args: argparse.Namespace) -> int:
    from hil_sim.teleop_demo import run_teleop_demo, teleop_lines

    r = run_teleop_demo(say=progress(not args.json), seed=args.seed, keep=args.keep)
    obj = r.to_dict()
    emit(args, obj, "\n".join(teleop_lines(obj)))
    return EXIT_OK if r.task_succeeded else EXIT_FAIL


# -- yor demo recycle (begin) ------------------------------------------------------------------
def cmd_demo_recycle(args: argparse.Namespace) -> int:
    from pathlib import Path

    from hil_sim.recycle_demo import recycle_lines, run_recycle, run_recycle_policy

    if args.policy is None:
        if args.out is None:
            raise CliError("--out DIR: where the scripted expert's dataset goes (or --policy "
                           "MODEL --trials K to run a trained policy)")
        if args.episodes < 1:
            raise CliError(f"--episodes {args.episodes}: at least 1")
        r = run_recycle(args.episodes, Path(args.out), say=progress(not args.json),
                        seed=args.seed, keep=args.keep, sensors=not args.no_sensors)
        obj = r.to_dict()
        emit(args, obj, "\n".join(recycle_lines(obj)))
        return EXIT_OK if r.episodes_recorded == args.episodes else EXIT_FAIL
    if args.trials < 1:
        raise CliError(f"--trials {args.trials}: at least 1")
    pr = run_recycle_policy(Path(args.policy), args.trials, say=progress(not args.json),
                            seed=args.seed, keep=args.keep, sensors=not args.no_sensors)
    obj = pr.to_dict()
    emit(args, obj, "\n".join(recycle_lines(obj)))
    return EXIT_OK if pr.trials == args.trials else EXIT_FAIL
# -- yor demo recycle (end) --------------------------------------------------------------------


# -- yor sim -----------------------------------------------------------------------------------
def _sim_client_factory(args: argparse.Namespace) -> Callable[[], Any]:
    """Makes the sensor feed's RobotClient for the running `yor supervise` ([api] of the config;
    under CURVE the key pair of the ``sim`` source in the keys directory)."""
    from yor_client.client import RobotClient

    from yor_host.api.server import keys_dir

    api = load_robot(args).api
    host = "127.0.0.1" if api.bind in ("0.0.0.0", "::") else api.bind
    server_key = client_key = None
    if api.curve:  # a client speaks as its key's name under CURVE: the sim source's pair
        k = keys_dir()
        if (k / "server.key").is_file() and (k / "sim.key_secret").is_file():
            server_key, client_key = k / "server.key", k / "sim.key_secret"

    def make() -> RobotClient:
        return RobotClient(host, ports={"request": api.request_port, "state": api.state_port,
                                        "estop": api.estop_port}, timeout_s=0.5,
                           server_key=server_key, client_key=client_key)

    return make


def _depth_rate(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(v) and 0.0 <= v <= 30.0):
        raise argparse.ArgumentTypeError(f"{text} Hz must be within 0..30 "
                                         "(0: no depth clouds)")
    return v


def cmd_sim(args: argparse.Namespace) -> int:
    """The emulated devices as one coupled robot in real time (hil_sim.live_world), its ground
    truth (hil_sim.truth), and its SLAM and depth to the running runtime (unless --no-sensors)."""
    import sys
    import tempfile
    from pathlib import Path

    from hil_sim.dynamixel import EmulatedDynamixelBus
    from hil_sim.jaw_coupling import JawCoupling, jaw_servos
    from hil_sim.live_world import LiveWorld, LiveWorldThread, PicoTruthFile, SensorFeed
    from hil_sim.pair_bus import bus_pair
    from hil_sim.pico import EmulatedPico
    from hil_sim.piper import EmulatedArms
    from hil_sim.socketcand import SocketcandServer
    from hil_sim.spark import EmulatedBase, EmulatedBaseThread
    from hil_sim.swerve_plant import SwervePlant
    from hil_sim.truth import TRUTH_DEVICE, TruthPublisher
    from yor_host.hal.swerve_config import load_swerve_config
    from yor_host.runtime.endpoints import remove_sim_endpoints, write_sim_endpoints
    from yor_host.runtime.robot import SWITCH_INTERVAL_S, freeze_startup_objects

    robot = load_robot(args)
    # -- yor sim --rerun (begin): the ground truth to a Rerun viewer (yor_host.viewer) --
    rr_rec: Any = None
    rr_feed: Any = None
    rr_truth: Any = None
    if args.rerun is not None:  # without the extra: a one-line error naming its install command
        from yor_host.viewer.rerun_log import announce, open_recording

        rr_rec, rr_where = open_recording(args.rerun, "yor sim", long_running=True)
        print(announce(args.rerun, rr_where), file=sys.stderr, flush=True)
    # -- yor sim --rerun (end) --
    # -- yor sim --cameras (begin): the model before any thread runs MuJoCo (hil_sim.scene) --
    cams: Any = None
    cam_model = None
    if args.cameras:
        from hil_sim.cameras import camera_model, check_rate

        check_rate(args.camera_rate)
        cam_model = camera_model()
    # -- yor sim --cameras (end) --
    firmware = package_path("yor_firmware", "pico_lift")
    work = tempfile.TemporaryDirectory(prefix="yor-sim-")
    lift_truth = Path(work.name) / "lift_truth.json"
    env = {"YOR_SIM_SEED": str(args.seed), "YOR_SIM_TRUTH_PATH": str(lift_truth)}
    if args.lift_counts_per_mm is not None:  # the encoder's true scale (yor lift calibrate)
        env["YOR_SIM_PLANT"] = json.dumps({"encoder_counts_per_m": args.lift_counts_per_mm * 1e3})
    stop = {"now": False}

    def on_signal(_sig: int, _frame: object) -> None:
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    # Each bus: the emulated devices' end and the socketcand server's (hil_sim.pair_bus).
    buses = {name: bus_pair(f"yor-sim-{name}-{os.getpid()}")
             for name in ("swerve", "arm_left", "arm_right")}
    swerve_cfg = load_swerve_config()
    from hil_sim.swerve_plant import on_blocks

    plant = SwervePlant(on_blocks() if args.on_blocks else None, seed=args.seed)
    base = EmulatedBase(buses["swerve"][0], plant, swerve_cfg)
    if args.swap_motors:  # a wiring fault for yor swerve verify --motion to find
        first, second = (m.split(":", 1) for m in args.swap_motors.split(","))
        base.swap_motors((first[0], first[1]), (second[0], second[1]))
    # -- yor sim --scene recycle (begin): the layout built into the arms' and the camera's worlds
    scene_extra: Any = None
    box_qpos: Any = None
    layout: Any = None
    if args.scene == "recycle":
        from hil_sim import recycle_scene as rs
        from hil_sim.piper import ArmWorld

        layout = rs.layout(args.scene_seed)
        box_qpos = layout.box_qpos
        arms = EmulatedArms(buses["arm_left"][0], buses["arm_right"][0],
                            world=ArmWorld(scene_extra=lambda sp: rs.add_bin(sp, layout)))

        def scene_extra(sp: Any) -> None:
            rs.add_bin(sp, layout, collide=False)
            rs.add_pillar(sp, layout)
    else:
        arms = EmulatedArms(buses["arm_left"][0], buses["arm_right"][0])
    # -- yor sim --scene recycle (end) --
    ids = {"left": robot.arms.left_gripper_id, "right": robot.arms.right_gripper_id}
    pico = EmulatedPico(env=env)
    pico.install_firmware(firmware)
    served = {name: b[1] for name, b in buses.items()}
    truth_pub = TruthPublisher()
    feed: SensorFeed | None = None
    try:
        with pico, SocketcandServer(buses=served) as server, \
                EmulatedDynamixelBus(jaw_servos(arms.world, ids),
                                     poll_s=DXL_POLL_S) as grippers:
            # The base on a thread of its own (its status frames keep their rates when the
            # arms' 1 kHz physics falls behind real time on a loaded machine); the world
            # follows its plant's pose.
            # A full garbage collection walks every tracked object with the interpreter's lock
            # held: here (the MuJoCo world, the emulators, ~75k objects) 37-50 ms, enough to
            # silence both arms' feedback past the runtime's 50 ms timeout at once. What start-up
            # made is frozen out of it, and the lock is handed over within 0.5 ms, as in `yor
            # supervise`.
            freeze_startup_objects()
            sys.setswitchinterval(SWITCH_INTERVAL_S)
            base_runner = EmulatedBaseThread(base).start()
            publish: Callable[[Any], None] = truth_pub.publish
            if rr_rec is not None:  # -- yor sim --rerun: every snapshot offered, the newest logged
                from yor_host.viewer.feed import tee, truth_feed

                rr_feed, rr_truth = truth_feed(rr_rec)
                publish = tee(truth_pub.publish, rr_truth.offer)
            placed: dict[str, Any] = {}  # --scene recycle: the box where the layout has it
            if box_qpos is not None:
                placed = {"box_pos": box_qpos[:3], "box_yaw_rad": layout.box_yaw_rad}
            live = LiveWorld(base, arms, JawCoupling(arms.world, grippers, ids),
                             PicoTruthFile(lift_truth), publish=publish,
                             step_base=False, **placed)
            runner = LiveWorldThread(live).start()
            if not args.no_sensors:
                feed = SensorFeed(live, _sim_client_factory(args), seed=args.seed,
                                  obstacles="none" if layout is not None else args.obstacles,
                                  depth_rate_hz=args.depth_rate,
                                  scene_extra=scene_extra).start()
            # -- yor sim --cameras (begin): rendered on a thread of their own (hil_sim.cameras) --
            if cam_model is not None:
                from hil_sim.cameras import SimCameras, live_world_snapshot

                cams = SimCameras(live_world_snapshot(live), rate_hz=args.camera_rate,
                                  model=cam_model).start()
            # -- yor sim --cameras (end) --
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
                             "emulates": f"U2D2 with two XM430-W350 Dynamixels (IDs {ids['left']} "
                                         f"left, {ids['right']} right) on the MuJoCo jaws"},
                TRUTH_DEVICE: {"kind": "zmq", "endpoint": truth_pub.url,
                               "emulates": "ground truth of the coupled world at 100 Hz "
                                           "(hil_sim.truth.TruthSubscriber)"},
            }
            if cams is not None:  # -- yor sim --cameras: camera_head ... (yor record --camera) --
                devices.update(cams.devices())
                if rr_truth is not None:  # -- yor sim --rerun: the rendered images too --
                    rr_truth.add_cameras(cams.urls)
            # Where `yor supervise --sim` finds them (removed again when this simulator ends).
            endpoints_file = write_sim_endpoints(devices)
            sensors = ("off" if feed is None else
                       f"SLAM 120 Hz and depth 10 Hz (obstacles {args.obstacles}) to the API of "
                       "`yor supervise` (sensor source sim)")
            if args.json:
                print(json.dumps({"devices": devices, "log": str(pico.log_path),
                                  "endpoints_file": str(endpoints_file), "sensors": sensors,
                                  "scene": layout.as_dict() if layout is not None else None}),
                      flush=True)
            else:
                print(f"lift: {pico.port}  (yor lift status --port {pico.port})", flush=True)
                print(f"base: {url}  (yor swerve verify --bus {url})", flush=True)
                for name in ("arm_left", "arm_right", "grippers", TRUTH_DEVICE):
                    print(f"{name}: {devices[name]['endpoint']}", flush=True)
                print(f"sensors: {sensors}", flush=True)
                for name, dev in (cams.devices() if cams is not None else {}).items():
                    print(f"{name}: {dev['endpoint']}  ({cams.rate_hz:g} Hz; yor record "  # cameras
                          f"--camera {name.removeprefix('camera_')})", flush=True)
                print(f"endpoints: {endpoints_file}  (yor supervise --sim)", flush=True)
                print(f"log:  {pico.log_path}; Ctrl-C to stop", flush=True)
            try:
                while not stop["now"]:
                    time.sleep(0.2)
                    for r in (runner, base_runner):
                        if r.error is not None or not r.running:
                            raise RuntimeError(f"the simulated world stopped: {r.error!r}")
                    if cams is not None and not cams.running:  # -- yor sim --cameras --
                        raise RuntimeError(f"the cameras stopped: {cams.error!r}")
            except KeyboardInterrupt:
                pass
            finally:
                remove_sim_endpoints()
                if cams is not None:  # -- yor sim --cameras --
                    cams.stop()
                    print(cams.status_line(), file=sys.stderr, flush=True)
                if feed is not None:
                    feed.stop()
                    st = feed.stats
                    print(f"sensors: {st.slam_sent} SLAM poses and {st.clouds_sent} depth clouds "
                          f"sent ({st.refused} refused, {st.stale} too old, {st.timeouts} "
                          f"timeouts), {st.cpu_s:.1f} s CPU", file=sys.stderr, flush=True)
                runner.stop()
                base_runner.stop()
                if rr_feed is not None:  # -- yor sim --rerun --
                    rr_feed.stop()
                    print(rr_feed.summary(), file=sys.stderr, flush=True)
    finally:
        if rr_feed is not None:  # -- yor sim --rerun: stopped above unless something failed --
            rr_feed.stop()
        truth_pub.close()
        for b in (bb for p in buses.values() for bb in p):
            b.shutdown()
        work.cleanup()
    return EXIT_OK


# -- yor faults --------------------------------------------------------------------------------
def cmd_faults(args: argparse.Namespace) -> int:
    from hil_sim.fault_matrix import run_matrix, run_soak
    from hil_sim.fault_matrix_arms import run_arms_matrix
    from hil_sim.fault_matrix_base import run_base_matrix

    robot = load_robot(args)
    say = progress(not args.json)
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
        emit(args, obj, text)
        return EXIT_OK if r.ok else EXIT_FAIL
    rows = run_matrix(robot, trials=args.trials, seed=args.seed, progress=say)
    rows += run_base_matrix(robot, trials=args.trials, seed=args.seed, progress=say)
    rows += run_arms_matrix(robot, trials=args.trials, seed=args.seed, progress=say)
    # -- yor faults --processes (begin) --
    if args.processes:  # the kill -9 rows: three processes, measured on yor sim's ground truth
        from hil_sim.remote_demo import process_rows, run_process_faults

        say("process-level rows: yor sim, yor supervise --sim and a client; kill -9 of each")
        rows += process_rows(run_process_faults(say=say, seed=args.seed, template=args.config))
    # -- yor faults --processes (end) --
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
    emit(args, {"ok": ok, "trials_per_fault": args.trials, "faults": dicts}, "\n".join(lines))
    return EXIT_OK if ok else EXIT_FAIL


# -- the entry point ---------------------------------------------------------------------------
def _motor_pair(text: str) -> str:
    """``MODULE:ROLE,MODULE:ROLE`` (modules FL FR RR RL, roles drive azimuth), checked."""
    parts = text.split(",")
    ok = len(parts) == 2 and all(
        len(m.split(":")) == 2 and m.split(":")[0] in ("FL", "FR", "RR", "RL")
        and m.split(":")[1] in ("drive", "azimuth") for m in parts)
    if ok and parts[0].split(":")[1] != parts[1].split(":")[1]:
        raise argparse.ArgumentTypeError(f"{text!r}: both motors must have the same role "
                                         "(a drive with a drive, an azimuth with an azimuth)")
    if not ok:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected MODULE:ROLE,MODULE:ROLE with modules FL, FR, RR, RL and roles "
            "drive, azimuth (e.g. FL:drive,RR:drive)")
    return text


def register(sub: Subparsers) -> None:
    """Add the simulator's commands to the ``yor`` parser's sub-commands (the ``yor.commands``
    entry point ``sim`` of the ``yor-sim`` distribution)."""
    demo = sub.add_parser("demo", help="demos in simulation")
    dsub = demo.add_subparsers(dest="demo", required=True)
    dl = dsub.add_parser("lift", help="home, then a sequence of heights; measured on the plant")
    add_common(dl)
    dl.add_argument("--seed", type=int, default=0, help="plant variation seed (default 0)")
    dl.add_argument("--seeds", type=int, default=1, metavar="N",
                    help="run N consecutive seeds (default 1)")
    dl.set_defaults(func=cmd_demo_lift)

    db = dsub.add_parser("base", help="a closed path under the teleop profile; odometry vs truth")
    add_common(db)
    db.add_argument("--seed", type=int, default=0, help="plant variation seed (default 0)")
    db.set_defaults(func=cmd_demo_base)

    da = dsub.add_parser("arms", help="task-space targets for both arms, a refusal, a push")
    add_common(da)
    da.add_argument("--seed", type=int, default=0, help="reserved: the arms demo is deterministic")
    da.set_defaults(func=cmd_demo_arms)

    dt = dsub.add_parser("tally", help="the paper's tally-mark loop HOME->P1->P2->P3->HOME with "
                                       "docking; return error per loop")
    add_common(dt)
    dt.add_argument("--loops", type=positive_int, default=10, metavar="N",
                    help="loops (default 10)")
    dt.add_argument("--seed", type=int, default=0, help="sensor noise and plant seed (default 0)")
    dt.add_argument("--png", metavar="FILE", help="save the cost map with the driven path")
    dt.add_argument("--rrd", metavar="FILE.rrd", help="save the run as a Rerun recording: "
                    "poses, driven and planned paths, cost map (pip install 'yor[rerun]')")
    dt.set_defaults(func=cmd_demo_tally)

    dv = dsub.add_parser("avoid", help="a walker crosses the planned path; replan latency, "
                                       "clearance, goal reached")
    add_common(dv)
    dv.add_argument("--seed", type=int, default=0, help="sensor noise and plant seed (default 0)")
    dv.add_argument("--png", metavar="FILE", help="save the cost map with the paths")
    dv.set_defaults(func=cmd_demo_avoid)

    # -- yor demo remote (begin) --
    dr = dsub.add_parser("remote", help="the three-process run: yor sim, yor supervise --sim and "
                                        "a client; every result on the simulator's ground truth")
    add_common(dr)
    dr.add_argument("--seed", type=int, default=0, help="plant variation seed (default 0)")
    dr.add_argument("--keep", action="store_true",
                    help="keep the working directory (configuration, logs) and print its path")
    dr.set_defaults(func=cmd_demo_remote)
    # -- yor demo remote (end) --
    dh = dsub.add_parser("hold", help="the whole-body experiment: an EE held in the world while "
                                      "the base translates and turns (three processes; ground "
                                      "truth)")
    add_common(dh)
    dh.add_argument("--seed", type=int, default=0, help="plant and SLAM noise seed (default 0)")
    dh.add_argument("--with-lift", action="store_true",
                    help="the lift asked up at 2 cm/s meanwhile")
    dh.add_argument("--reach", action="store_true",
                    help="then a world target 40 cm to the side, reached by the whole body "
                         "(arm_pose_world)")
    dh.add_argument("--keep", action="store_true",
                    help="keep the working directory (configuration, logs) and print its path")
    dh.set_defaults(func=cmd_demo_hold)
    dt = dsub.add_parser("teleop", help="a teleoperated task from a scripted operator: YOR's "
                                        "Quest app text -> yor teleop quest -> the runtime "
                                        "(four processes; ground truth)")
    add_common(dt)
    dt.add_argument("--seed", type=int, default=0, help="plant seed (default 0)")
    dt.add_argument("--keep", action="store_true",
                    help="keep the working directory (configuration, logs) and print its path")
    dt.set_defaults(func=cmd_demo_teleop)
    # -- yor demo recycle (begin) --
    dc = dsub.add_parser("recycle", help="the recycling task: a scripted expert records "
                                         "LeRobot episodes through the runtime (--out), or a "
                                         "trained policy runs trials (--policy)")
    add_common(dc)
    dc.add_argument("--episodes", type=int, default=10, metavar="N",
                    help="episodes the scripted expert records (default 10)")
    dc.add_argument("--out", metavar="DIR", help="the new dataset's directory")
    dc.add_argument("--policy", metavar="MODEL", help="a model from `yor policy train`: run it "
                    "through the remote policy path instead of the expert")
    dc.add_argument("--trials", type=int, default=10, metavar="K",
                    help="trials of --policy (default 10)")
    dc.add_argument("--seed", type=int, default=0,
                    help="layouts seed: episode i uses scene seed SEED*1000+i (default 0)")
    dc.add_argument("--no-sensors", action="store_true",
                    help="no simulated SLAM and depth (lighter; SLAM loss is then not checked)")
    dc.add_argument("--keep", action="store_true",
                    help="keep each episode's working directory (configuration, logs)")
    dc.set_defaults(func=cmd_demo_recycle)
    # -- yor demo recycle (end) --

    mp = sub.add_parser("map", help="map the simulated room and save the cost map with the "
                                    "planned tally legs (PNG)")
    add_common(mp)
    mp.add_argument("--out", default="yor_map.png", metavar="FILE",
                    help="picture to write (default yor_map.png)")
    mp.add_argument("--seed", type=int, default=0, help="sensor noise seed (default 0)")
    mp.set_defaults(func=cmd_map)

    sim = sub.add_parser("sim", help="run the emulated devices as one simulated robot in real "
                                     "time until interrupted (ground truth, SLAM and depth)")
    add_common(sim)
    sim.add_argument("--seed", type=int, default=0, help="plant variation and sensor noise seed")
    sim.add_argument("--no-sensors", action="store_true",
                     help="do not send SLAM poses and depth clouds to `yor supervise`")
    sim.add_argument("--depth-rate", type=_depth_rate, default=10.0, metavar="HZ",
                     help="depth clouds per second to `yor supervise` (default 10, at most 30; "
                          "0: none, SLAM poses only: a run that needs the fused pose but no "
                          "map, e.g. yor demo hold)")
    sim.add_argument("--obstacles", choices=("tally", "none"), default="tally",
                     help="the navigation obstacles the depth camera sees (default tally)")
    sim.add_argument("--scene", choices=("table", "recycle"), default="table",
                     help="table: the box on the table (default); recycle: the recycling task's "
                          "layout -- the box moved and turned on the table, a bin and a pillar "
                          "(hil_sim.recycle_scene; replaces --obstacles)")
    sim.add_argument("--scene-seed", type=int, default=0, metavar="N",
                     help="the recycling layout's seed (with --scene recycle; default 0)")
    sim.add_argument("--on-blocks", action="store_true", help="the base lifted onto blocks, "
                     "wheels in the air (yor swerve verify --motion)")
    sim.add_argument("--swap-motors", metavar="MODULE:ROLE,MODULE:ROLE", type=_motor_pair,
                     help="cross two controllers' motor cables, e.g. FL:drive,RR:drive "
                          "(yor swerve verify --motion finds it)")
    sim.add_argument("--lift-counts-per-mm", type=float, metavar="N", help="the lift encoder's "
                     "true counts per mm (default 20, as robot.toml): yor lift calibrate finds it")
    # -- yor sim --cameras (begin) --
    sim.add_argument("--cameras", action="store_true", help="render the head and wrist cameras "
                     "(256x256 RGB, EGL) and publish them as image topics (yor record --camera)")
    sim.add_argument("--camera-rate", type=float, default=5.0, metavar="HZ",
                     help="frames per second per camera with --cameras (default 5, at most 30)")
    # -- yor sim --cameras (end) --
    # -- yor sim --rerun (begin) --
    from yor_host.viewer.rerun_log import RerunTarget, target_arg

    sim.add_argument("--rerun", nargs="?", const=RerunTarget("serve"), type=target_arg,
                     metavar="WHERE", help="log the ground truth (base pose and path, EE sites, "
                     "box, lift, jaws; the cameras' images with --cameras) to Rerun: serve "
                     "(default: a relay on 127.0.0.1), FILE.rrd, or a viewer's URL "
                     "rerun+http://HOST:9876/relay (needs pip install 'yor[rerun]')")
    # -- yor sim --rerun (end) --
    sim.set_defaults(func=cmd_sim)

    fl = sub.add_parser("faults", help="run every fault against every subsystem in simulation")
    add_common(fl)
    fl.add_argument("--trials", type=int, default=5, help="trials per fault (default 5)")
    fl.add_argument("--seed", type=int, default=0)
    fl.add_argument("--soak", action="store_true",
                    help="instead: randomized commands and faults for --soak-seconds")
    fl.add_argument("--soak-seconds", type=float, default=3600.0, metavar="S",
                    help="simulated duration of the soak (default one hour)")
    fl.add_argument("--processes", action="store_true",  # yor faults --processes
                    help="also the process-level rows: kill -9 of a client and of yor supervise "
                         "(one trial each, three processes, on the simulator's ground truth)")
    fl.set_defaults(func=cmd_faults)
