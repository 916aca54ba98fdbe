"""The lift demo scenario (``yor demo lift``): home, then a sequence of heights, in lock-step.

Every command goes CLI-style through the safety supervisor (``SupervisedLift``) to the host driver,
over the simulated serial line, into the unchanged firmware core, driving the motor-and-screw plant.
Every figure is measured on the plant's true position, not on the encoder.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from hil_sim.lockstep import LiftLockstep
from yor_host.commands import LiftCommand
from yor_host.config import LiftConfig, RobotConfig
from yor_host.hal.lift import LiftDriver, LiftError
from yor_host.safety.session import SupervisedLift


def supervised(cfg: RobotConfig, sim: LiftLockstep) -> SupervisedLift:
    """A supervised lift session on the lock-step simulator (its clock is the simulation)."""
    driver = LiftDriver(cfg.lift, open_transport=sim.link.host_end)
    return SupervisedLift(cfg, driver, sim)


def home(session: SupervisedLift) -> float:
    """Home through the supervisor; returns the time it took (s)."""
    t0 = session.clock.now()
    session.home()  # waits for this homing, also on a lift homed before
    session.stop()
    return session.clock.now() - t0


@dataclass
class TargetResult:
    target_height_m: float
    final_error_mm: float
    overshoot_mm: float
    max_speed_mm_s: float
    settle_time_s: float
    reached: bool


def move_and_measure(session: SupervisedLift, sim: LiftLockstep, height_m: float,
                     timeout_s: float = 60.0,
                     after: Callable[[], None] | None = None) -> TargetResult:
    """Command one height through the supervisor; measure on the plant's true position."""
    cfg = session.cfg.lift
    target_travel = cfg.height_to_travel_m(height_m)
    start = sim.plant.position_m
    sim.samples.clear()
    sim.record = True
    t0 = sim.t_s
    session.run(LiftCommand.move_to(height_m))
    session.tick()
    t_sent = sim.t_s
    if after is not None:
        after()
    drv = session.driver

    def settled() -> bool:
        tel = drv.telemetry
        return (tel is not None and tel.stamp_s > t_sent and tel.state == "idle"
                and tel.at_target and abs(tel.travel_m - target_travel) < 0.01)

    reached = True
    try:
        session.wait_until(settled, timeout_s, f"the lift to reach {height_m:.3f} m")
    except LiftError:
        reached = False
    session.spin(0.3)  # let it sit: the final error is measured at rest
    sim.record = False
    samples = sim.samples
    final = sim.plant.position_m
    if target_travel >= start:
        overshoot = max((s.position_m for s in samples), default=final) - target_travel
    else:
        overshoot = target_travel - min((s.position_m for s in samples), default=final)
    tol = cfg.position_tolerance_m
    settle_t = 0.0
    for s in reversed(samples):
        if abs(s.position_m - target_travel) > tol:
            settle_t = s.t_s - t0
            break
    return TargetResult(
        target_height_m=height_m,
        final_error_mm=(final - target_travel) * 1000.0,
        overshoot_mm=max(0.0, overshoot) * 1000.0,
        max_speed_mm_s=max((abs(s.velocity_mps) for s in samples), default=0.0) * 1000.0,
        settle_time_s=settle_t,
        reached=reached,
    )


def demo_targets(cfg: LiftConfig) -> list[float]:
    """Heights across the operating range: both ends, the middle, short and long moves."""
    lo, hi = cfg.operating_height_min_m, cfg.operating_height_max_m
    span = hi - lo
    return [round(h, 4) for h in (lo + 0.5 * span, hi, lo, lo + 0.25 * span, lo + 0.26 * span,
                                  hi - 0.1 * span)]


@dataclass
class LiftDemoResult:
    seed: int
    plant_params: dict[str, float]
    encoder_resolution_mm: float
    homing_time_s: float
    targets: list[TargetResult]
    max_speed_mm_s: float
    soft_limit_violations: int

    @property
    def ok(self) -> bool:
        return (all(t.reached and abs(t.final_error_mm) <= 1.0 for t in self.targets)
                and self.max_speed_mm_s <= 35.0 + 1e-9 and self.soft_limit_violations == 0)


def run_lift_demo(cfg: RobotConfig, seed: int = 0,
                  progress: Callable[[str], None] | None = None) -> LiftDemoResult:
    """Home, then visit demo_targets(); every figure is measured on the plant's true position."""
    lift = cfg.lift
    # Start somewhere low in the travel (seeded), so homing is real but short.
    start_m = 0.02 + 0.06 * ((seed * 2654435761) % 1000) / 1000.0
    sim = LiftLockstep({"initial_position_m": start_m}, seed=seed)
    session = supervised(cfg, sim)
    say = progress or (lambda _s: None)
    say(f"seed {seed}: connecting to the simulated lift")
    session.connect()
    session.enable()
    say("homing to the bottom end")
    homing_time = home(session)
    soft_lo, soft_hi = lift.operating_travel_min_m, lift.operating_travel_max_m
    violations = [0]
    past_first = [False]

    def watch(s: LiftLockstep) -> None:
        if past_first[0] and not (soft_lo - 1e-3 <= s.plant.position_m <= soft_hi + 1e-3):
            violations[0] += 1

    sim.on_step.append(watch)
    results = []
    targets = demo_targets(lift)
    for i, h in enumerate(targets):
        r = move_and_measure(session, sim, h)
        past_first[0] = True  # the first move starts below the soft limit (at the homed end)
        results.append(r)
        say(f"[{i + 1}/{len(targets)}] {h:.3f} m: error {r.final_error_mm:+.2f} mm, overshoot "
            f"{r.overshoot_mm:.2f} mm, max {r.max_speed_mm_s:.1f} mm/s, settled in "
            f"{r.settle_time_s:.2f} s")
    return LiftDemoResult(
        seed=seed,
        plant_params={k: float(v) for k, v in sim.plant.params.items()
                      if isinstance(v, int | float) and math.isfinite(float(v))},
        encoder_resolution_mm=1000.0 / lift.encoder_counts_per_m,
        homing_time_s=homing_time,
        targets=results,
        max_speed_mm_s=max(r.max_speed_mm_s for r in results),
        soft_limit_violations=violations[0],
    )
