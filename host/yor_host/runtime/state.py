"""What the state stream publishes: :func:`snapshot` of a
:class:`~yor_host.runtime.robot.RobotRuntime` (``RobotRuntime.state()``), a plain, JSON-ready
dict. Keys (stable):

- ``t_s``: the runtime clock's time of the snapshot; ``estop``: ``{"latched", "reason",
  "inputs"}``.
- every subsystem ``lift``, ``base``, ``arm_left``, ``arm_right`` (and ``gripper_left``,
  ``gripper_right`` when wired) has: ``state`` (``disabled`` / ``enabled`` / ``fault`` /
  ``estopped``), ``latched`` (the latched fault's reason, ``""`` when none), ``device_faults``
  (device -> faults and notices of its last feedback), ``feedback_age_s`` (the stalest device,
  ``null`` before any), ``device`` (``{"present": bool, "error": str}``), plus:
- ``lift``: ``height_m``, ``velocity_mps``, ``homed``, ``lift_state`` (the firmware's), all
  ``null`` without telemetry.
- ``base``: ``odometry`` and ``fused_pose`` (``{"x_m", "y_m", "theta_rad"}``; the fused pose is
  the navigation's estimate, ``null`` without navigation), ``verified``,
  ``verification_problem``, ``last_output`` (``{"vx_mps", "vy_mps", "omega_radps"}``).
- ``arm_*``: ``q_rad``, ``qd_radps``, ``current_a`` (measured), ``tau_nm`` (the MIT law's torque
  at the measured state, ``null`` before a command), ``ee_pose`` (``{"position_m": [x, y, z],
  "quat_wxyz": [...]}`` relative to the top of the lift; ``null`` until measured), ``enabled``
  (all motors), ``park_phase``.
- ``gripper_*``: ``position_rad`` (jaw servo shaft), ``effort_ma`` (its measured current: the
  grip force), ``goal_position_rad``, ``gripping`` (an object held); ``null`` before a read.
- ``nav``: ``configured``; when configured ``mode`` (``navigate_to``, ``move_to`` or ``""``),
  ``phase`` (the navigator's, or a move_to's ``moving`` / ``arrived``), ``goal`` (pose or
  ``null``), ``frame`` (the goal's: ``map``, or ``odom`` for a move_to in odom or base),
  ``stop_reason``, ``plans``, ``map_updates``, ``cost_updates``, ``slam_ok``, ``slam_poses``
  (fused), ``slam_verdicts`` (the fusion's verdict -> count) and ``clouds`` (received);
  ``mapper`` (the mapping worker: ``running``, ``down: exit code N, restarting in T s``, ``not
  started``, ``stopped``; ``threads`` without it) and, with it, ``mapper_counts`` (its pid,
  restarts, clouds sent / not sent, maps received / refused, the worker's drops and refusals).
- ``loops``: loop name -> ``{"iterations", "overruns", "period_p99_s", "step_p99_s",
  "errors"}``.
"""

from __future__ import annotations

import math
import struct
import weakref
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any, Final

import numpy as np

from yor_host.kinematics.se2 import SE2
from yor_host.safety.arm import ArmSubsystem

if TYPE_CHECKING:
    from yor_host.runtime.robot import RobotRuntime

__all__ = ["arm_arrays", "arm_state", "loops_summary", "measured_twist", "nav_state", "pose_dict",
           "snapshot"]

# The loops' statistics (percentiles over up to 10k samples per loop, a sort each) are recomputed
# this often for the 100 Hz state stream, outside the runtime's lock (bench/bench_runtime.py:
# 0.12-0.18 core-s/s and ~2 ms of every 10 ms with the lock held, when done at every call).
LOOP_STATS_EVERY_S = 1.0


def pose_dict(p: SE2 | None) -> dict[str, float] | None:
    return None if p is None else {"x_m": p.x, "y_m": p.y, "theta_rad": p.theta}


def _floats(v: Iterable[float]) -> list[float | None]:
    return [float(x) if math.isfinite(x) else None for x in v]


