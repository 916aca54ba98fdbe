"""The base through the supervisor, against the emulated SPARKs and the base plant (lock-step)."""

from __future__ import annotations

import math

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from hil_sim.base_demo import BaseSim
from yor_host.commands import Source
from yor_host.config import load_config
from yor_host.core.errors import CommandError
from yor_host.hal.swerve_config import Role
from yor_host.kinematics.swerve import ChassisSpeeds
from yor_host.safety.supervisor import State

CFG = load_config()


@pytest.fixture
def sim():  # type: ignore[no-untyped-def]
    s = BaseSim(CFG, seed=1)
    s.calibrate()
    assert s.verify().ok
    for _ in range(10):
        s.step()
    s.sup.enable("base", s.t)
    yield s
    s.close()


def drive(sim: BaseSim, cmd: ChassisSpeeds, seconds: float, source: Source = Source.TELEOP
          ) -> list[ChassisSpeeds]:
    sent = []
    for _ in range(round(seconds / sim.period)):
        sim.t += sim.period
        sim.base.step(sim.t)
        sim.sup.submit(source, "base", cmd, sim.t)
        sent.append(sim.sup.step(sim.t)["base"].sent)
    return sent


def test_teleop_translation_is_capped_as_a_vector_norm(sim: BaseSim) -> None:
    sent = drive(sim, ChassisSpeeds(1.0, 1.0, 0.0), 2.0)
    speeds = [math.hypot(c.vx_mps, c.vy_mps) for c in sent]
    assert max(speeds) <= CFG.base.v_max_mps + 1e-9
    assert speeds[-1] == pytest.approx(CFG.base.v_max_mps)
    assert sent[-1].vx_mps == pytest.approx(sent[-1].vy_mps)  # direction kept, not per axis
    vx, vy, _ = sim.plant.twist_world
    # The drives track the command within a few % (kS feed-forward, base.toml drive_ks_v).
    assert math.hypot(vx, vy) <= CFG.base.v_max_mps * 1.05


def test_the_navigator_gets_its_own_profile_and_yaw_cap(sim: BaseSim) -> None:
    sent = drive(sim, ChassisSpeeds(1.0, 0.0, 3.0), 2.0, Source.NAVIGATION)
    assert max(c.vx_mps for c in sent) == pytest.approx(CFG.base.nav_v_max_mps)
    assert max(abs(c.omega_radps) for c in sent) <= CFG.base.nav_yaw_rate_max_radps + 1e-9


def test_acceleration_is_limited_so_modules_never_get_a_step(sim: BaseSim) -> None:
    sent = drive(sim, ChassisSpeeds(0.25, 0.0, 1.0), 1.0)
    sent += drive(sim, ChassisSpeeds(-0.25, 0.0, -1.0), 1.0)
    prev = ChassisSpeeds()
    for c in sent:
        dv = math.hypot(c.vx_mps - prev.vx_mps, c.vy_mps - prev.vy_mps)
        assert dv <= CFG.base.accel_max_mps2 * sim.period + 1e-9
        assert abs(c.omega_radps - prev.omega_radps) <= (
            CFG.base.yaw_accel_max_radps2 * sim.period + 1e-9)
        prev = c


def test_the_stop_decelerates_to_rest_within_the_stated_time(sim: BaseSim) -> None:
    drive(sim, ChassisSpeeds(0.25, 0.0, 0.0), 2.0)
    sim.sup.request_estop("test", sim.t)
    t0 = sim.t
    sent = drive(sim, ChassisSpeeds(0.25, 0.0, 0.0), 1.0)
    speeds = [math.hypot(c.vx_mps, c.vy_mps) for c in sent]
    for a, b in zip([0.25, *speeds], speeds, strict=False):
        assert a - b <= CFG.base.decel_max_mps2 * sim.period + 1e-9  # a ramp, not a drop to 0
        assert b <= a + 1e-12
    assert speeds[0] > 0.2  # the stop starts from the speed it had
    stop_idx = next(i for i, v in enumerate(speeds) if v == 0.0)
    assert (stop_idx + 1) * sim.period <= CFG.base.stopping_time_s + sim.period + 1e-9
    vx, vy, _ = sim.plant.twist_world
    assert math.hypot(vx, vy) < 0.01, (sim.t - t0)
    assert sim.sup.state("base") is State.ESTOPPED


