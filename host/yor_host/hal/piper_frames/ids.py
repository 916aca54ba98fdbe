"""PiPER CAN arbitration IDs: which frame is which (1 Mbit/s, standard 11-bit IDs, DLC always 8).

Host -> arm: ``0x150`` e-stop / resume, ``0x151`` control mode, ``0x155..0x157`` joint targets
(J1..J6 in pairs), ``0x159`` gripper, ``0x15A..0x15F`` MIT command of joint 1..6, ``0x471``
enable / disable. Arm -> host: ``0x2A1`` arm status, ``0x2A5..0x2A7`` joint angles (in pairs),
``0x2A8`` gripper, ``0x251..0x256`` high-speed and ``0x261..0x266`` low-speed motor feedback.
"""

from __future__ import annotations

from typing import Final

N_JOINTS: Final[int] = 6
DLC: Final[int] = 8

# -- host -> arm ------------------------------------------------------------------------------
ID_MOTION_CTRL_1: Final[int] = 0x150  # e-stop / resume (also trajectory and teach control)
ID_MOTION_CTRL_2: Final[int] = 0x151  # control mode, move mode, speed %, MIT byte, install pos
ID_JOINT_CTRL: Final[tuple[int, int, int]] = (0x155, 0x156, 0x157)  # J1J2, J3J4, J5J6
ID_GRIPPER_CTRL: Final[int] = 0x159
ID_MIT_CTRL: Final[tuple[int, ...]] = (0x15A, 0x15B, 0x15C, 0x15D, 0x15E, 0x15F)  # joint 1..6
ID_MOTOR_ENABLE: Final[int] = 0x471

# -- arm -> host ------------------------------------------------------------------------------
ID_ARM_STATUS: Final[int] = 0x2A1
ID_JOINT_FEEDBACK: Final[tuple[int, int, int]] = (0x2A5, 0x2A6, 0x2A7)  # J1J2, J3J4, J5J6
ID_GRIPPER_FEEDBACK: Final[int] = 0x2A8
ID_HIGH_SPEED: Final[tuple[int, ...]] = (0x251, 0x252, 0x253, 0x254, 0x255, 0x256)  # motor 1..6
ID_LOW_SPEED: Final[tuple[int, ...]] = (0x261, 0x262, 0x263, 0x264, 0x265, 0x266)  # motor 1..6

COMMAND_IDS: Final[frozenset[int]] = frozenset(
    (ID_MOTION_CTRL_1, ID_MOTION_CTRL_2, *ID_JOINT_CTRL, ID_GRIPPER_CTRL, *ID_MIT_CTRL,
     ID_MOTOR_ENABLE))
FEEDBACK_IDS: Final[frozenset[int]] = frozenset(
    (ID_ARM_STATUS, *ID_JOINT_FEEDBACK, ID_GRIPPER_FEEDBACK, *ID_HIGH_SPEED, *ID_LOW_SPEED))
