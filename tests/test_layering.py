"""The layering rule (docs/architecture.md): no import runs up the layers.

`scripts/import_graph.py` reads every module's imports with ast; this test runs it on the tree and
checks the checker itself on made-up edges, so a broken checker cannot pass silently.
"""

from __future__ import annotations

import functools
import importlib.util
import subprocess
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

REPO = Path(__file__).resolve().parent.parent
SCRIPT = REPO / "scripts" / "import_graph.py"


@functools.cache
def _graph() -> ModuleType:
    spec = importlib.util.spec_from_file_location("import_graph", SCRIPT)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["import_graph"] = mod
    spec.loader.exec_module(mod)
    return mod


@functools.cache
def _edges() -> tuple[Any, ...]:
    """The tree's import edges, read once for the module's tests (a few seconds of ast)."""
    return tuple(_graph().edges())


def test_no_import_runs_up_the_layers() -> None:
    g = _graph()
    bad = g.upward(list(_edges()))
    assert bad == [], "\n".join(f"{e.path}:{e.line}: {e.source} -> {e.target}: {why}"
                                for e, why in bad)


def test_every_host_module_has_a_layer() -> None:
    g = _graph()
    for path in (REPO / "host" / "yor_host").rglob("*.py"):
        mod = g.module_name("yor_host", REPO / "host" / "yor_host", path)
        assert g.layer_of(mod) is not None, mod


def test_the_host_never_imports_the_simulator_and_the_firmware_never_imports_the_host() -> None:
    for e in _edges():
        if e.source.startswith("yor_host"):
            assert not e.target.startswith("hil_sim"), e
        if e.source.startswith("yor_lift_fw"):
            assert not e.target.startswith("yor_host"), e


def test_the_checker_flags_upward_and_sibling_imports() -> None:
    g = _graph()
    edge = g.Edge
    made_up = [
        edge("yor_host.hal.swerve", "yor_host.nav.planner", 1, "x.py"),  # up
        edge("yor_host.config.lift", "yor_host.safety.lift", 2, "x.py"),  # up
        edge("yor_host.arm.ik", "yor_host.nav.planner", 3, "x.py"),  # sibling
        edge("yor_host.core.errors", "hil_sim.pico", 4, "x.py"),  # into the simulator
        edge("yor_host.safety.base", "yor_host.hal.swerve", 5, "x.py"),  # down: fine
        edge("yor_host.nav.stack", "yor_host.nav.mapping", 6, "x.py"),  # own package: fine
        edge("hil_sim.pico", "yor_host.cli", 7, "x.py"),  # the simulator on top: fine
    ]
    flagged = [e.line for e, _ in g.upward(made_up)]
    assert flagged == [1, 2, 3, 4]


def test_the_command_prints_the_graph_and_exits_zero() -> None:
    out = subprocess.run([sys.executable, str(SCRIPT)], capture_output=True, text=True,
                         check=False, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "0 upward imports" in out.stdout
    assert "hal            -> core" in out.stdout
