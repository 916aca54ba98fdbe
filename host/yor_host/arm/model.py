"""YOR's MuJoCo model on the host: gravity torques, end-effector poses, self-collision.

The model is the robot's own MJCF, package data of this package (``yor_host/data/models/yor.xml``,
provenance in README.md beside it; found with :func:`default_model_path` through
:func:`yor_host.core.resources.package_path`). It holds the robot alone, no room: a planar base
(`base_x`, `base_y`, `base_yaw`), the lift (`lift`, travel 0..0.64 m, site `lift_top` at
0.60 m + travel above the floor), the shoulder plate, two PiPERs mounted 45 deg outward
(`left_joint1..6`, `right_joint1..6`) and one hinge per custom gripper (`left_gripper`,
`right_gripper`, 0 = closed). Sites `left_ee` / `right_ee` are the tool centre points.

Why the host computes g(q) itself: the PiPER's install-position byte knows only upright and
side mounts (0x151, docs/protocols.md), so the arm's own gravity compensation is wrong for YOR's
45 deg shoulders. With the mount tilted, even J1 carries a gravity load.

Conventions: SI units, rad; quaternions (w, x, y, z) as MuJoCo; poses relative to `lift_top`,
whose axes are the base's (x forward, y left, z up). Gravity is vertical and the base moves in
the plane, so g(q) of one arm depends only on that arm's joints (and its jaw): `lift_travel_m`
and `base_pose` are accepted for a uniform call signature and change nothing. Likewise an
end-effector pose relative to `lift_top` does not depend on the lift or the base.

One `YorModel` owns one `MjData` that every call reuses (nothing of MuJoCo is allocated per
call): it is not thread-safe; give each thread its own `YorModel`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final, Literal

import mujoco
import numpy as np
import numpy.typing as npt

from yor_host.core.errors import RefusedError
from yor_host.core.resources import package_path

Arm = Literal["left", "right"]
ARMS: Final[tuple[Arm, Arm]] = ("left", "right")
ARM_DOF: Final[int] = 6

FloatArray = npt.NDArray[np.float64]

MODEL_PACKAGE: Final[str] = "yor_host"
MODEL_RELPATH: Final[str] = "data/models/yor.xml"  # inside MODEL_PACKAGE
# Default clearance under which two robot geoms count as colliding [project choice]: the
# geometry is primitive (capsules around the links), so a centimetre covers its coarseness.
DEFAULT_COLLISION_MARGIN_M: Final[float] = 0.01


class ModelError(RefusedError):
    """A bad argument for the model (wrong arm name, wrong shape, not finite)."""


def default_model_path() -> Path:
    """The robot's MJCF, package data of yor_host (the one resolver: ``package_path``)."""
    return package_path(MODEL_PACKAGE, MODEL_RELPATH)


@dataclass(frozen=True)
class ArmIndices:
    """Where one arm lives in the model's vectors (qpos, qvel/qfrc, ctrl)."""

    qpos: tuple[int, ...]  # J1..J6 in qpos
    dof: tuple[int, ...]  # J1..J6 in qvel / qfrc_* / the rows of a Jacobian
    actuator: tuple[int, ...]  # J1..J6 motor actuators in ctrl (joint torque, N*m)
    gripper_qpos: int
    gripper_dof: int
    gripper_actuator: int


def _as_vector(name: str, value: Sequence[float] | FloatArray, n: int) -> FloatArray:
    v = np.asarray(value, dtype=np.float64)
    if v.shape != (n,):
        raise ModelError(f"{name} must have shape ({n},), got {v.shape}")
    # Fast path: the sum of finite values is finite (unless it overflows: then check exactly).
    if not math.isfinite(sum(v.tolist())) and not np.isfinite(v).all():
        raise ModelError(f"{name} must be finite, got {v.tolist()}")
    return v


def _finite(name: str, value: float) -> float:
    x = float(value)
    if not math.isfinite(x):
        raise ModelError(f"{name} must be finite, got {value!r}")
    return x


