"""End-effector targets in the world, reached by the whole body (base, lift, both arms).

:class:`WorldReach` is the runtime's whole-body command source: :meth:`WorldReach.reach` gives
an arm a target pose in the world (the map frame, the navigation's fused base pose); a loop at
``REACH_RATE_HZ`` (started with the first target, one of the runtime's loops) runs one
whole-body IK step (:class:`yor_host.arm.wholebody.WholeBodyIK`, Mink over base x, y, yaw, the
lift and both arms, its velocity limits the supervisor's caps) on the measured body -- the fused
pose, the lift's travel, both arms' joints -- and submits what it gives as the reaching source's
commands, each through the supervisor like any other: the base velocity (base frame), the lift
velocity (the lift's streaming command: slew-limited there, and it expires in the firmware if
not renewed), and each arm's joint target one step ahead, streamed (``ArmCommand.joint``'s
``stream_s``: approached so as to arrive when the next is due, where a plan to rest at each
one lags: bench/bench_reach_execution.py). An arm without a target keeps its EE
where it was in the world. Used when a world target is out of the arm's reach from where the
base and the lift are (the base and the lift move only as much as the IK needs).

:class:`ReachStep` is the decision of one step as a pure function of the measured body, so the
loop's logic is tested without devices: the commands, whether every target is reached
(``REACHED_POSITION_M``, ``REACHED_ROTATION_RAD``, with the base's measured motion below
``REST_SPEED_MPS`` and ``REST_YAW_RATE_RADPS``: ended while the base still rolls, its stop would
carry the EE off the target), and why it gave up (``TIMEOUT_S``; a step the IK blocked on a
collision). When it is done or gives up -- or a command of the subsystems' own
replaces it, or one of them leaves ENABLED, or a command is refused -- the base and the lift get
their stop and each arm its stop (it holds where it is), and the runtime's events say why.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final

import numpy as np
import numpy.typing as npt

from yor_host.commands import ArmCommand, LiftCommand, Source
from yor_host.core.errors import CommandError, YorError
from yor_host.kinematics.swerve import ChassisSpeeds
from yor_host.runtime.loop import FixedRateLoop
from yor_host.safety.supervisor import State

if TYPE_CHECKING:
    from yor_host.arm.wholebody import WholeBodyIK, WholeBodyState
    from yor_host.runtime.robot import RobotRuntime

__all__ = ["REACH_RATE_HZ", "REACH_SUBSYSTEMS", "ReachDecision", "ReachStep", "WorldReach"]

REACH_RATE_HZ: Final[float] = 50.0
REACHED_POSITION_M: Final[float] = 0.005
REACHED_ROTATION_RAD: Final[float] = math.radians(3.0)
# ... with the base this slow (measured): a reach ended while the base still moves leaves the
# base's stop to carry the EE off the target (42 mm seen with streamed arms) [project choice].
REST_SPEED_MPS: Final[float] = 0.01
REST_YAW_RATE_RADPS: Final[float] = 0.03
TIMEOUT_S: Final[float] = 60.0
REACH_SUBSYSTEMS: Final[tuple[str, ...]] = ("base", "lift", "arm_left", "arm_right")
Target = tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]


def _rotation_error(qa: npt.ArrayLike, qb: npt.ArrayLike) -> float:
    a, b = np.asarray(qa, dtype=np.float64), np.asarray(qb, dtype=np.float64)
    d = abs(float(np.dot(a / np.linalg.norm(a), b / np.linalg.norm(b))))
    return 2.0 * math.acos(min(1.0, d))


def check_target(arm: str, pos: Any, quat: Any) -> Target:
    """A world target as arrays; CommandError naming the field otherwise."""
    p = np.asarray(pos, dtype=np.float64)
    q = np.asarray(quat, dtype=np.float64)
    if p.shape != (3,) or not np.isfinite(p).all():
        raise CommandError(arm, "pos", pos, "must be 3 finite numbers (m, map frame)")
    n = float(np.linalg.norm(q)) if q.shape == (4,) and np.isfinite(q).all() else 0.0
    if n < 0.5:
        raise CommandError(arm, "quat", quat, "must be a unit quaternion (w, x, y, z)")
    return p, q / n


@dataclass(frozen=True)
class ReachDecision:
    """One step: the commands (None once done or given up), ``done`` (every target reached),
    ``why`` (given up: the reason), and each arm's error now (position m, rotation rad)."""

    base: ChassisSpeeds | None
    lift_mps: float | None
    q_target: dict[str, npt.NDArray[np.float64]] | None
    done: bool
    why: str
    errors: dict[str, tuple[float, float]]


