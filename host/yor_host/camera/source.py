"""What a camera gives the camera process: the interface the ZED SDK module implements.

:class:`CameraSource` is the seam between the process and the SDK: :mod:`yor_host.camera.zed`
implements it with ``pyzed``; the tests implement it with synthetic arrays (the SDK cannot run
without the camera and its GPU). Everything a ``Grab`` holds is already in SI units and in the
SDK's ``RIGHT_HANDED_Z_UP_X_FWD`` coordinate system (REP-103: x forward, y left, z up), which
:mod:`yor_host.camera.zed` asks the SDK for.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from yor_host.core.errors import DeviceError

FloatArray = npt.NDArray[np.float64]


class CameraGoneError(DeviceError):
    """The camera cannot be opened or stopped answering (unplugged, rebooting, SDK error): the
    process closes it and opens it again after its back-off."""


@dataclass(frozen=True)
class CameraInfo:
    """What the opened camera says about itself (for the status line)."""

    model: str
    serial: int
    resolution: str
    fps: float
    firmware: str = ""


@dataclass(frozen=True)
class Grab:
    """One grabbed frame.

    ``stamp_s``: the image's capture time on the camera's clock (s); ``age_s``: how long before
    the grab returned that was (the SDK's current time minus the image's; >= 0).
    ``world_t_camera``: the left eye's pose (4x4, REP-103 axes) in the tracking session's world
    frame (the eye's pose when tracking was enabled). ``tracking``: the SDK's positional tracking
    state (``OK``, ``SEARCHING``, ``OFF``, ``FPS_TOO_LOW``, ``SEARCHING_FLOOR_PLANE``,
    ``UNAVAILABLE``, ...); ``odometry``: its odometry status (``OK``, ``UNAVAILABLE``,
    ``INSUFFICIENT_FEATURES``; "" on an SDK without it); ``spatial_memory``: its spatial memory
    status (``LOOP_CLOSED`` when it closed a loop or relocalized; "" on an SDK without it).
    """

    stamp_s: float
    age_s: float
    world_t_camera: FloatArray
    tracking: str
    odometry: str = ""
    spatial_memory: str = ""


class CameraSource(Protocol):
    """A stereo camera with positional tracking (see the module docstring).

    ``open`` raises :class:`CameraGoneError` when there is no camera to open; ``grab`` returns
    the next frame (blocking up to about one frame period), ``None`` when no new frame came in
    that time, and raises :class:`CameraGoneError` when the camera went away. ``cloud`` and
    ``image`` read the last grabbed frame: ``cloud`` an (H, W, 3) float32 array of points in the
    left eye's frame (REP-103 axes, m; NaN or inf where there is no depth), ``image`` an
    (H, W, 4) uint8 BGRA left image, each at the size asked. ``close`` may be called at any
    time, more than once.
    """

    def open(self) -> CameraInfo: ...

    def grab(self) -> Grab | None: ...

    def cloud(self, width_px: int, height_px: int) -> npt.NDArray[np.float32]: ...

    def image(self, width_px: int, height_px: int) -> npt.NDArray[np.uint8]: ...

    def close(self) -> None: ...
