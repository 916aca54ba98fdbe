"""Emulated AgileX PiPER arms on python-can buses, moving YOR's two arms in one MuJoCo world.

Every frame is decoded and encoded with :mod:`yor_host.hal.piper_frames`, the codec the host
driver uses (ARCHITECTURE principle 4); no byte is packed by hand here.

* :class:`ArmWorld` — one ``MjModel``/``MjData`` of YOR (``hil_sim/models/yor.xml``) shared by
  both arms, stepped at 1 kHz (the model file's 2 ms step is overridden). Arm joints are driven
  through the model's ``motor`` actuators (joint torque, N*m; their ``ctrlrange`` is the motor
  torque limit [estimate, from the model]); the lift and the planar base are the model's stiff
  position servos (``set_lift_travel``); external pushes go into ``qfrc_applied`` via
  ``mj_applyFT`` (:meth:`ArmWorld.push`).
* :class:`EmulatedPiper` — one arm's controller on one bus: it accepts the frames a real PiPER
  accepts and publishes the feedback a real one sends.
* :class:`EmulatedArms` — both arms and the world with explicit time: ``step(now_s)`` reads every
  pending frame of both buses (non-blocking), runs 1 ms ticks (both arms' torques, one physics
  step, feedback that fell due) up to ``now_s``.
* :class:`EmulatedArmsThread` — a real-time wrapper (``start()`` / ``stop()``).

Behaviour, and where it is an assumption ([unconfirmed]: no primary source found):

* **Power-up**: every motor disabled (no torque, damped), control mode STANDBY, move mode P,
  arm status NORMAL.
* **Enable** ``0x471`` (motor 1..6 or 7 = all; flag 2 enable, 1 disable). A motor that becomes
  enabled holds the angle it has at that moment (its hold reference; clears its MIT command).
  A disabled motor applies zero torque and its joint gets ``disabled_damping`` (viscous, applied
  through the model's implicit damping): the arm sags under gravity, damped, as the real one
  falls (PROTOCOLS.md) [damping values: estimate]. The enabled state is reported in bit 6 of the
  motor's ``0x261..0x266`` status byte, the bit the SDK's ``EnablePiper`` checks.
* **Mode** ``0x151``: control mode CAN (1) is the only one in which motion commands act; in any
  other control mode enabled motors hold their reference and motion frames are ignored
  (counted) [unconfirmed]. MIT is selected by byte 3 = ``0xAD`` with move mode M (4) — or J (1):
  the SDK ships demos with both (``V2_piper_ctrl_joint_mit.py``: ``(1, 4, 0, 0xAD)``,
  ``piper_set_mit.py``: ``(1, 1, 0, 0xAD)``). Move mode J without ``0xAD`` is joint-target mode.
  Move mode M without ``0xAD`` and the Cartesian modes (P, L, C, CPV) are not emulated: the
  frame is refused (counted in ``unsupported_modes``) and the previous mode stays. A 0x151 that
  changes control mode, move mode or MIT selection re-arms the hold: each enabled joint holds
  where it is until a command for it arrives; re-sending the current mode (the SDK's MIT demo
  does so with every command) changes nothing but the speed %.
* **MIT** ``0x15A..0x15F`` (in MIT mode): per joint ``tau = kp (q_ref - q) + kd (qd_ref - qd) +
  tau_ff`` with the decoded (quantised) fields, evaluated every 1 ms tick on the simulated joint
  state, clamped to the motor torque limit (each clamped tick counted per joint in
  ``stats.torque_saturations``). A frame with a wrong checksum is ignored and counted
  (``stats.bad_checksum``). The last command stays in force when commands stop arriving: the
  SDK documents no command timeout for the arm, so none is emulated. A joint with no MIT command
  since the mode was entered holds its reference (below).
* **Joint targets** ``0x155..0x157`` (in J mode): the arm's own position controller, an
  idealised stand-in for the firmware's planner: a reference moving towards the target at
  ``speed % x j_mode_max_speed_radps`` (speed 0 holds), tracked by PD with exact gravity and
  Coriolis compensation from the world itself (the real arm's own compensation would be wrong
  for YOR's 45 degree mounts; the emulator does not model that). A target outside the arm's
  joint range (the SDK's limits, :data:`ARM_JOINT_LIMITS_RAD`) is clamped to it and the arm
  status becomes TARGET_EXCEEDS_LIMIT until an in-range target arrives. Motion status REACHED
  when every joint is within ``reached_tolerance_rad`` of its target. The hold of an enabled
  joint (power-up, mode changes, enabling) is this controller with the reference fixed.
* **E-stop** ``0x150`` byte 0 = 1: every motor stops applying torque and is damped (a damped fall,
  PROTOCOLS.md); arm status EMERGENCY_STOP; motion commands ignored; the enabled bits stay as
  they were [unconfirmed]. Byte 0 = 2 (resume, also the SDK's ``ResetPiper``, which the SDK
  documents as "loses power immediately and falls, clears all errors and internal flags"):
  clears the e-stop and injected errors, disables every motor, control mode back to STANDBY.
* **Gripper** ``0x159``: YOR's grippers are Dynamixels, not the stock gripper. The frame is
  accepted and answered with one ``0x2A8`` carrying the commanded width, zero effort and the
  enabled bit for codes ENABLE / ENABLE_CLEAR_ERROR; with ``gripper_feedback=True`` that frame
  is also sent at the status rate.
* **Feedback** (rates [unconfirmed]; the brief's "realistic rates"): ``0x2A1`` status and
  ``0x2A5..0x2A7`` joint angles every ``status_period_s`` (5 ms, 200 Hz); ``0x251..0x256``
  high-speed (speed, current = torque / ``torque_constant_nm_per_a`` [estimate: 1 N*m/A], position
  in the project's 0.001 rad reading) every ``high_speed_period_s`` (5 ms); ``0x261..0x266``
  low-speed (``voltage_v``, temperatures, status with bit 6 = enabled, bus current 0) every
  ``low_speed_period_s`` (100 ms, 10 Hz). The status frame carries control mode, arm status,
  mode feedback (the move mode), motion status and the joint-limit bits (byte 6: joint i beyond
  :data:`ARM_JOINT_LIMITS_RAD`) and communication-error bits (byte 7).
* **Status codes emulated**, from the SDK's ArmStatus enum: NORMAL, EMERGENCY_STOP,
  TARGET_EXCEEDS_LIMIT and, by fault injection only (:meth:`EmulatedPiper.inject_comm_error`),
  JOINT_COMM_ERROR: the joint goes limp (damped, as if unpowered) [assumption], its error bit is
  set, and its motor's 0x251/0x261 frames stop (the controller cannot hear the motor).
  :meth:`EmulatedPiper.inject_status` forces any other code. A host command timeout is not an
  arm status in the SDK, so stopped MIT commands raise none.
* Frames the arm does not emulate (the SDK's parameter queries 0x472, 0x475, 0x4AF sent by its
  ``PiperInit``, end-pose commands, extended IDs) are ignored and counted (``unknown_frames``).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Final

import can
import mujoco
import numpy as np
import numpy.typing as npt

from hil_sim.realtime import RealTimeStepper
from yor_host.arm.model import ARMS, Arm, default_model_path
from yor_host.hal import piper_frames as pf

FloatArray = npt.NDArray[np.float64]
N: Final[int] = pf.N_JOINTS

DEFAULT_TIMESTEP_S: Final[float] = 0.001  # the world and the arm's control tick: 1 kHz
DEFAULT_STATUS_PERIOD_S: Final[float] = 0.005  # 0x2A1 + 0x2A5..0x2A7, ~200 Hz
DEFAULT_HIGH_SPEED_PERIOD_S: Final[float] = 0.005  # 0x251..0x256, ~200 Hz
DEFAULT_LOW_SPEED_PERIOD_S: Final[float] = 0.1  # 0x261..0x266, ~10 Hz
DEFAULT_LIFT_TRAVEL_M: Final[float] = 0.30

# The arm's own joint range: the SDK's limits (PROTOCOLS.md), in rad.
ARM_JOINT_LIMITS_DEG: Final[tuple[tuple[float, float], ...]] = (
    (-150.0, 150.0), (0.0, 180.0), (-170.0, 0.0), (-100.0, 100.0), (-70.0, 70.0), (-120.0, 120.0))
ARM_JOINT_LIMITS_RAD: Final[tuple[tuple[float, float], ...]] = tuple(
    (math.radians(lo), math.radians(hi)) for lo, hi in ARM_JOINT_LIMITS_DEG)

# Viscous damping of a disabled / e-stopped joint [N*m*s/rad] [estimate]: the real arm falls,
# damped; with these the home-pose arm takes on the order of a second to fold.
DISABLED_DAMPING: Final[tuple[float, ...]] = (2.0, 2.0, 2.0, 0.3, 0.3, 0.3)
# The emulated firmware's joint-mode PD (per joint) [project choice, not the vendor's gains].
J_MODE_KP: Final[tuple[float, ...]] = (150.0, 150.0, 150.0, 50.0, 50.0, 50.0)
J_MODE_KD: Final[tuple[float, ...]] = (10.0, 10.0, 10.0, 1.0, 1.0, 1.0)
J_MODE_MAX_SPEED_RADPS: Final[float] = 3.0  # joint speed at 100 % [estimate]
REACHED_TOLERANCE_RAD: Final[float] = math.radians(1.0)
TORQUE_CONSTANT_NM_PER_A: Final[float] = 1.0  # current feedback = torque / this [estimate]


class PiperEmulatorError(ValueError):
    """A bad argument for the emulator (arm name, body/site name, shape, time)."""


def _arm(arm: str) -> Arm:
    if arm == "left":
        return "left"
    if arm == "right":
        return "right"
    raise PiperEmulatorError(f"arm must be 'left' or 'right', got {arm!r}")


def _vec(name: str, v: Sequence[float] | FloatArray, n: int = N) -> FloatArray:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (n,) or not np.isfinite(a).all():
        raise PiperEmulatorError(f"{name} must be {n} finite numbers, got {v!r}")
    return a


# -- the world --------------------------------------------------------------------------------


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

    Not thread-safe by itself: :class:`EmulatedArms` serialises access with its lock.
    """

    def __init__(self, model_path: str | PathLike[str] | None = None, *,
                 timestep_s: float = DEFAULT_TIMESTEP_S,
                 lift_travel_m: float = DEFAULT_LIFT_TRAVEL_M,
                 keyframe: str | None = "home") -> None:
        if not (math.isfinite(timestep_s) and timestep_s > 0.0):
            raise PiperEmulatorError(f"timestep_s must be > 0, got {timestep_s!r}")
        path = Path(model_path) if model_path is not None else default_model_path()
        m = mujoco.MjModel.from_xml_path(str(path))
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
            jids = [named(mujoco.mjtObj.mjOBJ_JOINT, f"{arm}_joint{k}") for k in range(1, N + 1)]
            aids = [named(mujoco.mjtObj.mjOBJ_ACTUATOR, f"{arm}_joint{k}")
                    for k in range(1, N + 1)]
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
        return np.array(self.data.qpos[self.joints[_arm(arm)].qpos], dtype=np.float64)

    def qd(self, arm: Arm) -> FloatArray:
        """Joint speeds J1..J6 [rad/s] (a copy)."""
        return np.array(self.data.qvel[self.joints[_arm(arm)].dof], dtype=np.float64)

    def bias(self, arm: Arm) -> FloatArray:
        """Gravity + Coriolis joint torques [N*m] at the current state (``qfrc_bias``)."""
        return np.array(self.data.qfrc_bias[self.joints[_arm(arm)].dof], dtype=np.float64)

    def set_joint_torque(self, arm: Arm, tau: FloatArray) -> None:
        """Motor torques J1..J6 [N*m] for the next steps (the actuators clamp to their range)."""
        self.data.ctrl[self.joints[_arm(arm)].actuator] = tau

    def set_joint_damping(self, arm: Arm, extra: FloatArray) -> None:
        """Extra viscous damping per joint [N*m*s/rad] on top of the model's (implicit)."""
        j = self.joints[_arm(arm)]
        self.model.dof_damping[j.dof] = j.base_damping + extra

    def set_arm_pose(self, arm: Arm, q: Sequence[float] | FloatArray) -> None:
        """Teleport one arm to ``q`` [rad] at rest (set-up only, not physics)."""
        j = self.joints[_arm(arm)]
        self.data.qpos[j.qpos] = _vec("q", q)
        self.data.qvel[j.dof] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def set_gripper_torque(self, arm: Arm, tau_nm: float) -> None:
        """Torque on the custom gripper's jaw (the Dynamixel's job; 0 = jaw free)."""
        self.data.ctrl[self._gripper_act[_arm(arm)]] = float(tau_nm)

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
        a = _arm(arm)
        f = _vec("force_xyz", force_xyz, 3)
        dur = float(duration_s)
        if not (math.isfinite(dur) and dur > 0.0):
            raise PiperEmulatorError(f"duration_s must be > 0, got {duration_s!r}")
        t0 = self.time_s if start_s is None else float(start_s)
        target, body, site = self._resolve(a, body_or_site)
        p = Push(a, target, body, site, f, t0, t0 + dur)
        self.pushes.append(p)
        return p


