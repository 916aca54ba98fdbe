"""Pure conversions between what the ZED SDK gives and what the runtime's sensor inputs take.

Frames (4x4 homogeneous transforms, ``a_t_b`` = the pose of frame b in frame a):

* ``eye``: the ZED's left eye with REP-103 axes (x forward, y left, z up): what the SDK reports
  poses and points in, because :mod:`yor_host.camera.zed` opens it with
  ``COORDINATE_SYSTEM.RIGHT_HANDED_Z_UP_X_FWD`` and metres.
* ``optical``: the same eye with the optical axes the runtime's ``depth_cloud`` takes (x right,
  y down, z forward): ``EYE_T_OPTICAL``.
* ``base``: the robot's base (origin on the floor under the footprint centre, REP-103). The eye
  is mounted (``[camera] mount_*``) on the top of the lift, which stands ``height_m`` (the
  lift's shoulder height, from the runtime's state) above the base's origin, or on the base
  itself: ``base_t_eye(height_m)``.
* ``world``: a tracking session's world frame (the eye's pose when tracking was enabled).
* ``map``: the runtime's map frame, in which ``slam_pose`` is given. A session is anchored to
  it once (:meth:`PoseFrames.anchor`): at the runtime's pose of the base at that moment (its
  fused pose; its odometry before any SLAM pose, which is where the map frame starts), or at the
  map's origin without a runtime. Then ``map_t_base = map_t_world . world_t_eye .
  base_t_eye(height_m)^-1``.

Tracking state to pose quality (:class:`TrackingQuality`): ``ok`` only while the SDK's tracking
state is ``OK`` and its odometry status (when the SDK reports one) is ``OK``; anything else is
tracking loss (the pose is sent with ``ok = false``: the runtime neither fuses it nor maps with
it). ``loop_closure`` (the pose may jump: the fusion takes it ungated) on the first pose of a run
of ``LOOP_CLOSED`` spatial-memory status, on the first good pose after a loss (the SDK may have
relocalized) and on the first pose after an anchoring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Final

import numpy as np
import numpy.typing as npt

from yor_host.config.camera import CameraConfig
from yor_host.core.errors import RefusedError

FloatArray = npt.NDArray[np.float64]

#: The optical frame's axes in the eye's REP-103 axes: x_opt = -y_eye, y_opt = -z_eye,
#: z_opt = x_eye.
EYE_T_OPTICAL: Final[FloatArray] = np.array([[0.0, 0.0, 1.0, 0.0],
                                             [-1.0, 0.0, 0.0, 0.0],
                                             [0.0, -1.0, 0.0, 0.0],
                                             [0.0, 0.0, 0.0, 1.0]])

#: Tracking states and statuses the SDK reports when all is well.
TRACKING_OK: Final[str] = "OK"
LOOP_CLOSED: Final[str] = "LOOP_CLOSED"


class FrameError(RefusedError):
    """An input the conversions cannot take (a non-rigid transform, a bad array shape)."""


def rpy_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    """The rotation R = Rz(yaw) Ry(pitch) Rx(roll) (REP-103 fixed-axis roll, pitch, yaw)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def transform(rotation: FloatArray, translation: FloatArray | tuple[float, ...]) -> FloatArray:
    t = np.eye(4)
    t[:3, :3] = rotation
    t[:3, 3] = translation
    return t


def invert(t: FloatArray) -> FloatArray:
    """The inverse of a rigid transform."""
    r = t[:3, :3]
    out = np.eye(4)
    out[:3, :3] = r.T
    out[:3, 3] = -r.T @ t[:3, 3]
    return out


def planar(x_m: float, y_m: float, yaw_rad: float) -> FloatArray:
    """A base pose on the floor (z = 0) as a 4x4 transform."""
    return transform(rpy_matrix(0.0, 0.0, yaw_rad), (x_m, y_m, 0.0))


