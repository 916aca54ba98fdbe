"""The simulator's scene: YOR's room with the robot attached, built with MuJoCo's ``MjSpec``.

The robot's MJCF is package data of the host (``yor_host/data/models/yor.xml``, found with
:func:`yor_host.arm.model.default_model_path`): base, lift, shoulder plate, both PiPERs,
grippers, park rests, the head-camera site; the same file the host's ``YorModel`` compiles for
g(q), end-effector poses and the self-collision check. Everything else is the simulator's, in
``hil_sim/models/`` (provenance in README.md there):

- ``room.xml``: floor, four walls, the light, the table; the physics options (time step,
  integrator) and the visual settings of the world.
- ``box.xml``: the loose open-top cardboard box on the table.

:func:`scene_spec` parses the room, attaches the robot and then the box, each with an empty
prefix, so every body, geom, joint, site, actuator and keyframe keeps the name it has in its own
file (``base``, ``lift``, ``left_joint1``, ``left_ee``, ``box``, ``table_top``, keyframe
``home``...), and the order is the robot first, the box last (qpos: base x, y, yaw, lift, left
J1..J6, gripper, right J1..J6, gripper, then the box's freejoint). Attached elements keep their
own file's defaults; contact exclusions, actuators and the keyframe come with the robot (the
keyframe's box entries are the box's initial pose). :func:`compile_scene` compiles a scene spec
(the callers that add to it, e.g. the navigation world's obstacles and walker, compile with it);
:func:`build_scene` is both at once.

MuJoCo warns that a spec attached with an empty prefix "may prevent the model from being saved
correctly" (``MjSpec.to_xml``): the scenes are built in memory and never saved, so that one
warning is swallowed here (its C-level copy would otherwise be printed and appended to
``MUJOCO_LOG.TXT`` in the working directory); any other MuJoCo warning during the build is
re-raised as a Python ``RuntimeWarning``. The warning hook is process-wide while a spec is being
attached: build scenes before starting threads that run MuJoCo.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Final

import mujoco

from yor_host.arm.model import default_model_path
from yor_host.core.resources import package_path

PACKAGE: Final[str] = "hil_sim"
ROOM_RELPATH: Final[str] = "models/room.xml"
OBJECT_RELPATHS: Final[tuple[str, ...]] = ("models/box.xml",)
_EMPTY_PREFIX_WARNING: Final[str] = "Attaching a spec with an empty prefix"


def room_path() -> Path:
    """The room's MJCF (package data of hil_sim)."""
    return package_path(PACKAGE, ROOM_RELPATH)


def object_paths() -> tuple[Path, ...]:
    """The MJCFs of the scene's loose objects, in the order they are attached."""
    return tuple(package_path(PACKAGE, rel) for rel in OBJECT_RELPATHS)


@contextmanager
def _empty_prefix_warning_swallowed() -> Iterator[None]:
    """Drop MuJoCo's empty-prefix warning (C hook and Python warning); re-raise any other."""
    caught: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(caught.append)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=_EMPTY_PREFIX_WARNING)
            yield
    finally:
        mujoco.set_mju_user_warning(previous)
    for message in caught:
        if not message.startswith(_EMPTY_PREFIX_WARNING):
            warnings.warn(f"MuJoCo: {message}", RuntimeWarning, stacklevel=3)


def _attach(parent: mujoco.MjSpec, child: mujoco.MjSpec) -> None:
    """`child`'s world body contents under `parent`'s world body, names unchanged."""
    with _empty_prefix_warning_swallowed():
        parent.attach(child, prefix="", frame=parent.worldbody.add_frame())


def scene_spec(robot_path: str | os.PathLike[str] | None = None) -> mujoco.MjSpec:
    """The room with the robot (default: the host's MJCF, or the one at `robot_path`, e.g. a
    variant in a test) and the box attached; add to it, then :func:`compile_scene`."""
    spec = mujoco.MjSpec.from_file(str(room_path()))
    robot = Path(robot_path) if robot_path is not None else default_model_path()
    _attach(spec, mujoco.MjSpec.from_file(str(robot)))
    for path in object_paths():
        _attach(spec, mujoco.MjSpec.from_file(str(path)))
    return spec


def compile_scene(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Compile a spec from :func:`scene_spec` (without MuJoCo's empty-prefix warning)."""
    with _empty_prefix_warning_swallowed():
        model: mujoco.MjModel = spec.compile()
    return model


def build_scene(robot_path: str | os.PathLike[str] | None = None) -> mujoco.MjModel:
    """The compiled scene: room, robot, box (see the module docstring)."""
    return compile_scene(scene_spec(robot_path))


__all__ = [
    "OBJECT_RELPATHS", "PACKAGE", "ROOM_RELPATH", "build_scene",
    "compile_scene", "object_paths", "room_path", "scene_spec",
]
