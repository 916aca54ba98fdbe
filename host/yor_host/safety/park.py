"""The arms' supported park: the pose on the park rest, how the arm gets there, and the check
that must pass before the PiPER may be disabled (a disabled PiPER falls under gravity, damped).

The rest (``yor_host/data/models/yor.xml``, bodies ``left_park_rest`` / ``right_park_rest``, a
part the builder mounts; dimensions there) has three pads parallel to the shoulder-plate wing:
under the upper arm at the elbow, under the gripper's palm and under the closed jaws' tips.
Parallel to the wing because the PiPER's J2, J3 and J5 axes lie along the wing on YOR's 45 deg
mount: the folded arm settles along the wing normal, not straight down (pads level with the floor
let it slide off).

Why this pose (:data:`PARK_POSE_LEFT_RAD`, J1 = -90 deg, the arm folded 0.1 rad inside the J2/J3
stops, wrist straight, jaws closed):

* J1 = -90 deg folds the arm along the wing's downhill direction, the bottom of J1's own swing
  (gravity's pull across the fold plane is zero there and restoring), and puts the fold plane
  perpendicular to the planes the upper arm sweeps when working (J1 near 0): pads near the
  shoulder would otherwise sit in the way of every forward reach. The component of gravity along
  the wing then runs along the links (carried by the bearings), so no side wall is needed.
* 0.1 rad (> 50 mrad) inside the J2 and J3 stops: the arm never rests on a stop, so the
  emulated arm's (and the SDK's) joint-limit flag never latches the supervisor.
* The gravity torques there (``YorModel.gravity_torques``, N*m) are about (-0.12, 1.2, -3.3,
  0.10, -1.0, 0.09): J2, J3 and J5 push the arm onto the pads (elbow pad: J2; palm and jaw pads:
  the gripper, and through J5 the forearm, J3). J1, J4 and J6 carry < 0.15 N*m.
* Simulated disable (the emulator's zero torque plus damping, 5 s): the EE moves ~1.0 mm with
  the model's joint friction (0.3 N*m), ~1.5 mm with none at all, i.e. contact carries it.

Getting there: a joint-space approach pose above the rest (:data:`APPROACH_OFFSET_RAD`), then the
seat: the park pose pressed :data:`SEAT_PRELOAD_RAD` further into the rest on J2, J3 and J5, so
the stiffness law leans the arm on the pads with ``kp x preload`` (a few N*m). Resting on the
pads, the arm stops at the park pose; without a rest it would go on to the seat target, out of
:data:`PARK_TOLERANCE_RAD` (< the preload): the at-rest check before the disable therefore also
finds a missing or misplaced rest.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Final

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

# J1..J6 [rad] of the left arm on its rest; the right arm's is the mirror image.
PARK_POSE_LEFT_RAD: Final[tuple[float, ...]] = (-math.pi / 2, 0.1, -0.1, 0.0, 0.0, 0.0)
# Left -> right joint mirror (J1, J4 and J6 change sign), as everywhere in the project.
MIRROR: Final[tuple[float, ...]] = (-1.0, 1.0, 1.0, -1.0, 1.0, -1.0)
# Approach: the park pose lifted off the rest (elbow up 0.25 rad, forearm unfolded 0.35 rad,
# gripper pitched up 0.15 rad: every pad clear by > 1 cm, so the model's collision check passes).
APPROACH_OFFSET_RAD: Final[tuple[float, ...]] = (0.0, 0.25, -0.35, 0.0, -0.15, 0.0)
# Seat: how far past the park pose the reference goes, into the rest (J2 down, J3 and J5 folding).
SEAT_PRELOAD_RAD: Final[tuple[float, ...]] = (0.0, -0.03, 0.03, 0.0, 0.03, 0.0)
# At rest on the rest: every joint within this of the park pose [rad] (the seat settles within
# ~6 mrad; without a rest the arm would end 30 mrad away on J2, J3 and J5) ...
PARK_TOLERANCE_RAD: Final[float] = 0.012
# ... and every joint slower than this [rad/s] for PARK_SETTLE_S.
PARK_REST_RADPS: Final[float] = 0.02
PARK_SETTLE_S: Final[float] = 0.3
# Model bodies of the rests (their contacts with the arm's own links are the point of parking).
REST_BODY: Final[dict[str, str]] = {"left": "left_park_rest", "right": "right_park_rest"}


def _side(side: str) -> str:
    if side not in ("left", "right"):
        raise ValueError(f"arm side must be 'left' or 'right', got {side!r}")
    return side


def _for_side(side: str, left: Sequence[float]) -> FloatArray:
    v = np.array(left, dtype=np.float64)
    return v * np.array(MIRROR) if _side(side) == "right" else v


def park_pose(side: str) -> FloatArray:
    """The park pose of ``side`` [rad] (6,)."""
    return _for_side(side, PARK_POSE_LEFT_RAD)


def approach_pose(side: str) -> FloatArray:
    """The pose above the rest the park passes through [rad] (6,)."""
    return park_pose(side) + _for_side(side, APPROACH_OFFSET_RAD)


def seat_pose(side: str) -> FloatArray:
    """The reference that leans the arm onto the rest [rad] (6,)."""
    return park_pose(side) + _for_side(side, SEAT_PRELOAD_RAD)


def allowed_rest_contacts(side: str, pairs: Sequence[str]) -> list[str]:
    """``pairs`` (``"bodyA|bodyB"``, as ``YorModel.check_self_collision`` gives them) without the
    contacts a park is meant to make: the arm's own links with its own rest."""
    s = _side(side)
    rest = REST_BODY[s]
    out = []
    for p in pairs:
        a, _, b = p.partition("|")
        other = b if a == rest else a if b == rest else None
        if other is not None and other.startswith(f"{s}_"):
            continue
        out.append(p)
    return out


def park_error(side: str, q: npt.ArrayLike, qd: npt.ArrayLike,
               tolerance_rad: float = PARK_TOLERANCE_RAD,
               rest_radps: float = PARK_REST_RADPS) -> str:
    """Why the arm is not at rest at its park pose ("" when it is): the first joint out of the
    tolerance, naming the joint, its angle, its distance from the park pose and the tolerance;
    else the first joint still moving."""
    target = park_pose(side)
    qa = np.asarray(q, dtype=np.float64)
    qda = np.asarray(qd, dtype=np.float64)
    if qa.shape != (6,) or qda.shape != (6,) or not (np.isfinite(qa).all()
                                                      and np.isfinite(qda).all()):
        return f"{side} arm: no valid measurement of q/qd ({qa.tolist()}, {qda.tolist()})"
    for j in range(6):
        err = float(qa[j] - target[j])
        if abs(err) > tolerance_rad:
            return (f"{side} arm joint {j + 1} at {qa[j]:.4f} rad is {abs(err):.4f} rad from its "
                    f"park pose {target[j]:.4f} rad (tolerance {tolerance_rad:.4f} rad)")
    for j in range(6):
        if abs(qda[j]) > rest_radps:
            return (f"{side} arm joint {j + 1} still moving at {qda[j]:.4f} rad/s (at rest "
                    f"means below {rest_radps:.4f} rad/s)")
    return ""
