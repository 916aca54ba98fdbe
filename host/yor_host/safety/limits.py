"""Limits as pure functions: each returns the limited value and the `Change` records saying why.

Inputs are never mutated. Units are SI (m, rad, s) unless a name says otherwise; time steps `dt`
[s] are explicit, nothing here reads a clock.

A command within its limits passes unchanged (bit for bit) with no `Change`. Non-finite input
raises `NonFiniteError` naming the field (the supervisor then sends the subsystem's stop).
Configuration may only tighten the hard ceilings (:mod:`yor_host.config.ceilings`); the joint
limits the arms plan with are :class:`yor_host.config.arms.JointLimits`.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final

from yor_host.core.changes import Change
from yor_host.core.errors import CommandError, RefusedError

# -- errors ----------------------------------------------------------------------------------------


class LimitError(RefusedError):
    """A limit could not be applied (bad input or bad limit); the module's exception base."""


class NonFiniteError(LimitError):
    """A field is NaN or infinite; `field` names it. Nothing derived from it may be sent."""

    def __init__(self, field: str, value: float) -> None:
        self.field = field
        self.value = value
        super().__init__(f"{field} = {value} is not finite")


# -- finiteness ------------------------------------------------------------------------------------


def require_finite(fields: Mapping[str, float]) -> None:
    """Raise `NonFiniteError` for the first non-finite field (in mapping order)."""
    for name, value in fields.items():
        if not math.isfinite(value):
            raise NonFiniteError(name, value)


