"""``yor demo remote``'s results and their checks (:mod:`hil_sim.remote_demo` measures them):
the result object and its lines, the tolerances, the frame classifier of the bus tap, stop times
from ground-truth series, the working configuration, the fault-matrix rows of the two kills."""

from __future__ import annotations

import itertools
import json
import math
import random
import re
import socket
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Final

SIDES: Final[tuple[str, str]] = ("left", "right")
NAV_OBSTACLE: Final[str] = "pillar_a"
STOP_WATCH_S: Final[float] = 3.0  # ground truth watched after a kill


# -- pure helpers ---------------------------------------------------------------------------------
EPHEMERAL_RANGE_FILE: Final[str] = "/proc/sys/net/ipv4/ip_local_port_range"
FIXED_PORTS: Final[tuple[int, int]] = (20000, 32767)  # below Linux's default ephemeral range


def ephemeral_range(path: str = EPHEMERAL_RANGE_FILE) -> tuple[int, int]:
    """The kernel's range for ports bound as 0 (Linux's default 32768..60999 where unreadable)."""
    try:
        lo, hi = (int(v) for v in Path(path).read_text().split())
    except (OSError, ValueError):
        return (32768, 60999)
    return (lo, hi)


def free_ports(n: int, host: str = "127.0.0.1", *, rng: random.Random | None = None,
               ephemeral: tuple[int, int] | None = None) -> list[int]:
    """``n`` distinct TCP ports free on ``host`` now (bound together, then released), outside
    the kernel's ephemeral range: a process started later that binds port 0 (``yor sim``'s
    socketcand server, ZeroMQ's random ports) is never given one of them, which it could be
    given as soon as they were released (seen: `yor demo hold` failing to bind its request port
    after `yor sim` took it)."""
    if not 1 <= n <= 64:
        raise ValueError(f"free_ports: n = {n} must be 1..64")
    lo_e, hi_e = ephemeral or ephemeral_range()
    pool = [p for p in range(FIXED_PORTS[0], FIXED_PORTS[1] + 1) if not lo_e <= p <= hi_e]
    if len(pool) < n:
        raise ValueError(f"free_ports: fewer than {n} ports in {FIXED_PORTS} outside the "
                         f"ephemeral range {lo_e}..{hi_e}")
    pick = (rng or random.Random()).sample(pool, len(pool))
    socks: list[socket.socket] = []
    try:
        for port in pick:
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            try:
                s.bind((host, port))
            except OSError:  # in use: the next one
                s.close()
                continue
            socks.append(s)
            if len(socks) == n:
                return [int(x.getsockname()[1]) for x in socks]
        raise OSError(f"free_ports: fewer than {n} free ports on {host} in {FIXED_PORTS}")
    finally:
        for s in socks:
            s.close()


def robot_toml_text(template: str, ports: dict[str, int], *, bind: str = "127.0.0.1",
                    curve: bool = False) -> str:
    """The ``robot.toml`` text ``template`` with its ``[api]`` ports, bind and curve replaced."""
    out = template
    for key, value in (*((f"{k}_port", str(v)) for k, v in ports.items()),
                       ("bind", json.dumps(bind)), ("curve", "true" if curve else "false")):
        out, n = re.subn(rf"(?m)^{key} = .*$", f"{key} = {value}", out, count=1)
        if n != 1:
            raise ValueError(f"robot.toml has no line '{key} = ...' to replace")
    return out


def write_config_dir(directory: Path, ports: dict[str, int], *, bind: str = "127.0.0.1",
                     curve: bool = False, template: str | Path | None = None) -> Path:
    """A configuration directory: the shipped robot.toml with these ``[api]`` settings, and
    base.toml calibrated to the simulated base's modules (their "as assembled" encoder offsets;
    the shipped 0.0 are an uncalibrated robot's, with which the simulated base cannot drive)."""
    from hil_sim.swerve_plant import SwervePlantParams
    from yor_host.core.resources import package_path

    directory.mkdir(parents=True, exist_ok=True)
    # The shipped files (or the robot.toml named), never the user's configuration directory's.
    shipped = Path(template or package_path("yor_host", "data/robot.toml")).read_text()
    (directory / "robot.toml").write_text(robot_toml_text(shipped, ports, bind=bind, curve=curve))
    offsets = [(-o) % math.tau for o in SwervePlantParams().azimuth_encoder_offset_rad]
    parts = package_path("yor_firmware", "swerve_can/base.toml").read_text().split(
        "azimuth_offset_rad = 0.0")
    if len(parts) != len(offsets) + 1:
        raise ValueError("base.toml: expected one 'azimuth_offset_rad = 0.0' per module")
    (directory / "base.toml").write_text(parts[0] + "".join(
        f"azimuth_offset_rad = {o!r}" + rest for o, rest in zip(offsets, parts[1:], strict=True)))
    return directory


