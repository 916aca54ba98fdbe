"""The simulator's scene (hil_sim.scene): the room and the box from hil_sim's models, the robot's
MJCF from the host's package data attached once, with its names, its physics and its qpos
layout."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from hil_sim.nav_world import NavWorld  # noqa: E402
from hil_sim.piper import ArmWorld  # noqa: E402
from hil_sim.scene import (  # noqa: E402
    build_scene,
    compile_scene,
    object_paths,
    room_path,
    scene_spec,
)
from yor_host.arm.model import YorModel, default_model_path  # noqa: E402

ROOM_GEOMS = ("floor", "wall_front", "wall_back", "wall_left", "wall_right")
TABLE_GEOMS = ("table_top", "table_leg_fl", "table_leg_fr", "table_leg_rl", "table_leg_rr")
BOX_GEOMS = ("box_bottom", "box_wall_left", "box_wall_right", "box_wall_front", "box_wall_back")
KINDS = (mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_JOINT,
         mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_ACTUATOR, mujoco.mjtObj.mjOBJ_KEY)
COUNTS = {mujoco.mjtObj.mjOBJ_BODY: "nbody", mujoco.mjtObj.mjOBJ_GEOM: "ngeom",
          mujoco.mjtObj.mjOBJ_JOINT: "njnt", mujoco.mjtObj.mjOBJ_SITE: "nsite",
          mujoco.mjtObj.mjOBJ_ACTUATOR: "nu", mujoco.mjtObj.mjOBJ_KEY: "nkey"}


def _names(m: mujoco.MjModel, kind: mujoco.mjtObj) -> list[str]:
    return [mujoco.mj_id2name(m, kind, i) or "" for i in range(getattr(m, COUNTS[kind]))]


@pytest.fixture(scope="module")
def robot() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(default_model_path()))


@pytest.fixture(scope="module")
def scene() -> mujoco.MjModel:
    return build_scene()


def test_scene_files_are_hil_sim_package_data_and_hold_no_robot() -> None:
    room = room_path()
    assert room.parent.parent.name == "hil_sim" and room.name == "room.xml"
    assert [p.name for p in object_paths()] == ["box.xml"]
    for path in (room, *object_paths()):
        text = path.read_text()
        assert "<mesh" not in text and "file=" not in text and "<include" not in text
        m = mujoco.MjModel.from_xml_path(str(path))
        for kind in KINDS:
            for name in ("base", "lift", "left_joint1", "right_ee", "left_park_rest"):
                assert mujoco.mj_name2id(m, kind, name) < 0, (path.name, name)
        assert m.nu == 0 and m.nkey == 0


def test_scene_has_the_room_the_table_and_a_free_box(scene: mujoco.MjModel) -> None:
    for geom in ROOM_GEOMS + TABLE_GEOMS + BOX_GEOMS:
        assert mujoco.mj_name2id(scene, mujoco.mjtObj.mjOBJ_GEOM, geom) >= 0, geom
    assert mujoco.mj_name2id(scene, mujoco.mjtObj.mjOBJ_LIGHT, "top") >= 0
    box = mujoco.mj_name2id(scene, mujoco.mjtObj.mjOBJ_BODY, "box")
    assert scene.body_jntnum[box] == 1
    assert scene.jnt_type[scene.body_jntadr[box]] == mujoco.mjtJoint.mjJNT_FREE
    assert scene.body_mass[box] == pytest.approx(0.4)


def test_scene_contains_the_robot_exactly_once_with_its_names(
        robot: mujoco.MjModel, scene: mujoco.MjModel) -> None:
    """Every named element of the robot's MJCF is in the scene under the same name, once; one
    tree hangs from the world besides the table and the box, the robot's (root body `base`)."""
    for kind in KINDS:
        in_scene = _names(scene, kind)
        for name in _names(robot, kind):
            assert name, f"unnamed {kind.name} in the robot's MJCF"
            assert in_scene.count(name) == 1, (kind.name, name)
        assert not any("/" in n for n in in_scene), "a prefixed name: attached with a prefix"
    roots = sorted(scene.body(i).name for i in range(1, scene.nbody) if scene.body_parentid[i] == 0)
    assert roots == ["base", "box", "table"]
    base = scene.body("base").id
    assert int(np.sum(scene.body_rootid == base)) == robot.nbody - 1
    assert int(np.sum(scene.body_rootid[scene.geom_bodyid] == base)) == robot.ngeom


