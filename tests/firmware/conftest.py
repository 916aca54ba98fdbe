"""Fixtures shared by the emulated-Pico and flashing tests."""

from pathlib import Path

import pytest


@pytest.fixture
def sim_path(tmp_path: Path) -> Path:
    """A stand-in for hil_sim/mp: only machine.reset(), as the simulated machine defines it."""
    d = tmp_path / "sim"
    d.mkdir()
    (d / "machine.py").write_text("def reset():\n    raise SystemExit(42)\n")
    return d
