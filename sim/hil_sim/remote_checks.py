"""``yor demo remote``'s results and their checks (:mod:`hil_sim.remote_demo` measures them):
the result object and its lines, the tolerances, the frame classifier of the bus tap, stop times
from ground-truth series, the working configuration, the fault-matrix rows of the two kills."""

from __future__ import annotations

import itertools
import json
import math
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
def free_ports(n: int, host: str = "127.0.0.1") -> list[int]:
    """``n`` distinct TCP ports free on ``host`` now (bound together, then released)."""
    if not 1 <= n <= 64:
        raise ValueError(f"free_ports: n = {n} must be 1..64")
    socks = [socket.socket(socket.AF_INET, socket.SOCK_STREAM) for _ in range(n)]
    try:
        for s in socks:
            s.bind((host, 0))
        return [int(s.getsockname()[1]) for s in socks]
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


def new_command_frames(before: Mapping[Any, int], after: Mapping[Any, int],
                       baselines: Sequence[Mapping[Any, int]]) -> dict[str, int]:
    """Per bus, the command frames seen between the ``before`` and ``after`` pattern counts
    ((bus, arbitration ID, data) -> count) whose ID and data never occur in any baseline window
    (each a difference of counts too): frames the runtime's own periodic traffic (e.g. an arm's
    hold stream while DISABLED) does not explain."""
    known = {k for b in baselines for k, n in b.items() if n > 0}
    out: dict[str, int] = {}
    for k, n in after.items():
        d = n - before.get(k, 0)
        bus = k[0]
        out.setdefault(bus, 0)
        if d > 0 and k not in known:
            out[bus] += d
    return out


def window(before: Mapping[Any, int], after: Mapping[Any, int]) -> dict[Any, int]:
    """The counts between two snapshots."""
    return {k: n - before.get(k, 0) for k, n in after.items() if n - before.get(k, 0) > 0}


@dataclass(frozen=True)
class Tolerances:
    """What the acceptance asks of each result."""

    base_error_mm: float = 30.0
    lift_error_mm: float = 5.0
    ee_error_mm: float = 10.0
    lease_timeout_s: float = 0.5
    stop_s: float = 1.0  # each subsystem's stop (the base from 0.25 m/s at 1 m/s^2) plus truth
    device_watchdog_s: float = 1.0  # the slowest device watchdog (lift 250 ms) plus its stop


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
    for key, lim in (("client_killed_to_stop_s", tol.lease_timeout_s + tol.stop_s),
                     ("supervise_killed_to_stop_s", tol.device_watchdog_s)):
        stops = r.get(key)
        if not isinstance(stops, dict) or not stops:
            p.append(f"{key}: not measured")
            continue
        for dev, v in stops.items():
            if not isinstance(v, (int, float)) or not v <= lim:
                p.append(f"{key}.{dev} = {v} (limit {lim:g})")
    if r.get("unauthenticated_frames_on_bus") != 0:
        p.append(f"unauthenticated_frames_on_bus = {r.get('unauthenticated_frames_on_bus')} "
                 "(must be 0)")
    if r.get("unauthenticated_refused") is not True:
        p.append("unauthenticated client not refused")
    return p


def check_processes(r: dict[str, Any], tol: Tolerances = Tolerances()) -> list[str]:
    """The problems with the kill -9 rows only (``yor faults --processes``)."""
    return [p for p in check_result(r, tol)
            if p.startswith(("client_killed_to_stop_s", "supervise_killed_to_stop_s"))]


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
    for key, what in (("client_killed_to_stop_s", "kill -9 of the client: stopped after"),
                      ("supervise_killed_to_stop_s", "kill -9 of yor supervise: stopped after")):
        stops = d.get(key) or {}
        lines.append(f"{what} " + (", ".join(f"{k} {_fmt(v, ' s')}" for k, v in stops.items())
                                   or "not measured"))
    lines.append(f"unauthenticated clients (127.0.0.2, CURVE): refused "
                 f"{_fmt(d.get('unauthenticated_refused'))}, command frames on the buses "
                 f"{_fmt(d.get('unauthenticated_frames_on_bus'))}")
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


def process_rows(r: RemoteResult) -> list[Any]:
    """The kill -9 rows of the fault matrix (:class:`hil_sim.fault_matrix.Row`, one trial each)
    from a run's measurements."""
    from hil_sim.fault_matrix import Row, Trial

    rows = []
    for fault, stops, detail in (
            ("client_killed", r.client_killed_to_stop_s, r.client_kill),
            ("supervise_killed", r.supervise_killed_to_stop_s, r.supervise_kill)):
        if not stops:
            step = {"client_killed": "client_kill", "supervise_killed": "supervise_kill"}[fault]
            err = next((e for e in r.errors if e.startswith(step)), "; ".join(r.errors))
            rows.append(Row(fault, "-", PROCESS_FAULTS[fault],
                            [Trial(fault, 0, error=err or "not measured")]))
            continue
        for dev, t in stops.items():
            trial = Trial(fault, 0, stopped_s=t, recovered=bool(detail.get("recovered")),
                          motor_off_s=detail.get("lift_duty_zero_s") if dev == "lift" else None)
            if t is None:
                trial.error = f"{dev} not stopped within {STOP_WATCH_S:g} s"
            rows.append(Row(fault, dev, PROCESS_FAULTS[fault], [trial]))
    return rows


