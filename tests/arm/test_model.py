"""YOR's MuJoCo model on the host (yor_host.arm.model): loading the robot-only MJCF from the host's
package data (no scene, no simulator needed), limits, the 45 deg mount, gravity torques against an
independent statics computation, kinematics, self-collision."""

from __future__ import annotations

import math
import re
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

mujoco = pytest.importorskip("mujoco")

from yor_host.arm.model import (  # noqa: E402
    ARMS,
    ModelError,
    YorModel,
    default_model_path,
)
from yor_host.config.ceilings import (  # noqa: E402
    PIPER_JOINT_POS_MAX_RAD,
    PIPER_JOINT_POS_MIN_RAD,
)

REPO = Path(__file__).resolve().parents[2]
G = 9.81
HOME = np.array([0.0, 1.57, -1.3485, 0.0, 0.0, 0.0])  # the reference model's home pose
REST = np.zeros(6)  # the PiPER's folded rest pose
# Mirror a left-arm configuration into the right arm's (reflection through the robot's x-z
# plane): joints whose axis lies in the arm's plane (J1, J4, J6) change sign.
MIRROR = np.array([-1.0, 1.0, 1.0, -1.0, 1.0, -1.0])
# J3 at its lower limit is the straightest the PiPER gets (shoulder-wrist distance 0.6246 m).
Q3_STRAIGHT = -2.697


@pytest.fixture(scope="module")
def ym() -> YorModel:
    return YorModel.load()


def _variant(xml_edit: dict[str, dict[str, str]]) -> YorModel:
    """yor.xml with attributes of named bodies replaced."""
    tree = ET.parse(default_model_path())
    for body in tree.iter("body"):
        for attr, value in xml_edit.get(body.get("name", ""), {}).items():
            body.set(attr, value)
    return YorModel.from_xml_string(ET.tostring(tree.getroot(), encoding="unicode"))


UPRIGHT = {"left_base_link": {"quat": "1 0 0 0"}, "right_base_link": {"quat": "1 0 0 0"}}


def _world(ym: YorModel, arm_q: dict[str, npt.NDArray[np.float64]], lift: float = 0.0):  # type: ignore[no-untyped-def]
    m = ym.model
    d = mujoco.MjData(m)
    for arm, q in arm_q.items():
        d.qpos[list(ym.joint_indices(arm).qpos)] = q  # type: ignore[arg-type]
    d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "lift")]] = lift
    mujoco.mj_kinematics(m, d)
    return d


# -- loading ---------------------------------------------------------------------------------


def test_model_is_the_hosts_package_data_and_self_contained(ym: YorModel) -> None:
    path = default_model_path()
    assert path.resolve() == (REPO / "host" / "yor_host" / "data" / "models" / "yor.xml").resolve()
    text = path.read_text()
    # primitive geometry only: no meshes, no files to fetch, no includes
    assert "<mesh" not in text and "file=" not in text and "<include" not in text
    m = ym.model
    names = {m.joint(i).name for i in range(m.njnt)}
    expected = {"base_x", "base_y", "base_yaw", "lift"} | {
        f"{a}_joint{k}" for a in ARMS for k in range(1, 7)
    } | {f"{a}_gripper" for a in ARMS}
    assert expected <= names
    for site in ("lift_top", "left_ee", "right_ee"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site) >= 0
    # every arm joint and gripper has a torque motor
    for a in ARMS:
        idx = ym.joint_indices(a)
        for k, act in enumerate((*idx.actuator, idx.gripper_actuator)):
            assert m.actuator_trntype[act] == mujoco.mjtTrn.mjTRN_JOINT
            assert m.actuator_gainprm[act, 0] == 1.0 and m.actuator_biastype[act] == 0
            assert m.actuator_ctrllimited[act]
            if k < 3:  # J1..J3 must out-pull the stretched arm's ~11 N*m
                assert m.actuator_ctrlrange[act, 1] > 11.0


def test_model_is_the_robot_alone(ym: YorModel) -> None:
    """No scene in the robot's MJCF: one tree under the world (the base's), no world geoms (floor,
    walls), no room, table or box, no lights or materials; every body is the base or below it."""
    m = ym.model
    base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "base")
    assert [m.body(i).name for i in range(m.nbody) if m.body_parentid[i] == 0 and i] == ["base"]
    assert all(m.body_rootid[i] == base for i in range(1, m.nbody))
    assert not any(m.geom_bodyid == 0), "a geom on the world body (floor, wall) in the robot's MJCF"
    names = {m.body(i).name for i in range(m.nbody)} | {m.geom(i).name for i in range(m.ngeom)}
    for scene in ("floor", "wall_front", "wall_back", "wall_left", "wall_right", "table",
                  "table_top", "box", "box_bottom"):
        assert scene not in names
    assert m.nlight == 0 and m.nmat == 0 and m.ntex == 0
    # qpos is the robot's only: base x, y, yaw, lift, 6 + 1 per arm
    assert m.nq == m.nv == 4 + 2 * 7
    # parks, camera and TCPs are the robot's own
    for body in ("left_park_rest", "right_park_rest"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body) >= 0
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "head_camera") >= 0


