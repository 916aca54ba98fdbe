"""``yor demo hold``: the paper's whole-body coordination experiment in simulation -- an end
effector held still in the world while the base translates sideways and turns (and, with
``--with-lift``, while the lift moves too).

Three processes, as ``yor demo remote`` (whose process handling this reuses): ``yor sim`` (the
emulated devices, its simulated SLAM with the tally demo's noise model streaming to the runtime,
and the ground truth), ``yor supervise --sim`` (the runtime: the fused pose, the 120 Hz hold
loop), and this process as the client. The steps:

1. the base, the lift and the left arm enabled (``yor sim --depth-rate 0``: SLAM poses, no depth
   clouds, so no mapping); the left arm to the teleop home pose (0.30 m
   ahead of the lift top, 0.25 m to its side, 10 cm below, pointing down), the lift to 1.00 m
   (the EE then 0.90 m above the floor: clear of the table in front, whose top is at 0.72 m --
   at 0.80 m the home pose was in the table and the arm pressed on it, short of its home);
2. ``arm_hold_world("left")``: the EE's world pose fixed by the runtime;
3. the base, by velocity commands: 16 cm to its right and back (8 cm/s), then 0.4 rad to the
   left and back (0.2 rad/s); with ``--with-lift`` the lift is asked up at 2 cm/s for the 2 s of
   the second sideways move (it rises ~2.6 cm: above the highest travel seen since homing the
   firmware moves no faster than its homing speed, ~12 mm/s);
4. the hold ended; the result from the simulator's ground truth (the EE site in the world, at
   the simulator's rate): ``ee_world_deviation_mm`` (the largest distance from where the EE was
   when the hold began, per arm held, and per phase), ``ee_world_rotation_deg`` (the largest
   rotation), ``base_travel_m`` (the base's true path length), ``base_rotation_rad`` and
   ``sim_real_time_factor`` (how fast `yor sim`'s world ran: below 0.9 the figure is the loaded
   simulator's as much as the hold's, said in ``problems``), and ``ee_world_deviation_on_plant_mm``
   (the same with the EE placed on the base and lift plants' pose, :func:`ee_on_plant`: the
   hold's own error without the MuJoCo world's lag behind the plant);
5. with ``--reach``: ``arm_pose_world("left", ...)``, a world target ``REACH_SIDE_M`` (40 cm) to
   the base's left of where the EE is, beyond the arm's reach from where the base stands: the
   runtime's whole-body reach (base, lift and both arms, the right arm's EE kept where it is in
   the world) moves the base for it; ``reach`` in the result, on the ground truth: whether and
   how soon the EE came within ``REACH_TOLERANCE_M`` of the target (``reached``; the run's ``ok``
   needs it), its distance once the base came to rest (``ee_error_mm``, a problem when beyond
   the tolerance) and its smallest, the base's travel and the right EE's largest and final
   distance from where it was, also on the plants' pose (the map frame of the target is the
   fused pose's: the SLAM's error at the end is in the figure).

The demo's private configuration raises the arms' feedback timeout from 0.05 s to 0.15 s
(``arm_feedback_timeout_s`` in the result; see ``ARM_FEEDBACK_TIMEOUT_S``). Paper: 16 mm. The
goal here: <= 10 mm. Nothing is asserted beyond the result's ``ok`` (every
step done, no error); ``problems`` lists a deviation above the goal.
"""

from __future__ import annotations

import functools
import itertools
import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from hil_sim.remote_demo import RemoteDemo, _cleanup, _sigterm_raises
from hil_sim.remote_procs import RemoteDemoError, _pose7, acquire, quat_down

__all__ = ["GOAL_MM", "HoldResult", "arm_timeout_template", "ee_on_plant", "hold_lines",
           "run_hold_demo"]

