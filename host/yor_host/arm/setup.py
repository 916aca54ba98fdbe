"""The arms' host side built in one place, from robot.toml's ``[arms]`` and one CAN bus per arm:
a ``PiperDriver`` per arm, an ``ArmController`` (Ruckig + gravity + stiffness) inside an
``ArmSubsystem`` per arm (its targets collision-checked against the model with the other arm where
it is measured). :func:`build_arm_parts` is what the robot's runtime (:mod:`yor_host.runtime.robot`,
the one place the robot is wired) puts under its one supervisor, and what the simulator's arms
demo gets through it; :func:`build_arms_host` puts the same parts under a supervisor of their own
(made by :func:`yor_host.safety.session.build_supervisor`) for ``yor arms park``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import can
import numpy as np

from yor_host.arm.controller import ArmController
from yor_host.arm.model import YorModel
from yor_host.arm.stiffness import StiffnessGains
from yor_host.config import ArmsConfig, RobotConfig
from yor_host.config.arms import JointLimits, tighten_joint_limits
from yor_host.hal.piper import PiperDriver
from yor_host.safety.arm import ArmSubsystem
from yor_host.safety.session import build_supervisor
from yor_host.safety.supervisor import Supervisor

SIDES: tuple[str, str] = ("left", "right")


def arm_limits(arms: ArmsConfig) -> JointLimits:
    """The PiPER's joint limits tightened by the configured speed, acceleration and jerk."""
    n = 6
    base = JointLimits.piper()
    return tighten_joint_limits(base, JointLimits(
        q_min=base.q_min, q_max=base.q_max, v_max=(arms.joint_speed_max_radps,) * n,
        a_max=(arms.joint_accel_max_radps2,) * n, j_max=(arms.joint_jerk_max_radps3,) * n))


# An unchanged MIT command (a steady hold) is sent again this often, not every 5 ms period: the
# PiPER executes its newest command until another arrives, so the repeats only cover a lost frame.
MIT_REFRESH_S = 0.1


@dataclass
class ArmsHost:
    drivers: dict[str, PiperDriver]
    subs: dict[str, ArmSubsystem]
    sup: Supervisor
    limits: JointLimits


@dataclass
class ArmParts:
    """The arms' drivers and subsystems, by side, without a supervisor (the robot's runtime puts
    them under its one supervisor with every other subsystem)."""

    drivers: dict[str, PiperDriver]
    subs: dict[str, ArmSubsystem]
    limits: JointLimits


def build_arm_parts(arms: ArmsConfig, model: YorModel, buses: Mapping[str, can.BusABC],
                    lift_travel_m: Callable[[], float], limits: JointLimits | None = None,
                    ) -> ArmParts:
    """Drivers, controllers and subsystems (``arm_left`` / ``arm_right`` for the sides in
    ``buses``). ``lift_travel_m`` gives the lift's travel for the collision checks."""
    lim = arm_limits(arms) if limits is None else limits
    gains = StiffnessGains(np.array(arms.kp), np.array(arms.kd))
    lim_pairs = list(zip(lim.q_min, lim.q_max, strict=True))
    drivers = {side: PiperDriver(buses[side], f"{side} arm", lim_pairs,
                                 mit_refresh_s=MIT_REFRESH_S)
               for side in SIDES if side in buses}
    subs: dict[str, ArmSubsystem] = {}
    for side in drivers:
        ctrl = ArmController.from_model(model, side, gains, dt=arms.control_period_s,
                                        limits=lim)
        other = "right" if side == "left" else "left"

        def collides(q: np.ndarray, side: str = side, other: str = other) -> list[str]:
            drv = drivers.get(other)
            q_other = np.asarray(drv.state.q) if drv is not None else np.full(6, np.nan)
            if not np.all(np.isfinite(q_other)):
                return []  # the other arm not measured yet: nothing to check against
            pair = (q, q_other) if side == "left" else (q_other, q)
            return model.check_self_collision(pair[0], pair[1], lift_travel_m())

        subs[side] = ArmSubsystem(f"arm_{side}", side, drivers[side], ctrl,
                                  feedback_timeout_s=arms.feedback_timeout_s,
                                  collision_check=collides, lift_travel_m=lift_travel_m)
    return ArmParts(drivers, subs, lim)


def build_arms_host(cfg: RobotConfig, model: YorModel, buses: Mapping[str, can.BusABC],
                    lift_travel_m: Callable[[], float], limits: JointLimits | None = None,
                    ) -> ArmsHost:
    """The arms' parts (:func:`build_arm_parts`) under a supervisor of their own, made the one
    way (:func:`yor_host.safety.session.build_supervisor`: the ``[safety]`` configuration and
    the arms' 200 Hz period). For one-shot tools; the runtime puts the same parts under its one
    supervisor (:mod:`yor_host.runtime.robot`)."""
    parts = build_arm_parts(cfg.arms, model, buses, lift_travel_m, limits)
    sup = build_supervisor(cfg, list(parts.subs.values()))
    return ArmsHost(parts.drivers, parts.subs, sup, parts.limits)
