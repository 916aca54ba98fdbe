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
   left and back (0.2 rad/s); with ``--with-lift`` the lift rises 4 cm (2 cm/s) during the second
   sideways move;
4. the hold ended; the result from the simulator's ground truth (the EE site in the world, at
   the simulator's rate): ``ee_world_deviation_mm`` (the largest distance from where the EE was
   when the hold began, per arm held, and per phase), ``ee_world_rotation_deg`` (the largest
   rotation), ``base_travel_m`` (the base's true path length), ``base_rotation_rad`` and
   ``sim_real_time_factor`` (how fast `yor sim`'s world ran: below 0.9 the figure is the loaded
   simulator's as much as the hold's, said in ``problems``).

The demo's private configuration raises the arms' feedback timeout from 0.05 s to 0.15 s
(``arm_feedback_timeout_s`` in the result; see ``ARM_FEEDBACK_TIMEOUT_S``). Paper: 16 mm. The
goal here: <= 10 mm. Nothing is asserted beyond the result's ``ok`` (every
step done, no error); ``problems`` lists a deviation above the goal.
"""

from __future__ import annotations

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
from hil_sim.remote_procs import RemoteDemoError, acquire, quat_down

__all__ = ["GOAL_MM", "HoldResult", "arm_timeout_template", "hold_lines", "run_hold_demo"]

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


@dataclass
class HoldResult:
    ok: bool = False
    seed: int = 0
    with_lift: bool = False
    arms_held: list[str] = field(default_factory=lambda: ["left"])
    ee_world_deviation_mm: dict[str, float] = field(default_factory=dict)
    ee_world_deviation_p95_mm: dict[str, float] = field(default_factory=dict)
    ee_world_rotation_deg: dict[str, float] = field(default_factory=dict)
    phase_deviation_mm: dict[str, float] = field(default_factory=dict)
    base_travel_m: float = 0.0
    base_rotation_rad: float = 0.0
    lift_travel_m: float = 0.0
    hold_ended_early: str = ""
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


def _rot_deg(qa: np.ndarray, qb: np.ndarray) -> float:
    d = abs(float(np.dot(qa / np.linalg.norm(qa), qb / np.linalg.norm(qb))))
    return math.degrees(2.0 * math.acos(min(1.0, d)))


class HoldDemo(RemoteDemo):
    """The demo (module docstring), on :class:`hil_sim.remote_demo.RemoteDemo`'s processes."""

    def __init__(self, workdir: Path, say: Callable[[str], None], seed: int = 0,
                 with_lift: bool = False) -> None:
        super().__init__(workdir, say, seed, arm_timeout_template(workdir))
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
                need = ["base", "lift", "arm_left"]
                self.enable_all(c, need)
                self.keeper = acquire(c, need, LEASE_S)
                self._prepare_pose(c)
                self._held_run(c)
                self.keeper.stop()
                c.stop()
                c.release()
            r.ok = not r.errors and not r.hold_ended_early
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

    def _ended_early(self, c: Any) -> None:
        s = c.latest
        if s is not None and s.subsystems["arm_left"].state != "enabled":
            self.hold.hold_ended_early = (f"arm_left {s.subsystems['arm_left'].state}: "
                                          f"{s.subsystems['arm_left'].latched}")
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
        ts = np.array([t for t, _tr in buf])
        for (name, t_a), (_next, t_b) in itertools.pairwise(marks):
            sel = dev[(ts >= t_a) & (ts < t_b)]
            if sel.size:
                r.phase_deviation_mm[name] = float(sel.max())
        poses = np.array([tr.base_pose for _t, tr in buf])
        r.base_travel_m = float(np.sum(np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1]))))
        yaw = np.unwrap(poses[:, 2])
        r.base_rotation_rad = float(np.sum(np.abs(np.diff(yaw))))
        lifts = np.array([tr.lift_height_m for _t, tr in buf])
        r.lift_travel_m = float(lifts.max() - lifts.min())
        wall = float(ts[-1] - ts[0])
        if wall > 0:
            r.sim_real_time_factor = float(buf[-1][1].sim_time_s - buf[0][1].sim_time_s) / wall


def run_hold_demo(say: Callable[[str], None] = lambda s: None, seed: int = 0,
                  with_lift: bool = False, keep: bool = False) -> HoldResult:
    wd = Path(tempfile.mkdtemp(prefix="yor-hold-"))
    demo = HoldDemo(wd, say, seed, with_lift)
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
    for name, mm in obj["phase_deviation_mm"].items():
        lines.append(f"    {name}: {mm:.1f} mm")
    if obj.get("sim_real_time_factor"):
        lines.append(f"  the simulator's world at {obj['sim_real_time_factor']:.2f}x real time")
    lines += [f"error: {e}" for e in obj["errors"]] + [f"problem: {p}" for p in obj["problems"]]
    return lines
