"""The PiPER's MIT command (0x15A..0x15F, one frame per joint): fields, encoding, decoding.

The drive computes, per joint and at its own rate, ``tau = kp (q_ref - q) + kd (qd_ref - qd) +
tau_ff`` from five fields packed into 8 bytes: q 16 bit | qd 12 | kp 12 | kd 12 | tau 8 |
checksum 4 (the XOR of bytes 0..6, low nibble), each a truncating linear map over a fixed range
(:data:`MIT_FIELDS`, the SDK's). :class:`MitCommand` is one arm's command in those fields and SI
units; :func:`encode_mit_arm` encodes all six frames in one pass (the 200 Hz path), clamping each
value to its field first and reporting every clamp. For in-range values the bytes are the
SDK's: the same float operations over the same ranges. :func:`decode_mit` is the emulated arm's
view of one frame (:class:`MitJointCommand`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final, NamedTuple

from yor_host.core.changes import Change
from yor_host.hal.piper_frames.codec import (
    Encoded,
    PiperFrameError,
    check_data,
    finite,
    joint_number,
    range_text,
)
from yor_host.hal.piper_frames.ids import ID_MIT_CTRL, N_JOINTS

if TYPE_CHECKING:
    import numpy as np
    import numpy.typing as npt

    FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class MitCommand:
    """One arm's MIT command: what the six frames 0x15A..0x15F carry, in SI units.

    One value per joint J1..J6 (float arrays of shape (6,)): ``q_ref`` [rad], ``qd_ref``
    [rad/s], ``kp`` [N*m/rad], ``kd`` [N*m*s/rad], ``tau_ff`` [N*m]; the drive computes
    ``tau = kp (q_ref - q) + kd (qd_ref - qd) + tau_ff``. Sent by
    :meth:`yor_host.hal.piper.PiperDriver.send_mit_command`, which clamps each value to its
    field (:data:`MIT_FIELDS`) and reports every clamp.
    """

    q_ref: FloatArray
    qd_ref: FloatArray
    kp: FloatArray
    kd: FloatArray
    tau_ff: FloatArray


@dataclass(frozen=True)
class MitField:
    """An MIT field: ``bits`` wide, linear over ``lo..hi`` [``unit``]."""

    lo: float
    hi: float
    bits: int
    unit: str = ""

    @property
    def max_int(self) -> int:
        return (1 << self.bits) - 1

    @property
    def range(self) -> tuple[float, float]:
        return (self.lo, self.hi)

    @property
    def limit(self) -> str:
        """The field's range as a clamp reports it (``"range -8..8 N*m"``)."""
        return range_text(self.lo, self.hi, self.unit)

    def to_uint(self, x: float) -> int:
        """The SDK's truncating map for in-range x (same float operations, same result)."""
        return int((x - self.lo) * float(self.max_int) / (self.hi - self.lo))

    def to_float(self, u: int) -> float:
        return u * (self.hi - self.lo) / float(self.max_int) + self.lo

    @property
    def resolution(self) -> float:
        return (self.hi - self.lo) / self.max_int


# The SDK code's fixed ranges (its JointMitCtrl docstring says torque +-18; the code uses +-8).
MIT_FIELDS: Final[dict[str, MitField]] = {
    "q": MitField(-12.5, 12.5, 16, "rad"),
    "qd": MitField(-45.0, 45.0, 12, "rad/s"),
    "kp": MitField(0.0, 500.0, 12, "N*m/rad"),
    "kd": MitField(-5.0, 5.0, 12, "N*m*s/rad"),
    "tau": MitField(-8.0, 8.0, 8, "N*m"),
}
MIT_TAU_LIMIT: Final[float] = MIT_FIELDS["tau"].hi
MIT_FIELD_NAMES: Final[tuple[str, ...]] = ("q", "qd", "kp", "kd", "tau")  # wire order


def mit_checksum(data7: bytes | bytearray | Sequence[int]) -> int:
    """4-bit checksum of an MIT frame: XOR of bytes 0..6, low nibble."""
    c = 0
    for b in data7[:7]:
        c ^= b
    return c & 0x0F


def pack_mit(q_u: int, qd_u: int, kp_u: int, kd_u: int, tau_u: int) -> bytes:
    """The 8 MIT bytes from the five field integers (16, 12, 12, 12, 8 bit) plus checksum."""
    body = bytes((
        (q_u >> 8) & 0xFF, q_u & 0xFF,
        (qd_u >> 4) & 0xFF,
        ((qd_u & 0x0F) << 4) | ((kp_u >> 8) & 0x0F),
        kp_u & 0xFF,
        (kd_u >> 4) & 0xFF,
        ((kd_u & 0x0F) << 4) | ((tau_u >> 4) & 0x0F),
    ))
    return body + bytes((((tau_u & 0x0F) << 4) | mit_checksum(body),))


