"""Joint stiffness law tau = g(q) + M(q) qdd_ref + Kp (q_ref - q) + Kd (qd_ref - qd), in the
PiPER's MIT form.

The PiPER drive computes, per joint and at its own rate,

    tau = kp (p_ref - q) + kd (v_ref - qd) + t_ff

from the fields of an MIT command (docs/protocols.md, 0x15A-F). So the law is sent as p_ref = q_ref,
v_ref = qd_ref, kp = Kp, kd = Kd and t_ff = g(q) + M(q) qdd_ref: the drive closes the spring-damper
on its own measurement and the host supplies gravity and, while the reference accelerates, the
torque of that acceleration (the `inertial` term; zero while holding).

Feed-forward saturation. The t_ff field spans only +-8 N*m (PIPER_MIT_TORQUE_FF_MAX_NM), and
the shoulder's gravity torque on a stretched arm exceeds it. When the requested feed-forward
f_j = g_j + inertial_j exceeds tau_ff_max in size, joint j sends t_ff = +-tau_ff_max and moves its
position reference by the remainder over its stiffness,

    p_ref_j = q_ref_j + (f_j - t_ff_j) / kp_j,

so the drive's Kp term carries the remainder: at the measured q the drive's total torque is exactly
g(q) + Kp (q_ref - q) + Kd (qd_ref - qd) again, and the joint's stiffness and damping are unchanged
(the shift is a constant offset of the spring's rest point, re-computed every step from g(q)).
The shift is bounded by `ref_shift_max_rad`: a joint with a tiny kp would need a huge shift, which
would make the joint's rest point meaningless if the measurement were stale. Beyond the bound the
remainder is not carried; the unmet torque is reported (the arm then sags by unmet / kp until the
spring makes it up). Every saturated joint gets a `FeedForwardSaturation` record.

Pure functions over numpy arrays of shape (6,), SI units (rad, rad/s, N*m); nothing reads a clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Final

import numpy as np
import numpy.typing as npt

from yor_host.config import ceilings
from yor_host.core.changes import Change
from yor_host.core.errors import RefusedError
from yor_host.hal.piper_frames import MitCommand

FloatArray = npt.NDArray[np.float64]

N_JOINTS: Final[int] = ceilings.PIPER_JOINT_COUNT

# docs/protocols.md, PiPER MIT fields: kp 12 bit over 0..500, kd 12 bit over -5..5. A negative
# kd would be an active (energy-injecting) damper, so gains are held to 0..5 here.
MIT_KP_MAX: Final[float] = 500.0  # [N*m/rad]
MIT_KD_MAX: Final[float] = 5.0  # [N*m*s/rad]

# Default bound on the reference shift that carries a saturated feed-forward remainder [rad]: at
# kp = 20 N*m/rad it carries 10 N*m, more than the paper's 4.2 kg arm needs beyond 8 N*m at J2.
REF_SHIFT_MAX_RAD: Final[float] = 0.5

_ZERO: Final[FloatArray] = np.zeros(N_JOINTS)
_ZERO.flags.writeable = False


class StiffnessError(RefusedError):
    """Bad input to the stiffness law (shape, non-finite value, gain out of range)."""


def _vec(name: str, x: npt.ArrayLike) -> FloatArray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (N_JOINTS,):
        raise StiffnessError(f"{name} must have shape ({N_JOINTS},). Got: {a.shape}")
    if not np.isfinite(a).all():
        j = int(np.flatnonzero(~np.isfinite(a))[0])
        raise StiffnessError(f"{name}[{j}] = {a[j]} is not finite")
    return a


def _frozen(a: FloatArray) -> FloatArray:
    a = np.array(a, dtype=np.float64)  # a copy the caller cannot alias
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class StiffnessGains:
    """Joint stiffness kp [N*m/rad] and damping kd [N*m*s/rad], shape (6,) each, read-only.

    Held to the MIT fields' ranges: 0 <= kp <= 500, 0 <= kd <= 5.
    """

    kp: FloatArray
    kd: FloatArray

    def __post_init__(self) -> None:
        kp = _vec("kp", self.kp)
        kd = _vec("kd", self.kd)
        for name, g, hi in (("kp", kp, MIT_KP_MAX), ("kd", kd, MIT_KD_MAX)):
            bad = np.flatnonzero((g < 0.0) | (g > hi))
            if bad.size:
                j = int(bad[0])
                raise StiffnessError(
                    f"{name}[{j}] = {g[j]} outside the MIT field range [0, {hi}]"
                )
        object.__setattr__(self, "kp", _frozen(kp))
        object.__setattr__(self, "kd", _frozen(kd))

    @classmethod
    def uniform(cls, kp: float, kd: float) -> StiffnessGains:
        return cls(np.full(N_JOINTS, kp), np.full(N_JOINTS, kd))


@dataclass(frozen=True)
class FeedForwardSaturation:
    """Joint `joint` (0-based) needed `requested` N*m of feed-forward; `sent` N*m went out.

    `ref_shift_rad` is how far its position reference moved so that the Kp term carries the
    remainder; `unmet_nm` is the torque that neither carried (0 unless the shift hit its bound).
    """

    joint: int
    requested: float
    sent: float
    ref_shift_rad: float
    unmet_nm: float

    def __str__(self) -> str:
        s = (f"joint {self.joint + 1} feed-forward {self.requested:+.3f} N*m saturated at "
             f"{self.sent:+.3f} N*m; reference shifted {self.ref_shift_rad:+.4f} rad")
        if self.unmet_nm:
            s += f" (shift bounded: {self.unmet_nm:+.3f} N*m unmet)"
        return s


@dataclass(frozen=True)
class StiffnessCommand(MitCommand):
    """The stiffness law's output: the PiPER's `MitCommand` (what goes to the drive) and how the
    law made it. Shape (6,) each, SI units.

    The MIT fields: q_ref [rad] (includes any saturation shift), qd_ref [rad/s], kp [N*m/rad],
    kd [N*m*s/rad], tau_ff [N*m] (|tau_ff| <= tau_ff_max). `q_des` [rad] is the law's reference
    before the shift (what a supervisor checks against the joint limits); `gravity` [N*m] the
    g(q) it carries and `inertial` [N*m] the M(q) qdd_ref (zeros when none was given).
    `saturation` lists the joints whose feed-forward was saturated.
    """

    q_des: FloatArray
    gravity: FloatArray
    saturation: list[FeedForwardSaturation] = field(default_factory=list)
    inertial: FloatArray = field(default_factory=lambda: _ZERO)

    def drive_torque(self, q: npt.ArrayLike, qd: npt.ArrayLike) -> FloatArray:
        """The torque [N*m] the drive produces at measured (q, qd) for this command."""
        return drive_torque(self, q, qd)

    def changes(self) -> list[Change]:
        """The feed-forward saturations as change records (what the supervisor reports)."""
        return [Change(f"tau_ff[{x.joint}]", x.requested, x.sent,
                       f"PiPER MIT feed-forward field +-8 N*m (reference shifted "
                       f"{x.ref_shift_rad:.4f} rad, unmet {x.unmet_nm:.3f} N*m)")
                for x in self.saturation]


def drive_torque(cmd: MitCommand, q: npt.ArrayLike, qd: npt.ArrayLike) -> FloatArray:
    """The PiPER drive's MIT law: kp (q_ref - q) + kd (qd_ref - qd) + tau_ff [N*m], shape (6,)."""
    qa = np.asarray(q, dtype=np.float64)
    qda = np.asarray(qd, dtype=np.float64)
    out: FloatArray = cmd.kp * (cmd.q_ref - qa) + cmd.kd * (cmd.qd_ref - qda) + cmd.tau_ff
    return out


