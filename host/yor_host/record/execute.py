"""One executor of 19-D actions through the network interface (replay and the policy path).

:class:`Executor` takes a connected ``RobotClient`` holding a lease, the episode's world frame
(the odometry pose its base part is relative to: :mod:`yor_host.record.action`) and one 19-D
action at a time, and sends what realises it (:func:`~yor_host.record.action.to_commands`),
through the lease and the supervisor like any source:

- ``arm_pose`` per arm whose ``arm_<side>`` the lease holds (position and quaternion in the
  top-of-lift frame);
- ``gripper`` per side whose ``gripper_<side>`` it holds (the position; the effort is
  ``grip_current_ma``, the configured ``arms.grip_current_ma`` by default in the commands;
  with ``gripper_travel_rad`` a position within float32 rounding past the jaw's travel is put
  onto it: :func:`onto_limits`);
- the base by the position controller, ``base_move_to(..., frame="odom")`` (the paper's
  absolute position controller, tracked on the wheel odometry), when the lease holds ``nav``.
  **A move still running** is replaced: the runtime's ``move_to`` takes the newest target
  (:meth:`yor_host.runtime.robot.RobotRuntime.move_to`), so a stream of 30 Hz targets is a
  target the controller chases. The same target is not sent again while it is within
  ``BASE_RESEND_M`` / ``BASE_RESEND_RAD`` of the last one sent (a new move_to restarts the
  controller's arrival phase; a standing base has nothing to chase);
- ``lift_height`` when it holds ``lift``.

The arms, grippers and lift get their command at every action, the base goal only when it
changed: the supervisor's per-source watchdog (``safety.*_timeout_s``) needs each subsystem fed,
the navigation loop feeds the base's.

A refusal (the robot's :class:`~yor_client.errors.RefusedError`: subsystem, field, value,
limit; or no reply in time) is reported in the step's :class:`StepResult` with the 19-D
component it came from, and the other commands of the action still go: one refusal never raises.
A malformed action (shape, non-finite values, a (sin, cos) of yaw without a direction) raises
:class:`~yor_host.record.RecordError` naming the component before anything is sent.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from yor_host.kinematics.se2 import SE2
from yor_host.record import RecordError
from yor_host.record.action import ACTION_DIM, ARMS, Commands, to_commands

__all__ = ["BASE_RESEND_M", "BASE_RESEND_RAD", "FLOAT32_SLACK", "Executor", "Refusal",
           "StepResult", "check_chunk", "onto_limits", "present_parts"]

#: A value this far past a limit (relative, at least absolute) is that limit stored as float32.
FLOAT32_SLACK: Final[float] = 1e-6


def onto_limits(value: float, lo: float, hi: float) -> float:
    """``value`` with a float32 rounding past ``lo`` or ``hi`` put back onto it (a dataset
    stores float32: a closed gripper's -0.1 rad reads -0.1000000015, which the supervisor
    refuses as outside the jaw's travel); anything further out is left for the supervisor to
    refuse."""
    lo, hi = min(lo, hi), max(lo, hi)
    if lo - FLOAT32_SLACK * max(1.0, abs(lo)) <= value < lo:
        return lo
    if hi < value <= hi + FLOAT32_SLACK * max(1.0, abs(hi)):
        return hi
    return value


#: A base goal within this of the last one sent is not sent again.
BASE_RESEND_M: Final[float] = 0.001
BASE_RESEND_RAD: Final[float] = 0.005


@dataclass(frozen=True)
class Refusal:
    """One command of an action refused: the 19-D ``component`` (``lift.height_m``,
    ``arm_left.ee``, ``gripper_right.position_rad``, ``base``), the ``request``, and the robot's
    ``subsystem``, ``field``, ``value`` and ``limit`` (``message``: the whole sentence)."""

    component: str
    request: str
    subsystem: str
    field: str
    value: str
    limit: str
    message: str

    def as_dict(self) -> dict[str, str]:
        return {"component": self.component, "request": self.request,
                "subsystem": self.subsystem, "field": self.field, "value": self.value,
                "limit": self.limit, "message": self.message}


@dataclass
class StepResult:
    """What one action sent (request names, e.g. ``lift_height``, ``arm_pose left``) and what
    was refused."""

    sent: list[str] = field(default_factory=list)
    refusals: list[Refusal] = field(default_factory=list)


def check_chunk(chunk: npt.ArrayLike, max_len: int) -> npt.NDArray[np.float64]:
    """A chunk of 19-D actions (K, 19), 1 <= K <= ``max_len``, every action decodable; else a
    RecordError naming the action index and the component (nothing of it may be executed)."""
    a = np.asarray(chunk, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != ACTION_DIM:
        raise RecordError(f"actions: shape {a.shape}, expected (K, {ACTION_DIM})")
    if not 1 <= a.shape[0] <= max_len:
        raise RecordError(f"actions: {a.shape[0]} actions, expected 1..{max_len}")
    for i, row in enumerate(a):
        try:
            to_commands(row, SE2())
        except RecordError as e:
            raise RecordError(f"actions[{i}]: {e}") from None
    return a


class Executor:
    """Sends 19-D actions (the module docstring). ``parts``: the lease's subsystems to command
    (default: all the lease holds); ``grip_current_ma``: the grippers' effort."""

    def __init__(self, client: Any, world: SE2, *, grip_current_ma: float,
                 parts: Sequence[str] | None = None,
                 gripper_travel_rad: tuple[float, float] | None = None,
                 arm_slack: tuple[float, float] = (0.0, 0.0)) -> None:
        self.client = client
        #: each ``arm_pose``'s ``slack_m`` and ``slack_rad`` (default: exact, else refused)
        self.arm_slack = arm_slack
        self.world = world
        self.grip_current_ma = float(grip_current_ma)
        #: (``arms.gripper_closed_rad``, ``arms.gripper_open_rad``): a gripper target within
        #: float32 rounding past them is put onto them (:func:`onto_limits`)
        self.gripper_travel_rad = gripper_travel_rad
        held = tuple(client.subsystems)
        self.parts = tuple(held if parts is None else parts)
        extra = [p for p in self.parts if p not in held]
        if extra:
            raise RecordError(f"executor: {', '.join(extra)} not in the lease "
                              f"({', '.join(held) or 'none'})")
        self._last_base: SE2 | None = None
        self.actions = 0
        self.refused = 0

    def commands(self, action: npt.ArrayLike) -> Commands:
        """The commands of one action (RecordError when malformed)."""
        cmd = to_commands(action, self.world)
        if self.gripper_travel_rad is not None:
            lo, hi = self.gripper_travel_rad
            cmd = dataclasses.replace(cmd, gripper_rad={
                s: onto_limits(g, lo, hi) for s, g in cmd.gripper_rad.items()})
        return cmd

    def execute(self, action: npt.ArrayLike) -> StepResult:
        """Send one action's commands; refusals reported, never raised."""
        from yor_client.errors import ClientError, RefusedError

        cmd = self.commands(action)
        res = StepResult()

        def send(component: str, name: str, call: Callable[..., Any], *a: Any,
                 **kw: Any) -> bool:
            try:
                call(*a, **kw)
            except RefusedError as e:
                res.refusals.append(Refusal(component, e.request, e.subsystem, e.field, e.value,
                                            e.limit, str(e)))
                return False
            except ClientError as e:  # no reply in time: reported like a refusal
                res.refusals.append(Refusal(component, name, "", "reply", "",
                                            "an answer within the client's timeout", str(e)))
                return False
            res.sent.append(name)
            return True

        c = self.client
        for side in ARMS:
            if f"arm_{side}" in self.parts:
                pos, quat = cmd.arm_pose[side]
                send(f"arm_{side}.ee", f"arm_pose {side}", c.arm_pose, side, pos.tolist(),
                     quat.tolist(), *self.arm_slack)
            if f"gripper_{side}" in self.parts:
                g = cmd.gripper_rad[side]
                send(f"gripper_{side}.position_rad", f"gripper {side}", c.gripper, side, g,
                     self.grip_current_ma)
        if "nav" in self.parts:
            goal = cmd.base_odom
            last = self._last_base
            if last is None or (math.hypot(goal.x - last.x, goal.y - last.y) > BASE_RESEND_M
                                or abs(_wrap(goal.theta - last.theta)) > BASE_RESEND_RAD):
                if send("base", "base_move_to", c.base_move_to, goal.x, goal.y, goal.theta,
                        frame="odom"):
                    self._last_base = goal
        if "lift" in self.parts:
            send("lift.height_m", "lift_height", c.lift_height, cmd.lift_height_m)
        self.actions += 1
        self.refused += len(res.refusals)
        return res

    def resend(self) -> None:
        """Send the next action's base goal whatever it is (after the base was enabled again:
        its move was ended with it)."""
        self._last_base = None

    def hold(self) -> None:
        """The lease's stop for the commanded parts (the arms hold where they are, the base and
        the lift stop); the next base goal is sent whatever it is."""
        self._last_base = None
        self.client.stop(list(self.parts))


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def present_parts(state: Any) -> list[str]:
    """The subsystems a 19-D action can command on the robot of this ``RobotState``: each arm
    and gripper measured, the lift, and ``nav`` (the base's position controller) with a base;
    only those the state lists a status for (the robot runs them), unless it lists none."""
    parts = [f"{kind}_{side}" for side in ARMS for kind, have in
             (("arm", state.arms), ("gripper", state.grippers)) if side in have]
    if state.base is not None:
        parts.append("nav")
    if state.lift is not None:
        parts.append("lift")
    listed = state.subsystems
    return [p for p in parts if p in listed] if listed else parts
