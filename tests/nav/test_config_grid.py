"""[nav.grid]: the navigation's grid in the configuration, its checks (each naming the key), the
NavSetup that ``yor supervise`` builds from it, and a supervise run whose navigation is idle."""

from __future__ import annotations

import dataclasses
import re
import tomllib
from pathlib import Path
from typing import Any

import pytest

from yor_host.config import load_config, load_config_text
from yor_host.config.loader import to_dict, with_overrides
from yor_host.config.nav import GRID_MAX_CELLS, GRID_SPEC
from yor_host.config.nav_params import GridParams
from yor_host.core.errors import ConfigError
from yor_host.runtime.endpoints import Endpoints
from yor_host.runtime.robot import NavSetup, RobotRuntime

REPO = Path(__file__).resolve().parents[2]
SHIPPED = REPO / "config" / "robot.toml"
TEXT = SHIPPED.read_text(encoding="utf-8")
CFG = load_config(SHIPPED)


def _error(overrides: dict[str, object]) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        with_overrides(CFG, overrides)
    return info.value


def test_the_shipped_grid_is_the_default_and_covers_the_simulators_room() -> None:
    assert CFG.nav.grid == GridParams()
    raw = tomllib.loads(TEXT)["nav"]["grid"]
    assert set(raw) == set(GRID_SPEC) == {f.name for f in dataclasses.fields(GridParams)}
    setup = NavSetup.from_config(CFG)
    g = setup.geometry
    assert (g.origin_x_m, g.origin_y_m, g.resolution_m) == (-3.2, -3.2, 0.05)
    assert setup.shape == (128, 128)
    assert (setup.initial.x, setup.initial.y, setup.initial.theta) == (0.0, 0.0, 0.0)
    # The navigation demos' grid (sim/hil_sim/nav_demo.py): the same room, the same cells.
    demo = (REPO / "sim" / "hil_sim" / "nav_demo.py").read_text(encoding="utf-8")
    assert re.search(r"GRID = GridGeometry\(origin_x_m=-3\.2, origin_y_m=-3\.2, "
                     r"resolution_m=0\.05\)", demo)
    assert "GRID_SHAPE = (128, 128)" in demo


def test_a_grid_from_overrides_and_its_shape() -> None:
    cfg = with_overrides(CFG, {"nav.grid.origin_x_m": -1.0, "nav.grid.size_x_m": 2.0,
                               "nav.grid.size_y_m": 3.5})
    setup = NavSetup.from_config(cfg)
    assert setup.shape == (70, 40)  # rows along y, columns along x
    assert setup.geometry.origin_x_m == -1.0
    assert to_dict(cfg)["nav"]["grid"]["size_y_m"] == 3.5
    assert with_overrides(cfg, {}) == cfg


@pytest.mark.parametrize(("overrides", "key", "text"), [
    ({"nav.grid.size_x_m": 6.43}, "nav.grid.size_x_m", "whole number of cells"),
    ({"nav.grid.size_y_m": 0.0}, "nav.grid.size_y_m", "must be >"),
    ({"nav.grid.size_y_m": -1.0}, "nav.grid.size_y_m", "must be >"),
    ({"nav.grid.size_x_m": 250.0}, "nav.grid.size_x_m", "200"),
    ({"nav.grid.origin_x_m": float("nan")}, "nav.grid.origin_x_m", "finite"),
    ({"nav.grid.origin_y_m": 1e6}, "nav.grid.origin_y_m", "1000"),
    ({"nav.grid.origin_y_m": "left"}, "nav.grid.origin_y_m", "must be a number"),
    ({"nav.grid.size_x_m": 150.0, "nav.grid.size_y_m": 150.0}, "nav.grid.size_x_m",
     f"limit of {GRID_MAX_CELLS} cells"),
    ({"nav.mapping.grid_cell_size_m": 0.07, "nav.planner.resolution_m": 0.07,
      "nav.local_map.voxel_size_m": 0.05}, "nav.grid.size_x_m", "0.07"),
])
def test_bad_grids_are_refused_naming_the_key(overrides: dict[str, Any], key: str,
                                              text: str) -> None:
    e = _error(overrides)
    assert e.key == key, str(e)
    assert text in str(e)


def test_a_missing_or_misspelt_grid_is_named() -> None:
    start = TEXT.index("[nav.grid]\n")
    with pytest.raises(ConfigError, match=r"missing table \[nav.grid\]") as info:
        load_config_text(TEXT[:start])
    assert info.value.key == "nav.grid"
    with pytest.raises(ConfigError, match=r"nav.grid.origin_x_m missing"):
        load_config_text(TEXT.replace("origin_x_m = -3.2\n", ""))
    e = _error({"nav.grid.origin_x": -3.2})
    assert e.key == "nav.grid.origin_x" and "did you mean nav.grid.origin_x_m" in str(e)


def test_supervise_runs_navigation_from_the_config_and_its_state_is_idle(
        tmp_path: Path) -> None:
    from yor_host.api.runtime_link import measured_of
    from yor_host.supervise import run_supervise

    seen: dict[str, Any] = {}

    def on_start(rt: RobotRuntime) -> None:
        seen["nav"] = rt.state()["nav"]
        seen["loops"] = [loop.name for loop in rt.loops]
        seen["status"] = measured_of(rt).nav
        seen["shape"] = rt.nav_stack.shape

    # No devices (every endpoint absent): only the navigation's loops run.
    result = run_supervise(CFG, lock_path=tmp_path / "l.lock", max_run_s=0.3,
                           endpoints=Endpoints(None, None, {}, None), on_start=on_start,
                           serve_api=False)
    assert result.ok, result.reason
    assert seen["nav"]["configured"] and seen["nav"]["phase"] == "idle"
    # Mapping in its worker process ([nav] mapping_process = true, as shipped): no mapping loop.
    assert {"nav", "costmap"} <= set(seen["loops"]) and "mapping" not in seen["loops"]
    assert seen["nav"]["mapper"] == "running"
    assert seen["status"].status == "idle"  # what `yor state` shows: idle, not unavailable
    assert seen["shape"] == (128, 128)
