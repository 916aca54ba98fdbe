"""One emulated AgileX PiPER's controller: the CAN frames it accepts, its control law, its feedback.

Every frame is decoded and encoded with :mod:`yor_host.hal.piper_frames`, the codec the host
driver uses (one definition per wire format, docs/protocols.md); no byte is packed by hand here.
:class:`EmulatedPiper` moves one arm of a :class:`hil_sim.piper.world.ArmWorld`;
:class:`hil_sim.piper.bus.EmulatedArms` drives both arms' controllers and the world tick by tick.

Behaviour, and where it is an assumption ([unconfirmed]: no primary source found):

* **Power-up**: every motor disabled (no torque, damped), control mode STANDBY, move mode P,
  arm status NORMAL.
* **Enable** ``0x471`` (motor 1..6 or 7 = all; flag 2 enable, 1 disable). A motor that becomes
  enabled holds the angle it has at that moment (its hold reference; clears its MIT command).
  A disabled motor applies zero torque and its joint gets ``disabled_damping`` (viscous, applied
  through the model's implicit damping): the arm sags under gravity, damped, as the real one
  falls [damping values: estimate]. The enabled state is reported in bit 6 of the motor's
  ``0x261..0x266`` status byte, the bit the SDK's ``EnablePiper`` checks.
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
* **E-stop** ``0x150`` byte 0 = 1: every motor stops applying torque and is damped (a damped
  fall); arm status EMERGENCY_STOP; motion commands ignored; the enabled bits stay as
  they were [unconfirmed]. Byte 0 = 2 (resume, also the SDK's ``ResetPiper``, which the SDK
  documents as "loses power immediately and falls, clears all errors and internal flags"):
  clears the e-stop and injected errors, disables every motor, control mode back to STANDBY.
* **Gripper** ``0x159``: YOR's grippers are Dynamixels, not the stock gripper. The frame is
  accepted and answered with one ``0x2A8`` carrying the commanded width, zero effort and the
  enabled bit for codes ENABLE / ENABLE_CLEAR_ERROR; with ``gripper_feedback=True`` that frame
  is also sent at the status rate.
* **Feedback** (rates [unconfirmed], chosen as realistic): ``0x2A1`` status and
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
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Final

import can
import numpy as np
import numpy.typing as npt

from hil_sim.piper.world import ArmWorld, FloatArray, PiperEmulatorError, check_arm, check_vector
from yor_host.arm.model import Arm
from yor_host.hal import piper_frames as pf

N: Final[int] = pf.N_JOINTS

DEFAULT_STATUS_PERIOD_S: Final[float] = 0.005  # 0x2A1 + 0x2A5..0x2A7, ~200 Hz
DEFAULT_HIGH_SPEED_PERIOD_S: Final[float] = 0.005  # 0x251..0x256, ~200 Hz
DEFAULT_LOW_SPEED_PERIOD_S: Final[float] = 0.1  # 0x261..0x266, ~10 Hz

# The arm's own joint range: piper-sdk's limits, in rad.
ARM_JOINT_LIMITS_DEG: Final[tuple[tuple[float, float], ...]] = (
    (-150.0, 150.0), (0.0, 180.0), (-170.0, 0.0), (-100.0, 100.0), (-70.0, 70.0), (-120.0, 120.0))
ARM_JOINT_LIMITS_RAD: Final[tuple[tuple[float, float], ...]] = tuple(
    (math.radians(lo), math.radians(hi)) for lo, hi in ARM_JOINT_LIMITS_DEG)

# Viscous damping of a disabled / e-stopped joint [N*m*s/rad] [estimate]: the real arm falls,
# damped; with these the home-pose arm takes on the order of a second to fold.
# How far past its range a joint may rest before the emulated arm reports its angle limit: the
# softness of MuJoCo's limit constraint (measured: the unpowered left wrist of `yor sim`'s start
# pose resting on its end at -1.222 rad, range -1.22, which latched "joint 5 angle limit" on
# every start of `yor supervise --sim`).
LIMIT_SOFTNESS_RAD: Final[float] = 0.01
DISABLED_DAMPING: Final[tuple[float, ...]] = (2.0, 2.0, 2.0, 0.3, 0.3, 0.3)
# The emulated firmware's joint-mode PD (per joint) [project choice, not the vendor's gains].
J_MODE_KP: Final[tuple[float, ...]] = (150.0, 150.0, 150.0, 50.0, 50.0, 50.0)
J_MODE_KD: Final[tuple[float, ...]] = (10.0, 10.0, 10.0, 1.0, 1.0, 1.0)
J_MODE_MAX_SPEED_RADPS: Final[float] = 3.0  # joint speed at 100 % [estimate]
REACHED_TOLERANCE_RAD: Final[float] = math.radians(1.0)
TORQUE_CONSTANT_NM_PER_A: Final[float] = 1.0  # current feedback = torque / this [estimate]


def _as_slice(idx: npt.NDArray[np.intp]) -> slice | npt.NDArray[np.intp]:
    """``idx`` as the equivalent slice when its entries are consecutive, else itself."""
    if idx.size and bool(np.all(np.diff(idx) == 1)):
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx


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

    Driven by :class:`hil_sim.piper.bus.EmulatedArms` (``receive_all`` -> per tick ``control``
    -> world step -> ``publish``). ``bus`` may be None: the arm then receives and sends nothing
    (unpowered controller; its motors stay disabled and damped).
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
        self.arm: Arm = check_arm(arm)
        self._j = world.joints[self.arm]
        # The arm's entries in the world's vectors as slices where contiguous (views, not
        # copies: the 1 kHz control reads and writes them every tick).
        self._qs, self._ds, self._as = (_as_slice(self._j.qpos), _as_slice(self._j.dof),
                                        _as_slice(self._j.actuator))
        self.periods = {"status": status_period_s, "high_speed": high_speed_period_s,
                        "low_speed": low_speed_period_s}
        self._due = dict.fromkeys(self.periods, world.time_s)
        self.disabled_damping = check_vector("disabled_damping", disabled_damping)
        self.j_kp = check_vector("j_mode_kp", j_mode_kp)
        self.j_kd = check_vector("j_mode_kd", j_mode_kd)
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
        elif isinstance(cmd, pf.MitJointCommand):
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

    def _mit(self, cmd: pf.MitJointCommand) -> None:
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
        q = d.qpos[self._qs]
        qd = d.qvel[self._ds]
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
        c = self.mit_cmd
        has = ~np.isnan(c[:, 0]) if self.mit else None
        if has is not None and has.all():  # every joint on its MIT command (the usual case)
            tau = c[:, 2] * (c[:, 0] - q) + c[:, 3] * (c[:, 1] - qd) + c[:, 4]
        else:
            tau = (d.qfrc_bias[self._ds] + self.j_kp * (self.q_ref - q)
                   + self.j_kd * (self.qd_ref - qd))
            if has is not None and has.any():
                tau_mit = c[:, 2] * (c[:, 0] - q) + c[:, 3] * (c[:, 1] - qd) + c[:, 4]
                tau = np.where(has, tau_mit, tau)
        lim = j.torque_limit
        sat = np.abs(tau) > lim
        if sat.any():
            for i in np.flatnonzero(sat & ~limp):
                self.stats.torque_saturations[int(i)] += 1
            tau = np.minimum(np.maximum(tau, -lim), lim)
        if limp.any():
            tau = np.where(limp, 0.0, tau)
        self.tau = tau
        d.ctrl[self._as] = tau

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
        """The status frame's angle-limit bits: a joint beyond its range by more than
        ``LIMIT_SOFTNESS_RAD`` (MuJoCo's joint-limit constraint is soft: a joint pressed against
        its end, e.g. an unpowered wrist under gravity, rests a few mrad past it, where the
        real joint's stop holds it at its limit)."""
        qq = self.world.q(self.arm) if q is None else q
        tol = LIMIT_SOFTNESS_RAD
        flags: npt.NDArray[np.bool_] = (qq < self.limits_lo - tol) | (qq > self.limits_hi + tol)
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


__all__ = [
    "ARM_JOINT_LIMITS_DEG", "ARM_JOINT_LIMITS_RAD", "DEFAULT_HIGH_SPEED_PERIOD_S",
    "DEFAULT_LOW_SPEED_PERIOD_S", "DEFAULT_STATUS_PERIOD_S", "DISABLED_DAMPING",
    "J_MODE_KD", "J_MODE_KP", "J_MODE_MAX_SPEED_RADPS", "REACHED_TOLERANCE_RAD",
    "TORQUE_CONSTANT_NM_PER_A", "EmulatedPiper", "EmulatedPiperStats",
]