class YorModel:
    """The compiled model plus one reusable MjData; see the module docstring."""

    def __init__(self, model: mujoco.MjModel, *, collision_margin_m: float) -> None:
        margin = _finite("collision_margin_m", collision_margin_m)
        if margin < 0.0:
            raise ModelError(f"collision_margin_m must be >= 0, got {margin}")
        self._m = model
        self._d = mujoco.MjData(model)
        self._margin = margin
        m = model

        def jid(name: str) -> int:
            i = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name))
            if i < 0:
                raise ModelError(f"model has no joint {name!r}")
            return i

        def aid(name: str) -> int:
            i = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name))
            if i < 0:
                raise ModelError(f"model has no actuator {name!r}")
            return i

        def sid(name: str) -> int:
            i = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name))
            if i < 0:
                raise ModelError(f"model has no site {name!r}")
            return i

        self._idx: dict[Arm, ArmIndices] = {}
        for arm in ARMS:
            joints = [jid(f"{arm}_joint{k}") for k in range(1, ARM_DOF + 1)]
            grip = jid(f"{arm}_gripper")
            self._idx[arm] = ArmIndices(
                qpos=tuple(int(m.jnt_qposadr[j]) for j in joints),
                dof=tuple(int(m.jnt_dofadr[j]) for j in joints),
                actuator=tuple(aid(f"{arm}_joint{k}") for k in range(1, ARM_DOF + 1)),
                gripper_qpos=int(m.jnt_qposadr[grip]),
                gripper_dof=int(m.jnt_dofadr[grip]),
                gripper_actuator=aid(f"{arm}_gripper"),
            )
        # Index arrays for fancy indexing without per-call conversion.
        self._qpos_ix = {a: np.array(self._idx[a].qpos, dtype=np.intp) for a in ARMS}
        self._dof_ix = {a: np.array(self._idx[a].dof, dtype=np.intp) for a in ARMS}
        self._ee_site = {a: sid(f"{a}_ee") for a in ARMS}
        self._lift_site = sid("lift_top")
        self._lift_qpos = int(m.jnt_qposadr[jid("lift")])
        self._base_qpos = tuple(
            int(m.jnt_qposadr[jid(n)]) for n in ("base_x", "base_y", "base_yaw")
        )
        # Per arm, the qpos addresses _set_pose writes besides the arm: its jaw, the lift, the base.
        self._pose_ix = {a: np.array((self._idx[a].gripper_qpos, self._lift_qpos,
                                      *self._base_qpos), dtype=np.intp) for a in ARMS}
        lift_range = m.jnt_range[jid("lift")]
        self._lift_range = (float(lift_range[0]), float(lift_range[1]))

        # Robot geoms (the base's subtree) take part in the self-collision check; any other
        # geom (none in the robot's own MJCF; a scene's, if a caller compiles one) is switched
        # off in this host-side copy so the broad phase never visits it.
        base = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "base"))
        if base < 0:
            raise ModelError("model has no body 'base'")
        robot_geom = m.body_rootid[m.geom_bodyid] == base
        self._robot_geom = robot_geom.copy()
        m.geom_contype[~robot_geom] = 0
        m.geom_conaffinity[~robot_geom] = 0
        m.geom_margin[robot_geom] = margin
        m.geom_gap[robot_geom] = 0.0

        # Scratch buffers reused by every call.
        self._bias = np.zeros(m.nv)
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))

    # -- construction ------------------------------------------------------------------------

    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str] | None = None,
        *,
        collision_margin_m: float = DEFAULT_COLLISION_MARGIN_M,
    ) -> YorModel:
        """Compile the MJCF at `path` (default: the project's yor.xml, see default_model_path)."""
        p = Path(path) if path is not None else default_model_path()
        return cls(mujoco.MjModel.from_xml_path(str(p)), collision_margin_m=collision_margin_m)

    @classmethod
    def from_xml_string(
        cls, xml: str, *, collision_margin_m: float = DEFAULT_COLLISION_MARGIN_M
    ) -> YorModel:
        """Compile MJCF text (e.g. a variant of yor.xml in a test)."""
        return cls(mujoco.MjModel.from_xml_string(xml), collision_margin_m=collision_margin_m)

    # -- introspection -----------------------------------------------------------------------

    @property
    def model(self) -> mujoco.MjModel:
        """The compiled MjModel (this instance's copy; non-robot collisions are switched off)."""
        return self._m

    @property
    def collision_margin_m(self) -> float:
        return self._margin

    def joint_indices(self, arm: Arm) -> ArmIndices:
        return self._idx[self._arm(arm)]

    def joint_limits(self, arm: Arm) -> tuple[FloatArray, FloatArray]:
        """(min, max) of J1..J6 in rad as the model has them."""
        r = self._m.jnt_range[[self._m.dof_jntid[i] for i in self._idx[self._arm(arm)].dof]]
        return r[:, 0].copy(), r[:, 1].copy()

    @property
    def lift_range_m(self) -> tuple[float, float]:
        return self._lift_range

    # -- kinematics and statics --------------------------------------------------------------

    def gravity_torques(
        self,
        arm: Arm,
        q_arm: Sequence[float] | FloatArray,
        lift_travel_m: float = 0.0,
        base_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
        *,
        gripper_rad: float = 0.0,
        out: FloatArray | None = None,
    ) -> FloatArray:
        """Joint torques (N*m, J1..J6) that hold `arm` still at `q_arm` against gravity.

        This is MuJoCo's bias force with zero velocity (forward kinematics, composite inertias,
        recursive Newton-Euler without acceleration): the feed-forward to send, sign as the
        joint axes. `out`, if given (shape (6,)), receives the result and is returned.
        """
        a = self._arm(arm)
        q = _as_vector("q_arm", q_arm, ARM_DOF)
        self._set_pose(a, q, lift_travel_m, base_pose, gripper_rad)
        m, d = self._m, self._d
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        # qvel is never set in this MjData (always zero), so cvel and cdof_dot are zero and
        # the bias force is gravity alone.
        mujoco.mj_rne(m, d, 0, self._bias)
        if out is None:
            return self._bias[self._dof_ix[a]]
        if out.shape != (ARM_DOF,):
            raise ModelError(f"out must have shape ({ARM_DOF},), got {out.shape}")
        np.take(self._bias, self._dof_ix[a], out=out)
        return out

    def inertial_torques(
        self,
        arm: Arm,
        q_arm: Sequence[float] | FloatArray,
        qdd_arm: Sequence[float] | FloatArray,
        lift_travel_m: float = 0.0,
        *,
        gripper_rad: float = 0.0,
    ) -> FloatArray:
        """Joint torques (N*m, J1..J6) that accelerate `arm` at `qdd_arm` [rad/s^2] from rest at
        `q_arm`: M(q) qdd, the arm's block of the joint-space inertia matrix including the
        joints' armature (the motors' reflected inertia), gravity excluded (see
        `gravity_torques`, and `feedforward_torques` for both in one pass). The other joints
        (the other arm, the lift, the base) are taken at rest: their coupling into this arm's
        rows is not what this arm's drives control."""
        return self.feedforward_torques(arm, q_arm, qdd_arm, lift_travel_m,
                                        gripper_rad=gripper_rad)[1]

    def feedforward_torques(
        self,
        arm: Arm,
        q_arm: Sequence[float] | FloatArray,
        qdd_arm: Sequence[float] | FloatArray,
        lift_travel_m: float = 0.0,
        *,
        gripper_rad: float = 0.0,
    ) -> tuple[FloatArray, FloatArray]:
        """(g(q), M(q) qdd) [N*m] (6,) each: `gravity_torques` and `inertial_torques` from one
        pass over the model (the arm's controller needs both every tick a plan accelerates).

        Recursive Newton-Euler twice on one kinematics pass, without and with the acceleration
        (MuJoCo's ``mj_rne`` leaves the armature out, so it is added on the diagonal): no
        matrix is formed."""
        a = self._arm(arm)
        q = _as_vector("q_arm", q_arm, ARM_DOF)
        qdd = _as_vector("qdd_arm", qdd_arm, ARM_DOF)
        self._set_pose(a, q, lift_travel_m, base_pose=(0.0, 0.0, 0.0), gripper_rad=gripper_rad)
        m, d = self._m, self._d
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        ix = self._dof_ix[a]
        mujoco.mj_rne(m, d, 0, self._bias)  # qvel is always zero here: gravity alone
        g = self._bias[ix]
        d.qacc[:] = 0.0
        d.qacc[ix] = qdd
        mujoco.mj_rne(m, d, 1, self._bias)
        d.qacc[ix] = 0.0
        inertial: FloatArray = self._bias[ix] - g + m.dof_armature[ix] * qdd
        return g, inertial

    def ee_pose(
        self,
        arm: Arm,
        q_arm: Sequence[float] | FloatArray,
        lift_travel_m: float = 0.0,
        *,
        gripper_rad: float = 0.0,
    ) -> tuple[FloatArray, FloatArray]:
        """Tool-centre-point pose relative to `lift_top`: (position (3,) m, quat (4,) wxyz)."""
        a = self._arm(arm)
        self._fk(a, q_arm, lift_travel_m, gripper_rad)
        return self._site_rel(self._ee_site[a])

    def lift_top_in_base_m(self, lift_travel_m: float) -> FloatArray:
        """The `lift_top` site's position in the base frame (its axes are the base's) at a lift
        travel: the base-to-lift-top transform, a translation."""
        t = self._lift(lift_travel_m)
        self._fk("left", np.zeros(ARM_DOF), t, 0.0)  # base at the origin; the arm irrelevant
        out: FloatArray = self._d.site_xpos[self._lift_site].copy()
        return out

    def ee_jacobian(
        self,
        arm: Arm,
        q_arm: Sequence[float] | FloatArray,
        lift_travel_m: float = 0.0,
        *,
        gripper_rad: float = 0.0,
    ) -> FloatArray:
        """(6, 6) Jacobian of the TCP w.r.t. J1..J6 in `lift_top` axes: rows 0-2 linear
        velocity (m/s per rad/s), rows 3-5 angular velocity (rad/s per rad/s)."""
        a = self._arm(arm)
        self._fk(a, q_arm, lift_travel_m, gripper_rad)
        m, d = self._m, self._d
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self._ee_site[a])
        rt = d.site_xmat[self._lift_site].reshape(3, 3).T
        cols = self._dof_ix[a]
        out = np.empty((6, ARM_DOF))
        out[:3] = rt @ self._jacp[:, cols]
        out[3:] = rt @ self._jacr[:, cols]
        return out

    # -- self-collision ----------------------------------------------------------------------

    def check_self_collision(
        self,
        q_left: Sequence[float] | FloatArray,
        q_right: Sequence[float] | FloatArray,
        lift_travel_m: float = 0.0,
        *,
        gripper_left_rad: float = 0.0,
        gripper_right_rad: float = 0.0,
    ) -> list[str]:
        """Robot body pairs in contact or closer than `collision_margin_m`, as sorted
        "bodyA|bodyB" strings (names in alphabetical order); empty when clear.

        Checked: arm-arm, arm-shoulder plate/lift column, arm-base, and links of one arm that
        are not adjacent. Not checked: parent-child bodies (MuJoCo's own filter) and the pairs
        the MJCF's <contact><exclude> lists (links two apart whose joint sits inside both).
        """
        ql = _as_vector("q_left", q_left, ARM_DOF)
        qr = _as_vector("q_right", q_right, ARM_DOF)
        m, d = self._m, self._d
        d.qpos[self._qpos_ix["left"]] = ql
        d.qpos[self._qpos_ix["right"]] = qr
        d.qpos[self._idx["left"].gripper_qpos] = _finite("gripper_left_rad", gripper_left_rad)
        d.qpos[self._idx["right"].gripper_qpos] = _finite("gripper_right_rad", gripper_right_rad)
        d.qpos[self._lift_qpos] = self._lift(lift_travel_m)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        pairs: set[str] = set()
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom[0]), int(c.geom[1])
            if not (self._robot_geom[g1] and self._robot_geom[g2]):
                continue
            if not (c.dist < self._margin or c.dist <= 0.0):
                continue
            b1 = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g1]))
            b2 = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g2]))
            lo, hi = sorted((str(b1), str(b2)))
            pairs.add(f"{lo}|{hi}")
        return sorted(pairs)

    # -- internals ---------------------------------------------------------------------------

    @staticmethod
    def _arm(arm: str) -> Arm:
        if arm == "left":
            return "left"
        if arm == "right":
            return "right"
        raise ModelError(f"arm must be 'left' or 'right', got {arm!r}")

    def _lift(self, travel: float) -> float:
        t = _finite("lift_travel_m", travel)
        lo, hi = self._lift_range
        if not lo <= t <= hi:
            raise ModelError(f"lift_travel_m must be in [{lo}, {hi}] m, got {t}")
        return t

    def _set_pose(
        self,
        arm: Arm,
        q: FloatArray,
        lift_travel_m: float,
        base_pose: tuple[float, float, float],
        gripper_rad: float,
    ) -> None:
        if len(base_pose) != 3:
            raise ModelError(f"base_pose must be (x, y, yaw), got {base_pose!r}")
        g, t = float(gripper_rad), float(lift_travel_m)
        bx, by, byaw = float(base_pose[0]), float(base_pose[1]), float(base_pose[2])
        lo, hi = self._lift_range
        if not (math.isfinite(g + t + bx + by + byaw) and lo <= t <= hi):
            # Only now the checks one by one, for their messages (a sum of huge finite values
            # can overflow: those pass the checks as before).
            _finite("gripper_rad", gripper_rad)
            self._lift(lift_travel_m)
            for v in base_pose:
                _finite("base_pose", v)
        qpos = self._d.qpos
        qpos[self._qpos_ix[arm]] = q
        qpos[self._pose_ix[arm]] = (g, t, bx, by, byaw)

    def _fk(
        self, arm: Arm, q_arm: Sequence[float] | FloatArray, lift: float, gripper: float
    ) -> None:
        q = _as_vector("q_arm", q_arm, ARM_DOF)
        self._set_pose(arm, q, lift, (0.0, 0.0, 0.0), gripper)
        mujoco.mj_kinematics(self._m, self._d)

    def _site_rel(self, site: int) -> tuple[FloatArray, FloatArray]:
        d = self._d
        rt = d.site_xmat[self._lift_site].reshape(3, 3).T
        pos = rt @ (d.site_xpos[site] - d.site_xpos[self._lift_site])
        rel = rt @ d.site_xmat[site].reshape(3, 3)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, rel.reshape(9))
        if quat[0] < 0.0:  # one hemisphere, so equal poses give equal quaternions
            quat = -quat
        return pos, quat
