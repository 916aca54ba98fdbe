"""The safety limits (host/yor_host/safety/limits.py) at their edges (found by mutation testing,
scripts/mutation.py): what a refusal says (the field, its value and the rule), what a Change names
when the caller gives no limit text, a norm that rounding would leave a hair above its cap, and a
velocity change too large for a float that must still keep its direction."""

from __future__ import annotations

import math

import pytest

from yor_host.core.changes import Change
from yor_host.core.errors import CommandError
from yor_host.safety.limits import (
    LimitError,
    NonFiniteError,
    cap_abs,
    cap_translation,
    command_number,
    limit_rate,
    limit_rate_2d,
    require_finite,
)

# -- refusals say what was wrong ------------------------------------------------------------------


@pytest.mark.parametrize("dt", [0.0, -0.02, math.nan, math.inf])
def test_a_bad_time_step_is_refused_naming_dt_and_the_rule(dt: float) -> None:
    expected = f"dt = {dt} s must be finite and > 0"
    with pytest.raises(LimitError) as err:
        limit_rate("omega_radps", 0.0, 1.0, 2.0, dt)
    assert str(err.value) == expected
    with pytest.raises(LimitError) as err:
        limit_rate_2d(0.0, 0.0, 1.0, 0.0, 2.0, dt)
    assert str(err.value) == expected


def test_a_negative_limit_is_refused_saying_that_zero_is_allowed() -> None:
    # Zero is a valid limit (a zero cap means "stop"): the refusal must not ask for > 0.
    assert cap_abs("velocity_mps", 0.01, 0.0) == (0.0, [Change("velocity_mps", 0.01, 0.0,
                                                                "velocity_mps cap 0")])
    with pytest.raises(LimitError) as err:
        cap_abs("velocity_mps", 0.01, -1.0)
    assert str(err.value) == "limit velocity_mps = -1.0 must be finite and >= 0"
    with pytest.raises(LimitError) as err:
        cap_translation(0.1, 0.0, -0.5)
    assert str(err.value) == "limit base translation cap = -0.5 must be finite and >= 0"


def test_a_bad_rate_is_refused_naming_the_rate_or_the_callers_limit() -> None:
    with pytest.raises(LimitError) as err:
        limit_rate("omega_radps", 0.0, 1.0, -2.0, 0.02)
    assert str(err.value) == "limit omega_radps rate = -2.0 must be finite and >= 0"
    with pytest.raises(LimitError) as err:
        limit_rate("omega_radps", 0.0, 1.0, math.nan, 0.02, limit="base.yaw_accel_max")
    assert str(err.value) == "limit base.yaw_accel_max = nan must be finite and >= 0"


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_a_non_finite_field_is_refused_with_its_name_and_its_value(bad: float) -> None:
    with pytest.raises(NonFiniteError) as err:
        require_finite({"vx_mps": 0.1, "vy_mps": bad})
    assert err.value.field == "vy_mps"
    assert err.value.value is bad
    assert str(err.value) == f"vy_mps = {bad} is not finite"


@pytest.mark.parametrize(("value", "why"), [
    (True, "must be a number (got bool)"),
    ("0.1", "must be a number (got str)"),
    (None, "must be a number (got NoneType)"),
    (math.nan, "must be finite"),
    (-math.inf, "must be finite"),
])
def test_a_command_field_that_is_no_finite_number_is_refused_naming_it(value: object,
                                                                        why: str) -> None:
    with pytest.raises(CommandError) as err:
        command_number("lift", "v_mps", value)
    assert (err.value.subsystem, err.value.field, err.value.value, err.value.limit) == (
        "lift", "v_mps", value, why)
    assert str(err.value) == f"lift.v_mps = {value!r} refused: {why}"


def test_a_command_field_that_is_a_finite_number_passes_as_a_float() -> None:
    assert command_number("lift", "v_mps", 1) == 1.0
    assert type(command_number("lift", "v_mps", 1)) is float
    assert command_number("lift", "v_mps", -0.02) == -0.02


# -- the Change records name the limit ------------------------------------------------------------


def test_without_a_limit_text_the_changes_name_the_field_and_the_limit_value() -> None:
    assert cap_abs("velocity_mps", 0.5, 0.035) == (
        0.035, [Change("velocity_mps", 0.5, 0.035, "velocity_mps cap 0.035")])
    assert limit_rate("omega_radps", 0.0, 1.0, 2.0, 0.1) == (
        0.2, [Change("omega_radps", 1.0, 0.2, "omega_radps rate cap 2 per s")])
    assert limit_rate_2d(0.0, 0.0, 1.0, 0.0, 2.0, 0.1) == (
        (0.2, 0.0), [Change("vx_mps", 1.0, 0.2, "base acceleration cap 2 m/s^2 (vector norm)")])
    # Within the limit: the command passes bit for bit, with no Change.
    assert limit_rate_2d(0.0, 0.0, 0.1, -0.1, 2.0, 0.1) == ((0.1, -0.1), [])
    assert limit_rate("omega_radps", 0.0, 0.1, 2.0, 0.1) == (0.1, [])
    # A caller's text replaces the default.
    assert limit_rate("omega_radps", 0.0, 1.0, 2.0, 0.1, limit="yaw acceleration cap")[1] == [
        Change("omega_radps", 1.0, 0.2, "yaw acceleration cap")]


# -- rounding and overflow ------------------------------------------------------------------------

# Found by search: scaling this vector to the cap rounds to a norm one ulp above 0.35, so the
# cap must shrink it again (a few ulps) to keep its promise.
ROUNDS_ABOVE = (-0.7582200803883872, -0.3346096292797418, 0.35)


@pytest.mark.timeout(60)  # a shrink that never converges hangs: fail in a minute, not five
def test_a_capped_norm_never_ends_above_the_cap_even_where_rounding_would_leave_it() -> None:
    vx, vy, cap = ROUNDS_ABOVE
    (ox, oy), changes = cap_translation(vx, vy, cap)
    assert math.hypot(ox, oy) <= cap
    assert math.hypot(ox, oy) == pytest.approx(cap, rel=1e-12)
    assert ox / oy == pytest.approx(vx / vy, rel=1e-12)  # same direction
    assert [c.field for c in changes] == ["vx_mps", "vy_mps"]
    # The same vector as a velocity change: the step is exactly a_max * dt, never above it.
    (sx, sy), _ = limit_rate_2d(0.0, 0.0, vx, vy, cap, 1.0)
    assert math.hypot(sx, sy) <= cap
    assert sx / sy == pytest.approx(vx / vy, rel=1e-12)


def test_a_change_too_large_for_a_float_still_keeps_its_direction() -> None:
    # (1e308, 5e307) - (-1e308, -5e307) overflows in x: the change must still point (2, 1).
    prev, target, step = (-1e308, -5e307), (1e308, 5e307), 1e307
    (ox, oy), changes = limit_rate_2d(*prev, *target, step, 1.0)
    dx, dy = ox - prev[0], oy - prev[1]
    assert math.isfinite(ox) and math.isfinite(oy)
    assert math.hypot(dx, dy) == pytest.approx(step, rel=1e-9)
    assert dx / dy == pytest.approx(2.0, rel=1e-9)
    assert [c.field for c in changes] == ["vx_mps", "vy_mps"]
    # And with the usual limits, from a huge opposite velocity: one finite step towards it.
    (ox, oy), _ = limit_rate_2d(-1e308, 0.0, 1e308, 0.0, 2.0, 0.02)
    assert (ox, oy) == (-1e308 + 0.04, 0.0)
