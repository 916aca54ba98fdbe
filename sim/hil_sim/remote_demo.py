"""``yor demo remote``: the three-process acceptance of the robot's runtime (issue 11).

Three processes, as on the robot: ``yor sim`` (the emulated devices and their ground truth,
:mod:`hil_sim.truth`), ``yor supervise --sim`` (the runtime and its network interface), and this
process as the client (:class:`yor_client.client.RobotClient`, one lease). Both servers are
started here with a private configuration directory (free loopback ports in its ``[api]``, the
simulated base's calibrated ``base.toml``), a private ``$YOR_SIM_ENDPOINTS`` file and a private
``--lock``, so a simulator or runtime the user runs is never touched; every process is stopped
again however the demo ends (a failure, a timeout, Ctrl-C or SIGTERM).

The order, chosen so it works physically (the box is on the table in front of the start pose):

1. lift homed, then to the grasp height (``lift_error_mm`` on the plant's travel);
2. both arms to pre-grasp EE targets above the box's side walls, relative to the top of the
   lift (``ee_error_mm`` per arm, the simulator's EE sites against the targets), down to the
   grasp, both grippers closed on the walls, both targets raised: the box lifted and held
   (``grip_succeeded``, on the box's own position); then put back, jaws opened, arms parked;
3. the base driven 1 m straight back, away from the table, by its odometry
   (``base_error_mm``: the plant's displacement against the 1 m asked for);
4. ``navigate_to`` a goal with ``pillar_a`` on the straight line to it (``nav_reached_goal``
   on the plant's pose; the closest approach to the pillar is reported);
5. ``kill -9`` of a client process while it drives the base, moves the lift and an arm
   (``client_killed_to_stop_s`` per device, on ground truth);
6. ``kill -9`` of ``yor supervise`` while everything moves: each device's own watchdog stops it
   (``supervise_killed_to_stop_s`` per device);
7. a second ``yor supervise`` bound to 127.0.0.2 with CURVE: clients without an authorized key
   try to enable and command it (``unauthenticated_frames_on_bus``; see :func:`command_frame`
   for what is counted).
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np

from hil_sim.remote_checks import (
    NAV_OBSTACLE,
    SIDES,
    STOP_WATCH_S,
    RemoteResult,
    Tolerances,
    check_processes,
    check_result,
    command_frame,
    free_ports,
    map_from_world,
    new_command_frames,
    process_rows,
    rates,
    remote_lines,
    roomier_direction,
    settle_time,
    window,
    write_config_dir,
)
from hil_sim.remote_procs import (
    Processes,
    RemoteDemoError,
    TruthRecorder,
    _read_line,
    acquire,
    quat_down,
    until,
    world_t_lift_top,
)
from yor_host.core.errors import YorError

__all__ = ["RemoteDemo", "RemoteDemoError", "RemoteResult", "Tolerances", "check_processes",
           "check_result", "command_frame", "free_ports", "map_from_world", "process_rows",
           "remote_lines", "run_process_faults", "run_remote_demo", "settle_time"]

SUPERVISED: Final[tuple[str, ...]] = ("lift", "base", "arm_left", "arm_right", "gripper_left",
                                      "gripper_right")
DRIVE_M: Final[float] = 1.0  # the base's straight drive
DRIVE_SPEED_MPS: Final[float] = 0.25
GRASP_HEIGHT_M: Final[float] = 1.00  # lift shoulder height of the grasp (hil_sim.grip_demo)
PROCESS_LIFT_M: Final[float] = 0.80  # the lift's height before the kills (yor faults --processes)
# A goal with pillar_a (-1.10, 0.95, r 0.15) on the straight line from the drive's end (the start
# 1 m back): the planner must go around it (hil_sim.nav_world).
NAV_TIMEOUT_S: Final[float] = 120.0
# Reached, on the plant's pose: the navigator ends within 0.02 m of the goal by its fused pose,
# which the simulated SLAM's noise and latency keep a few centimetres off the truth.
NAV_POSITION_TOLERANCE_M: Final[float] = 0.10
NAV_YAW_TOLERANCE_RAD: Final[float] = 0.15
DEMO_LEASE_S: Final[float] = 5.0
KILL_SPEED_MPS: Final[float] = 0.15  # the base's speed when a process is killed
SEND_RETRY_S: Final[float] = 15.0
ENABLE_TIMEOUT_S: Final[float] = 60.0  # the base's verification is retried every 5 s
# At rest / holding, on ground truth.
BASE_REST_MPS: Final[float] = 0.01
BASE_REST_RADPS: Final[float] = 0.02
LIFT_REST_MPS: Final[float] = 0.0005
ARM_REST_RADPS: Final[float] = 0.02
GRIPPER_REST_RADPS: Final[float] = 0.02

# -- the demo -------------------------------------------------------------------------------------
class RemoteDemo:
    def __init__(self, workdir: Path, say: Callable[[str], None], seed: int = 0,
                 template: str | Path | None = None) -> None:
        from yor_host.config import load_config

        self.workdir = workdir
        self.say = say
        self.seed = seed
        self.procs = Processes(workdir, say)
        self.ports = dict(zip(("request", "state", "estop"), free_ports(3), strict=True))
        self.template = template
        self.config_dir = write_config_dir(workdir / "config", self.ports, template=template)
        self.cfg = load_config(self.config_dir / "robot.toml")
        self.endpoints_file = workdir / "sim.json"
        self.env = dict(os.environ, PYTHONUNBUFFERED="1", YOR_CONFIG_DIR=str(self.config_dir),
                        YOR_CONFIG=str(self.config_dir / "robot.toml"),
                        YOR_SIM_ENDPOINTS=str(self.endpoints_file), YOR_SIM_SEED=str(seed),
                        # The lift a centimetre above its bottom end stop: homed in a second.
                        YOR_SIM_PLANT=json.dumps({"initial_position_m": 0.01}))
        self.truth: TruthRecorder | None = None
        self.result = RemoteResult(lease_timeout_s=self.cfg.api.lease_timeout_s, order=ORDER)
        self.lift_target_m = GRASP_HEIGHT_M
        self.keeper: Any = None

    # -- processes -------------------------------------------------------------------------------
    def _yor(self, *args: str) -> list[str]:
        return [sys.executable, "-m", "yor_host.cli", *args]

    def start_sim(self, sensors: bool = True) -> None:
        self.say("starting `yor sim` (private endpoints file and configuration)")
        argv = self._yor("sim", "--json", "--seed", str(self.seed))
        if not sensors:  # no navigation: no SLAM or depth to render
            argv.append("--no-sensors")
        p = self.procs.start("sim", argv, self.env, stdout_pipe=True)
        announced = json.loads(_read_line(p, 60.0, "`yor sim` to announce its devices"))
        devices = announced.get("devices", {})
        truth = devices.get("truth", {}).get("endpoint") if isinstance(devices, dict) else None
        if not truth:
            raise RemoteDemoError("`yor sim` publishes no ground truth (no devices.truth in its "
                                  "endpoints); hil_sim.truth is needed to measure the results")
        self.truth = TruthRecorder(truth)
        self.truth.latest(5.0)

    def start_supervise(self, name: str = "supervise", env: dict[str, str] | None = None,
                        ports: dict[str, int] | None = None, host: str = "127.0.0.1",
                        curve: dict[str, Any] | None = None, every: bool = True) -> None:
        """Start a ``yor supervise --sim`` and wait until it measures every device (``every``;
        else the CAN devices the bus tap watches)."""
        self.say(f"starting `yor supervise --sim` ({name}, network interface on {host} "
                 f"{ports or self.ports})")
        self.procs.start(name, self._yor("supervise", "--sim", "--lock",
                                         str(self.workdir / f"{name}.lock"), "--status-every",
                                         "5"), env or self.env)
        from yor_client.client import RobotClient

        with RobotClient(host, ports=ports or self.ports, timeout_s=2.0, **(curve or {})) as c:
            def ready() -> bool:
                s = c.latest
                if s is None or s.base is None or len(s.arms) != 2:
                    return False
                return not every or (s.lift is not None and len(s.grippers) == 2)
            # The base's verification may still be retried (enabling it waits for it).
            until(ready, 90.0, f"`{name}`: " + ("every device measured" if every else
                                                "the base and both arms measured"),
                  check=lambda: self.procs.check("sim", name), period_s=0.1)

    # -- the steps -------------------------------------------------------------------------------
    def run(self, processes_only: bool = False) -> RemoteResult:
        """Every step (``processes_only``: the lift homed and raised, then the two kills)."""
        r = self.result
        if processes_only:
            self.lift_target_m = PROCESS_LIFT_M
        t0 = time.monotonic()
        steps: list[tuple[str, Callable[[Any], None]]] = [("lift", self.step_lift)]
        if not processes_only:
            steps += [("arms_and_grip", self.step_grip), ("drive", self.step_drive),
                      ("navigate", self.step_nav)]
        kills: list[tuple[str, Callable[[], None]]] = [
            ("client_kill", self.step_kill_client), ("supervise_kill", self.step_kill_supervise)]
        kills.append(("restart", self.step_restart) if processes_only
                     else ("unauthenticated", self.step_unauthenticated))
        try:
            self.start_sim(sensors=not processes_only)
            self.start_supervise()
            r.steps_s["start"] = time.monotonic() - t0
            from yor_client.client import RobotClient

            with RobotClient("127.0.0.1", ports=self.ports, timeout_s=2.0) as c:
                try:
                    self.enable_all(c)
                except RemoteDemoError as e:  # each step enables what it needs again
                    self.say(f"not every subsystem enabled yet: {e}")
                # A lease of 5 s (renewed every 1.7 s): the client's own pauses on a loaded
                # machine must not end it. The killed clients hold the default one.
                self.keeper = acquire(c, [*SUPERVISED, "nav"], DEMO_LEASE_S)
                for name, step in steps:
                    self._step(name, functools.partial(step, c), fatal=False)
                self.keeper.stop()
                # Each on its own: a refused stop (a subsystem latched meanwhile) must not leave
                # the lease alive, or the killed clients' leases (same source) are refused.
                with contextlib.suppress(Exception):
                    c.stop()
                with contextlib.suppress(Exception):  # a lease that ended: nothing to release
                    c.release()
            for name, kstep in kills:
                self._step(name, kstep, fatal=False)
        except Exception as e:  # reported in the result; the processes are stopped below
            r.errors.append(str(e) if isinstance(e, YorError) else f"{type(e).__name__}: {e}")
        finally:
            r.wall_time_s = time.monotonic() - t0
            self.close()
        tol = Tolerances(lease_timeout_s=self.cfg.api.lease_timeout_s)
        r.problems = (check_processes(r.to_dict(), tol) if processes_only
                      else check_result(r.to_dict(), tol))
        return r

    def enable_all(self, c: Any, subsystems: Sequence[str] = SUPERVISED,
                   timeout_s: float = ENABLE_TIMEOUT_S) -> None:
        """Enable (as the operator), resetting first what came up with a latched fault (e.g. a
        gripper whose Bus Watchdog expired while no runtime talked to it), retrying while one
        refuses (the base until its controllers are verified)."""
        from yor_client.errors import RefusedError

        end = time.monotonic() + timeout_s
        said = ""
        while True:
            self._check()
            s = c.state()
            try:
                if any(s.subsystems[n].latched for n in subsystems):
                    text = "reset: " + ", ".join(f"{n} ({s.subsystems[n].latched})" for n in
                                                 subsystems if s.subsystems[n].latched)
                    if text != said:
                        self.say(text)
                        said = text
                    # The reset is the whole robot's: what was enabled is enabled again too.
                    was = [n for n in SUPERVISED if s.subsystems[n].state == "enabled"]
                    c.reset(source="cli")
                    if was:
                        with contextlib.suppress(RefusedError):
                            c.enable(was, source="cli")
                c.enable(list(subsystems), source="cli")
                self._wait(c, lambda s: all(s.subsystems[n].state == "enabled"
                                            for n in subsystems), 5.0, "every subsystem enabled")
                return
            except (RefusedError, RemoteDemoError) as e:
                if time.monotonic() > end:
                    raise RemoteDemoError(f"enabling {', '.join(subsystems)}: {e}") from e
                time.sleep(0.5)

    def _step(self, name: str, step: Callable[[], None], fatal: bool) -> None:
        ts = time.monotonic()
        try:
            step()
        except Exception as e:
            self.procs.check("sim")  # a dead simulator ends the demo (its own error)
            text = str(e) if isinstance(e, YorError) else f"{type(e).__name__}: {e}"
            self.say(f"{name}: FAILED: {text}")
            if fatal:
                raise
            self.result.errors.append(f"{name}: {text}")
        finally:
            self.result.steps_s[name] = time.monotonic() - ts

    def close(self) -> None:
        if self.keeper is not None:
            self.keeper.stop()
        if self.truth is not None:
            self.truth.close()
        self.procs.stop_all()

    def _check(self) -> None:
        self.procs.check("sim", "supervise")

    def _wait(self, c: Any, pred: Callable[[Any], bool], timeout_s: float, what: str,
              need: Sequence[str] = (), resend: Callable[[], None] | None = None) -> Any:
        """The first state for which ``pred`` holds. ``need``: subsystems that must stay
        enabled meanwhile; one that dropped out (a device lost and back, a fault its dropout
        latched, on a loaded machine) is reset and enabled again and ``resend`` repeats the
        step's commands."""
        end = time.monotonic() + timeout_s
        while True:
            self._check()
            s = c.latest
            if need and s is not None and any(s.subsystems[n].state != "enabled" for n in need):
                self.say(f"while waiting for {what}: " + ", ".join(
                    f"{n} {s.subsystems[n].state} {s.subsystems[n].latched}".rstrip()
                    for n in need if s.subsystems[n].state != "enabled") + "; enabling again")
                self.result.recoveries.append(f"{what}: " + ", ".join(
                    n for n in need if s.subsystems[n].state != "enabled"))
                self.enable_all(c, need)
                if resend is not None:
                    resend()
            try:
                return c.wait_for(pred, min(1.0, max(0.05, end - time.monotonic())), what)
            except Exception:
                if time.monotonic() > end:
                    raise RemoteDemoError(f"timed out after {timeout_s:g} s waiting for "
                                          f"{what}") from None

    def _send(self, c: Any, method: str, *args: Any) -> Any:
        """``c.method(*args)``, again (for up to ``SEND_RETRY_S``) after re-acquiring a lease that
        ended, enabling a subsystem that dropped out, or a refusal because the runtime was busy
        (a loaded machine); any other refusal is raised."""
        from yor_client.errors import ClientTimeout, RefusedError

        end = time.monotonic() + SEND_RETRY_S
        while True:
            self._check()
            try:
                return getattr(c, method)(*args)
            except RefusedError as e:
                text = str(e)
                if time.monotonic() > end:
                    raise
                if "held its lock" in text or "older than the lease's freshest" in text:
                    # Busy, or a renewal overtook it while it waited to be sent: nothing was
                    # done, ask again (with a fresh stamp).
                    time.sleep(0.05)
                elif "not a live lease" in text:
                    self.say(f"{method}: the lease ended ({text}); acquiring a new one")
                    self.result.recoveries.append(f"{method}: lease re-acquired")
                    c.acquire("cli", [*SUPERVISED, "nav"], timeout_s=DEMO_LEASE_S,
                              renew=False)  # the keeper renews it
                elif e.subsystem in SUPERVISED and ("enable" in text or "fault" in text):
                    self.say(f"{method}: {text}; enabling {e.subsystem} again")
                    self.result.recoveries.append(f"{method}: {e.subsystem} enabled again")
                    self.enable_all(c, [e.subsystem])
                else:
                    raise
            except ClientTimeout:
                if time.monotonic() > end:
                    raise
                time.sleep(0.1)

    def step_lift(self, c: Any) -> None:
        cfg = self.cfg.lift
        self.say("lift: homing")
        home = functools.partial(self._send, c, "lift_home")
        home()
        self._wait(c, lambda s: s.lift.homed and not s.lift.moving, 60.0, "the lift homed",
                   need=("lift",), resend=home)
        target = self.lift_target_m

        def go() -> None:  # homed again first if a dropout cost the firmware its homing
            s = c.latest
            if s is not None and s.lift is not None and not s.lift.homed:
                self._send(c, "lift_home")
                self._wait(c, lambda s: s.lift.homed and not s.lift.moving, 60.0,
                           "the lift homed again", need=("lift",), resend=home)
            self._send(c, "lift_height", target)

        self.say(f"lift: to {target:.3f} m")
        go()
        self._wait(c, lambda s: abs(s.lift.height_m - target) < 0.002 and not s.lift.moving,
                   90.0, f"the lift at {target} m", need=("lift",), resend=go)
        time.sleep(0.3)
        assert self.truth is not None
        tr = self.truth.next()
        measured = float(tr.lift_height_m) + cfg.shoulder_height_min_m
        self.result.lift_target_m = target
        self.result.lift_error_mm = abs(measured - target) * 1000.0
        self.say(f"lift: at {measured:.4f} m on the plant (asked {target:.3f} m): error "
                 f"{self.result.lift_error_mm:.2f} mm")

    def _ee_err(self, tr: Any, targets: dict[str, list[float]]) -> dict[str, float]:
        return {s: float(np.linalg.norm(np.asarray(tr.ee_lift_top[s][:3]) - targets[s]))
                * 1000.0 for s in SIDES}

    def step_grip(self, c: Any) -> None:
        from hil_sim import grip_demo as gd

        assert self.truth is not None
        tr = self.truth.next()
        w_lt = world_t_lift_top(tr)
        box_lt = np.linalg.inv(w_lt) @ np.array([*tr.box_pos_m, 1.0])
        self.say(f"box at {np.round(tr.box_pos_m, 3).tolist()} in the world, "
                 f"{np.round(box_lt[:3], 3).tolist()} from the lift top")

        def targets(dz: float) -> dict[str, list[float]]:
            return {s: [float(box_lt[0]), (1.0 if s == "left" else -1.0)
                        * (gd.WALL_Y_M + gd.GRASP_OUTWARD_M) + float(box_lt[1]),
                        float(box_lt[2]) + gd.WALL_TOP_M - gd.GRASP_DEPTH_M + dz] for s in SIDES}

        last: dict[str, Any] = {}

        def send(t: dict[str, list[float]]) -> None:
            last["arms"] = t
            for s in SIDES:
                self._send(c, "arm_pose", s, t[s], quat_down(s))

        def jaws(rad: float, ma: float) -> None:
            last["jaws"] = (rad, ma)
            for s in SIDES:
                self._send(c, "gripper", s, rad, ma)

        def again() -> None:
            send(last["arms"])
            jaws(*last["jaws"])

        arms_need = ("arm_left", "arm_right", "gripper_left", "gripper_right")

        def at(t: dict[str, list[float]], tol_mm: float) -> Callable[[Any], bool]:
            return lambda s: all(float(np.linalg.norm(np.asarray(s.arms[a].ee_pos) - t[a]))
                                 * 1000.0 < tol_mm for a in SIDES)

        jaws(gd.OPEN_RAD, gd.OPEN_CURRENT_MA)
        pre = targets(gd.PREGRASP_HEIGHT_M)
        send(pre)
        self._wait(c, at(pre, 3.0), 30.0, "both arms at the pre-grasp targets", need=arms_need,
                   resend=again)
        time.sleep(1.0)
        ee = self._ee_err(self.truth.next(), pre)
        self.result.ee_error_mm = ee
        self.say(f"arms at the pre-grasp EE targets: error on the simulator's EE sites left "
                 f"{ee['left']:.2f} mm, right {ee['right']:.2f} mm")
        grasp = targets(0.0)
        send(grasp)
        self._wait(c, at(grasp, 3.0), 15.0, "both arms at the grasp", need=arms_need,
                   resend=again)
        time.sleep(1.0)
        jaws(gd.CLOSED_RAD, gd.GRIP_CURRENT_MA)
        time.sleep(1.5)
        tr = self.truth.next()
        z0 = float(tr.box_pos_m[2])
        closed = {s: float(tr.gripper_rad[s]) for s in SIDES}
        up = targets(gd.LIFT_HEIGHT_M)
        send(up)
        time.sleep(2.0)

        def rel(t: Any) -> float:
            return float(t.box_pos_m[2]) - 0.5 * sum(float(t.ee_world[s][2]) for s in SIDES)

        with self.truth.record() as hold:
            time.sleep(gd.HOLD_S)
        if not hold:
            raise RemoteDemoError("no ground truth during the hold")
        rel0, z_hold0 = rel(hold[0][1]), float(hold[0][1].box_pos_m[2])
        slip = max(max(abs(rel(t) - rel0), z_hold0 - float(t.box_pos_m[2])) for _, t in hold)
        held = sum(1 for _, t in hold if float(t.box_pos_m[2]) - z0 >= gd.MIN_GAIN_M)
        held_s = held / len(hold) * (hold[-1][0] - hold[0][0]) if len(hold) > 1 else 0.0
        gain = float(hold[-1][1].box_pos_m[2]) - z0
        ok = (gain >= gd.MIN_GAIN_M and slip <= gd.MAX_SLIP_M
              and held_s >= 0.95 * (hold[-1][0] - hold[0][0]))
        self.result.grip_succeeded = ok
        self.result.grip = {"box_raised_mm": gain * 1000.0, "box_slip_mm": slip * 1000.0,
                            "held_s": held_s, "jaw_closed_rad": closed,
                            "min_raise_mm": gd.MIN_GAIN_M * 1000.0,
                            "max_slip_mm": gd.MAX_SLIP_M * 1000.0}
        self.say(f"grip: box raised {gain * 1000:.1f} mm and held {held_s:.2f} s, slip "
                 f"{slip * 1000:.2f} mm: {'ok' if ok else 'FAILED'}")
        # Put it back, open, lift the arms clear, park.
        send(grasp)
        time.sleep(2.0)
        jaws(gd.OPEN_RAD, gd.OPEN_CURRENT_MA)
        time.sleep(1.0)
        send(pre)
        time.sleep(2.0)
        tr = self.truth.next()
        self.result.grip["box_put_back_height_error_mm"] = (float(tr.box_pos_m[2]) - z0) * 1000.0
        def park() -> None:
            for s in SIDES:
                self._send(c, "arm_park", s)

        park()
        time.sleep(0.5)
        self._wait(c, lambda s: all(float(np.max(np.abs(s.arms[a].qd))) < 0.01 for a in SIDES),
                   30.0, "both arms parked", need=arms_need[:2], resend=park)
        self.say("box put back, jaws open, both arms parked")

    def step_drive(self, c: Any) -> None:
        assert self.truth is not None
        t0 = self.truth.next()
        o0 = self._base(c).odom
        from yor_client.errors import RefusedError

        how = "move_to"
        try:
            # The paper's position controller without the planner: a delta in the base frame.
            self._send(c, "base_move_to", -DRIVE_M, 0.0, 0.0, "base")
            self.say(f"base: move_to {DRIVE_M:g} m straight back (away from the table)")
            self._wait(c, lambda s: s.nav is not None and s.nav.mode == "move_to"
                       and s.nav.status == "arrived", 40.0, "the base's move_to arrived",
                       need=("base",))
        except RefusedError as e:
            how = f"base velocity on odometry (move_to refused: {e})"
            self.say(f"base: drive {DRIVE_M:g} m straight back by odometry ({e})")
            self._drive_by_odometry(c, o0)
        self._wait(c, lambda s: s.base is not None and abs(s.base.vx_mps) < 0.005
                   and abs(s.base.vy_mps) < 0.005, 5.0, "the base at rest")
        time.sleep(0.5)
        t1 = self.truth.next()
        x0, y0, yaw0 = (float(v) for v in t0.base_pose)
        x1, y1, yaw1 = (float(v) for v in t1.base_pose)
        # Asked: 1 m along the base's -x at the start, in the world.
        want = (x0 - DRIVE_M * math.cos(yaw0), y0 - DRIVE_M * math.sin(yaw0))
        err = math.hypot(x1 - want[0], y1 - want[1]) * 1000.0
        o1 = self._base(c).odom
        self.result.base_error_mm = err
        self.result.base_drive = {
            "asked_m": DRIVE_M, "true_distance_m": math.hypot(x1 - x0, y1 - y0),
            "odometry_distance_m": math.hypot(o1.x_m - o0.x_m, o1.y_m - o0.y_m),
            "true_yaw_change_rad": math.remainder(yaw1 - yaw0, math.tau), "how": how,
            "start_pose": [x0, y0, yaw0], "end_pose": [x1, y1, yaw1]}
        self.say(f"base: {math.hypot(x1 - x0, y1 - y0):.4f} m on the plant (odometry "
                 f"{self.result.base_drive['odometry_distance_m']:.4f} m): error {err:.1f} mm")

    def _base(self, c: Any) -> Any:
        """The base's measured state (waiting while its device is away)."""
        return self._wait(c, lambda s: s.base is not None, 10.0, "the base measured").base

    def _drive_by_odometry(self, c: Any, o0: Any) -> None:
        decel = self.cfg.base.decel_max_mps2
        end = time.monotonic() + 30.0
        while True:
            self._check()
            b = self._base(c)
            o = b.odom
            left = DRIVE_M - math.hypot(o.x_m - o0.x_m, o.y_m - o0.y_m)
            # Stop early by what the base travels decelerating from the measured speed.
            v = math.hypot(b.vx_mps, b.vy_mps)
            if left <= v * v / (2.0 * decel) + 0.001:
                break
            speed = max(0.03, min(DRIVE_SPEED_MPS, math.sqrt(2.0 * decel * 0.5 * left)))
            self._send(c, "base_velocity", -speed, 0.0, 0.0)
            if time.monotonic() > end:
                raise RemoteDemoError("timed out driving the base 1 m")
            time.sleep(0.02)
        self._send(c, "base_velocity", 0.0, 0.0, 0.0)

    def step_nav(self, c: Any) -> None:
        from hil_sim.nav_world import _TALLY_OBSTACLES

        assert self.truth is not None
        r = self.result
        pillar = next(o for o in _TALLY_OBSTACLES if o[0] == NAV_OBSTACLE)
        (px, py), radius = pillar[2], pillar[3][0]
        start = [float(v) for v in self.truth.next().base_pose]
        # The goal: the pillar halfway on the straight line from here (mirrored through it).
        gx, gy = 2.0 * px - start[0], 2.0 * py - start[1]
        gyaw = math.atan2(gy - start[1], gx - start[0])
        r.nav = {"goal": [gx, gy, gyaw], "start": start, "obstacle": NAV_OBSTACLE,
                 "obstacle_xy_m": [px, py], "obstacle_radius_m": radius}
        st = c.state()
        if st.nav is None or st.nav.status == "unavailable":
            r.nav_reason = ("no navigation in the runtime: nav status "
                            f"{st.nav.status if st.nav else 'absent'}"
                            f" ({st.nav.message if st.nav else ''})")
            self.say(f"navigation: {r.nav_reason}")
            return
        # The goal in the map frame (the runtime's): through the fused pose and the true one.
        fused = st.base.fused or st.base.odom
        mx, my, myaw = map_from_world((gx, gy, gyaw), (fused.x_m, fused.y_m, fused.yaw_rad),
                                      start)
        r.nav["goal_map"] = [mx, my, myaw]
        self.say(f"navigation: navigate_to ({gx:.2f}, {gy:.2f}, {gyaw:.2f}) in the world "
                 f"(map frame ({mx:.2f}, {my:.2f}, {myaw:.2f})) with {NAV_OBSTACLE} on the "
                 "straight line")
        self._send(c, "navigate_to", mx, my, myaw)
        closest = math.inf
        statuses: list[str] = []
        t_end = time.monotonic() + NAV_TIMEOUT_S
        with self.truth.record() as path:
            while True:
                self._check()
                st = c.state()
                status = st.nav.status if st.nav is not None else "absent"
                if not statuses or statuses[-1] != status:
                    statuses.append(status)
                    self.say(f"navigation: {status} {st.nav.message if st.nav else ''}")
                if status in ("arrived", "no_path") or time.monotonic() > t_end:
                    break
                time.sleep(0.1)
        for _, t in path:
            closest = min(closest, math.hypot(float(t.base_pose[0]) - px,
                                              float(t.base_pose[1]) - py))
        end = [float(v) for v in self.truth.next().base_pose]
        pos_err = math.hypot(end[0] - gx, end[1] - gy)
        yaw_err = abs(math.remainder(end[2] - gyaw, math.tau))
        pos_tol = NAV_POSITION_TOLERANCE_M
        reached = (statuses[-1] == "arrived" and pos_err <= pos_tol
                   and yaw_err <= NAV_YAW_TOLERANCE_RAD)
        r.nav_reached_goal = reached
        r.nav.update({"statuses": statuses, "end_pose": end, "position_error_m": pos_err,
                      "yaw_error_rad": yaw_err, "position_tolerance_m": pos_tol,
                      "closest_to_obstacle_centre_m": closest,
                      "obstacle_clearance_of_base_centre_m": closest - radius})
        if not reached:
            r.nav_reason = (f"nav status {statuses[-1]!r}; on the plant {pos_err:.3f} m / "
                            f"{yaw_err:.3f} rad from the goal")
        self.say(f"navigation: {'reached' if reached else 'NOT reached'}: {pos_err * 1000:.0f} mm"
                 f" / {yaw_err:.3f} rad from the goal on the plant, base centre "
                 f"{closest:.2f} m from {NAV_OBSTACLE}'s centre at the closest")

    # -- kills -----------------------------------------------------------------------------------
    def _mover(self, name: str, subsystems: list[str], commands: list[list[Any]]
               ) -> list[str]:
        """Start the client that is killed; the subsystems it set moving (a refused command,
        e.g. the lift after a dropout cost its homing, is reported and left out)."""
        spec = {"ports": self.ports, "subsystems": subsystems, "commands": commands,
                "lease_timeout_s": self.cfg.api.lease_timeout_s}
        p = self.procs.start(name, [sys.executable, "-c", "from hil_sim.remote_procs import "
                                    "mover_main; mover_main()", json.dumps(spec)], self.env,
                             stdout_pipe=True)
        line = _read_line(p, 30.0, f"the client `{name}` to command")
        ev = json.loads(line)
        if ev.get("event") != "commanded":
            raise RemoteDemoError(f"{name}: unexpected {line!r}")
        for text in ev.get("refused", []):
            self.say(f"{name}: refused: {text}")
        if not ev.get("accepted"):
            raise RemoteDemoError(f"{name}: every command refused: {ev.get('refused')}")
        return [d for d in dict.fromkeys(ev["accepted"]) if not d.startswith("gripper")]

    def _motion_commands(self, tr: Any, both_arms: bool, variant: int) -> list[list[Any]]:
        """The base along its body x (the way with more room), the lift 12 cm up or down, arm
        EE targets in front (``variant`` 0 or 1: two different ones, so an arm that holds the
        first moves again)."""
        h = float(tr.lift_height_m) + self.cfg.lift.shoulder_height_min_m
        lift_to = h - 0.12 if h - 0.12 > self.cfg.lift.operating_height_min_m + 0.05 else h + 0.12
        sign = roomier_direction([float(v) for v in tr.base_pose])
        cmds: list[list[Any]] = [["base_velocity", sign * KILL_SPEED_MPS, 0.0, 0.0],
                                 ["lift_height", lift_to]]
        for s in (SIDES if both_arms else ("left",)):
            sy = 1.0 if s == "left" else -1.0
            pos = [0.30, sy * 0.20, -0.05] if variant == 0 else [0.25, sy * 0.30, 0.05]
            cmds.append(["arm_pose", s, pos, quat_down(s)])
        return cmds

    def _moving(self, tr: Any, devices: Sequence[str]) -> bool:
        return all(
            (math.hypot(float(tr.base_twist[0]), float(tr.base_twist[1])) > 0.08) if d == "base"
            else (abs(float(tr.lift_pwm_duty)) > 0.05) if d == "lift"
            else float(tr.arm_qd_max_radps[d.removeprefix("arm_")]) > 0.1
            for d in devices)

    def _prepare(self, subsystems: Sequence[str]) -> None:
        """Every subsystem the killed client will command enabled (reset where a dropout
        latched it), by an operator client of this process."""
        from yor_client.client import RobotClient

        with RobotClient("127.0.0.1", ports=self.ports, timeout_s=2.0) as op:
            op.state(timeout_s=5.0)
            self.enable_all(op, subsystems)

    def _await_motion(self, devices: list[str], timeout_s: float = 10.0) -> list[str]:
        """Wait until every commanded device moves on ground truth; after ``timeout_s`` go on
        with those that do (the others are reported as not moving at the kill)."""
        assert self.truth is not None
        end = time.monotonic() + timeout_s
        while True:
            self._check()
            tr = self.truth.latest()
            if self._moving(tr, devices):
                return devices
            if time.monotonic() > end:
                now = [d for d in devices if self._moving(tr, [d])]
                if not now:
                    raise RemoteDemoError(f"none of {', '.join(devices)} moving on ground truth "
                                          f"after {timeout_s:g} s")
                self.say(f"not moving at the kill: {', '.join(set(devices) - set(now))}")
                self.result.errors.append("not moving at the kill (not measured): "
                                          + ", ".join(sorted(set(devices) - set(now))))
                return now
            time.sleep(0.01)

    def _watch_stops(self, t_kill: float, devices: Sequence[str], grippers: bool
                     ) -> tuple[dict[str, float | None], dict[str, Any]]:
        arms = [d.removeprefix("arm_") for d in devices if d.startswith("arm_")]
        assert self.truth is not None
        with self.truth.record() as w:
            time.sleep(STOP_WATCH_S)
        if len(w) < 10:
            raise RemoteDemoError(f"only {len(w)} ground-truth samples after the kill")
        ts = [t - t_kill for t, _ in w]

        def series(f: Callable[[Any], float]) -> list[tuple[float, float]]:
            return [(t, f(x)) for t, (_, x) in zip(ts, w, strict=True)]

        base = series(lambda x: math.hypot(float(x.base_twist[0]), float(x.base_twist[1])))
        yaw = series(lambda x: abs(float(x.base_twist[2])))
        lift_h = series(lambda x: float(x.lift_height_m))
        lift_v = series(lambda x: abs(float(x.lift_velocity_mps)))
        stops: dict[str, float | None] = {}
        b, y = settle_time(base, BASE_REST_MPS), settle_time(yaw, BASE_REST_RADPS)
        if "base" in devices:
            stops["base"] = None if b is None or y is None else max(b, y)
        if "lift" in devices:
            stops["lift"] = settle_time(lift_v, LIFT_REST_MPS)
        duty = series(lambda x: abs(float(x.lift_pwm_duty)))
        detail: dict[str, Any] = {
            "base_speed_at_kill_mps": base[0][1], "base_peak_speed_after_kill_mps":
                max(v for _, v in base), "lift_duty_at_end": float(w[-1][1].lift_pwm_duty),
            "lift_height_change_after_stop_mm": None,
            "lift_duty_zero_s": settle_time(duty, 0.0)}
        if stops.get("lift") is not None:
            after = [h for t, h in lift_h if t >= stops["lift"]]  # type: ignore[operator]
            detail["lift_height_change_after_stop_mm"] = (max(after) - min(after)) * 1000.0
        for s in arms:
            qd = series(functools.partial(_arm_qd, side=s))
            t_arm = settle_time(qd, ARM_REST_RADPS)
            stops[f"arm_{s}"] = t_arm
            if t_arm is not None:
                poses = [np.asarray(x.ee_lift_top[s][:3]) for t, (_, x) in zip(ts, w, strict=True)
                         if t >= t_arm]
                detail[f"arm_{s}_ee_drift_after_stop_mm"] = max(
                    float(np.linalg.norm(p - poses[0])) for p in poses) * 1000.0
            detail[f"arm_{s}_qd_at_kill_radps"] = qd[0][1]
        if grippers:
            for s in SIDES:
                g = series(functools.partial(_jaw, side=s))
                jaw_rate = rates(g)
                stops[f"gripper_{s}"] = settle_time(jaw_rate, GRIPPER_REST_RADPS)
                detail[f"gripper_{s}_jaw_speed_at_kill_radps"] = (jaw_rate[0][1] if jaw_rate
                                                                  else None)
                detail[f"gripper_{s}_torque_on_at_end"] = bool(w[-1][1].gripper_torque_on[s])
        detail["truth_samples"] = len(w)
        return stops, detail

    def step_kill_client(self) -> None:
        assert self.truth is not None
        tr = self.truth.next()
        cmds = self._motion_commands(tr, both_arms=False, variant=0)
        self.say("kill -9 of a client while it drives the base, the lift and the left arm")
        self._prepare(["base", "lift", "arm_left"])
        try:
            moving = self._mover("mover", ["base", "lift", "arm_left"], cmds)
            moving = self._await_motion(moving)
        finally:  # not killed yet: stopped (its lease must not outlive this step)
            if "mover" not in self.procs.killed:
                t_kill = self.procs.kill9("mover")
        stops, detail = self._watch_stops(t_kill, moving, grippers=False)
        self._check()
        self.result.client_killed_to_stop_s = stops
        self.result.client_kill = {**self.result.client_kill, **detail, "commands": cmds,
                                   "lease_timeout_s": self.cfg.api.lease_timeout_s}
        self.say("client killed: stopped after " + ", ".join(
            f"{k} {'-' if v is None else f'{v:.3f} s'}" for k, v in stops.items())
            + f" (lease timeout {self.cfg.api.lease_timeout_s:g} s)")

    def step_kill_supervise(self) -> None:
        assert self.truth is not None
        tr = self.truth.next()
        cmds = self._motion_commands(tr, both_arms=True, variant=1)
        g0 = {s: float(tr.gripper_rad[s]) for s in SIDES}
        for s in SIDES:  # jaws from wherever they are to the other end: moving at the kill
            cmds.append(["gripper", s, 0.0 if g0[s] > 0.2 else 0.4, 300.0])
        self.say("kill -9 of `yor supervise` with the base, the lift, both arms and both "
                 "grippers moving")
        self._prepare(SUPERVISED)
        try:
            moving = self._mover("mover2", [*SUPERVISED], cmds)
        except BaseException:
            self.procs.stop("mover2")
            raise
        # The subsystems the killed client held were stopped, not faulted: commanded again.
        self.result.client_kill["recovered"] = True
        moving = self._await_motion(moving)
        t_kill = self.procs.kill9("supervise")
        stops, detail = self._watch_stops(t_kill, moving, grippers=True)
        self.procs.stop("mover2")
        self.procs.check("sim")
        self.result.supervise_killed_to_stop_s = stops
        self.result.supervise_kill = {
            **self.result.supervise_kill, **detail, "commands": cmds,
            "watchdogs": {"lift": f"link timeout {self.cfg.lift.link_timeout_ms} ms (firmware)",
                          "base": "SPARK CAN heartbeat (about 100 ms)",
                          "arms": "none: the PiPER executes its last MIT command",
                          "grippers": f"Dynamixel Bus Watchdog "
                                      f"{self.cfg.arms.gripper_bus_watchdog_ms} ms"}}
        self.say("yor supervise killed: stopped after " + ", ".join(
            f"{k} {'-' if v is None else f'{v:.3f} s'}" for k, v in stops.items()))

    def step_restart(self) -> None:
        """After the kill: a new ``yor supervise`` gets every device back (DISABLED)."""
        self.start_supervise("supervise_again")
        self.result.supervise_kill["recovered"] = True

    def step_unauthenticated(self) -> None:
        from yor_client.client import RobotClient
        from yor_client.errors import ClientError

        from hil_sim.remote_tap import BusTap
        from yor_host.api import keys

        self._check_sim_only()
        ports = dict(zip(("request", "state", "estop"), free_ports(3, "127.0.0.2"), strict=True))
        cdir = write_config_dir(self.workdir / "config_curve", ports, bind="127.0.0.2",
                                curve=True, template=self.template)
        kdir = cdir / "keys"
        keys.make_server(kdir)
        op_pub, op_secret = keys.make_client(self.workdir / "operator_keys", "operator")
        keys.authorize(kdir, op_pub)
        # A well-formed keypair the robot was never told about.
        _, stranger_secret = keys.make_client(self.workdir / "stranger_keys", "stranger")
        env = dict(self.env, YOR_CONFIG_DIR=str(cdir), YOR_CONFIG=str(cdir / "robot.toml"))
        op_kw: dict[str, Any] = {"server_key": str(kdir / "server.key"),
                                 "client_key": str(op_secret)}
        self.start_supervise("supervise_curve", env=env, ports=ports, host="127.0.0.2",
                             curve=op_kw, every=False)
        self.result.supervise_kill["recovered"] = True  # every device back after the kill
        devices = json.loads(self.endpoints_file.read_text())["devices"]
        urls = {b: devices[b]["endpoint"] for b in ("base", "arm_left", "arm_right")}
        assert self.truth is not None
        u = self.result.unauthenticated
        server_key = str(kdir / "server.key")
        clients: list[tuple[str, dict[str, Any]]] = [
            ("no CURVE", {}),
            ("unauthorized key", {"server_key": server_key, "client_key": str(stranger_secret)})]
        outcomes: list[str] = []
        with BusTap(urls, classify=command_frame) as tap:
            time.sleep(0.5)  # the tap's connections settled
            p_pre = tap.patterns()
            time.sleep(2.0)  # a baseline before: the runtime's own traffic, no client at all
            p1 = tap.patterns()
            f1, n1, t1 = tap.snapshot(), self.truth.next().frames_received, time.monotonic()
            for label, kw in clients:
                with RobotClient("127.0.0.2", ports=ports, timeout_s=0.3, **kw) as bad:
                    attempts: list[tuple[str, Callable[[], Any]]] = [
                        ("enable", functools.partial(bad.enable, [], source="cli")),
                        ("reset", functools.partial(bad.reset, source="cli")),
                        ("lease", functools.partial(bad.acquire, "cli", ["base", "lift"],
                                                    renew=False)),
                        ("estop", functools.partial(bad.estop, "unauthenticated")),
                        ("state", functools.partial(bad.state, timeout_s=0.3))]
                    # Commands on a made-up lease (no lease could be had).
                    bad.lease = "0" * 32
                    attempts += [
                        ("base velocity", functools.partial(bad.base_velocity, 0.2, 0.0, 0.0)),
                        ("lift height", functools.partial(bad.lift_height, 0.9)),
                        ("arm joints", functools.partial(bad.arm_joints, "left", [0.3] * 6)),
                        ("gripper", functools.partial(bad.gripper, "left", 0.3, 300.0))]
                    for what, call in attempts:
                        try:
                            call()
                            outcomes.append(f"{label}: {what} ACCEPTED")
                        except ClientError as e:
                            outcomes.append(f"{label}: {what} refused ({type(e).__name__})")
                    bad.lease = ""
            time.sleep(0.5)  # anything it caused would be on the buses by now
            f2, n2, t2 = tap.snapshot(), self.truth.next().frames_received, time.monotonic()
            p2 = tap.patterns()
            # The baseline: as long again with no client at all.
            time.sleep(t2 - t1)
            f0, n0 = tap.snapshot(), self.truth.next().frames_received
            p3 = tap.patterns()
            # The positive control: the authorized operator enables and drives the base (the
            # count would have seen a command that got through).
            f2b = tap.snapshot()
            try:
                with RobotClient("127.0.0.2", ports=ports, timeout_s=2.0, server_key=server_key,
                                 client_key=str(op_secret)) as op:
                    self.enable_all(op, ["base"])
                    op.acquire("cli", ["base"])
                    f2b = tap.snapshot()
                    op.base_velocity(0.05, 0.0, 0.0)
                    time.sleep(0.3)
                    op.stop()
                    op.release()
                time.sleep(0.3)
                f3: dict[str, dict[str, int]] | None = tap.snapshot()
            except Exception as e:  # the count stands; only its control is missing
                self.say(f"the authorized operator's control run failed: {e}")
                f3 = None
        t_attack = t2 - t1
        f0, f1, f2 = f1, f2, f0  # (before the attack, after it, after the baseline)
        n0, n1, n2 = n1, n2, n0
        # Counted: command frames in the attack window whose ID and data the runtime's own
        # traffic in the baselines before and after never carried.
        caused = {b: 0 for b in urls}
        caused.update(new_command_frames(p1, p2, [window(p_pre, p1), window(p2, p3)]))
        baseline = {b: f2[b]["command"] - f1[b]["command"] for b in urls}
        control = (None if f3 is None else
                   {b: f3[b]["command"] - f2b[b]["command"] for b in urls})
        self.result.unauthenticated_frames_on_bus = sum(caused.values())
        self.result.unauthenticated_refused = bool(outcomes) and all(
            "ACCEPTED" not in o for o in outcomes)
        u.update({
            "bind": "127.0.0.2 (CURVE)", "attempts": outcomes, "window_s": t_attack,
            "counted": "host->device command frames (SPARK setpoints and writes, enabling "
                       "heartbeats, PiPER command frames) on each CAN bus, on a tap of the "
                       "simulator's socketcand channels, while the unauthenticated clients "
                       "tried, whose arbitration ID and data the runtime's own traffic (its "
                       "subsystems DISABLED: the arms' hold stream) never carried in a baseline "
                       "window before and after",
            "command_frames_by_bus": caused,
            "command_frames_by_bus_attack_all": {b: f1[b]["command"] - f0[b]["command"]
                                                 for b in urls},
            "baseline_command_frames_by_bus": baseline,
            "all_frames_by_bus_attack": {b: f1[b]["all"] - f0[b]["all"] for b in urls},
            "all_frames_by_bus_baseline": {b: f2[b]["all"] - f1[b]["all"] for b in urls},
            "truth_frames_received_attack": {k: n1[k] - n0[k] for k in n1},
            "truth_frames_received_baseline": {k: n2[k] - n1[k] for k in n2},
            "authorized_control_command_frames_by_bus": control})
        self.say(f"unauthenticated clients on 127.0.0.2: {'; '.join(outcomes)}; command frames "
                 f"on the buses {caused} (the authorized operator's control: {control})")

    def _check_sim_only(self) -> None:
        self.procs.check("sim")