def stiffness_command(
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    q_ref: npt.ArrayLike,
    qd_ref: npt.ArrayLike,
    gravity: npt.ArrayLike,
    gains: StiffnessGains,
    tau_ff_max: float = ceilings.PIPER_MIT_TORQUE_FF_MAX_NM,
    *,
    ref_shift_max_rad: float = REF_SHIFT_MAX_RAD,
    inertial: npt.ArrayLike | None = None,
) -> StiffnessCommand:
    """The MIT command for tau = g(q) + inertial + Kp (q_ref - q) + Kd (qd_ref - qd), shapes (6,).

    q [rad], qd [rad/s]: measured; q_ref, qd_ref: the reference (trajectory); gravity: g(q) [N*m]
    at the measured q; inertial: the reference's acceleration as torque, M(q) qdd_ref [N*m]
    (None: zero). The feed-forward carries their sum, clamped to +-tau_ff_max; a clamped joint's
    q_ref is shifted by remainder / kp (at most `ref_shift_max_rad`) and reported. Raises
    StiffnessError on a bad shape, a non-finite value, or a bad tau_ff_max.
    """
    # One (8, 6) block: rows 0-4 the inputs, 5 the sent position reference (starts as q_ref), 6
    # the feed-forward (g + inertial), 7 the inertial term. Built, validated and frozen at once
    # (this runs twice per 5 ms period); rows are read-only views. The law itself needs only the
    # feed-forward; q and qd are validated so a NaN measurement never passes.
    names = ("q", "qd", "q_ref", "qd_ref", "gravity", "inertial")
    inert = _ZERO if inertial is None else inertial
    inputs = (q, qd, q_ref, qd_ref, gravity, inert)
    try:
        block = np.array((q, qd, q_ref, qd_ref, gravity, q_ref, gravity, inert),
                         dtype=np.float64)
    except (ValueError, TypeError):
        block = np.empty(0)
    if block.shape != (8, N_JOINTS):
        for name, x in zip(names, inputs, strict=True):
            _vec(name, x)
        raise StiffnessError(f"inputs must have shape ({N_JOINTS},) each")
    if not np.isfinite(block).all():
        for name, row in zip(names, (*block[:5], block[7]), strict=True):
            _vec(name, row)
    if inertial is not None:
        block[6] += block[7]
    if not (math.isfinite(tau_ff_max) and 0.0 <= tau_ff_max <= ceilings.PIPER_MIT_TORQUE_FF_MAX_NM):
        raise StiffnessError(
            f"tau_ff_max = {tau_ff_max} N*m must be within "
            f"[0, {ceilings.PIPER_MIT_TORQUE_FF_MAX_NM}] (the MIT torque field)"
        )
    if not (math.isfinite(ref_shift_max_rad) and ref_shift_max_rad >= 0.0):
        raise StiffnessError(f"ref_shift_max_rad = {ref_shift_max_rad} must be finite, >= 0")
    saturation: list[FeedForwardSaturation] = []
    for jj, gj in enumerate(block[6].tolist()):  # |f_j| > tau_ff_max: saturate, shift p_ref
        if gj > tau_ff_max or gj < -tau_ff_max:
            sent = math.copysign(tau_ff_max, gj)
            block[6, jj] = sent
            rem = gj - sent
            kp = float(gains.kp[jj])
            shift = 0.0 if kp == 0.0 else rem / kp
            if abs(shift) > ref_shift_max_rad:
                shift = math.copysign(ref_shift_max_rad, shift)
            block[5, jj] = block[2, jj] + shift
            unmet = rem - kp * shift
            if abs(unmet) <= 1e-9 * max(1.0, abs(rem)):
                unmet = 0.0  # rounding of rem / kp * kp, not a bound
            saturation.append(FeedForwardSaturation(jj, gj, sent, shift, unmet))
    block.flags.writeable = False
    return StiffnessCommand(
        q_ref=block[5],
        qd_ref=block[3],
        kp=gains.kp,
        kd=gains.kd,
        tau_ff=block[6],
        q_des=block[2],
        gravity=block[4],
        saturation=saturation,
        inertial=block[7],
    )


def hold_command(
    q_now: npt.ArrayLike,
    gravity: npt.ArrayLike,
    gains: StiffnessGains,
    tau_ff_max: float = ceilings.PIPER_MIT_TORQUE_FF_MAX_NM,
    *,
    ref_shift_max_rad: float = REF_SHIFT_MAX_RAD,
) -> StiffnessCommand:
    """The arm's stop: hold q_now [rad] with gravity [N*m] + stiffness, zero velocity reference.

    Never zero torque: the drive keeps the spring around q_now and the feed-forward keeps gravity
    (saturation handled as in `stiffness_command`). Call it with the pose latched when the stop
    began and gravity at the current measurement, so a pushed arm returns to where it stopped.
    """
    try:
        return stiffness_command(q_now, _ZERO, q_now, _ZERO, gravity, gains, tau_ff_max,
                                 ref_shift_max_rad=ref_shift_max_rad)
    except StiffnessError:
        _vec("q_now", q_now)  # name q_now when it is the bad input
        raise
