"""The join between the running robot (:class:`~yor_host.runtime.robot.RobotRuntime`) and the
network interface: ONE place, used by ``yor supervise``.

:func:`api_for` builds the :class:`~yor_host.api.server.ApiServer` (not started) over a
:class:`RuntimeLink` around the runtime's supervisor, clock and re-entrant lock:

- :func:`measured_of` makes the wire's ``Measured`` (from the runtime's ``state()`` dict, the
  reference, or read from the runtime directly: :func:`measure_locked`, the same values without
  the dicts; :meth:`RuntimeLink.state` reads it and the supervisor's view under one hold of the
  runtime's lock, the 100 Hz state message's path): the lift's telemetry, the base's
  odometry / fused pose and its *measured* body velocity (the modules' measured states through
  the swerve kinematics), both arms (``q``,
  ``qd``, the MIT law's torque at the measured state, the end effector relative to the top of the
  lift: present once all of them are known), the grippers, and the navigation's status
  (:func:`nav_status`: the snapshot's values without its dict; the measured twist is solved again
  only when the module states change, bit for bit). The link
  adds every subsystem's supervisor state and latched fault, so the state carries a member per
  subsystem: ``lift``, ``base``, ``arm_left``, ``arm_right``, ``gripper_left``, ``gripper_right``
  (those wired) and ``nav`` (always; ``unavailable`` without a NavStack).
- :class:`RuntimeNavigation` is the link's ``Navigation``: ``navigate_to`` is the runtime's
  ``navigate_to`` (the planner), ``move_to`` its ``move_to`` (the position controller without
  the planner, ``yor_host.nav.tracker.MoveTo``; absolute in ``map`` / ``odom``, a delta in
  ``base``), ``cancel`` its ``cancel_navigation``; a new goal of either kind replaces the other.
  A goal is refused while the base is not ENABLED (and one in progress ends when it leaves
  ENABLED). It is also the link's ``Sensors``: a SLAM pose (its yaw from the quaternion) is
  queued for the runtime's nav loop (never waiting for the navigation's lock, which mapping
  holds for tens of ms), a depth cloud becomes the runtime's newest frame.
- :meth:`RuntimeLink.enable` brings an arm whose motors are off up first (MIT mode, motors on: it
  holds where it is), as :meth:`RobotRuntime.enable` does, then enables it in the supervisor.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np
from yor_client.messages import (
    ArmState,
    BaseState,
    GripperState,
    LiftState,
    Measured,
    NavStatus,
    Pose2,
    RobotState,
)

from yor_host.api.link import BusyError, SupervisorLink
from yor_host.api.server import ApiServer
from yor_host.config import RobotConfig
from yor_host.core.errors import CommandError
from yor_host.kinematics.se2 import SE2
from yor_host.runtime.robot import RobotRuntime
from yor_host.runtime.state import arm_arrays
from yor_host.runtime.state import measured_twist as _twist_of

__all__ = ["NAV_STATUS", "RuntimeLink", "RuntimeNavigation", "api_for", "link_for",
           "measured_of", "nav_status"]

#: The navigator's phase -> the wire's nav status (docs/api.md, State).
NAV_STATUS: Final[dict[str, str]] = {"idle": "idle", "waiting_for_map": "planning",
                                     "following": "driving", "docking": "driving",
                                     "moving": "driving", "arrived": "reached",
                                     "no_path": "failed"}
#: How long an API enable waits for an arm's motors to report enabled (the server's thread waits).
ARM_BRING_UP_S: Final[float] = 0.5
#: How long a navigation goal waits for the runtime's lock to read the base's state.
BUSY_S: Final[float] = 0.05
_MOVING: Final[frozenset[str]] = frozenset({"homing", "moving", "velocity"})


class RuntimeNavigation:
    """The link's ``Navigation`` over the runtime (see the module docstring)."""

    def __init__(self, runtime: RobotRuntime) -> None:
        self.runtime = runtime

    def _require(self, what: str, value: str = "goal") -> None:
        if self.runtime.nav_stack is None:
            raise CommandError("nav", what, value, "no navigation configured in this runtime "
                               "(RobotRuntime(nav=NavSetup(...)): no NavStack, no map)")

    def _goal(self, what: str, x_m: float, y_m: float, yaw_rad: float) -> SE2:
        self._require(what)
        for name, v in (("x_m", x_m), ("y_m", y_m), ("yaw_rad", yaw_rad)):
            if not math.isfinite(v):
                raise CommandError("nav", name, v, "must be finite")
        rt = self.runtime
        if rt.wiring.base is not None:
            if not rt.lock.acquire(timeout=BUSY_S):
                raise BusyError(f"the runtime held its lock for more than {BUSY_S:.3f} s")
            try:
                state = rt.supervisor.state("base").value
                latched = rt.supervisor.latched_reason("base")
            finally:
                rt.lock.release()
            if state != "enabled":
                raise CommandError("base", "state", state,
                                   f"{what} needs the base enabled (an operator enables it: yor "
                                   "enable base)" + (f"; latched: {latched}" if latched else ""))
        return SE2(x_m, y_m, yaw_rad)

    def move_to(self, x_m: float, y_m: float, yaw_rad: float, frame: str, now_s: float) -> None:
        if frame not in ("map", "odom", "base"):
            raise CommandError("nav", "frame", frame, "must be map, odom or base")
        self.runtime.move_to(self._goal("move_to", x_m, y_m, yaw_rad), frame)

    def navigate_to(self, x_m: float, y_m: float, yaw_rad: float, now_s: float) -> None:
        self.runtime.navigate_to(self._goal("navigate_to", x_m, y_m, yaw_rad))

    def cancel(self, now_s: float) -> None:
        self.runtime.cancel_navigation()

    # -- Sensors -------------------------------------------------------------------------------
    def slam(self, position_m: Any, quat_wxyz: Any, stamp_s: float, ok: bool,
             loop_closure: bool) -> str:
        self._require("slam_pose", "pose")
        w, x, y, z = quat_wxyz
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        pose = SE2(float(position_m[0]), float(position_m[1]), yaw)
        return self.runtime.feed_slam(pose, stamp_s, ok, loop_closure, wait=False)

    def cloud(self, points_camera: Any, base_t_camera: Any, stamp_s: float) -> None:
        self._require("depth_cloud", "cloud")
        self.runtime.feed_cloud(points_camera, base_t_camera, stamp_s)