def settle_time(samples: Sequence[tuple[float, float]], threshold: float) -> float | None:
    """The time from which every later sample ``(t, value)`` is at or below ``threshold`` (the
    first sample's time when all are); None when the last one is above it."""
    if not samples or samples[-1][1] > threshold:
        return None
    t = samples[0][0]
    for (_, v), (t_next, _) in itertools.pairwise(samples):
        if v > threshold:
            t = t_next
    return t


def rates(samples: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    """``(t, |dvalue/dt|)`` between consecutive samples (stamped at the later one)."""
    out = []
    for (t0, v0), (t1, v1) in itertools.pairwise(samples):
        if t1 > t0:
            out.append((t1, abs(v1 - v0) / (t1 - t0)))
    return out


# -- what a kill -9 is measured against -----------------------------------------------------------
SPARK_HEARTBEAT_TIMEOUT_S: Final[float] = 0.1
"""The SPARKs' heartbeat timeout the emulator uses (``hil_sim.spark.DEFAULT_HEARTBEAT_TIMEOUT_S``,
REV's "about 100 ms", unconfirmed)."""
TRUTH_SLACK_S: Final[float] = 0.05
"""Ground truth's resolution: 100 Hz samples, and the simulator's device threads' scheduling."""
LIFT_COAST_S: Final[float] = 0.1
"""Motor off to carriage at rest: the lead screw's friction stops it (hil_sim.mp.lift_plant)."""
ARM_SETTLE_S: Final[float] = 1.0
"""A PiPER reaching the reference of its last MIT command (its stiffness, no host) and at rest."""
ARM_DRIFT_1S_MM: Final[float] = 3.0
"""EE drift within 1 s of an arm at rest on its last command (the arms fault matrix's creep)."""
JAW_STOP_S: Final[float] = 0.05
"""A jaw at rest once the servo's goal is its present position (the Bus Watchdog fired)."""
JAW_DRIFT_1S_RAD: Final[float] = 0.02
"""Jaw drift within 1 s of the Bus Watchdog's stop (torque on, holding its position)."""
# At rest, on ground truth.
BASE_REST_MPS: Final[float] = 0.01
BASE_REST_RADPS: Final[float] = 0.02
LIFT_REST_MPS: Final[float] = 0.0005
ARM_REST_RADPS: Final[float] = 0.02
GRIPPER_REST_RADPS: Final[float] = 0.02


def watchdog_limits(lift_link_timeout_s: float = 0.25, base_stopping_time_s: float = 0.35,
                    gripper_bus_watchdog_s: float = 0.1) -> dict[str, float]:
    """Per device, the longest stop (s from the ``kill -9`` of ``yor supervise`` until at rest)
    its own watchdog allows: the lift's link timeout plus its coast; the SPARKs' heartbeat
    timeout plus the base's stopping time; the PiPER settling on its last command; the Bus
    Watchdog plus the jaw's stop; each plus ground truth's resolution. Defaults: the shipped
    configuration (``lift.link_timeout_ms``, ``base.stopping_time_s``,
    ``arms.gripper_bus_watchdog_ms``)."""
    arm = ARM_SETTLE_S + TRUTH_SLACK_S
    jaw = gripper_bus_watchdog_s + JAW_STOP_S + TRUTH_SLACK_S
    return {"lift": lift_link_timeout_s + LIFT_COAST_S + TRUTH_SLACK_S,
            "lift_motor_off": lift_link_timeout_s + TRUTH_SLACK_S,
            "base": SPARK_HEARTBEAT_TIMEOUT_S + base_stopping_time_s + TRUTH_SLACK_S,
            "arm_left": arm, "arm_right": arm, "gripper_left": jaw, "gripper_right": jaw}


def config_watchdog_limits(cfg: Any) -> dict[str, float]:
    """:func:`watchdog_limits` of a loaded configuration (``yor_host.config.RobotConfig``)."""
    return watchdog_limits(cfg.lift.link_timeout_ms / 1000.0, cfg.base.stopping_time_s,
                           cfg.arms.gripper_bus_watchdog_ms / 1000.0)


def stop_details(samples: Sequence[tuple[float, Any]], devices: Sequence[str]
                 ) -> tuple[dict[str, float | None], dict[str, Any]]:
    """From ground-truth samples ``(t since the kill, Truth)``: per device in ``devices`` the
    time until it is at rest for good (None: still moving at the end), and what it did: the
    base's speed at the kill and its wheels' stop, the lift's motor duty off, each arm's EE
    travel after the kill and its drift in the 1 s after it stopped (relative to the lift top),
    each jaw's torque and drift in the 1 s after it stopped."""
    ts = [t for t, _ in samples]

    def series(f: Any) -> list[tuple[float, float]]:
        return [(t, float(f(x))) for t, x in samples]

    def window_1s(t0: float) -> list[Any] | None:
        """The samples from ``t0`` to ``t0 + 1 s`` (None: the watch ended earlier)."""
        if ts[-1] < t0 + 1.0 - 0.02:
            return None
        return [x for t, x in samples if t0 <= t <= t0 + 1.0]

    stops: dict[str, float | None] = {}
    detail: dict[str, Any] = {"truth_samples": len(samples)}
    if "base" in devices:
        speed = series(lambda x: math.hypot(x.base_twist[0], x.base_twist[1]))
        b = settle_time(speed, BASE_REST_MPS)
        y = settle_time(series(lambda x: abs(x.base_twist[2])), BASE_REST_RADPS)
        wheels = settle_time(series(lambda x: x.base_drive_speed_mps), BASE_REST_MPS)
        stops["base"] = None if None in (b, y, wheels) else max(b, y, wheels)  # type: ignore
        detail.update({"base_speed_at_kill_mps": speed[0][1],
                       "base_peak_speed_after_kill_mps": max(v for _, v in speed),
                       "base_wheels_at_rest_s": wheels})
    if "lift" in devices:
        stops["lift"] = settle_time(series(lambda x: abs(x.lift_velocity_mps)), LIFT_REST_MPS)
        detail["lift_speed_at_kill_mps"] = abs(float(samples[0][1].lift_velocity_mps))
        detail["lift_duty_zero_s"] = settle_time(series(lambda x: abs(x.lift_pwm_duty)), 0.0)
        detail["lift_duty_at_end"] = float(samples[-1][1].lift_pwm_duty)
        t_lift = stops["lift"]
        if t_lift is not None:
            after = [float(x.lift_height_m) for t, x in samples if t >= t_lift]
            detail["lift_height_change_after_stop_mm"] = (max(after) - min(after)) * 1000.0
    for side in SIDES:
        if f"arm_{side}" in devices:
            qd = series(lambda x, s=side: x.arm_qd_max_radps[s])
            t_arm = settle_time(qd, ARM_REST_RADPS)
            stops[f"arm_{side}"] = t_arm
            detail[f"arm_{side}_qd_at_kill_radps"] = qd[0][1]
            if t_arm is not None:
                at_stop = next(x for t, x in samples if t >= t_arm)
                p0 = [float(v) for v in samples[0][1].ee_lift_top[side][:3]]
                p1 = [float(v) for v in at_stop.ee_lift_top[side][:3]]
                detail[f"arm_{side}_ee_travel_after_kill_mm"] = math.dist(p0, p1) * 1000.0
                w = window_1s(t_arm)
                detail[f"arm_{side}_ee_drift_1s_mm"] = None if w is None else max(
                    math.dist(p1, [float(v) for v in x.ee_lift_top[side][:3]]) for x in w
                ) * 1000.0
        if f"gripper_{side}" in devices:
            jaw = series(lambda x, s=side: x.gripper_rad[s])
            jaw_rate = rates(jaw)
            t_jaw = settle_time(jaw_rate, GRIPPER_REST_RADPS)
            stops[f"gripper_{side}"] = t_jaw
            detail[f"gripper_{side}_jaw_speed_at_kill_radps"] = (jaw_rate[0][1] if jaw_rate
                                                                 else None)
            if t_jaw is not None:
                w = window_1s(t_jaw)
                if w is not None:
                    j0 = float(w[0].gripper_rad[side])
                    detail[f"gripper_{side}_jaw_drift_1s_rad"] = max(
                        abs(float(x.gripper_rad[side]) - j0) for x in w)
                    detail[f"gripper_{side}_torque_on_1s"] = all(
                        bool(x.gripper_torque_on[side]) for x in w)
                else:
                    detail[f"gripper_{side}_jaw_drift_1s_rad"] = None
                    detail[f"gripper_{side}_torque_on_1s"] = None
    return stops, detail


# Host -> device command frames: the frames that carry a setpoint, an enable or a mode.
_PIPER_COMMAND_IDS: Final[frozenset[int]] = frozenset(
    {0x150, 0x151, 0x155, 0x156, 0x157, 0x159, 0x15A, 0x15B, 0x15C, 0x15D, 0x15E, 0x15F, 0x471})


_SPARK_WRITES: Final[frozenset[str]] = frozenset(
    {"PARAMETER_WRITE", "PERSIST_PARAMETERS", "CLEAR_FAULTS", "COMPLETE_FACTORY_RESET",
     "ENTER_SWDL_CAN_BOOTLOADER"})


def command_frame(bus: str, arbitration_id: int, data: bytes) -> bool:
    """Whether a frame the host put on ``bus`` ("base", "arm_left", "arm_right") commands motion:
    on the base a SPARK setpoint frame (any mode), a Secondary Heartbeat that enables at least
    one controller, or a write to a controller (parameters, persist, clear faults, factory reset,
    bootloader); on an arm a PiPER command frame (e-stop/resume, mode, joint, gripper, MIT,
    motor enable). Status requests, parameter reads and empty heartbeats move nothing."""
    if bus == "base":
        from yor_host.hal import spark_frames as sf

        ident = sf.FRAMES.identify(arbitration_id)
        if ident is None:
            return False
        name = ident[0].name
        if name.endswith("_SETPOINT") or name in _SPARK_WRITES:
            return True
        return name == sf.HEARTBEAT_FRAME and any(bytes(data))
    if bus in ("arm_left", "arm_right"):
        return arbitration_id in _PIPER_COMMAND_IDS
    raise ValueError(f"command_frame: unknown bus {bus!r} (base, arm_left, arm_right)")


def motion_frame(bus: str, arbitration_id: int, data: bytes, previous: bytes | None) -> bool:
    """Whether a host->device frame could set something moving, given the ``previous`` payload
    the host sent with the same ID on this bus (None: none seen). On the base every command
    frame (:func:`command_frame`): a SPARK drives only under an enabling heartbeat, so a host
    whose subsystems are DISABLED sends none (only empty heartbeats). On an arm a command frame
    whose payload differs from the previous one with its ID (or with none before it): the PiPER
    executes its newest command, so a repeat of the hold a DISABLED runtime streams moves
    nothing, and any new target, mode, enable or disable differs."""
    if not command_frame(bus, arbitration_id, data):
        return False
    return bus == "base" or previous is None or previous != data


MOTION_FRAMES_METHOD: Final[str] = (
    "a listening tap on each CAN bus (the simulator's socketcand channels: every frame the "
    "runtime sends) counts the frames that could set something moving, while every subsystem "
    "of the CURVE runtime is DISABLED: on the base every SPARK setpoint, enabling heartbeat or "
    "write (a DISABLED runtime sends empty heartbeats only), on each arm every PiPER command "
    "frame whose payload differs from the previous one with its ID (a DISABLED runtime repeats "
    "one hold). Counted in the window of the unauthenticated clients' attempts, and, with the "
    "same count, in windows as long without any client before and after (must be 0: the "
    "runtime quiet) and while the authorized operator moves the base and the left arm (must "
    "be > 0: the count sees a command that gets through). The lift and the grippers are "
    "serial: for them, and for every device, ground truth in the same windows says whether "
    "anything moved (motor duty, speeds).")


class MotionFrames:
    """The motion frames (:func:`motion_frame`) of a stream of frames, each with its time."""

    def __init__(self) -> None:
        self._previous: dict[tuple[str, int], bytes] = {}
        self.times: dict[str, list[float]] = {}

    def feed(self, bus: str, arbitration_id: int, data: bytes, t_s: float) -> bool:
        key = (bus, arbitration_id)
        moving = motion_frame(bus, arbitration_id, data, self._previous.get(key))
        if command_frame(bus, arbitration_id, data):
            self._previous[key] = data
        if moving:
            self.times.setdefault(bus, []).append(t_s)
        return moving

    def count(self, t0_s: float, t1_s: float, buses: Sequence[str] | Mapping[str, Any] = ()
              ) -> dict[str, int]:
        """Per bus (every one of ``buses``, and any with a motion frame): the motion frames in
        ``[t0_s, t1_s)``."""
        out = dict.fromkeys(buses, 0)
        for bus, times in self.times.items():
            out[bus] = sum(1 for t in times if t0_s <= t < t1_s)
        return out


def truth_motion(samples: Sequence[Any]) -> dict[str, float]:
    """Per device, the most it moved over ground-truth samples (``Truth`` in time order): the
    base's speed and its wheels' (m/s), the lift's |motor duty| and speed (duty + m/s: any
    nonzero duty counts), each arm's fastest joint (rad/s), each jaw's speed (rad/s)."""
    out: dict[str, float] = {"base": 0.0, "lift": 0.0}
    for side in SIDES:
        out[f"arm_{side}"] = 0.0
        out[f"gripper_{side}"] = 0.0
    for x in samples:
        out["base"] = max(out["base"], math.hypot(x.base_twist[0], x.base_twist[1]),
                          float(x.base_drive_speed_mps))
        out["lift"] = max(out["lift"], abs(float(x.lift_pwm_duty)) + abs(float(
            x.lift_velocity_mps)))
        for side in SIDES:
            out[f"arm_{side}"] = max(out[f"arm_{side}"], float(x.arm_qd_max_radps[side]))
    for a, b in itertools.pairwise(samples):
        dt = float(b.t_s) - float(a.t_s)
        if dt > 0:
            for side in SIDES:
                v = abs(float(b.gripper_rad[side]) - float(a.gripper_rad[side])) / dt
                out[f"gripper_{side}"] = max(out[f"gripper_{side}"], v)
    return out


MOVED_ABOVE: Final[dict[str, float]] = {
    "base": BASE_REST_MPS, "lift": LIFT_REST_MPS, "arm_left": 0.05, "arm_right": 0.05,
    "gripper_left": GRIPPER_REST_RADPS, "gripper_right": GRIPPER_REST_RADPS}
"""Above these :func:`truth_motion` figures a device moved (the arms: the supervisor's own
``MOVING_RADPS``)."""


def moved(motion: Mapping[str, float]) -> list[str]:
    """The devices of a :func:`truth_motion` result that moved."""
    return [d for d, v in motion.items() if v > MOVED_ABOVE[d]]


CLIENT_KILL_DEVICES: Final[tuple[str, ...]] = ("base", "lift", "arm_left")
SUPERVISE_KILL_DEVICES: Final[tuple[str, ...]] = ("lift", "base", "arm_left", "arm_right",
                                                  "gripper_left", "gripper_right")


@dataclass(frozen=True)
class Tolerances:
    """What the acceptance asks of each result."""

    base_error_mm: float = 30.0
    lift_error_mm: float = 5.0
    ee_error_mm: float = 10.0
    lease_timeout_s: float = 0.5
    stop_s: float = 1.0  # each subsystem's stop (the base from 0.25 m/s at 1 m/s^2) plus truth
    watchdog_s: Mapping[str, float] = field(default_factory=watchdog_limits)
    """Per device, the stop its own watchdog allows after ``yor supervise`` is killed."""


def check_result(r: dict[str, Any], tol: Tolerances = Tolerances()) -> list[str]:
    """The problems with a remote demo result (``RemoteResult.to_dict()``); empty when it meets
    every tolerance."""
    p: list[str] = []

    def num(key: str) -> float | None:
        v = r.get(key)
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None

    for key, lim in (("base_error_mm", tol.base_error_mm), ("lift_error_mm", tol.lift_error_mm)):
        v = num(key)
        if v is None or not v <= lim:
            p.append(f"{key} = {r.get(key)} (limit {lim:g})")
    ee = r.get("ee_error_mm") or {}
    for side in SIDES:
        v = ee.get(side) if isinstance(ee, dict) else None
        if not isinstance(v, (int, float)) or not v <= tol.ee_error_mm:
            p.append(f"ee_error_mm.{side} = {v} (limit {tol.ee_error_mm:g})")
    for key in ("grip_succeeded", "nav_reached_goal"):
        if r.get(key) is not True:
            p.append(f"{key} = {r.get(key)}" + (f" ({r.get(key[:-9] + 'reason', '')})"
                                                 if key == "nav_reached_goal" else ""))
    p += _kill_problems(r, tol)
    if r.get("unauthenticated_frames_on_bus") != 0:
        p.append(f"unauthenticated_frames_on_bus = {r.get('unauthenticated_frames_on_bus')} "
                 "(must be 0)")
    if r.get("unauthenticated_refused") is not True:
        p.append("unauthenticated client not refused")
    p += _unauthenticated_problems(r.get("unauthenticated") or {})
    return p


def _unauthenticated_problems(u: Mapping[str, Any]) -> list[str]:
    """The measurement of ``unauthenticated_frames_on_bus`` itself: quiet baselines, nothing
    moved on ground truth, and a positive control that the count saw."""
    p: list[str] = []
    for when, counts in (u.get("baseline_motion_frames_by_bus") or {}).items():
        if any(counts.values()):
            p.append(f"unauthenticated: the runtime was not quiet {when} the attempts "
                     f"(motion frames {counts}): the count proves nothing")
    for when, devices in (u.get("moved_on_truth") or {}).items():
        if devices:
            p.append(f"unauthenticated: moved on ground truth {when} the attempts: "
                     f"{', '.join(devices)}")
    control = u.get("authorized_control_motion_frames_by_bus")
    if not isinstance(control, dict) or not sum(control.values()):
        p.append(f"unauthenticated: the authorized operator's control counted {control} "
                 "motion frames (must be > 0: else the count could not see a command)")
    return p


def _kill_problems(r: dict[str, Any], tol: Tolerances) -> list[str]:
    p: list[str] = []
    client_limit = tol.lease_timeout_s + tol.stop_s
    for key, devices, limits in (
            ("client_killed_to_stop_s", CLIENT_KILL_DEVICES,
             dict.fromkeys(CLIENT_KILL_DEVICES, client_limit)),
            ("supervise_killed_to_stop_s", SUPERVISE_KILL_DEVICES, tol.watchdog_s)):
        stops = r.get(key)
        if not isinstance(stops, dict) or not stops:
            p.append(f"{key}: not measured")
            continue
        for dev in devices:
            if dev not in stops:
                p.append(f"{key}.{dev}: not measured (not moving at the kill)")
                continue
            v, lim = stops[dev], limits[dev]
            if not isinstance(v, (int, float)) or not v <= lim:
                p.append(f"{key}.{dev} = {v} (limit {lim:g})")
    stops = r.get("supervise_killed_to_stop_s")
    if not isinstance(stops, dict) or not stops:
        return p
    k = r.get("supervise_kill") or {}

    def over(name: str, lim: float) -> None:
        v = k.get(name)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not v <= lim:
            p.append(f"supervise_kill.{name} = {v} (limit {lim:g})")

    if "lift" in stops:
        over("lift_duty_zero_s", tol.watchdog_s["lift_motor_off"])
    for side in SIDES:
        if f"arm_{side}" in stops:
            over(f"arm_{side}_ee_drift_1s_mm", ARM_DRIFT_1S_MM)
        if f"gripper_{side}" in stops:
            over(f"gripper_{side}_jaw_drift_1s_rad", JAW_DRIFT_1S_RAD)
            if k.get(f"gripper_{side}_torque_on_1s") is not True:
                p.append(f"supervise_kill.gripper_{side}_torque_on_1s = "
                         f"{k.get(f'gripper_{side}_torque_on_1s')} (the servo must keep its "
                         "torque and hold)")
    return p


def check_processes(r: dict[str, Any], tol: Tolerances = Tolerances()) -> list[str]:
    """The problems with the kill -9 rows only (``yor faults --processes``)."""
    return _kill_problems(r, tol)


def map_from_world(goal: Sequence[float], base_map: Sequence[float],
                   base_world: Sequence[float]) -> tuple[float, float, float]:
    """A world pose ``goal`` (x, y, yaw) in the frame where the base, at ``base_world`` in the
    world, is at ``base_map``: map_T_world = map_T_base * inverse(world_T_base)."""
    dyaw = float(base_map[2]) - float(base_world[2])
    c, s = math.cos(dyaw), math.sin(dyaw)
    dx, dy = float(goal[0]) - float(base_world[0]), float(goal[1]) - float(base_world[1])
    return (float(base_map[0]) + c * dx - s * dy, float(base_map[1]) + s * dx + c * dy,
            math.remainder(float(goal[2]) + dyaw, math.tau))


# The room's fixed shapes (hil_sim.nav_world): inner wall faces at +-3.0 m, the table's top
# x 0.30..0.90, y -0.60..0.60, the tally obstacles (name, kind, centre, half sizes).
ROOM_HALF_M: Final[float] = 3.0
TABLE_XY_M: Final[tuple[float, float, float, float]] = (0.30, 0.90, -0.60, 0.60)


def room_clearance(x: float, y: float) -> float:
    """Distance from (x, y) to the nearest wall, the table or a tally obstacle [m] (negative:
    inside one)."""
    from hil_sim.nav_world import _TALLY_OBSTACLES

    d = ROOM_HALF_M - max(abs(x), abs(y))
    boxes = [TABLE_XY_M] + [(cx - h[0], cx + h[0], cy - h[1], cy + h[1])
                            for _, kind, (cx, cy), h in _TALLY_OBSTACLES if kind == "box"]
    for x0, x1, y0, y1 in boxes:
        dx, dy = max(x0 - x, 0.0, x - x1), max(y0 - y, 0.0, y - y1)
        inside = x0 <= x <= x1 and y0 <= y <= y1
        d = min(d, -min(x - x0, x1 - x, y - y0, y1 - y) if inside else math.hypot(dx, dy))
    for _, kind, (cx, cy), h in _TALLY_OBSTACLES:
        if kind == "cylinder":
            d = min(d, math.hypot(x - cx, y - cy) - h[0])
    return d


def roomier_direction(pose: Sequence[float], reach_m: float = 0.6) -> float:
    """+1 or -1: along the base's body x, the way whose points out to ``reach_m`` keep more
    clearance from the room's walls and obstacles (where a kill test may drive)."""
    x, y, yaw = (float(v) for v in pose[:3])

    def worst(sign: float) -> float:
        return min(room_clearance(x + sign * t * math.cos(yaw), y + sign * t * math.sin(yaw))
                   for t in (0.1, 0.2, 0.3, 0.4, 0.5, reach_m))

    return 1.0 if worst(1.0) >= worst(-1.0) else -1.0


# -- the result -----------------------------------------------------------------------------------
@dataclass
class RemoteResult:
    base_error_mm: float | None = None
    base_drive: dict[str, Any] = field(default_factory=dict)
    lift_error_mm: float | None = None
    lift_target_m: float | None = None
    ee_error_mm: dict[str, float] = field(default_factory=dict)
    grip_succeeded: bool = False
    grip: dict[str, Any] = field(default_factory=dict)
    nav_reached_goal: bool = False
    nav_reason: str = ""
    nav: dict[str, Any] = field(default_factory=dict)
    client_killed_to_stop_s: dict[str, float | None] = field(default_factory=dict)
    client_kill: dict[str, Any] = field(default_factory=dict)
    supervise_killed_to_stop_s: dict[str, float | None] = field(default_factory=dict)
    supervise_kill: dict[str, Any] = field(default_factory=dict)
    unauthenticated_frames_on_bus: int | None = None
    unauthenticated_refused: bool = False
    unauthenticated: dict[str, Any] = field(default_factory=dict)
    lease_timeout_s: float = 0.0
    order: str = ""
    steps_s: dict[str, float] = field(default_factory=dict)
    wall_time_s: float = 0.0
    recoveries: list[str] = field(default_factory=list)
    """Subsystems enabled again, leases re-acquired during the run (a loaded machine)."""
    workdir: str = ""
    errors: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.errors and not self.problems

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = _rounded(asdict(self))
        d["ok"] = self.ok
        return d


def _fmt(v: Any, unit: str = "") -> str:
    if v is None:
        return "not measured"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return f"{v:.3g}{unit}" if abs(v) < 1 else f"{v:.1f}{unit}"
    return f"{v}{unit}"


def remote_lines(d: dict[str, Any]) -> list[str]:
    """One line per result of ``RemoteResult.to_dict()`` (``yor demo remote`` without --json)."""
    lines = [f"base 1 m drive: error {_fmt(d.get('base_error_mm'), ' mm')} on the plant",
             f"lift to {_fmt(d.get('lift_target_m'), ' m')}: error "
             f"{_fmt(d.get('lift_error_mm'), ' mm')}"]
    ee = d.get("ee_error_mm") or {}
    lines.append("EE targets relative to the lift top: error " + ", ".join(
        f"{s} {_fmt(ee.get(s), ' mm')}" for s in SIDES))
    g = d.get("grip") or {}
    lines.append(f"grip: {'succeeded' if d.get('grip_succeeded') else 'FAILED'} (box raised "
                 f"{_fmt(g.get('box_raised_mm'), ' mm')}, slip "
                 f"{_fmt(g.get('box_slip_mm'), ' mm')})")
    nav = "reached" if d.get("nav_reached_goal") else f"NOT reached ({d.get('nav_reason')})"
    lines.append(f"navigate_to around {NAV_OBSTACLE}: {nav}")
    lease = d.get("lease_timeout_s") or 0.5
    limits = {"client_killed_to_stop_s": dict.fromkeys(CLIENT_KILL_DEVICES, lease + 1.0),
              "supervise_killed_to_stop_s": {**watchdog_limits(), **(
                  (d.get("supervise_kill") or {}).get("limits_s") or {})}}
    for key, what in (("client_killed_to_stop_s", "kill -9 of the client: stopped after"),
                      ("supervise_killed_to_stop_s", "kill -9 of yor supervise: stopped after")):
        stops = d.get(key) or {}
        lines.append(f"{what} " + (", ".join(
            f"{k} {_fmt(v, ' s')}" + (f" (limit {limits[key][k]:.2f} s)" if k in limits[key]
                                      else "") for k, v in stops.items()) or "not measured"))
    u = d.get("unauthenticated") or {}
    base_lines = u.get("baseline_motion_frames_by_bus") or {}
    control = u.get("authorized_control_motion_frames_by_bus")
    quiet = ", ".join(f"{k} {sum(v.values())}" for k, v in base_lines.items()) or "not measured"
    seen = "not measured" if not isinstance(control, dict) else str(sum(control.values()))
    lines.append(f"unauthenticated clients (127.0.0.2, CURVE): refused "
                 f"{_fmt(d.get('unauthenticated_refused'))}, motion frames on the buses "
                 f"{_fmt(d.get('unauthenticated_frames_on_bus'))} (the same count without a "
                 f"client: {quiet}; the authorized operator's commands: {seen})")
    lines.append(f"wall time {_fmt(d.get('wall_time_s'), ' s')}"
                 + (f"; working directory {d['workdir']}" if d.get("workdir") else ""))
    for e in d.get("errors") or []:
        lines.append(f"error: {e}")
    for p in d.get("problems") or []:
        lines.append(f"out of tolerance: {p}")
    lines.append("remote demo: " + ("ok" if d.get("ok") else "FAILED"))
    return lines


def _rounded(v: Any) -> Any:
    if isinstance(v, float):
        return round(v, 4) if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _rounded(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_rounded(x) for x in v]
    return v


PROCESS_FAULTS: Final[dict[str, str]] = {
    "client_killed": "kill -9 of a client mid-motion: its lease expires, the supervisor stops "
                     "what it held (ground truth of yor sim)",
    "supervise_killed": "kill -9 of yor supervise mid-motion: the device's own watchdog stops it "
                        "(ground truth of yor sim)",
}


def process_rows(r: RemoteResult, tol: Tolerances | None = None) -> list[Any]:
    """The kill -9 rows of the fault matrix (:class:`hil_sim.fault_matrix.Row`, one trial each,
    one row per device) from a run's measurements; a device over its limit (``tol``: the
    lease timeout plus its stop, or its own watchdog's), holding badly or not measured has the
    problem as its trial's error."""
    from hil_sim.fault_matrix import Row, Trial

    if tol is None:  # the limits the run measured against (its configuration's)
        tol = Tolerances(lease_timeout_s=r.lease_timeout_s or 0.5, watchdog_s={
            **watchdog_limits(), **(r.supervise_kill.get("limits_s") or {})})
    problems = _kill_problems(r.to_dict(), tol)
    rows = []
    for fault, stops, detail, devices, prefixes in (
            ("client_killed", r.client_killed_to_stop_s, r.client_kill, CLIENT_KILL_DEVICES,
             ("client_killed_to_stop_s",)),
            ("supervise_killed", r.supervise_killed_to_stop_s, r.supervise_kill,
             SUPERVISE_KILL_DEVICES, ("supervise_killed_to_stop_s", "supervise_kill."))):
        if not stops:
            step = {"client_killed": "client_kill", "supervise_killed": "supervise_kill"}[fault]
            err = next((e for e in r.errors if e.startswith(step)), "; ".join(r.errors))
            rows.append(Row(fault, "-", PROCESS_FAULTS[fault],
                            [Trial(fault, 0, error=err or "not measured")]))
            continue
        for dev in devices:
            t = stops.get(dev)
            trial = Trial(fault, 0, stopped_s=t, recovered=bool(detail.get("recovered")),
                          motor_off_s=detail.get("lift_duty_zero_s") if dev == "lift" else None)
            mine = [q for q in problems if q.startswith(prefixes) and dev in q]
            if t is None and dev in stops:
                mine.insert(0, f"{dev} not stopped within {STOP_WATCH_S:g} s")
            trial.error = "; ".join(mine)
            rows.append(Row(fault, dev, PROCESS_FAULTS[fault], [trial]))
    return rows