def unpack_mit(data: bytes | bytearray) -> tuple[int, int, int, int, int, int]:
    """(q_u, qd_u, kp_u, kd_u, tau_u, checksum) from the 8 MIT bytes."""
    d = data
    q_u = (d[0] << 8) | d[1]
    qd_u = (d[2] << 4) | (d[3] >> 4)
    kp_u = ((d[3] & 0x0F) << 8) | d[4]
    kd_u = (d[5] << 4) | (d[6] >> 4)
    tau_u = ((d[6] & 0x0F) << 4) | (d[7] >> 4)
    return q_u, qd_u, kp_u, kd_u, tau_u, d[7] & 0x0F


# The MIT field constants, computed once (the 200 Hz loop encodes twelve frames per step): per
# field lo, hi, float(max_int) and hi - lo, the operands of MitField.to_uint, so the same float
# operations give the same integers (and the same bytes as the SDK); and the clamp's limit text.


def _mit_consts(name: str) -> tuple[float, float, float, float, str]:
    f = MIT_FIELDS[name]
    return f.lo, f.hi, float(f.max_int), f.hi - f.lo, f.limit


_Q_LO, _Q_HI, _Q_MAXF, _Q_SPAN, _Q_LIMIT = _mit_consts("q")
_V_LO, _V_HI, _V_MAXF, _V_SPAN, _V_LIMIT = _mit_consts("qd")
_P_LO, _P_HI, _P_MAXF, _P_SPAN, _P_LIMIT = _mit_consts("kp")
_D_LO, _D_HI, _D_MAXF, _D_SPAN, _D_LIMIT = _mit_consts("kd")
_T_LO, _T_HI, _T_MAXF, _T_SPAN, _T_LIMIT = _mit_consts("tau")


def _mit_clamp(name: str, v: float, lo: float, hi: float, limit: str, joint: int,
               clamps: list[Change]) -> float:
    sent = min(max(v, lo), hi)
    clamps.append(Change(name, float(v), float(sent), limit, joint))
    return sent


def _mit_data(j: int, q: float, qd: float, kp: float, kd: float, tau: float,
              clamps: list[Change]) -> bytes:
    """The 8 MIT bytes of joint ``j`` (1..6, not checked): every value checked finite, then
    clamped to its field (each clamp appended to ``clamps``), converted with the SDK's truncating
    map and packed as one 64-bit big-endian word: q 16 | qd 12 | kp 12 | kd 12 | tau 8 |
    checksum 4, the checksum the XOR of bytes 0..6, low nibble (the same bytes as
    :func:`pack_mit`). A value that is not a real number raises TypeError (callers convert)."""
    isf = math.isfinite
    if not (isf(q) and isf(qd) and isf(kp) and isf(kd) and isf(tau)):
        for name, v in zip(MIT_FIELD_NAMES, (q, qd, kp, kd, tau), strict=True):
            finite(v, name, j)
    if q < _Q_LO or q > _Q_HI:
        q = _mit_clamp("q", q, _Q_LO, _Q_HI, _Q_LIMIT, j, clamps)
    if qd < _V_LO or qd > _V_HI:
        qd = _mit_clamp("qd", qd, _V_LO, _V_HI, _V_LIMIT, j, clamps)
    if kp < _P_LO or kp > _P_HI:
        kp = _mit_clamp("kp", kp, _P_LO, _P_HI, _P_LIMIT, j, clamps)
    if kd < _D_LO or kd > _D_HI:
        kd = _mit_clamp("kd", kd, _D_LO, _D_HI, _D_LIMIT, j, clamps)
    if tau < _T_LO or tau > _T_HI:
        tau = _mit_clamp("tau", tau, _T_LO, _T_HI, _T_LIMIT, j, clamps)
    word = ((int((q - _Q_LO) * _Q_MAXF / _Q_SPAN) & 0xFFFF) << 48
            | (int((qd - _V_LO) * _V_MAXF / _V_SPAN) & 0xFFF) << 36
            | (int((kp - _P_LO) * _P_MAXF / _P_SPAN) & 0xFFF) << 24
            | (int((kd - _D_LO) * _D_MAXF / _D_SPAN) & 0xFFF) << 12
            | (int((tau - _T_LO) * _T_MAXF / _T_SPAN) & 0xFF) << 4)
    x = word >> 8  # bytes 0..6; fold them onto the lowest byte
    x ^= x >> 32
    x ^= x >> 16
    x ^= x >> 8
    return (word | (x & 0x0F)).to_bytes(8, "big")


