"""PiPER host -> arm frames other than MIT and joint targets: mode (0x151), e-stop (0x150),
enable (0x471), gripper (0x159); and :func:`decode_command`, the emulated arm's entry for every
host -> arm frame.
"""

from __future__ import annotations

from dataclasses import dataclass

from yor_host.core.changes import Change
from yor_host.hal.piper_frames.codec import (
    GRIPPER_COMMAND_LAYOUT,
    GRIPPER_EFFORT_RANGE,
    GRIPPER_EFFORT_SCALE,
    GRIPPER_WIDTH_SCALE,
    INT32,
    Encoded,
    PiperFrameError,
    check_data,
    clamp,
    clamp_int,
)
from yor_host.hal.piper_frames.codes import (
    ALL_MOTORS,
    GRIPPER_SET_ZERO,
    CtrlMode,
    EnableFlag,
    EStop,
    GripperCode,
    InstallPos,
    MitMode,
    MoveMode,
)
from yor_host.hal.piper_frames.ids import (
    ID_GRIPPER_CTRL,
    ID_JOINT_CTRL,
    ID_MIT_CTRL,
    ID_MOTION_CTRL_1,
    ID_MOTION_CTRL_2,
    ID_MOTOR_ENABLE,
    N_JOINTS,
)
from yor_host.hal.piper_frames.joints import JointPair, decode_joint_targets
from yor_host.hal.piper_frames.mit import MitJointCommand, decode_mit


@dataclass(frozen=True)
class ModeCommand:
    ctrl_mode: int
    move_mode: int
    speed_pct: int
    mit_mode: int
    residence_time: int
    install_pos: int

    @property
    def is_mit(self) -> bool:
        return self.mit_mode == MitMode.MIT


def encode_mode(ctrl_mode: int = CtrlMode.CAN, move_mode: int = MoveMode.J,
                speed_pct: float = 50, mit_mode: int = MitMode.POSITION_VELOCITY,
                residence_time: int = 0, install_pos: int = InstallPos.INVALID) -> Encoded:
    """0x151: control mode, move mode, speed % (clamped 0..100), MIT byte, residence time,
    install position (the SDK's MotionCtrl_2 byte order)."""
    cl: list[Change] = []
    spd = round(clamp(speed_pct, 0.0, 100.0, "speed_pct", None, cl, "%"))
    for name, v in (("ctrl_mode", ctrl_mode), ("move_mode", move_mode), ("mit_mode", mit_mode),
                    ("residence_time", residence_time), ("install_pos", install_pos)):
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 255:
            raise PiperFrameError(f"PiPER mode frame: {name}={v!r} is not a byte")
    data = bytes((ctrl_mode, move_mode, spd, mit_mode, residence_time, install_pos, 0, 0))
    return Encoded(ID_MOTION_CTRL_2, data, cl)


def encode_mode_mit(speed_pct: float = 0, install_pos: int = InstallPos.INVALID) -> Encoded:
    """CAN control, move mode M, MIT byte 0xAD (the SDK's MIT demo sends speed 0)."""
    return encode_mode(CtrlMode.CAN, MoveMode.M, speed_pct, MitMode.MIT, 0, install_pos)


def encode_mode_joint(speed_pct: float, install_pos: int = InstallPos.INVALID) -> Encoded:
    """CAN control, move mode J (joint targets), position-velocity, speed %."""
    return encode_mode(CtrlMode.CAN, MoveMode.J, speed_pct, MitMode.POSITION_VELOCITY, 0,
                       install_pos)


def decode_mode(arb_id: int, data: bytes | bytearray) -> ModeCommand:
    d = check_data(arb_id, data)
    if arb_id != ID_MOTION_CTRL_2:
        raise PiperFrameError(f"{arb_id:#05x} is not the PiPER mode frame 0x151")
    return ModeCommand(d[0], d[1], d[2], d[3], d[4], d[5])


@dataclass(frozen=True)
class MotionCtrl1:
    estop: int  # EStop
    track_ctrl: int
    teach_ctrl: int


def encode_estop(action: int = EStop.STOP) -> Encoded:
    """0x150 with byte 0 = action (EStop.STOP or EStop.RESUME); trajectory/teach bytes 0."""
    if action not in (EStop.NONE, EStop.STOP, EStop.RESUME):
        raise PiperFrameError(f"PiPER e-stop action {action!r} not 0, 1 or 2")
    return Encoded(ID_MOTION_CTRL_1, bytes((int(action), 0, 0, 0, 0, 0, 0, 0)), [])


def encode_resume() -> Encoded:
    return encode_estop(EStop.RESUME)


