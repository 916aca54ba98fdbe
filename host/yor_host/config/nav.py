"""The ``[nav]`` table: one sub-table per navigation module, built into that module's parameter
class (:mod:`yor_host.config.nav_params`, where each default and its source is defined once)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Final

from yor_host.config import ceilings
from yor_host.config.base import BaseConfig
from yor_host.config.nav_params import (
    LETHAL_COST,
    FusionParams,
    GridParams,
    LocalMapParams,
    MappingParams,
    NavigatorParams,
    PlannerParams,
    TrackerParams,
)
from yor_host.config.safety import SafetyConfig
from yor_host.config.schema import (
    Bool,
    Num,
    Spec,
    ceil,
    check_table,
    check_value,
    nonneg,
    pos,
    unknown,
)

NavSpec = Mapping[str, tuple[str, Spec]]

_NAV_MAPPING_SPEC: Final[NavSpec] = {
    "voxel_size_m": ("voxel_size", pos(0.5)),
    "outlier_radius_m": ("outlier_radius", pos(2.0)),
    "outlier_min_neighbors": ("outlier_min_neighbors", Num(0, 100, integer=True)),
    "update_rate_hz": ("update_rate_hz", pos(100.0)),
    "floor_percentile": ("floor_percentile", Num(0.0, 100.0)),
    "floor_band_m": ("floor_band", nonneg(1.0)),
    "floor_ema_alpha": ("floor_ema_alpha", Num(0.0, 1.0, hi_open=True)),
    "grid_cell_size_m": ("grid_cell_size", pos(1.0)),
    "grid_floor_band_m": ("grid_floor_band", nonneg(1.0)),
    "grid_max_height_m": ("grid_max_height", pos(10.0)),
    "inflation_radius_m": ("inflation_radius", pos(5.0)),
    "cost_scaling_factor_per_m": ("cost_scaling_factor", nonneg(100.0)),
    "cost_decay_radius_m": ("cost_decay_radius", pos(10.0)),
    "cost_decay_peak": ("cost_decay_peak", Num(0.0, LETHAL_COST, lo_open=True, hi_open=True)),
}

_NAV_LOCAL_MAP_SPEC: Final[NavSpec] = {
    "rate_hz": ("rate_hz", pos(100.0)),
    "blend_weight": ("blend_weight", Num(0.0, 1.0, lo_open=True)),
    "voxel_size_m": ("voxel_size_m", pos(0.5)),
    "max_range_m": ("max_range_m", pos(20.0)),
}

_NAV_PLANNER_SPEC: Final[NavSpec] = {
    "resolution_m": ("resolution_m", pos(1.0)),
    "heuristic_weight": ("heuristic_weight", Num(1.0, 10.0)),
    "lethal_cost": ("lethal_cost", Num(0.0, LETHAL_COST, lo_open=True,
                                        hi_name=f"the cost map's LETHAL_COST = {LETHAL_COST}")),
    "cost_scale": ("cost_scale", nonneg(1000.0)),
    "allow_diagonal": ("allow_diagonal", Bool()),
    "waypoint_spacing_m": ("waypoint_spacing_m", pos(2.0)),
}

_NAV_TRACKER_SPEC: Final[NavSpec] = {
    "lookahead_min_m": ("lookahead_min_m", pos(5.0)),
    "lookahead_max_m": ("lookahead_max_m", pos(5.0)),
    **{k: (k, nonneg(100.0))
       for k in ("pos_kp", "pos_ki", "pos_kd", "yaw_kp", "yaw_ki", "yaw_kd")},
    "rate_hz": ("rate_hz", pos(1000.0)),
    "pos_tolerance_m": ("pos_tolerance_m", pos(0.5)),
    "yaw_tolerance_rad": ("yaw_tolerance_rad", pos(1.0)),
    "v_max_mps": ("v_max_mps", ceil(ceilings.NAV_TRANSLATION_MAX_MPS, "NAV_TRANSLATION_MAX_MPS")),
    "omega_max_radps": ("omega_max_radps", ceil(ceilings.NAV_YAW_RATE_MAX_RADPS,
                                                 "NAV_YAW_RATE_MAX_RADPS")),
    "ema_alpha": ("ema_alpha", Num(0.0, 1.0, hi_open=True)),
    "slowdown_radius_m": ("slowdown_radius_m", pos(5.0)),
    "pos_integral_limit_m_s": ("pos_integral_limit", nonneg(10.0)),
    "yaw_integral_limit_rad_s": ("yaw_integral_limit", nonneg(10.0)),
    "dock_pos_tolerance_m": ("dock_pos_tolerance_m", pos(0.5)),
    "dock_yaw_tolerance_rad": ("dock_yaw_tolerance_rad", pos(1.0)),
}

_NAV_FUSION_SPEC: Final[NavSpec] = {
    "odom_sigma_xy_per_m": ("odom_sigma_xy_per_m", nonneg(1.0)),
    "odom_sigma_theta_per_rad": ("odom_sigma_theta_per_rad", nonneg(1.0)),
    "odom_sigma_floor_xy_m": ("odom_sigma_floor_xy_m", pos(0.1)),
    "odom_sigma_floor_theta_rad": ("odom_sigma_floor_theta_rad", pos(0.1)),
    "slam_sigma_xy_m": ("slam_sigma_xy_m", pos(1.0)),
    "slam_sigma_theta_rad": ("slam_sigma_theta_rad", pos(1.0)),
    "history_s": ("history_s", pos(5.0)),
    "gate_sigma": ("gate_sigma", pos(100.0)),
}

_NAV_NAVIGATOR_SPEC: Final[NavSpec] = {
    "arrive_radius_m": ("arrive_radius_m", pos(0.5)),
    "map_timeout_s": ("map_timeout_s", pos(5.0)),
    "pose_timeout_s": ("pose_timeout_s", pos(1.0)),
    "max_dt_s": ("max_dt_s", pos(1.0)),
    "dock_settle_m": ("dock_settle_m", pos(0.1)),
    "dock_settle_rad": ("dock_settle_rad", pos(0.5)),
    "dock_settle_timeout_s": ("dock_settle_timeout_s", pos(60.0)),
}

#: [nav]'s own keys (beside its sub-tables): NavConfig fields of the same name.
NAV_KEYS_SPEC: Final[dict[str, Spec]] = {
    "mapping_process": Bool(),
}
#: The key of [nav]'s own keys in check_nav's sections.
NAV_OWN: Final[str] = ""

#: [nav.grid]: not among NAV_SECTIONS (its origin may be negative; every NAV_SECTIONS number is
#: non-negative), checked and built beside them. Keys are GridParams' fields.
GRID_SPEC: Final[dict[str, Spec]] = {
    "origin_x_m": Num(-1000.0, 1000.0),
    "origin_y_m": Num(-1000.0, 1000.0),
    "size_x_m": pos(200.0),
    "size_y_m": pos(200.0),
}
#: The most cells the grid may have (ours: 2000 x 2000; each map layer is one float per cell).
GRID_MAX_CELLS: Final[int] = 4_000_000

# sub-table -> (parameter class, spec), in the file's order.
NAV_SECTIONS: Final[dict[str, tuple[type[Any], NavSpec]]] = {
    "mapping": (MappingParams, _NAV_MAPPING_SPEC),
    "local_map": (LocalMapParams, _NAV_LOCAL_MAP_SPEC),
    "planner": (PlannerParams, _NAV_PLANNER_SPEC),
    "tracker": (TrackerParams, _NAV_TRACKER_SPEC),
    "fusion": (FusionParams, _NAV_FUSION_SPEC),
    "navigator": (NavigatorParams, _NAV_NAVIGATOR_SPEC),
}


@dataclass(frozen=True)
class NavConfig:
    """The `[nav]` table: the navigation modules' parameters, as the modules' own classes."""

    mapping: MappingParams
    local_map: LocalMapParams
    planner: PlannerParams
    tracker: TrackerParams
    fusion: FusionParams
    navigator: NavigatorParams
    grid: GridParams = field(default_factory=GridParams)
    #: Mapping and the live cost map in a worker process (yor_host.runtime.mapper), else threads.
    mapping_process: bool = True




def check_nav(
    body: object, problems: list[tuple[str, str]]
) -> dict[str, dict[str, object]] | None:
    """[nav]'s sub-tables checked key by key: section -> {key: value}, or None."""
    if body is None:
        problems.append(("nav", "missing table [nav]"))
        return None
    if not isinstance(body, Mapping):
        problems.append(("nav", f"nav must be a table, got {type(body).__name__}"))
        return None
    before = len(problems)
    for name in body:
        if name not in NAV_SECTIONS and name != "grid" and name not in NAV_KEYS_SPEC:
            problems.append((f"nav.{name}", unknown(f"nav.{name}", [*NAV_SECTIONS, "grid",
                                                                    *NAV_KEYS_SPEC], "table")))
    own: dict[str, object] = {}
    for key, key_spec in NAV_KEYS_SPEC.items():
        if key not in body:
            problems.append((f"nav.{key}", f"nav.{key} missing"))
        elif (problem := check_value(f"nav.{key}", body[key], key_spec)) is not None:
            problems.append((f"nav.{key}", problem))
        else:
            own[key] = body[key]
    sections: dict[str, dict[str, object]] = {}
    for name, (_, spec) in NAV_SECTIONS.items():
        flat = {key: key_spec for key, (_, key_spec) in spec.items()}
        values = check_table(f"nav.{name}", body.get(name), flat, problems)
        if values is not None:
            sections[name] = values
    grid = check_table("nav.grid", body.get("grid"), GRID_SPEC, problems)
    if grid is not None:
        sections["grid"] = grid
    sections[NAV_OWN] = own
    return sections if len(problems) == before else None


