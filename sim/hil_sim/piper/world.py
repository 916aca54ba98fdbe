"""The MuJoCo world both emulated PiPERs move: the device model and its physics.

:class:`ArmWorld` — one ``MjModel``/``MjData`` of YOR in its scene
(:func:`hil_sim.scene.build_scene`: the room, the robot's MJCF from the host's package data, the
box) shared by both arms, stepped at 1 kHz (the scene's 2 ms step is overridden). Arm joints are
driven through the model's ``motor`` actuators (joint torque, N*m; their ``ctrlrange`` is the
motor torque limit [estimate, from the model]); the lift and the planar base are the model's
stiff position servos (``set_lift_travel``); external pushes go into ``qfrc_applied`` via
``mj_applyFT`` (:meth:`ArmWorld.push`). The world knows nothing of CAN:
:mod:`hil_sim.piper.arm` reads and writes it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from os import PathLike
from typing import Final

import mujoco
import numpy as np
import numpy.typing as npt

from hil_sim.scene import build_scene, compile_scene, scene_spec
from yor_host.arm.model import ARM_DOF, ARMS, Arm
from yor_host.core.errors import RefusedError

FloatArray = npt.NDArray[np.float64]

DEFAULT_TIMESTEP_S: Final[float] = 0.001  # the world and the arm's control tick: 1 kHz
DEFAULT_LIFT_TRAVEL_M: Final[float] = 0.30


class PiperEmulatorError(RefusedError):
    """A bad argument for the emulator (arm name, body/site name, shape, time)."""


def check_arm(arm: str) -> Arm:
    """``arm`` as an :data:`~yor_host.arm.model.Arm`, or :class:`PiperEmulatorError`."""
    if arm == "left":
        return "left"
    if arm == "right":
        return "right"
    raise PiperEmulatorError(f"arm must be 'left' or 'right', got {arm!r}")


def check_vector(name: str, v: Sequence[float] | FloatArray, n: int = ARM_DOF) -> FloatArray:
    """``v`` as ``n`` finite float64s, or :class:`PiperEmulatorError` naming ``name``."""
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (n,) or not np.isfinite(a).all():
        raise PiperEmulatorError(f"{name} must be {n} finite numbers, got {v!r}")
    return a


@dataclass(frozen=True)
class ArmJoints:
    """Where one arm lives in the world's vectors, and its motors' torque limits."""

    qpos: npt.NDArray[np.intp]
    dof: npt.NDArray[np.intp]
    actuator: npt.NDArray[np.intp]
    torque_limit: FloatArray  # N*m per joint (the motor actuators' ctrlrange)
    base_damping: FloatArray  # the model's own joint damping


@dataclass
class Push:
    """An external force [N, world frame] on a body at a point, for ``[start_s, end_s)``."""

    arm: Arm
    target: str  # the body or site name it resolved to
    body: int
    site: int | None  # the force acts at this site; at the body's centre of mass if None
    force: FloatArray
    start_s: float
    end_s: float

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.end_s


class ArmWorld:
    """YOR's MuJoCo world shared by both emulated arms; see the module docstring.

    ``robot_model_path``: the robot's MJCF the scene attaches (default the host's, which the host
    side always uses), e.g. a variant without the park rests in a test. ``scene_extra``: called
    with the scene's spec before it is compiled, to add static things (the recycling task's bin).

    Not thread-safe by itself: :class:`hil_sim.piper.bus.EmulatedArms` serialises access with its
    lock.
    """

    def __init__(self, robot_model_path: str | PathLike[str] | None = None, *,
                 timestep_s: float = DEFAULT_TIMESTEP_S,
                 lift_travel_m: float = DEFAULT_LIFT_TRAVEL_M,
                 keyframe: str | None = "home",
                 scene_extra: Callable[[mujoco.MjSpec], None] | None = None) -> None:
        if not (math.isfinite(timestep_s) and timestep_s > 0.0):
            raise PiperEmulatorError(f"timestep_s must be > 0, got {timestep_s!r}")
        if scene_extra is None:
            m = build_scene(robot_model_path)
        else:  # static things added to the scene (e.g. hil_sim.recycle_scene's bin)
            spec = scene_spec(robot_model_path)
            scene_extra(spec)
            m = compile_scene(spec)
        m.opt.timestep = timestep_s
        self.model = m
        self.data = mujoco.MjData(m)
        d = self.data
        if keyframe is not None:
            k = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, keyframe))
            if k < 0:
                raise PiperEmulatorError(f"model has no keyframe {keyframe!r}")
            mujoco.mj_resetDataKeyframe(m, d, k)

        def named(kind: mujoco.mjtObj, name: str) -> int:
            i = int(mujoco.mj_name2id(m, kind, name))
            if i < 0:
                raise PiperEmulatorError(f"model has no {kind.name} {name!r}")
            return i

        self.joints: dict[Arm, ArmJoints] = {}
        for arm in ARMS:
            jids = [named(mujoco.mjtObj.mjOBJ_JOINT, f"{arm}_joint{k}")
                    for k in range(1, ARM_DOF + 1)]
            aids = [named(mujoco.mjtObj.mjOBJ_ACTUATOR, f"{arm}_joint{k}")
                    for k in range(1, ARM_DOF + 1)]
            dof = np.array([m.jnt_dofadr[j] for j in jids], dtype=np.intp)
            self.joints[arm] = ArmJoints(
                qpos=np.array([m.jnt_qposadr[j] for j in jids], dtype=np.intp),
                dof=dof,
                actuator=np.array(aids, dtype=np.intp),
                torque_limit=np.array([min(abs(m.actuator_ctrlrange[a][0]),
                                           abs(m.actuator_ctrlrange[a][1])) for a in aids]),
                base_damping=m.dof_damping[dof].copy(),
            )
        self._gripper_act = {a: named(mujoco.mjtObj.mjOBJ_ACTUATOR, f"{a}_gripper") for a in ARMS}
        lift_j = named(mujoco.mjtObj.mjOBJ_JOINT, "lift")
        self._lift_qpos = int(m.jnt_qposadr[lift_j])
        self._lift_dof = int(m.jnt_dofadr[lift_j])
        self._lift_act = named(mujoco.mjtObj.mjOBJ_ACTUATOR, "lift")
        r = m.jnt_range[lift_j]
        self.lift_range_m = (float(r[0]), float(r[1]))
        self.pushes: list[Push] = []
        self._zero3 = np.zeros(3)
        self._point = np.zeros(3)
        self._steps = 0
        self._dt = timestep_s
        self._t0 = float(d.time)
        self.set_lift_travel(lift_travel_m, teleport=True)
        for arm in ARMS:
            d.ctrl[self.joints[arm].actuator] = 0.0
        mujoco.mj_forward(m, d)

    # -- time ------------------------------------------------------------------------------

    @property
    def timestep_s(self) -> float:
        return self._dt

    @property
    def time_s(self) -> float:
        """Simulated time [s] (whole steps since construction)."""
        return self._t0 + self._steps * self._dt

    def step(self) -> None:
        """One physics step: pushes active now go into ``qfrc_applied``, then ``mj_step``."""
        m, d = self.model, self.data
        t = self.time_s
        d.qfrc_applied[:] = 0.0
        if self.pushes:
            self.pushes = [p for p in self.pushes if p.end_s > t]
            for p in self.pushes:
                if p.active(t):
                    self._point[:] = (d.site_xpos[p.site] if p.site is not None
                                      else d.xipos[p.body])
                    mujoco.mj_applyFT(m, d, p.force, self._zero3, self._point, p.body,
                                      d.qfrc_applied)
        mujoco.mj_step(m, d)
        self._steps += 1

    # -- state -----------------------------------------------------------------------------

    def q(self, arm: Arm) -> FloatArray:
        """Joint angles J1..J6 [rad] (a copy)."""
        return np.array(self.data.qpos[self.joints[check_arm(arm)].qpos], dtype=np.float64)

    def qd(self, arm: Arm) -> FloatArray:
        """Joint speeds J1..J6 [rad/s] (a copy)."""
        return np.array(self.data.qvel[self.joints[check_arm(arm)].dof], dtype=np.float64)

    def bias(self, arm: Arm) -> FloatArray:
        """Gravity + Coriolis joint torques [N*m] at the current state (``qfrc_bias``)."""
        return np.array(self.data.qfrc_bias[self.joints[check_arm(arm)].dof], dtype=np.float64)

    def set_joint_torque(self, arm: Arm, tau: FloatArray) -> None:
        """Motor torques J1..J6 [N*m] for the next steps (the actuators clamp to their range)."""
        self.data.ctrl[self.joints[check_arm(arm)].actuator] = tau

    def set_joint_damping(self, arm: Arm, extra: FloatArray) -> None:
        """Extra viscous damping per joint [N*m*s/rad] on top of the model's (implicit)."""
        j = self.joints[check_arm(arm)]
        self.model.dof_damping[j.dof] = j.base_damping + extra

    def set_arm_pose(self, arm: Arm, q: Sequence[float] | FloatArray) -> None:
        """Teleport one arm to ``q`` [rad] at rest (set-up only, not physics)."""
        j = self.joints[check_arm(arm)]
        self.data.qpos[j.qpos] = check_vector("q", q)
        self.data.qvel[j.dof] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def set_gripper_torque(self, arm: Arm, tau_nm: float) -> None:
        """Torque on the custom gripper's jaw (the Dynamixel's job; 0 = jaw free)."""
        self.data.ctrl[self._gripper_act[check_arm(arm)]] = float(tau_nm)

    @property
    def lift_travel_m(self) -> float:
        return float(self.data.qpos[self._lift_qpos])

    def set_lift_travel(self, travel_m: float, *, teleport: bool = False) -> None:
        """Lift travel [m] over its range: the lift servo's setpoint; ``teleport`` also puts the
        lift there at rest at once (set-up)."""
        t = float(travel_m)
        lo, hi = self.lift_range_m
        if not (math.isfinite(t) and lo <= t <= hi):
            raise PiperEmulatorError(f"lift travel must be in [{lo}, {hi}] m, got {travel_m!r}")
        self.data.ctrl[self._lift_act] = t
        if teleport:
            self.data.qpos[self._lift_qpos] = t
            self.data.qvel[self._lift_dof] = 0.0
            mujoco.mj_forward(self.model, self.data)

    def site_pos(self, name: str) -> FloatArray:
        """World position of a site [m] (as of the last step)."""
        i = int(mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, name))
        if i < 0:
            raise PiperEmulatorError(f"model has no site {name!r}")
        return np.array(self.data.site_xpos[i], dtype=np.float64)

    # -- external forces -------------------------------------------------------------------

    def _resolve(self, arm: Arm, name: str) -> tuple[str, int, int | None]:
        m = self.model
        for cand in (f"{arm}_{name}", name):
            s = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, cand))
            if s >= 0:
                return cand, int(m.site_bodyid[s]), s
            b = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, cand))
            if b >= 0:
                return cand, b, None
        raise PiperEmulatorError(f"no site or body {name!r} (nor {arm}_{name!r}) in the model")

    def push(self, arm: Arm, body_or_site: str, force_xyz: Sequence[float],
             duration_s: float, *, start_s: float | None = None) -> Push:
        """Apply ``force_xyz`` [N, world frame] for ``duration_s`` from ``start_s`` (default:
        now). ``body_or_site`` is a site or body name, tried as ``"{arm}_{name}"`` first (so
        ``"ee"``, ``"flange"``, ``"link6"`` work); a site's force acts at the site, a body's at
        its centre of mass (``mj_applyFT`` into ``qfrc_applied``)."""
        a = check_arm(arm)
        f = check_vector("force_xyz", force_xyz, 3)
        dur = float(duration_s)
        if not (math.isfinite(dur) and dur > 0.0):
            raise PiperEmulatorError(f"duration_s must be > 0, got {duration_s!r}")
        t0 = self.time_s if start_s is None else float(start_s)
        target, body, site = self._resolve(a, body_or_site)
        p = Push(a, target, body, site, f, t0, t0 + dur)
        self.pushes.append(p)
        return p


__all__ = [
    "DEFAULT_LIFT_TRAVEL_M", "DEFAULT_TIMESTEP_S", "ArmJoints", "ArmWorld", "PiperEmulatorError",
    "Push", "check_arm", "check_vector",
]