def test_the_cap_shrinks_as_the_lift_rises() -> None:
    heights = {"h": 1.24}
    s = BaseSim(CFG, seed=2, lift_height_m=lambda: heights["h"])
    try:
        s.calibrate()
        assert s.verify().ok
        s.step()
        s.sup.enable("base", s.t)
        sent = drive(s, ChassisSpeeds(1.0, 0.0, 0.0), 1.5)
        assert max(c.vx_mps for c in sent) == pytest.approx(CFG.base.v_max_at_top_mps)
        out = s.sup.step(s.t)
        assert out["base"].sent.vx_mps <= CFG.base.v_max_at_top_mps
        heights["h"] = 0.92  # half way: between the two caps
        sent = drive(s, ChassisSpeeds(1.0, 0.0, 0.0), 1.0)
        mid = (CFG.base.v_max_mps + CFG.base.v_max_at_top_mps) / 2
        assert sent[-1].vx_mps == pytest.approx(mid, rel=1e-6)
    finally:
        s.close()


def test_non_finite_input_is_refused_naming_the_field_and_stops(sim: BaseSim) -> None:
    drive(sim, ChassisSpeeds(0.2, 0.0, 0.0), 1.0)
    with pytest.raises(CommandError, match="vy_mps"):
        sim.sup.submit(Source.TELEOP, "base", ChassisSpeeds(0.2, math.nan, 0.0), sim.t)
    sim.t += sim.period
    sim.base.step(sim.t)
    out = sim.sup.step(sim.t)["base"]
    assert out.stopped_because == "stop requested"


def test_a_silent_controller_latches_and_the_base_decelerates(sim: BaseSim) -> None:
    drive(sim, ChassisSpeeds(0.2, 0.0, 0.0), 1.5)
    sim.base.controller("FL", "drive").silent = True
    sent = drive(sim, ChassisSpeeds(0.2, 0.0, 0.0), 1.0)
    assert sim.sup.state("base") is State.FAULT
    assert "stale" in sim.sup.latched_reason("base")
    assert sent[-1] == ChassisSpeeds()


def test_heartbeat_loss_disables_the_controllers(sim: BaseSim) -> None:
    drive(sim, ChassisSpeeds(0.2, 0.0, 0.0), 1.5)
    # The host dies: nothing more is sent; the controllers' heartbeat timeout must stop the base.
    for _ in range(round(0.5 / sim.period)):
        sim.t += sim.period
        sim.base.step(sim.t)
    assert not any(sim.base.enabled().values())
    vx, vy, _ = sim.plant.twist_world
    assert math.hypot(vx, vy) < 0.01


@pytest.fixture(scope="module")
def policy_sim():  # type: ignore[no-untyped-def]
    s = BaseSim(CFG, seed=9)
    yield s
    s.close()


speeds = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-2.0, 2.0))