def decode_motion_ctrl_1(arb_id: int, data: bytes | bytearray) -> MotionCtrl1:
    d = check_data(arb_id, data)
    if arb_id != ID_MOTION_CTRL_1:
        raise PiperFrameError(f"{arb_id:#05x} is not the PiPER frame 0x150")
    return MotionCtrl1(d[0], d[1], d[2])


@dataclass(frozen=True)
class EnableCommand:
    motor: int  # 1..6, or 7 = all
    flag: int  # EnableFlag

    @property
    def enable(self) -> bool:
        return self.flag == EnableFlag.ENABLE

    @property
    def motors(self) -> tuple[int, ...]:
        """Motor numbers addressed (1..6)."""
        return tuple(range(1, N_JOINTS + 1)) if self.motor == ALL_MOTORS else (self.motor,)


def encode_enable(enable: bool, motor: int = ALL_MOTORS) -> Encoded:
    """0x471: enable (flag 2) or disable (flag 1) motor 1..6 or 7 = all. Disabling drops the
    arm under gravity."""
    if isinstance(motor, bool) or not isinstance(motor, int) or not 1 <= motor <= ALL_MOTORS:
        raise PiperFrameError(f"PiPER motor number {motor!r} out of range 1..7 (7 = all)")
    flag = EnableFlag.ENABLE if enable else EnableFlag.DISABLE
    return Encoded(ID_MOTOR_ENABLE, bytes((motor, int(flag), 0, 0, 0, 0, 0, 0)), [])


def decode_enable(arb_id: int, data: bytes | bytearray) -> EnableCommand:
    d = check_data(arb_id, data)
    if arb_id != ID_MOTOR_ENABLE:
        raise PiperFrameError(f"{arb_id:#05x} is not the PiPER enable frame 0x471")
    return EnableCommand(d[0], d[1])


@dataclass(frozen=True)
class GripperCommand:
    width_m: float
    effort_nm: float
    code: int  # GripperCode
    set_zero: bool
    raw_width: int
    raw_effort: int


def encode_gripper(width_m: float, effort_nm: float, code: int = GripperCode.ENABLE,
                   set_zero: bool = False,
                   width_range_m: tuple[float, float] = (0.0, 0.07)) -> Encoded:
    """0x159: width [m] (clamped to ``width_range_m``; the SDK's default range 0..0.07 m),
    effort [N*m] (clamped 0..5), enable/clear code, set-zero."""
    if code not in tuple(GripperCode):
        raise PiperFrameError(f"PiPER gripper code {code!r} not 0..3")
    cl: list[Change] = []
    w = clamp(width_m, width_range_m[0], width_range_m[1], "gripper_width", None, cl, "m")
    e = clamp(effort_nm, *GRIPPER_EFFORT_RANGE, "gripper_effort", None, cl, "N*m")
    w_raw = clamp_int(round(w / GRIPPER_WIDTH_SCALE), *INT32, "gripper_width_raw", None, cl,
                      "x 0.001 mm")
    e_raw = round(e / GRIPPER_EFFORT_SCALE)
    data = GRIPPER_COMMAND_LAYOUT.pack(w_raw, e_raw, int(code),
                                       GRIPPER_SET_ZERO if set_zero else 0)
    return Encoded(ID_GRIPPER_CTRL, data, cl)


def decode_gripper_command(arb_id: int, data: bytes | bytearray) -> GripperCommand:
    d = check_data(arb_id, data)
    if arb_id != ID_GRIPPER_CTRL:
        raise PiperFrameError(f"{arb_id:#05x} is not the PiPER gripper frame 0x159")
    w, e, code, zero = GRIPPER_COMMAND_LAYOUT.unpack(d)
    return GripperCommand(w * GRIPPER_WIDTH_SCALE, e * GRIPPER_EFFORT_SCALE, code,
                          zero == GRIPPER_SET_ZERO, w, e)


Command = MitJointCommand | JointPair | ModeCommand | MotionCtrl1 | EnableCommand | GripperCommand


def decode_command(arb_id: int, data: bytes | bytearray) -> Command | None:
    """Decode any host -> arm frame this module encodes (the emulator's entry); None otherwise."""
    if arb_id in ID_MIT_CTRL:
        return decode_mit(arb_id, data)
    if arb_id in ID_JOINT_CTRL:
        return decode_joint_targets(arb_id, data)
    if arb_id == ID_MOTION_CTRL_2:
        return decode_mode(arb_id, data)
    if arb_id == ID_MOTION_CTRL_1:
        return decode_motion_ctrl_1(arb_id, data)
    if arb_id == ID_MOTOR_ENABLE:
        return decode_enable(arb_id, data)
    if arb_id == ID_GRIPPER_CTRL:
        return decode_gripper_command(arb_id, data)
    return None
