"""Property tests of the safety limits (docs/safety.md: caps report every change, non-finite input
named, configuration only tightens) and the hard ceilings."""

from __future__ import annotations

import math

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from yor_host.config import ceilings
from yor_host.config.ceilings import LimitConfigError, tighten, tighten_range
from yor_host.core.changes import Change
from yor_host.safety.limits import (
    Cap,
    LimitError,
    NonFiniteError,
    cap_abs,
    cap_translation,
    limit_rate,
    limit_rate_2d,
    most_restrictive,
    require_finite,
)

any_float = st.floats(allow_nan=True, allow_infinity=True)
finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
cap_value = st.floats(min_value=0.0, max_value=10.0)
positive = st.floats(min_value=1e-3, max_value=10.0)
dt_s = st.sampled_from([0.001, 0.005, 0.01, 0.02])
REL = 1e-9  # float tolerance on finite differences, relative to the limit


def within(x: float, cap: float) -> bool:
    return abs(x) <= cap * (1.0 + REL) + 1e-12


# -- finiteness -----------------------------------------------------------------------------------


@given(st.dictionaries(st.text(min_size=1, max_size=5), any_float, max_size=6))
def test_require_finite_names_the_first_non_finite_field(fields: dict[str, float]) -> None:
    bad = [k for k, v in fields.items() if math.isnan(v) or math.isinf(v)]
    if bad:
        with pytest.raises(NonFiniteError) as err:
            require_finite(fields)
        assert err.value.field == bad[0] and bad[0] in str(err.value)
    else:
        require_finite(fields)


# -- base translation: vector norm ----------------------------------------------------------------


@given(any_float, any_float, cap_value)
@example(1e308, 1e308, 0.25)
@example(-1.7976931348623157e308, 5e-324, 0.25)
@example(0.2, 0.2, 0.25)
@example(1.0, 2.0, 5e-324)  # found by hypothesis: a subnormal cap cannot keep a direction
def test_translation_norm_capped_direction_kept(vx: float, vy: float, v_max: float) -> None:
    if not (math.isfinite(vx) and math.isfinite(vy)):
        with pytest.raises(NonFiniteError) as err:
            cap_translation(vx, vy, v_max)
        assert err.value.field == ("vx_mps" if not math.isfinite(vx) else "vy_mps")
        return
    (ox, oy), changes = cap_translation(vx, vy, v_max)
    assert math.isfinite(ox) and math.isfinite(oy)
    assert math.hypot(ox, oy) <= v_max
    m = max(abs(vx), abs(vy))
    if m > 0.0 and v_max > 0.0:  # same direction: parallel, not reversed (scale-free test)
        ux, uy = vx / m, vy / m
        on = max(abs(ox), abs(oy))
        if on > 0.0:
            assert abs(ux * (oy / on) - uy * (ox / on)) <= 1e-9
            assert ux * ox + uy * oy > 0.0
    if math.hypot(vx, vy) <= v_max:
        assert (ox, oy) == (vx, vy) and changes == []
    else:
        assert changes
        assert all(c.limit == f"base translation cap {v_max:g} m/s (vector norm)" for c in changes)
        assert {c.field for c in changes} <= {"vx_mps", "vy_mps"}


def test_translation_cap_is_not_per_axis() -> None:
    (ox, oy), changes = cap_translation(0.2, 0.2, ceilings.BASE_TRANSLATION_MAX_MPS)
    assert math.hypot(ox, oy) == pytest.approx(0.25) and ox == pytest.approx(oy)
    assert changes[0] == Change("vx_mps", 0.2, ox, "base translation cap 0.25 m/s (vector norm)")


# -- scalar caps ----------------------------------------------------------------------------------


@given(any_float, cap_value)
def test_cap_abs(value: float, cap: float) -> None:
    if not math.isfinite(value):
        with pytest.raises(NonFiniteError, match="yaw_radps"):
            cap_abs("yaw_radps", value, cap)
        return
    out, changes = cap_abs("yaw_radps", value, cap)
    assert abs(out) <= cap
    if abs(value) <= cap:
        assert out == value and changes == []
    else:
        assert out == math.copysign(cap, value)
        assert changes == [Change("yaw_radps", value, out, f"yaw_radps cap {cap:g}")]


def test_bad_limits_are_refused() -> None:
    with pytest.raises(LimitError):
        cap_abs("x", 1.0, math.nan)
    with pytest.raises(LimitError):
        cap_translation(0.0, 0.0, -1.0)
    with pytest.raises(LimitError):
        limit_rate("x", 0.0, 1.0, 1.0, 0.0)


# -- rate limiters --------------------------------------------------------------------------------


@given(st.lists(any_float, min_size=1, max_size=30), positive, dt_s)
@example([1e308, -1e308, 1e308], 1.0, 0.005)
def test_limit_rate_sequence(values: list[float], rate: float, dt: float) -> None:
    prev = 0.0
    step = rate * dt
    for value in values:
        if not math.isfinite(value):
            with pytest.raises(NonFiniteError, match="yaw"):
                limit_rate("yaw", prev, value, rate, dt)
            continue
        out, changes = limit_rate("yaw", prev, value, rate, dt)
        assert math.isfinite(out)
        assert abs(out - prev) <= step * (1.0 + REL) + 1e-9 * abs(prev)
        if abs(value - prev) <= step:
            assert out == value and changes == []
        prev = out


