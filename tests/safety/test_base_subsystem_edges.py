"""The base subsystem's edges through the supervisor, against the emulated SPARKs (lock-step): what
its refusals say, and which cap the reported change names when the translation is capped."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from hil_sim.base_demo import BaseSim
from yor_host.commands import LiftCommand, Source
from yor_host.config import ceilings, load_config
from yor_host.core.errors import CommandError
from yor_host.kinematics.swerve import ChassisSpeeds
from yor_host.safety.supervisor import State, SupervisorError

CFG = load_config()


class Lift:
    """The lift height the base reads (None: unknown, as a silent or unhomed lift)."""

    def __init__(self) -> None:
        self.height_m: float | None = ceilings.LIFT_SHOULDER_HEIGHT_MIN_M

    def __call__(self) -> float | None:
        return self.height_m


@pytest.fixture
def lift() -> Lift:
    return Lift()


@pytest.fixture
def sim(lift: Lift) -> Iterator[BaseSim]:
    s = BaseSim(CFG, seed=3, lift_height_m=lift)
    s.calibrate()
    yield s
    s.close()


def _enabled(sim: BaseSim) -> BaseSim:
    assert sim.verify().ok
    for _ in range(5):
        sim.step()
    sim.sup.enable("base", sim.t)
    return sim


def test_enabling_before_verification_says_which_command_verifies(sim: BaseSim) -> None:
    with pytest.raises(SupervisorError) as e:
        sim.sup.enable("base", sim.t)
    assert str(e.value) == "base: cannot enable: controllers not verified yet (yor swerve verify)"
    assert sim.sup.state("base") is State.DISABLED
    _enabled(sim)  # the verification is what was missing
    assert sim.sup.state("base") is State.ENABLED


def test_a_command_that_is_not_a_twist_is_refused_by_name_and_the_base_stops(
        sim: BaseSim) -> None:
    _enabled(sim)
    for _ in range(25):
        sim.step(ChassisSpeeds(0.1, 0.0, 0.0))
    assert sim.sub.last_output.vx_mps == pytest.approx(0.1)
    for command in (LiftCommand.velocity(0.1), (0.1, 0.0, 0.0), {"vx_mps": 0.1}):
        with pytest.raises(CommandError) as e:
            sim.sup.submit(Source.TELEOP, "base", command, sim.t)
        assert (e.value.subsystem, e.value.field, e.value.limit) == (
            "base", "command", "not a ChassisSpeeds"), command
    out = sim.step()
    assert out.stopped_because == "stop requested"
    assert out.sent.vx_mps < 0.1  # the stop ramp began: the old twist does not run on


def _cap_limits(sim: BaseSim, cmd: ChassisSpeeds, source: Source) -> set[str]:
    """The limit texts of the translation cap's changes (the ramp's are left out)."""
    out = sim.step(cmd, source)
    return {c.limit for c in out.changes if c.field in ("vx_mps", "vy_mps")
            and not c.limit.startswith("base acceleration cap")}


def _named(limits: set[str], text: str) -> bool:
    return len(limits) == 1 and next(iter(limits)).startswith(text)


def test_the_reported_change_names_the_cap_that_won(sim: BaseSim, lift: Lift) -> None:
    """Lift at the bottom: the source's own profile is the cap (navigation: its own key); the
    lift's height unknown: the lift-height cap, saying the height is unknown."""
    _enabled(sim)
    b = CFG.base
    up = ChassisSpeeds(1.0, 0.0, 0.0)
    assert _named(_cap_limits(sim, up, Source.NAVIGATION),
                  f"navigation cap (base.nav_v_max_mps) {b.nav_v_max_mps:g} m/s (vector norm)")
    assert _named(_cap_limits(sim, up, Source.TELEOP),
                  f"teleop/policy cap (base.v_max_mps) {b.v_max_mps:g} m/s (vector norm)")
    lift.height_m = None
    assert _named(_cap_limits(sim, up, Source.TELEOP),
                  "lift-height cap (base.v_max_at_top_mps, lift at unknown height) "
                  f"{b.v_max_at_top_mps:g} m/s (vector norm)")
    lift.height_m = ceilings.LIFT_SHOULDER_HEIGHT_MAX_M
    assert _named(_cap_limits(sim, up, Source.TELEOP),
                  f"lift-height cap (base.v_max_at_top_mps, lift at {lift.height_m:.2f} m) "
                  f"{b.v_max_at_top_mps:g} m/s (vector norm)")


def test_each_reported_limit_states_its_value_once(sim: BaseSim) -> None:
    """Regression: the translation cap's and the acceleration cap's texts carried their value
    and unit twice ("... 0.35 m/s (vector norm) 0.35 m/s (vector norm)")."""
    _enabled(sim)
    b = CFG.base
    out = sim.step(ChassisSpeeds(1.0, 1.0, 0.0), Source.NAVIGATION)
    assert {c.limit for c in out.changes} == {
        f"navigation cap (base.nav_v_max_mps) {b.nav_v_max_mps:g} m/s (vector norm)",
        f"base acceleration cap {b.accel_max_mps2:g} m/s^2 (vector norm)"}