def command_number(subsystem: str, field: str, value: object) -> float:
    """A command field as a finite float, or CommandError naming the field: a bool, a string,
    None or any other type is refused like NaN/inf (never a TypeError that would leave the
    source's previous command running)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise CommandError(subsystem, field, value,
                           f"must be a number (got {type(value).__name__})")
    v = float(value)
    if not math.isfinite(v):
        raise CommandError(subsystem, field, value, "must be finite")
    return v


def _require_limit(name: str, value: float, *, positive: bool = False) -> None:
    """A limit must be finite and >= 0 (> 0 when `positive`); LimitError otherwise."""
    if not math.isfinite(value) or value < 0.0 or (positive and value == 0.0):
        need = "> 0" if positive else ">= 0"
        raise LimitError(f"limit {name} = {value} must be finite and {need}")


def _require_dt(dt: float) -> None:
    if not math.isfinite(dt) or dt <= 0.0:
        raise LimitError(f"dt = {dt} s must be finite and > 0")


# -- scalar and planar caps ------------------------------------------------------------------------


def _fmt(value: float) -> str:
    return f"{value:g}"


_TINY: Final[float] = 1e-12  # [m/s] or [m/s per step]: caps below this are zero


def _scaled_to_norm(x: float, y: float, norm_max: float) -> tuple[float, float]:
    """(x, y) scaled to vector norm <= norm_max, same direction. Finite (x, y) != (0, 0) only.

    Scales by the larger component first so that huge inputs (1e308) do not overflow `hypot`,
    then shrinks by a few ulps if rounding left the norm a hair above the cap. A cap below
    `_TINY` gives (0, 0): there the direction would underflow (a 5e-324 cap cannot point anywhere).
    """
    if norm_max < _TINY:
        return 0.0, 0.0
    m = max(abs(x), abs(y))
    ux, uy = x / m, y / m  # max(|ux|, |uy|) == 1
    n = math.hypot(ux, uy)
    ox, oy = ux * (norm_max / n), uy * (norm_max / n)
    while math.hypot(ox, oy) > norm_max:
        ox, oy = ox * (1.0 - 2.0**-52), oy * (1.0 - 2.0**-52)
    return ox, oy


def _changes_2d(
    names: tuple[str, str], requested: tuple[float, float], sent: tuple[float, float], text: str
) -> list[Change]:
    return [Change(names[i], requested[i], sent[i], text) for i in (0, 1)
            if requested[i] != sent[i]]


def cap_translation(
    vx: float,
    vy: float,
    v_max: float,
    *,
    names: tuple[str, str] = ("vx_mps", "vy_mps"),
    limit: str = "base translation cap",
) -> tuple[tuple[float, float], list[Change]]:
    """Cap a planar velocity [m/s] at `v_max` [m/s] as a vector norm, preserving its direction.

    Never per axis: (0.2, 0.2) under a 0.25 cap becomes (0.177, 0.177), not (0.2, 0.2).
    Returns ((vx, vy), changes); the input is returned exactly when its norm is <= v_max.
    Raises NonFiniteError (naming `names[i]`) for NaN/inf components, LimitError for a bad cap.
    """
    require_finite({names[0]: vx, names[1]: vy})
    _require_limit(limit, v_max)
    m = max(abs(vx), abs(vy))
    if m == 0.0 or (m <= v_max and math.hypot(vx, vy) <= v_max):
        return (vx, vy), []
    ox, oy = _scaled_to_norm(vx, vy, v_max)
    text = f"{limit} {_fmt(v_max)} m/s (vector norm)"
    return (ox, oy), _changes_2d(names, (vx, vy), (ox, oy), text)


def cap_abs(name: str, value: float, cap: float, *, limit: str = "") -> tuple[float, list[Change]]:
    """Clamp `value` to [-cap, cap] (yaw rate [rad/s], lift speed [m/s], torque [N*m], ...).

    `limit` names the cap in the Change record (default: "<name> cap"); the value and no unit
    are appended, so put the unit in `limit` when it matters ("yaw rate cap 1 rad/s").
    """
    require_finite({name: value})
    _require_limit(limit or name, cap)
    if -cap <= value <= cap:
        return value, []
    sent = math.copysign(cap, value)
    return sent, [Change(name, value, sent, limit or f"{name} cap {_fmt(cap)}")]


def limit_rate(
    name: str, prev: float, value: float, rate_max: float, dt: float, *, limit: str = ""
) -> tuple[float, list[Change]]:
    """Slew-limit `value` so |value - prev| <= rate_max * dt (e.g. yaw acceleration [rad/s^2]).

    `prev` is the value sent one step ago. Returns `value` exactly when within the rate.
    """
    require_finite({f"{name} (previous)": prev, name: value})
    _require_limit(limit or f"{name} rate", rate_max)
    _require_dt(dt)
    step = rate_max * dt
    delta = value - prev  # may overflow to inf for huge inputs; the clamp handles that
    if -step <= delta <= step:
        return value, []
    sent = prev + math.copysign(step, delta)
    text = limit or f"{name} rate cap {_fmt(rate_max)} per s"
    return sent, [Change(name, value, sent, text)]


def limit_rate_2d(
    prev_vx: float,
    prev_vy: float,
    vx: float,
    vy: float,
    a_max: float,
    dt: float,
    *,
    names: tuple[str, str] = ("vx_mps", "vy_mps"),
    limit: str = "base acceleration cap",
) -> tuple[tuple[float, float], list[Change]]:
    """Limit a planar velocity change to |(dvx, dvy)| <= a_max * dt (a_max [m/s^2], vector norm).

    The change keeps its direction; (vx, vy) is returned exactly when within the limit.
    """
    require_finite(
        {f"{names[0]} (previous)": prev_vx, f"{names[1]} (previous)": prev_vy,
         names[0]: vx, names[1]: vy}
    )
    _require_limit(limit, a_max)
    _require_dt(dt)
    step = a_max * dt
    dx, dy = vx - prev_vx, vy - prev_vy
    if not (math.isfinite(dx) and math.isfinite(dy)):  # opposite huge inputs: halve first
        dx, dy = vx / 2.0 - prev_vx / 2.0, vy / 2.0 - prev_vy / 2.0
    m = max(abs(dx), abs(dy))
    if m == 0.0 or (m <= step and math.hypot(dx, dy) <= step):
        return (vx, vy), []
    sx, sy = _scaled_to_norm(dx, dy, step)
    ox, oy = prev_vx + sx, prev_vy + sy
    text = f"{limit} {_fmt(a_max)} m/s^2 (vector norm)"
    return (ox, oy), _changes_2d(names, (vx, vy), (ox, oy), text)


# -- choosing and configuring limits ---------------------------------------------------------------


@dataclass(frozen=True)
class Cap:
    """A named upper limit on a magnitude, e.g. Cap("navigator translation", 0.35)."""

    name: str
    value: float


def most_restrictive(*caps: Cap | None) -> Cap:
    """The smallest applicable cap (None = not applicable); the first listed wins a tie.

    Nav2's rule: when several limits apply, the most restrictive wins. Raises LimitError when
    no cap applies or one is NaN (a NaN would otherwise silently lose every comparison).
    """
    best: Cap | None = None
    for cap in caps:
        if cap is None:
            continue
        if math.isnan(cap.value):
            raise LimitError(f"cap {cap.name} is NaN")
        if best is None or cap.value < best.value:
            best = cap
    if best is None:
        raise LimitError("no applicable cap")
    return best