GOAL_MM: Final[float] = 10.0
HOME_LIFT_TOP: Final[tuple[float, float, float]] = (0.30, 0.25, -0.10)
LIFT_HEIGHT_M: Final[float] = 1.00
SIDE_SPEED_MPS: Final[float] = 0.08
SIDE_TIME_S: Final[float] = 2.0
YAW_RATE_RADPS: Final[float] = 0.2
YAW_TIME_S: Final[float] = 2.0
LIFT_SPEED_MPS: Final[float] = 0.02
SETTLE_S: Final[float] = 1.0
COMMAND_PERIOD_S: Final[float] = 0.05
# The arms' feedback timeout in this demo's private configuration: `yor sim` on a 2-core machine
# stalls a PiPER's feedback past the shipped 50 ms several times a minute (measured: 45 latched
# faults in 2 min), each ending the hold; the deviation measured does not depend on it.
SHIPPED_ARM_FEEDBACK_TIMEOUT_S: Final[float] = 0.05
ARM_FEEDBACK_TIMEOUT_S: Final[float] = 0.15
LEASE_S: Final[float] = 5.0
SIM_SLOW_BELOW: Final[float] = 0.9  # see HoldResult.sim_real_time_factor
# --reach: the world target, this far to the base's left of the EE. From the teleop home the left
# arm alone reaches ~0.28 m to its side pointing down (ArmIK from the home pose: 0.30 m ->
# 1.2 mm short, 0.40 m -> 65 mm short), so the base has to move for it.
REACH_SIDE_M: Final[float] = 0.40
REACH_TOLERANCE_M: Final[float] = 0.010  # reached: the true EE this close to the target
REACH_TIMEOUT_S: Final[float] = 45.0
REACH_STILL_S: Final[float] = 1.0  # came within tolerance, then the base at rest this long: over


@dataclass
class HoldResult:
    ok: bool = False
    seed: int = 0
    with_lift: bool = False
    arms_held: list[str] = field(default_factory=lambda: ["left"])
    ee_world_deviation_mm: dict[str, float] = field(default_factory=dict)
    ee_world_deviation_p95_mm: dict[str, float] = field(default_factory=dict)
    # The same with the EE placed on the base and lift plants' pose (ee_on_plant): the hold's own
    # error without the MuJoCo world's lag behind the plant.
    ee_world_deviation_on_plant_mm: dict[str, float] = field(default_factory=dict)
    ee_world_rotation_deg: dict[str, float] = field(default_factory=dict)
    phase_deviation_mm: dict[str, float] = field(default_factory=dict)
    base_travel_m: float = 0.0
    base_rotation_rad: float = 0.0
    lift_travel_m: float = 0.0
    hold_ended_early: str = ""
    # --reach: target_offset_m, reached, seconds_to_reach, ee_error_mm (at the end),
    # ee_error_min_mm, base_travel_m, right_ee_moved_mm / right_ee_final_mm (the other arm's EE,
    # kept in the world: its largest distance from where it was, and at the end);
    # ee_error_on_plant_mm and right_ee_moved_on_plant_mm: the same on the plants' pose.
    reach: dict[str, Any] = field(default_factory=dict)
    samples: int = 0
    # Simulated seconds of the arms' world per second of the wall clock during the hold: below
    # ~0.9 `yor sim` could not keep up (a loaded machine) and its world lags the base plant, which
    # runs on a thread of its own, so the EE trails the base by the lag (SIM_SLOW_BELOW).
    sim_real_time_factor: float = 0.0
    arm_feedback_timeout_s: float = 0.05
    goal_mm: float = GOAL_MM
    paper_mm: float = 16.0
    wall_time_s: float = 0.0
    workdir: str = ""
    errors: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def arm_timeout_template(workdir: Path) -> Path:
    """The shipped robot.toml with ``[arms] feedback_timeout_s`` at ARM_FEEDBACK_TIMEOUT_S, in
    ``workdir`` (the demos' private configuration; see ARM_FEEDBACK_TIMEOUT_S)."""
    from yor_host.core.resources import package_path

    workdir.mkdir(parents=True, exist_ok=True)
    text = package_path("yor_host", "data/robot.toml").read_text()
    arms = text.index("[arms]")
    old = f"feedback_timeout_s = {SHIPPED_ARM_FEEDBACK_TIMEOUT_S!r}"
    at = text.index(old, arms)
    template = workdir / "robot.template.toml"
    template.write_text(text[:at] + f"feedback_timeout_s = {ARM_FEEDBACK_TIMEOUT_S!r}"
                        + text[at + len(old):])
    return template


