"""Mink IK for one arm: a task-space target relative to the lift top -> joint angles in the limits.

The solver runs on a small kinematic model of the one arm, built from the full robot model: the
chain of bodies from the arm's first joint to its end-effector site, re-rooted at the `lift_top`
site (the arm's mount is rigid on the lift carriage, so the arm's base pose relative to the lift top
does not depend on the lift travel, the base pose or the other arm; this is checked at build time).
So targets are expressed in the lift-top frame directly, the QP has exactly the arm's 6 variables,
and nothing else (lift, base, other arm, grippers) can move to "help".

Each iteration is one mink differential-IK step: a `FrameTask` on the EE site (Levenberg-Marquardt
damped), `ConfigurationLimit` (joint ranges: the tighter of the model's and `JointLimits`) and
`VelocityLimit` (|dq| <= v_max * dt per step, a trust region), solved by daqp. Iterations stop at
convergence (position and rotation error within tolerance), at `max_iters`, or when the error
stops improving (an unreachable target); `IKResult` reports the best configuration found and its
residual. A caller refuses a target whose result is not `converged`.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any, Final, Literal

import mink
import mujoco
import numpy as np
import numpy.typing as npt

from yor_host.config.arms import JointLimits
from yor_host.core.errors import RefusedError

FloatArray = npt.NDArray[np.float64]
Arm = Literal["left", "right"]

TOL_POS_M: Final[float] = 1e-3
TOL_ROT_RAD: Final[float] = math.radians(0.5)
# IK step: the fictitious time of one differential-IK iteration [s]. With v_max = 3 rad/s the
# velocity limit lets a joint move at most 0.3 rad per iteration: large enough to converge in a few
# iterations from a nearby seed, small enough that the linearisation stays a good guide.
IK_DT_S: Final[float] = 0.1
_STALL_ITERS: Final[int] = 6  # iterations without progress before giving up
_STALL_REL: Final[float] = 1e-3  # "progress" = error down by this fraction of the best so far

_EE_SITE: Final[str] = "ee"
# Task weights: 1 per m and 0.5 per rad (a 0.5 m arm: a radian at the wrist ~ the same motion as
# a quarter metre); Levenberg-Marquardt damping of the frame task (mu = lm * |e|^2: large steps
# are damped far from the target, none near it, where Gauss-Newton converges quadratically).
_POS_COST: Final[float] = 1.0
_ROT_COST: Final[float] = 0.5
_LM_DAMPING: Final[float] = 0.1


class IKError(RefusedError):
    """The IK could not be set up (model, names) or the target/seed is malformed."""


@dataclass(frozen=True)
class IKTarget:
    """An EE pose relative to the lift-top frame: position [m] (3,), quaternion wxyz (4,)."""

    pos: FloatArray
    quat_wxyz: FloatArray

    def __post_init__(self) -> None:
        p = np.array(self.pos, dtype=np.float64)
        q = np.array(self.quat_wxyz, dtype=np.float64)
        if p.shape != (3,) or q.shape != (4,):
            raise IKError(f"target pos must have shape (3,), quat (4,). Got: {p.shape}, {q.shape}")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
            raise IKError("target pose is not finite")
        nq = float(np.linalg.norm(q))
        if not 0.5 < nq < 2.0:
            raise IKError(f"target quaternion norm {nq:.3f} is far from 1 (not a rotation)")
        p.flags.writeable = False
        qn = q / nq
        qn.flags.writeable = False
        object.__setattr__(self, "pos", p)
        object.__setattr__(self, "quat_wxyz", qn)


@dataclass(frozen=True)
class IKResult:
    """q [rad] (6,) the best configuration found (always inside the joint limits), its position
    error [m] and rotation error [rad] to the target, whether both are within tolerance, and the
    number of differential-IK iterations used. `reason` says why it stopped: "converged",
    "beyond reach" (farther than the arm's links reach, not iterated), "stalled" (the error
    stopped improving: unreachable within the joint limits, or a local minimum) or "max_iters"."""

    q: FloatArray
    pos_err_m: float
    rot_err_rad: float
    converged: bool
    iterations: int
    reason: str = ""

    def describe(self) -> str:
        state = "reached" if self.converged else (
            f"NOT reached ({self.reason or 'unreachable or outside the joint limits'})")
        return (f"IK target {state}: residual {self.pos_err_m * 1e3:.2f} mm, "
                f"{math.degrees(self.rot_err_rad):.3f} deg after {self.iterations} iterations")


def quat_angle(qa: FloatArray, qb: FloatArray) -> float:
    """The rotation angle [rad] between two unit quaternions (wxyz), in [0, pi]."""
    d = abs(float(np.dot(qa, qb)))
    return 2.0 * math.acos(min(1.0, d))


def _mj_model_of(model: Any) -> mujoco.MjModel:
    """The MjModel inside a `YorModel` (attribute `model` or `mj_model`), or `model` itself."""
    if isinstance(model, mujoco.MjModel):
        return model
    for attr in ("model", "mj_model", "mjmodel"):
        m = getattr(model, attr, None)
        if isinstance(m, mujoco.MjModel):
            return m
    raise IKError(f"{type(model).__name__} holds no mujoco.MjModel")


def _name2id(m: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    i = int(mujoco.mj_name2id(m, kind, name))
    if i < 0:
        raise IKError(f"the model has no {kind.name[6:].lower()} named {name!r}")
    return i


def _body_pose_in(m: mujoco.MjModel, d: mujoco.MjData, body: int, site: int | None) -> FloatArray:
    """Pose (wxyz_xyz) of `body` relative to `site` (world when None), from current kinematics."""
    t_wb = mink.SE3.from_rotation_and_translation(
        mink.SO3(np.array(d.xquat[body])), np.array(d.xpos[body]))
    if site is None:
        return np.array(t_wb.wxyz_xyz)
    q_ws = np.zeros(4)
    mujoco.mju_mat2Quat(q_ws, d.site_xmat[site])
    t_ws = mink.SE3.from_rotation_and_translation(mink.SO3(q_ws), np.array(d.site_xpos[site]))
    return np.array((t_ws.inverse() @ t_wb).wxyz_xyz)


def build_arm_chain_model(
    m: mujoco.MjModel,
    joint_names: list[str],
    ee_site: str,
    frame_site: str | None,
    limits: JointLimits,
) -> mujoco.MjModel:
    """A model of just the arm's chain, rooted at `frame_site` (world when None).

    Bodies from the first joint's body to `ee_site`'s body, with their frames, hinge axes and
    ranges (the tighter of the model's range and `limits`), the EE site named "ee". Raises IKError
    when the chain holds a joint not in `joint_names`, misses one, or the mount moves with some
    other joint relative to `frame_site`.
    """
    jids = [_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in joint_names]
    for n, j in zip(joint_names, jids, strict=True):
        if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            raise IKError(f"joint {n} is not a hinge")
    sid = _name2id(m, mujoco.mjtObj.mjOBJ_SITE, ee_site)
    first_body = int(m.jnt_bodyid[jids[0]])
    chain: list[int] = []
    b = int(m.site_bodyid[sid])
    while True:
        chain.append(b)
        if b == first_body:
            break
        if b == 0:
            raise IKError(f"site {ee_site} is not below joint {joint_names[0]}")
        b = int(m.body_parentid[b])
    chain.reverse()
    chain_joints = [j for bb in chain for j in range(m.body_jntadr[bb],
                                                      m.body_jntadr[bb] + m.body_jntnum[bb])]
    if sorted(chain_joints) != sorted(jids):
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in chain_joints]
        raise IKError(f"the chain to {ee_site} has joints {names}, expected {joint_names}")
    # The mount: pose of the chain's root parent relative to the frame site. It must be rigid:
    # no joint on the path from the frame site's body (or the world) to the mount.
    mount = int(m.body_parentid[first_body])
    fsid = None if frame_site is None else _name2id(m, mujoco.mjtObj.mjOBJ_SITE, frame_site)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    t_mount = _body_pose_in(m, d, mount, fsid)
    # Rigidity check: move every other joint and see that the mount pose relative to the frame
    # is unchanged.
    rng = np.random.default_rng(0)
    d.qpos[:] = m.qpos0 + rng.uniform(-0.3, 0.3, m.nq)
    for j in range(m.njnt):
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            a = m.jnt_qposadr[j]
            d.qpos[a + 3:a + 7] /= np.linalg.norm(d.qpos[a + 3:a + 7])
        elif m.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:
            a = m.jnt_qposadr[j]
            d.qpos[a:a + 4] /= np.linalg.norm(d.qpos[a:a + 4])
    mujoco.mj_kinematics(m, d)
    t_mount2 = _body_pose_in(m, d, mount, fsid)
    if np.max(np.abs(t_mount2[4:] - t_mount[4:])) > 1e-9 or quat_angle(
            t_mount2[:4], t_mount[:4]) > 1e-9:
        raise IKError(f"the arm's mount moves relative to {frame_site or 'the world'}: "
                      "targets in that frame would depend on other joints")

    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.modelname = "arm_ik_chain"
    parent = spec.worldbody.add_body(name="mount", pos=t_mount[4:], quat=t_mount[:4])
    lim_lo, lim_hi = limits.q_min, limits.q_max
    for bb in chain:
        body = parent.add_body(
            name=f"b{bb}", pos=m.body_pos[bb].copy(), quat=m.body_quat[bb].copy())
        body.mass = 0.1
        body.inertia = [1e-4, 1e-4, 1e-4]
        body.explicitinertial = True
        for j in range(m.body_jntadr[bb], m.body_jntadr[bb] + m.body_jntnum[bb]):
            k = jids.index(j)
            lo, hi = float(m.jnt_range[j][0]), float(m.jnt_range[j][1])
            if not m.jnt_limited[j]:
                lo, hi = -math.inf, math.inf
            lo, hi = max(lo, lim_lo[k]), min(hi, lim_hi[k])
            if lo >= hi:
                raise IKError(f"joint {joint_names[k]} has an empty range [{lo}, {hi}]")
            body.add_joint(name=f"j{k}", type=mujoco.mjtJoint.mjJNT_HINGE,
                           axis=m.jnt_axis[j].copy(), pos=m.jnt_pos[j].copy(), range=[lo, hi])
        parent = body
    parent.add_site(name=_EE_SITE, pos=m.site_pos[sid].copy(), quat=m.site_quat[sid].copy())
    out: mujoco.MjModel = spec.compile()
    # Joint order in the chain model must be the arm's order j0..j5.
    for k in range(len(jids)):
        if mujoco.mj_id2name(out, mujoco.mjtObj.mjOBJ_JOINT, k) != f"j{k}":
            raise IKError("the arm's joints are not in chain order")
    return out


class ArmIK:
    """Mink IK for one arm; targets relative to the `lift_top` site.

    `ArmIK(model, arm)` takes the robot model (a `YorModel` or its `mujoco.MjModel`) with joints
    `{arm}_joint1..6`, site `{arm}_ee` and site `lift_top`. `from_mjmodel` names them explicitly
    (e.g. the bare PiPER model). Joint ranges: the tighter of the model's and `limits`
    (default `JointLimits.piper()`); velocity limit `limits.v_max` per iteration of `IK_DT_S`.
    Not thread-safe (one mink configuration per instance).
    """

    def __init__(self, model: Any, arm: Arm, *, limits: JointLimits | None = None) -> None:
        if arm not in ("left", "right"):
            raise IKError(f"arm must be 'left' or 'right', got {arm!r}")
        m = _mj_model_of(model)
        self._setup(m, [f"{arm}_joint{i}" for i in range(1, 7)], f"{arm}_ee", "lift_top", limits)
        self.arm = arm

    @classmethod
    def from_mjmodel(
        cls,
        m: mujoco.MjModel,
        joint_names: list[str],
        ee_site: str,
        frame_site: str | None = None,
        *,
        limits: JointLimits | None = None,
    ) -> ArmIK:
        """IK on any model: `joint_names` in chain order, EE site, frame site (None = world)."""
        self = cls.__new__(cls)
        self._setup(m, joint_names, ee_site, frame_site, limits)
        self.arm = "left"
        return self

    def _setup(self, m: mujoco.MjModel, joint_names: list[str], ee_site: str,
               frame_site: str | None, limits: JointLimits | None) -> None:
        lim = JointLimits.piper() if limits is None else limits
        if lim.n != len(joint_names):
            raise IKError(f"limits have {lim.n} joints, the arm {len(joint_names)}")
        self.joint_names = list(joint_names)
        self.model = build_arm_chain_model(m, joint_names, ee_site, frame_site, lim)
        self.n = len(joint_names)
        self.q_min = np.array(self.model.jnt_range[:, 0])
        self.q_max = np.array(self.model.jnt_range[:, 1])
        self._conf = mink.Configuration(self.model)
        self._site = _name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, _EE_SITE)
        self._task = mink.FrameTask(_EE_SITE, "site", position_cost=_POS_COST,
                                    orientation_cost=_ROT_COST, lm_damping=_LM_DAMPING)
        self._limits: list[mink.Limit] = [
            mink.ConfigurationLimit(self.model, gain=0.95),
            mink.VelocityLimit(self.model, {f"j{k}": lim.v_max[k] for k in range(self.n)}),
        ]
        self._damping = 1e-4
        # Reach bound: joint 1's anchor is fixed in the frame, and the EE can be no farther from
        # it than the sum of the rigid distances anchor -> anchor -> ... -> site. A target beyond
        # is refused without iterating (an unreachable target otherwise costs ~30 iterations).
        d = self._conf.data
        mujoco.mj_kinematics(self.model, d)
        pts = [np.array(d.xanchor[k]) for k in range(self.n)]
        pts.append(np.array(d.site_xpos[self._site]))
        self.anchor0 = pts[0]
        self.reach_max_m = float(sum(np.linalg.norm(b - a) for a, b in itertools.pairwise(pts)))

    # -- kinematics --------------------------------------------------------------------------

    def fk(self, q: npt.ArrayLike) -> IKTarget:
        """EE pose relative to the lift top at joint angles q [rad] (6,)."""
        qa = self._vec("q", q)
        d = self._conf.data
        d.qpos[:] = qa
        mujoco.mj_kinematics(self.model, d)
        return IKTarget(np.array(d.site_xpos[self._site]), self._site_quat(d))

    def joint_velocity(self, q: npt.ArrayLike, twist: npt.ArrayLike,
                       damping: float = 1e-3) -> FloatArray:
        """Joint velocities [rad/s] (n,) giving the EE ``twist`` at ``q`` [rad] (n,): (vx, vy, vz)
        m/s and (wx, wy, wz) rad/s in the lift top's axes, by damped least squares on the
        site's Jacobian (``damping`` bounds the speeds near a singularity). No limit applied."""
        qa = self._vec("q", q)
        tw = np.asarray(twist, dtype=np.float64)
        if tw.shape != (6,) or not np.all(np.isfinite(tw)):
            raise IKError(f"twist must be finite with shape (6,). Got: {tw!r}")
        m, d = self.model, self._conf.data
        d.qpos[:] = qa
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jac = np.empty((6, m.nv))
        mujoco.mj_jacSite(m, d, jac[:3], jac[3:], self._site)
        jj = jac @ jac.T + (damping * damping) * np.eye(6)
        out: FloatArray = jac.T @ np.linalg.solve(jj, tw)
        return out

    def _site_quat(self, d: mujoco.MjData) -> FloatArray:
        out = np.zeros(4)
        mujoco.mju_mat2Quat(out, d.site_xmat[self._site])
        return out

    def _vec(self, name: str, x: npt.ArrayLike) -> FloatArray:
        a = np.array(x, dtype=np.float64)
        if a.shape != (self.n,) or not np.all(np.isfinite(a)):
            raise IKError(f"{name} must be finite with shape ({self.n},). Got: {a!r}")
        return a

    def _errors(self, target: IKTarget) -> tuple[float, float]:
        d = self._conf.data
        pos_err = float(np.linalg.norm(d.site_xpos[self._site] - target.pos))
        rot_err = quat_angle(self._site_quat(d), target.quat_wxyz)
        return pos_err, rot_err

    def _score(self, pos_err: float, rot_err: float) -> float:
        """The error as the task weighs it (what each QP step decreases), for progress checks."""
        return math.hypot(_POS_COST * pos_err, _ROT_COST * rot_err)

    # -- solve -------------------------------------------------------------------------------

    def solve(
        self,
        target: IKTarget | tuple[npt.ArrayLike, npt.ArrayLike],
        q_seed: npt.ArrayLike,
        max_iters: int = 50,
        tol_pos: float = TOL_POS_M,
        tol_rot_rad: float = TOL_ROT_RAD,
    ) -> IKResult:
        """Joint angles reaching `target` (IKTarget, or (pos (3,) [m], quat wxyz (4,))) from q_seed.

        q_seed [rad] (6,) is clipped into the limits first (a measured pose may sit a hair
        outside). The result is the best iterate by the task's weighted error (a converged one if
        any); `converged` when both errors are within their tolerances. A single seed can end in
        a local minimum for a far target: the caller may retry from other seeds.
        """
        tgt = target if isinstance(target, IKTarget) else IKTarget(
            np.asarray(target[0], dtype=np.float64), np.asarray(target[1], dtype=np.float64))
        if max_iters < 0:
            raise IKError(f"max_iters = {max_iters} must be >= 0")
        q = np.clip(self._vec("q_seed", q_seed), self.q_min, self.q_max)
        conf = self._conf
        conf.update(q)
        self._task.set_target(mink.SE3.from_rotation_and_translation(
            mink.SO3(tgt.quat_wxyz), tgt.pos))
        pos_err, rot_err = self._errors(tgt)
        if float(np.linalg.norm(tgt.pos - self.anchor0)) > self.reach_max_m + tol_pos:
            q.flags.writeable = False
            return IKResult(q, pos_err, rot_err, False, 0, "beyond reach")
        best_q, best = q.copy(), (pos_err, rot_err)
        best_score = self._score(pos_err, rot_err)
        since_best = 0
        it = 0
        reason = "max_iters"
        while it < max_iters and not (pos_err <= tol_pos and rot_err <= tol_rot_rad):
            vel = mink.solve_ik(conf, [self._task], IK_DT_S, "daqp", damping=self._damping,
                                limits=self._limits)
            conf.integrate_inplace(vel, IK_DT_S)
            it += 1
            pos_err, rot_err = self._errors(tgt)
            score = self._score(pos_err, rot_err)
            if score < best_score * (1.0 - _STALL_REL):
                since_best = 0
            else:
                since_best += 1
            if score < best_score or (pos_err <= tol_pos and rot_err <= tol_rot_rad):
                best_score, best_q, best = score, conf.q.copy(), (pos_err, rot_err)
            if since_best >= _STALL_ITERS:
                reason = "stalled"
                break
        q_out = np.clip(best_q, self.q_min, self.q_max)
        q_out.flags.writeable = False
        converged = best[0] <= tol_pos and best[1] <= tol_rot_rad
        return IKResult(q_out, best[0], best[1], converged, it,
                        "converged" if converged else reason)