def encode_mit(joint: int, q: float, qd: float, kp: float, kd: float, tau: float) -> Encoded:
    """MIT command of one joint (1..6): every value clamped to its field first, each clamp
    reported; NaN/inf raise :class:`PiperFrameError` naming the joint and field."""
    j = joint_number(joint)
    clamps: list[Change] = []
    try:
        data = _mit_data(j, q, qd, kp, kd, tau, clamps)
    except TypeError:  # not a float/int (e.g. a numeric string): convert, then encode
        clamps = []
        v = [finite(x, n, j) for n, x in zip(MIT_FIELD_NAMES, (q, qd, kp, kd, tau),
                                             strict=True)]
        data = _mit_data(j, v[0], v[1], v[2], v[3], v[4], clamps)
    return Encoded(ID_MIT_CTRL[j - 1], data, clamps)


class MitFrames(NamedTuple):
    """The six MIT frames of one arm: ``data[i]`` goes out as ``ID_MIT_CTRL[i]`` (joint i + 1);
    ``clamps`` in joint order, fields in wire order."""

    data: list[bytes]
    clamps: list[Change]


def encode_mit_arm(q: Sequence[float], qd: Sequence[float], kp: Sequence[float],
                   kd: Sequence[float], tau: Sequence[float]) -> MitFrames:
    """MIT commands of all six joints in one pass (the 200 Hz path): the same bytes and clamps
    as six :func:`encode_mit` calls. Every value is checked before any frame exists: the first
    non-finite one (joint by joint, fields in wire order) raises :class:`PiperFrameError` with
    ``joint``, ``field`` and ``value`` set."""
    cols = (q, qd, kp, kd, tau)
    for name, col in zip(MIT_FIELD_NAMES, cols, strict=True):
        if len(col) != N_JOINTS:
            raise PiperFrameError(f"PiPER MIT {name}: {len(col)} values, need {N_JOINTS}",
                                  field=name, value=col)
    clamps: list[Change] = []
    try:
        data = [_mit_data(1, q[0], qd[0], kp[0], kd[0], tau[0], clamps),
                _mit_data(2, q[1], qd[1], kp[1], kd[1], tau[1], clamps),
                _mit_data(3, q[2], qd[2], kp[2], kd[2], tau[2], clamps),
                _mit_data(4, q[3], qd[3], kp[3], kd[3], tau[3], clamps),
                _mit_data(5, q[4], qd[4], kp[4], kd[4], tau[4], clamps),
                _mit_data(6, q[5], qd[5], kp[5], kd[5], tau[5], clamps)]
    except TypeError:  # a value that is not a float/int: convert all (joint by joint), retry
        conv = [[finite(col[i], name, i + 1) for name, col in zip(MIT_FIELD_NAMES, cols,
                                                                  strict=True)]
                for i in range(N_JOINTS)]
        clamps = []
        data = [_mit_data(i + 1, c[0], c[1], c[2], c[3], c[4], clamps)
                for i, c in enumerate(conv)]
    return MitFrames(data, clamps)


@dataclass(frozen=True)
class MitJointCommand:
    """One joint's MIT frame as decoded (the emulated arm's view), values quantised as the arm
    sees them."""

    joint: int
    q: float
    qd: float
    kp: float
    kd: float
    tau: float
    checksum_ok: bool
    raw: tuple[int, int, int, int, int]


def decode_mit(arb_id: int, data: bytes | bytearray) -> MitJointCommand:
    d = check_data(arb_id, data)
    if arb_id not in ID_MIT_CTRL:
        raise PiperFrameError(f"{arb_id:#05x} is not a PiPER MIT frame")
    q_u, qd_u, kp_u, kd_u, tau_u, crc = unpack_mit(d)
    f = MIT_FIELDS
    return MitJointCommand(
        joint=ID_MIT_CTRL.index(arb_id) + 1,
        q=f["q"].to_float(q_u), qd=f["qd"].to_float(qd_u), kp=f["kp"].to_float(kp_u),
        kd=f["kd"].to_float(kd_u), tau=f["tau"].to_float(tau_u),
        checksum_ok=crc == mit_checksum(d), raw=(q_u, qd_u, kp_u, kd_u, tau_u))
