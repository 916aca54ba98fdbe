"""robot.toml's [nav] and the navigation's parameter classes: one set of values, every field."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from yor_host.config import load_config
from yor_host.config import nav as cfgnav
from yor_host.config import nav_params as params
from yor_host.config.nav_params import (
    FusionParams,
    LocalMapParams,
    MappingParams,
    PlannerParams,
    TrackerParams,
)
from yor_host.nav import fusion, mapping, planner, tracker

REPO = Path(__file__).resolve().parents[2]
SHIPPED = REPO / "config" / "robot.toml"
CFG = load_config(SHIPPED)
RAW = tomllib.loads(SHIPPED.read_text(encoding="utf-8"))

CLASSES = {
    "mapping": MappingParams,
    "local_map": LocalMapParams,
    "planner": PlannerParams,
    "tracker": TrackerParams,
    "fusion": FusionParams,
}


def test_the_shipped_file_states_exactly_the_dataclass_defaults() -> None:
    # The defaults in yor_host/config/nav_params.py are the one definition (each with its
    # source); the shipped robot.toml must say the same, so code built with defaults and the
    # robot agree.
    for section, cls in CLASSES.items():
        assert getattr(CFG.nav, section) == cls(), section


@pytest.mark.parametrize("section", list(CLASSES))
def test_every_field_has_exactly_one_key(section: str) -> None:
    cls, spec = cfgnav.NAV_SECTIONS[section]
    assert cls is CLASSES[section]
    fields = [f.name for f in dataclasses.fields(cls)]
    mapped = [field for field, _ in spec.values()]
    assert sorted(mapped) == sorted(fields)  # every field, none twice
    assert set(RAW["nav"][section]) == set(spec)  # the file holds every key of the section


@pytest.mark.parametrize("section", list(CLASSES))
def test_keys_carry_their_unit(section: str) -> None:
    _, spec = cfgnav.NAV_SECTIONS[section]
    unitless = {"outlier_min_neighbors", "floor_percentile", "floor_ema_alpha", "cost_decay_peak",
                "heuristic_weight", "lethal_cost", "cost_scale", "allow_diagonal", "pos_kp",
                "pos_ki", "pos_kd", "yaw_kp", "yaw_ki", "yaw_kd", "ema_alpha", "blend_weight",
                "gate_sigma"}
    suffixes = ("_m", "_hz", "_mps", "_radps", "_rad", "_s", "_per_m", "_per_rad", "_m_s",
                "_rad_s")
    for key in spec:
        assert key in unitless or key.endswith(suffixes), key


def test_the_modules_re_export_the_one_class() -> None:
    assert mapping.MappingParams is params.MappingParams
    assert mapping.LocalMapParams is params.LocalMapParams
    assert mapping.MappingError is params.MappingError
    assert mapping.LETHAL_COST == params.LETHAL_COST
    assert planner.PlannerParams is params.PlannerParams
    assert tracker.TrackerParams is params.TrackerParams
    assert tracker.TrackerError is params.TrackerError
    assert fusion.FusionParams is params.FusionParams


def test_the_planner_searches_the_mappings_grid() -> None:
    assert CFG.nav.planner.resolution_m == CFG.nav.mapping.grid_cell_size
    assert CFG.nav.tracker.v_max_mps <= CFG.base.nav_v_max_mps
    assert CFG.nav.tracker.omega_max_radps <= CFG.base.nav_yaw_rate_max_radps


def test_loading_the_configuration_stays_light() -> None:
    # Every `yor` command loads the configuration: it must not pull in numpy, scipy or filterpy.
    code = ("import sys, yor_host.config as c; c.load_config(); "
            "heavy = {'numpy', 'scipy', 'filterpy'} & set(sys.modules); print(sorted(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60)
    assert out.stdout.strip() == "[]"