# -- one arm ----------------------------------------------------------------------------------


@dataclass
class EmulatedPiperStats:
    frames_in: int = 0
    frames_out: int = 0
    send_errors: int = 0
    recv_errors: int = 0
    bad_checksum: int = 0  # MIT frames with a wrong 4-bit checksum (ignored)
    unknown_frames: int = 0  # IDs the emulator does not handle (ignored)
    bad_frames: int = 0  # a command ID with a wrong length
    ignored_commands: int = 0  # motion commands outside their mode / while e-stopped
    unsupported_modes: int = 0  # 0x151 asking for a mode that is not emulated
    mit_frames: int = 0
    joint_target_frames: int = 0
    gripper_frames: int = 0
    torque_saturations: list[int] = field(default_factory=lambda: [0] * N)  # ticks per joint
    last_error: str = ""


class EmulatedPiper:
    """One PiPER on ``bus`` moving arm ``arm`` of ``world``; see the module docstring.

    Driven by :class:`EmulatedArms` (``receive_all`` -> per tick ``control`` -> world step ->
    ``publish``). ``bus`` may be None: the arm then receives and sends nothing (unpowered
    controller; its motors stay disabled and damped).
    """

    def __init__(self, bus: can.BusABC | None, world: ArmWorld, arm: Arm = "left", *,
                 status_period_s: float = DEFAULT_STATUS_PERIOD_S,
                 high_speed_period_s: float = DEFAULT_HIGH_SPEED_PERIOD_S,
                 low_speed_period_s: float = DEFAULT_LOW_SPEED_PERIOD_S,
                 disabled_damping: Sequence[float] = DISABLED_DAMPING,
                 j_mode_kp: Sequence[float] = J_MODE_KP,
                 j_mode_kd: Sequence[float] = J_MODE_KD,
                 j_mode_max_speed_radps: float = J_MODE_MAX_SPEED_RADPS,
                 reached_tolerance_rad: float = REACHED_TOLERANCE_RAD,
                 torque_constant_nm_per_a: float = TORQUE_CONSTANT_NM_PER_A,
                 gripper_feedback: bool = False,
                 voltage_v: float = 24.0, driver_temp_c: float = 35.0,
                 motor_temp_c: float = 32.0, max_frames_per_step: int = 10_000) -> None:
        for name, v in (("status_period_s", status_period_s),
                        ("high_speed_period_s", high_speed_period_s),
                        ("low_speed_period_s", low_speed_period_s)):
            if not (math.isfinite(v) and v > 0.0):
                raise PiperEmulatorError(f"{name} must be > 0, got {v!r}")
        self.bus = bus
        self.world = world
        self.arm: Arm = _arm(arm)
        self._j = world.joints[self.arm]
        self.periods = {"status": status_period_s, "high_speed": high_speed_period_s,
                        "low_speed": low_speed_period_s}
        self._due = dict.fromkeys(self.periods, world.time_s)
        self.disabled_damping = _vec("disabled_damping", disabled_damping)
        self.j_kp = _vec("j_mode_kp", j_mode_kp)
        self.j_kd = _vec("j_mode_kd", j_mode_kd)
        self.j_max_speed = float(j_mode_max_speed_radps)
        self.reached_tol = float(reached_tolerance_rad)
        self.torque_constant = float(torque_constant_nm_per_a)
        self.gripper_feedback = gripper_feedback
        self.voltage_v = voltage_v
        self.driver_temp_c = driver_temp_c
        self.motor_temp_c = motor_temp_c
        self.max_frames_per_step = max_frames_per_step
        self.limits_lo = np.array([lo for lo, _ in ARM_JOINT_LIMITS_RAD])
        self.limits_hi = np.array([hi for _, hi in ARM_JOINT_LIMITS_RAD])
        self.stats = EmulatedPiperStats()
        # Arm state.
        self.enabled = np.zeros(N, dtype=bool)
        self.estopped = False
        self.ctrl_mode = int(pf.CtrlMode.STANDBY)
        self.move_mode = int(pf.MoveMode.P)
        self.mit = False
        self.speed_pct = 0
        self.install_pos = int(pf.InstallPos.INVALID)
        self.status_override: int | None = None
        self.comm_error = np.zeros(N, dtype=bool)
        self.target_exceeded = np.zeros(N, dtype=bool)  # newest target beyond the range
        # Per-joint control state: hold/J reference, J target, MIT command (NaN = none).
        q = world.q(self.arm)
        self.q_ref = q.copy()
        self.qd_ref = np.zeros(N)
        self.q_target = q.copy()
        self.mit_cmd = np.full((N, 5), np.nan)  # q, qd, kp, kd, tau per joint
        self.tau = np.zeros(N)  # the torque applied in the newest tick
        self.gripper: pf.GripperCommand | None = None
        self._damping_applied: FloatArray | None = None
        self._apply_damping()

    # -- fault injection -----------------------------------------------------------------

    def inject_comm_error(self, joint: int, on: bool = True) -> None:
        """Joint ``joint`` (1..6) loses its link to the arm's controller (see module docs)."""
        if not 1 <= joint <= N:
            raise PiperEmulatorError(f"joint {joint!r} out of range 1..{N}")
        self.comm_error[joint - 1] = on
        self._apply_damping()

    def inject_status(self, code: int | None) -> None:
        """Force the arm status code in 0x2A1 (None = the emulated status)."""
        if code is not None and not 0 <= int(code) <= 255:
            raise PiperEmulatorError(f"status code {code!r} is not a byte")
        self.status_override = None if code is None else int(code)

    # -- receiving -----------------------------------------------------------------------

    def receive_all(self) -> int:
        """Handle every frame waiting on the bus (non-blocking); returns how many."""
        if self.bus is None:
            return 0
        n = 0
        while n < self.max_frames_per_step:
            try:
                msg = self.bus.recv(timeout=0.0)
            except (can.CanError, OSError, ValueError) as exc:
                self.stats.recv_errors += 1
                self.stats.last_error = f"{self.arm}: receive failed: {exc}"
                break
            if msg is None:
                break
            n += 1
            self.handle(msg)
        return n

    def handle(self, msg: can.Message) -> None:
        """Apply one host frame (any frame on the bus; foreign ones are counted)."""
        st = self.stats
        st.frames_in += 1
        arb = msg.arbitration_id
        if (msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame
                or arb not in pf.COMMAND_IDS):
            st.unknown_frames += 1
            return
        try:
            cmd = pf.decode_command(arb, bytes(msg.data))
        except pf.PiperFrameError as exc:
            st.bad_frames += 1
            st.last_error = f"{self.arm}: {exc}"
            return
        if isinstance(cmd, pf.EnableCommand):
            self._enable(cmd)
        elif isinstance(cmd, pf.MotionCtrl1):
            self._motion_ctrl_1(cmd)
        elif isinstance(cmd, pf.ModeCommand):
            self._mode(cmd)
        elif isinstance(cmd, pf.MitCommand):
            self._mit(cmd)
        elif isinstance(cmd, pf.JointPair):
            self._joint_targets(cmd)
        elif isinstance(cmd, pf.GripperCommand):
            self._gripper(cmd)

    def _rehold(self, joints: Sequence[int] | npt.NDArray[np.intp]) -> None:
        """Joints (0-based) hold where they are now; their MIT commands are cleared."""
        q = self.world.q(self.arm)
        for i in joints:
            self.q_ref[i] = q[i]
            self.q_target[i] = q[i]
            self.qd_ref[i] = 0.0
            self.mit_cmd[i] = np.nan

    def _enable(self, cmd: pf.EnableCommand) -> None:
        if cmd.motor not in (*range(1, N + 1), pf.ALL_MOTORS) or cmd.flag not in (
                pf.EnableFlag.ENABLE, pf.EnableFlag.DISABLE):
            self.stats.bad_frames += 1
            self.stats.last_error = f"{self.arm}: enable frame motor {cmd.motor} flag {cmd.flag}"
            return
        idx = [m - 1 for m in cmd.motors]
        if cmd.enable:
            newly = [i for i in idx if not self.enabled[i]]
            self._rehold(newly)
            self.enabled[idx] = True
        else:
            self.enabled[idx] = False
        self._apply_damping()

    def _motion_ctrl_1(self, cmd: pf.MotionCtrl1) -> None:
        if cmd.estop == pf.EStop.STOP:
            self.estopped = True
        elif cmd.estop == pf.EStop.RESUME:
            self.estopped = False
            self.enabled[:] = False
            self.comm_error[:] = False
            self.status_override = None
            self.target_exceeded[:] = False
            self.ctrl_mode = int(pf.CtrlMode.STANDBY)
            self.mit = False
        self._apply_damping()

    def _mode(self, cmd: pf.ModeCommand) -> None:
        mit = cmd.mit_mode == pf.MitMode.MIT and cmd.move_mode in (pf.MoveMode.J, pf.MoveMode.M)
        joint = cmd.move_mode == pf.MoveMode.J and not mit
        if not (mit or joint):
            self.stats.unsupported_modes += 1
            self.stats.last_error = (f"{self.arm}: move mode {cmd.move_mode} with MIT byte "
                                     f"{cmd.mit_mode:#04x} is not emulated")
            return
        changed = (cmd.ctrl_mode != self.ctrl_mode or cmd.move_mode != self.move_mode
                   or mit != self.mit)
        self.ctrl_mode = cmd.ctrl_mode
        self.move_mode = cmd.move_mode
        self.mit = mit
        self.speed_pct = min(max(cmd.speed_pct, 0), 100)
        if cmd.install_pos != pf.InstallPos.INVALID:
            self.install_pos = cmd.install_pos  # recorded only: gravity is the world's
        if changed:
            self._rehold(range(N))

    def _accepts_motion(self, mit: bool) -> bool:
        ok = (not self.estopped and self.ctrl_mode == pf.CtrlMode.CAN and self.mit == mit)
        if not ok:
            self.stats.ignored_commands += 1
        return ok

    def _mit(self, cmd: pf.MitCommand) -> None:
        if not cmd.checksum_ok:
            self.stats.bad_checksum += 1
            self.stats.last_error = f"{self.arm}: MIT frame of joint {cmd.joint}: bad checksum"
            return
        if not self._accepts_motion(mit=True):
            return
        self.stats.mit_frames += 1
        self.mit_cmd[cmd.joint - 1] = (cmd.q, cmd.qd, cmd.kp, cmd.kd, cmd.tau)

    def _joint_targets(self, cmd: pf.JointPair) -> None:
        if not self._accepts_motion(mit=False):
            return
        self.stats.joint_target_frames += 1
        for j, q in zip(cmd.joints, cmd.q, strict=True):
            i = j - 1
            lo, hi = self.limits_lo[i], self.limits_hi[i]
            self.target_exceeded[i] = not lo <= q <= hi
            self.q_target[i] = min(max(q, lo), hi)

    def _gripper(self, cmd: pf.GripperCommand) -> None:
        self.stats.gripper_frames += 1
        self.gripper = cmd
        self._send([self._gripper_frame()])

    def _gripper_frame(self) -> can.Message:
        g = self.gripper
        on = g is not None and g.code in (pf.GripperCode.ENABLE, pf.GripperCode.ENABLE_CLEAR_ERROR)
        status = 1 << pf.GRIPPER_BITS["enabled"] if on else 0
        return pf.encode_gripper_feedback(0.0 if g is None else g.width_m, 0.0, status).message()

    # -- control -------------------------------------------------------------------------

    def _limp(self) -> npt.NDArray[np.bool_]:
        """Joints applying no torque (damped): disabled, e-stopped or unreachable."""
        limp: npt.NDArray[np.bool_] = ~self.enabled | self.comm_error
        if self.estopped:
            limp = np.ones(N, dtype=bool)
        return limp

    def _apply_damping(self) -> None:
        extra = np.where(self._limp(), self.disabled_damping, 0.0)
        if self._damping_applied is None or not np.array_equal(extra, self._damping_applied):
            self.world.set_joint_damping(self.arm, extra)
            self._damping_applied = extra

    def control(self, dt: float) -> None:
        """Compute and apply this tick's motor torques from the current joint state."""
        w, j = self.world, self._j
        d = w.data
        q = d.qpos[j.qpos]
        qd = d.qvel[j.dof]
        limp = self._limp()
        # Hold / joint mode: reference towards target at the speed %, PD + bias compensation.
        running = self.ctrl_mode == pf.CtrlMode.CAN and not self.mit and not self.estopped
        if running and self.speed_pct > 0:
            vmax = self.j_max_speed * self.speed_pct / 100.0
            lim_step = vmax * dt
            step = np.minimum(np.maximum(self.q_target - self.q_ref, -lim_step), lim_step)
            self.q_ref += step
            self.qd_ref = step / dt
        else:
            self.qd_ref[:] = 0.0
        tau = (d.qfrc_bias[j.dof] + self.j_kp * (self.q_ref - q)
               + self.j_kd * (self.qd_ref - qd))
        if self.mit:
            c = self.mit_cmd
            has = ~np.isnan(c[:, 0])
            if has.any():
                tau_mit = c[:, 2] * (c[:, 0] - q) + c[:, 3] * (c[:, 1] - qd) + c[:, 4]
                tau = np.where(has, tau_mit, tau)
        lim = j.torque_limit
        sat = np.abs(tau) > lim
        if sat.any():
            for i in np.flatnonzero(sat & ~limp):
                self.stats.torque_saturations[int(i)] += 1
            tau = np.minimum(np.maximum(tau, -lim), lim)
        tau = np.where(limp, 0.0, tau)
        self.tau = tau
        d.ctrl[j.actuator] = tau

    # -- feedback ------------------------------------------------------------------------

    def arm_status_code(self) -> int:
        if self.status_override is not None:
            return self.status_override
        if self.estopped:
            return int(pf.ArmStatus.EMERGENCY_STOP)
        if self.comm_error.any():
            return int(pf.ArmStatus.JOINT_COMM_ERROR)
        if self.target_exceeded.any():
            return int(pf.ArmStatus.TARGET_EXCEEDS_LIMIT)
        return int(pf.ArmStatus.NORMAL)

    def joint_limit_flags(self, q: FloatArray | None = None) -> npt.NDArray[np.bool_]:
        qq = self.world.q(self.arm) if q is None else q
        flags: npt.NDArray[np.bool_] = (qq < self.limits_lo) | (qq > self.limits_hi)
        return flags

    def _is_due(self, name: str, now_s: float) -> bool:
        if now_s + 1e-9 < self._due[name]:
            return False
        period = self.periods[name]
        while self._due[name] <= now_s + 1e-9:
            self._due[name] += period
        return True

    def publish(self, now_s: float) -> None:
        """Send the feedback frames due at ``now_s`` (after the tick's physics step)."""
        if self.bus is None:
            return
        status = self._is_due("status", now_s)
        high = self._is_due("high_speed", now_s)
        low = self._is_due("low_speed", now_s)
        if not (status or high or low):
            return
        w, j = self.world, self._j
        q = w.data.qpos[j.qpos].copy()
        out: list[can.Message] = []
        if status:
            reached = (not self.mit
                       and bool(np.all(np.abs(self.q_target - q) <= self.reached_tol)))
            out.append(pf.encode_arm_status(
                ctrl_mode=self.ctrl_mode, arm_status=self.arm_status_code(),
                mode_feed=self.move_mode,
                motion_status=pf.MotionStatus.REACHED if reached else pf.MotionStatus.NOT_REACHED,
                joint_limit=tuple(bool(b) for b in self.joint_limit_flags(q)),
                joint_comm_error=tuple(bool(b) for b in self.comm_error)).message())
            for k in (1, 3, 5):
                out.append(pf.encode_joint_feedback(k, float(q[k - 1]), float(q[k])).message())
            if self.gripper_feedback:
                out.append(self._gripper_frame())
        if high:
            qd = w.data.qvel[j.dof]
            for i in range(N):
                if not self.comm_error[i]:
                    out.append(pf.encode_high_speed(
                        i + 1, float(qd[i]), float(self.tau[i]) / self.torque_constant,
                        float(q[i])).message())
        if low:
            for i in range(N):
                if not self.comm_error[i]:
                    bits = pf.low_speed_status_bits(enabled=bool(self.enabled[i]))
                    out.append(pf.encode_low_speed(
                        i + 1, self.voltage_v, self.driver_temp_c, self.motor_temp_c,
                        bits).message())
        self._send(out)

    def _send(self, msgs: Sequence[can.Message]) -> None:
        if self.bus is None:
            return
        for msg in msgs:
            try:
                self.bus.send(msg)
                self.stats.frames_out += 1
            except (can.CanError, OSError, ValueError) as exc:
                self.stats.send_errors += 1
                self.stats.last_error = f"{self.arm}: send {msg.arbitration_id:#05x}: {exc}"