def test_model_loads_without_the_simulator() -> None:
    """The host's model needs neither hil_sim nor its scene files: a fresh interpreter in which
    importing hil_sim fails loads it, computes g(q) and checks self-collision."""
    code = textwrap.dedent("""
        import importlib.abc, sys

        class NoSim(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name == "hil_sim" or name.startswith("hil_sim."):
                    raise ModuleNotFoundError(f"blocked: {name}")
                return None

        sys.meta_path.insert(0, NoSim())
        try:
            import hil_sim  # noqa: F401
        except ModuleNotFoundError:
            pass
        else:
            raise SystemExit("hil_sim was importable")
        from yor_host.arm.model import YorModel, default_model_path
        ym = YorModel.load()
        tau = ym.gravity_torques("left", [0.0, 1.57, -1.3485, 0.0, 0.0, 0.0], 0.3)
        assert ym.check_self_collision([0.0] * 6, [0.0] * 6, 0.3) == []
        assert "hil_sim" not in sys.modules
        print(default_model_path(), float(tau[1]))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=False)
    assert out.returncode == 0, out.stderr + out.stdout
    path, tau2 = out.stdout.split()
    assert path.endswith("yor_host/data/models/yor.xml")
    assert math.isfinite(float(tau2)) and abs(float(tau2)) > 0.1


def test_simulation_steps_from_home_keyframe() -> None:
    m = mujoco.MjModel.from_xml_path(str(default_model_path()))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    for _ in range(50):
        mujoco.mj_step(m, d)
    assert np.isfinite(d.qpos).all()
    assert d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0


# -- limits and frames -----------------------------------------------------------------------


@pytest.mark.parametrize("arm", ARMS)
def test_joint_ranges_are_the_ceilings(ym: YorModel, arm: str) -> None:
    lo, hi = ym.joint_limits(arm)  # type: ignore[arg-type]
    assert lo.tolist() == list(PIPER_JOINT_POS_MIN_RAD)
    assert hi.tolist() == list(PIPER_JOINT_POS_MAX_RAD)


@pytest.mark.parametrize("travel", [0.0, 0.32, 0.64])
def test_lift_top_is_shoulder_height(ym: YorModel, travel: float) -> None:
    assert ym.lift_range_m == (0.0, 0.64)
    d = _world(ym, {}, lift=travel)
    z = d.site_xpos[mujoco.mj_name2id(ym.model, mujoco.mjtObj.mjOBJ_SITE, "lift_top")][2]
    assert z == pytest.approx(0.60 + travel, abs=1e-12)


def test_arms_mounted_45_degrees_outward(ym: YorModel) -> None:
    d = _world(ym, {})
    m = ym.model
    for arm, side in (("left", 1.0), ("right", -1.0)):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{arm}_base_link")
        r = d.xmat[b].reshape(3, 3)
        z = r[:, 2]
        assert math.degrees(math.acos(z[2])) == pytest.approx(45.0, abs=1e-9)
        assert z[0] == pytest.approx(0.0, abs=1e-12)  # tilted sideways, not forward
        assert math.copysign(1.0, z[1]) == side  # outward: left leans +y, right -y
        assert r[:, 0] == pytest.approx([1.0, 0.0, 0.0], abs=1e-12)  # J1 = 0 faces forward
        assert math.copysign(1.0, d.xpos[b][1]) == side  # and sits on its own side


# -- gravity ---------------------------------------------------------------------------------


def _independent_gravity(
    ym: YorModel, arm: str, q: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """Joint torques holding the arm, from the model's constants by hand-written kinematics
    (no MuJoCo kinematics or dynamics): tau_j = -sum_{c below j} ((com_c - p_j) x m_c g) . a_j."""
    m = ym.model
    qpos = np.zeros(m.nq)
    qpos[list(ym.joint_indices(arm).qpos)] = q  # type: ignore[arg-type]
    qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "base_yaw")]] = 0.0

    def qmat(quat: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        w, x, y, z = quat / np.linalg.norm(quat)
        return np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ])

    def axis_angle(a: npt.NDArray[np.float64], t: float) -> npt.NDArray[np.float64]:
        k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        return np.eye(3) + math.sin(t) * k + (1 - math.cos(t)) * k @ k

    pos = np.zeros((m.nbody, 3))
    rot = np.tile(np.eye(3), (m.nbody, 1, 1))
    joint_frame: dict[int, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]] = {}
    for b in range(1, m.nbody):
        p = m.body_parentid[b]
        pos[b] = pos[p] + rot[p] @ m.body_pos[b]
        rot[b] = rot[p] @ qmat(m.body_quat[b])
        for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
            a = m.jnt_axis[j]
            joint_frame[j] = (pos[b] + rot[b] @ m.jnt_pos[j], rot[b] @ a)
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
                rot[b] = rot[b] @ axis_angle(a, qpos[m.jnt_qposadr[j]])
            elif m.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:
                pos[b] = pos[b] + rot[b] @ a * qpos[m.jnt_qposadr[j]]
    com = pos + np.einsum("bij,bj->bi", rot, m.body_ipos)
    weight = m.body_mass[:, None] * np.array([0.0, 0.0, -G])

    def below(b: int) -> list[int]:
        out = [b]
        for c in range(b + 1, m.nbody):
            if m.body_parentid[c] in out:
                out.append(c)
        return out

    tau = np.zeros(6)
    for k in range(6):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{arm}_joint{k + 1}")
        anchor, axis = joint_frame[j]
        tau[k] = -sum(np.cross(com[c] - anchor, weight[c]) @ axis for c in below(m.jnt_bodyid[j]))
    return tau


def _stretched_sideways(ym: YorModel, arm: str) -> npt.NDArray[np.float64]:
    """J1 = 90 deg outward (the arm's plane vertical), J3 straight, J2 so that the line from
    J2 to the wrist is horizontal: the largest lever J2 can see on YOR."""
    s = 1.0 if arm == "left" else -1.0
    lo, hi = 1.5, 2.8
    for _ in range(60):  # bisection on the wrist's height relative to J2
        mid = 0.5 * (lo + hi)
        q = np.array([s * math.pi / 2, mid, Q3_STRAIGHT, 0.0, 0.0, 0.0])
        d = _world(ym, {arm: q})
        m = ym.model
        j2 = d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{arm}_link2")]
        wrist = d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{arm}_link6")]
        if wrist[2] > j2[2]:
            lo = mid
        else:
            hi = mid
    return np.array([s * math.pi / 2, 0.5 * (lo + hi), Q3_STRAIGHT, 0.0, 0.0, 0.0])


def test_zero_gravity_gives_zero_torques() -> None:
    ym = YorModel.load()
    ym.model.opt.gravity[:] = 0.0
    rng = np.random.default_rng(7)
    for arm in ARMS:
        lo, hi = ym.joint_limits(arm)
        for _ in range(20):
            tau = ym.gravity_torques(arm, rng.uniform(lo, hi))
            assert tau == pytest.approx(np.zeros(6), abs=1e-12)


@pytest.mark.parametrize("arm", ARMS)
def test_gravity_matches_independent_statics(ym: YorModel, arm: str) -> None:
    rng = np.random.default_rng(11)
    lo, hi = ym.joint_limits(arm)  # type: ignore[arg-type]
    poses = [HOME, REST, _stretched_sideways(ym, arm), *rng.uniform(lo, hi, size=(20, 6))]
    for q in poses:
        tau = ym.gravity_torques(arm, q)  # type: ignore[arg-type]
        assert tau == pytest.approx(_independent_gravity(ym, arm, q), abs=1e-9)


def test_stretched_arm_exceeds_the_feed_forward_field(ym: YorModel) -> None:
    # ~11 N*m at J2 for the reference inertial model stretched horizontally; the 8-bit MIT
    # feed-forward field spans only +-8 N*m (docs/protocols.md).
    for arm in ARMS:
        q = _stretched_sideways(ym, arm)
        tau = ym.gravity_torques(arm, q)
        assert abs(tau[1]) == pytest.approx(abs(_independent_gravity(ym, arm, q)[1]), abs=1e-9)
        assert 10.5 < abs(tau[1]) < 11.5  # model: 10.95 N*m
        # the same number by hand from the inertials: sum of m_i * g * horizontal lever arm
        m = ym.model
        d = _world(ym, {arm: q})
        j2 = d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{arm}_link2")]
        below = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{arm}_{n}")
                 for n in ("link2", "link3", "link4", "link5", "link6", "gripper_jaw")]
        lever = sum(m.body_mass[b] * abs(d.xipos[b][1] - j2[1]) for b in below)
        assert abs(tau[1]) == pytest.approx(G * lever, rel=0.01)
    # the upright reference arm stretched forward: the ~11 N*m figure
    up = _variant(UPRIGHT)
    tau_up = up.gravity_torques("left", [0.0, 2.9356, Q3_STRAIGHT, 0.0, 0.0, 0.0])
    assert abs(tau_up[1]) == pytest.approx(11.0, abs=0.3)


def test_mirrored_arms_give_mirrored_torques(ym: YorModel) -> None:
    # The two PiPERs are identical arms, not mirror images: their small off-plane centre-of-
    # mass offsets (link6's 12 mm above all, 1.2 kg) do not mirror, worth up to ~0.32 N*m.
    rng = np.random.default_rng(3)
    lo, hi = ym.joint_limits("left")
    worst = 0.0
    for q in [HOME, REST, *rng.uniform(lo, hi, size=(200, 6))]:
        qm = MIRROR * q
        if not np.all((qm >= lo) & (qm <= hi)):
            continue
        tl = ym.gravity_torques("left", q)
        tr = ym.gravity_torques("right", qm)
        worst = max(worst, float(np.max(np.abs(tr - MIRROR * tl))))
    assert worst < 0.35
    # in the home pose J1..J3 and J5, carried by the in-plane masses, mirror to 1e-3
    tl, tr = ym.gravity_torques("left", HOME), ym.gravity_torques("right", MIRROR * HOME)
    assert tr[[0, 1, 2, 4]] == pytest.approx((MIRROR * tl)[[0, 1, 2, 4]], abs=1e-3)


def test_45_degree_mount_loads_j1_and_unloads_j2(ym: YorModel) -> None:
    up = _variant(UPRIGHT)
    c45 = math.cos(math.pi / 4)
    rng = np.random.default_rng(5)
    lo, hi = ym.joint_limits("left")
    for arm in ARMS:
        for q in [HOME, *rng.uniform(lo, hi, size=(20, 6))]:
            q = q.copy()
            q[0] = 0.0  # arm plane = the base's x-z plane
            t45 = ym.gravity_torques(arm, q)
            tup = up.gravity_torques(arm, q)
            assert tup[0] == pytest.approx(0.0, abs=1e-12)  # upright: J1 axis vertical
            # tilted 45 deg about the forward axis: J2 and J3 (axes normal to the arm plane)
            # see cos 45 of the upright torque (to 1e-4: the reference's link1 quaternion,
            # 0.707105/0.707108, turns J2's axis a few microradians off the base y axis);
            # J1 sees the same lever times sin 45
            assert t45[1:3] == pytest.approx(c45 * tup[1:3], rel=1e-4, abs=2e-4)
            assert abs(t45[0]) == pytest.approx(abs(t45[1]), abs=0.02)  # minus link1's lever
    assert abs(ym.gravity_torques("left", HOME)[0]) > 4.0


def test_gravity_ignores_lift_and_base_and_validates(ym: YorModel) -> None:
    t0 = ym.gravity_torques("left", HOME)
    t1 = ym.gravity_torques("left", HOME, lift_travel_m=0.5, base_pose=(1.0, -2.0, 2.5))
    assert t1 == pytest.approx(t0, abs=1e-12)
    out = np.empty(6)
    assert ym.gravity_torques("right", HOME, out=out) is out
    with pytest.raises(ModelError):
        ym.gravity_torques("middle", HOME)  # type: ignore[arg-type]
    with pytest.raises(ModelError):
        ym.gravity_torques("left", HOME[:5])
    with pytest.raises(ModelError):
        ym.gravity_torques("left", [math.nan, 0, 0, 0, 0, 0])
    with pytest.raises(ModelError):
        ym.gravity_torques("left", HOME, lift_travel_m=0.7)
    for bad in (math.nan, math.inf):
        with pytest.raises(ModelError, match="lift_travel_m"):
            ym.gravity_torques("left", HOME, lift_travel_m=bad)
        with pytest.raises(ModelError, match="base_pose"):
            ym.gravity_torques("left", HOME, base_pose=(0.0, bad, 0.0))
        with pytest.raises(ModelError, match="gripper_rad"):
            ym.gravity_torques("left", HOME, gripper_rad=bad)
        with pytest.raises(ModelError, match="q_arm"):
            ym.gravity_torques("left", [0, 0, 0, 0, bad, 0])
    with pytest.raises(ModelError, match="base_pose"):
        ym.gravity_torques("left", HOME, base_pose=(0.0, 0.0))  # type: ignore[arg-type]


# -- kinematics ------------------------------------------------------------------------------


def _quat_to_rotvec(q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    v = np.zeros(3)
    mujoco.mju_quat2Vel(v, q, 1.0)
    return v


@pytest.mark.parametrize("arm", ARMS)
def test_ee_pose_finite_differences_match_jacobian(ym: YorModel, arm: str) -> None:
    rng = np.random.default_rng(13)
    lo, hi = ym.joint_limits(arm)  # type: ignore[arg-type]
    h = 1e-6
    for _ in range(10):
        q = rng.uniform(lo + 0.05, hi - 0.05)
        p0, r0 = ym.ee_pose(arm, q)  # type: ignore[arg-type]
        jac = ym.ee_jacobian(arm, q)  # type: ignore[arg-type]
        for k in range(6):
            dq = np.zeros(6)
            dq[k] = h
            p1, r1 = ym.ee_pose(arm, q + dq)  # type: ignore[arg-type]
            # orientation change in lift_top axes: r1 * conj(r0)
            dr = np.zeros(4)
            conj = np.array([r0[0], -r0[1], -r0[2], -r0[3]])
            mujoco.mju_mulQuat(dr, r1, conj)
            np.testing.assert_allclose((p1 - p0) / h, jac[:3, k], atol=1e-5)
            np.testing.assert_allclose(_quat_to_rotvec(dr) / h, jac[3:, k], atol=1e-5)


def test_ee_pose_relative_to_lift_top(ym: YorModel) -> None:
    p0, r0 = ym.ee_pose("left", HOME, 0.0)
    p1, r1 = ym.ee_pose("left", HOME, 0.64)
    assert p1 == pytest.approx(p0, abs=1e-12) and r1 == pytest.approx(r0, abs=1e-12)
    assert np.linalg.norm(r0) == pytest.approx(1.0)
    # against the world poses MuJoCo computes, with the lift raised
    d = _world(ym, {"left": HOME}, lift=0.3)
    m = ym.model
    top = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "lift_top")
    ee = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "left_ee")
    assert d.site_xpos[ee] - d.site_xpos[top] == pytest.approx(p0, abs=1e-12)
    # home: the TCP ahead of the shoulder, on the left, above lift_top; right arm mirrored
    assert p0[0] > 0.3 and p0[1] > 0.2 and p0[2] > 0.1
    pr, _ = ym.ee_pose("right", MIRROR * HOME)
    assert pr == pytest.approx(p0 * np.array([1.0, -1.0, 1.0]), abs=3e-3)


# -- self-collision --------------------------------------------------------------------------


def test_no_self_collision_in_neutral_poses(ym: YorModel) -> None:
    for q in (HOME, REST, np.array([0.0, 2.9356, Q3_STRAIGHT, 0.0, 0.0, 0.0])):
        for travel in (0.0, 0.64):
            assert ym.check_self_collision(q, MIRROR * q, travel) == []
    assert ym.check_self_collision(HOME, HOME, gripper_left_rad=1.0, gripper_right_rad=1.0) == []


def test_arms_folded_into_each_other_collide(ym: YorModel) -> None:
    # both arms swung 90 deg inward, elbows bent towards each other in front of the plate
    q = np.radians([-90.0, 150.0, -90.0, 0.0, 0.0, 0.0])
    pairs = ym.check_self_collision(q, MIRROR * q, 0.3)
    assert "left_link3|right_link3" in pairs
    assert all(re.fullmatch(r"[a-z0-9_]+\|[a-z0-9_]+", p) for p in pairs)
    assert pairs == sorted(pairs)


def test_arm_into_lift_column_and_base_collide(ym: YorModel) -> None:
    q = np.radians([-90.0, 179.0, -45.0, 0.0, 0.0, 0.0])
    assert any(p.endswith("|lift") or p.startswith("lift|") for p in
               ym.check_self_collision(q, MIRROR * q, 0.3))
    q = np.radians([-29.0, 160.0, -40.0, 19.0, 47.0, 49.0])  # reaching down at the lowest lift
    assert "base|left_link6" in ym.check_self_collision(q, REST, 0.0)


def test_margin_counts_near_misses() -> None:
    q = np.radians([-90.0, 150.0, -135.0, 0.0, 0.0, 0.0])  # elbows just touching
    touching = YorModel.load(collision_margin_m=0.0).check_self_collision(q, MIRROR * q, 0.3)
    near = YorModel.load(collision_margin_m=0.05).check_self_collision(q, MIRROR * q, 0.3)
    assert set(touching) <= set(near) and len(near) > len(touching)
