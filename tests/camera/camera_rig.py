"""The camera process's test rig: a synthetic ZED behind the same CameraSource interface as
yor_host.camera.zed (the SDK cannot run here: no camera, no GPU), a manual clock, and the real
runtime with navigation served by the real ApiServer on 127.0.0.1 (no devices: nothing moves).

``SyntheticZed`` makes what the SDK would: a base moving on a known path, the eye on the lift's
top (or the base) seen from a tracking session whose world frame is the eye's pose when the
session opened, the tracking state per frame from a script, an XYZ cloud of a wall 2 m ahead
(with holes and points out of range) and a BGRA image whose pixels encode the frame number.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt
from yor_client.client import RobotClient

from yor_host.api.runtime_link import api_for
from yor_host.camera.frames import Mount, invert, planar
from yor_host.camera.source import CameraGoneError, CameraInfo, Grab
from yor_host.config import RobotConfig, load_config
from yor_host.runtime.endpoints import Endpoints
from yor_host.runtime.robot import NavSetup, RobotRuntime

FPS = 60


class ManualClock:
    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def truth(t: float) -> tuple[float, float, float]:
    """The base's true pose in the map frame at camera time t (s): a slow arc."""
    return (0.2 * t, 0.05 * t * t, 0.3 * t)


class SyntheticZed:
    """A CameraSource (see the module docstring). ``tracking(i)`` gives frame i's (tracking,
    odometry, spatial memory); ``open_failures`` opens fail first; ``drop_at`` frame indices at
    which grab raises CameraGoneError; ``lift_height_m`` the height the eye is at (on the lift)."""

    def __init__(self, cfg: RobotConfig, clock: ManualClock, *,
                 tracking: Callable[[int], tuple[str, str, str]] = lambda i: ("OK", "OK", "OK"),
                 open_failures: int = 0, drop_at: tuple[int, ...] = (),
                 lift_height_m: float = 0.8, pose: Callable[[float], tuple[float, float, float]]
                 = truth) -> None:
        self.cfg = cfg
        self.clock = clock
        self.tracking = tracking
        self.open_failures = open_failures
        self.drop_at = set(drop_at)
        self.mount = Mount.from_config(cfg.camera)
        self.lift_height_m = lift_height_m
        self.pose = pose
        self.i = 0  # frames grabbed over all sessions
        self.opens: list[float] = []  # clock at each open attempt
        self.world_t_map: Any = None
        self.is_open = False
        self.closes = 0

    def t_cam(self) -> float:
        return self.i / FPS

    def eye_in_map(self, t: float) -> npt.NDArray[np.float64]:
        x, y, yaw = self.pose(t)
        return planar(x, y, yaw) @ self.mount.base_t_eye(self.lift_height_m)

    def open(self) -> CameraInfo:
        self.opens.append(self.clock())
        if self.open_failures > 0:
            self.open_failures -= 1
            raise CameraGoneError("the ZED did not open: CAMERA_NOT_DETECTED")
        # A new session: its world frame is the eye's pose now.
        self.world_t_map = invert(self.eye_in_map(self.t_cam()))
        self.is_open = True
        return CameraInfo(model="ZED2i", serial=12345, resolution="1280x720", fps=FPS)

    def grab(self) -> Grab | None:
        assert self.is_open
        i = self.i
        if i in self.drop_at:
            self.drop_at.discard(i)
            raise CameraGoneError("the ZED's grab failed: CAMERA_NOT_DETECTED")
        self.i += 1
        self.clock.t += 1.0 / FPS
        t = i / FPS
        tracking, odometry, spatial = self.tracking(i)
        return Grab(stamp_s=1000.0 + t, age_s=0.02,
                    world_t_camera=self.world_t_map @ self.eye_in_map(t),
                    tracking=tracking, odometry=odometry, spatial_memory=spatial)

    def cloud(self, width_px: int, height_px: int) -> npt.NDArray[np.float32]:
        """A wall 2 m ahead of the eye (x = 2) over the view; a hole (NaN) every 7th point,
        +inf every 11th, and the top row 9 m away (out of range)."""
        v, u = np.mgrid[0:height_px, 0:width_px]
        pts = np.empty((height_px, width_px, 3), np.float32)
        pts[:, :, 0] = 2.0
        pts[:, :, 1] = (width_px / 2 - u) * 0.01
        pts[:, :, 2] = (height_px / 2 - v) * 0.01
        flat = pts.reshape(-1, 3)
        flat[::7] = np.nan
        flat[::11, 0] = np.inf
        pts[0, :, 0] = 9.0
        return pts

    def image(self, width_px: int, height_px: int) -> npt.NDArray[np.uint8]:
        img = np.zeros((height_px, width_px, 4), np.uint8)
        img[:, :, 0] = 10  # B
        img[:, :, 1] = 20  # G
        img[:, :, 2] = (self.i % 256)  # R: the frame number
        img[:, :, 3] = 255
        return img

    def close(self) -> None:
        if self.is_open:
            self.closes += 1
        self.is_open = False


def camera_config(cfg: RobotConfig | None = None, **camera: Any) -> RobotConfig:
    cfg = cfg or load_config()
    return dataclasses.replace(cfg, api=dataclasses.replace(
        cfg.api, request_port=0, state_port=0, estop_port=0),
        camera=dataclasses.replace(cfg.camera, **camera))


class Runtime:
    """The real runtime with navigation and its network interface on loopback (loops not
    started: what arrived can be read exactly)."""

    def __init__(self, cfg: RobotConfig) -> None:
        self.cfg = cfg
        self.rt = RobotRuntime(cfg, subsystems=(), endpoints=Endpoints(None, None, {}, None),
                               nav=NavSetup.from_config(cfg))
        self.server = api_for(self.rt, cfg).start()
        self.ports = {k: int(v.rsplit(":", 1)[1]) for k, v in self.server.endpoints.items()}

    def client(self) -> RobotClient:
        return RobotClient("127.0.0.1", ports=self.ports, timeout_s=2.0)

    def close(self) -> None:
        self.server.stop()
        self.rt.stop()


def yaw_error(a: float, b: float) -> float:
    return abs(math.remainder(a - b, math.tau))