# -- both arms --------------------------------------------------------------------------------


class EmulatedArms:
    """Both emulated PiPERs and their world, with explicit time (see the module docstring).

    ``bus_left`` / ``bus_right`` may be None (that arm's controller is unpowered). Extra keyword
    arguments go to both :class:`EmulatedPiper` s.
    """

    def __init__(self, bus_left: can.BusABC | None, bus_right: can.BusABC | None,
                 world: ArmWorld | None = None, **piper_kwargs: object) -> None:
        self.world = world if world is not None else ArmWorld()
        self.lock = threading.RLock()
        self.arms: dict[Arm, EmulatedPiper] = {
            "left": EmulatedPiper(bus_left, self.world, "left", **piper_kwargs),  # type: ignore[arg-type]
            "right": EmulatedPiper(bus_right, self.world, "right", **piper_kwargs),  # type: ignore[arg-type]
        }
        self._requested_s = self.world.time_s
        self._t0 = self.world.time_s
        self.ticks = 0

    def __getitem__(self, arm: str) -> EmulatedPiper:
        return self.arms[_arm(arm)]

    @property
    def time_s(self) -> float:
        return self.world.time_s

    def advance(self, dt: float) -> None:
        """Run ``dt`` seconds of simulated time (see :meth:`step`)."""
        self.step(self._requested_s + dt)

    def step(self, now_s: float) -> None:
        """Read pending frames of both buses, then run whole 1 ms ticks up to ``now_s``: both
        arms' torques, one physics step, each arm's feedback that fell due. Frames read are
        applied at the current emulator time (the start of the interval); a remainder shorter
        than a tick runs at the next call."""
        if not math.isfinite(now_s):
            raise PiperEmulatorError(f"now_s must be finite, got {now_s!r}")
        with self.lock:
            if now_s < self._requested_s - 1e-12:
                raise PiperEmulatorError(f"time went backwards: {now_s} < {self._requested_s}")
            self._requested_s = now_s
            for a in self.arms.values():
                a.receive_all()
            dt = self.world.timestep_s
            target = math.floor((now_s - self._t0) / dt + 1e-6)
            arms = tuple(self.arms.values())
            while self.ticks < target:
                for a in arms:
                    a.control(dt)
                self.world.step()
                self.ticks += 1
                t = self.world.time_s
                for a in arms:
                    a.publish(t)

    def push(self, arm: Arm, body_or_site: str, force_xyz: Sequence[float],
             duration_s: float) -> Push:
        """An external force from now on (see :meth:`ArmWorld.push`)."""
        with self.lock:
            return self.world.push(arm, body_or_site, force_xyz, duration_s)


