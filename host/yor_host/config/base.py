"""The ``[base]`` table: the swerve base's bus and the supervisor's caps for it (SI units)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from yor_host.config import ceilings
from yor_host.config.schema import Num, Spec, Str, ceil

BASE_SPEC: Final[dict[str, Spec]] = {
    "bus": Str(),
    "v_max_mps": ceil(ceilings.BASE_TRANSLATION_MAX_MPS, "BASE_TRANSLATION_MAX_MPS"),
    "nav_v_max_mps": ceil(ceilings.NAV_TRANSLATION_MAX_MPS, "NAV_TRANSLATION_MAX_MPS"),
    "yaw_rate_max_radps": ceil(ceilings.BASE_YAW_RATE_MAX_RADPS, "BASE_YAW_RATE_MAX_RADPS"),
    "nav_yaw_rate_max_radps": ceil(ceilings.NAV_YAW_RATE_MAX_RADPS, "NAV_YAW_RATE_MAX_RADPS"),
    "v_max_at_top_mps": ceil(ceilings.BASE_TRANSLATION_MAX_MPS, "BASE_TRANSLATION_MAX_MPS"),
    "accel_max_mps2": ceil(ceilings.BASE_ACCEL_MAX_MPS2, "BASE_ACCEL_MAX_MPS2"),
    "yaw_accel_max_radps2": ceil(ceilings.BASE_YAW_ACCEL_MAX_RADPS2,
                                  "BASE_YAW_ACCEL_MAX_RADPS2"),
    "decel_max_mps2": ceil(ceilings.BASE_ACCEL_MAX_MPS2, "BASE_ACCEL_MAX_MPS2"),
    "yaw_decel_max_radps2": ceil(ceilings.BASE_YAW_ACCEL_MAX_RADPS2,
                                  "BASE_YAW_ACCEL_MAX_RADPS2"),
    "feedback_timeout_s": Num(0.0, 1.0, lo_open=True),
    "control_period_s": Num(0.001, 0.1),
}


@dataclass(frozen=True)
class BaseConfig:
    """The `[base]` table: the swerve base's bus and the supervisor's caps for it (SI units)."""

    bus: str
    v_max_mps: float
    nav_v_max_mps: float
    yaw_rate_max_radps: float
    nav_yaw_rate_max_radps: float
    v_max_at_top_mps: float
    accel_max_mps2: float
    yaw_accel_max_radps2: float
    decel_max_mps2: float
    yaw_decel_max_radps2: float
    feedback_timeout_s: float
    control_period_s: float

    @property
    def stopping_time_s(self) -> float:
        """Worst-case time of the base's stop from the navigator's top speed (s)."""
        return max(self.nav_v_max_mps / self.decel_max_mps2,
                   self.nav_yaw_rate_max_radps / self.yaw_decel_max_radps2)




def cross_checks_base(b: BaseConfig) -> list[tuple[str, str]]:
    p: list[tuple[str, str]] = []
    if b.v_max_at_top_mps > b.v_max_mps:
        p.append(("base.v_max_at_top_mps",
                  f"base.v_max_at_top_mps = {b.v_max_at_top_mps} must not exceed "
                  f"base.v_max_mps = {b.v_max_mps} (the cap only shrinks as the lift rises)"))
    if b.feedback_timeout_s < 2 * b.control_period_s:
        p.append(("base.feedback_timeout_s",
                  f"base.feedback_timeout_s = {b.feedback_timeout_s} must be at least two "
                  f"control periods (base.control_period_s = {b.control_period_s})"))
    return p

