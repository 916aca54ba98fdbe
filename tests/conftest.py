"""Shared pytest setup: hypothesis profiles, and the source tree on sys.path when not installed."""

import os
import sys
import tempfile
from pathlib import Path

import background
import pytest
from hypothesis import settings

REPO = Path(__file__).resolve().parent.parent

# "ci" replays the same examples on every run (derandomized) and prints the blob needed to
# reproduce a failure; "dev" keeps hypothesis' random exploration. CI sets the CI variable.
# The robot's configuration directory (~/.config/yor) overrides shipped files: the suite runs
# against an empty one, so a developer's own robot.toml never changes what the tests see.
os.environ.setdefault("YOR_CONFIG_DIR", tempfile.mkdtemp(prefix="yor-test-config-"))
# The runtime directory holds `yor supervise`'s single-instance lock and `yor sim`'s endpoints
# file: a private one, so a simulator or a runtime running on this machine (or another test
# run) is neither seen nor disturbed by the suite.
os.environ["XDG_RUNTIME_DIR"] = tempfile.mkdtemp(prefix="yor-test-run-")
os.environ.pop("YOR_SIM_ENDPOINTS", None)
# The state directory keeps `yor supervise`'s e-stop latch across restarts: a fresh one per test
# (below), so a test that ends latched never starts another test's runtime latched.
os.environ["YOR_STATE_DIR"] = tempfile.mkdtemp(prefix="yor-test-state-")

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")

try:
    import yor_host  # noqa: F401  (installed, e.g. pip install -e .)
except ImportError:  # plain source checkout
    sys.path.insert(0, str(REPO / "host"))


@pytest.fixture(autouse=True)
def _private_state_dir(tmp_path_factory: pytest.TempPathFactory,
                       monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("YOR_STATE_DIR", str(tmp_path_factory.mktemp("state")))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The per-test timeout (pyproject's ``timeout``) is for the default suite; a ``slow`` run
    (a soak, the ten-loop tally, the three-process demo) gets an hour unless it names its own."""
    for item in items:
        if item.get_closest_marker("slow") and not item.get_closest_marker("timeout"):
            item.add_marker(pytest.mark.timeout(3600))


def pytest_collection_finish(session: pytest.Session) -> None:
    """Start the lock-step simulations that selected test modules declared (tests/background.py)
    on the worker, in the order their tests run (not for --collect-only)."""
    if session.config.option.collectonly:
        return
    background.start(item.module.__name__ for item in session.items
                     if getattr(item, "module", None) is not None)


def pytest_sessionfinish(session: pytest.Session) -> None:
    background.stop()