def _arm_qd(tr: Any, side: str) -> float:
    return float(tr.arm_qd_max_radps[side])


def _jaw(tr: Any, side: str) -> float:
    return float(tr.gripper_rad[side])


ORDER: Final[str] = (
    "at the start pose facing the table: lift homed and raised to the grasp height; both arms to "
    "pre-grasp EE targets (relative to the lift top) above the box's side walls; grasp, close "
    "both grippers, raise, hold, put the box back, open, park; drive 1 m straight back from the "
    "table by odometry; navigate_to a goal behind pillar_a; kill -9 of a client driving the "
    "base, lift and left arm; kill -9 of yor supervise with every device moving; a CURVE runtime "
    "on 127.0.0.2 and clients without an authorized key")


def run_process_faults(say: Callable[[str], None] = lambda s: None, seed: int = 0,
                       template: str | Path | None = None) -> RemoteResult:
    """Only the kill -9 rows: the three processes, the lift homed and raised, the two kills, a
    restarted ``yor supervise`` (that the devices come back)."""
    wd = Path(tempfile.mkdtemp(prefix="yor-faults-"))
    demo = RemoteDemo(wd, say, seed, template)
    try:
        with _sigterm_raises():
            r = demo.run(processes_only=True)
    finally:
        demo.close()
    return _cleanup(r, wd, keep=False)


