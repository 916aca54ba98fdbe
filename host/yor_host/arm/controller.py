"""One arm's 200 Hz control step: target -> Ruckig reference -> feed-forward + stiffness -> MIT.

`ArmController` is a step function with explicit time (docs/architecture.md principle 2): the runner
calls `step(now, q, qd)` (tracking) or `hold(now, q, qd)` (the arm's stop) once per period with the
measured joint state and sends the returned `StiffnessCommand` through the supervisor. Targets
arrive between steps: `set_joint_target` (joint space) or `set_task_target` (task space, relative
to the lift top: IK runs once per new target, never in the step). A refused target (outside the
joint limits, unreachable, or a trajectory that would overshoot a limit) raises with a clear message
and leaves the arm doing what it did (following its previous plan, or holding).

Modes: HOLD (start-up and after `hold`): the pose latched when the hold began is held with gravity
+ stiffness and zero velocity reference, never zero torque. TRACK: the Ruckig reference is followed;
when a new target is accepted after a hold, the reference restarts at rest at the last measured
pose, so the arm does not lurch towards a stale reference. While tracking, the feed-forward carries
gravity and the reference's acceleration as torque, M(q) qdd_ref (the model's inertia, the
joints' armature included): the spring is left with the model's error instead of the arm's
inertia (a heavy joint's lag along a plan about halved in MuJoCo,
tests/arm/test_inertial_feedforward.py), and the torque field moves on the tick a plan starts.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from yor_host.arm.ik import TOL_POS_M, TOL_ROT_RAD, ArmIK, IKError, IKResult, IKTarget
from yor_host.arm.stiffness import (
    StiffnessCommand,
    StiffnessGains,
    hold_command,
    stiffness_command,
)
from yor_host.arm.trajectory import JointTrajectory, TrajectoryError
from yor_host.config import ceilings
from yor_host.config.arms import JointLimits
from yor_host.core.changes import Change
from yor_host.core.errors import UnreachableError

FloatArray = npt.NDArray[np.float64]
GravityFn = Callable[[FloatArray, float], FloatArray]  # (q [rad] (6,), lift travel [m]) -> N*m
# (q [rad] (6,), qdd [rad/s^2] (6,), lift travel [m]) -> (g(q), M(q) qdd) [N*m] (6,) each
DynamicsFn = Callable[[FloatArray, FloatArray, float], tuple[FloatArray, FloatArray]]


# A moving target (one with a velocity) is joined over this horizon: long enough against the
# streams' periods (120 Hz for a world hold, ~90 Hz for a headset) that a new target each period
# replans smoothly, short enough that a reference behind the target catches up within a few
# periods [project choice].
MOVING_TARGET_HORIZON_S = 0.05
# A streamed target's IK is solved to this fraction of the usual tolerances (1 mm, 0.5 deg).
FINE_TOLERANCE = 0.1


class Mode(enum.Enum):
    HOLD = "hold"
    TRACK = "track"


class UnreachableTargetError(IKError, UnreachableError):
    """A task-space target the IK could not reach within tolerance; `result` holds the residual."""

    def __init__(self, arm: str, result: IKResult) -> None:
        self.result = result
        UnreachableError.__init__(self,
                                  f"{arm} arm: task-space target refused: {result.describe()}",
                                  pos_err_m=result.pos_err_m, rot_err_rad=result.rot_err_rad,
                                  reason=result.reason)


@dataclass(frozen=True)
class ArmStatus:
    """What the controller is doing: mode, target [rad] (6,) or None, reference at rest, the
    last IK result (task targets), and the joints whose feed-forward saturated last step."""

    mode: Mode
    target: FloatArray | None
    done: bool
    last_ik: IKResult | None
    saturated_joints: tuple[int, ...]


class ArmController:
    """The control step of ONE arm.

    gravity: g(q, lift_travel_m) [N*m] (6,) from the robot model; dynamics: (g(q), M(q) qdd)
    [N*m] (6,) each from the robot model in one pass, used while the reference accelerates, or
    None (the feed-forward then carries gravity alone); gains: the
    stiffness law's Kp/Kd; ik: the arm's `ArmIK` (needed for task-space targets only); limits:
    joint limits (default `JointLimits.piper()`); dt: the loop period [s] (one Ruckig sample per
    step).
    `ik_seeds` are extra IK seeds tried, in order, when the seed from the current plan fails.
    """

    def __init__(
        self,
        arm: str,
        gravity: GravityFn,
        gains: StiffnessGains,
        *,
        ik: ArmIK | None = None,
        limits: JointLimits | None = None,
        dt: float = 0.005,
        tau_ff_max: float = ceilings.PIPER_MIT_TORQUE_FF_MAX_NM,
        ik_max_iters: int = 50,
        ik_seeds: Sequence[npt.ArrayLike] = (),
        dynamics: DynamicsFn | None = None,
    ) -> None:
        self.arm = arm
        self.gravity = gravity
        self.dynamics = dynamics
        self.gains = gains
        self.ik = ik
        self.limits = JointLimits.piper() if limits is None else limits
        self.traj = JointTrajectory(dt, self.limits)
        self.tau_ff_max = tau_ff_max
        self.ik_max_iters = ik_max_iters
        self.ik_seeds = [np.array(s, dtype=np.float64) for s in ik_seeds]
        self.mode = Mode.HOLD
        self._q_hold: FloatArray | None = None
        self._q_meas: FloatArray | None = None
        self._last_now = -math.inf
        self._last_ik: IKResult | None = None
        self._last_cmd: StiffnessCommand | None = None
        self._hold_key: tuple[float, bytes, bytes, float] | None = None  # the cached hold's inputs

    @classmethod
    def from_model(cls, model: Any, arm: str, gains: StiffnessGains, **kwargs: Any
                   ) -> ArmController:
        """A controller on a `YorModel`: gravity from `model.gravity_torques(arm, q, lift)`,
        gravity and the inertial feed-forward from `model.feedforward_torques(arm, q, qdd,
        lift)`, IK `ArmIK(model, arm)` (unless `ik=` / `dynamics=` are given)."""
        def gravity(q: FloatArray, lift_travel_m: float) -> FloatArray:
            return np.asarray(model.gravity_torques(arm, q, lift_travel_m), dtype=np.float64)

        def dynamics(q: FloatArray, qdd: FloatArray, lift_travel_m: float
                     ) -> tuple[FloatArray, FloatArray]:
            g, inertial = model.feedforward_torques(arm, q, qdd, lift_travel_m)
            return np.asarray(g, dtype=np.float64), np.asarray(inertial, dtype=np.float64)

        kwargs.setdefault("dynamics", dynamics)
        if "ik" not in kwargs:
            kwargs["ik"] = ArmIK(model, arm, limits=kwargs.get("limits"))  # type: ignore[arg-type]
        return cls(arm, gravity, gains, **kwargs)

    # -- status ------------------------------------------------------------------------------

    def last_changes(self) -> list[Change]:
        """What the law changed in the command it last returned (feed-forward saturations)."""
        return self._last_cmd.changes() if self._last_cmd is not None else []

    @property
    def last_command(self) -> StiffnessCommand | None:
        return self._last_cmd

    def status(self) -> ArmStatus:
        tracking = self.mode is Mode.TRACK
        sat = tuple(s.joint for s in self._last_cmd.saturation) if self._last_cmd else ()
        return ArmStatus(self.mode, self.traj.target if tracking else self._q_hold,
                         self.traj.done if tracking else True, self._last_ik, sat)

    # -- targets -----------------------------------------------------------------------------

    def _start_state_for_plan(self) -> None:
        """Before a new plan: after a hold, restart the reference at rest at the measured pose."""
        if self.mode is Mode.TRACK:
            return
        q0 = self._q_meas if self._q_meas is not None else self._q_hold
        if q0 is None:
            raise TrajectoryError(f"{self.arm} arm: no measured pose yet: step or hold first")
        self.traj.reset(q0)

    @property
    def trajectory_done(self) -> bool:
        """The planned trajectory has reached its target (or nothing is planned)."""
        return bool(self.traj.done)

    def set_joint_target(self, q_target: npt.ArrayLike,
                         qd_target: npt.ArrayLike | None = None, *,
                         check_path: Callable[[FloatArray], str] | None = None) -> None:
        """Plan to joint angles q_target [rad] (6,). With ``qd_target`` [rad/s] (6,) the target is
        a moving one (streamed along a path): the plan joins it over ``MOVING_TARGET_HORIZON_S``
        (`JointTrajectory.set_target`'s ``horizon_s``). Raises TrajectoryError (mode unchanged),
        also when ``check_path`` finds a reason against a sample of the planned path."""
        # In HOLD the reference is reset to the measured pose; if the target is then refused the
        # mode stays HOLD and that reference is unused (the next accepted target resets again).
        self._start_state_for_plan()
        try:
            self.traj.set_target(q_target, qd_target, check_path=check_path,
                                 horizon_s=MOVING_TARGET_HORIZON_S)
        except TrajectoryError as e:
            raise TrajectoryError(f"{self.arm} arm: {e}", e.joint) from e
        self.mode = Mode.TRACK

    def set_streamed_target(self, q_target: npt.ArrayLike, period_s: float, *,
                            check_path: Callable[[FloatArray], str] | None = None) -> None:
        """A joint target [rad] (6,) replaced every ``period_s`` [s] (`JointTrajectory.stream_to`:
        approached so as to arrive when the next is due, within the velocity and acceleration
        limits). Raises TrajectoryError (mode unchanged) as `set_joint_target` does."""
        self._start_state_for_plan()
        try:
            self.traj.stream_to(q_target, period_s, check_path=check_path)
        except TrajectoryError as e:
            raise TrajectoryError(f"{self.arm} arm: {e}", e.joint) from e
        self.mode = Mode.TRACK

    def solve_task_target(self, pos: npt.ArrayLike, quat_wxyz: npt.ArrayLike, *,
                          fine: bool = False, slack: tuple[float, float] = (0.0, 0.0)
                          ) -> IKResult:
        """IK for an EE pose relative to the lift top; the last target asked for (or the held
        pose) seeds it, then `ik_seeds`. Raises UnreachableTargetError when no seed converges
        and the best solution's residual is beyond ``slack`` (position m, rotation rad): within
        it, that nearest solution is returned (``converged`` False, its residual in the result).

        ``fine``: for a target streamed along a path (a few mm from the last), solved to a tenth
        of the tolerances (`FINE_TOLERANCE`) so that the solutions follow the path instead of
        standing still while the target is within the tolerance of the last solution and then
        jumping; the usual tolerances still accept it when the tenth is not reached."""
        if self.ik is None:
            raise IKError(f"{self.arm} arm: no IK configured for task-space targets")
        target = IKTarget(np.asarray(pos, dtype=np.float64),
                          np.asarray(quat_wxyz, dtype=np.float64))
        seeds: list[FloatArray] = []
        if self.mode is Mode.TRACK:
            seeds.append(self.traj.requested)  # not the brake's end after a moving target
        elif self._q_hold is not None:
            seeds.append(self._q_hold)
        if self._q_meas is not None:
            seeds.append(self._q_meas)
        seeds.extend(self.ik_seeds)
        if not seeds:
            raise IKError(f"{self.arm} arm: no seed for IK: step or hold first")
        best: IKResult | None = None
        tol = ({"tol_pos": TOL_POS_M * FINE_TOLERANCE, "tol_rot_rad": TOL_ROT_RAD * FINE_TOLERANCE}
               if fine else {})
        for seed in seeds:
            r = self.ik.solve(target, seed, self.ik_max_iters, **tol)
            if fine and not r.converged and r.pos_err_m <= TOL_POS_M and (
                    r.rot_err_rad <= TOL_ROT_RAD):
                r = replace(r, converged=True, reason="converged")
            if best is None or r.converged or (
                    not best.converged and r.pos_err_m < best.pos_err_m):
                best = r
            if r.converged:
                break
        assert best is not None
        self._last_ik = best
        if not best.converged and not (best.pos_err_m <= slack[0]
                                       and best.rot_err_rad <= slack[1]):
            raise UnreachableTargetError(self.arm, best)
        return best

    def task_joint_velocity(self, q: npt.ArrayLike, twist: npt.ArrayLike) -> FloatArray:
        """The joint velocities [rad/s] (6,) that move the EE with ``twist`` at ``q`` (a moving
        task target's feed-forward; see `ArmIK.joint_velocity`), scaled down as a whole so that
        no joint exceeds its velocity limit (the direction of the motion kept)."""
        if self.ik is None:
            raise IKError(f"{self.arm} arm: no IK configured for task-space targets")
        qd = self.ik.joint_velocity(q, twist)
        v_max = np.asarray(self.limits.v_max, dtype=np.float64)
        over = float(np.max(np.abs(qd) / v_max))
        # Scaled a hair inside the limit: exactly at it, rounding could put a joint 1 ulp above,
        # which the trajectory refuses.
        return qd / (over * (1.0 + 1e-9)) if over > 1.0 else qd

    def set_task_target(self, pos: npt.ArrayLike, quat_wxyz: npt.ArrayLike) -> IKResult:
        """IK once, then plan to the solution. Raises UnreachableTargetError or TrajectoryError;
        on either the arm keeps doing what it did."""
        result = self.solve_task_target(pos, quat_wxyz)
        self.set_joint_target(result.q)
        return result

    # -- the step ----------------------------------------------------------------------------

    def _measure(self, now: float, q: npt.ArrayLike, qd: npt.ArrayLike
                 ) -> tuple[FloatArray, FloatArray]:
        if not math.isfinite(now) or now < self._last_now:
            raise ValueError(f"{self.arm} arm: now = {now} s is not after {self._last_now} s")
        self._last_now = now
        qa = np.asarray(q, dtype=np.float64)
        qda = np.asarray(qd, dtype=np.float64)
        n = self.limits.n
        if qa.shape != (n,) or qda.shape != (n,):
            raise ValueError(f"{self.arm} arm: q, qd must have shape ({n},). "
                             f"Got: {qa.shape}, {qda.shape}")
        # A NaN/inf anywhere makes the sum non-finite; only then is the exact check needed
        # (a sum can also overflow on huge finite values, which pass as before).
        if not math.isfinite(sum(qa.tolist()) + sum(qda.tolist())) and not (
                np.isfinite(qa).all() and np.isfinite(qda).all()):
            raise ValueError(f"{self.arm} arm: measured q/qd not finite: {qa}, {qda}")
        self._q_meas = qa.copy()
        return qa, qda

    def step(self, now: float, q: npt.ArrayLike, qd: npt.ArrayLike,
             lift_travel_m: float = 0.0) -> StiffnessCommand:
        """One period: q [rad], qd [rad/s] measured (6,) at `now` [s]. In HOLD, holds."""
        if self.mode is Mode.HOLD:
            return self.hold(now, q, qd, lift_travel_m)
        qa, qda = self._measure(now, q, qd)
        q_ref, qd_ref, qdd_ref, _done = self.traj.step()
        # The reference's acceleration as torque (computed-torque feed-forward): the drive's
        # spring then carries only the model's error, not the arm's inertia, so the arm keeps up
        # with the reference instead of lagging it by M qdd / Kp; and the torque field moves on
        # the tick a plan starts, before its jerk-limited position and velocity do. Gravity
        # comes from the same pass over the model.
        inertial: FloatArray | None = None
        if self.dynamics is not None and qdd_ref.any():
            g, inertial = self.dynamics(qa, qdd_ref, lift_travel_m)
        else:
            g = self.gravity(qa, lift_travel_m)
        cmd = stiffness_command(qa, qda, q_ref, qd_ref, g, self.gains, self.tau_ff_max,
                                inertial=inertial)
        self._last_cmd = cmd
        return cmd

    def hold(self, now: float, q: npt.ArrayLike, qd: npt.ArrayLike,
             lift_travel_m: float = 0.0) -> StiffnessCommand:
        """The arm's stop: hold the pose measured when the hold began (gravity + stiffness, zero
        velocity reference). The plan is dropped; a new target restarts from the measured pose."""
        qa, _qda = self._measure(now, q, qd)
        if self.mode is not Mode.HOLD or self._q_hold is None:
            self._q_hold = qa.copy()
            self.mode = Mode.HOLD
            self._hold_key = None
        # Gravity at the held pose, not at each noisy measurement: the same command every period
        # while the hold lasts (a PiPER executes its newest MIT command, so the driver need not
        # repeat it), recomputed when the lift moves, the gains change or a new hold begins.
        gains = self.gains
        key = (round(float(lift_travel_m), 4), np.asarray(gains.kp).tobytes(),
               np.asarray(gains.kd).tobytes(), self.tau_ff_max)
        if key != self._hold_key or self._last_cmd is None:
            g = self.gravity(self._q_hold, lift_travel_m)
            self._last_cmd = hold_command(self._q_hold, g, self.gains, self.tau_ff_max)
            self._hold_key = key
        return self._last_cmd