class EmulatedArmsThread(RealTimeStepper):
    """Runs :class:`EmulatedArms` in real time on a daemon thread.

    Every ``period_s`` of ``clock`` it calls ``arms.step`` with the elapsed time. When a step
    falls behind by more than ``max_lag_s`` the simulated clock slips (counted in ``overruns``)
    instead of running an ever longer catch-up.
    """

    def __init__(self, arms: EmulatedArms, period_s: float = 0.001,
                 clock: Callable[[], float] = time.monotonic, max_lag_s: float = 0.05) -> None:
        super().__init__(arms, period_s, name="emulated-arms", clock=clock, max_lag_s=max_lag_s)
        self.arms = arms


__all__ = [
    "ARM_JOINT_LIMITS_DEG", "ARM_JOINT_LIMITS_RAD", "DEFAULT_HIGH_SPEED_PERIOD_S",
    "DEFAULT_LIFT_TRAVEL_M", "DEFAULT_LOW_SPEED_PERIOD_S", "DEFAULT_STATUS_PERIOD_S",
    "DEFAULT_TIMESTEP_S", "DISABLED_DAMPING", "ArmJoints", "ArmWorld", "EmulatedArms",
    "EmulatedArmsThread", "EmulatedPiper", "EmulatedPiperStats", "PiperEmulatorError", "Push",
]