@functools.cache
def _lift_top_in_base_m() -> Callable[[float], np.ndarray]:
    """YOR's MJCF's lift top in the base frame at a travel (the model loaded once)."""
    from yor_host.arm.model import YorModel

    return YorModel.load().lift_top_in_base_m


def ee_on_plant(tr: Any, side: str) -> np.ndarray:
    """The EE's world position with the body where the base plant and the lift plant are (the
    pose the runtime's odometry and SLAM see): the plant's (x, y, yaw), the lift top above the
    base at the lift's travel (YOR's MJCF), the EE relative to the lift top as MuJoCo has it
    (the arm's joints). MuJoCo's own ``ee_world`` puts it on the MuJoCo world's base, which
    follows the plant a step behind -- while `yor sim` runs below real time, centimetres behind
    a moving base. At rest the two agree (measured: within 0.4 mm)."""
    from yor_host.arm.world_hold import world_t_base

    x, y, yaw = (float(v) for v in tr.base_pose)
    base_t_top = np.eye(4)
    base_t_top[:3, 3] = _lift_top_in_base_m()(float(tr.lift_height_m))
    out: np.ndarray = (world_t_base(x, y, yaw) @ base_t_top @ _pose7(tr.ee_lift_top[side]))[:3, 3]
    return out


def _path_length_m(poses: np.ndarray) -> float:
    """The length of the planar path through ``poses`` ((N, 3): x, y, yaw)."""
    return float(np.sum(np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1]))))


def _rot_deg(qa: np.ndarray, qb: np.ndarray) -> float:
    d = abs(float(np.dot(qa / np.linalg.norm(qa), qb / np.linalg.norm(qb))))
    return math.degrees(2.0 * math.acos(min(1.0, d)))


