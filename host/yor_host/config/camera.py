"""The ``[camera]`` table: the ZED 2i head camera's process (``yor camera``, yor_host.camera).

Its video mode, depth range and the rates at which it publishes the SLAM pose, depth clouds and
images; the camera's mount (the left eye's pose, REP-103 axes: x forward, y left, z up, on the
top of the lift or on the base); and its reconnect back-off. Cross-checked against ``[api]``:
the sender's name must be a sensor source and a cloud must fit the cloud limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from yor_host.config.api import LOOPBACK, ApiConfig
from yor_host.config.schema import Num, Spec, Str, nonneg, pos

#: ZED 2i video modes and the frame rates each allows (Stereolabs, ZED 2i video modes).
ZED_MODES: Final[dict[str, tuple[int, ...]]] = {
    "HD2K": (15,), "HD1080": (15, 30), "HD720": (15, 30, 60), "VGA": (15, 30, 60, 100)}
#: The SDK's depth modes this process may ask for.
DEPTH_MODES: Final[tuple[str, ...]] = ("NEURAL", "ULTRA", "QUALITY", "PERFORMANCE")
MOUNT_FRAMES: Final[tuple[str, ...]] = ("lift_top", "base")

_PORT = Num(0, 65535, integer=True)
_ANGLE = Num(-math.pi, math.pi)
_OFFSET = Num(-2.0, 2.0)
_PX = Num(1, 4096, integer=True)

CAMERA_SPEC: Final[dict[str, Spec]] = {
    "source": Str(),
    "resolution": Str(),
    "camera_fps": Num(1, 100, integer=True),
    "depth_mode": Str(),
    "depth_min_m": Num(0.1, 40.0),
    "depth_max_m": Num(0.1, 40.0),
    "pose_rate_hz": pos(200.0),
    "cloud_rate_hz": pos(100.0),
    "cloud_width_px": _PX,
    "cloud_height_px": _PX,
    "cloud_max_points": Num(1, 1 << 22, integer=True),
    "image_rate_hz": nonneg(100.0),
    "image_width_px": _PX,
    "image_height_px": _PX,
    "image_bind": Str(),
    "image_port": _PORT,
    "mount_frame": Str(),
    "mount_x_m": _OFFSET,
    "mount_y_m": _OFFSET,
    "mount_z_m": _OFFSET,
    "mount_roll_rad": _ANGLE,
    "mount_pitch_rad": _ANGLE,
    "mount_yaw_rad": _ANGLE,
    "reconnect_min_s": Num(0.01, 60.0),
    "reconnect_max_s": Num(0.01, 600.0),
}


@dataclass(frozen=True)
class CameraConfig:
    """The ``[camera]`` table (SI units, rad; pixels for the retrieval sizes)."""

    source: str
    resolution: str
    camera_fps: int
    depth_mode: str
    depth_min_m: float
    depth_max_m: float
    pose_rate_hz: float
    cloud_rate_hz: float
    cloud_width_px: int
    cloud_height_px: int
    cloud_max_points: int
    image_rate_hz: float
    image_width_px: int
    image_height_px: int
    image_bind: str
    image_port: int
    mount_frame: str
    mount_x_m: float
    mount_y_m: float
    mount_z_m: float
    mount_roll_rad: float
    mount_pitch_rad: float
    mount_yaw_rad: float
    reconnect_min_s: float
    reconnect_max_s: float


def cross_checks_camera(c: CameraConfig, api: ApiConfig) -> list[tuple[str, str]]:
    p: list[tuple[str, str]] = []
    if c.resolution not in ZED_MODES:
        p.append(("camera.resolution", f"camera.resolution = {c.resolution!r} must be one of "
                                       f"{', '.join(ZED_MODES)} (the ZED 2i's video modes)"))
    elif c.camera_fps not in ZED_MODES[c.resolution]:
        p.append(("camera.camera_fps", f"camera.camera_fps = {c.camera_fps} is not a ZED 2i "
                                       f"frame rate at {c.resolution} (one of "
                                       f"{', '.join(map(str, ZED_MODES[c.resolution]))})"))
    if c.depth_mode not in DEPTH_MODES:
        p.append(("camera.depth_mode", f"camera.depth_mode = {c.depth_mode!r} must be one of "
                                       f"{', '.join(DEPTH_MODES)}"))
    if c.mount_frame not in MOUNT_FRAMES:
        p.append(("camera.mount_frame", f"camera.mount_frame = {c.mount_frame!r} must be one of "
                                        f"{', '.join(MOUNT_FRAMES)}"))
    if c.depth_min_m >= c.depth_max_m:
        p.append(("camera.depth_min_m", f"camera.depth_min_m = {c.depth_min_m} must be < "
                                        f"camera.depth_max_m = {c.depth_max_m}"))
    if c.reconnect_min_s > c.reconnect_max_s:
        p.append(("camera.reconnect_min_s",
                  f"camera.reconnect_min_s = {c.reconnect_min_s} must be <= "
                  f"camera.reconnect_max_s = {c.reconnect_max_s}"))
    for key, rate in (("pose_rate_hz", c.pose_rate_hz), ("cloud_rate_hz", c.cloud_rate_hz),
                      ("image_rate_hz", c.image_rate_hz)):
        if rate > c.camera_fps:
            p.append((f"camera.{key}", f"camera.{key} = {rate} exceeds camera.camera_fps = "
                                       f"{c.camera_fps} (one message per grabbed frame at most)"))
    if c.source not in api.sensors:
        p.append(("camera.source", f"camera.source = {c.source!r} must be one of "
                                   f"api.sensor_sources ({api.sensor_sources})"))
    if c.cloud_max_points > api.max_cloud_points:
        p.append(("camera.cloud_max_points",
                  f"camera.cloud_max_points = {c.cloud_max_points} exceeds "
                  f"api.max_cloud_points = {api.max_cloud_points}"))
    if c.image_rate_hz > 0 and c.image_bind not in LOOPBACK:
        p.append(("camera.image_bind",
                  f"camera.image_bind = {c.image_bind!r} must be loopback "
                  f"({', '.join(sorted(LOOPBACK))}): the image topic has no CURVE yet"))
    return p
