"""The command value types, a foundation: what every command source sends the supervisor, and the
feedback samples the subsystems report to it.

- The base: :class:`yor_host.kinematics.swerve.ChassisSpeeds` (vx_mps, vy_mps, omega_radps), the
  base's one velocity type.
- The lift: :class:`LiftCommand` — velocity (``v_mps``), move to a shoulder height (``height_m``),
  home, stop.
- An arm: :class:`ArmCommand` — joint targets (``q``, rad), task targets (``pos`` m and ``quat``
  wxyz relative to the top of the lift), hold, park, disable of a parked arm.
- A gripper: :class:`GripperCommand` — a jaw position (``position_rad``) with a current limit
  (``current_ma``, the grip force), hold.
- :class:`Source`: who commands (teleop over navigation over policy).
- :class:`Feedback`: one device's sample as its subsystem reports it.

Plain frozen values: the subsystems check them (naming the field and the limit) when they are
submitted; nothing here validates, clamps or reads a clock.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from yor_host.kinematics.swerve import ChassisSpeeds

__all__ = [
    "ARM_DISABLE",
    "ARM_HOLD",
    "ARM_PARK",
    "GRIPPER_HOLD",
    "LIFT_STOP",
    "ArmCommand",
    "ArmKind",
    "ChassisSpeeds",
    "Feedback",
    "GripperCommand",
    "GripperKind",
    "LiftCommand",
    "LiftKind",
    "Source",
]


class Source(enum.IntEnum):
    """Command sources; lower value = higher priority."""

    TELEOP = 1  # an operator: gamepad, Quest controllers, the CLI
    NAVIGATION = 2
    POLICY = 3


@dataclass(frozen=True)
class Feedback:
    """One feedback sample from a device, as its subsystem reports it.

    ``device_stamp`` increases on the device (its own clock or sequence); ``boot_id`` changes when
    the device restarts, which restarts the stamp sequence. ``faults`` are the device's faults the
    supervisor latches on; ``notices`` are conditions it records but does not latch on (e.g. the
    lift's "host went silent" or "this boot followed a watchdog reset", which clear themselves).
    """

    device: str
    arrival_s: float
    device_stamp: float
    boot_id: int = 0
    estop_input: bool | None = None
    supply_v: float | None = None
    faults: tuple[str, ...] = ()
    moving: bool = False
    notices: tuple[str, ...] = ()


# -- the lift --------------------------------------------------------------------------------------

LiftKind = Literal["velocity", "move", "home", "stop"]


@dataclass(frozen=True)
class LiftCommand:
    """A lift command: ``v_mps`` is read for ``velocity`` (+ = up), ``height_m`` (the shoulder
    height) for ``move``; the other kinds carry no value."""

    kind: LiftKind
    v_mps: float = 0.0
    height_m: float = 0.0

    @staticmethod
    def velocity(v_mps: float) -> LiftCommand:
        return LiftCommand("velocity", v_mps=v_mps)

    @staticmethod
    def move_to(height_m: float) -> LiftCommand:
        return LiftCommand("move", height_m=height_m)

    @staticmethod
    def home() -> LiftCommand:
        return LiftCommand("home")


LIFT_STOP = LiftCommand("stop")


# -- the arms --------------------------------------------------------------------------------------

ArmKind = Literal["joint", "task", "hold", "park", "disable"]


@dataclass(frozen=True)
class ArmCommand:
    """An arm command: ``q`` for ``joint`` (rad, (6,)); ``pos`` (m, (3,)) and ``quat`` (wxyz, (4,))
    for ``task``, relative to the top of the lift; ``hold``, ``park`` and ``disable`` carry none.

    A ``task`` target may carry ``twist``: the velocity the target itself moves with (a target
    streamed along a path, e.g. an EE held in the world while the base moves), (vx, vy, vz) m/s
    and (wx, wy, wz) rad/s in the lift top's axes. The arm then reaches the target moving with
    it (the joint velocity from the arm's Jacobian, a feed-forward) instead of coming to rest
    at each one; empty: the target is at rest.

    A ``task`` target may carry ``slack_m`` / ``slack_rad`` > 0: a pose the IK cannot reach
    but comes within that position and rotation of is taken as the nearest pose found, not
    refused (at most ``ARM_SLACK_MAX_M`` / ``ARM_SLACK_MAX_RAD``, checked by the arm's
    subsystem).

    A ``joint`` target may carry ``stream_s`` > 0: the sender replaces it every ``stream_s``
    seconds (the whole-body reach's joint targets, one IK step ahead), and the arm approaches
    each so as to arrive when the next is due instead of planning to rest at it
    (`JointTrajectory.stream_to`); 0: a target to come to rest at."""

    kind: ArmKind
    q: tuple[float, ...] = ()
    pos: tuple[float, ...] = ()
    quat: tuple[float, ...] = ()
    twist: tuple[float, ...] = ()
    stream_s: float = 0.0
    slack_m: float = 0.0
    slack_rad: float = 0.0

    @staticmethod
    def joint(q: Sequence[float], stream_s: float = 0.0) -> ArmCommand:
        return ArmCommand("joint", q=tuple(float(x) for x in q), stream_s=float(stream_s))

    @staticmethod
    def task(pos: Sequence[float], quat_wxyz: Sequence[float],
             twist: Sequence[float] = (), *, slack_m: float = 0.0,
             slack_rad: float = 0.0) -> ArmCommand:
        return ArmCommand("task", pos=tuple(float(x) for x in pos),
                          quat=tuple(float(x) for x in quat_wxyz),
                          twist=tuple(float(x) for x in twist),
                          slack_m=float(slack_m), slack_rad=float(slack_rad))

    @staticmethod
    def park() -> ArmCommand:
        """Onto the park rest (approach, then seat); stream it like a target."""
        return ARM_PARK

    @staticmethod
    def disable_parked() -> ArmCommand:
        """Disable the motors (0x471) of an arm seated and at rest on its park rest."""
        return ARM_DISABLE


ARM_HOLD = ArmCommand("hold")
ARM_PARK = ArmCommand("park")
ARM_DISABLE = ArmCommand("disable")


# -- the grippers ----------------------------------------------------------------------------------

GripperKind = Literal["position", "hold"]


@dataclass(frozen=True)
class GripperCommand:
    """A gripper command: ``position`` moves the jaw to ``position_rad`` (the jaw servo's shaft
    angle in rad from its centre, the driver's SI unit: larger = more open on the YOR gripper)
    pushing with at most ``current_ma`` (the servo's goal current in current-based position mode:
    the grip force limit; mA, not SI, hence the name); ``hold`` (the gripper's stop) keeps the jaw
    where it is and keeps squeezing what it holds, and carries no value."""

    kind: GripperKind
    position_rad: float = 0.0
    current_ma: float = 0.0

    @staticmethod
    def position(position_rad: float, current_ma: float) -> GripperCommand:
        return GripperCommand("position", position_rad=float(position_rad),
                              current_ma=float(current_ma))


GRIPPER_HOLD = GripperCommand("hold")