def _cleanup(r: RemoteResult, wd: Path, keep: bool) -> RemoteResult:
    """Remove the working directory, unless asked to keep it or the run failed (its logs say
    why: the result names it)."""
    if keep or not r.ok:
        r.workdir = str(wd)
        if not r.ok:
            r.errors.append(f"the processes' logs and configuration are kept in {wd}")
    else:
        shutil.rmtree(wd, ignore_errors=True)
    return r


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    """SIGTERM as Ctrl-C while the demo runs (so its processes are stopped on the way out)."""
    def on_term(_sig: int, _frame: object) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def run_remote_demo(say: Callable[[str], None] = lambda s: None, seed: int = 0,
                    workdir: Path | None = None, keep: bool = False,
                    template: str | Path | None = None) -> RemoteResult:
    """Run the whole demo (see the module docstring) in ``workdir`` (a temporary directory,
    removed afterwards unless ``keep`` or the run failed); ``template``: the robot.toml to start
    from (default the shipped one; its ``[api]`` ports, bind and curve are replaced)."""
    own = workdir is None
    wd = Path(tempfile.mkdtemp(prefix="yor-remote-")) if workdir is None else workdir
    wd.mkdir(parents=True, exist_ok=True)
    demo = RemoteDemo(wd, say, seed, template)
    try:
        with _sigterm_raises():
            r = demo.run()
    finally:
        demo.close()
    return _cleanup(r, wd, keep=keep or not own)
