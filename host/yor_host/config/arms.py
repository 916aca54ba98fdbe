"""The ``[arms]`` table (both PiPERs' buses, the grippers, stiffness and motion limits) and the
arms' joint limits, held to the PiPER's ceilings."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from yor_host.config import ceilings
from yor_host.config.ceilings import LimitConfigError, require_limit, tighten, tighten_range
from yor_host.config.schema import Num, Spec, Str, ceil

ARMS_SPEC: Final[dict[str, Spec]] = {
    "left_bus": Str(),
    "right_bus": Str(),
    "gripper_port": Str(),
    "left_gripper_id": Num(0, 252, integer=True),
    "right_gripper_id": Num(0, 252, integer=True),
    # -- the grippers (yor_host.safety.gripper) --
    "grip_current_ma": ceil(ceilings.GRIPPER_CURRENT_MAX_MA, "GRIPPER_CURRENT_MAX_MA"),
    "gripper_open_rad": Num(-math.pi, math.pi),
    "gripper_closed_rad": Num(-math.pi, math.pi),
    "gripper_speed_max_radps": ceil(ceilings.GRIPPER_JAW_SPEED_MAX_RADPS,
                                     "GRIPPER_JAW_SPEED_MAX_RADPS"),
    "gripper_bus_watchdog_ms": Num(ceilings.GRIPPER_BUS_WATCHDOG_UNIT_MS,
                                   ceilings.GRIPPER_BUS_WATCHDOG_MAX_MS, integer=True,
                                   hi_name="the Bus Watchdog's range (1..127 x 20 ms)"),
    "gripper_feedback_timeout_s": Num(0.0, 1.0, lo_open=True),
    # -- end of the grippers --
    **{f"kp_j{i}_nm_per_rad": Num(0.0, 500.0) for i in range(1, 7)},
    **{f"kd_j{i}_nm_s_per_rad": Num(0.0, 5.0) for i in range(1, 7)},
    "joint_speed_max_radps": ceil(ceilings.PIPER_JOINT_VEL_MAX_RADPS,
                                   "PIPER_JOINT_VEL_MAX_RADPS"),
    "joint_accel_max_radps2": ceil(ceilings.PIPER_JOINT_ACC_MAX_RADPS2,
                                    "PIPER_JOINT_ACC_MAX_RADPS2"),
    "joint_jerk_max_radps3": ceil(ceilings.PIPER_JOINT_JERK_MAX_RADPS3,
                                   "PIPER_JOINT_JERK_MAX_RADPS3"),
    "feedback_timeout_s": Num(0.0, 1.0, lo_open=True),
    "control_period_s": Num(0.001, 0.05),
    "self_collision_margin_m": Num(0.0, 0.1),
}


@dataclass(frozen=True)
class ArmsConfig:
    """The `[arms]` table: both PiPERs' buses, the grippers' port, stiffness and motion limits."""

    left_bus: str
    right_bus: str
    gripper_port: str
    left_gripper_id: int
    right_gripper_id: int
    grip_current_ma: float
    gripper_open_rad: float
    gripper_closed_rad: float
    gripper_speed_max_radps: float
    gripper_bus_watchdog_ms: int
    gripper_feedback_timeout_s: float
    kp_j1_nm_per_rad: float
    kp_j2_nm_per_rad: float
    kp_j3_nm_per_rad: float
    kp_j4_nm_per_rad: float
    kp_j5_nm_per_rad: float
    kp_j6_nm_per_rad: float
    kd_j1_nm_s_per_rad: float
    kd_j2_nm_s_per_rad: float
    kd_j3_nm_s_per_rad: float
    kd_j4_nm_s_per_rad: float
    kd_j5_nm_s_per_rad: float
    kd_j6_nm_s_per_rad: float
    joint_speed_max_radps: float
    joint_accel_max_radps2: float
    joint_jerk_max_radps3: float
    feedback_timeout_s: float
    control_period_s: float
    self_collision_margin_m: float

    @property
    def kp(self) -> tuple[float, ...]:
        return tuple(getattr(self, f"kp_j{i}_nm_per_rad") for i in range(1, 7))

    @property
    def kd(self) -> tuple[float, ...]:
        return tuple(getattr(self, f"kd_j{i}_nm_s_per_rad") for i in range(1, 7))

    @property
    def gripper_travel_rad(self) -> tuple[float, float]:
        """(``gripper_closed_rad``, ``gripper_open_rad``): the jaw's commanded travel."""
        return self.gripper_closed_rad, self.gripper_open_rad




@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits, each a tuple of shape (n,).

    q_min, q_max: position [rad] (hinge) or [m] (slide); v_max [rad/s], a_max [rad/s^2],
    j_max [rad/s^3], all > 0. Validated on construction.
    """

    q_min: tuple[float, ...]
    q_max: tuple[float, ...]
    v_max: tuple[float, ...]
    a_max: tuple[float, ...]
    j_max: tuple[float, ...]

    def __post_init__(self) -> None:
        n = len(self.q_min)
        for field in ("q_max", "v_max", "a_max", "j_max"):
            got = len(getattr(self, field))
            if got != n:
                raise LimitConfigError(
                    "arms", f"JointLimits.{field} must have shape ({n},). Got: ({got},)")
        for i in range(n):
            lo, hi = self.q_min[i], self.q_max[i]
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo >= hi:
                raise LimitConfigError(
                    "arms", f"joint {i} position range [{lo}, {hi}] must be finite, lo < hi")
            for field in ("v_max", "a_max", "j_max"):
                require_limit(f"JointLimits.{field}[{i}]", getattr(self, field)[i], positive=True)

    @property
    def n(self) -> int:
        return len(self.q_min)

    @classmethod
    def piper(cls) -> JointLimits:
        """The PiPER's hard ceilings (ceilings.py): the tighter SDK/model ranges, vel/acc/jerk."""
        n = ceilings.PIPER_JOINT_COUNT
        return cls(
            q_min=ceilings.PIPER_JOINT_POS_MIN_RAD,
            q_max=ceilings.PIPER_JOINT_POS_MAX_RAD,
            v_max=(ceilings.PIPER_JOINT_VEL_MAX_RADPS,) * n,
            a_max=(ceilings.PIPER_JOINT_ACC_MAX_RADPS2,) * n,
            j_max=(ceilings.PIPER_JOINT_JERK_MAX_RADPS3,) * n,
        )


def tighten_joint_limits(
    ceiling: JointLimits, configured: JointLimits, name: str = "arm"
) -> JointLimits:
    """`configured` checked against `ceiling` bound by bound; LimitConfigError names the key."""
    if configured.n != ceiling.n:
        raise LimitConfigError(name, f"{name} has {configured.n} joints, the ceiling {ceiling.n}")
    for i in range(ceiling.n):
        tighten_range(ceiling.q_min[i], ceiling.q_max[i], configured.q_min[i],
                      configured.q_max[i], f"{name}.q_rad[{i}]", ceiling_name="the joint ceiling")
        for field, unit in (("v_max", "radps"), ("a_max", "radps2"), ("j_max", "radps3")):
            tighten(getattr(ceiling, field)[i], getattr(configured, field)[i],
                    f"{name}.{field}_{unit}[{i}]", ceiling_name=f"the joint ceiling {field}")
    return configured