class HoldDemo(RemoteDemo):
    """The demo (module docstring), on :class:`hil_sim.remote_demo.RemoteDemo`'s processes."""

    def __init__(self, workdir: Path, say: Callable[[str], None], seed: int = 0,
                 with_lift: bool = False, reach: bool = False) -> None:
        super().__init__(workdir, say, seed, arm_timeout_template(workdir))
        self.reach = reach
        # SLAM poses but no depth clouds: a hold needs the fused pose, not the map, and the
        # mapping's CPU (the clouds, the mapper) only loads the 2-core machine the three
        # processes share (a loaded `yor sim` steps its world in bursts, which the EE then
        # trails).
        self.sim_args = ["--depth-rate", "0"]
        self.hold = HoldResult(seed=seed, with_lift=with_lift,
                               arm_feedback_timeout_s=ARM_FEEDBACK_TIMEOUT_S)

    def run_hold(self) -> HoldResult:
        r = self.hold
        t0 = time.monotonic()
        try:
            self.start_sim(sensors=True)
            self.start_supervise()
            from yor_client.client import RobotClient

            with RobotClient("127.0.0.1", ports=self.ports, timeout_s=2.0) as c:
                need = ["base", "lift", "arm_left"] + (["arm_right"] if self.reach else [])
                self.enable_all(c, need)
                self.keeper = acquire(c, need, LEASE_S)
                self._prepare_pose(c)
                self._held_run(c)
                if self.reach:
                    self._reach(c)
                self.keeper.stop()
                c.stop()
                c.release()
            r.ok = not r.errors and not r.hold_ended_early and (
                not self.reach or bool(r.reach.get("reached")))
        except Exception as e:  # reported; the processes are stopped below
            r.errors.append(f"{type(e).__name__}: {e}")
        finally:
            r.wall_time_s = time.monotonic() - t0
            self.close()
        self._judge()
        return r

    def _judge(self) -> None:
        """The result's problems: a deviation above the goal, a simulator that fell behind."""
        r = self.hold
        for side, mm in r.ee_world_deviation_mm.items():
            if mm > GOAL_MM:
                r.problems.append(f"{side} EE moved {mm:.1f} mm in the world (goal <= "
                                  f"{GOAL_MM:g} mm)")
        if self.reach and r.reach and not r.reach.get("reached"):
            r.problems.append(f"the whole-body reach did not bring the EE within "
                              f"{REACH_TOLERANCE_M * 1000:g} mm of its world target in "
                              f"{REACH_TIMEOUT_S:g} s (closest "
                              f"{r.reach['ee_error_min_mm']:.1f} mm)")
        elif self.reach and r.reach and r.reach["ee_error_mm"] > REACH_TOLERANCE_M * 1000:
            r.problems.append(f"the EE came within {REACH_TOLERANCE_M * 1000:g} mm of its world "
                              f"target but came to rest {r.reach['ee_error_mm']:.1f} mm from it "
                              "(the runtime ends the reach within 5 mm with the base at rest; "
                              "what is left is the arms' and the base's stops)")
        if r.samples and r.sim_real_time_factor < SIM_SLOW_BELOW:
            r.problems.append(f"`yor sim`'s world ran at {r.sim_real_time_factor:.2f}x real time "
                              "during the hold (a loaded machine): its MuJoCo base then lags the "
                              "base plant and the EE with it, so the deviation measures the "
                              "simulator's lag as much as the hold")

    def _prepare_pose(self, c: Any) -> None:
        assert self.truth is not None
        self.lift_target_m = LIFT_HEIGHT_M
        self.step_lift(c)  # homed, then to LIFT_HEIGHT_M (yor demo remote's step)
        home = list(HOME_LIFT_TOP)
        self._send(c, "arm_pose", "left", home, quat_down("left"))

        def there(s: Any) -> bool:
            arm = s.arms.get("left")
            return arm is not None and float(np.linalg.norm(np.asarray(arm.ee_pos) - home)) < 0.003

        def again() -> None:
            self._send(c, "arm_pose", "left", home, quat_down("left"))

        self._wait(c, there, 60.0, "the left arm at its home", need=["base", "lift", "arm_left"],
                   resend=again)
        time.sleep(SETTLE_S)
        self.say(f"left arm at its home pose, lift at {LIFT_HEIGHT_M:.2f} m: holding its EE in "
                 "the world")

    def _drive(self, c: Any, vx: float, vy: float, omega: float, lift_mps: float,
               seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._check()
            self._send(c, "base_velocity", vx, vy, omega)
            if lift_mps:
                self._send(c, "lift_velocity", lift_mps)
            time.sleep(COMMAND_PERIOD_S)
        self._send(c, "base_velocity", 0.0, 0.0, 0.0)
        if lift_mps:
            self._send(c, "lift_velocity", 0.0)

    def _held_run(self, c: Any) -> None:
        assert self.truth is not None
        r = self.hold
        lift = LIFT_SPEED_MPS if r.with_lift else 0.0
        phases: list[tuple[str, tuple[float, float, float, float, float]]] = [
            ("right", (0.0, -SIDE_SPEED_MPS, 0.0, 0.0, SIDE_TIME_S)),
            ("back_left", (0.0, SIDE_SPEED_MPS, 0.0, lift, SIDE_TIME_S)),
            ("turn_left", (0.0, 0.0, YAW_RATE_RADPS, 0.0, YAW_TIME_S)),
            ("turn_back", (0.0, 0.0, -YAW_RATE_RADPS, 0.0, YAW_TIME_S))]
        ref = self.truth.next()
        with self.truth.record() as buf:
            self._send(c, "arm_hold_world", "left", True)
            marks: list[tuple[str, float]] = []
            for name, (vx, vy, om, lv, secs) in phases:
                marks.append((name, time.monotonic()))
                self._drive(c, vx, vy, om, lv, secs)
                time.sleep(SETTLE_S)  # the base at rest, the hold still on
                self._ended_early(c)
            marks.append(("end", time.monotonic()))
            self._send(c, "arm_hold_world", "left", False)
        self._measure(ref, buf, marks)

    def _reach(self, c: Any) -> None:
        """Step 5 of the module docstring."""
        assert self.truth is not None
        r = self.hold
        tr = self.truth.next()
        p0 = np.asarray(tr.ee_world["left"][:3])
        quat = [float(v) for v in tr.ee_world["left"][3:]]
        right0 = np.asarray(tr.ee_world["right"][:3])
        yaw = float(tr.base_pose[2])
        target = p0 + REACH_SIDE_M * np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        self.say(f"whole-body reach: the left EE to {np.round(target, 3).tolist()} m in the "
                 f"world, {REACH_SIDE_M * 100:.0f} cm to the base's left")
        t0 = time.monotonic()
        came: float | None = None  # when the true EE first came within REACH_TOLERANCE_M
        still_since: float | None = None
        with self.truth.record() as buf:
            self._send(c, "arm_pose_world", "left", target.tolist(), quat)
            while time.monotonic() - t0 < REACH_TIMEOUT_S:
                self._check()
                time.sleep(0.1)
                if not buf:
                    continue
                now, last = buf[-1]
                err = float(np.linalg.norm(np.asarray(last.ee_world["left"][:3]) - target))
                if came is None and err < REACH_TOLERANCE_M:
                    came = now
                if max(abs(v) for v in last.base_twist) < 0.005:
                    still_since = now if still_since is None else still_since
                else:
                    still_since = None
                # Over once it came and the base has been at rest since (its stop included).
                if came is not None and still_since is not None and now - still_since >= \
                        REACH_STILL_S:
                    break
            self._ended_early(c, holding=False)
            samples = list(buf)
        if not samples:
            raise RemoteDemoError("no ground truth recorded during the reach")
        errs = np.array([np.linalg.norm(np.asarray(x.ee_world["left"][:3]) - target)
                         for _t, x in samples]) * 1000.0
        poses = np.array([x.base_pose for _t, x in samples])
        right = [float(np.linalg.norm(np.asarray(x.ee_world["right"][:3]) - right0)) * 1000.0
                 for _t, x in samples]
        right0_plant = ee_on_plant(tr, "right")
        right_plant = [float(np.linalg.norm(ee_on_plant(x, "right") - right0_plant)) * 1000.0
                       for _t, x in samples]
        target_plant = ee_on_plant(tr, "left") + (target - p0)
        first = next((t for (t, _x), e in zip(samples, errs, strict=True)
                      if e < REACH_TOLERANCE_M * 1000.0), None)
        r.reach = {"target_offset_m": REACH_SIDE_M, "reached": first is not None,
                   "seconds_to_reach": None if first is None else first - samples[0][0],
                   "ee_error_mm": float(errs[-1]), "ee_error_min_mm": float(errs.min()),
                   "base_travel_m": _path_length_m(poses),
                   "right_ee_moved_mm": max(right), "right_ee_final_mm": right[-1],
                   "ee_error_on_plant_mm": float(np.linalg.norm(
                       ee_on_plant(samples[-1][1], "left") - target_plant)) * 1000.0,
                   "right_ee_moved_on_plant_mm": max(right_plant)}

    def _ended_early(self, c: Any, holding: bool = True) -> None:
        """The left arm still enabled, and (``holding``) its world hold still running: the
        state's ``world_holds`` (a held target refused ends it, the arm enabled)."""
        s = c.latest
        if s is not None and s.subsystems["arm_left"].state != "enabled":
            self.hold.hold_ended_early = (f"arm_left {s.subsystems['arm_left'].state}: "
                                          f"{s.subsystems['arm_left'].latched}")
        elif holding and s is not None and "left" not in s.world_holds:
            self.hold.hold_ended_early = ("the runtime's world hold of the left EE ended (a held "
                                          "target refused: the supervise log says why)")
        else:
            return
        raise RemoteDemoError(f"the hold ended early: {self.hold.hold_ended_early}")

    def _measure(self, ref: Any, buf: list[tuple[float, Any]],
                 marks: list[tuple[str, float]]) -> None:
        r = self.hold
        if not buf:
            raise RemoteDemoError("no ground truth recorded during the hold")
        p0 = np.asarray(ref.ee_world["left"][:3])
        q0 = np.asarray(ref.ee_world["left"][3:])
        dev = np.array([float(np.linalg.norm(np.asarray(tr.ee_world["left"][:3]) - p0))
                        for _t, tr in buf]) * 1000.0
        rot = [_rot_deg(np.asarray(tr.ee_world["left"][3:]), q0) for _t, tr in buf]
        r.samples = len(buf)
        r.ee_world_deviation_mm = {"left": float(dev.max())}
        r.ee_world_deviation_p95_mm = {"left": float(np.percentile(dev, 95))}
        r.ee_world_rotation_deg = {"left": float(max(rot))}
        p0_plant = ee_on_plant(ref, "left")
        r.ee_world_deviation_on_plant_mm = {"left": max(
            float(np.linalg.norm(ee_on_plant(tr, "left") - p0_plant)) for _t, tr in buf) * 1000.0}
        ts = np.array([t for t, _tr in buf])
        for (name, t_a), (_next, t_b) in itertools.pairwise(marks):
            sel = dev[(ts >= t_a) & (ts < t_b)]
            if sel.size:
                r.phase_deviation_mm[name] = float(sel.max())
        poses = np.array([tr.base_pose for _t, tr in buf])
        r.base_travel_m = _path_length_m(poses)
        yaw = np.unwrap(poses[:, 2])
        r.base_rotation_rad = float(np.sum(np.abs(np.diff(yaw))))
        lifts = np.array([tr.lift_height_m for _t, tr in buf])
        r.lift_travel_m = float(lifts.max() - lifts.min())
        wall = float(ts[-1] - ts[0])
        if wall > 0:
            r.sim_real_time_factor = float(buf[-1][1].sim_time_s - buf[0][1].sim_time_s) / wall


def run_hold_demo(say: Callable[[str], None] = lambda s: None, seed: int = 0,
                  with_lift: bool = False, keep: bool = False,
                  reach: bool = False) -> HoldResult:
    wd = Path(tempfile.mkdtemp(prefix="yor-hold-"))
    demo = HoldDemo(wd, say, seed, with_lift, reach)
    try:
        with _sigterm_raises():
            r = demo.run_hold()
    finally:
        demo.close()
    _cleanup(r, wd, keep=keep)  # type: ignore[arg-type]
    return r


def hold_lines(obj: dict[str, Any]) -> list[str]:
    lines = [f"EE held in the world while the base moved {obj['base_travel_m']:.2f} m and "
             f"turned {obj['base_rotation_rad']:.2f} rad" + (
                 f", the lift {obj['lift_travel_m'] * 1000:.0f} mm" if obj["with_lift"] else "")]
    for side, mm in obj["ee_world_deviation_mm"].items():
        lines.append(f"  {side}: at most {mm:.1f} mm from where it was (p95 "
                     f"{obj['ee_world_deviation_p95_mm'][side]:.1f} mm), rotated at most "
                     f"{obj['ee_world_rotation_deg'][side]:.2f} deg; paper {obj['paper_mm']:g} "
                     f"mm, goal <= {obj['goal_mm']:g} mm")
    for side, mm in obj.get("ee_world_deviation_on_plant_mm", {}).items():
        lines.append(f"  {side}, the EE placed on the base plant's pose (without the MuJoCo "
                     f"world's lag): at most {mm:.1f} mm")
    for name, mm in obj["phase_deviation_mm"].items():
        lines.append(f"    {name}: {mm:.1f} mm")
    if obj.get("reach"):
        x = obj["reach"]
        when = ("" if x["seconds_to_reach"] is None else
                f" within {REACH_TOLERANCE_M * 1000:g} mm after {x['seconds_to_reach']:.1f} s;")
        lines.append(f"  whole-body reach {x['target_offset_m'] * 100:.0f} cm to the side:{when} "
                     f"the EE {x['ee_error_mm']:.1f} mm from its world target at the end "
                     f"(closest {x['ee_error_min_mm']:.1f} mm), the base moved "
                     f"{x['base_travel_m']:.2f} m, the right EE at most "
                     f"{x['right_ee_moved_mm']:.1f} mm from where it was "
                     f"({x['right_ee_final_mm']:.1f} mm at the end); on the base plant's "
                     f"pose: the EE {x['ee_error_on_plant_mm']:.1f} mm from its target, the "
                     f"right EE at most {x['right_ee_moved_on_plant_mm']:.1f} mm")
    if obj.get("sim_real_time_factor"):
        lines.append(f"  the simulator's world at {obj['sim_real_time_factor']:.2f}x real time")
    lines += [f"error: {e}" for e in obj["errors"]] + [f"problem: {p}" for p in obj["problems"]]
    return lines
