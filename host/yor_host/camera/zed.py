"""The ZED SDK behind :class:`~yor_host.camera.source.CameraSource`: the only module that imports
``pyzed`` (lazily, in :meth:`ZedCamera.open`).

``pyzed`` is the ZED SDK's Python API: it is installed with the SDK (Stereolabs' installer, then
its ``get_python_api.py``), never from a package index, and needs the SDK's libraries and an
NVIDIA GPU (the paper runs it on a Jetson). Without it, :meth:`ZedCamera.open` raises
:class:`ZedSdkMissingError` saying so.

What this module does, and nothing more (everything else is in :mod:`yor_host.camera.frames` and
:mod:`yor_host.camera.process`, tested without the SDK): open the camera with the configured
video mode, depth mode and range, in metres and ``RIGHT_HANDED_Z_UP_X_FWD`` (REP-103, so poses
and points need no axis change but the optical frame's), enable positional tracking with area
memory (loop closures), and per grab read the left eye's pose in the session's world frame, the
tracking state and statuses, the image's timestamp and the SDK's current time, and on request
the XYZ cloud and the left BGRA image at the asked size.

UNTESTED until it meets a camera: every line below that touches ``sl`` (docs/api.md "The camera
process" lists what that leaves unverified).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from yor_host.camera.frames import quat_xyzw_matrix, transform
from yor_host.camera.source import CameraGoneError, CameraInfo, Grab
from yor_host.config.camera import CameraConfig
from yor_host.core.errors import DeviceError

SDK_INSTALL = ("the ZED SDK's Python API (pyzed) is not installed: install the ZED SDK "
               "(https://www.stereolabs.com/developers/release) and then its Python API "
               "(python3 /usr/local/zed/get_python_api.py, into this venv); it is not on PyPI")


class ZedSdkMissingError(DeviceError):
    """``pyzed`` cannot be imported (no ZED SDK on this machine)."""


def load_sdk() -> Any:
    """``pyzed.sl``, or ZedSdkMissingError naming the SDK's install."""
    try:
        import pyzed.sl as sl  # type: ignore[import-not-found]  # the SDK's, not on PyPI
    except ImportError as e:
        raise ZedSdkMissingError(f"{SDK_INSTALL} ({e})") from e
    return sl


def _name(value: Any) -> str:
    """An SDK enum member's name ("OK", "LOOP_CLOSED"); "" for None."""
    if value is None:
        return ""
    return str(getattr(value, "name", value)).rsplit(".", 1)[-1]


class ZedCamera:
    """A ZED 2i through the SDK (see the module docstring); a ``CameraSource``."""

    def __init__(self, cfg: CameraConfig, serial: int | None = None) -> None:
        self.cfg = cfg
        self.serial = serial
        self._sl: Any = None
        self._zed: Any = None
        self._runtime: Any = None
        self._pose: Any = None

    def open(self) -> CameraInfo:
        sl = self._sl = load_sdk()
        c = self.cfg
        init = sl.InitParameters()
        init.camera_resolution = getattr(sl.RESOLUTION, c.resolution)
        init.camera_fps = c.camera_fps
        init.depth_mode = getattr(sl.DEPTH_MODE, c.depth_mode)
        init.coordinate_units = sl.UNIT.METER
        init.coordinate_system = sl.COORDINATE_SYSTEM.RIGHT_HANDED_Z_UP_X_FWD
        init.depth_minimum_distance = c.depth_min_m
        init.depth_maximum_distance = c.depth_max_m
        if self.serial is not None:
            init.set_from_serial_number(self.serial)
        zed = sl.Camera()
        err = zed.open(init)
        if err != sl.ERROR_CODE.SUCCESS:
            raise CameraGoneError(f"the ZED did not open: {_name(err)} ({err})")
        tracking = sl.PositionalTrackingParameters()
        tracking.enable_area_memory = True  # loop closures and relocalization
        err = zed.enable_positional_tracking(tracking)
        if err != sl.ERROR_CODE.SUCCESS:
            zed.close()
            raise CameraGoneError(f"the ZED's positional tracking did not start: {_name(err)}")
        self._zed = zed
        self._runtime = sl.RuntimeParameters()
        self._pose = sl.Pose()
        info = zed.get_camera_information()
        conf = info.camera_configuration
        return CameraInfo(model=_name(info.camera_model), serial=int(info.serial_number),
                          resolution=f"{conf.resolution.width}x{conf.resolution.height}",
                          fps=float(conf.fps), firmware=str(conf.firmware_version))

    def grab(self) -> Grab | None:
        sl, zed = self._sl, self._zed
        if zed is None:
            raise CameraGoneError("the ZED is not open")
        err = zed.grab(self._runtime)
        if err != sl.ERROR_CODE.SUCCESS:
            name = _name(err)
            if name in ("CAMERA_NOT_DETECTED", "CAMERA_DETECTION_ISSUE", "CAMERA_REBOOTING",
                        "NO_GPU_COMPATIBLE", "CAMERA_FAILED_TO_SETUP", "CORRUPTED_FRAME"):
                raise CameraGoneError(f"the ZED's grab failed: {name}")
            return None  # no new frame this time
        state = zed.get_position(self._pose, sl.REFERENCE_FRAME.WORLD)
        pose = self._pose
        t = pose.get_translation(sl.Translation()).get()
        q = pose.get_orientation(sl.Orientation()).get()  # (x, y, z, w)
        odometry = spatial = ""
        status_fn = getattr(zed, "get_positional_tracking_status", None)  # SDK >= 4.1
        if status_fn is not None:
            status = status_fn()
            odometry = _name(getattr(status, "odometry_status", None))
            spatial = _name(getattr(status, "spatial_memory_status", None))
        image_ns = zed.get_timestamp(sl.TIME_REFERENCE.IMAGE).get_nanoseconds()
        now_ns = zed.get_timestamp(sl.TIME_REFERENCE.CURRENT).get_nanoseconds()
        return Grab(stamp_s=image_ns * 1e-9, age_s=max(0.0, (now_ns - image_ns) * 1e-9),
                    world_t_camera=transform(quat_xyzw_matrix(q), tuple(float(v) for v in t)),
                    tracking=_name(state), odometry=odometry, spatial_memory=spatial)

    def cloud(self, width_px: int, height_px: int) -> npt.NDArray[np.float32]:
        sl = self._sl
        mat = sl.Mat()
        self._zed.retrieve_measure(mat, sl.MEASURE.XYZ, sl.MEM.CPU,
                                   sl.Resolution(width_px, height_px))
        return np.array(mat.get_data()[:, :, :3], dtype=np.float32)  # a copy: the Mat is reused

    def image(self, width_px: int, height_px: int) -> npt.NDArray[np.uint8]:
        sl = self._sl
        mat = sl.Mat()
        self._zed.retrieve_image(mat, sl.VIEW.LEFT, sl.MEM.CPU, sl.Resolution(width_px, height_px))
        return np.array(mat.get_data(), dtype=np.uint8)

    def close(self) -> None:
        zed, self._zed = self._zed, None
        if zed is not None:
            try:
                zed.disable_positional_tracking()
            finally:
                zed.close()