# A base command from the network is stepped on arrival: its setpoint frames leave within the
# request's handling, not up to a base period (10 ms) later (bench/bench_latency.py: command to
# frame p50 ~7.8 ms -> ~1.5 ms on this machine).
STEP_ON_ARRIVAL: tuple[str, ...] = ("base",)


class RuntimeLink(SupervisorLink):
    """:class:`SupervisorLink` over a :class:`RobotRuntime`: arms are brought up on enable."""

    def __init__(self, runtime: RobotRuntime, **kw: Any) -> None:
        nav = RuntimeNavigation(runtime)
        kw.setdefault("step_on_arrival", STEP_ON_ARRIVAL)
        super().__init__(runtime.supervisor, runtime.clock,
                         lambda: measured_of(runtime, lock_timeout_s=self.lock_timeout_s),
                         runtime.lock, navigation=nav, sensors=nav, **kw)
        self.runtime = runtime
        self.world_hold = runtime.holds.hold
        self.world_reach = runtime.reach.reach
        self.end_reach = runtime.reach.cancel

    def enable(self, source_name: str, subsystems: Sequence[str] = ()) -> None:
        self._operator(source_name, "enable")
        known = self.supervisor.subsystems()
        for name in subsystems:
            if name not in known:
                raise CommandError(name, "subsystem", name, "unknown subsystem (known: "
                                   f"{', '.join(known)})")
        names = list(subsystems) or known
        arms = self.runtime.wiring.arms
        sides = [n[4:] for n in names if n.startswith("arm_") and n[4:] in arms
                 and self.supervisor.state(n).value == "disabled"
                 and not self.supervisor.latched_reason(n) and not self.supervisor.estop.latched]
        if sides:
            # Outside the link's lock (bring_up_arms takes the runtime's lock for its frames).
            self.runtime.bring_up_arms(sides, ARM_BRING_UP_S)
        super().enable(source_name, subsystems)

    def state(self) -> RobotState:
        """As :meth:`SupervisorLink.state`, with the supervisor's view and the measurements read
        under one hold of the runtime's lock (its loops wait once per state message, not
        three times); the navigation's status and the fused pose outside it, as before."""
        with self._locked():
            view = self._supervisor_view()
            inner = measure_locked(self.runtime)
        return self._robot_state(view, measured_from(self.runtime, inner))


