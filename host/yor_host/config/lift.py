"""The ``[lift]`` table: the Pico's port, the column's range, speeds, gains and timeouts."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from yor_host.config import ceilings
from yor_host.config.schema import Num, Spec, Str

_SPEED_CEILING_MM_S: Final[float] = ceilings.LIFT_SPEED_MAX_MPS * 1000.0
_SPEED_CEILING: Final[str] = f"the ceiling LIFT_SPEED_MAX_MPS = {ceilings.LIFT_SPEED_MAX_MPS} m/s"
_LINK_TIMEOUT_CEILING_MS: Final[float] = ceilings.LIFT_LINK_TIMEOUT_MAX_S * 1000.0
_LINK_CEILING: Final[str] = (
    f"the ceiling LIFT_LINK_TIMEOUT_MAX_S = {ceilings.LIFT_LINK_TIMEOUT_MAX_S} s"
)
_HEIGHT_CEILING: Final[str] = (
    f"the paper's range LIFT_SHOULDER_HEIGHT_MIN_M..MAX_M = "
    f"{ceilings.LIFT_SHOULDER_HEIGHT_MIN_M}..{ceilings.LIFT_SHOULDER_HEIGHT_MAX_M} m"
)
_HEIGHT_TOL_M: Final[float] = 1e-9  # float slack when comparing with the paper's heights

# Bounds: physical sense, the ceilings, and the firmware's own parameter ranges
# (firmware/pico_lift/lib/lift/params.py), so a file that loads is one the firmware accepts.
LIFT_SPEC: Final[dict[str, Spec]] = {
    "port": Str(),
    "shoulder_height_min_m": Num(
        ceilings.LIFT_SHOULDER_HEIGHT_MIN_M - _HEIGHT_TOL_M,
        ceilings.LIFT_SHOULDER_HEIGHT_MAX_M + _HEIGHT_TOL_M,
        hi_name=_HEIGHT_CEILING,
    ),
    "shoulder_height_max_m": Num(
        ceilings.LIFT_SHOULDER_HEIGHT_MIN_M - _HEIGHT_TOL_M,
        ceilings.LIFT_SHOULDER_HEIGHT_MAX_M + _HEIGHT_TOL_M,
        hi_name=_HEIGHT_CEILING,
    ),
    "operating_height_min_m": Num(0.0, None, lo_open=True),
    "operating_height_max_m": Num(0.0, None, lo_open=True),
    "speed_max_mm_s": Num(1.0, _SPEED_CEILING_MM_S, hi_name=_SPEED_CEILING),
    "cruise_speed_mm_s": Num(0.5, _SPEED_CEILING_MM_S, hi_name=_SPEED_CEILING),
    "accel_mm_s2": Num(1.0, 2000.0),
    "homing_speed_mm_s": Num(0.5, 20.0),
    "encoder_counts_per_mm": Num(1.0, 1000.0),
    "kp_pos_per_s": Num(0.0, 100.0),
    "kp_vel_duty_per_mm_s": Num(0.0, 1.0),
    "ki_vel_duty_per_mm": Num(0.0, 10.0),
    "kff_vel_duty_per_mm_s": Num(0.0, 1.0),
    "integral_max_duty": Num(0.0, 1.0),
    "position_tolerance_mm": Num(0.01, 5.0),
    "max_lag_mm": Num(0.5, 50.0),
    "stall_time_ms": Num(50, 5000, integer=True),
    "stall_duty_min": Num(0.01, 1.0),
    "link_timeout_ms": Num(50, _LINK_TIMEOUT_CEILING_MS, integer=True, hi_name=_LINK_CEILING),
    "velocity_timeout_ms": Num(20, 1000, integer=True),
    "telemetry_period_ms": Num(5, 1000, integer=True),
    "telemetry_timeout_s": Num(0.0, 60.0, lo_open=True),
    "serial_timeout_s": Num(0.0, 60.0, lo_open=True),
    "handshake_timeout_s": Num(0.0, 600.0, lo_open=True),
}


@dataclass(frozen=True)
class LiftConfig:
    """The `[lift]` table, key names and units as in the file; SI views as properties."""

    port: str
    shoulder_height_min_m: float
    shoulder_height_max_m: float
    operating_height_min_m: float
    operating_height_max_m: float
    speed_max_mm_s: float
    cruise_speed_mm_s: float
    accel_mm_s2: float
    homing_speed_mm_s: float
    encoder_counts_per_mm: float
    kp_pos_per_s: float
    kp_vel_duty_per_mm_s: float
    ki_vel_duty_per_mm: float
    kff_vel_duty_per_mm_s: float
    integral_max_duty: float
    position_tolerance_mm: float
    max_lag_mm: float
    stall_time_ms: int
    stall_duty_min: float
    link_timeout_ms: int
    velocity_timeout_ms: int
    telemetry_period_ms: int
    telemetry_timeout_s: float
    serial_timeout_s: float
    handshake_timeout_s: float

    # Geometry [m]. Travel is measured up from the bottom end stop (= the minimum height).
    @property
    def travel_m(self) -> float:
        return self.shoulder_height_max_m - self.shoulder_height_min_m

    @property
    def operating_travel_min_m(self) -> float:
        """Lower soft limit in travel coordinates [m]."""
        return self.height_to_travel_m(self.operating_height_min_m)

    @property
    def operating_travel_max_m(self) -> float:
        """Upper soft limit in travel coordinates [m]."""
        return self.height_to_travel_m(self.operating_height_max_m)

    def height_to_travel_m(self, height_m: float) -> float:
        """Shoulder height [m] -> travel from the bottom end [m]."""
        return height_m - self.shoulder_height_min_m

    def travel_to_height_m(self, travel_m: float) -> float:
        """Travel from the bottom end [m] -> shoulder height [m]."""
        return travel_m + self.shoulder_height_min_m

    # Motion [m/s, m/s^2].
    @property
    def speed_max_mps(self) -> float:
        return self.speed_max_mm_s / 1000.0

    @property
    def cruise_speed_mps(self) -> float:
        return self.cruise_speed_mm_s / 1000.0

    @property
    def accel_mps2(self) -> float:
        return self.accel_mm_s2 / 1000.0

    @property
    def homing_speed_mps(self) -> float:
        return self.homing_speed_mm_s / 1000.0

    # Encoder and tolerance.
    @property
    def encoder_counts_per_m(self) -> float:
        return self.encoder_counts_per_mm * 1000.0

    @property
    def position_tolerance_m(self) -> float:
        return self.position_tolerance_mm / 1000.0

    @property
    def max_lag_m(self) -> float:
        return self.max_lag_mm / 1000.0

    # Gains in SI: duty per (m/s), duty per m.
    @property
    def kp_vel_duty_per_mps(self) -> float:
        return self.kp_vel_duty_per_mm_s * 1000.0

    @property
    def ki_vel_duty_per_m(self) -> float:
        return self.ki_vel_duty_per_mm * 1000.0

    @property
    def kff_vel_duty_per_mps(self) -> float:
        return self.kff_vel_duty_per_mm_s * 1000.0

    # Times [s].
    @property
    def stall_time_s(self) -> float:
        return self.stall_time_ms / 1000.0

    @property
    def link_timeout_s(self) -> float:
        return self.link_timeout_ms / 1000.0

    @property
    def velocity_timeout_s(self) -> float:
        return self.velocity_timeout_ms / 1000.0

    @property
    def telemetry_period_s(self) -> float:
        return self.telemetry_period_ms / 1000.0



def cross_checks_lift(c: LiftConfig) -> list[tuple[str, str]]:
    """Relations between lift keys; run only when every key passed on its own."""
    p: list[tuple[str, str]] = []

    def need(ok: bool, key: str, message: str) -> None:
        if not ok:
            p.append((f"lift.{key}", message))

    need(
        c.shoulder_height_min_m < c.shoulder_height_max_m,
        "shoulder_height_max_m",
        f"lift.shoulder_height_max_m = {c.shoulder_height_max_m} must exceed "
        f"lift.shoulder_height_min_m = {c.shoulder_height_min_m}",
    )
    need(
        c.operating_height_min_m > c.shoulder_height_min_m,
        "operating_height_min_m",
        f"lift.operating_height_min_m = {c.operating_height_min_m} must exceed "
        f"lift.shoulder_height_min_m = {c.shoulder_height_min_m}",
    )
    need(
        c.operating_height_max_m < c.shoulder_height_max_m,
        "operating_height_max_m",
        f"lift.operating_height_max_m = {c.operating_height_max_m} must be below "
        f"lift.shoulder_height_max_m = {c.shoulder_height_max_m}",
    )
    need(
        c.operating_height_min_m < c.operating_height_max_m,
        "operating_height_max_m",
        f"lift.operating_height_max_m = {c.operating_height_max_m} must exceed "
        f"lift.operating_height_min_m = {c.operating_height_min_m}",
    )
    need(
        c.cruise_speed_mm_s <= c.speed_max_mm_s,
        "cruise_speed_mm_s",
        f"lift.cruise_speed_mm_s = {c.cruise_speed_mm_s} exceeds "
        f"lift.speed_max_mm_s = {c.speed_max_mm_s}",
    )
    need(
        c.homing_speed_mm_s <= c.cruise_speed_mm_s,
        "homing_speed_mm_s",
        f"lift.homing_speed_mm_s = {c.homing_speed_mm_s} exceeds "
        f"lift.cruise_speed_mm_s = {c.cruise_speed_mm_s}",
    )
    need(
        c.telemetry_period_ms < c.link_timeout_ms,
        "telemetry_period_ms",
        f"lift.telemetry_period_ms = {c.telemetry_period_ms} must be below "
        f"lift.link_timeout_ms = {c.link_timeout_ms}",
    )
    need(
        c.telemetry_timeout_s >= 2.0 * c.telemetry_period_s,
        "telemetry_timeout_s",
        f"lift.telemetry_timeout_s = {c.telemetry_timeout_s} must be at least two "
        f"lift.telemetry_period_ms = {c.telemetry_period_ms} periods "
        f"({2.0 * c.telemetry_period_s} s)",
    )
    resolution_mm = 1.0 / c.encoder_counts_per_mm
    need(
        c.position_tolerance_mm >= resolution_mm,
        "position_tolerance_mm",
        f"lift.position_tolerance_mm = {c.position_tolerance_mm} is below one encoder count "
        f"(1 / lift.encoder_counts_per_mm = {resolution_mm} mm)",
    )
    return p