@given(st.floats(-2.0, 2.0), st.floats(0.5, 10.0), st.sampled_from([0.005, 0.01, 0.02]))
def test_limit_rate_reaches_a_constant_target(target: float, rate: float, dt: float) -> None:
    prev = 0.0
    for _ in range(math.ceil(abs(target) / (rate * dt)) + 2):
        prev, _ = limit_rate("v", prev, target, rate, dt)
    assert prev == target


@given(st.lists(st.tuples(any_float, any_float), min_size=1, max_size=20), positive, dt_s)
@example([(1e308, -1e308), (-1e308, 1e308)], 1.0, 0.01)
def test_limit_rate_2d_sequence(cmds: list[tuple[float, float]], a_max: float, dt: float) -> None:
    px, py = 0.0, 0.0
    step = a_max * dt
    for vx, vy in cmds:
        if not (math.isfinite(vx) and math.isfinite(vy)):
            with pytest.raises(NonFiniteError):
                limit_rate_2d(px, py, vx, vy, a_max, dt)
            continue
        (ox, oy), changes = limit_rate_2d(px, py, vx, vy, a_max, dt)
        assert math.isfinite(ox) and math.isfinite(oy)
        tol = 1e-9 * max(1.0, abs(px), abs(py))
        assert math.hypot(ox - px, oy - py) <= step * (1.0 + REL) + tol
        if math.hypot(vx - px, vy - py) <= step:
            assert (ox, oy) == (vx, vy) and changes == []
        else:
            assert "vector norm" in changes[0].limit
        px, py = ox, oy


@given(st.floats(-0.25, 0.25), st.floats(-0.25, 0.25), st.floats(0.5, 3.0),
       st.sampled_from([0.005, 0.01, 0.02]))
def test_limit_rate_2d_reaches_target_along_a_line(
    vx: float, vy: float, a_max: float, dt: float
) -> None:
    px, py = 0.0, 0.0
    for _ in range(math.ceil(math.hypot(vx, vy) / (a_max * dt)) + 2):
        (px, py), _ = limit_rate_2d(px, py, vx, vy, a_max, dt)
        assert abs(px * vy - py * vx) <= 1e-12  # on the straight line from rest to the target
    assert (px, py) == (vx, vy)


# -- most restrictive and tighten -----------------------------------------------------------------


@given(st.lists(st.one_of(st.none(), st.builds(Cap, st.text(max_size=4), cap_value)), max_size=6))
def test_most_restrictive_returns_the_min_and_names_it(caps: list[Cap | None]) -> None:
    applicable = [c for c in caps if c is not None]
    if not applicable:
        with pytest.raises(LimitError):
            most_restrictive(*caps)
        return
    best = most_restrictive(*caps)
    assert best.value == min(c.value for c in applicable)
    assert best is next(c for c in applicable if c.value == best.value)  # first of a tie


def test_most_restrictive_refuses_nan() -> None:
    with pytest.raises(LimitError, match="bad"):
        most_restrictive(Cap("ok", 1.0), Cap("bad", math.nan))


@given(cap_value, any_float)
def test_tighten_only_tightens(ceiling: float, configured: float) -> None:
    if math.isfinite(configured) and 0.0 <= configured <= ceiling:
        assert tighten(ceiling, configured, "base.v_max_mps") == configured
    else:
        with pytest.raises(LimitConfigError) as err:
            tighten(ceiling, configured, "base.v_max_mps", ceiling_name="BASE_TRANSLATION_MAX_MPS")
        assert err.value.key == "base.v_max_mps"
        assert "base.v_max_mps" in str(err.value) and "BASE_TRANSLATION_MAX_MPS" in str(err.value)


def test_tighten_messages_and_defaults() -> None:
    assert tighten(0.25, None, "k") == 0.25
    assert tighten(0.25, 0.25, "k") == 0.25
    with pytest.raises(LimitConfigError, match=r"base.v_max_mps = 0.3 exceeds the ceiling 0.25"):
        tighten(0.25, 0.3, "base.v_max_mps")
    assert tighten_range(-1.0, 1.0, -0.5, None, "arm.q") == (-0.5, 1.0)
    with pytest.raises(LimitConfigError, match=r"arm.q range \[-1.5, 1.0\] exceeds"):
        tighten_range(-1.0, 1.0, -1.5, None, "arm.q")
    with pytest.raises(LimitConfigError, match="lo < hi"):
        tighten_range(-1.0, 1.0, 0.5, 0.5, "arm.q")


def test_piper_ceilings_are_the_tighter_of_sdk_and_model() -> None:
    deg = math.pi / 180.0
    sdk = [(-150, 150), (0, 180), (-170, 0), (-100, 100), (-70, 70), (-120, 120)]
    model = [(-2.618, 2.618), (0, 3.14), (-2.697, 0), (-1.832, 1.832), (-1.22, 1.22),
             (-3.14, 3.14)]
    for i in range(6):
        lo, hi = ceilings.PIPER_JOINT_POS_MIN_RAD[i], ceilings.PIPER_JOINT_POS_MAX_RAD[i]
        assert lo == max(sdk[i][0] * deg, model[i][0])
        assert hi == min(sdk[i][1] * deg, model[i][1])
        assert lo < hi
    assert ceilings.PIPER_MIT_TORQUE_FF_MAX_NM == 8.0
    assert ceilings.BASE_TRANSLATION_MAX_MPS < ceilings.NAV_TRANSLATION_MAX_MPS
    assert ceilings.NAV_TRANSLATION_MAX_MPS < ceilings.BASE_HW_TRANSLATION_MAX_MPS