def snapshot(rt: RobotRuntime, full: bool = True) -> dict[str, Any]:
    """The state stream's snapshot of ``rt`` (the keys: the module docstring). Taken with the
    runtime's lock held; the loops' statistics and the navigation's status outside it.

    ``full=False``: only the measurements (each subsystem's measured members and ``nav``, none
    of the supervisor's per-subsystem status, the e-stop or the loops), what the network
    interface's 100 Hz state message takes from it (the supervisor's view it reads itself)."""
    with rt.locked() as now:
        out: dict[str, Any] = {"t_s": now}
        if full:
            out["estop"] = {
                "latched": rt.supervisor.estop.latched, "reason": rt.supervisor.estop.reason,
                "inputs": {k: v for k, v in rt.supervisor.estop.inputs.items()}}
        for name in rt.supervisor.subsystems():
            out[name] = _common(rt, name, now) if full else {}
        w = rt.wiring
        if w.lift is not None and w.lift_driver is not None:
            tel = w.lift_driver.telemetry
            out["lift"].update({
                "height_m": tel.height_m if tel is not None else None,
                "velocity_mps": tel.velocity_mps if tel is not None else None,
                "homed": tel.homed if tel is not None else None,
                "lift_state": tel.state if tel is not None else None})
        if w.base is not None:
            last = w.base.last_output
            out["base"].update({
                "odometry": pose_dict(rt.odometry_pose), "fused_pose": None,
                "verified": not w.base.verification_problem,
                "verification_problem": w.base.verification_problem,
                "last_output": {"vx_mps": last.vx_mps, "vy_mps": last.vy_mps,
                                "omega_radps": last.omega_radps}})
        for side, sub in w.arms.items():
            out[f"arm_{side}"].update(arm_state(rt, side, sub))
        for side, sub in w.grippers.items():
            gs = sub.state
            out[f"gripper_{side}"].update({
                "position_rad": gs.position_rad if gs is not None else None,
                "effort_ma": gs.current_ma if gs is not None else None,
                "goal_position_rad": gs.goal_position_rad if gs is not None else None,
                "gripping": gs.gripping if gs is not None else None})
    if full:
        out["loops"] = loops_summary(rt, now)
    out["nav"] = nav_state(rt)
    if rt.nav_stack is not None and "base" in out:
        out["base"]["fused_pose"] = pose_dict(rt.nav_stack.pose)
    return out



def loops_summary(rt: RobotRuntime, now: float) -> dict[str, dict[str, object]]:
    """The loops' statistics for the snapshot, refreshed every ``LOOP_STATS_EVERY_S`` (each
    loop's stats() takes only that loop's lock)."""
    if now - rt._loop_summary_at >= LOOP_STATS_EVERY_S or not rt._loop_summary:
        rt._loop_summary = {
            loop.name: {k: v for k, v in loop.stats().to_dict().items()
                        if k in ("iterations", "overruns", "period_p99_s", "step_p99_s",
                                 "errors")}
            for loop in rt.loops}
        rt._loop_summary_at = now
    return rt._loop_summary


def nav_state(rt: RobotRuntime, lean: bool = False) -> dict[str, Any]:
    """The snapshot's ``nav`` member (the module docstring), under the navigation's lock.

    ``lean=True``: only what the network interface's state message carries (``configured``,
    ``mode``, ``phase``, ``goal``, ``frame``, ``stop_reason``, ``slam_ok``, ``slam_poses``,
    ``clouds``, ``mapper``), the same values; not the counters (``plans``, ``map_updates``, ...,
    ``mapper_counts``), which it does not read."""
    stack = rt.nav_stack
    if stack is None:
        return {"configured": False}
    with rt.nav_lock:
        status = stack.navigator.status()
        goal = status.goal
        mapper = ("threads" if not rt.cfg.nav.mapping_process else
                  "not started" if rt.mapper is None else rt.mapper.status)
        out: dict[str, Any] = {
            "configured": True, "mode": rt._nav_mode, "phase": status.phase.value,
            "goal": None if goal is None else {**(pose_dict(goal.pose) or {}),
                                               "dock": goal.dock, "name": goal.name},
            "frame": "map", "stop_reason": status.stop_reason or rt._nav_note}
        if lean:
            out.update({"slam_ok": stack.slam_ok, "slam_poses": rt._slam_count,
                        "clouds": rt._cloud_seq, "mapper": mapper})
        else:
            out.update({"plans": status.plans,
                        "map_updates": stack.map_updates, "cost_updates": stack.cost_updates,
                        "slam_ok": stack.slam_ok, "slam_poses": rt._slam_count,
                        "slam_verdicts": dict(rt._slam_verdicts),
                        "clouds": rt._cloud_seq, "mapper": mapper})
            if rt.mapper is not None:
                out["mapper_counts"] = rt.mapper.counts()
        move = rt._move
        if move is not None:
            out.update({"phase": rt._move_phase, "frame": rt._move_frame,
                        "goal": {**(pose_dict(move.target) or {}), "dock": False, "name": ""},
                        "stop_reason": rt._move_reason})
        return out