def quat_xyzw_matrix(q: npt.ArrayLike) -> FloatArray:
    """The rotation of a quaternion given (x, y, z, w) as the SDK's ``Orientation`` holds it
    (normalized first; FrameError for a zero or non-finite one)."""
    x, y, z, w = (float(v) for v in np.asarray(q, dtype=np.float64).reshape(4))
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or n < 1e-9:
        raise FrameError(f"orientation {[x, y, z, w]} is not a rotation (norm {n})")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def matrix_quat_wxyz(r: FloatArray) -> FloatArray:
    """A rotation matrix as a unit quaternion (w, x, y, z), w >= 0 (Shepperd's method)."""
    m = np.asarray(r, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    out = np.array(q)
    out /= np.linalg.norm(out)
    return -out if out[0] < 0 else out


def yaw_of(t: FloatArray) -> float:
    """The heading of a transform's x axis in the x-y plane (rad)."""
    return math.atan2(float(t[1, 0]), float(t[0, 0]))


def check_rigid(name: str, t: FloatArray) -> FloatArray:
    """``t`` as a float64 (4, 4) rigid transform, or FrameError naming ``name``."""
    a = np.asarray(t, dtype=np.float64)
    if a.shape != (4, 4) or not np.all(np.isfinite(a)):
        raise FrameError(f"{name} must be a finite (4, 4) transform, got shape {a.shape}")
    r = a[:3, :3]
    if (not np.allclose(r.T @ r, np.eye(3), atol=1e-3) or abs(np.linalg.det(r) - 1.0) > 1e-3
            or not np.allclose(a[3], (0.0, 0.0, 0.0, 1.0))):
        raise FrameError(f"{name} is not a rigid transform (rotation orthonormal with det 1 "
                         "within 0.001, last row 0 0 0 1)")
    return a


# -- the mount -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Mount:
    """The eye on its mount: ``parent_t_eye`` on the top of the lift (``on_lift``) or on the
    base."""

    parent_t_eye: FloatArray
    on_lift: bool

    @classmethod
    def from_config(cls, c: CameraConfig) -> Mount:
        r = rpy_matrix(c.mount_roll_rad, c.mount_pitch_rad, c.mount_yaw_rad)
        return cls(transform(r, (c.mount_x_m, c.mount_y_m, c.mount_z_m)),
                   c.mount_frame == "lift_top")

    def base_t_eye(self, lift_height_m: float | None) -> FloatArray:
        """The eye on the base; on the lift's top, ``lift_height_m`` (the shoulder height above
        the base's origin) is needed (FrameError without it)."""
        if not self.on_lift:
            return self.parent_t_eye.copy()
        if lift_height_m is None or not math.isfinite(lift_height_m):
            raise FrameError("the camera is on the lift's top: the lift's height is needed "
                             f"(got {lift_height_m})")
        out = self.parent_t_eye.copy()
        out[2, 3] += lift_height_m
        return out

    def base_t_optical(self, lift_height_m: float | None) -> FloatArray:
        """The optical frame on the base (the ``depth_cloud`` message's ``base_t_camera``)."""
        return self.base_t_eye(lift_height_m) @ EYE_T_OPTICAL


# -- poses ---------------------------------------------------------------------------------------


@dataclass
class PoseFrames:
    """A tracking session's world frame placed in the map frame (see the module docstring)."""

    mount: Mount
    map_t_world: FloatArray | None = None
    anchors: int = 0

    def anchor(self, world_t_eye: FloatArray, base_t_eye: FloatArray,
               map_t_base: FloatArray) -> None:
        """Place the session's world so that the eye's pose now (``world_t_eye``, the eye on the
        base ``base_t_eye``) is the base at ``map_t_base``."""
        self.map_t_world = map_t_base @ base_t_eye @ invert(check_rigid("world_t_eye",
                                                                        world_t_eye))
        self.anchors += 1

    def reset(self) -> None:
        """A new session (the camera reopened): its world frame must be anchored again."""
        self.map_t_world = None

    def map_t_base(self, world_t_eye: FloatArray, base_t_eye: FloatArray) -> FloatArray:
        if self.map_t_world is None:
            raise FrameError("the tracking session is not anchored in the map frame yet")
        return self.map_t_world @ check_rigid("world_t_eye", world_t_eye) @ invert(base_t_eye)


def slam_message(map_t_base: FloatArray) -> tuple[list[float], list[float]]:
    """``slam_pose``'s ``position_m`` (x, y, z) and ``quat_wxyz`` of a base pose."""
    return ([float(v) for v in map_t_base[:3, 3]],
            [float(v) for v in matrix_quat_wxyz(map_t_base[:3, :3])])


# -- tracking state --------------------------------------------------------------------------


@dataclass
class TrackingQuality:
    """The SDK's tracking state per frame to the pose's ``ok`` and ``loop_closure`` (see the
    module docstring). ``lost_since`` is the stamp of the first bad frame of a loss."""

    was_ok: bool | None = None
    was_closed: bool = False
    lost_since: float | None = None
    losses: int = 0
    closures: int = 0
    events: list[str] = field(default_factory=list)

    def update(self, stamp_s: float, tracking: str, odometry: str = "",
               spatial_memory: str = "") -> tuple[bool, bool]:
        ok = tracking == TRACKING_OK and odometry in ("", TRACKING_OK)
        closed = spatial_memory == LOOP_CLOSED
        closure = False
        if ok:
            if closed and not self.was_closed:
                closure = True
                self.events.append(f"loop closure at {stamp_s:.3f} s")
            if self.was_ok is False:
                closure = True  # back after a loss: the SDK may have relocalized
                lost = stamp_s - (self.lost_since if self.lost_since is not None else stamp_s)
                self.events.append(f"tracking back at {stamp_s:.3f} s after {lost:.2f} s "
                                   f"({tracking})")
                self.lost_since = None
        elif self.was_ok is not False:
            self.losses += 1
            self.lost_since = stamp_s
            why = tracking if tracking != TRACKING_OK else f"odometry {odometry}"
            self.events.append(f"tracking lost at {stamp_s:.3f} s ({why})")
        self.closures += int(closure)
        self.was_ok = ok
        self.was_closed = closed and ok
        return ok, closure


# -- clouds and images -----------------------------------------------------------------------


def cloud_points(xyz: npt.ArrayLike, depth_min_m: float, depth_max_m: float,
                 max_points: int) -> npt.NDArray[np.float32]:
    """The SDK's cloud ((H, W, 3) or (H, W, 4) float, the eye's REP-103 axes; NaN/inf where no
    depth) as ``depth_cloud`` points: (N, 3) float32 in the optical frame, only finite points
    whose depth (along the optical axis: the eye's x) is within ``[depth_min_m, depth_max_m]``,
    decimated evenly (every k-th of the row-major order, deterministic) to at most
    ``max_points``."""
    a = np.asarray(xyz)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise FrameError(f"a cloud must be (H, W, 3) or (H, W, 4), got {a.shape}")
    if max_points < 1:
        raise FrameError(f"max_points must be >= 1, got {max_points}")
    pts = a[:, :, :3].reshape(-1, 3).astype(np.float32, copy=False)
    with np.errstate(invalid="ignore"):
        keep = np.all(np.isfinite(pts), axis=1)
        depth = pts[:, 0]
        keep &= (depth >= depth_min_m) & (depth <= depth_max_m)
    pts = pts[keep]
    n = pts.shape[0]
    if n > max_points:
        pts = pts[np.arange(max_points, dtype=np.int64) * n // max_points]
    # p_optical = R^T p_eye with R = EYE_T_OPTICAL's rotation: (-y, -z, x).
    out = np.empty_like(pts)
    out[:, 0] = -pts[:, 1]
    out[:, 1] = -pts[:, 2]
    out[:, 2] = pts[:, 0]
    return out


def cloud_limit(max_points: int, api_max_points: int, api_max_bytes: int) -> int:
    """The points a ``depth_cloud`` may carry: the camera's and the API's limit, and its byte
    limit less 4 KiB for the header and the transform (12 bytes a float32 point)."""
    return max(1, min(max_points, api_max_points, (api_max_bytes - 4096) // 12))


def rgb_image(bgra: npt.ArrayLike) -> npt.NDArray[np.uint8]:
    """The SDK's (H, W, 4) uint8 BGRA image as a contiguous (H, W, 3) RGB one."""
    a = np.asarray(bgra)
    if a.ndim != 3 or a.shape[2] != 4 or a.dtype != np.uint8:
        raise FrameError(f"an image must be (H, W, 4) uint8 BGRA, got {a.shape} {a.dtype}")
    return np.ascontiguousarray(a[:, :, 2::-1])


__all__ = [
    "EYE_T_OPTICAL", "FrameError", "Mount", "PoseFrames", "TrackingQuality", "check_rigid",
    "cloud_limit", "cloud_points", "invert", "matrix_quat_wxyz", "planar", "quat_xyzw_matrix",
    "rgb_image", "rpy_matrix", "slam_message", "transform", "yaw_of",
]
