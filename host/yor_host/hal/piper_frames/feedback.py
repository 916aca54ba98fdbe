"""PiPER arm -> host frames: arm status (0x2A1), motor feedback (high-speed 0x251..0x256,
low-speed 0x261..0x266), gripper (0x2A8), and :func:`decode_feedback` for any of them (with the
joint angles 0x2A5..0x2A7 of :mod:`~yor_host.hal.piper_frames.joints`).

Every decoder takes ``(arb_id, data)`` and returns a tuple in SI units (rad, rad/s, A, N*m,
degC, V, m) that also keeps the raw integers; the encoders are the emulated arm's.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Final, NamedTuple, NoReturn

from yor_host.core.changes import Change
from yor_host.hal.piper_frames.codec import (
    CURRENT_SCALE,
    GRIPPER_EFFORT_SCALE,
    GRIPPER_FEEDBACK_LAYOUT,
    GRIPPER_WIDTH_SCALE,
    HIGH_SPEED_LAYOUT,
    HIGH_SPEED_POSITION_SCALE,
    INT8,
    INT16,
    INT32,
    LOW_SPEED_LAYOUT,
    SPEED_SCALE,
    UINT16,
    VOLTAGE_SCALE,
    Encoded,
    PiperFrameError,
    check_byte,
    check_data,
    counts,
    joint_number,
    length_error,
)
from yor_host.hal.piper_frames.codes import (
    ENABLED_BIT,
    GRIPPER_BITS,
    LOW_SPEED_BITS,
    LOW_SPEED_FAULT_MASK,
    NON_ERROR_STATUSES,
    ArmStatus,
    CtrlMode,
    MotionStatus,
    MoveMode,
    TeachStatus,
    arm_status_name,
    enum_name,
)
from yor_host.hal.piper_frames.ids import (
    DLC,
    ID_ARM_STATUS,
    ID_GRIPPER_FEEDBACK,
    ID_HIGH_SPEED,
    ID_JOINT_FEEDBACK,
    ID_LOW_SPEED,
    N_JOINTS,
)
from yor_host.hal.piper_frames.joints import JointPair, decode_joint_feedback

_MOTOR_OF_HIGH_SPEED: Final[dict[int, int]] = {a: i + 1 for i, a in enumerate(ID_HIGH_SPEED)}
_MOTOR_OF_LOW_SPEED: Final[dict[int, int]] = {a: i + 1 for i, a in enumerate(ID_LOW_SPEED)}


_ERR_BITS: Final[int] = 0x3F3F  # err_code: bits 0..5 of byte 6 (limits) and byte 7 (comm)


def _bits6(byte: int) -> tuple[bool, bool, bool, bool, bool, bool]:
    return tuple(bool(byte & (1 << i)) for i in range(N_JOINTS))  # type: ignore[return-value]


class ArmStatusFeedback(NamedTuple):
    """0x2A1. ``err_code`` is bytes 6..7 big-endian: byte 6 bits 0..5 = joint 1..6 angle limit,
    byte 7 bits 0..5 = joint 1..6 communication error."""

    ctrl_mode: int
    arm_status: int
    mode_feed: int
    teach_status: int
    motion_status: int
    trajectory_num: int
    err_code: int

    @property
    def arm_status_name(self) -> str:
        return arm_status_name(self.arm_status)

    @property
    def ctrl_mode_name(self) -> str:
        return enum_name(CtrlMode, self.ctrl_mode)

    @property
    def mode_feed_name(self) -> str:
        return enum_name(MoveMode, self.mode_feed)

    @property
    def joint_limit(self) -> tuple[bool, bool, bool, bool, bool, bool]:
        return _bits6(self.err_code >> 8)

    @property
    def joint_comm_error(self) -> tuple[bool, bool, bool, bool, bool, bool]:
        return _bits6(self.err_code & 0xFF)

    @property
    def is_error(self) -> bool:
        """An arm status code that is an error, or any joint limit / comm-error bit set."""
        return self.arm_status not in NON_ERROR_STATUSES or bool(self.err_code & _ERR_BITS)

    def errors(self) -> list[str]:
        """Human-readable error list (empty when healthy)."""
        out: list[str] = []
        if not self.is_error:
            return out
        if self.arm_status not in NON_ERROR_STATUSES:
            out.append(f"arm status {self.arm_status_name}")
        out += [f"joint {i + 1} angle limit" for i, b in enumerate(self.joint_limit) if b]
        out += [f"joint {i + 1} communication error"
                for i, b in enumerate(self.joint_comm_error) if b]
        return out


def encode_arm_status(ctrl_mode: int = CtrlMode.CAN, arm_status: int = ArmStatus.NORMAL,
                      mode_feed: int = MoveMode.J, teach_status: int = TeachStatus.OFF,
                      motion_status: int = MotionStatus.REACHED, trajectory_num: int = 0,
                      joint_limit: Sequence[bool] = (), joint_comm_error: Sequence[bool] = (),
                      ) -> Encoded:
    """0x2A1 (the emulator's status frame)."""
    lim = sum(1 << i for i, b in enumerate(joint_limit) if b)
    com = sum(1 << i for i, b in enumerate(joint_comm_error) if b)
    vals = (ctrl_mode, arm_status, mode_feed, teach_status, motion_status, trajectory_num)
    if any(not 0 <= int(v) <= 255 for v in vals):
        raise PiperFrameError(f"PiPER status frame: a field of {vals} is not a byte")
    return Encoded(ID_ARM_STATUS, bytes((*(int(v) for v in vals), lim, com)), [])


def decode_arm_status(arb_id: int, data: bytes | bytearray) -> ArmStatusFeedback:
    if arb_id != ID_ARM_STATUS:
        raise PiperFrameError(f"{arb_id:#05x} is not the PiPER status frame 0x2A1")
    d = data
    if len(d) != DLC:
        check_data(arb_id, d)
    return ArmStatusFeedback(d[0], d[1], d[2], d[3], d[4], d[5], (d[6] << 8) | d[7])


def _refuse_motor_frame(motor: int | None, arb_id: int, data: bytes | bytearray,
                        kind: str) -> NoReturn:
    """PiperFrameError for a motor feedback frame whose ID is not one (``motor`` None) or whose
    length is not 8 (the decoders' slow path: their fast path makes no call)."""
    if motor is None:
        raise PiperFrameError(f"{arb_id:#05x} is not a PiPER {kind} feedback frame")
    raise length_error(arb_id, data)


class HighSpeedFeedback(NamedTuple):
    """0x251..0x256: motor speed, current, position of one motor."""

    motor: int  # 1..6
    speed_raw: int  # int16, 0.001 rad/s
    current_raw: int  # int16 (the SDK parses it signed), 0.001 A
    position_raw: int  # int32, see HIGH_SPEED_POSITION_SCALE

    @property
    def speed(self) -> float:
        """rad/s."""
        return self.speed_raw * SPEED_SCALE

    @property
    def current(self) -> float:
        """A."""
        return self.current_raw * CURRENT_SCALE

    @property
    def position(self) -> float:
        """rad, at the project's reading of the scale [unconfirmed]."""
        return self.position_raw * HIGH_SPEED_POSITION_SCALE


def encode_high_speed(motor: int, speed: float, current: float, position: float) -> Encoded:
    """0x251..0x256 from SI values (rad/s, A, rad), each saturated to its field."""
    m = joint_number(motor)
    cl: list[Change] = []
    s = counts(speed, SPEED_SCALE, *INT16, "speed", "speed_raw", m, cl, "x 0.001 rad/s")
    c = counts(current, CURRENT_SCALE, *INT16, "current", "current_raw", m, cl, "x 0.001 A")
    p = counts(position, HIGH_SPEED_POSITION_SCALE, *INT32, "position", "position_raw", m, cl,
               "x 0.001 rad")
    return Encoded(ID_HIGH_SPEED[m - 1], HIGH_SPEED_LAYOUT.pack(s, c, p), cl)


def decode_high_speed(arb_id: int, data: bytes | bytearray) -> HighSpeedFeedback:
    motor = _MOTOR_OF_HIGH_SPEED.get(arb_id)
    if motor is None or len(data) != DLC:
        _refuse_motor_frame(motor, arb_id, data, "high-speed")
    s, c, p = HIGH_SPEED_LAYOUT.unpack(data)
    return HighSpeedFeedback(motor, s, c, p)


class LowSpeedFeedback(NamedTuple):
    """0x261..0x266: voltage, temperatures, status bits, bus current of one motor."""

    motor: int  # 1..6
    voltage_raw: int  # uint16, 0.1 V
    driver_temp_c: int  # int16, 1 degC
    motor_temp_c: int  # int8, 1 degC
    status: int  # uint8 bits, LOW_SPEED_BITS
    bus_current_raw: int  # uint16, 0.001 A (0 on the 1.5 kg joint motors: not sampled)

    @property
    def voltage(self) -> float:
        """V."""
        return self.voltage_raw * VOLTAGE_SCALE

    @property
    def bus_current(self) -> float:
        """A."""
        return self.bus_current_raw * CURRENT_SCALE

    def bit(self, name: str) -> bool:
        return bool(self.status & (1 << LOW_SPEED_BITS[name]))

    @property
    def enabled(self) -> bool:
        return bool(self.status & ENABLED_BIT)

    @property
    def faults(self) -> tuple[str, ...]:
        """Names of the set status bits other than ``enabled``."""
        if not self.status & LOW_SPEED_FAULT_MASK:
            return ()
        return tuple(n for n, b in LOW_SPEED_BITS.items()
                     if n != "enabled" and self.status & (1 << b))


def low_speed_status_bits(enabled: bool = True, **flags: bool) -> int:
    """Status byte from names in LOW_SPEED_BITS (``enabled`` plus any faults)."""
    unknown = set(flags) - set(LOW_SPEED_BITS)
    if unknown:
        raise PiperFrameError(f"unknown PiPER motor status bits {sorted(unknown)}")
    bits = ENABLED_BIT if enabled else 0
    for name, on in flags.items():
        if on:
            bits |= 1 << LOW_SPEED_BITS[name]
    return bits


def encode_low_speed(motor: int, voltage: float, driver_temp_c: float, motor_temp_c: float,
                     status: int, bus_current: float = 0.0) -> Encoded:
    """0x261..0x266 from SI values (V, degC, degC, status byte, A), saturated to each field.
    An emulator must set the enabled bit (bit 6) or the SDK's enable never succeeds."""
    m = joint_number(motor)
    cl: list[Change] = []
    v = counts(voltage, VOLTAGE_SCALE, *UINT16, "voltage", "voltage_raw", m, cl, "x 0.1 V")
    td = counts(driver_temp_c, 1.0, *INT16, "driver_temp", "driver_temp_c", m, cl, "degC")
    tm = counts(motor_temp_c, 1.0, *INT8, "motor_temp", "motor_temp_c", m, cl, "degC")
    ib = counts(bus_current, CURRENT_SCALE, *UINT16, "bus_current", "bus_current_raw", m, cl,
                "x 0.001 A")
    check_byte(status, f"PiPER motor {m} status")
    return Encoded(ID_LOW_SPEED[m - 1], LOW_SPEED_LAYOUT.pack(v, td, tm, status, ib), cl)


def decode_low_speed(arb_id: int, data: bytes | bytearray) -> LowSpeedFeedback:
    motor = _MOTOR_OF_LOW_SPEED.get(arb_id)
    if motor is None or len(data) != DLC:
        _refuse_motor_frame(motor, arb_id, data, "low-speed")
    v, td, tm, st, ib = LOW_SPEED_LAYOUT.unpack(data)
    return LowSpeedFeedback(motor, v, td, tm, st, ib)


class GripperFeedback(NamedTuple):
    """0x2A8: gripper width, effort, status bits (GRIPPER_BITS)."""

    width_raw: int  # int32, 0.001 mm
    effort_raw: int  # int16, 0.001 N*m
    status: int

    @property
    def width(self) -> float:
        """m."""
        return self.width_raw * GRIPPER_WIDTH_SCALE

    @property
    def effort(self) -> float:
        """N*m."""
        return self.effort_raw * GRIPPER_EFFORT_SCALE

    @property
    def enabled(self) -> bool:
        return bool(self.status & (1 << GRIPPER_BITS["enabled"]))


def encode_gripper_feedback(width_m: float, effort_nm: float, status: int) -> Encoded:
    cl: list[Change] = []
    w = counts(width_m, GRIPPER_WIDTH_SCALE, *INT32, "gripper_width", "gripper_width_raw", None,
               cl, "x 0.001 mm")
    e = counts(effort_nm, GRIPPER_EFFORT_SCALE, *INT16, "gripper_effort", "gripper_effort_raw",
               None, cl, "x 0.001 N*m")
    check_byte(status, "PiPER gripper status")
    return Encoded(ID_GRIPPER_FEEDBACK, GRIPPER_FEEDBACK_LAYOUT.pack(w, e, status, 0), cl)


def decode_gripper_feedback(arb_id: int, data: bytes | bytearray) -> GripperFeedback:
    d = check_data(arb_id, data)
    if arb_id != ID_GRIPPER_FEEDBACK:
        raise PiperFrameError(f"{arb_id:#05x} is not the PiPER gripper feedback frame 0x2A8")
    w, e, st, _ = GRIPPER_FEEDBACK_LAYOUT.unpack(d)
    return GripperFeedback(w, e, st)


Feedback = ArmStatusFeedback | JointPair | HighSpeedFeedback | LowSpeedFeedback | GripperFeedback

# Feedback ID -> its decoder (one dict lookup instead of a chain of membership tests).
FEEDBACK_DECODERS: Final[dict[int, Callable[[int, bytes | bytearray], Feedback]]] = {
    ID_ARM_STATUS: decode_arm_status,
    **dict.fromkeys(ID_JOINT_FEEDBACK, decode_joint_feedback),
    **dict.fromkeys(ID_HIGH_SPEED, decode_high_speed),
    **dict.fromkeys(ID_LOW_SPEED, decode_low_speed),
    ID_GRIPPER_FEEDBACK: decode_gripper_feedback,
}


def decode_feedback(arb_id: int, data: bytes | bytearray) -> Feedback | None:
    """Decode any arm -> host frame; None for an ID that is not PiPER feedback."""
    dec = FEEDBACK_DECODERS.get(arb_id)
    return None if dec is None else dec(arb_id, data)