def nav_params(sections: Mapping[str, Mapping[str, object]],
                problems: list[tuple[str, str]]) -> NavConfig | None:
    """Build the modules' parameter classes (their own checks are a backstop: the specs and
    cross-checks here catch the same problems first, with the key's name)."""
    built: dict[str, object] = {}
    for name, (cls, spec) in NAV_SECTIONS.items():
        kwargs = {field: sections[name][key] for key, (field, _) in spec.items()}
        try:
            built[name] = cls(**kwargs)
        except ValueError as exc:
            problems.append((f"nav.{name}", f"nav.{name}: {exc}"))
    try:
        built["grid"] = GridParams(**sections["grid"])  # type: ignore[arg-type]
    except ValueError as exc:
        problems.append(("nav.grid", f"nav.grid: {exc}"))
    if problems:
        return None
    return NavConfig(**built, **sections[NAV_OWN])  # type: ignore[arg-type]



def cross_checks_nav(n: Mapping[str, Mapping[str, Any]], base: BaseConfig,
                      safety: SafetyConfig) -> list[tuple[str, str]]:
    """Relations within [nav] and with [base] / [safety]."""
    p: list[tuple[str, str]] = []
    m, lm, pl, tr = n["mapping"], n["local_map"], n["planner"], n["tracker"]

    def need(ok: bool, key: str, message: str) -> None:
        if not ok:
            p.append((f"nav.{key}", f"nav.{key} = {_value_of(n, key)} {message}"))

    need(m["grid_max_height_m"] > m["grid_floor_band_m"], "mapping.grid_max_height_m",
         f"must exceed nav.mapping.grid_floor_band_m = {m['grid_floor_band_m']}")
    need(m["cost_decay_radius_m"] >= m["inflation_radius_m"], "mapping.cost_decay_radius_m",
         f"must be at least nav.mapping.inflation_radius_m = {m['inflation_radius_m']}")
    need(m["voxel_size_m"] <= m["grid_cell_size_m"], "mapping.voxel_size_m",
         f"must not exceed nav.mapping.grid_cell_size_m = {m['grid_cell_size_m']}")
    need(lm["voxel_size_m"] <= m["grid_cell_size_m"], "local_map.voxel_size_m",
         f"must not exceed nav.mapping.grid_cell_size_m = {m['grid_cell_size_m']} "
         f"(a coarser cloud misplaces obstacles on the grid)")
    need(math.isclose(pl["resolution_m"], m["grid_cell_size_m"], rel_tol=1e-9),
         "planner.resolution_m",
         f"must equal nav.mapping.grid_cell_size_m = {m['grid_cell_size_m']} "
         f"(the planner searches the mapping's grid)")
    need(pl["waypoint_spacing_m"] >= pl["resolution_m"], "planner.waypoint_spacing_m",
         f"must be at least nav.planner.resolution_m = {pl['resolution_m']}")
    need(tr["lookahead_min_m"] <= tr["lookahead_max_m"], "tracker.lookahead_min_m",
         f"must not exceed nav.tracker.lookahead_max_m = {tr['lookahead_max_m']}")
    need(tr["v_max_mps"] <= base.nav_v_max_mps, "tracker.v_max_mps",
         f"exceeds base.nav_v_max_mps = {base.nav_v_max_mps} (the supervisor's navigator cap)")
    need(tr["omega_max_radps"] <= base.nav_yaw_rate_max_radps, "tracker.omega_max_radps",
         f"exceeds base.nav_yaw_rate_max_radps = {base.nav_yaw_rate_max_radps} "
         f"(the supervisor's navigator cap)")
    need(tr["rate_hz"] * base.control_period_s <= 1.0 + 1e-9, "tracker.rate_hz",
         f"exceeds the base's control rate (1 / base.control_period_s = "
         f"{1.0 / base.control_period_s:g} Hz)")
    need(2.0 / tr["rate_hz"] <= safety.navigation_timeout_s + 1e-9, "tracker.rate_hz",
         f"is too slow: two periods ({2.0 / tr['rate_hz']:g} s) must fit in "
         f"safety.navigation_timeout_s = {safety.navigation_timeout_s}")
    p.extend(_grid_checks(n["grid"], m["grid_cell_size_m"]))
    return p


def _grid_checks(g: Mapping[str, Any], cell_m: float) -> list[tuple[str, str]]:
    """[nav.grid]: whole cells of nav.mapping.grid_cell_size_m, at most GRID_MAX_CELLS."""
    p: list[tuple[str, str]] = []
    for key in ("size_x_m", "size_y_m"):
        cells = g[key] / cell_m
        if abs(cells - round(cells)) > 1e-6 * max(1.0, cells) or round(cells) < 1:
            p.append((f"nav.grid.{key}", f"nav.grid.{key} = {g[key]} must be a whole number of "
                                         f"cells of nav.mapping.grid_cell_size_m = {cell_m}"))
    if not p:
        total = round(g["size_x_m"] / cell_m) * round(g["size_y_m"] / cell_m)
        if total > GRID_MAX_CELLS:
            p.append(("nav.grid.size_x_m", f"nav.grid.size_x_m x size_y_m = {total} cells of "
                                           f"{cell_m} m: above the limit of {GRID_MAX_CELLS} "
                                           "cells (a larger cell or a smaller grid)"))
    return p


def _value_of(n: Mapping[str, Mapping[str, Any]], dotted: str) -> object:
    section, _, key = dotted.partition(".")
    return n[section][key]

