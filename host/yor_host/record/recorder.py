"""The episode recorder: a step function at 30 Hz with explicit time.

:meth:`Recorder.step` takes the time, the runtime's latest state (a ``RobotState`` from
``RobotClient``'s state stream), optionally the commanded 19-D action and the cameras' latest
images, and takes a frame when one is due (every ``1/fps`` s on the given clock; a step that
comes more than a period late counts the frames it missed in ``late_frames`` and takes one).
The episode's world frame is the odometry pose of its first frame (:attr:`Recorder.world`; a
commanded action's base part must be expressed in it). Without a commanded action (an observer
such as ``yor record``, which sees the state stream and not the operator's commands) the action
of frame t is the measured state of frame t+1 in the same layout (the last frame: its own).

SLAM (:class:`SlamWatch`): tracking is lost when the caller says so (``slam_ok=False``: the SLAM
process's own flag where the state carries it) or when SLAM poses had been arriving
(``nav.slam_poses`` rising) and then none arrived for ``slam_stale_s`` (0.5 s: 60 poses at the
localizer's 120 Hz). The first loss marks the episode (``discard_reason``, with the time into
the episode), which the export then discards; recording goes on so the operator's episode
length stays what they asked. So does a part of the robot that drops out of the state after the
first frame (its device gone): the episode is marked with it and the frames stop. A state
without a part at the first frame is refused (``RecordError``): that robot cannot be recorded.

Nothing here blocks, sleeps or reads a clock: the caller's loop does (``yor record``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from yor_host.kinematics.se2 import SE2
from yor_host.record import RecordError
from yor_host.record.action import ACTION_DIM, from_state, odom_pose
from yor_host.record.dataset import Episode

__all__ = ["Recorder", "SlamWatch", "fit_image"]

SLAM_STALE_S: Final[float] = 0.5
IMAGE_STALE_S: Final[float] = 0.5


def fit_image(rgb: npt.ArrayLike, size_px: int) -> npt.NDArray[np.uint8]:
    """An RGB image (H, W, 3) uint8 centre-cropped to a square and resized to ``size_px``
    (nearest pixel; unchanged when it already has that size)."""
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        raise RecordError(f"image: {a.dtype}{a.shape}, expected uint8 (H, W, 3)")
    h, w = a.shape[:2]
    if (h, w) == (size_px, size_px):
        return a
    side = min(h, w)
    y0, x0 = (h - side) // 2, (w - side) // 2
    idx = (np.arange(size_px) * side) // size_px
    return np.ascontiguousarray(a[y0 + idx][:, x0 + idx])


class SlamWatch:
    """Decides when SLAM lost tracking (the module docstring); ``step`` returns the reason the
    first time, "" otherwise."""

    def __init__(self, stale_s: float = SLAM_STALE_S) -> None:
        self.stale_s = stale_s
        self.lost = ""
        self._count: int | None = None
        self._rising = False
        self._since = 0.0

    def step(self, t: float, slam_ok: bool | None, slam_poses: int | None) -> str:
        if self.lost:
            return ""
        reason = ""
        if slam_ok is False:
            reason = "SLAM reported tracking lost"
        elif slam_poses is not None:
            if self._count is None or slam_poses != self._count:
                self._rising = self._rising or self._count is not None
                self._count, self._since = slam_poses, t
            elif self._rising and t - self._since > self.stale_s:
                reason = (f"no SLAM pose for {t - self._since:.3f} s (limit "
                          f"{self.stale_s:g} s)")
        if reason:
            self.lost = reason
        return reason


@dataclass(frozen=True)
class _Frame:
    t: float
    state: npt.NDArray[np.float64]
    action: npt.NDArray[np.float64] | None
    images: dict[str, npt.NDArray[np.uint8]]
    extra: dict[str, npt.NDArray[np.float64]]


class Recorder:
    """Buffers one episode at a time: :meth:`start`, :meth:`step` per tick, then :meth:`stop`
    (the :class:`~yor_host.record.dataset.Episode` to export) or :meth:`discard`.

    ``cameras``: the video features' camera names (``observation.images.<name>``); a frame is
    taken only with an image from every one (until each has delivered one the due frames are
    counted in ``waiting_images``); given the times the images arrived (``image_times``, the
    caller's clock), a camera whose latest image is older than ``image_stale_s`` (0.5 s) after
    the first frame marks the episode (a frozen camera, not frozen frames). ``missing``:
    :func:`~yor_host.record.action.from_state`'s (``"error"`` or ``"placeholder"``).
    ``extra``: further numeric features (name -> length, e.g.
    ``observation.environment_state``), one vector of each given to every :meth:`step`."""

    def __init__(self, *, fps: int = 30, cameras: Sequence[str] = (), size_px: int = 256,
                 missing: str = "error", slam_stale_s: float = SLAM_STALE_S,
                 image_stale_s: float = IMAGE_STALE_S,
                 extra: Mapping[str, int] | None = None) -> None:
        if not (isinstance(fps, int) and fps >= 1):
            raise RecordError(f"fps {fps!r}: an integer >= 1")
        self.fps = fps
        self.period_s = 1.0 / fps
        self.cameras = tuple(cameras)
        self.size_px = size_px
        self.missing = missing
        self.slam_stale_s = slam_stale_s
        self.image_stale_s = image_stale_s
        self.extra = dict(extra or {})
        self.recording = False
        self.task = ""
        self.world = SE2()
        self._frames: list[_Frame] = []
        self._due = 0.0
        self._t0 = 0.0
        self._slam = SlamWatch(slam_stale_s)
        self.late_frames = 0
        self.waiting_images = 0
        self.absent: list[str] = []
        self._broken = ""

    @property
    def frames(self) -> int:
        return len(self._frames)

    @property
    def next_due_s(self) -> float:
        """When the next frame is due (the caller's clock)."""
        return self._due

    @property
    def discard_reason(self) -> str:
        """Why the export will discard the episode ("" while it will not)."""
        if self._slam.lost:
            return f"SLAM lost tracking: {self._slam.lost}"
        return self._broken

    def start(self, t: float, task: str) -> None:
        """Begin an episode at time ``t`` (its first frame is taken at the first step)."""
        if self.recording:
            raise RecordError("recorder: already recording (stop or discard first)")
        if not task.strip():
            raise RecordError("task: empty (name what the episode does)")
        self.recording = True
        self.task = task
        self._frames = []
        self._due = self._t0 = t
        self._slam = SlamWatch(self.slam_stale_s)
        self.late_frames = 0
        self.waiting_images = 0
        self.absent = []
        self._broken = ""

    def step(self, t: float, state: Any, action: npt.ArrayLike | None = None,
             images: Mapping[str, npt.ArrayLike] | None = None,
             slam_ok: bool | None = None,
             image_times: Mapping[str, float] | None = None,
             extra: Mapping[str, npt.ArrayLike] | None = None) -> bool:
        """One tick at time ``t``; True when a frame was taken."""
        if not self.recording:
            return False
        ext: dict[str, npt.NDArray[np.float64]] = {}
        for name, n in self.extra.items():
            v = np.asarray((extra or {}).get(name, ()), dtype=np.float64)
            if v.shape != (n,) or not np.all(np.isfinite(v)):
                raise RecordError(f"{name}: {v.dtype}{v.shape}, expected finite ({n},)")
            ext[name] = v
        nav = getattr(state, "nav", None)
        poses = None if nav is None else int(nav.slam_poses)
        if slam_ok is None and nav is not None:
            slam_ok = getattr(nav, "slam_ok", None)  # when the state stream carries it
        self._slam.step(t - self._t0, slam_ok, poses)
        if t + 1e-9 < self._due:
            return False
        behind = int((t - self._due) // self.period_s)
        if behind > 0:
            self.late_frames += behind
            self._due += behind * self.period_s
        self._due += self.period_s
        imgs: dict[str, npt.NDArray[np.uint8]] = {}
        for cam in self.cameras:
            img = None if images is None else images.get(cam)
            if img is None:
                self.waiting_images += 1
                return False
            age = t - image_times[cam] if image_times and cam in image_times else 0.0
            if self._frames and age > self.image_stale_s:
                if not self._broken:
                    self._broken = (f"camera {cam}: no new image for {age:.2f} s (limit "
                                    f"{self.image_stale_s:g} s) at {t - self._t0:.2f} s")
                return False
            imgs[cam] = fit_image(img, self.size_px)
        if not self._frames:
            world = odom_pose(state)
            self.world = world if world is not None else SE2()
        try:
            vec, absent = from_state(state, self.world, missing=self.missing)
        except RecordError as e:
            if not self._frames:
                raise  # the robot cannot be recorded at all
            if not self._broken:
                self._broken = f"{e} at {t - self._t0:.2f} s"
            return False
        for part in absent:
            if part not in self.absent:
                self.absent.append(part)
        act = None
        if action is not None:
            act = np.asarray(action, dtype=np.float64)
            if act.shape != (ACTION_DIM,) or not np.all(np.isfinite(act)):
                raise RecordError(f"action: {act.dtype}{act.shape}, expected finite "
                                  f"({ACTION_DIM},)")
        self._frames.append(_Frame(t - self._t0, vec, act, imgs, ext))
        return True

    def stop(self) -> Episode:
        """End the episode: the buffered frames as an :class:`Episode` (its ``discard_reason``
        set when SLAM lost tracking)."""
        if not self.recording:
            raise RecordError("recorder: not recording")
        self.recording = False
        fr = self._frames
        self._frames = []
        n = len(fr)
        state = np.array([f.state for f in fr], dtype=np.float32).reshape(n, ACTION_DIM)
        action = np.empty((n, ACTION_DIM), dtype=np.float32)
        for i, f in enumerate(fr):
            if f.action is not None:
                action[i] = f.action
            else:
                action[i] = fr[min(i + 1, n - 1)].state
        videos = {f"observation.images.{cam}": (
            np.stack([f.images[cam] for f in fr]) if fr
            else np.zeros((0, self.size_px, self.size_px, 3), np.uint8))
            for cam in self.cameras}
        frames = {"observation.state": state, "action": action}
        for name, k in self.extra.items():
            frames[name] = np.array([f.extra[name] for f in fr], dtype=np.float32).reshape(n, k)
        return Episode(task=self.task, frames=frames, videos=videos,
                       discard_reason=self.discard_reason)

    def discard(self) -> None:
        """Drop the episode being recorded."""
        self.recording = False
        self._frames = []

    def seconds(self, t: float) -> float:
        """How long the current episode has run at ``t``."""
        return t - self._t0 if self.recording else math.nan