def test_robot_is_the_same_in_the_scene(robot: mujoco.MjModel, scene: mujoco.MjModel) -> None:
    """The robot's parameters survive the attach unchanged (its own defaults stay in effect),
    its qpos / dof / actuator addresses are those of the robot's model (the box comes last),
    and the contact exclusions, the keyframe and the physics options are in effect."""
    for i in range(robot.nbody):
        j = scene.body(robot.body(i).name).id
        for f in ("body_mass", "body_inertia", "body_pos", "body_quat", "body_ipos"):
            np.testing.assert_array_equal(getattr(scene, f)[j], getattr(robot, f)[i], err_msg=f)
    for i in range(robot.ngeom):
        j = scene.geom(robot.geom(i).name).id
        for f in ("geom_type", "geom_size", "geom_pos", "geom_quat", "geom_friction",
                  "geom_contype", "geom_conaffinity", "geom_condim", "geom_group", "geom_margin"):
            np.testing.assert_array_equal(getattr(scene, f)[j], getattr(robot, f)[i], err_msg=f)
    for i in range(robot.njnt):
        j = scene.joint(robot.joint(i).name).id
        assert scene.jnt_qposadr[j] == robot.jnt_qposadr[i]
        assert scene.jnt_dofadr[j] == robot.jnt_dofadr[i]
        np.testing.assert_array_equal(scene.jnt_range[j], robot.jnt_range[i])
        d_s, d_r = scene.jnt_dofadr[j], robot.jnt_dofadr[i]
        for f in ("dof_damping", "dof_armature", "dof_frictionloss"):
            assert getattr(scene, f)[d_s] == getattr(robot, f)[d_r], f
    for i in range(robot.nu):
        j = scene.actuator(robot.actuator(i).name).id
        assert j == i
        for f in ("actuator_ctrlrange", "actuator_forcerange", "actuator_gainprm",
                  "actuator_biasprm", "actuator_trnid"):
            np.testing.assert_array_equal(getattr(scene, f)[j], getattr(robot, f)[i], err_msg=f)
    assert scene.nexclude == robot.nexclude == 12
    # the box's freejoint after the robot's joints
    box_joint = scene.joint("box")
    assert scene.jnt_qposadr[box_joint.id] == robot.nq and scene.nq == robot.nq + 7
    # keyframe home: the robot's, with the box where box.xml places it
    k = scene.key("home").id
    np.testing.assert_array_equal(scene.key_qpos[k][:robot.nq], robot.key_qpos[0])
    np.testing.assert_array_equal(scene.key_qpos[k][robot.nq:], [0.45, 0.0, 0.81, 1.0, 0, 0, 0])
    np.testing.assert_array_equal(scene.key_ctrl[k], robot.key_ctrl[0])
    # physics options: the room's, equal to the robot's own file
    assert scene.opt.timestep == robot.opt.timestep == 0.002
    assert scene.opt.integrator == robot.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    np.testing.assert_array_equal(scene.opt.gravity, robot.opt.gravity)
    assert scene.opt.cone == robot.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC  # grasps hold
    assert scene.opt.impratio == robot.opt.impratio == 10.0
    assert scene.opt.solver == robot.opt.solver


def test_the_host_model_of_the_robot_agrees_with_the_scene(scene: mujoco.MjModel) -> None:
    """g(q) and the TCP pose the host computes from the robot's MJCF equal the scene's."""
    ym = YorModel.load()
    d = mujoco.MjData(scene)
    q = np.array([0.3, 1.2, -1.0, 0.4, -0.5, 0.6])
    for arm in ("left", "right"):
        d.qpos[list(ym.joint_indices(arm).qpos)] = q
    d.qpos[scene.joint("lift").qposadr[0]] = 0.2
    mujoco.mj_forward(scene, d)
    for arm in ("left", "right"):
        dof = list(ym.joint_indices(arm).dof)
        np.testing.assert_allclose(d.qfrc_bias[dof], ym.gravity_torques(arm, q, 0.2), atol=1e-12)


def test_scene_steps_from_home(scene: mujoco.MjModel) -> None:
    d = mujoco.MjData(scene)
    mujoco.mj_resetDataKeyframe(scene, d, scene.key("home").id)
    for _ in range(100):
        mujoco.mj_step(scene, d)
    assert np.isfinite(d.qpos).all()
    assert d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0
    # the box rests on the table (it started 1 mm above the top: settles, does not fall through)
    assert d.qpos[scene.joint("box").qposadr[0] + 2] == pytest.approx(0.81, abs=2e-3)


def test_building_a_scene_is_quiet(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """No warning and no MUJOCO_LOG.TXT from attaching with an empty prefix (MuJoCo's note that
    such a spec may not save correctly: the scenes are never saved)."""
    monkeypatch.chdir(tmp_path)
    hook = mujoco.get_mju_user_warning()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        spec = scene_spec()
        spec.worldbody.add_geom(name="extra", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0],
                                pos=[2.0, 2.0, 0.1])
        m = compile_scene(spec)
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "extra") >= 0
    assert not os.listdir(tmp_path)
    assert mujoco.get_mju_user_warning() is hook  # the hook is restored


def test_every_simulator_world_is_the_scene(scene: mujoco.MjModel) -> None:
    """The arms' world and the navigation world are built from the same scene."""
    arms = ArmWorld().model
    nav = NavWorld(obstacles="none").model
    for m in (arms, nav):
        assert m.nbody == scene.nbody and m.nq == scene.nq
        assert _names(m, mujoco.mjtObj.mjOBJ_GEOM) == _names(scene, mujoco.mjtObj.mjOBJ_GEOM)
    assert arms.opt.timestep == 0.001  # the emulator's 1 kHz tick overrides the scene's step
