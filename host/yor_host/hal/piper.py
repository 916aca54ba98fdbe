"""AgileX PiPER arm driver over python-can: one arm per bus, step-based, never blocks.

``PiperDriver(bus, name, joint_limits)`` owns one ``can.BusABC`` (open it with
:func:`yor_host.hal.canbus.open_bus`). ``service(now)`` drains every frame waiting (non-blocking
``recv(timeout=0)``, no Notifier thread) and updates :class:`PiperState`: joint angles (0x2A5..7),
per-motor speed and current (0x251..6), per-motor voltage, temperatures and status bits incl. the
enabled bit (0x261..6), the arm status code and error bits (0x2A1), the gripper (0x2A8). Every
frame is stamped with the ``now`` of the ``service`` call that read it; ``age(now, group)`` is the
age of the *oldest* frame of a group (a group is as fresh as its stalest member), and
``is_stale(now, timeout)`` is what the supervisor watches (docs/safety.md: age, not exceptions).

Commands are single frame sends with a bounded send timeout (failures are counted, not raised):
``enable``/``disable``, ``set_mode_mit``/``set_mode_joint``, ``send_mit`` (six frames, one per
joint), ``send_joint_targets``, ``send_gripper``, ``emergency_stop``/``resume``. All encoding is
:mod:`yor_host.hal.piper_frames` (shared with the emulated arm): values are clamped to their
fields before encoding and every clamp is returned; NaN/inf are refused before anything is sent.

Safety notes (docs/safety.md, docs/protocols.md):

* **Disabling drops the arm.** A disabled (or e-stopped) PiPER falls under gravity, damped. The
  supervisor must only call :meth:`PiperDriver.disable` for an arm parked in a supported pose,
  and never as a reaction to a host-side fault: a stop holds pose with stiffness + gravity.
* The arm does not enforce limits reliably; :meth:`send_joint_targets` clamps to the
  ``joint_limits`` given here (the tighter of the SDK's and the model's), but the supervisor
  must check limits itself before commanding.
* ``resume`` (0x150 byte 0 = 2) is also the SDK's ResetPiper, which the SDK documents as
  cutting power: resume only a supported arm.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Final

import can

from yor_host.core.changes import Change
from yor_host.core.errors import RefusedError
from yor_host.hal import piper_frames as pf
from yor_host.hal.canbus import BusCounters, drain, send_counted
from yor_host.hal.piper_frames import PiperFrameError

MAX_FRAMES_PER_SERVICE: Final[int] = 10_000  # a flooding bus cannot hold service() forever
MIT_REFRESH_MAX_S: Final[float] = 0.5  # an unchanged MIT command is re-sent at least this often
N: Final[int] = pf.N_JOINTS

# Frame groups whose age is tracked, by name -> IDs.
GROUPS: Final[dict[str, tuple[int, ...]]] = {
    "status": (pf.ID_ARM_STATUS,),
    "joints": pf.ID_JOINT_FEEDBACK,
    "high_speed": pf.ID_HIGH_SPEED,
    "low_speed": pf.ID_LOW_SPEED,
    "gripper": (pf.ID_GRIPPER_FEEDBACK,),
}
# What is_stale() checks by default: everything a joint controller and supervisor rely on.
CONTROL_GROUPS: Final[tuple[str, ...]] = ("status", "joints", "high_speed", "low_speed")
FIELDS: Final[tuple[str, ...]] = ("q_ref", "qd_ref", "kp", "kd", "tau_ff")


# The MIT codec's field names -> send_mit's argument names (for error messages).
_MIT_FIELD_TO_ARG: Final[dict[str, str]] = dict(zip(pf.MIT_FIELD_NAMES, FIELDS, strict=True))


# Per feedback ID: the 0-based index of its first joint / its motor (the dispatch below already
# knows the frame's kind, so the handlers decode with the codec's layouts directly).
_JOINT_INDEX: Final[dict[int, int]] = {a: 2 * k for k, a in enumerate(pf.ID_JOINT_FEEDBACK)}
_MOTOR_INDEX: Final[dict[int, int]] = {a: k for k, a in enumerate(pf.ID_HIGH_SPEED)}


def _apply_joints(st: PiperState, arb: int, data: bytes | bytearray) -> None:
    if len(data) != pf.DLC:
        pf.decode_joint_feedback(arb, data)  # raises, naming the frame
    j = _JOINT_INDEX[arb]
    a, b = pf.JOINT_PAIR_LAYOUT.unpack(data)
    st.q[j] = a * pf.JOINT_SCALE_RAD
    st.q[j + 1] = b * pf.JOINT_SCALE_RAD


def _apply_high_speed(st: PiperState, arb: int, data: bytes | bytearray) -> None:
    if len(data) != pf.DLC:
        pf.decode_high_speed(arb, data)  # raises, naming the frame
    i = _MOTOR_INDEX[arb]
    s, c, p = pf.HIGH_SPEED_LAYOUT.unpack(data)
    st.high_speed[i] = pf.HighSpeedFeedback(i + 1, s, c, p)
    st.qd[i] = s * pf.SPEED_SCALE
    st.current[i] = c * pf.CURRENT_SCALE
    st.motor_position[i] = p * pf.HIGH_SPEED_POSITION_SCALE


def _apply_low_speed(st: PiperState, arb: int, data: bytes | bytearray) -> None:
    fb = pf.decode_low_speed(arb, data)
    st.low_speed[fb.motor - 1] = fb


def _apply_status(st: PiperState, arb: int, data: bytes | bytearray) -> None:
    st.status = pf.decode_arm_status(arb, data)


def _apply_gripper(st: PiperState, arb: int, data: bytes | bytearray) -> None:
    st.gripper = pf.decode_gripper_feedback(arb, data)


class PiperError(RefusedError):
    """A command refused before sending (bad lengths, NaN/inf, bad limits); names arm and field."""


@dataclass
class PiperStats(BusCounters):
    """The bus counters; ``foreign_frames`` counts frames that are not PiPER feedback (incl.
    extended IDs, error frames)."""

    bad_frames: int = 0  # a PiPER feedback ID with the wrong length
    mit_repeats_skipped: int = 0  # MIT commands equal to the last one sent, within the refresh


@dataclass
class PiperState:
    """The newest feedback of one arm (NaN / None until the first frame of each kind)."""

    q: list[float] = field(default_factory=lambda: [math.nan] * N)  # rad, 0x2A5..7
    qd: list[float] = field(default_factory=lambda: [math.nan] * N)  # rad/s, 0x251..6
    current: list[float] = field(default_factory=lambda: [math.nan] * N)  # A, 0x251..6
    motor_position: list[float] = field(default_factory=lambda: [math.nan] * N)  # 0x251..6
    high_speed: list[pf.HighSpeedFeedback | None] = field(default_factory=lambda: [None] * N)
    low_speed: list[pf.LowSpeedFeedback | None] = field(default_factory=lambda: [None] * N)
    status: pf.ArmStatusFeedback | None = None
    gripper: pf.GripperFeedback | None = None
    arrival: dict[int, float] = field(default_factory=dict)  # arb_id -> host time of arrival

    @property
    def enabled(self) -> list[bool]:
        """Per motor: the enabled bit of its newest low-speed frame (False until one arrives)."""
        return [m is not None and m.enabled for m in self.low_speed]

    @property
    def all_enabled(self) -> bool:
        return all(self.enabled)

    @property
    def any_enabled(self) -> bool:
        return any(self.enabled)

    @property
    def arm_status(self) -> int | None:
        return None if self.status is None else self.status.arm_status

    @property
    def arm_status_name(self) -> str | None:
        return None if self.status is None else self.status.arm_status_name

    @property
    def err_code(self) -> int | None:
        return None if self.status is None else self.status.err_code

    def errors(self) -> list[str]:
        """Arm status errors, joint limit / comm bits, and motor fault bits (empty if healthy)."""
        out = [] if self.status is None else self.status.errors()
        for m in self.low_speed:
            if m is not None and m.status & pf.LOW_SPEED_FAULT_MASK:
                out += [f"motor {m.motor} {f}" for f in m.faults]
        return out

    def arrival_s(self, group: str) -> float:
        """Arrival of the oldest frame of ``group`` (-inf if any of them never arrived)."""
        return self.oldest_arrival_s(GROUPS[group])

    def oldest_arrival_s(self, ids: Iterable[int]) -> float:
        """Arrival of the oldest of the frames ``ids`` (-inf if any of them never arrived)."""
        arrival = self.arrival
        oldest = math.inf
        for i in ids:
            t = arrival.get(i)
            if t is None:
                return -math.inf
            if t < oldest:
                oldest = t
        return oldest

    def age(self, now: float, group: str) -> float:
        return now - self.arrival_s(group)

    def frame_age(self, now: float, arb_id: int) -> float:
        return now - self.arrival.get(arb_id, -math.inf)


def _is_finite(v: object) -> bool:
    try:
        return math.isfinite(float(v))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return False


def _check_limits(name: str, limits: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    if len(limits) != N:
        raise PiperError(f"PiPER {name}: need {N} joint limits (lo, hi) in rad, got {len(limits)}")
    out = []
    for i, lim in enumerate(limits):
        lo, hi = float(lim[0]), float(lim[1])
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise PiperError(f"PiPER {name}: joint {i + 1} limits {lim!r} invalid (lo < hi, rad)")
        out.append((lo, hi))
    return out


# Feedback ID -> how it updates PiperState (one lookup per frame; every PiPER feedback ID).
_APPLY: Final[dict[int, Callable[[PiperState, int, bytes | bytearray], None]]] = {
    pf.ID_ARM_STATUS: _apply_status,
    **dict.fromkeys(pf.ID_JOINT_FEEDBACK, _apply_joints),
    **dict.fromkeys(pf.ID_HIGH_SPEED, _apply_high_speed),
    **dict.fromkeys(pf.ID_LOW_SPEED, _apply_low_speed),
    pf.ID_GRIPPER_FEEDBACK: _apply_gripper,
}
assert set(_APPLY) == pf.FEEDBACK_IDS


class PiperDriver:
    """One PiPER on its own CAN bus. ``name`` labels messages ("left", "right")."""

    def __init__(self, bus: can.BusABC, name: str, joint_limits: Sequence[tuple[float, float]],
                 tx_timeout_s: float = 0.002, mit_refresh_s: float = 0.0) -> None:
        if not (math.isfinite(mit_refresh_s) and 0.0 <= mit_refresh_s <= MIT_REFRESH_MAX_S):
            raise PiperError(f"PiPER {name}: mit_refresh_s = {mit_refresh_s!r} must be within "
                             f"0..{MIT_REFRESH_MAX_S} s")
        self.bus = bus
        self.name = name
        self.joint_limits = _check_limits(name, joint_limits)
        self.tx_timeout_s = tx_timeout_s
        self.state = PiperState()
        self.stats = PiperStats()
        self.now_s = -math.inf  # the newest service() time
        self.last_command_s: dict[str, float] = {}  # command name -> host time sent
        self.last_clamps: list[Change] = []  # clamps of the newest send_mit / send_joint_targets
        # A PiPER keeps executing its newest MIT command, so six frames byte for byte equal to the
        # last six sent are sent again only once ``mit_refresh_s`` has passed (0: every time):
        # a steady hold costs the bus 60 frames/s instead of 1200. Any other frame sent (a mode,
        # an enable: the arm may clear its MIT command) or a failed send forgets the last six.
        self.mit_refresh_s = mit_refresh_s
        self._mit_last: tuple[bytes, ...] | None = None
        # The last send_mit's values, frames and clamps: a hold repeats its command at 200 Hz,
        # and encoding is a function of the values alone.
        self._mit_memo: tuple[tuple[list[float], ...], Sequence[bytes], tuple[Change, ...]] | None
        self._mit_memo = None
        self._mit_cmd: pf.MitCommand | None = None  # the command object _mit_memo encodes
        self._mit_last_s = -math.inf

    # -- receiving ----------------------------------------------------------------------------

    def service(self, now: float) -> int:
        """Read and apply every frame waiting; returns how many were read. Never blocks."""
        self.now_s = now
        return drain(self.bus, self.handle, MAX_FRAMES_PER_SERVICE, self.stats, f"{self.name}: ")

    def handle(self, msg: can.Message, now: float | None = None) -> bool:
        """Apply one received frame, stamped ``now`` (default: the newest ``service`` time);
        False if it is not PiPER feedback (counted)."""
        if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            self.stats.foreign_frames += 1
            return False
        arb = msg.arbitration_id
        apply = _APPLY.get(arb)
        if apply is None:
            self.stats.foreign_frames += 1
            return False
        try:
            apply(self.state, arb, msg.data)
        except PiperFrameError as exc:
            self.stats.bad_frames += 1
            self.stats.last_error = f"{self.name}: {exc}"
            return False
        self.state.arrival[arb] = self.now_s if now is None else now
        return True

    # -- ages -------------------------------------------------------------------------------

    def age(self, now: float, group: str) -> float:
        """Age [s] of the oldest frame of ``group`` (see GROUPS); inf before the first."""
        return self.state.age(now, group)

    def ages(self, now: float) -> dict[str, float]:
        return {g: self.state.age(now, g) for g in GROUPS}

    def stale_groups(self, now: float, timeout: float,
                     groups: Iterable[str] = CONTROL_GROUPS) -> list[str]:
        return [g for g in groups if self.state.age(now, g) > timeout]

    def is_stale(self, now: float, timeout: float,
                 groups: Iterable[str] = CONTROL_GROUPS) -> bool:
        """True if any frame of ``groups`` is older than ``timeout`` s (or never arrived)."""
        return bool(self.stale_groups(now, timeout, groups))

    # -- sending ----------------------------------------------------------------------------

    def _send(self, enc: pf.Encoded) -> bool:
        return self._send_frame(enc.arb_id, enc.data)

    def _send_frame(self, arb_id: int, data: bytes) -> bool:
        return send_counted(self.bus, pf.to_message(arb_id, data), self.tx_timeout_s, self.stats,
                            f"{self.name}: ")

    def _sent(self, what: str, now: float, frames: Sequence[pf.Encoded]) -> bool:
        self._mit_last = None  # the arm may drop its MIT command: the next one goes out
        ok = all([self._send(f) for f in frames])  # send every frame even if one fails
        self.last_command_s[what] = now
        return ok

    def enable(self, now: float, motor: int = pf.ALL_MOTORS) -> bool:
        """Enable motor 1..6 or 7 = all. Success shows later as the enabled bits
        (``state.enabled``, from 0x261..0x266), not in the return value (which is the send)."""
        return self._sent("enable", now, [pf.encode_enable(True, motor)])

    def disable(self, now: float, motor: int = pf.ALL_MOTORS) -> bool:
        """Disable motor(s). **The arm falls** under gravity: only for an arm parked in a
        supported pose, never as a reaction to a fault (the supervisor decides)."""
        return self._sent("disable", now, [pf.encode_enable(False, motor)])

    def emergency_stop(self, now: float) -> bool:
        """0x150 e-stop: a damped fall, not a hold. The supervisor's stop holds pose instead."""
        return self._sent("emergency_stop", now, [pf.encode_estop(pf.EStop.STOP)])

    def resume(self, now: float) -> bool:
        """0x150 resume (clears the e-stop; the SDK's reset sends the same byte)."""
        return self._sent("resume", now, [pf.encode_resume()])

    def set_mode_mit(self, now: float, speed_pct: float = 0,
                     install_pos: int = pf.InstallPos.INVALID) -> list[Change]:
        """CAN control, move mode M, MIT byte 0xAD. Re-send it with the MIT stream (the SDK's
        demo does) if the arm drops out of MIT mode."""
        enc = pf.encode_mode_mit(speed_pct, install_pos)
        self._sent("mode_mit", now, [enc])
        return enc.clamps

    def set_mode_joint(self, now: float, speed_pct: float,
                       install_pos: int = pf.InstallPos.INVALID) -> list[Change]:
        """CAN control, move mode J (joint targets, the arm's own planner) at ``speed_pct``."""
        enc = pf.encode_mode_joint(speed_pct, install_pos)
        self._sent("mode_joint", now, [enc])
        return enc.clamps

    def send_mit(self, now: float, q_ref: Sequence[float], qd_ref: Sequence[float],
                 kp: Sequence[float], kd: Sequence[float],
                 tau_ff: Sequence[float]) -> list[Change]:
        """Six MIT frames (0x15A..0x15F): tau = kp (q_ref - q) + kd (qd_ref - qd) + tau_ff per
        joint on the arm. Every value is clamped to its field (tau_ff to +-8 N*m: a saturated
        feed-forward is reported, the caller lets kp carry the rest) and every clamp returned.
        Any NaN/inf or wrong length raises :class:`PiperError` and sends nothing."""
        cols = (q_ref, qd_ref, kp, kd, tau_ff)
        for fname, col in zip(FIELDS, cols, strict=True):
            if len(col) != N:
                raise PiperError(f"PiPER {self.name}: {fname} has {len(col)} values, need {N}")
        self._mit_cmd = None  # these values, not a command object's
        key = (list(q_ref), list(qd_ref), list(kp), list(kd), list(tau_ff))
        memo = self._mit_memo
        if memo is not None and memo[0] == key:  # the same values as the last call: the same
            data, clamps = memo[1], list(memo[2])  # frames and clamps (NaN never compares equal)
        else:
            try:  # one pass: every value checked finite, clamped (each clamp kept) and encoded
                data, clamps = pf.encode_mit_arm(q_ref, qd_ref, kp, kd, tau_ff)
            except PiperFrameError as exc:
                arg = _MIT_FIELD_TO_ARG.get(exc.field or "", exc.field)
                raise PiperError(f"PiPER {self.name}: joint {exc.joint} {arg} = {exc.value!r} "
                                 "refused (not a finite number); no MIT frame sent") from exc
            self._mit_memo = (key, data, tuple(clamps))
        self._send_mit_frames(now, data, clamps)
        return clamps

    def _send_mit_frames(self, now: float, data: Sequence[bytes], clamps: list[Change]) -> None:
        """The six encoded MIT frames out (each even after a failed one), unless they are
        the ones the arm already executes and the refresh period has not passed."""
        self.last_command_s["mit"] = now
        self.last_clamps = clamps
        frames = tuple(data)
        if frames == self._mit_last and now - self._mit_last_s < self.mit_refresh_s:
            self.stats.mit_repeats_skipped += 1  # the arm executes exactly these already
            return
        bus_send, timeout, message = self.bus.send, self.tx_timeout_s, can.Message
        stats = self.stats
        failed = False
        for arb_id, d in zip(pf.ID_MIT_CTRL, frames, strict=True):  # every frame, even after
            try:                                                     # a failed one
                bus_send(message(arbitration_id=arb_id, data=d, is_extended_id=False,
                                 dlc=pf.DLC), timeout=timeout)
            except (can.CanError, OSError, ValueError) as exc:
                stats.tx_errors += 1
                stats.last_error = f"{self.name}: send {arb_id:#05x} failed: {exc}"
                failed = True
            else:
                stats.tx_frames += 1
        self._mit_last, self._mit_last_s = (None, -math.inf) if failed else (frames, now)

    def send_mit_command(self, now: float, cmd: pf.MitCommand) -> list[Change]:
        """One arm's :class:`~yor_host.hal.piper_frames.MitCommand`: six MIT frames, exactly as
        :meth:`send_mit` with its five fields."""
        memo = self._mit_memo
        if cmd is self._mit_cmd and memo is not None:
            # The very command last encoded, its arrays read-only (checked when it was
            # taken): the same values, so the same frames and clamps (a held arm's stop sends
            # one command object every period).
            clamps = list(memo[2])
            self._send_mit_frames(now, memo[1], clamps)
            return clamps
        clamps = self.send_mit(now, cmd.q_ref.tolist(), cmd.qd_ref.tolist(), cmd.kp.tolist(),
                               cmd.kd.tolist(), cmd.tau_ff.tolist())
        if not any(a.flags.writeable for a in (cmd.q_ref, cmd.qd_ref, cmd.kp, cmd.kd,
                                                cmd.tau_ff)):
            self._mit_cmd = cmd  # its values cannot change: the next call may reuse them
        return clamps

    def send_joint_targets(self, now: float, q: Sequence[float]) -> list[Change]:
        """Joint-mode targets [rad] (0x155..0x157), clamped to ``joint_limits``; NaN refused."""
        if len(q) != N:
            raise PiperError(f"PiPER {self.name}: joint targets have {len(q)} values, need {N}")
        for j, v in enumerate(q):
            if not _is_finite(v):
                raise PiperError(f"PiPER {self.name}: joint {j + 1} q_target = {v!r} refused "
                                 "(not a finite number); nothing sent")
        frames = pf.encode_joint_targets(q, self.joint_limits)
        self._sent("joint_targets", now, frames)
        clamps = [c for f in frames for c in f.clamps]
        self.last_clamps = clamps
        return clamps

    def send_gripper(self, now: float, width_m: float, effort_nm: float,
                     code: int = pf.GripperCode.ENABLE, set_zero: bool = False) -> list[Change]:
        """The PiPER's own gripper (0x159); YOR's grippers are Dynamixels, so rarely used."""
        try:
            enc = pf.encode_gripper(width_m, effort_nm, code, set_zero)
        except PiperFrameError as exc:
            raise PiperError(f"PiPER {self.name}: {exc}") from exc
        self._sent("gripper", now, [enc])
        return enc.clamps