def _sides(names: Sequence[str]) -> list[Literal["left", "right"]]:
    """The state message's arm sides of ``names`` (the holds' and the reach's arms)."""
    return [n for n in names if n == "left" or n == "right"]  # type: ignore[misc]


def _pose2(p: Mapping[str, float] | None) -> Pose2 | None:
    return None if p is None else Pose2(p["x_m"], p["y_m"], p["theta_rad"])


def _finite(values: Sequence[float | None] | None) -> np.ndarray | None:
    if values is None or any(v is None for v in values):
        return None
    if not math.isfinite(sum(values)):  # type: ignore[arg-type]  # NaN/inf: not finite
        return None
    return np.asarray(values, dtype=np.float64)


def _measured_twist(runtime: RobotRuntime, timeout_s: float) -> tuple[float, float, float] | None:
    drv = runtime.wiring.base_driver
    if drv is None or not runtime.lock.acquire(timeout=timeout_s):
        return None
    try:
        states = drv.module_states()  # type: ignore[attr-defined]
        if states is None:
            return None
        s = drv.kinematics.to_chassis_speeds(states)  # type: ignore[attr-defined]
    finally:
        runtime.lock.release()
    v = (float(s.vx_mps), float(s.vy_mps), float(s.omega_radps))
    return v if all(math.isfinite(x) for x in v) else None


def measured_of(runtime: RobotRuntime, st: Mapping[str, Any] | None = None, *,
                lock_timeout_s: float = 0.05) -> Measured:
    """The wire's ``Measured`` from the runtime's ``state()`` dict when given (the reference
    path), else read now from the runtime itself (:func:`measure_locked` under one hold of the
    runtime's lock, then :func:`measured_from`: the same values, without building the snapshot's
    dicts first).

    A runtime that holds its lock for longer than ``lock_timeout_s`` (a step stuck in a driver)
    is refused (``BusyError``), so the server's thread, which also serves the e-stop socket, is
    not held up by it."""
    if st is None:
        if not runtime.lock.acquire(timeout=lock_timeout_s):
            raise BusyError(f"the runtime held its lock for more than {lock_timeout_s:.3f} s: "
                            "no state this time")
        try:
            inner = measure_locked(runtime)
        finally:
            runtime.lock.release()
        return measured_from(runtime, inner)
    lift = None
    ls = st.get("lift")
    if ls is not None and ls.get("height_m") is not None:
        lift = LiftState(height_m=float(ls["height_m"]), velocity_mps=float(ls["velocity_mps"]),
                         homed=bool(ls["homed"]), moving=ls["lift_state"] in _MOVING)
    base = None
    bs = st.get("base")
    if bs is not None:
        odom = _pose2(bs["odometry"])
        twist = _measured_twist(runtime, lock_timeout_s)
        if odom is not None and twist is not None:
            base = BaseState(odom=odom, fused=_pose2(bs.get("fused_pose")), vx_mps=twist[0],
                             vy_mps=twist[1], omega_radps=twist[2])
    arms: dict[str, ArmState] = {}
    for side in ("left", "right"):
        a = st.get(f"arm_{side}")
        arm = None if a is None else _arm_of(a)
        if arm is not None:
            arms[side] = arm
    grippers: dict[str, GripperState] = {}
    for side in ("left", "right"):
        g = st.get(f"gripper_{side}")
        if g is not None and g.get("position_rad") is not None and g.get("effort_ma") is not None:
            grippers[side] = GripperState(position_rad=float(g["position_rad"]),
                                          current_ma=float(g["effort_ma"]))
    return Measured(lift=lift, base=base, arms=arms, grippers=grippers, nav=_nav(st.get("nav")),
                    world_holds=_sides(runtime.holds.holding),
                    reaching=_sides(runtime.reach.active))