def _common(rt: RobotRuntime, name: str, now: float) -> dict[str, Any]:
    sup = rt.supervisor
    ages = [a for a in sup.feedback_age_s(name, now).values()]
    worst = max(ages) if ages else math.inf
    present, error = rt.device_status(name)
    return {"state": sup.state(name).value, "latched": sup.latched_reason(name),
            "device_faults": {k: list(v) for k, v in sup.device_faults(name).items()},
            "feedback_age_s": worst if math.isfinite(worst) else None,
            "device": {"present": present, "error": error}}

# The end effector's pose by side, for the joint angles and lift travel it was computed at: in a
# hold the measured angles repeat (0.001 rad feedback), so the 100 Hz stream rarely needs the FK.
# Per side ``[key, ee, arrays]`` (:func:`_ee_entry`).
_EE_CACHE: weakref.WeakKeyDictionary[Any, dict[str, list[Any]]] = weakref.WeakKeyDictionary()
_UNMADE: Final = object()  # an entry's arrays not made yet


def arm_state(rt: RobotRuntime, side: str, sub: ArmSubsystem) -> dict[str, Any]:
    """The snapshot's ``arm_*`` measurements (the module docstring); with the runtime's lock."""
    st = sub.driver.state
    q, qd = list(st.q), list(st.qd)
    q_ok = math.isfinite(sum(q))  # a NaN/inf anywhere makes the sum non-finite
    tau = None
    mit = getattr(sub, "last_mit", None)
    if mit is not None and q_ok and math.isfinite(sum(qd)):
        tau = _floats(_mit_torque(mit, q, qd))
    ee = None
    model = rt.wiring.arm_model
    if model is not None and q_ok:
        ee = _ee_pose(rt, side, sub, model, q)
        ee = {k: list(v) for k, v in ee.items()}  # the caller may change its copy
    return {"q_rad": _floats(q), "qd_radps": _floats(qd),
            "current_a": _floats(st.current), "tau_nm": tau, "ee_pose": ee,
            "enabled": st.all_enabled, "park_phase": sub.park_phase}


_F64: Final = np.dtype(np.float64)


def _float_list(v: Any) -> list[float]:
    """``np.asarray(v, dtype=float).tolist()``; a float64 array's own ``tolist()`` (the same
    floats) without the conversion call."""
    if type(v) is np.ndarray and v.dtype is _F64:
        out: list[float] = v.tolist()
        return out
    return np.asarray(v, dtype=float).tolist()  # type: ignore[no-any-return]


def _mit_torque(mit: Any, q: list[float], qd: list[float]) -> list[float]:
    """The joint torques the last MIT command asks at (q, qd): kp (q_ref - q) + kd (qd_ref - qd)
    + tau_ff, per joint."""
    kp, qr, kd, qdr, ff = (_float_list(mit.kp), _float_list(mit.q_ref), _float_list(mit.kd),
                           _float_list(mit.qd_ref), _float_list(mit.tau_ff))
    return [kp[j] * (qr[j] - q[j]) + kd[j] * (qdr[j] - qd[j]) + ff[j] for j in range(len(q))]


def _ee_entry(rt: RobotRuntime, side: str, sub: ArmSubsystem, model: Any,
              q: list[float]) -> list[Any]:
    """The cache entry ``[key, ee, arrays]`` of the arm's EE pose at (q, lift travel), computed
    on a miss (``arrays``: :func:`arm_arrays`' pair, made from ``ee`` on its first use)."""
    travel = float(sub.lift_travel_m())
    key = (*q, travel)
    cache = _EE_CACHE.get(rt)
    if cache is None:
        cache = _EE_CACHE.setdefault(rt, {})
    hit = cache.get(side)
    if hit is not None and hit[0] == key:
        return hit
    pos, quat = model.ee_pose(side, np.asarray(q, dtype=float), travel)
    ee = {"position_m": _floats(pos.tolist()), "quat_wxyz": _floats(quat.tolist())}
    entry = [key, ee, _UNMADE]
    cache[side] = entry
    return entry