@given(vx=speeds, vy=speeds, w=speeds, source=st.sampled_from(list(Source)))
# found by hypothesis: hypot(vx, vy) overflows to inf (the oracle's, not the safety layer's)
@example(vx=1.2711610061536462e+308, vy=1.2711610061536464e+308, w=0.0, source=Source.TELEOP)
def test_the_caps_hold_for_every_input(policy_sim: BaseSim, vx: float, vy: float, w: float,
                                       source: Source) -> None:
    """Every step, and at steady state: the acceleration limits cannot mask a missing cap, so
    the request is held until the ramp is over, then the output must be the capped request."""
    s = policy_sim
    cmd = ChassisSpeeds(vx, vy, w)
    try:
        s.sub.check(cmd)
    except CommandError as e:
        assert not all(math.isfinite(v) for v in (vx, vy, w))
        assert e.field in ("vx_mps", "vy_mps", "omega_radps")
        return
    b = CFG.base
    nav = source is Source.NAVIGATION
    cap = b.nav_v_max_mps if nav else b.v_max_mps
    yaw = b.nav_yaw_rate_max_radps if nav else b.yaw_rate_max_radps
    # Long enough to ramp from rest to either cap at the configured accelerations, and more.
    steps = math.ceil(max(cap / b.accel_max_mps2, yaw / b.yaw_accel_max_radps2) / s.period) + 3
    for k in range(steps):
        out, _changes = s.sub.limit(cmd, k * s.period, s.period, k == 0, source)
        assert math.hypot(out.vx_mps, out.vy_mps) <= cap + 1e-9
        assert abs(out.omega_radps) <= yaw + 1e-9
    # The norm is capped, the direction kept. The norm of two huge finite speeds overflows to
    # inf: scaled by the larger first.
    big = max(abs(vx), abs(vy))
    ux, uy = (vx / big, vy / big) if big > 0 else (0.0, 0.0)
    norm = big * math.hypot(ux, uy)
    u = math.hypot(ux, uy)
    want = (vx, vy) if norm <= cap else (cap * ux / u, cap * uy / u)
    assert out.vx_mps == pytest.approx(want[0], abs=1e-9)
    assert out.vy_mps == pytest.approx(want[1], abs=1e-9)
    assert out.omega_radps == pytest.approx(max(-yaw, min(yaw, w)), abs=1e-9)


def test_the_base_refuses_to_enable_until_verified_and_when_verification_fails() -> None:
    from yor_host.safety.supervisor import SupervisorError

    s = BaseSim(CFG, seed=4)
    try:
        s.calibrate()
        with pytest.raises(SupervisorError, match="not verified"):
            s.sup.enable("base", s.t)
        # A drive and an azimuth swapped: a SPARK Flex answers where a SPARK MAX belongs.
        # (Two drives swapped answer identically: only a motion check could tell them apart.)
        s.base.swap_ids(("FL", "drive"), ("FL", "azimuth"))
        report = s.verify()
        assert not report.ok and any("FL" in p for p in report.problems)
        with pytest.raises(SupervisorError, match="cannot enable"):
            s.sup.enable("base", s.t)
        assert s.sup.state("base") is State.DISABLED
    finally:
        s.close()


def _drive_setpoints(sim: BaseSim) -> list[float]:
    return [abs(sim.base.controller(m, "drive").motor.setpoint) for m in ("FL", "FR", "RL", "RR")]


@pytest.mark.parametrize("cmd", [ChassisSpeeds(0.25, 0.0, 0.0), ChassisSpeeds(0.0, 0.0, 1.0)],
                         ids=["translating", "turning"])
def test_the_stop_reaches_the_controllers_as_a_ramp_yaw_included(sim: BaseSim,
                                                                 cmd: ChassisSpeeds) -> None:
    """What the SPARKs receive during the stop, not what the supervisor reports sending: the
    drives stay enabled with setpoints that fall gradually (a disable while moving would let
    the brake stop the base at once), and a turning base's drives keep their share of the yaw
    rate (a ramp that dropped it would stop the rotation in one step)."""
    drive(sim, cmd, 2.0)
    before = _drive_setpoints(sim)
    assert min(before) > 0.1 * max(before) > 0.0  # every wheel driving
    sim.sup.request_estop("test", sim.t)
    t0 = sim.t
    while sim.t - t0 < 0.05 - 1e-9:  # 50 ms into the stop: ~80-85 % of the speed is left
        sim.step()
    assert all(sim.base.enabled()[(m, Role.DRIVE)] for m in ("FL", "FR", "RL", "RR"))
    after = _drive_setpoints(sim)
    for b, a in zip(before, after, strict=True):
        assert 0.6 * b < a < b