class ReachStep:
    """The loop's decision (module docstring), on the caller's IK and clock."""

    def __init__(self, ik: WholeBodyIK, started_s: float, timeout_s: float = TIMEOUT_S) -> None:
        self.ik = ik
        self.started_s = started_s
        self.timeout_s = timeout_s

    def __call__(self, state: WholeBodyState, targets: Mapping[str, Target], now_s: float,
                 dt_s: float, base_twist: tuple[float, float, float] = (0.0, 0.0, 0.0)
                 ) -> ReachDecision:
        """``base_twist``: the base's measured (vx, vy m/s, yaw rate rad/s): done only once it
        is at rest too (``REST_SPEED_MPS``, ``REST_YAW_RATE_RADPS``); until then the steps go
        on, the arms keeping the EEs on their targets while the base slows."""
        errors = {}
        for side, (p, q) in targets.items():
            at_p, at_q = self.ik.ee_world(state, side)
            errors[side] = (float(np.linalg.norm(at_p - p)), _rotation_error(at_q, q))
        if all(e[0] <= REACHED_POSITION_M and e[1] <= REACHED_ROTATION_RAD
               for e in errors.values()) and (
                math.hypot(base_twist[0], base_twist[1]) <= REST_SPEED_MPS
                and abs(base_twist[2]) <= REST_YAW_RATE_RADPS):
            return ReachDecision(None, None, None, True, "", errors)
        if now_s - self.started_s > self.timeout_s:
            worst = max(errors.values())
            why = (f"not reached within {self.timeout_s:g} s (EE {worst[0] * 1000:.1f} mm, "
                   f"{math.degrees(worst[1]):.1f} deg from its target)")
            return ReachDecision(None, None, None, False, why, errors)
        cmd = self.ik.step(state, dict(targets), dt_s)
        if cmd.blocked:
            return ReachDecision(None, None, None, False, "the whole body would collide: "
                                 + ", ".join(cmd.blocked[:4]), errors)
        return ReachDecision(ChassisSpeeds(cmd.vx_mps, cmd.vy_mps, cmd.omega_radps), cmd.lift_mps,
                             cmd.q_target, False, "", errors)


