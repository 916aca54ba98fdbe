"""SE(2), the plane's rigid motions: poses, body twists, angle wrapping (REP-103, m and rad).

Frame: x forward, y left, yaw counter-clockwise seen from above. Values are small immutable types
that refuse non-finite input (:class:`KinematicsError` naming the field); nothing reads a clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from yor_host.core.errors import RefusedError

_TAU: Final[float] = 2.0 * math.pi
# Below this angle [rad] the SE(2) coefficients use their Taylor series (exact to double precision).
_SERIES_BELOW_RAD: Final[float] = 1e-6


class KinematicsError(RefusedError):
    """Bad kinematics input; `field` names the offending input when there is one."""

    def __init__(self, message: str, field: str | None = None) -> None:
        self.field = field
        super().__init__(message)


def finite(field: str, value: float) -> float:
    if not math.isfinite(value):
        raise KinematicsError(f"{field} = {value!r} is not finite", field=field)
    return value


def wrap_angle(angle_rad: float) -> float:
    """`angle_rad` wrapped to (-pi, pi]."""
    finite("angle_rad", angle_rad)
    wrapped = math.remainder(angle_rad, _TAU)  # in [-pi, pi]
    return math.pi if wrapped <= -math.pi else wrapped



@dataclass(frozen=True, slots=True)
class Twist2d:
    """A body-frame displacement on SE(2): dx [m] forward, dy [m] left, dtheta [rad] CCW.

    The pose reached by holding the body velocity (dx, dy, dtheta) per unit time for one unit time
    (the SE(2) exponential; `SE2.exp`).
    """

    dx_m: float = 0.0
    dy_m: float = 0.0
    dtheta_rad: float = 0.0

    def __post_init__(self) -> None:
        finite("Twist2d.dx_m", self.dx_m)
        finite("Twist2d.dy_m", self.dy_m)
        finite("Twist2d.dtheta_rad", self.dtheta_rad)


# -- SE(2) coefficients shared with odometry -------------------------------------------------------


def exp_coefficients(w: float) -> tuple[float, float]:
    """(s, c) = (sin w / w, (1 - cos w) / w): a twist of angle w translates by [[s, -c], [c, s]] @
    (dx, dy)."""
    if abs(w) < _SERIES_BELOW_RAD:
        w2 = w * w
        return (1.0 - w2 / 6.0, w * (0.5 - w2 / 24.0))
    half_sin = math.sin(0.5 * w)
    # 1 - cos w = 2 sin^2(w/2): no cancellation at small w.
    return (math.sin(w) / w, 2.0 * half_sin * half_sin / w)


def log_coefficient(w: float) -> float:
    """a = (w/2) cot(w/2): (dx, dy) = [[a, w/2], [-w/2, a]] @ translation inverts the exp."""
    if abs(w) < _SERIES_BELOW_RAD:
        return 1.0 - w * w / 12.0
    half = 0.5 * w
    return half * math.cos(half) / math.sin(half)



@dataclass(frozen=True, slots=True)
class SE2:
    """A planar pose: position (x, y) [m] and heading theta [rad], stored wrapped to (-pi, pi].

    As a transform it maps points of its own frame into the parent frame: p_parent = R(theta) p + t.
    """

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0

    def __post_init__(self) -> None:
        finite("SE2.x", self.x)
        finite("SE2.y", self.y)
        finite("SE2.theta", self.theta)
        object.__setattr__(self, "theta", wrap_angle(self.theta))

    def compose(self, other: SE2) -> SE2:
        """self * other: `other` (expressed in this pose's frame) seen from this pose's parent."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return SE2(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            self.theta + other.theta,
        )

    def __matmul__(self, other: SE2) -> SE2:
        return self.compose(other)

    def inverse(self) -> SE2:
        """The transform back: self.compose(self.inverse()) is the identity."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return SE2(-c * self.x - s * self.y, s * self.x - c * self.y, -self.theta)

    def relative_to(self, origin: SE2) -> SE2:
        """This pose expressed in `origin`'s frame: origin.inverse() * self."""
        return origin.inverse().compose(self)

    @staticmethod
    def exp(twist: Twist2d) -> SE2:
        """The pose reached by holding the body velocity `twist` (per unit time) for unit time."""
        s, c = exp_coefficients(twist.dtheta_rad)
        return SE2(
            s * twist.dx_m - c * twist.dy_m,
            c * twist.dx_m + s * twist.dy_m,
            twist.dtheta_rad,
        )

    def log(self) -> Twist2d:
        """The twist whose exponential is this pose (dtheta in (-pi, pi])."""
        w = self.theta
        a = log_coefficient(w)
        half = 0.5 * w
        return Twist2d(a * self.x + half * self.y, -half * self.x + a * self.y, w)

