"""A PiPER arm as a supervised subsystem: joint and task-space targets, limits, and its stop.

Commands are joint targets (rad, (6,)) or task-space targets (EE position in m and a wxyz
quaternion relative to the top of the lift), a hold, a park and a disable of a parked arm.
Refused at submission, naming the field and the limit: non-finite values, joint targets outside
the joint limits (the tighter of the SDK's and the model's), task targets the IK cannot reach,
and targets that would bring the arm into contact with the other arm, the lift, the base or the
park rests (the model's geometry). Every 200 Hz step the
arm's controller plans with Ruckig (velocity/acceleration/jerk limits), adds gravity from the
model and sends the stiffness law as MIT commands; feed-forward saturation and every clamp the
encoder makes are reported. The arm's stop holds its current pose with stiffness and gravity:
never zero torque, never a disable (a disabled PiPER falls).

Park and disable (:mod:`yor_host.safety.park`). ``ArmCommand.park()``, streamed like any target,
plans (Ruckig, the joint limits) to the approach pose above the arm's park rest, then to the seat
(the park pose pressed onto the rest); its targets are checked like any (limits, collision with
everything but the arm's own rest). ``ArmCommand.disable_parked()`` is the only way the PiPER's
disable frame 0x471 is ever sent: refused (``CommandError`` naming the joint and the tolerance)
unless the park has seated and the arm has been at rest at the park pose within tolerance for
``PARK_SETTLE_S``, checked again when the supervisor steps it. The supervisor steps a command
only while the arm is ENABLED, so a fault, a stale feedback or an e-stop stops a park with the
usual hold and can never lead to a disable. Once disabled the arm lies on its rest and no MIT
frame is sent until it is brought up again (motors enabled).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from yor_host.commands import ARM_HOLD, ARM_PARK, ArmCommand, Feedback, Source
from yor_host.config.arms import JointLimits
from yor_host.core.changes import Change
from yor_host.core.errors import CommandError, RefusedError, UnreachableError
from yor_host.hal.piper import GROUPS, PiperDriver
from yor_host.hal.piper_frames import MitCommand
from yor_host.safety import park as pk
from yor_host.safety.limits import command_number
from yor_host.safety.supervisor import State, Supervisor, SupervisorError

MOVING_RADPS = 0.05
# A task target's twist (the velocity the target moves with: a feed-forward, its joint velocity
# scaled into the joints' limits) is refused beyond these [project choice: about the PiPER's
# joint speed limit at its reach, so a finite typo is refused, not clamped into motion].
TWIST_LINEAR_MAX_MPS = 1.5
TWIST_ANGULAR_MAX_RADPS = 3.0
# A streamed joint target's period (ArmCommand.stream_s) at most [project choice]: a stream
# slower than 1 Hz is a sequence of targets, each better planned to rest.
STREAM_S_MAX = 1.0
# A task target's slack (ArmCommand.slack_m / slack_rad: the nearest pose the IK finds within it
# is taken for an unreachable one) at most [project choice: a few centimetres at the workspace's
# edge, where a policy's or an operator's target lands; a target farther out is refused].
ARM_SLACK_MAX_M = 0.03
ARM_SLACK_MAX_RAD = 0.1
# The frames a feedback sample stands for: joint angles and motor speeds (what the law uses).
_STAMP_IDS = (*GROUPS["joints"], *GROUPS["high_speed"])



class _TaskSolution(Protocol):
    @property
    def q(self) -> npt.ArrayLike: ...


class ArmControl(Protocol):
    """What the arm subsystem needs from its controller (``yor_host.arm.controller.ArmController``:
    Ruckig planning, gravity, the stiffness law). Refusals raise ``RefusedError`` (a task target no
    IK reaches: ``UnreachableError``); nothing here is sent until the supervisor steps it."""

    limits: JointLimits

    @property
    def trajectory_done(self) -> bool: ...

    def solve_task_target(self, pos: npt.ArrayLike, quat_wxyz: npt.ArrayLike, *,
                          fine: bool = False, slack: tuple[float, float] = (0.0, 0.0)
                          ) -> _TaskSolution: ...

    def set_joint_target(self, q_target: npt.ArrayLike, qd_target: npt.ArrayLike | None = None,
                         *, check_path: Callable[[np.ndarray], str] | None = None) -> None: ...

    def set_streamed_target(self, q_target: npt.ArrayLike, period_s: float, *,
                            check_path: Callable[[np.ndarray], str] | None = None) -> None: ...

    def task_joint_velocity(self, q: npt.ArrayLike, twist: npt.ArrayLike) -> npt.ArrayLike:
        """The joint velocities moving the EE with ``twist`` at ``q``, within the limits."""
        ...

    def hold(self, now_s: float, q: npt.ArrayLike, qd: npt.ArrayLike,
             lift_travel_m: float) -> MitCommand: ...

    def step(self, now_s: float, q: npt.ArrayLike, qd: npt.ArrayLike,
             lift_travel_m: float) -> MitCommand: ...

    def last_changes(self) -> list[Change]:
        """What the control law changed in the command it last returned (saturations)."""
        ...


@dataclass(frozen=True)
class ArmDisable:
    """What ``limit`` hands ``send`` for a verified disable: the 0x471 frame, nothing else."""

    reason: str


@dataclass
class ArmSubsystem:
    """One arm: its driver, its controller, the model for collision checks."""

    name: str  # "arm_left" / "arm_right"
    side: str  # "left" / "right"
    driver: PiperDriver
    controller: ArmControl
    feedback_timeout_s: float
    collision_check: Callable[[np.ndarray], list[str]] | None = None
    lift_travel_m: Callable[[], float] = lambda: 0.0
    devices: tuple[str, ...] = ()
    # Checked targets by (command, lift travel in mm): a target is re-checked when the lift moved.
    _solved: dict[tuple[ArmCommand, int], np.ndarray] = field(default_factory=dict)
    # The command whose path was refused, and why: the same command streamed again holds
    # without planning again (until another command arrives).
    _path_refused: tuple[ArmCommand, str] | None = None
    _active: ArmCommand | None = None
    _seen: float = -math.inf
    clamps: list[str] = field(default_factory=list)
    last_mit: MitCommand | None = None
    # The park: "" (none), "approach", "seat", "seated"; `powered_off` once the disable went out.
    park_phase: str = ""
    powered_off: bool = False
    # Since the disable: its motors reported off (the enabled bits read just after the disable
    # are the old ones, no bring-up).
    _seen_off: bool = False
    _park_ok_since: float = math.inf
    events: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.devices = (f"{self.side}_piper",)

    # -- Subsystem protocol --------------------------------------------------------------------
    def stop_command(self) -> ArmCommand:
        return ARM_HOLD

    def check(self, command: object) -> None:
        if not isinstance(command, ArmCommand):
            raise CommandError(self.name, "command", command, "not an ArmCommand")
        if command.kind == "park":
            if self.powered_off:
                raise CommandError(self.name, "park", "park", "already parked and disabled: "
                                   "bring the arm up (enable, MIT mode) before moving it")
            if self._key(command) not in self._solved:  # like a target: checked once
                self._check_park()
                self._solved[self._key(command)] = pk.park_pose(self.side)
            return
        if command.kind == "disable":
            why = self.disable_blocker(self.driver.now_s)
            if why:
                raise CommandError(self.name, "disable", "0x471", why)
            return
        if command.kind == "hold" or self._key(command) in self._solved:
            return  # a stream re-submits its target every tick: checked (and solved) once
        lim = self.controller.limits
        if command.kind == "joint":
            if len(command.q) != lim.n:
                raise CommandError(self.name, "q", command.q, f"must have {lim.n} joints")
            command_number(self.name, "stream_s", command.stream_s)
            if not 0.0 <= command.stream_s <= STREAM_S_MAX:
                raise CommandError(self.name, "stream_s", command.stream_s,
                                   f"must be within [0, {STREAM_S_MAX}] s (0: not streamed)")
            for i, v in enumerate(command.q):
                command_number(self.name, f"q[{i}] (joint {i + 1})", v)
                lo, hi = lim.q_min[i], lim.q_max[i]
                if not lo <= v <= hi:
                    raise CommandError(self.name, f"q[{i}] (joint {i + 1})", v,
                                       f"outside the joint limits [{lo:.4f}, {hi:.4f}] rad")
            q = np.asarray(command.q)
        elif command.kind == "task":
            if len(command.pos) != 3 or len(command.quat) != 4:
                raise CommandError(self.name, "target", (command.pos, command.quat),
                                   "pos must be (3,) m and quat (4,) wxyz")
            for nm, v in [*(("pos", x) for x in command.pos), *(("quat", x) for x in command.quat)]:
                command_number(self.name, nm, v)
            self._check_twist(command.twist)
            for nm, v, hi, unit in (("slack_m", command.slack_m, ARM_SLACK_MAX_M, "m"),
                                    ("slack_rad", command.slack_rad, ARM_SLACK_MAX_RAD, "rad")):
                command_number(self.name, nm, v)
                if not 0.0 <= v <= hi:
                    raise CommandError(self.name, nm, v, f"must be within [0, {hi}] {unit}")
            try:
                res = self.controller.solve_task_target(
                    command.pos, command.quat, fine=bool(command.twist),
                    slack=(command.slack_m, command.slack_rad))
            except UnreachableError as e:
                raise CommandError(self.name, "target", command.pos,
                                   f"not reachable: IK residual {e.pos_err_m * 1000:.1f} mm / "
                                   f"{math.degrees(e.rot_err_rad):.2f} deg ({e.reason})") from e
            q = np.asarray(res.q)
        else:
            raise CommandError(self.name, "kind", command.kind,
                               "one of joint, task, hold, park, disable")
        if self.collision_check is not None:
            pairs = self._collisions(q, allow_own_rest=False)
            if pairs:
                raise CommandError(self.name, "target", tuple(round(x, 4) for x in q),
                                   f"would collide: {', '.join(pairs[:4])} (model geometry)")
        self._solved[self._key(command)] = q
        if len(self._solved) > 64:
            self._solved.pop(next(iter(self._solved)))

    def _check_twist(self, twist: tuple[float, ...]) -> None:
        if not twist:
            return
        if len(twist) != 6:
            raise CommandError(self.name, "twist", twist, "must be (6,): (vx, vy, vz) m/s and "
                                                          "(wx, wy, wz) rad/s, or empty")
        for i, v in enumerate(twist):
            command_number(self.name, f"twist[{i}]", v)
        lin = math.hypot(*twist[:3])
        ang = math.hypot(*twist[3:])
        if lin > TWIST_LINEAR_MAX_MPS:
            raise CommandError(self.name, "twist (linear)", round(lin, 4),
                               f"above {TWIST_LINEAR_MAX_MPS} m/s")
        if ang > TWIST_ANGULAR_MAX_RADPS:
            raise CommandError(self.name, "twist (angular)", round(ang, 4),
                               f"above {TWIST_ANGULAR_MAX_RADPS} rad/s")

    def _key(self, command: ArmCommand) -> tuple[ArmCommand, int]:
        return command, round(float(self.lift_travel_m()) * 1000.0)

    def _path_check(self, q_start: np.ndarray) -> Callable[[np.ndarray], str] | None:
        """The collision check of a planned path's samples: contacts the start pose already has
        are allowed along it, and an arm starting on its own park rest may touch that rest
        while it leaves it; any other contact refuses the path."""
        if self.collision_check is None:
            return None
        start_all = self._collisions(q_start, allow_own_rest=False)
        leaving_rest = len(pk.allowed_rest_contacts(self.side, start_all)) < len(start_all)
        start = set(start_all)

        def check(q: np.ndarray) -> str:
            pairs = [p for p in self._collisions(q, allow_own_rest=leaving_rest)
                     if p not in start]
            return f"would collide: {', '.join(pairs[:4])} (model geometry)" if pairs else ""
        return check

    def _collisions(self, q: np.ndarray, allow_own_rest: bool) -> list[str]:
        """The model's contacts with this arm at ``q`` (the other arm where it is measured),
        less the other arm lying on its own park rest (parked: by design) and, for the park
        pose, this arm on its own rest."""
        assert self.collision_check is not None
        other = "right" if self.side == "left" else "left"
        pairs = pk.allowed_rest_contacts(other, self.collision_check(q))
        return pk.allowed_rest_contacts(self.side, pairs) if allow_own_rest else pairs

    def _check_park(self) -> None:
        """The park's targets within the joint limits; the approach collision-free; the park pose
        touching nothing but the arm's own rest."""
        lim = self.controller.limits
        for what, q in (("approach", pk.approach_pose(self.side)),
                        ("seat", pk.seat_pose(self.side)), ("park", pk.park_pose(self.side))):
            for i, v in enumerate(q):
                lo, hi = lim.q_min[i], lim.q_max[i]
                if not lo <= v <= hi:
                    raise CommandError(self.name, f"{what} q[{i}] (joint {i + 1})", float(v),
                                       f"outside the joint limits [{lo:.4f}, {hi:.4f}] rad")
        if self.collision_check is not None:
            pairs = self._collisions(pk.approach_pose(self.side), allow_own_rest=False)
            if pairs:
                raise CommandError(self.name, "park approach", "park",
                                   f"would collide: {', '.join(pairs[:4])} (model geometry)")
            pairs = self._collisions(pk.park_pose(self.side), allow_own_rest=True)
            if pairs:
                raise CommandError(self.name, "park pose", "park",
                                   f"would collide: {', '.join(pairs[:4])} (model geometry)")

    def disable_blocker(self, now_s: float) -> str:
        """Why the disable frame must not be sent now ("" when the arm is seated, at rest, at the
        park pose within tolerance, for PARK_SETTLE_S)."""
        if self.powered_off:
            return "already disabled"
        if self.park_phase != "seated":
            phase = self.park_phase or "not parked"
            return (f"{self.side} arm is {phase}, not seated on its park rest: stream "
                    "ArmCommand.park() until it is, then disable")
        st = self.driver.state
        err = pk.park_error(self.side, st.q, st.qd)
        if err:
            return err
        settled = now_s - self._park_ok_since
        if not settled >= pk.PARK_SETTLE_S:
            return (f"{self.side} arm at its park pose for {max(0.0, settled):.2f} s only; at "
                    f"rest means {pk.PARK_SETTLE_S:.2f} s")
        return ""

    def _park_step(self, command: ArmCommand, now_s: float, q: np.ndarray, from_rest: bool,
                   changes: list[Change]) -> bool:
        """Advance the park; False if a target was refused (the arm then holds)."""
        target = None
        if from_rest or self._active != command or not self.park_phase:
            self.park_phase, target = "approach", pk.approach_pose(self.side)
        elif self.park_phase == "approach" and self.controller.trajectory_done:
            self.park_phase, target = "seat", pk.seat_pose(self.side)
        elif self.park_phase == "seat" and self.controller.trajectory_done:
            self.park_phase = "seated"
            self.events.append(f"{now_s:.3f} s: seated on the park rest")
        if target is not None:
            try:
                self.controller.set_joint_target(target)
            except RefusedError as e:
                changes.append(Change("park", float("nan"), float("nan"), str(e)))
                self.park_phase = ""
                self._active = None
                return False
            self._active = command
        st = self.driver.state
        if self.park_phase == "seated" and not pk.park_error(self.side, q, st.qd):
            self._park_ok_since = min(self._park_ok_since, now_s)
        else:
            self._park_ok_since = math.inf
        return True

    def _measured(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The newest measured (q, qd) as arrays, or None until every joint has reported."""
        st = self.driver.state
        # A NaN or infinity anywhere makes the sum non-finite (an overflow of huge finite values
        # too, which refuses them as well: fails closed).
        if not math.isfinite(sum(st.q) + sum(st.qd)):
            return None
        return np.array(st.q, dtype=np.float64), np.array(st.qd, dtype=np.float64)

    def limit(self, command: ArmCommand, now_s: float, dt_s: float, from_rest: bool,
              source: Source) -> tuple[MitCommand | ArmDisable | None, list[Change]]:
        if self.powered_off:
            if self._brought_up():
                self.powered_off = False
                self.park_phase = ""
            else:
                return None, []  # lying on its rest, motors off: nothing to send
        meas = self._measured()
        if meas is None:
            return None, []
        q, qd = meas
        changes: list[Change] = []
        if command.kind == "disable":
            why = self.disable_blocker(now_s)
            if not why:
                return ArmDisable(f"at rest at the park pose within "
                                  f"{pk.PARK_TOLERANCE_RAD:.4f} rad"), changes
            changes.append(Change("disable", float("nan"), float("nan"), why))
            command = ARM_PARK if self.park_phase else ARM_HOLD  # keep leaning on the rest
        if command.kind == "park":
            if not self._park_step(command, now_s, q, from_rest, changes):
                return self.controller.hold(now_s, q, qd, self.lift_travel_m()), changes
            mit = self.controller.step(now_s, q, qd, self.lift_travel_m())
        elif command.kind == "hold":
            mit = self.controller.hold(now_s, q, qd, self.lift_travel_m())
        else:
            self.park_phase = ""
            self._park_ok_since = math.inf
            refused = self._path_refused
            if refused is not None and refused[0] == command:
                changes.append(Change("target", float("nan"), float("nan"), refused[1]))
                return self.controller.hold(now_s, q, qd, self.lift_travel_m()), changes
            if from_rest or (command is not self._active and command != self._active):
                self._path_refused = None
                target = self._solved.get(self._key(command))
                if target is None:  # not checked through submit() (or the lift moved): now
                    self.check(command)
                    target = self._solved[self._key(command)]
                # A moving target: reached moving with it (its twist as joint velocities).
                qd_t = (self.controller.task_joint_velocity(target, command.twist)
                        if command.kind == "task" and command.twist else None)
                try:
                    if command.kind == "joint" and command.stream_s > 0.0:
                        self.controller.set_streamed_target(target, command.stream_s,
                                                            check_path=self._path_check(q))
                    else:
                        self.controller.set_joint_target(target, qd_t,
                                                         check_path=self._path_check(q))
                except RefusedError as e:
                    changes.append(Change("target", float("nan"), float("nan"), str(e)))
                    mit = self.controller.hold(now_s, q, qd, self.lift_travel_m())
                    self._active = None
                    self._path_refused = (command, str(e))
                    return mit, changes
                self._active = command
            mit = self.controller.step(now_s, q, qd, self.lift_travel_m())
        changes.extend(self.controller.last_changes())
        return mit, changes

    def send(self, command: MitCommand | ArmDisable | None, now_s: float) -> None:
        if command is None:
            return
        if isinstance(command, ArmDisable):
            self.driver.disable(now_s)  # 0x471, all motors: the arm now lies on its rest
            self.powered_off = True
            self._seen_off = False
            self.events.append(f"{now_s:.3f} s: disabled ({command.reason})")
            return
        self.last_mit = command
        clamps = self.driver.send_mit_command(now_s, command)
        for c in clamps:
            self.clamps.append(str(c))
        del self.clamps[:-100]

    def send_stop(self, now_s: float, hard: bool = False) -> Any:
        """Hold the current pose with stiffness and gravity (never zero torque, never disable).
        A parked, disabled arm lies on its rest: nothing is sent to it."""
        self._active = None
        if self.powered_off:
            return ARM_HOLD
        meas = self._measured()
        if meas is None:
            return ARM_HOLD
        q, qd = meas
        mit = self.controller.hold(now_s, q, qd, self.lift_travel_m())
        self.send(mit, now_s)
        return ARM_HOLD

    def poll_feedback(self, now_s: float) -> Sequence[Feedback]:
        st = self.driver.state
        if self.powered_off and not st.all_enabled:
            self._seen_off = True  # (every step, whatever the supervisor's state)
        stamp = st.oldest_arrival_s(_STAMP_IDS)  # as fresh as the stalest joint/speed frame
        if not math.isfinite(stamp) or stamp <= self._seen:
            return ()
        self._seen = stamp
        moving = False
        for v in st.qd:
            if abs(v) > MOVING_RADPS:  # NaN (never reported) compares False
                moving = True
                break
        return (Feedback(self.devices[0], stamp, stamp, faults=tuple(st.errors()),
                         moving=moving),)

    def clear_faults(self, now_s: float) -> None:
        self._active = None

    def _brought_up(self) -> bool:
        """A disabled arm is up again once its motors, seen off since the disable, all report
        enabled (enable, MIT mode)."""
        if not self.driver.state.all_enabled:
            self._seen_off = True
            return False
        return self._seen_off

    def enable_blocker(self) -> str:
        if self.powered_off and self._brought_up():
            self.powered_off = False  # brought up again
            self.park_phase = ""
        if self.powered_off or not self.driver.state.all_enabled:
            return (f"{self.side} arm motors not all enabled: bring the arm up (enable, MIT "
                    "mode) before enabling it in the supervisor")
        return ""


def require_parkable(sup: Supervisor, name: str) -> None:
    """Refuse (SupervisorError naming the state and its reason) to start a park or a disable on
    an arm that is not ENABLED: latched, e-stopped or disabled. The supervisor would only hold it
    anyway (it steps no command outside ENABLED): this says so to whoever asked."""
    st = sup.state(name)
    if st is State.ENABLED:
        return
    why = sup.latched_reason(name) or (sup.estop.reason if st is State.ESTOPPED else "")
    detail = f" ({why})" if why else ""
    raise SupervisorError(f"{name}: cannot park or disable: {st.value}{detail}; the arm holds "
                          "its pose. Reset and enable it first")
