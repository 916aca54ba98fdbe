"""PiPER byte codes: the enumerations and status bits of the frames' fields (the SDK's values).

Control and move modes, the MIT byte, install position, enable flag, gripper code (host -> arm);
arm status, teach and motion status, and the status bits of the low-speed motor feedback and the
gripper feedback (arm -> host).
"""

from __future__ import annotations

import enum
from typing import Final


class EStop(enum.IntEnum):
    """0x150 byte 0. RESUME also clears errors; the SDK's ResetPiper sends the same 0x02 and
    warns that the arm loses power and falls, so resume only a supported arm."""

    NONE = 0x00
    STOP = 0x01  # a damped fall under gravity, not a hold
    RESUME = 0x02


class CtrlMode(enum.IntEnum):
    """0x151 byte 0 (command) and 0x2A1 byte 0 (feedback)."""

    STANDBY = 0x00
    CAN = 0x01
    TEACHING = 0x02
    ETHERNET = 0x03
    WIFI = 0x04
    REMOTE = 0x05
    LINKAGE_TEACHING_INPUT = 0x06
    OFFLINE_TRAJECTORY = 0x07


class MoveMode(enum.IntEnum):
    """0x151 byte 1 (command) and 0x2A1 byte 2 (mode feedback)."""

    P = 0x00  # end pose, point to point
    J = 0x01  # joint
    L = 0x02  # linear
    C = 0x03  # circular
    M = 0x04  # MIT (with byte 3 = 0xAD)
    CPV = 0x05


class MitMode(enum.IntEnum):
    """0x151 byte 3."""

    POSITION_VELOCITY = 0x00
    MIT = 0xAD
    INVALID = 0xFF


MIT_MODE_BYTE: Final[int] = int(MitMode.MIT)


class InstallPos(enum.IntEnum):
    """0x151 byte 5. Only upright and side mounts exist: a 45-degree mount cannot be told."""

    INVALID = 0x00  # "no change"
    UPRIGHT = 0x01
    SIDE_LEFT = 0x02
    SIDE_RIGHT = 0x03


class EnableFlag(enum.IntEnum):
    """0x471 byte 1."""

    DISABLE = 0x01  # the arm falls under gravity
    ENABLE = 0x02


ALL_MOTORS: Final[int] = 7  # 0x471 byte 0: motor 1..6, or 7 = all


class GripperCode(enum.IntEnum):
    """0x159 byte 6."""

    DISABLE = 0x00
    ENABLE = 0x01
    DISABLE_CLEAR_ERROR = 0x02
    ENABLE_CLEAR_ERROR = 0x03


GRIPPER_SET_ZERO: Final[int] = 0xAE  # 0x159 byte 7


class ArmStatus(enum.IntEnum):
    """0x2A1 byte 1, the arm status code (the SDK's ArmStatus enum)."""

    NORMAL = 0x00
    EMERGENCY_STOP = 0x01
    NO_SOLUTION = 0x02
    SINGULARITY = 0x03
    TARGET_EXCEEDS_LIMIT = 0x04
    JOINT_COMM_ERROR = 0x05
    JOINT_BRAKE_NOT_RELEASED = 0x06
    COLLISION = 0x07
    OVERSPEED_DURING_TEACH_DRAG = 0x08
    JOINT_STATUS_ERROR = 0x09
    OTHER_ERROR = 0x0A
    TEACHING_RECORD = 0x0B
    TEACHING_EXECUTION = 0x0C
    TEACHING_PAUSE = 0x0D
    MAIN_CONTROLLER_OVER_TEMPERATURE = 0x0E  # main controller NTC
    RELEASE_RESISTOR_OVER_TEMPERATURE = 0x0F  # brake resistor NTC


# Status codes that are not errors (normal operation and teach-mode states).
NON_ERROR_STATUSES: Final[frozenset[int]] = frozenset(
    (ArmStatus.NORMAL, ArmStatus.TEACHING_RECORD, ArmStatus.TEACHING_EXECUTION,
     ArmStatus.TEACHING_PAUSE))


def enum_name(cls: type[enum.IntEnum], code: int) -> str:
    """The name of ``code`` in ``cls``, or ``UNKNOWN_0x..`` for a code the SDK does not know."""
    try:
        return cls(code).name
    except ValueError:
        return f"UNKNOWN_{code:#04x}"


def arm_status_name(code: int) -> str:
    """The name of an arm status code, or ``UNKNOWN_0x..`` for a code the SDK does not know."""
    return enum_name(ArmStatus, code)


class TeachStatus(enum.IntEnum):
    """0x2A1 byte 3."""

    OFF = 0x00
    START_RECORDING = 0x01
    STOP_RECORDING = 0x02
    EXECUTE_TRAJECTORY = 0x03
    PAUSE_EXECUTION = 0x04
    RESUME_EXECUTION = 0x05
    TERMINATE_EXECUTION = 0x06
    MOVE_TO_START = 0x07


class MotionStatus(enum.IntEnum):
    """0x2A1 byte 4."""

    REACHED = 0x00
    NOT_REACHED = 0x01


# Low-speed feedback (0x261..0x266) byte 5 bits.
LOW_SPEED_BITS: Final[dict[str, int]] = {
    "voltage_low": 0,
    "motor_over_temperature": 1,
    "driver_over_current": 2,
    "driver_over_temperature": 3,
    "collision_protection": 4,
    "driver_error": 5,
    "enabled": 6,
    "stall_protection": 7,
}
ENABLED_BIT: Final[int] = 1 << LOW_SPEED_BITS["enabled"]
LOW_SPEED_FAULT_MASK: Final[int] = 0xFF & ~ENABLED_BIT  # every status bit that is a fault
# Gripper feedback (0x2A8) byte 6 bits.
GRIPPER_BITS: Final[dict[str, int]] = {
    "voltage_low": 0,
    "motor_over_temperature": 1,
    "driver_over_current": 2,
    "driver_over_temperature": 3,
    "sensor_error": 4,
    "driver_error": 5,
    "enabled": 6,
    "homed": 7,
}