def _arm_of(a: Mapping[str, Any]) -> ArmState | None:
    if a.get("ee_pose") is None:
        return None
    q, qd, tau = _finite(a["q_rad"]), _finite(a["qd_radps"]), _finite(a["tau_nm"])
    pos = _finite(a["ee_pose"]["position_m"])
    quat = _finite(a["ee_pose"]["quat_wxyz"])
    if q is None or qd is None or tau is None or pos is None or quat is None:
        return None  # absent until every part is measured (the wire carries no NaN)
    return ArmState(q=q, qd=qd, tau=tau, ee_pos=pos, ee_quat=quat)


_Inner = tuple[LiftState | None, Pose2 | None, tuple[float, float, float] | None,
               dict[str, ArmState], dict[str, GripperState]]


def measure_locked(runtime: RobotRuntime) -> _Inner:
    """The measurements read under the runtime's lock (the caller holds it): the lift, the
    odometry and the measured twist, the arms, the grippers -- exactly what ``measured_of``
    takes from ``state(full=False)`` (``tests/runtime/test_robot_runtime.py`` compares them)."""
    w = runtime.wiring
    lift = None
    if w.lift is not None and w.lift_driver is not None:
        tel = w.lift_driver.telemetry
        if tel is not None and tel.height_m is not None:
            lift = LiftState(height_m=float(tel.height_m), velocity_mps=float(tel.velocity_mps),
                             homed=bool(tel.homed), moving=tel.state in _MOVING)
    odom: Pose2 | None = None
    twist: tuple[float, float, float] | None = None
    if w.base is not None:
        p = runtime.odometry_pose
        odom = None if p is None else Pose2(p.x, p.y, p.theta)
        drv = w.base_driver
        states = None if drv is None else drv.module_states()  # type: ignore[attr-defined]
        if states is not None:
            twist = _twist_of(drv, states)
    arms: dict[str, ArmState] = {}
    for side in ("left", "right"):
        sub = w.arms.get(side)
        parts = None if sub is None else arm_arrays(runtime, side, sub)
        if parts is not None:
            q, qd, tau, pos, quat = parts
            arms[side] = ArmState(q=q, qd=qd, tau=tau, ee_pos=pos, ee_quat=quat)
    grippers: dict[str, GripperState] = {}
    for side in ("left", "right"):
        g = w.grippers.get(side)
        gs = None if g is None else g.state
        if gs is not None and gs.position_rad is not None and gs.current_ma is not None:
            grippers[side] = GripperState(position_rad=float(gs.position_rad),
                                          current_ma=float(gs.current_ma))
    return lift, odom, twist, arms, grippers


def measured_from(runtime: RobotRuntime, inner: _Inner) -> Measured:
    """``Measured`` from :func:`measure_locked`'s reading plus what is read outside the
    runtime's lock: the fused pose and the navigation's status (under its own lock)."""
    lift, odom, twist, arms, grippers = inner
    nav = nav_status(runtime)
    base = None
    if odom is not None and twist is not None:
        stack = runtime.nav_stack
        p = None if stack is None else stack.pose
        fused = None if p is None else Pose2(p.x, p.y, p.theta)
        base = BaseState(odom=odom, fused=fused, vx_mps=twist[0], vy_mps=twist[1],
                         omega_radps=twist[2])
    return Measured(lift=lift, base=base, arms=arms, grippers=grippers, nav=nav,
                    world_holds=_sides(runtime.holds.holding),
                    reaching=_sides(runtime.reach.active))


