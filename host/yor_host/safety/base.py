"""The swerve base as a supervised subsystem: its commands, caps, acceleration limits and its stop.

Commands are chassis twists in the robot frame (REP-103: vx forward, vy left, omega CCW). Caps:
translation as a vector norm (0.25 m/s for teleoperation and policies, 0.35 m/s for the
navigator's tracker), yaw rate (1.0 rad/s), and, going beyond the paper, a translation cap that
shrinks linearly as the lift rises (a higher centre of mass); the most restrictive applicable cap
wins, and every change is reported. Acceleration is limited as a vector norm (translation) and
per axis (yaw) from the previous output, from rest after any stop, so modules never get an
infeasible step. The base's stop is a deceleration to rest at ``decel_max_mps2`` /
``yaw_decel_max_radps2`` (a stated, bounded stopping time), modules keeping their heading.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Protocol

from yor_host.commands import Feedback, Source
from yor_host.config import BaseConfig, ceilings
from yor_host.core.changes import Change
from yor_host.core.errors import CommandError
from yor_host.kinematics.swerve import ChassisSpeeds
from yor_host.safety.limits import (
    Cap,
    cap_abs,
    cap_translation,
    command_number,
    limit_rate,
    limit_rate_2d,
    most_restrictive,
)

BASE_STOP = ChassisSpeeds()
# The SPARKs disable themselves (BRAKE idle mode) when the Secondary Heartbeat stops for about this
# long. Feedback staler than this means the bus was cut both ways long enough: the stop then sends
# only the disable (see BaseSubsystem.send_stop).
HEARTBEAT_TIMEOUT_S = 0.1
# The shoulder height range the translation cap shrinks over (the paper's column).
LIFT_RANGE_M = (ceilings.LIFT_SHOULDER_HEIGHT_MIN_M, ceilings.LIFT_SHOULDER_HEIGHT_MAX_M)


class BaseDriver(Protocol):
    """What the base subsystem needs from the swerve driver."""

    devices: tuple[str, ...]

    def drive(self, speeds: ChassisSpeeds, now_s: float) -> None:
        """Kinematics, module optimization and setpoints for one control tick (heartbeat too)."""

    def poll_feedback(self, now_s: float) -> Sequence[Feedback]:
        """New per-controller feedback since the last poll (status frames)."""

    def clear_faults(self, now_s: float) -> None:
        """Ask the controllers to clear their sticky faults."""

    def send_disable(self, now_s: float) -> bool:
        """A Secondary Heartbeat enabling no controller: they disable (idle mode applies)."""


def translation_cap(cfg: BaseConfig, source: Source, lift_height_m: float | None,
                    lift_range_m: tuple[float, float] = LIFT_RANGE_M) -> Cap:
    """The most restrictive translation cap [m/s] for ``source`` with the lift at a height.

    The source's profile (teleop/policy ``v_max_mps``, navigator ``nav_v_max_mps``) shrinks
    linearly with the lift's height to ``v_max_at_top_mps / v_max_mps`` of itself at the top;
    an unknown height counts as the top.
    """
    profile = (Cap("navigation cap (base.nav_v_max_mps)", cfg.nav_v_max_mps)
               if source is Source.NAVIGATION
               else Cap("teleop/policy cap (base.v_max_mps)", cfg.v_max_mps))
    lo, hi = lift_range_m
    h = lift_height_m
    if h is None or not math.isfinite(h):
        frac = 1.0
    else:
        frac = min(1.0, max(0.0, (h - lo) / (hi - lo)))
    shrink = 1.0 - frac * (1.0 - cfg.v_max_at_top_mps / cfg.v_max_mps)
    where = "unknown height" if h is None else f"{h:.2f} m"
    lift = Cap(f"lift-height cap (base.v_max_at_top_mps, lift at {where})",
               max(profile.value * shrink, 0.0))
    return most_restrictive(profile, lift)


class BaseSubsystem:
    name: str = "base"

    def __init__(self, cfg: BaseConfig, driver: BaseDriver,
                 lift_height_m: Callable[[], float | None] | None = None,
                 lift_range_m: tuple[float, float] = LIFT_RANGE_M) -> None:
        self.cfg = cfg
        self.driver = driver
        self.devices: tuple[str, ...] = tuple(driver.devices)
        self.feedback_timeout_s = cfg.feedback_timeout_s
        self._lift_height = lift_height_m
        self._lift_range = lift_range_m
        self._last = ChassisSpeeds()
        self._arrival: dict[str, float] = {}  # device -> newest feedback arrival (host clock)
        # Set from `yor swerve verify` at start-up: the base refuses to enable until its eight
        # controllers answered as configured (wrong IDs are a known cause of wild motion).
        self.verification_problem = "controllers not verified yet (yor swerve verify)"
        self.stopping_time_s = max(cfg.nav_v_max_mps / cfg.decel_max_mps2,
                                   cfg.nav_yaw_rate_max_radps / cfg.yaw_decel_max_radps2)

    def stop_command(self) -> ChassisSpeeds:
        return BASE_STOP

    def check(self, command: object) -> None:
        if not isinstance(command, ChassisSpeeds):
            raise CommandError(self.name, "command", command, "not a ChassisSpeeds")
        for field in ("vx_mps", "vy_mps", "omega_radps"):
            command_number(self.name, field, getattr(command, field))

    def translation_cap(self, source: Source) -> Cap:
        """The most restrictive translation cap for this source at the lift's current height."""
        h = self._lift_height() if self._lift_height is not None else None
        return translation_cap(self.cfg, source, h, self._lift_range)

    def limit(self, command: ChassisSpeeds, now_s: float, dt_s: float, from_rest: bool,
              source: Source) -> tuple[ChassisSpeeds, list[Change]]:
        c = self.cfg
        cap = self.translation_cap(source)
        # The 2-D limiters append the value and "m/s (vector norm)" to the name themselves.
        (vx, vy), changes = cap_translation(command.vx_mps, command.vy_mps, cap.value,
                                            limit=cap.name)
        yaw_cap = c.nav_yaw_rate_max_radps if source is Source.NAVIGATION else c.yaw_rate_max_radps
        w, more = cap_abs("omega_radps", command.omega_radps, yaw_cap,
                          limit=f"yaw rate cap {yaw_cap:g} rad/s")
        changes += more
        prev = ChassisSpeeds() if from_rest else self._last
        (vx, vy), more = limit_rate_2d(prev.vx_mps, prev.vy_mps, vx, vy, c.accel_max_mps2, dt_s,
                                       limit="base acceleration cap")
        changes += more
        w, more = limit_rate("omega_radps", prev.omega_radps, w, c.yaw_accel_max_radps2, dt_s,
                             limit=f"yaw acceleration cap {c.yaw_accel_max_radps2:g} rad/s^2")
        changes += more
        out = ChassisSpeeds(vx, vy, w)
        self._last = out
        return out, changes

    def send(self, command: ChassisSpeeds, now_s: float) -> None:
        self.driver.drive(ChassisSpeeds(command.vx_mps, command.vy_mps, command.omega_radps),
                          now_s)

    def send_stop(self, now_s: float, hard: bool = False,
                  dt_s: float | None = None) -> ChassisSpeeds:
        """Decelerate to rest at the configured deceleration, modules keeping their heading.

        Returns what was sent this step (a ramp, not a jump to zero). Once at rest: while the
        base is merely without a fresh command it holds (heartbeat on, zero speed); when it is
        not enabled (``hard``: fault, e-stop, disabled) the controllers are disabled with an empty
        heartbeat and their brake idle mode holds it, so even a controller answering on the
        wrong ID (a swap at run time) cannot keep driving.
        """
        c = self.cfg
        dt = c.control_period_s if dt_s is None else dt_s
        last = self._last
        if hard and self._feedback_lost(now_s):
            # No feedback for longer than the controllers' heartbeat timeout (a bus-off, a cut
            # cable): they have disabled and braked on their own. A ramp sent now would re-enable
            # them with its heartbeat the moment the bus recovers and drive them along it, so
            # only the disable goes out; the ramp is over (enable again after a reset).
            self._last = BASE_STOP
            self.driver.send_disable(now_s)
            return BASE_STOP
        (vx, vy), _ = limit_rate_2d(last.vx_mps, last.vy_mps, 0.0, 0.0, c.decel_max_mps2, dt)
        w, _ = limit_rate("omega_radps", last.omega_radps, 0.0, c.yaw_decel_max_radps2, dt)
        self._last = ChassisSpeeds(vx, vy, w)
        if hard and self._last == BASE_STOP and last == BASE_STOP:
            self.driver.send_disable(now_s)
        else:
            self.driver.drive(ChassisSpeeds(vx, vy, w), now_s)
        return self._last

    def mark_verified(self, ok: bool, problem: str = "") -> None:
        """Record the start-up verification; only a passing one allows enabling."""
        self.verification_problem = "" if ok else (problem or "verification failed")

    def enable_blocker(self) -> str:
        return self.verification_problem

    def poll_feedback(self, now_s: float) -> Sequence[Feedback]:
        samples = self.driver.poll_feedback(now_s)
        for fb in samples:
            if fb.arrival_s > self._arrival.get(fb.device, -math.inf):
                self._arrival[fb.device] = fb.arrival_s
        return samples

    def _feedback_lost(self, now_s: float) -> bool:
        """Some controller silent for longer than the heartbeat timeout (never heard of: no)."""
        return any(now_s - self._arrival.get(d, now_s) > HEARTBEAT_TIMEOUT_S
                   for d in self.devices)

    def clear_faults(self, now_s: float) -> None:
        self.driver.clear_faults(now_s)

    @property
    def last_output(self) -> ChassisSpeeds:
        return self._last
