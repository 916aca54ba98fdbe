"""Loading the robot's configuration: ``robot.toml`` found, parsed, validated and converted to SI.

The file is found by :func:`default_config_path`: ``$YOR_CONFIG`` if set, else ``robot.toml`` in the
robot's configuration directory (``$YOR_CONFIG_DIR`` or ``~/.config/yor``), else the copy shipped
with the package (``yor_host/data/robot.toml``, in a checkout the repository's
``config/robot.toml``). Every problem names its key; nothing half-valid is returned.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from yor_host.config.api import API_SPEC, ApiConfig, cross_checks_api
from yor_host.config.arms import ARMS_SPEC, ArmsConfig
from yor_host.config.base import BASE_SPEC, BaseConfig, cross_checks_base
from yor_host.config.camera import CAMERA_SPEC, CameraConfig, cross_checks_camera
from yor_host.config.lift import LIFT_SPEC, LiftConfig, cross_checks_lift
from yor_host.config.nav import (
    NAV_KEYS_SPEC,
    NAV_SECTIONS,
    NavConfig,
    check_nav,
    cross_checks_nav,
    nav_params,
)
from yor_host.config.safety import SAFETY_SPEC, SafetyConfig, cross_checks_safety
from yor_host.config.schema import Spec, check_table, read_toml, unknown
from yor_host.core import resources
from yor_host.core.errors import ConfigError

ENV_VAR: Final[str] = "YOR_CONFIG"
CONFIG_NAME: Final[str] = "robot.toml"


@dataclass(frozen=True)
class RobotConfig:
    """The whole robot's configuration; one attribute per TOML table."""

    lift: LiftConfig
    safety: SafetyConfig
    base: BaseConfig
    arms: ArmsConfig
    nav: NavConfig
    api: ApiConfig
    camera: CameraConfig
    source: str = "<text>"


# Flat tables: name -> (dataclass, key spec). [nav] has sub-tables (NAV_SECTIONS).
TABLES: Final[dict[str, tuple[type[Any], Mapping[str, Spec]]]] = {
    "lift": (LiftConfig, LIFT_SPEC),
    "safety": (SafetyConfig, SAFETY_SPEC),
    "base": (BaseConfig, BASE_SPEC),
    "arms": (ArmsConfig, ARMS_SPEC),
    "api": (ApiConfig, API_SPEC),
    "camera": (CameraConfig, CAMERA_SPEC),
}
TABLE_NAMES: Final[tuple[str, ...]] = (*TABLES, "nav")


def _build(raw: Mapping[str, object], source: str) -> RobotConfig:
    problems: list[tuple[str, str]] = []
    tables: dict[str, Any] = {}
    for name in raw:
        if name not in TABLE_NAMES:
            problems.append((name, unknown(name, list(TABLE_NAMES), "table")))
    for table, (cls, spec) in TABLES.items():
        values = check_table(table, raw.get(table), spec, problems)
        if values is not None:
            tables[table] = cls(**values)
    nav_sections = check_nav(raw.get("nav"), problems)
    nav: NavConfig | None = None
    if not problems:
        assert nav_sections is not None
        problems.extend(cross_checks_lift(tables["lift"]))
        problems.extend(cross_checks_safety(tables["safety"], tables["lift"]))
        problems.extend(cross_checks_base(tables["base"]))
        problems.extend(cross_checks_api(tables["api"]))
        problems.extend(cross_checks_camera(tables["camera"], tables["api"]))
        problems.extend(cross_checks_nav(nav_sections, tables["base"], tables["safety"]))
        if not problems:
            nav = nav_params(nav_sections, problems)
    if problems:
        raise ConfigError(problems, source)
    assert nav is not None
    return RobotConfig(lift=tables["lift"], safety=tables["safety"], base=tables["base"],
                       arms=tables["arms"], nav=nav, api=tables["api"],
                       camera=tables["camera"], source=source)



def default_config_path() -> Path:
    """$YOR_CONFIG if set; else robot.toml in the robot's configuration directory; else the
    packaged copy (in a source checkout, the repository's config/robot.toml)."""
    return resources.config_file(CONFIG_NAME, package="yor_host", relpath="data/robot.toml",
                                 env=ENV_VAR)


def load_config_text(text: str, source: str = "<text>") -> RobotConfig:
    """Parse and validate TOML text."""
    return _build(read_toml(text, source=source), source)


def load_config(path: str | Path | None = None) -> RobotConfig:
    """Load and validate a configuration file (default: `default_config_path()`)."""
    file = Path(path) if path is not None else default_config_path()
    return _build(read_toml(path=file), str(file))


def to_dict(cfg: RobotConfig) -> dict[str, dict[str, Any]]:
    """The configuration as TOML-shaped data (tables of keys as in the file; [nav] nested)."""
    out: dict[str, dict[str, Any]] = {
        table: dataclasses.asdict(getattr(cfg, table)) for table in TABLES
    }
    out["nav"] = {
        name: {key: getattr(getattr(cfg.nav, name), field) for key, (field, _) in spec.items()}
        for name, (_, spec) in NAV_SECTIONS.items()
    }
    out["nav"]["grid"] = dataclasses.asdict(cfg.nav.grid)  # [nav.grid]: keys are its fields
    out["nav"].update({key: getattr(cfg.nav, key) for key in NAV_KEYS_SPEC})  # [nav]'s own
    return out


def with_overrides(cfg: RobotConfig, overrides: Mapping[str, object]) -> RobotConfig:
    """A validated copy with dotted keys replaced, e.g. ``{"lift.kp_pos_per_s": 3.0}`` or
    ``{"nav.tracker.v_max_mps": 0.3}``."""
    raw = to_dict(cfg)
    problems: list[tuple[str, str]] = []
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        if parts[0] not in raw:
            problems.append((dotted, unknown(parts[0], list(TABLE_NAMES), "table")))
            continue
        if len(parts) < 2 or not parts[-1]:
            problems.append((dotted, f"override {dotted!r} names no key (use table.key)"))
            continue
        node: dict[str, Any] = raw[parts[0]]
        for i, part in enumerate(parts[1:-1], start=1):
            child = node.get(part)
            if not isinstance(child, dict):
                name = ".".join(parts[:i + 1])
                known = [k for k, v in node.items() if isinstance(v, dict)]
                problems.append((dotted, unknown(name, known, "table")))
                break
            node = child
        else:
            node[parts[-1]] = value  # unknown keys and bad values are reported by _build
    if problems:
        raise ConfigError(problems, cfg.source)
    return _build(raw, cfg.source)
