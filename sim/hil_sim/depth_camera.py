"""Simulated ZED 2i depth: a pinhole ray grid cast into the MuJoCo scene with one mj_multiRay.

The camera is a MuJoCo site (``head_camera`` in yor.xml: on top of the lift, its mount an
estimate) whose axes are the ROS optical frame: z along the optical axis, x right, y down. A
capture casts one ray through the centre of every pixel of a ``width_px x height_px`` pinhole
grid spanning ``hfov_deg x vfov_deg`` (separate focal lengths fx, fy so that both angles are
exact), returns the hits as camera-frame points and the camera's world pose.

* Depth is z-depth (the distance along the optical axis, what a ZED depth map stores): each ray
  direction is ``(u / fx, v / fy, 1)`` in the camera frame, unnormalised, so mj_multiRay's ray
  parameter *is* the depth.
* Noise: stereo depth error grows with the square of the depth (``sigma_z = z^2 sigma_d /
  (f b)``); here ``sigma_z = depth_noise_rel * z^2 / 1 m`` along the ray (the point moves along
  its pixel's ray). 0.003 reproduces the ZED 2i datasheet's "< 1 % up to 3 m, < 5 % up to 15 m"
  (0.9 % at 3 m, 4.5 % at 15 m) [as recalled, not re-verified here; project estimate].
* No return: a ray that hits nothing, or whose (noisy) depth is outside
  ``[min_range_m, max_range_m]``, gives no point.
* The robot never sees itself: the rays test only geoms in `CAMERA_GEOM_GROUP` (2). The scene
  must be prepared with `assign_camera_groups` (`hil_sim.nav_world.NavWorld` does it), which puts
  every geom that does not belong to the robot into that group and leaves the robot's geoms in
  their own groups (0: collision, 1: visual). The constructor refuses a model where any geom of
  the camera's own robot is in the camera's group, or where the group is empty.

The caller keeps the kinematics current (mj_kinematics / mj_forward after moving anything); a
capture reads ``site_xpos``/``site_xmat`` and the geoms' poses from `data` and changes nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import mujoco
import numpy as np
import numpy.typing as npt

from yor_host.core.errors import RefusedError

FloatArray = npt.NDArray[np.float64]

# The one geom group the camera sees (MuJoCo's viewer shows groups 0-2 by default, so the scene
# stays visible there); the robot's geoms keep groups 0 and 1.
CAMERA_GEOM_GROUP: Final[int] = 2
DEFAULT_CAMERA_SITE: Final[str] = "head_camera"


class DepthCameraError(RefusedError):
    """Bad camera parameters or a model the camera cannot be used in."""


@dataclass(frozen=True)
class DepthCameraParams:
    """The simulated depth camera (SI units, degrees for the fields of view).

    ``hfov_deg``/``vfov_deg``: ZED 2i datasheet field of view, 110 deg (H) x 70 deg (V).
    ``min_range_m``: the ZED 2i (2.1 mm lens) depth range starts at 0.3 m (Stereolabs, "Depth
    Settings"; its maximum is 20 m). ``max_range_m`` 6 m: indoor cap [project choice; the room is
    6 m across and the ZED SDK lets the application set a maximum depth]. The grid of 96 x 54
    rays (16:9 like the camera's images, ~5k rays) is a down-sampled cloud [project choice: the
    paper down-samples the live cloud; ~5k rays keep a capture around a millisecond].
    ``rate_hz`` 15: the live cloud's rate [project choice; 15 fps is one of the ZED's frame rates]
    and ``map_rate_hz`` 5: the global map's update rate (paper: voxel map "at 5 Hz"). The
    camera does not schedule itself: the runner captures at these rates.
    """

    width_px: int = 96
    height_px: int = 54
    hfov_deg: float = 110.0
    vfov_deg: float = 70.0
    min_range_m: float = 0.3
    max_range_m: float = 6.0
    depth_noise_rel: float = 0.003  # sigma_z = depth_noise_rel * z^2 / (1 m) [estimate]
    rate_hz: float = 15.0
    map_rate_hz: float = 5.0

    def __post_init__(self) -> None:
        for name in ("width_px", "height_px"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise DepthCameraError(f"DepthCameraParams.{name} must be an int >= 1, "
                                       f"got {value!r}")
        for name in ("hfov_deg", "vfov_deg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 < value < 180.0):
                raise DepthCameraError(f"DepthCameraParams.{name} must be in (0, 180), "
                                       f"got {value!r}")
        for name in ("min_range_m", "depth_noise_rel"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise DepthCameraError(f"DepthCameraParams.{name} must be finite and >= 0, "
                                       f"got {value!r}")
        for name in ("rate_hz", "map_rate_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise DepthCameraError(f"DepthCameraParams.{name} must be finite and > 0, "
                                       f"got {value!r}")
        if not (math.isfinite(self.max_range_m) and self.max_range_m > self.min_range_m):
            raise DepthCameraError(
                f"DepthCameraParams.max_range_m must be finite and > min_range_m "
                f"({self.min_range_m!r}), got {self.max_range_m!r}"
            )

    @property
    def n_rays(self) -> int:
        return self.width_px * self.height_px

    @property
    def fx_px(self) -> float:
        """Focal length in pixels along x (image width over the horizontal field of view)."""
        return 0.5 * self.width_px / math.tan(math.radians(0.5 * self.hfov_deg))

    @property
    def fy_px(self) -> float:
        return 0.5 * self.height_px / math.tan(math.radians(0.5 * self.vfov_deg))


def ray_directions(params: DepthCameraParams) -> FloatArray:
    """(height*width, 3) camera-frame ray directions ``(x, y, 1)`` through the pixel centres.

    Row-major: row 0 is the top of the image (y most negative, up), column 0 the left (x most
    negative). Each direction's z is 1, so the ray parameter is the z-depth.
    """
    u = (np.arange(params.width_px) + 0.5 - 0.5 * params.width_px) / params.fx_px
    v = (np.arange(params.height_px) + 0.5 - 0.5 * params.height_px) / params.fy_px
    uu, vv = np.meshgrid(u, v)  # (H, W)
    return np.column_stack((uu.ravel(), vv.ravel(), np.ones(uu.size)))


def robot_geom_ids(model: mujoco.MjModel, body: str) -> npt.NDArray[np.int64]:
    """Ids of the geoms of the robot that `body` belongs to (same root body, not the world)."""
    bid = model.body(body).id
    root = int(model.body_rootid[bid])
    if root == 0:
        raise DepthCameraError(f"body {body!r} is part of the world body, not of a robot")
    roots = model.body_rootid[model.geom_bodyid]
    return np.flatnonzero(roots == root).astype(np.int64)


def assign_camera_groups(spec: mujoco.MjSpec, robot_body: str = "base") -> int:
    """Put every geom outside `robot_body`'s subtree into `CAMERA_GEOM_GROUP`; return how many.

    The robot's own geoms keep their groups (the camera must not see the robot; none of them may
    be in `CAMERA_GEOM_GROUP` already). Call before `spec.compile()`.
    """
    if spec.body(robot_body) is None:
        raise DepthCameraError(f"no body {robot_body!r} in the spec")
    count = 0
    for geom in spec.geoms:
        if _in_subtree(geom.parent, robot_body):
            if geom.group == CAMERA_GEOM_GROUP:
                raise DepthCameraError(
                    f"robot geom {geom.name!r} is in the camera's group {CAMERA_GEOM_GROUP}"
                )
            continue
        geom.group = CAMERA_GEOM_GROUP
        count += 1
    return count


def _in_subtree(body: mujoco.MjsBody, root: str) -> bool:
    """Whether `body` is the body named `root` or one of its descendants (names are unique)."""
    while body is not None and body.name != "world":
        if body.name == root:
            return True
        body = body.parent
    return False


class DepthCamera:
    """One simulated depth camera at a site of `model`; `capture` casts all its rays at once."""

    def __init__(self, model: mujoco.MjModel, params: DepthCameraParams | None = None,
                 site: str = DEFAULT_CAMERA_SITE) -> None:
        self.model = model
        self.params = DepthCameraParams() if params is None else params
        try:
            self.site_id = int(model.site(site).id)
        except KeyError as exc:
            raise DepthCameraError(f"no site {site!r} in the model") from exc
        self.site = site
        body = model.body(int(model.site_bodyid[self.site_id])).name
        own = robot_geom_ids(model, body)
        seen = model.geom_group[own] == CAMERA_GEOM_GROUP
        if np.any(seen):
            names = [model.geom(int(g)).name for g in own[seen]]
            raise DepthCameraError(
                f"the camera's robot has geoms in the camera's group {CAMERA_GEOM_GROUP}: "
                f"{names[:5]}; prepare the scene with assign_camera_groups"
            )
        if not np.any(model.geom_group == CAMERA_GEOM_GROUP):
            raise DepthCameraError(
                f"no geom in the camera's group {CAMERA_GEOM_GROUP}: prepare the scene with "
                "assign_camera_groups (hil_sim.nav_world.NavWorld does)"
            )
        self.directions = ray_directions(self.params)  # (N, 3), camera frame, z = 1
        n = self.params.n_rays
        self._geomgroup = np.zeros(6, dtype=np.uint8)
        self._geomgroup[CAMERA_GEOM_GROUP] = 1
        self._vec = np.empty((n, 3))
        self._geomid = np.empty(n, dtype=np.int32)
        self._dist = np.empty(n)
        # longest ray that can still give a point: the corner ray at max depth (plus noise)
        corner = float(np.max(np.linalg.norm(self.directions, axis=1)))
        self._cutoff = 2.0 * self.params.max_range_m * corner

    def pose(self, data: mujoco.MjData) -> FloatArray:
        """world_T_camera (4x4) from the site's current pose in `data`."""
        t = np.eye(4)
        t[:3, :3] = data.site_xmat[self.site_id].reshape(3, 3)
        t[:3, 3] = data.site_xpos[self.site_id]
        return t

    def pose_in_body(self, data: mujoco.MjData, body: str = "base") -> FloatArray:
        """body_T_camera (4x4): the camera's extrinsics relative to `body` (the base by default;
        it changes with the lift). Compose it with an *estimated* base pose (e.g. the SLAM's,
        via `yor_host.nav.stack.planar_matrix`) to place a capture where the robot believes it
        was."""
        bid = self.model.body(body).id
        rot_b = data.xmat[bid].reshape(3, 3)
        world_t_cam = self.pose(data)
        out = np.eye(4)
        out[:3, :3] = rot_b.T @ world_t_cam[:3, :3]
        out[:3, 3] = rot_b.T @ (world_t_cam[:3, 3] - data.xpos[bid])
        return out

    def cast(self, data: mujoco.MjData) -> tuple[FloatArray, npt.NDArray[np.int32], FloatArray]:
        """Noise-free z-depth per ray (nan: no hit), the geom hit (-1: none), world_T_camera."""
        world_t_cam = self.pose(data)
        np.matmul(self.directions, world_t_cam[:3, :3].T, out=self._vec)
        pnt = np.ascontiguousarray(world_t_cam[:3, 3])
        mujoco.mj_multiRay(self.model, data, pnt, self._vec.reshape(-1), self._geomgroup, 1, -1,
                           self._geomid, self._dist, None, self.params.n_rays, self._cutoff)
        depth = np.where(self._geomid >= 0, self._dist, np.nan)
        return depth, self._geomid.copy(), world_t_cam

    def capture(self, data: mujoco.MjData,
                rng: np.random.Generator | None = None) -> tuple[FloatArray, FloatArray]:
        """(N, 3) camera-frame points (ROS optical: z forward, x right, y down) and world_T_camera.

        `rng` adds the depth noise (None: exact geometry). Rays without a return give no point.
        """
        depth, _, world_t_cam = self.cast(data)
        p = self.params
        hit = np.flatnonzero(np.isfinite(depth))
        z = depth[hit]
        if rng is not None and p.depth_noise_rel > 0.0:
            z = z + rng.standard_normal(z.size) * (p.depth_noise_rel * z * z)
        keep = (z >= p.min_range_m) & (z <= p.max_range_m)
        points = self.directions[hit[keep]] * z[keep, None]
        return points, world_t_cam

    def depth_image(self, data: mujoco.MjData,
                    rng: np.random.Generator | None = None) -> FloatArray:
        """(height, width) z-depth image in metres, nan where there is no return."""
        depth, _, _ = self.cast(data)
        p = self.params
        if rng is not None and p.depth_noise_rel > 0.0:
            depth = depth + rng.standard_normal(depth.size) * (p.depth_noise_rel * depth * depth)
        depth = np.where((depth >= p.min_range_m) & (depth <= p.max_range_m), depth, np.nan)
        return depth.reshape(p.height_px, p.width_px)
