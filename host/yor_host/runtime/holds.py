"""The end effectors a :class:`~yor_host.runtime.robot.RobotRuntime` holds still in the world.

:meth:`WorldHolds.hold` starts (or ends) a hold: the EE's world pose is fixed from the fused base
pose (and the odometry pose it was predicted with), the lift's travel and the measured EE
(:class:`yor_host.arm.world_hold.WorldHold`); a loop at ``HOLD_RATE_HZ`` (started with the first
hold, one of the runtime's loops) recomputes each held arm's target relative to the lift top and
submits it, under the runtime's lock, as the holding source's task command. A refused target or
the arm leaving ENABLED ends that hold (said in the runtime's events); its end submits the arm's
stop, so it holds where it is.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from yor_host.arm.world_hold import ODOMETRY_ANCHORED, WorldHold
from yor_host.commands import ArmCommand, Source
from yor_host.core.errors import CommandError, YorError
from yor_host.kinematics.se2 import SE2
from yor_host.runtime.loop import FixedRateLoop
from yor_host.runtime.state import measured_twist
from yor_host.safety.supervisor import State

if TYPE_CHECKING:
    from yor_host.runtime.robot import RobotRuntime

__all__ = ["HOLD_RATE_HZ", "WorldHolds"]

HOLD_RATE_HZ = 120.0  # an EE held in the world: its target recomputed at the localizer's rate


class WorldHolds:
    """The holds of one runtime (module docstring)."""

    def __init__(self, runtime: RobotRuntime) -> None:
        self.rt = runtime
        self._holds: dict[str, tuple[Any, Source]] = {}  # side -> (its WorldHold, the source)
        self._loop: FixedRateLoop | None = None

    def hold(self, source: Source, arm: str, hold: bool) -> None:
        """Start (``hold``) or end holding ``arm``'s EE (``arm_left``/``arm_right``) still in
        the world (yor_host.arm.world_hold): its world pose fixed now from the fused base pose,
        the lift's travel and the measured EE; then at ``HOLD_RATE_HZ`` its target relative to
        the lift top submitted as ``source``'s task command. Ending it (or a refused target, or
        the arm leaving ENABLED) submits the arm's stop: it holds where it is. Raises
        CommandError naming what is missing."""
        rt = self.rt
        side = arm[4:] if arm.startswith("arm_") else arm
        name = f"arm_{side}"
        sub = rt.wiring.arms.get(side)
        if sub is None:
            raise CommandError(name, "arm", arm, f"no such arm in this runtime "
                                                 f"({', '.join(rt.wiring.arms) or 'none'})")
        if not hold:
            with rt.locked() as now:
                if self._holds.pop(side, None) is not None:
                    rt.supervisor.submit(source, name, sub.stop_command(), now)
            return
        model: Any = rt.wiring.arm_model
        pose = self.fused_pose(0.05)
        if model is None or pose is None:
            raise CommandError(name, "hold", "true", "holding an EE in the world needs the "
                                                     "navigation's fused base pose and the arm "
                                                     "model" + ("" if rt.nav_stack is None
                                                                else " (the pose was busy)"))
        with rt.locked() as now:
            state = rt.supervisor.state(name)
            if state is not State.ENABLED:
                raise CommandError(name, "state", state.value, "not enabled: an operator "
                                                               "enables it (yor enable)")
            q = np.asarray(list(sub.driver.state.q), dtype=np.float64)
            if not np.isfinite(q).all():
                raise CommandError(name, "q", "not measured", "no joint feedback yet")
            travel = float(sub.lift_travel_m())
            pos, quat = model.ee_pose(side, q, travel)
            # With a base the odometry carries the motion and the SLAM's correction is followed
            # slowly; without, the paper's smoothing of the pose (yor_host.arm.world_hold).
            h = WorldHold(model.lift_top_in_base_m, ODOMETRY_ANCHORED
                          if rt.wiring.base_driver is not None else None)
            h.start(now, pose[0], pose[1], travel, pos, quat)
            self._holds[side] = (h, source)
        if self._loop is None:
            self._loop = FixedRateLoop("hold", 1.0 / HOLD_RATE_HZ, self.step,
                                            on_error=rt._loop_error)
            rt.loops.append(self._loop)
            self._loop.start()
        rt._event(name, f"EE held in the world at {np.round(pos, 4).tolist()} m (lift top)")

    def fused_pose(self, timeout_s: float) -> tuple[tuple[float, float, float],
                                                     tuple[float, float, float]] | None:
        """The fused pose and the odometry pose it was predicted with (one instant), as
        (x, y, yaw) each; None without navigation or when its lock stays busy."""
        rt = self.rt
        stack = rt.nav_stack
        if stack is None or not rt.nav_lock.acquire(timeout=timeout_s):
            return None
        try:
            p: SE2 = stack.pose
            o = rt._fused_odometry
        finally:
            rt.nav_lock.release()
        return (p.x, p.y, p.theta), (o.x, o.y, o.theta)

    def motion(self, now: float) -> tuple[tuple[float, float, float], float]:
        """The base's measured body velocity (vx, vy m/s, yaw rate rad/s; from its modules'
        states) and the lift's measured rate (m/s, + up), zero where not measured (no base or
        lift, a stale lift, a non-finite reading): what moves a world-fixed target relative to
        the lift top. Call under the runtime's lock."""
        w = self.rt.wiring
        twist = (0.0, 0.0, 0.0)
        drv: Any = w.base_driver
        states = drv.module_states() if drv is not None else None
        if states is not None:
            twist = measured_twist(drv, states) or twist
        rate = 0.0
        lift = w.lift_driver
        tel = lift.telemetry if lift is not None else None
        if tel is not None and tel.homed and not lift.is_stale(now):  # type: ignore[union-attr]
            r = float(tel.velocity_mps)
            rate = r if math.isfinite(r) else 0.0
        return twist, rate

    def step(self, _t: float) -> None:
        """The hold loop's step: every held arm's target, under the runtime's lock."""
        rt = self.rt
        if not self._holds:
            return
        pose = self.fused_pose(0.002)  # the pose busy: this step skipped, the next one on time
        if pose is None:
            return
        with rt.locked() as now:
            base_twist, lift_rate = self.motion(now)
            for side, (h, source) in list(self._holds.items()):
                name = f"arm_{side}"
                sub = rt.wiring.arms[side]
                state = rt.supervisor.state(name)
                why = "" if state is State.ENABLED else f"the arm is {state.value}"
                if not why:
                    try:
                        travel = float(sub.lift_travel_m())
                        pos, quat = h.step(now, pose[0], pose[1], travel)
                        twist = h.twist(pos, travel, base_twist, lift_rate)
                        rt.supervisor.submit(source, name, ArmCommand.task(
                            pos.tolist(), quat.tolist(), twist), now)
                    except (YorError, ValueError) as e:
                        why = f"target refused: {e}"
                if why:
                    if state is State.ENABLED:
                        rt.supervisor.submit(source, name, sub.stop_command(), now)
                    rt._event(name, f"world hold ended: {why}")  # said, then no longer held
                    del self._holds[side]

    @property
    def holding(self) -> tuple[str, ...]:
        """The arms whose EE is held in the world now."""
        return tuple(sorted(self._holds))