def _ee_pose(rt: RobotRuntime, side: str, sub: ArmSubsystem, model: Any,
             q: list[float]) -> dict[str, list[float | None]]:
    """The arm's EE pose relative to the top of the lift, cached per (q, lift travel): the
    runtime's one copy, shared by the snapshot and the state message (do not change it)."""
    ee: dict[str, list[float | None]] = _ee_entry(rt, side, sub, model, q)[1]
    return ee


def _array(values: list[float | None]) -> np.ndarray | None:
    """``values`` as float64, or None when one is missing or not finite (the wire has no NaN)."""
    if None in values or not math.isfinite(sum(values)):  # type: ignore[arg-type]
        return None
    return np.asarray(values, dtype=np.float64)


def _ee_arrays(entry: list[Any]) -> tuple[np.ndarray, np.ndarray] | None:
    """The entry's (position, quaternion) as float64 arrays, made once per pose and read-only:
    successive state messages share them while the arm holds still (none may change them)."""
    arrays = entry[2]
    if arrays is _UNMADE:
        ee = entry[1]
        pos, quat = _array(ee["position_m"]), _array(ee["quat_wxyz"])
        arrays = None
        if pos is not None and quat is not None:
            pos.flags.writeable = quat.flags.writeable = False
            arrays = (pos, quat)
        entry[2] = arrays
    out: tuple[np.ndarray, np.ndarray] | None = arrays
    return out


def arm_arrays(rt: RobotRuntime, side: str,
               sub: ArmSubsystem) -> tuple[np.ndarray, ...] | None:
    """The state message's arm members from :func:`arm_state`'s values, as float64 arrays:
    ``(q, qd, tau, ee_position, ee_quat_wxyz)``, or None until every one is measured and
    finite. The same numbers (the same arithmetic, the same end-effector cache) without the
    snapshot's lists and copies; with the runtime's lock."""
    model = rt.wiring.arm_model
    mit = getattr(sub, "last_mit", None)
    if model is None or mit is None:
        return None
    st = sub.driver.state
    q, qd = list(st.q), list(st.qd)
    if not (math.isfinite(sum(q)) and math.isfinite(sum(qd))):
        return None
    tau = _mit_torque(mit, q, qd)
    if not math.isfinite(sum(tau)):
        return None
    ee = _ee_arrays(_ee_entry(rt, side, sub, model, q))
    if ee is None:
        return None
    return (np.asarray(q, dtype=np.float64), np.asarray(qd, dtype=np.float64),
            np.asarray(tau, dtype=np.float64), ee[0], ee[1])


# The base's measured twist by driver: (kinematics, the module states' exact bits, the twist).
# A base at rest repeats its module states, so the 100 Hz state message rarely needs the solve.
_TWIST_CACHE: weakref.WeakKeyDictionary[Any, tuple[Any, bytes, Any]] = (
    weakref.WeakKeyDictionary())


def measured_twist(drv: Any, states: Sequence[Any]) -> tuple[float, float, float] | None:
    """The base's measured body twist (vx, vy m/s, yaw rate rad/s):
    ``drv.kinematics.to_chassis_speeds(states)`` as finite floats (None if one is not), the last
    one again when the states are bit for bit the last ones (-0.0 is not 0.0 here). Used by the
    state message and the world holds."""
    kin = drv.kinematics
    key = struct.pack(f"<{2 * len(states)}d",
                      *[x for st in states for x in (st.speed_mps, st.angle_rad)])
    hit = _TWIST_CACHE.get(drv)
    if hit is not None and hit[0] is kin and hit[1] == key:
        twist: tuple[float, float, float] | None = hit[2]
        return twist
    s = kin.to_chassis_speeds(states)
    v = (float(s.vx_mps), float(s.vy_mps), float(s.omega_radps))
    twist = v if all(math.isfinite(x) for x in v) else None
    _TWIST_CACHE[drv] = (kin, key, twist)
    return twist
