"""Tools that write to devices refuse, naming it, while a ``yor supervise`` holds the devices.

The supervisor's single-instance lock is the evidence: a tool probes it (a shared non-blocking
flock, released at once) before it opens any device. Each command runs as a user runs it, in a
subprocess whose default lock path (``$XDG_RUNTIME_DIR``) is a temporary directory; the lock is
held by a real holder process, as ``yor supervise`` holds it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from yor_host.runtime.lock import (
    LOCK_NAME,
    DevicesHeldError,
    SingleInstanceLock,
    refuse_while_supervised,
    supervisor_pid,
)

REPO = Path(__file__).resolve().parents[2]

HOLD = ("import sys, time\n"
        "from yor_host.runtime.lock import SingleInstanceLock\n"
        "with SingleInstanceLock(sys.argv[1]):\n"
        "    print('held', flush=True)\n"
        "    time.sleep(60)\n")


@pytest.fixture
def held(tmp_path: Path) -> Iterator[tuple[Path, int]]:
    """A process holding the lock at the default path of ``XDG_RUNTIME_DIR=tmp_path``."""
    lock = tmp_path / LOCK_NAME
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(lock)], stdout=subprocess.PIPE,
                            text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
        yield lock, proc.pid
    finally:
        proc.kill()
        proc.wait(timeout=5)


def _yor(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, XDG_RUNTIME_DIR=str(tmp_path))
    return subprocess.run([sys.executable, "-m", "yor_host.cli", *args], capture_output=True,
                          text=True, timeout=60, cwd=REPO, env=env)


def test_the_probe_finds_the_holder_and_nothing_once_it_is_gone(held: tuple[Path, int]) -> None:
    lock, pid = held
    assert supervisor_pid(lock) == pid
    with pytest.raises(DevicesHeldError, match=rf"yor lift home refused: .*PID {pid}"):
        refuse_while_supervised("yor lift home", lock)
    # Probing never takes the lock away from a supervisor: the holder still has it.
    with pytest.raises(Exception, match="another yor supervise is running"):
        SingleInstanceLock(lock).acquire()


def test_no_supervisor_no_refusal(tmp_path: Path) -> None:
    lock = tmp_path / LOCK_NAME
    assert supervisor_pid(lock) is None  # no file at all
    with SingleInstanceLock(lock):
        pass
    assert supervisor_pid(lock) is None  # a file left by a supervisor that has exited
    refuse_while_supervised("yor lift home", lock)


@pytest.mark.parametrize("argv", [
    ("lift", "home", "--port", "/dev/yor-no-such-port", "--json"),
    ("swerve", "configure", "--bus", "virtual:yor-refuse-test", "--json"),
    ("arms", "park", "--left-bus", "virtual:l", "--right-bus", "virtual:r", "--json"),
    ("firmware", "flash", "lift", "--port", "/dev/yor-no-such-port", "--json"),
])
def test_device_tools_refuse_naming_the_running_supervisor(
        tmp_path: Path, held: tuple[Path, int], argv: tuple[str, ...]) -> None:
    _, pid = held
    r = _yor(tmp_path, *argv)
    assert r.returncode == 1, r.stderr
    obj = json.loads(r.stdout)
    assert not obj["ok"]
    assert f"PID {pid}" in obj["error"] and "holds the devices" in obj["error"]
    assert "Traceback" not in r.stderr


def test_without_a_supervisor_the_tool_runs_into_the_device_instead(tmp_path: Path) -> None:
    r = _yor(tmp_path, "lift", "home", "--port", "/dev/yor-no-such-port", "--json")
    assert r.returncode == 1
    obj = json.loads(r.stdout)
    assert "holds the devices" not in obj["error"] and "yor-no-such-port" in obj["error"]
