"""The ``[safety]`` table: the supervisor's command watchdogs, takeover and supply gate."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from yor_host.config.lift import LiftConfig
from yor_host.config.schema import Num, Spec

SAFETY_SPEC: Final[dict[str, Spec]] = {
    "teleop_timeout_s": Num(0.0, 2.0, lo_open=True),
    "navigation_timeout_s": Num(0.0, 2.0, lo_open=True),
    "policy_timeout_s": Num(0.0, 2.0, lo_open=True),
    "takeover_hold_s": Num(0.0, 60.0),
    "min_supply_v": Num(0.0, 60.0),
    "control_period_s": Num(0.001, 0.1),
    "serial_bad_frames_per_s_max": Num(1.0, 1000.0),
}


@dataclass(frozen=True)
class SafetyConfig:
    """The `[safety]` table: the supervisor's command watchdogs, takeover and supply gate."""

    teleop_timeout_s: float
    navigation_timeout_s: float
    policy_timeout_s: float
    takeover_hold_s: float
    min_supply_v: float
    control_period_s: float
    serial_bad_frames_per_s_max: float



def cross_checks_safety(s: SafetyConfig, lift: LiftConfig) -> list[tuple[str, str]]:
    p: list[tuple[str, str]] = []
    if s.control_period_s * 2 > s.teleop_timeout_s:
        p.append(("safety.teleop_timeout_s",
                  f"safety.teleop_timeout_s = {s.teleop_timeout_s} must be at least two control "
                  f"periods (safety.control_period_s = {s.control_period_s})"))
    if s.control_period_s >= lift.telemetry_timeout_s:
        p.append(("safety.control_period_s",
                  f"safety.control_period_s = {s.control_period_s} must be below "
                  f"lift.telemetry_timeout_s = {lift.telemetry_timeout_s}"))
    return p


# -- loading -----------------------------------------------------------------------------------