_NO_NAV: Final[str] = "no navigation configured in this runtime"
_NO_PATH: Final[str] = "no path to the goal on the current map (retried on every update)"


def nav_status(rt: RobotRuntime) -> NavStatus:
    """``_nav(nav_state(rt, lean=True))`` -- the state message's navigation status, the same
    values read under the navigation's lock -- without the snapshot's dict in between (100 Hz;
    ``tests/api/test_state_cost_paths.py`` compares the two)."""
    stack = rt.nav_stack
    if stack is None:
        return NavStatus(status="unavailable", message=_NO_NAV)
    with rt.nav_lock:
        nav = stack.navigator
        move = rt._move
        if move is None:
            phase: str = nav.phase.value
            g = nav.goal
            goal = None if g is None else Pose2(g.pose.x, g.pose.y, g.pose.theta)
            frame, reason = "map", nav.stop_reason or rt._nav_note
        else:
            phase, t = rt._move_phase, move.target
            goal = Pose2(t.x, t.y, t.theta)
            frame, reason = rt._move_frame, rt._move_reason
        mapper = ("threads" if not rt.cfg.nav.mapping_process else
                  "not started" if rt.mapper is None else rt.mapper.status)
        mode, slam_ok, slams, clouds = rt._nav_mode, stack.slam_ok, rt._slam_count, rt._cloud_seq
    phase = str(phase)
    message = str(reason or "")
    if phase == "no_path":
        message = message or _NO_PATH
    return NavStatus(status=NAV_STATUS.get(phase, phase), goal=goal, message=message,
                     mode=str(mode or ""), frame=str(frame or "map"),
                     slam_poses=int(slams or 0), clouds=int(clouds or 0),
                     mapper=str(mapper or ""), slam_ok=bool(slam_ok))


def _nav(n: Mapping[str, Any] | None) -> NavStatus:
    if n is None or not n.get("configured"):
        return NavStatus(status="unavailable", message=_NO_NAV)
    goal = n.get("goal")
    pose = None if goal is None else Pose2(goal["x_m"], goal["y_m"], goal["theta_rad"])
    phase = str(n["phase"])
    message = str(n.get("stop_reason") or "")
    if phase == "no_path":
        message = message or _NO_PATH
    return NavStatus(status=NAV_STATUS.get(phase, phase), goal=pose, message=message,
                     mode=str(n.get("mode") or ""), frame=str(n.get("frame") or "map"),
                     slam_poses=int(n.get("slam_poses") or 0), clouds=int(n.get("clouds") or 0),
                     mapper=str(n.get("mapper") or ""), slam_ok=bool(n.get("slam_ok", True)))


def link_for(runtime: RobotRuntime, cfg: RobotConfig) -> RuntimeLink:
    """The link around the runtime, with the ``[api]`` table's sources and reply bound."""
    return RuntimeLink(runtime, sources=cfg.api.source_names(),
                       operator_sources=cfg.api.operators,
                       lock_timeout_s=cfg.api.reply_timeout_s,
                       sensor_sources=cfg.api.sensors,
                       sensor_age_max_s=cfg.api.sensor_age_max_s)


def api_for(runtime: RobotRuntime, cfg: RobotConfig, *, keys: Path | None = None) -> ApiServer:
    """The network interface of a running runtime, bound per ``[api]`` once started (loopback
    by default; any other address only with CURVE, which ``ApiServer.start`` enforces)."""
    return ApiServer(link_for(runtime, cfg), cfg.api, keys=keys)
