"""The configuration schema's machinery: key specs, value checks, table checks, TOML reading.

Every table module (lift, base, arms, safety, nav) describes its keys with these specs; the loader
and the SPARK controllers' data file (``base.toml``) read TOML through :func:`read_toml`. Every
problem is reported as ``(key, message)`` with the key's full dotted name and the limit.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from yor_host.core.errors import ConfigError


@dataclass(frozen=True)
class Num:
    """A numeric key: bounds (None = unbounded), open or closed, integer or float."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False
    hi_name: str = ""  # the ceiling the upper bound comes from, named in the message


@dataclass(frozen=True)
class Str:
    """A non-empty string key."""


@dataclass(frozen=True)
class Bool:
    """A true/false key."""


Spec = Num | Str | Bool




def ceil(value: float, name: str) -> Num:
    """A key that may be at most a hard ceiling (yor_host.config.ceilings): config only tightens."""
    return Num(0.0, value, lo_open=True, hi_name=f"the ceiling {name} = {value}")



def pos(hi: float | None = None) -> Num:
    return Num(0.0, hi, lo_open=True)


def nonneg(hi: float | None = None) -> Num:
    return Num(0.0, hi)



def fmt(value: object) -> str:
    return repr(value) if isinstance(value, str) else str(value)


def check_value(key: str, value: object, spec: Spec) -> str | None:
    """The problem with one value, or None."""
    if isinstance(spec, Bool):
        if not isinstance(value, bool):
            return f"{key} must be true or false, got {type(value).__name__} {fmt(value)}"
        return None
    if isinstance(spec, Str):
        if not isinstance(value, str):
            return f"{key} must be a string, got {type(value).__name__} {fmt(value)}"
        if not value.strip():
            return f"{key} must not be empty"
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        return f"{key} must be a number, got {type(value).__name__} {fmt(value)}"
    if spec.integer and not isinstance(value, int):
        return f"{key} must be an integer, got {fmt(value)}"
    if not math.isfinite(value):
        return f"{key} = {fmt(value)} must be finite"
    if spec.lo is not None and (value <= spec.lo if spec.lo_open else value < spec.lo):
        bound = "> " if spec.lo_open else ">= "
        return f"{key} = {fmt(value)} must be {bound}{fmt(spec.lo)}"
    if spec.hi is not None and (value >= spec.hi if spec.hi_open else value > spec.hi):
        if spec.hi_name:
            return f"{key} = {fmt(value)} exceeds {spec.hi_name}"
        bound = "< " if spec.hi_open else "<= "
        return f"{key} = {fmt(value)} must be {bound}{fmt(spec.hi)}"
    return None


def unknown(key: str, known: list[str], what: str = "key") -> str:
    """'unknown key lift.foo (did you mean lift.fooo?)'; `known` holds names without the table."""
    prefix, _, name = key.rpartition(".")
    prefix = f"{prefix}." if prefix else ""
    close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
    hint = f" (did you mean {prefix}{close[0]}?)" if close else ""
    return f"unknown {what} {key}{hint}"



def check_table(
    name: str, body: object, spec: Mapping[str, Spec], problems: list[tuple[str, str]]
) -> dict[str, object] | None:
    """The table's values (floats as float) keyed as in `spec`, or None after adding problems."""
    if body is None:
        problems.append((name, f"missing table [{name}]"))
        return None
    if not isinstance(body, Mapping):
        problems.append((name, f"{name} must be a table, got {type(body).__name__}"))
        return None
    before = len(problems)
    for key in body:
        if key not in spec:
            problems.append((f"{name}.{key}", unknown(f"{name}.{key}", list(spec))))
    for key, key_spec in spec.items():
        full = f"{name}.{key}"
        if key not in body:
            problems.append((full, f"{full} missing"))
            continue
        problem = check_value(full, body[key], key_spec)
        if problem is not None:
            problems.append((full, problem))
    if len(problems) != before:
        return None
    values: dict[str, object] = {}
    for key, key_spec in spec.items():
        value = body[key]
        is_float = isinstance(key_spec, Num) and not key_spec.integer
        values[key] = float(value) if is_float else value
    return values



def read_toml(text: str | None = None, *, path: str | Path | None = None,
              source: str = "<text>") -> dict[str, Any]:
    """TOML from ``text`` or the file at ``path``; ConfigError (naming the file) when it cannot be
    read or parsed."""
    if path is not None:
        source = str(path)
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(
                [("", f"cannot read configuration: {exc.strerror or exc}")], source
            ) from exc
    assert text is not None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([("", f"invalid TOML: {exc}")], source) from exc
