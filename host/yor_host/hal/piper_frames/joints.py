"""PiPER joint-angle frames, both ways: targets 0x155..0x157 and feedback 0x2A5..0x2A7.

One layout for both: two joints per frame (J1J2, J3J4, J5J6), each an int32 of 0.001 deg,
big-endian (:data:`~yor_host.hal.piper_frames.codec.JOINT_PAIR_LAYOUT`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Final, NamedTuple

from yor_host.core.changes import Change
from yor_host.hal.piper_frames.codec import (
    INT32,
    JOINT_PAIR_LAYOUT,
    JOINT_SCALE_RAD,
    MDEG_PER_RAD,
    Encoded,
    PiperFrameError,
    check_data,
    clamp,
    clamp_int,
    finite,
)
from yor_host.hal.piper_frames.ids import DLC, ID_JOINT_CTRL, ID_JOINT_FEEDBACK, N_JOINTS

_MDEG_UNIT: Final[str] = "x 0.001 deg"


def rad_to_mdeg(q: float) -> int:
    """Radians to the wire's 0.001 deg, rounded to nearest."""
    return round(q * MDEG_PER_RAD)


def mdeg_to_rad(m: int) -> float:
    return m * JOINT_SCALE_RAD


def _pair_frames(ids: tuple[int, int, int], mdeg: Sequence[int]) -> list[tuple[int, bytes]]:
    return [(ids[k], JOINT_PAIR_LAYOUT.pack(mdeg[2 * k], mdeg[2 * k + 1])) for k in range(3)]


def encode_joint_targets(q: Sequence[float],
                         limits: Sequence[tuple[float, float]]) -> list[Encoded]:
    """Joint-mode targets J1..J6 [rad] as three frames (0x155, 0x156, 0x157); each value is
    clamped to ``limits[i]`` = (lo, hi) [rad] and reported. NaN/inf raise."""
    if len(q) != N_JOINTS or len(limits) != N_JOINTS:
        raise PiperFrameError(f"PiPER joint targets: need {N_JOINTS} values and {N_JOINTS} limits")
    for i, v in enumerate(q):
        finite(v, "q_target", i + 1)
    per_joint: list[list[Change]] = []
    mdeg: list[int] = []
    for i, v in enumerate(q):
        lo, hi = (float(limits[i][0]), float(limits[i][1]))
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise PiperFrameError(f"PiPER joint {i + 1} limits {limits[i]!r} invalid")
        cl: list[Change] = []
        sent = clamp(v, lo, hi, "q_target", i + 1, cl, "rad")
        m = rad_to_mdeg(sent)
        m = clamp_int(m, *INT32, "q_target_mdeg", i + 1, cl, _MDEG_UNIT)
        per_joint.append(cl)
        mdeg.append(m)
    return [Encoded(arb, data, per_joint[2 * k] + per_joint[2 * k + 1])
            for k, (arb, data) in enumerate(_pair_frames(ID_JOINT_CTRL, mdeg))]


def encode_joint_targets_mdeg(mdeg: Sequence[int]) -> list[Encoded]:
    """Joint targets already in 0.001 deg (the SDK's JointCtrl units); int32-saturated."""
    if len(mdeg) != N_JOINTS:
        raise PiperFrameError(f"PiPER joint targets: need {N_JOINTS} values")
    cl: list[list[Change]] = [[] for _ in range(N_JOINTS)]
    vals = [clamp_int(int(m), *INT32, "q_target_mdeg", i + 1, cl[i], _MDEG_UNIT)
            for i, m in enumerate(mdeg)]
    return [Encoded(arb, data, cl[2 * k] + cl[2 * k + 1])
            for k, (arb, data) in enumerate(_pair_frames(ID_JOINT_CTRL, vals))]


class JointPair(NamedTuple):
    """Two joints of a joint frame (targets 0x155..0x157 or feedback 0x2A5..0x2A7)."""

    first_joint: int  # 1, 3 or 5
    mdeg: tuple[int, int]

    @property
    def joints(self) -> tuple[int, int]:
        return (self.first_joint, self.first_joint + 1)

    @property
    def q(self) -> tuple[float, float]:
        """Angles [rad]."""
        return (mdeg_to_rad(self.mdeg[0]), mdeg_to_rad(self.mdeg[1]))


def _decode_pair(ids: tuple[int, int, int], arb_id: int, data: bytes | bytearray) -> JointPair:
    if len(data) != DLC:
        check_data(arb_id, data)
    return JointPair(2 * ids.index(arb_id) + 1, JOINT_PAIR_LAYOUT.unpack(data))


def decode_joint_targets(arb_id: int, data: bytes | bytearray) -> JointPair:
    if arb_id not in ID_JOINT_CTRL:
        raise PiperFrameError(f"{arb_id:#05x} is not a PiPER joint-target frame")
    return _decode_pair(ID_JOINT_CTRL, arb_id, data)


def encode_joint_feedback(first_joint: int, q_a: float, q_b: float) -> Encoded:
    """Joint-angle feedback frame of joints (first_joint, first_joint+1), first_joint 1/3/5."""
    if first_joint not in (1, 3, 5):
        raise PiperFrameError(f"PiPER joint feedback: first joint {first_joint} not 1, 3 or 5")
    cl: list[Change] = []
    m = [clamp_int(rad_to_mdeg(finite(v, "q", first_joint + i)), *INT32, "q_mdeg",
                   first_joint + i, cl, _MDEG_UNIT) for i, v in enumerate((q_a, q_b))]
    return Encoded(ID_JOINT_FEEDBACK[first_joint // 2], JOINT_PAIR_LAYOUT.pack(*m), cl)


def decode_joint_feedback(arb_id: int, data: bytes | bytearray) -> JointPair:
    if arb_id not in ID_JOINT_FEEDBACK:
        raise PiperFrameError(f"{arb_id:#05x} is not a PiPER joint-feedback frame")
    return _decode_pair(ID_JOINT_FEEDBACK, arb_id, data)
