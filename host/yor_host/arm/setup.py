"""The arms' host side built in one place, from robot.toml's ``[arms]`` and one CAN bus per arm:
a ``PiperDriver`` per arm, an ``ArmController`` (Ruckig + gravity + stiffness) inside an
``ArmSubsystem`` per arm (its targets collision-checked against the model with the other arm where
it is measured), and one ``Supervisor`` over them. The simulator (``hil_sim.arms_demo``) and the
CLI (``yor arms park``) use it, so the robot and its simulation run the same host.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import can
import numpy as np

from yor_host.arm.controller import ArmController
from yor_host.arm.model import YorModel
from yor_host.arm.stiffness import StiffnessGains
from yor_host.config import ArmsConfig
from yor_host.config.arms import JointLimits, tighten_joint_limits
from yor_host.hal.piper import PiperDriver
from yor_host.safety.arm import ArmSubsystem
from yor_host.safety.supervisor import Supervisor, SupervisorConfig

SIDES: tuple[str, str] = ("left", "right")


def arm_limits(arms: ArmsConfig) -> JointLimits:
    """The PiPER's joint limits tightened by the configured speed, acceleration and jerk."""
    n = 6
    base = JointLimits.piper()
    return tighten_joint_limits(base, JointLimits(
        q_min=base.q_min, q_max=base.q_max, v_max=(arms.joint_speed_max_radps,) * n,
        a_max=(arms.joint_accel_max_radps2,) * n, j_max=(arms.joint_jerk_max_radps3,) * n))


@dataclass
class ArmsHost:
    drivers: dict[str, PiperDriver]
    subs: dict[str, ArmSubsystem]
    sup: Supervisor
    limits: JointLimits


def build_arms_host(arms: ArmsConfig, model: YorModel, buses: Mapping[str, can.BusABC],
                    lift_travel_m: Callable[[], float], limits: JointLimits | None = None,
                    ) -> ArmsHost:
    """Drivers, controllers, subsystems (``arm_left`` / ``arm_right`` for the sides in ``buses``)
    and their supervisor. ``lift_travel_m`` gives the lift's travel for the collision checks."""
    lim = arm_limits(arms) if limits is None else limits
    gains = StiffnessGains(np.array(arms.kp), np.array(arms.kd))
    lim_pairs = list(zip(lim.q_min, lim.q_max, strict=True))
    drivers = {side: PiperDriver(buses[side], f"{side} arm", lim_pairs)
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
    sup = Supervisor(list(subs.values()), SupervisorConfig(control_period_s=arms.control_period_s))
    return ArmsHost(drivers, subs, sup, lim)
