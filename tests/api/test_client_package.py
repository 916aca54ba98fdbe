"""The client installs and runs on a workstation: no MuJoCo, no simulator, no robot package."""

from __future__ import annotations

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CLIENT = REPO / "client"

PROBE = r"""
import importlib.abc, sys
BLOCKED = ("mujoco", "hil_sim", "yor_host", "torch", "lerobot", "mink", "scipy")
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"blocked: {name}")
        return None
sys.meta_path.insert(0, Block())
sys.path.insert(0, sys.argv[1])
import numpy as np
import yor_client, yor_client.client, yor_client.lerobot
from yor_client import messages as m
msg = m.ArmJoints(seq=1, stamp_s=0.0, lease="x", arm="left", q=np.zeros(6))
assert m.decode_request(m.encode(msg)).q.shape == (6,)
robot = yor_client.lerobot.YorRobot(yor_client.client.RobotClient(), subsystems=["lift"])
assert robot.action_features == {"lift.height_m": float}
print(sorted(n for n in sys.modules if n.split(".")[0] in BLOCKED))
"""


def test_the_client_imports_without_mujoco_the_simulator_or_the_robot() -> None:
    r = subprocess.run([sys.executable, "-c", PROBE, str(CLIENT)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


def test_the_client_distribution_depends_on_pyzmq_msgspec_numpy_only() -> None:
    project = tomllib.loads((CLIENT / "pyproject.toml").read_text())["project"]
    names = sorted(d.split(">")[0].split("=")[0] for d in project["dependencies"])
    assert names == ["msgspec", "numpy", "pyzmq"]
    for path in (CLIENT / "yor_client").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            mods = ([a.name for a in node.names] if isinstance(node, ast.Import)
                    else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for mod in mods:
                assert mod.split(".")[0] not in ("yor_host", "hil_sim", "mujoco"), (path, mod)


def test_the_robot_distribution_ships_the_same_package() -> None:
    tool = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert tool["package-dir"]["yor_client"] == "client/yor_client"
    assert "yor_client" in tool["packages"]
