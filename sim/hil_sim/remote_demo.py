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
   (``supervise_killed_to_stop_s`` per device, each against its own limit:
   :func:`hil_sim.remote_checks.watchdog_limits`). The killed client
   (:func:`hil_sim.remote_procs.mover_main`) keeps the lift and base moving and sets the arms and
   jaws moving on a word from here; the kill is sent when ground truth shows every device moving
   at once (a device that is not is reported as not measured);
7. a second ``yor supervise`` bound to 127.0.0.2 with CURVE, every subsystem DISABLED: clients
   without an authorized key try every request (``unauthenticated_frames_on_bus``: the motion
   frames of :class:`hil_sim.remote_checks.MotionFrames` on a tap of the CAN buses, against
   baselines as long without a client and a positive control by the authorized operator; the
   method is in the result's ``unauthenticated.method``).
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
    MOTION_FRAMES_METHOD,
    NAV_OBSTACLE,
    SIDES,
    SPARK_HEARTBEAT_TIMEOUT_S,
    STOP_WATCH_S,
    RemoteResult,
    Tolerances,
    check_processes,
    check_result,
    command_frame,
    config_watchdog_limits,
    free_ports,
    map_from_world,
    moved,
    process_rows,
    remote_lines,
    roomier_direction,
    settle_time,
    stop_details,
    truth_motion,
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
#: The lift's height for a grasp 2 cm down the walls (the recycling expert, the teleoperated
#: task): 3 cm above GRASP_HEIGHT_M, so every EE target stays within the PiPER's reach with the EE
#: pointing down, and the teleop home pose's open jaws (0.10 m below the lift top) clear the
#: walls' top edges (at 1.00 m they came down on them and, with the world's elliptic friction,
#: stuck there or dragged the box along).
LIFT_GRASP_M: Final[float] = GRASP_HEIGHT_M + 0.03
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
KILL_JAW_RAD: Final[tuple[float, float]] = (0.1, 1.0)  # the jaws between these at the kill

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
                        # The e-stop latch kept across restarts: this run's own (a latch left
                        # by another run of this user must not refuse this one's enables).
                        YOR_STATE_DIR=str(workdir / "state"),
                        # The lift a centimetre above its bottom end stop: homed in a second.
                        YOR_SIM_PLANT=json.dumps({"initial_position_m": 0.01}))
        self.truth: TruthRecorder | None = None
        self.sim_args: list[str] = []  # more `yor sim` options (hil_sim.recycle_demo: the scene)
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
        argv += self.sim_args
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
        tol = Tolerances(lease_timeout_s=self.cfg.api.lease_timeout_s,
                         watchdog_s=config_watchdog_limits(self.cfg))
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
              need: Sequence[str] = (), resend: Callable[[], None] | None = None,
              describe: Callable[[Any], str] | None = None) -> Any:
        """The first state for which ``pred`` holds. ``need``: subsystems that must stay
        enabled meanwhile; one that dropped out (a device lost and back, a fault its dropout
        latched, on a loaded machine) is reset and enabled again and ``resend`` repeats the
        step's commands. ``describe``: what the last state was, said in the timeout's error."""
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
                    last = c.latest
                    seen = f" ({describe(last)})" if describe is not None and last else ""
                    raise RemoteDemoError(f"timed out after {timeout_s:g} s waiting for "
                                          f"{what}{seen}") from None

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

    def world_lift_at_rest(self, timeout_s: float = 10.0) -> Any:
        """The ground truth once the simulated world's lift has stopped moving (it follows the
        lift plant, late on a loaded machine): what the box is located against, relative to
        the lift top. After ``timeout_s`` the newest truth, as it is."""
        assert self.truth is not None
        end = time.monotonic() + timeout_s
        while True:
            z0 = world_t_lift_top(self.truth.next())[2, 3]
            time.sleep(0.3)
            tr = self.truth.next()
            if abs(world_t_lift_top(tr)[2, 3] - z0) < 0.0005 or time.monotonic() > end:
                return tr

    def step_grip(self, c: Any) -> None:
        from hil_sim import grip_demo as gd

        assert self.truth is not None
        tr = self.world_lift_at_rest()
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
        # Raised (measured by the runtime; the box's weight may keep an arm a few mm short, so
        # the hold below judges the grip), enabled again and sent again after a dropout.
        with contextlib.suppress(RemoteDemoError):
            self._wait(c, at(up, 5.0), 15.0, "both arms raised with the box", need=arms_need,
                       resend=again)
        time.sleep(0.5)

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

        how = "move_to (odom)"
        # The paper's position controller without the planner, 1 m along the base's -x: in the
        # odometry frame, so the same goal can be sent again after a dropout ended it.
        gx = o0.x_m - DRIVE_M * math.cos(o0.yaw_rad)
        gy = o0.y_m - DRIVE_M * math.sin(o0.yaw_rad)

        def go() -> None:
            self._send(c, "base_move_to", gx, gy, o0.yaw_rad, "odom")

        try:
            go()
            self.say(f"base: move_to {DRIVE_M:g} m straight back (away from the table)")
            self._wait(c, lambda s: s.nav is not None and s.nav.mode == "move_to"
                       and s.nav.status == "reached", 60.0, "the base's move_to reached",
                       need=("base",), resend=go)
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
        taken = False  # the goal sent last seen in progress (not idle)
        with self.truth.record() as path:
            while True:
                self._check()
                st = c.state()
                status = st.nav.status if st.nav is not None else "absent"
                if st.nav is not None and st.nav.mode != "navigate_to" and status != "idle":
                    status = f"{status} ({st.nav.mode or 'no goal'})"  # the drive's, not ours
                taken = taken or status in ("planning", "driving", "reached", "failed")
                if not statuses or statuses[-1] != status:
                    statuses.append(status)
                    self.say(f"navigation: {status} {st.nav.message if st.nav else ''}")
                if status in ("reached", "failed") or time.monotonic() > t_end:
                    break
                if st.subsystems["base"].state != "enabled" or (taken and status == "idle"):
                    # The goal ended without arriving (the base latched a fault meanwhile, on a
                    # loaded machine): enabled again, the same goal sent again.
                    why = (st.nav.message if st.nav else "") or st.subsystems["base"].latched
                    self.say(f"navigation: the goal ended ({why}); sending it again")
                    self.result.recoveries.append(f"navigate_to: sent again ({why})")
                    self.enable_all(c, ["base"])
                    self._send(c, "navigate_to", mx, my, myaw)
                    taken = False
                time.sleep(0.1)
        for _, t in path:
            closest = min(closest, math.hypot(float(t.base_pose[0]) - px,
                                              float(t.base_pose[1]) - py))
        end = [float(v) for v in self.truth.next().base_pose]
        pos_err = math.hypot(end[0] - gx, end[1] - gy)
        yaw_err = abs(math.remainder(end[2] - gyaw, math.tau))
        pos_tol = NAV_POSITION_TOLERANCE_M
        reached = (statuses[-1] == "reached" and pos_err <= pos_tol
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
    def _mover(self, name: str, subsystems: list[str], spec: dict[str, Any]) -> list[str]:
        """Start the client that is killed (:func:`hil_sim.remote_procs.mover_main`); the
        devices whose start commands it got accepted (refusals are reported)."""
        spec = {"ports": self.ports, "subsystems": subsystems,
                "lease_timeout_s": self.cfg.api.lease_timeout_s, **spec}
        p = self.procs.start(name, [sys.executable, "-c", "from hil_sim.remote_procs import "
                                    "mover_main; mover_main()", json.dumps(spec)], self.env,
                             stdout_pipe=True, stdin_pipe=True)
        ev = self._mover_event(name, p, "commanded")
        if not ev.get("accepted"):
            raise RemoteDemoError(f"{name}: every command refused: {ev.get('refused')}")
        return list(dict.fromkeys(ev["accepted"]))

    def _mover_event(self, name: str, p: Any, want: str) -> dict[str, Any]:
        line = _read_line(p, 30.0, f"the client `{name}` to answer")
        ev: dict[str, Any] = json.loads(line)
        if ev.get("event") != want:
            raise RemoteDemoError(f"{name}: unexpected {line!r}")
        for text in ev.get("refused", []):
            self.say(f"{name}: refused: {text}")
        if ev.get("recoveries"):
            self.result.recoveries.append(f"{name}: {ev['recoveries']} recoveries (reset and "
                                          "enable of its subsystems)")
        return ev

    def _tell(self, name: str, word: str) -> dict[str, Any]:
        p = self.procs.procs[name]
        assert p.stdin is not None
        p.stdin.write(word + "\n")
        p.stdin.flush()
        return self._mover_event(name, p, "went" if word == "go" else "rested")

    def _kill_spec(self, tr: Any, sides: Sequence[str], grippers: bool) -> dict[str, Any]:
        """What the killed client commands (:func:`hil_sim.remote_procs.mover_main`): the lift
        to the farther end of its operating range (moving throughout), the base along its body x
        the way with more room (the direction alternating from one attempt to the next, at rest
        in between), the arms between two EE targets in front of them, the jaws between open
        and closed."""
        h = float(tr.lift_height_m) + self.cfg.lift.shoulder_height_min_m
        lo = self.cfg.lift.operating_height_min_m + 0.05
        hi = self.cfg.lift.operating_height_max_m - 0.05
        lift_to = lo if h - lo > hi - h else hi
        sign = roomier_direction([float(v) for v in tr.base_pose])
        toggles: list[list[list[Any]]] = []
        for s in sides:
            sy = 1.0 if s == "left" else -1.0
            toggles.append([["arm_pose", s, [0.30, sy * 0.20, -0.05], quat_down(s)],
                            ["arm_pose", s, [0.24, sy * 0.28, -0.05], quat_down(s)]])
        if grippers:
            for s in SIDES:
                toggles.append([["gripper", s, KILL_JAW_RAD[0], 300.0],
                                ["gripper", s, KILL_JAW_RAD[1], 300.0]])
        return {"standing": [["lift_height", lift_to]], "toggles": toggles,
                "on_go": [[["base_velocity", sign * KILL_SPEED_MPS, 0.0, 0.0]],
                          [["base_velocity", -sign * KILL_SPEED_MPS, 0.0, 0.0]]],
                "on_rest": [["base_velocity", 0.0, 0.0, 0.0]]}

    def _moving_now(self, devices: Sequence[str]) -> list[str]:
        """The devices among ``devices`` moving on the two newest ground-truth samples."""
        assert self.truth is not None
        prev, tr = self.truth.pair()
        dt = float(tr.t_s) - float(prev.t_s)
        out = []
        for d in devices:
            if d == "base":
                moving = math.hypot(float(tr.base_twist[0]), float(tr.base_twist[1])) > 0.05
            elif d == "lift":
                moving = abs(float(tr.lift_velocity_mps)) > 0.005
            elif d.startswith("arm_"):
                moving = float(tr.arm_qd_max_radps[d.removeprefix("arm_")]) > 0.3
            else:
                s = d.removeprefix("gripper_")
                moving = dt > 0 and abs(float(tr.gripper_rad[s]) - float(prev.gripper_rad[s])
                                        ) / dt > 0.1
            if moving:
                out.append(d)
        return out

    def _kill_when_moving(self, mover: str, victim: str, devices: list[str],
                          rounds: int = 4) -> tuple[float, list[str]]:
        """Tell the mover to go (arms and jaws to their other targets, the base driving) until
        every device in ``devices`` moves on ground truth at once, then ``kill -9`` ``victim``
        at once; after ``rounds`` attempts kill with those that do move (the others reported)."""
        arms = [d for d in devices if d.startswith("arm_")]
        best: list[str] = []
        for attempt in range(rounds):
            self._check_sim_only()
            # The arms at rest first, so the go starts a motion.
            with contextlib.suppress(RemoteDemoError):
                until(lambda: not self._moving_now(arms), 4.0, "the arms at rest",
                      check=self._check_sim_only)
            ev = self._tell(mover, "go")
            end = time.monotonic() + 2.0
            while time.monotonic() < end:
                now = self._moving_now(devices)
                if len(now) > len(best):
                    best = now
                if len(now) == len(devices):
                    t = self.procs.kill9(victim)
                    self.say(f"killed `{victim}` with {', '.join(devices)} moving (attempt "
                             f"{attempt + 1})")
                    return t, devices
                time.sleep(0.005)
            self.say(f"attempt {attempt + 1}: not all moving at once (at most "
                     f"{', '.join(best) or 'none'}; accepted {ev.get('accepted')})")
            self._tell(mover, "rest")
            time.sleep(0.5)
        if not best:
            raise RemoteDemoError(f"none of {', '.join(devices)} moving on ground truth")
        # A last go: killed when the most devices move at once (within 2 s).
        self._tell(mover, "go")
        end = time.monotonic() + 2.0
        last: list[str] = []
        while time.monotonic() < end:
            last = self._moving_now(devices)
            if len(last) >= len(best):
                break
            time.sleep(0.005)
        t = self.procs.kill9(victim)
        missing = sorted(set(devices) - set(last))
        self.say(f"killed `{victim}`; not moving at the kill: {', '.join(missing)}")
        self.result.errors.append(f"{victim} killed: not moving at the kill (not measured): "
                                  + ", ".join(missing))
        return t, last

    def _prepare(self, subsystems: Sequence[str]) -> None:
        """Every subsystem the killed client will command enabled (reset where a dropout
        latched it), by an operator client of this process."""
        from yor_client.client import RobotClient

        with RobotClient("127.0.0.1", ports=self.ports, timeout_s=2.0) as op:
            op.state(timeout_s=5.0)
            self.enable_all(op, subsystems)

    def _watch_stops(self, t_kill: float, devices: Sequence[str]
                     ) -> tuple[dict[str, float | None], dict[str, Any]]:
        """Ground truth for ``STOP_WATCH_S`` after the kill: per device the time from the kill
        until it is at rest for good, and what it did (see :func:`stop_details`)."""
        assert self.truth is not None
        with self.truth.record() as w:
            time.sleep(STOP_WATCH_S)
        if len(w) < 10:
            raise RemoteDemoError(f"only {len(w)} ground-truth samples after the kill")
        return stop_details([(t - t_kill, x) for t, x in w], devices)

    def step_kill_client(self) -> None:
        assert self.truth is not None
        tr = self.truth.next()
        wanted = ["base", "lift", "arm_left"]
        spec = self._kill_spec(tr, ["left"], grippers=False)
        self.say("kill -9 of a client while it drives the base, the lift and the left arm")
        self._prepare(wanted)
        try:
            self._mover("mover", wanted, spec)
            t_kill, moving = self._kill_when_moving("mover", "mover", wanted)
        finally:  # not killed yet: stopped (its lease must not outlive this step)
            if "mover" not in self.procs.killed:
                self.procs.stop("mover")
        stops, detail = self._watch_stops(t_kill, moving)
        self._check()
        self.result.client_killed_to_stop_s = stops
        self.result.client_kill = {**self.result.client_kill, **detail, "commands": spec,
                                   "lease_timeout_s": self.cfg.api.lease_timeout_s}
        self.say("client killed: stopped after " + ", ".join(
            f"{k} {'-' if v is None else f'{v:.3f} s'}" for k, v in stops.items())
            + f" (lease timeout {self.cfg.api.lease_timeout_s:g} s)")

    def step_kill_supervise(self) -> None:
        assert self.truth is not None
        tr = self.truth.next()
        spec = self._kill_spec(tr, SIDES, grippers=True)
        self.say("kill -9 of `yor supervise` with the base, the lift, both arms and both "
                 "grippers moving")
        self._prepare(SUPERVISED)
        try:
            self._mover("mover2", [*SUPERVISED], spec)
            # The subsystems the killed client held were stopped, not faulted: commanded again.
            self.result.client_kill["recovered"] = True
            t_kill, moving = self._kill_when_moving("mover2", "supervise", [*SUPERVISED])
        except BaseException:
            self.procs.stop("mover2")
            raise
        stops, detail = self._watch_stops(t_kill, moving)
        self.procs.stop("mover2")
        self.procs.check("sim")
        limits = config_watchdog_limits(self.cfg)
        self.result.supervise_killed_to_stop_s = stops
        self.result.supervise_kill = {
            **self.result.supervise_kill, **detail, "commands": spec,
            "limits_s": limits,
            "passed": {d: v is not None and v <= limits[d] for d, v in stops.items()},
            "watchdogs": {"lift": f"link timeout {self.cfg.lift.link_timeout_ms} ms (firmware): "
                                  "the motor off, then the carriage at rest",
                          "base": f"SPARK CAN heartbeat ({SPARK_HEARTBEAT_TIMEOUT_S:g} s): each "
                                  "controller's bridge off, then the base at rest",
                          "arms": "none: the PiPER executes its last MIT command (holds its "
                                  "reference)",
                          "grippers": f"Dynamixel Bus Watchdog "
                                      f"{self.cfg.arms.gripper_bus_watchdog_ms} ms: goal = "
                                      "present position, torque stays on"}}
        self.say("yor supervise killed: stopped after " + ", ".join(
            f"{k} {'-' if v is None else f'{v:.3f} s'} (limit {limits[k]:.3f} s)"
            for k, v in stops.items()))

    def step_restart(self) -> None:
        """After the kill: a new ``yor supervise`` gets every device back (DISABLED)."""
        self.start_supervise("supervise_again")
        self.result.supervise_kill["recovered"] = True

    def step_unauthenticated(self) -> None:
        from yor_client.client import RobotClient
        from yor_client.errors import RefusedError

        from hil_sim.remote_tap import BusTap
        from yor_host.api import keys

        self._check_sim_only()
        if "supervise" not in self.procs.killed:  # its kill failed: the devices freed first
            self.procs.stop("supervise")
        ports = dict(zip(("request", "state", "estop"), free_ports(3, "127.0.0.2"), strict=True))
        cdir = write_config_dir(self.workdir / "config_curve", ports, bind="127.0.0.2",
                                curve=True, template=self.template)
        kdir = cdir / "keys"
        keys.make_server(kdir)
        op_pub, op_secret = keys.make_client(self.workdir / "operator_keys", "cli")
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
        with BusTap(urls) as tap:
            time.sleep(1.0)  # the tap's connections settled, every hold payload seen once
            t0 = time.monotonic()
            with self.truth.record() as before:
                time.sleep(2.0)  # a baseline before: the runtime's own traffic, no client
            t1 = time.monotonic()
            with self.truth.record() as during:
                for label, kw in clients:
                    with RobotClient("127.0.0.2", ports=ports, timeout_s=0.3, **kw) as bad:
                        outcomes += _attack(bad, label)
                time.sleep(0.5)  # anything it caused would be on the buses by now
            t2 = time.monotonic()
            with self.truth.record() as after:
                time.sleep(t2 - t1)  # a baseline after, as long as the attempts
            t3 = time.monotonic()
            # The positive control: the authorized operator enables and moves the base and the
            # left arm (the same count must see that).
            control: dict[str, int] | None = None
            control_moved: list[str] = []
            control_error = ""
            try:
                with RobotClient("127.0.0.2", ports=ports, timeout_s=2.0, server_key=server_key,
                                 client_key=str(op_secret)) as op, self.truth.record() as ctl:
                    self.enable_all(op, ["base", "arm_left"])
                    t4 = time.monotonic()
                    op.acquire("cli", ["base", "arm_left"])
                    op.base_velocity(0.1, 0.0, 0.0)
                    q = [float(v) for v in op.state().arms["left"].q]
                    try:  # a parked arm's wrist turn may be refused (it touches its rest)
                        op.arm_joints("left", [*q[:5], q[5] + (0.3 if q[5] < 0 else -0.3)])
                    except RefusedError as e:
                        control_error = f"the arm's command refused ({e}); the base's counted"
                    for _ in range(10):  # 0.5 s of the operator's stream
                        op.base_velocity(0.1, 0.0, 0.0)
                        time.sleep(0.05)
                    op.stop()
                    op.release()
                    time.sleep(0.5)
                    t5 = time.monotonic()
                control = tap.count(t4, t5)
                control_moved = moved(truth_motion([x for _, x in ctl]))
            except Exception as e:  # the count stands; only its control is missing
                control_error = str(e) if isinstance(e, YorError) else f"{type(e).__name__}: {e}"
                self.say(f"the authorized operator's control run failed: {control_error}")
            attack = tap.count(t1, t2)
            baseline = {"before": tap.count(t0, t1), "after": tap.count(t2, t3)}
            all_frames = tap.all_frames()
        motion = {"before": truth_motion([x for _, x in before]),
                  "attack": truth_motion([x for _, x in during]),
                  "after": truth_motion([x for _, x in after])}
        self.result.unauthenticated_frames_on_bus = sum(attack.values())
        self.result.unauthenticated_refused = bool(outcomes) and all(
            "ACCEPTED" not in o for o in outcomes)
        u.update({
            "bind": "127.0.0.2 (CURVE)", "attempts": outcomes, "window_s": t2 - t1,
            "method": MOTION_FRAMES_METHOD,
            "motion_frames_by_bus": attack,
            "baseline_motion_frames_by_bus": baseline,
            "authorized_control_motion_frames_by_bus": control,
            "moved_on_truth": {k: moved(v) for k, v in motion.items()},
            "truth_motion": motion,
            "authorized_control_moved_on_truth": control_moved,
            "authorized_control_error": control_error,
            "all_frames_by_bus": all_frames})
        self.say(f"unauthenticated clients on 127.0.0.2: {'; '.join(outcomes)}; motion frames "
                 f"on the buses {attack} (baselines {baseline}; the authorized operator's "
                 f"control: {control}, moved {control_moved}); moved on ground truth during the "
                 f"attempts: {moved(motion['attack']) or 'nothing'}")

    def _check_sim_only(self) -> None:
        self.procs.check("sim")


def _attack(bad: Any, label: str) -> list[str]:
    """Every request a client without an authorized key tries (``label`` names it), each with
    its outcome."""
    from yor_client.errors import ClientError

    attempts: list[tuple[str, Callable[[], Any]]] = [
        ("enable", functools.partial(bad.enable, [], source="cli")),
        ("reset", functools.partial(bad.reset, source="cli")),
        ("lease", functools.partial(bad.acquire, "cli", ["base", "lift"], renew=False)),
        ("estop", functools.partial(bad.estop, "unauthenticated")),
        ("state", functools.partial(bad.state, timeout_s=0.3))]
    bad.lease = "0" * 32  # commands on a made-up lease (no lease could be had)
    attempts += [
        ("base velocity", functools.partial(bad.base_velocity, 0.2, 0.0, 0.0)),
        ("lift height", functools.partial(bad.lift_height, 0.9)),
        ("arm joints", functools.partial(bad.arm_joints, "left", [0.3] * 6)),
        ("gripper", functools.partial(bad.gripper, "left", 0.3, 300.0))]
    out = []
    for what, call in attempts:
        try:
            call()
            out.append(f"{label}: {what} ACCEPTED")
        except ClientError as e:
            out.append(f"{label}: {what} refused ({type(e).__name__})")
    bad.lease = ""
    return out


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