class WorldReach:
    """The world targets of one runtime (module docstring)."""

    def __init__(self, runtime: RobotRuntime) -> None:
        self.rt = runtime
        self._targets: dict[str, Target] = {}
        self._source: Source | None = None
        self._step: ReachStep | None = None
        self._ik: WholeBodyIK | None = None
        self._loop: FixedRateLoop | None = None
        self.last: ReachDecision | None = None
        self.outcome = ""  # "reached", or why the last goal ended

    @property
    def active(self) -> tuple[str, ...]:
        """The arms with a world target now."""
        return tuple(sorted(self._targets))

    def reach(self, source: Source, arm: str, pos: Any, quat: Any) -> None:
        """``arm``'s EE (``arm_left``/``arm_right``) to a world pose (map frame, quat wxyz), by
        the whole body, as ``source``'s commands. Raises CommandError naming what is missing (the
        navigation's fused pose, the arm model, a subsystem not enabled, a bad target)."""
        from yor_host.arm.wholebody import WholeBodyIK, WholeBodyLimits

        rt = self.rt
        side = arm[4:] if arm.startswith("arm_") else arm
        name = f"arm_{side}"
        if side not in rt.wiring.arms or len(rt.wiring.arms) != 2 or rt.wiring.base is None:
            raise CommandError(name, "arm", arm, "reaching in the world needs the base, the lift "
                                                 "and both arms in this runtime")
        target = check_target(name, pos, quat)
        if rt.wiring.arm_model is None or rt.holds.fused_pose(0.05) is None:
            raise CommandError(name, "pos", pos, "reaching in the world needs the navigation's "
                                                 "fused base pose and the arm model")
        with rt.locked():
            for n in REACH_SUBSYSTEMS:
                state = rt.supervisor.state(n)
                if state is not State.ENABLED:
                    raise CommandError(n, "state", state.value,
                                       "not enabled: an operator enables it (yor enable)")
        if self._ik is None:  # its own model: the IK is not thread-safe
            from yor_host.arm.model import YorModel

            caps = rt.cfg.base  # the teleop and policy caps the supervisor applies again
            self._ik = WholeBodyIK(
                YorModel.load(collision_margin_m=rt.cfg.arms.self_collision_margin_m),
                WholeBodyLimits(base_speed_mps=caps.v_max_mps,
                                base_yaw_rate_radps=caps.yaw_rate_max_radps,
                                lift_speed_mps=rt.cfg.lift.speed_max_mps))
        if source is not self._source or not self._targets:
            self._step = ReachStep(self._ik, rt.clock.now())
        self._source = source
        self._targets[side] = target
        self.outcome = ""
        if self._loop is None:
            self._loop = FixedRateLoop("reach", 1.0 / REACH_RATE_HZ, self.step,
                                       on_error=rt._loop_error)
            rt.loops.append(self._loop)
            self._loop.start()
        rt._event(name, f"EE to {np.round(target[0], 4).tolist()} m in the world (whole body)")

    def cancel(self, why: str) -> None:
        """End the goal (if any): the base, the lift and both arms get their stop."""
        rt = self.rt
        if not self._targets or self._source is None:
            return
        source = self._source
        self._targets.clear()
        self.outcome = why
        with rt.locked() as now:
            subs = {sub.name: sub for sub in rt.wiring.subsystems}
            for n in REACH_SUBSYSTEMS:
                if n in subs and rt.supervisor.state(n) is State.ENABLED:
                    rt.supervisor.submit(source, n, subs[n].stop_command(), now)
        rt._event("reach", f"whole-body reach ended: {why}")

    def _state(self) -> WholeBodyState | None:
        from yor_host.arm.wholebody import WholeBodyState

        rt = self.rt
        pose = rt.holds.fused_pose(0.002)
        if pose is None:
            return None
        arms = rt.wiring.arms
        q = {s: [float(v) for v in sub.driver.state.q] for s, sub in arms.items()}
        if not all(math.isfinite(v) for qs in q.values() for v in qs):
            return None
        travel = float(next(iter(arms.values())).lift_travel_m())
        return WholeBodyState(base=pose[0], lift_travel_m=travel, q=q)

    def step(self, _t: float) -> None:
        """The loop's step: one IK step on the measured body, its commands submitted."""
        rt = self.rt
        if not self._targets or self._step is None or self._source is None:
            return
        state = self._state()
        if state is None:
            return  # the pose busy or an arm not measured: this step skipped
        with rt.locked() as now:
            off = [n for n in REACH_SUBSYSTEMS if rt.supervisor.state(n) is not State.ENABLED]
            twist, _rate = rt.holds.motion(now)  # the base's measured motion: done at rest
        if off:
            self.cancel(f"{off[0]} is {rt.supervisor.state(off[0]).value}")
            return
        try:
            d = self._step(state, self._targets, now, 1.0 / REACH_RATE_HZ, twist)
        except YorError as e:
            self.cancel(f"whole-body IK: {e}")
            return
        self.last = d
        if d.done or d.why:
            self.cancel("reached" if d.done else d.why)
            return
        assert d.base is not None and d.lift_mps is not None and d.q_target is not None
        source = self._source
        try:
            with rt.locked() as now:
                rt.supervisor.submit(source, "base", d.base, now)
                rt.supervisor.submit(source, "lift", LiftCommand.velocity(d.lift_mps), now)
                for side, q in d.q_target.items():
                    rt.supervisor.submit(source, f"arm_{side}", ArmCommand.joint(
                        [float(v) for v in q], stream_s=1.0 / REACH_RATE_HZ), now)
        except YorError as e:
            self.cancel(f"refused: {e}")
