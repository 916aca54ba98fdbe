"""A LeRobot v3.0 dataset writer and reader on pyarrow and PyAV -- no torch, no LeRobot.

The layout under the dataset's root (LeRobot's ``lerobot/datasets/``, codebase ``v3.0``)::

    meta/info.json                      fps, features, totals, sizes, path templates, splits
    meta/stats.json                     per feature min, max, mean, std, count, q01..q99
    meta/tasks.parquet                  task_index, task (the pandas index "task")
    meta/episodes/chunk-000/file-000.parquet   one row per episode
    data/chunk-000/file-000.parquet     one row per frame, many episodes per file
    videos/<key>/chunk-000/file-000.mp4 one video per camera, many episodes per file

Every frame row has the features that are not videos, then ``timestamp`` (float32, s,
``frame_index / fps``), ``frame_index``, ``episode_index``, ``index`` (over the dataset) and
``task_index``. A feature of shape ``(1,)`` is a scalar column, ``(n,)`` a fixed-size list (as
LeRobot's ``datasets`` features store them). Episode rows: ``episode_index``, ``tasks``,
``length``, ``data/chunk_index``, ``data/file_index``, ``dataset_from_index`` /
``dataset_to_index``, per video key ``videos/<key>/chunk_index``, ``file_index``,
``from_timestamp`` / ``to_timestamp`` (s, where the episode lies in the shared mp4),
``meta/episodes/chunk_index`` / ``file_index``, and ``stats/<feature>/<stat>``.

A file is closed and the next opened (``file-001``, ...; a new chunk every ``chunks_size``
files) when the episode would take it past ``data_files_size_in_mb`` (100) /
``video_files_size_in_mb`` (200), as LeRobot's writer does.

**Export** (:meth:`DatasetWriter.add_episode`) is where the recorded episode is judged:

- an episode whose recorder saw SLAM lose tracking (``Episode.discard_reason``) is discarded and
  the reason logged (warning on ``yor_host.record``) and returned;
- **static frames are dropped**: a frame around which, over a 1 s window centred on it, neither
  the state nor the action varies (max - min) by :class:`StaticThreshold` in any component (1 mm
  for positions and the lift, 0.005 rad for rotation-vector components, 0.005 for sin/cos of
  yaw, 0.01 rad for the grippers) is not written: the inside of every pause longer than 1 s
  goes, half a second stays at each end of it, motion however slow is kept whole; the first and
  last frames are always kept, and the kept frames are re-timed at ``1/fps`` (the dataset plays
  the motion without the pauses);
- an episode left with fewer than ``min_frames`` (2) frames is discarded.

Videos are encoded at export from the kept frames (default ``libx264``, ``yuv420p``, GOP 2 for
random access, CRF 23; LeRobot decodes it through PyAV or torchcodec as its own AV1). Stats are
exact over the whole dataset: numeric features with numpy, videos per channel on [0, 1] with
shape (3, 1, 1) from a histogram of every pixel of every kept frame (of the frames given, before
encoding).

:func:`read_dataset` reads a dataset back (our tests, and replay).
"""

from __future__ import annotations

import fractions
import json
import logging
import math
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import av
import numpy as np
import numpy.typing as npt
import pyarrow as pa  # type: ignore[import-untyped]
import pyarrow.parquet as pq  # type: ignore[import-untyped]

from yor_host.record import RecordError
from yor_host.record.action import ACTION_NAMES

__all__ = ["CODEBASE_VERSION", "DEFAULT_FEATURES", "DatasetWriter", "Episode",
           "EpisodeResult", "LoadedDataset", "StaticThreshold", "read_dataset",
           "yor_features"]

log = logging.getLogger("yor_host.record")

CODEBASE_VERSION: Final[str] = "v3.0"
CHUNK_FILE: Final[str] = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH: Final[str] = "data/" + CHUNK_FILE + ".parquet"
VIDEO_PATH: Final[str] = "videos/{video_key}/" + CHUNK_FILE + ".mp4"
EPISODES_PATH: Final[str] = "meta/episodes/" + CHUNK_FILE + ".parquet"
#: The columns every frame row has besides the features (LeRobot's ``DEFAULT_FEATURES``).
DEFAULT_FEATURES: Final[dict[str, dict[str, Any]]] = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
QUANTILES: Final[tuple[float, ...]] = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS: Final[tuple[str, ...]] = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)


ENVIRONMENT_KEY: Final[str] = "observation.environment_state"


def yor_features(cameras: Sequence[str] = (), size_px: int = 256,
                 environment: Sequence[str] = ()) -> dict[str, dict[str, Any]]:
    """The robot's features: ``observation.state`` and ``action`` in the 19-D layout
    (:mod:`yor_host.record.action`), a video per camera ``observation.images.<name>``, and with
    ``environment`` (its components' names) LeRobot's ``observation.environment_state``: the
    objects' state where something measures it (the simulator's ground truth)."""
    names = list(ACTION_NAMES)
    out: dict[str, dict[str, Any]] = {
        "observation.state": {"dtype": "float32", "shape": [len(names)], "names": names},
        "action": {"dtype": "float32", "shape": [len(names)], "names": names},
    }
    if environment:
        out[ENVIRONMENT_KEY] = {"dtype": "float32", "shape": [len(environment)],
                                "names": list(environment)}
    for cam in cameras:
        out[f"observation.images.{cam}"] = {
            "dtype": "video", "shape": [size_px, size_px, 3],
            "names": ["height", "width", "channels"]}
    return out


@dataclass(frozen=True)
class StaticThreshold:
    """A frame is static when, over the ``window_s`` centred on it, neither the state nor the
    action varies (max - min) by this much in any component."""

    position_m: float = 0.001
    rotation_rad: float = 0.005
    gripper_rad: float = 0.01
    yaw_trig: float = 0.005
    window_s: float = 1.0

    def vector(self) -> npt.NDArray[np.float64]:
        """Per component of the 19-D layout."""
        per = []
        for name in ACTION_NAMES:
            if name.startswith("gripper_"):
                per.append(self.gripper_rad)
            elif name.endswith(("_rx_rad", "_ry_rad", "_rz_rad")):
                per.append(self.rotation_rad)
            elif name in ("base.sin_yaw", "base.cos_yaw"):
                per.append(self.yaw_trig)
            else:
                per.append(self.position_m)
        return np.asarray(per)


def static_mask(state: npt.ArrayLike, action: npt.ArrayLike, threshold: StaticThreshold,
                fps: int) -> npt.NDArray[np.bool_]:
    """True for the frames to keep: the first, the last, and every frame around which state or
    action moved by at least the threshold in some component within the window (so the inside
    of a pause longer than the window goes, its first and last half window stay, and slow
    motion is kept whole)."""
    x = np.concatenate([np.asarray(state, dtype=np.float64),
                        np.asarray(action, dtype=np.float64)], axis=1)
    n = len(x)
    th = np.concatenate([threshold.vector()] * 2)
    half = max(1, round(threshold.window_s * fps / 2))
    if n == 0:
        return np.zeros(0, dtype=bool)
    padded = np.pad(x, ((half, half), (0, 0)), mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1, axis=0)
    moving = np.any(win.max(axis=2) - win.min(axis=2) >= th, axis=1)
    moving[0] = moving[-1] = True
    return np.asarray(moving, dtype=bool)


@dataclass
class Episode:
    """One recorded episode, columnar: ``frames`` feature -> (N, ...) array (every numeric
    feature of the dataset), ``videos`` key -> (N, H, W, 3) uint8, the task text; a non-empty
    ``discard_reason`` (SLAM lost tracking at t = ... s) makes the export discard it."""

    task: str
    frames: dict[str, npt.NDArray[Any]]
    videos: dict[str, npt.NDArray[np.uint8]] = field(default_factory=dict)
    discard_reason: str = ""

    @property
    def length(self) -> int:
        return len(next(iter(self.frames.values()))) if self.frames else 0


@dataclass(frozen=True)
class EpisodeResult:
    """What the export made of an episode: ``saved`` with ``episode_index`` and ``length``, or
    discarded with ``reason``; ``recorded`` frames in, ``dropped_static`` left out."""

    saved: bool
    episode_index: int
    length: int
    recorded: int
    dropped_static: int
    reason: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {"saved": self.saved, "episode_index": self.episode_index,
                "frames": self.length, "recorded": self.recorded,
                "dropped_static": self.dropped_static, "reason": self.reason}


# -- stats -------------------------------------------------------------------------------------


def numeric_stats(x: npt.ArrayLike) -> dict[str, list[float] | list[int]]:
    """min, max, mean, std, count and the quantiles along the first axis (an (N,) column's
    stats have shape (1,))."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    out: dict[str, list[float] | list[int]] = {
        "min": a.min(axis=0).tolist(), "max": a.max(axis=0).tolist(),
        "mean": a.mean(axis=0).tolist(), "std": a.std(axis=0).tolist(), "count": [len(a)]}
    qs = np.quantile(a, QUANTILES, axis=0)
    for k, q in zip(QUANTILE_KEYS, qs, strict=True):
        out[k] = q.tolist()
    return out


def _hist_quantile(hist: npt.NDArray[np.int64], q: float) -> float:
    """numpy's default (linear) quantile of the integer values a histogram counts."""
    cum = np.cumsum(hist)
    pos = q * (int(cum[-1]) - 1)
    lo = math.floor(pos)
    frac = pos - lo
    v_lo = int(np.searchsorted(cum, lo, side="right"))
    v_hi = int(np.searchsorted(cum, min(lo + 1, int(cum[-1]) - 1), side="right"))
    return v_lo + frac * (v_hi - v_lo)


@dataclass
class _VideoAcc:
    """Per-channel histograms of a video's pixel values (0..255): its exact stats on [0, 1]."""

    hist: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros((3, 256), np.int64))
    frames: int = 0

    def add(self, frames: npt.NDArray[np.uint8]) -> None:
        for i in range(0, len(frames), 32):  # a few MB at a time
            px = frames[i:i + 32].reshape(-1, 3)
            for c in range(3):
                self.hist[c] += np.bincount(px[:, c], minlength=256)
        self.frames += len(frames)

    def merge(self, o: _VideoAcc) -> None:
        self.hist += o.hist
        self.frames += o.frames

    def stats(self) -> dict[str, Any]:
        v = np.arange(256, dtype=np.float64)
        n = self.hist.sum(axis=1).astype(np.float64)
        mean = (self.hist @ v) / n
        var = np.maximum((self.hist @ (v * v)) / n - mean * mean, 0.0)

        def c(x: Any) -> list[list[list[float]]]:
            return [[[float(y) / 255.0]] for y in x]

        out: dict[str, Any] = {
            "min": c([np.flatnonzero(h)[0] for h in self.hist]),
            "max": c([np.flatnonzero(h)[-1] for h in self.hist]),
            "mean": c(mean), "std": c(np.sqrt(var)), "count": [self.frames]}
        for k, q in zip(QUANTILE_KEYS, QUANTILES, strict=True):
            out[k] = c([_hist_quantile(h, q) for h in self.hist])
        return out


# -- files -------------------------------------------------------------------------------------


def _next_file(chunk: int, file: int, chunks_size: int) -> tuple[int, int]:
    file += 1
    if file >= chunks_size:
        return chunk + 1, 0
    return chunk, file


def _arrow_type(ft: Mapping[str, Any]) -> Any:
    scalar = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64(),
              "int32": pa.int32(), "bool": pa.bool_(), "uint8": pa.uint8()}.get(ft["dtype"])
    if scalar is None:
        raise RecordError(f"feature dtype {ft['dtype']!r}: not one of float32, float64, int64, "
                          f"int32, bool, uint8 (or video)")
    shape = list(ft["shape"])
    if shape == [1]:
        return scalar
    if len(shape) != 1:
        raise RecordError(f"feature shape {shape}: only (1,) and (n,) are written")
    return pa.list_(scalar, shape[0])


def _column(values: npt.NDArray[Any], ft: Mapping[str, Any]) -> Any:
    typ = _arrow_type(ft)
    v = np.ascontiguousarray(values, dtype=np.dtype(ft["dtype"]))
    if list(ft["shape"]) == [1]:
        return pa.array(v.reshape(-1), type=typ)
    flat = pa.array(v.reshape(-1), type=typ.value_type)
    return pa.FixedSizeListArray.from_arrays(flat, ft["shape"][0])


def _tasks_table(tasks: Sequence[str]) -> Any:
    """``meta/tasks.parquet`` as pandas writes a frame indexed by ``task`` (LeRobot reads it
    with ``pandas.read_parquet`` and looks tasks up in the index)."""
    table = pa.table({"task_index": pa.array(range(len(tasks)), type=pa.int64()),
                      "task": pa.array(list(tasks), type=pa.string())})
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": None},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": None}],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3"}
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


class _VideoFile:
    """One camera's open mp4 (many episodes, pts counting on across them)."""

    def __init__(self, path: Path, fps: int, size: tuple[int, int], codec: str,
                 options: Mapping[str, str]) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.fps = fps
        container: Any = av.open(str(path), "w")
        stream: Any = container.add_stream(codec, rate=fps, options=dict(options))
        stream.height, stream.width = size
        stream.pix_fmt = "yuv420p"
        self.container, self.stream = container, stream
        self.frames = 0
        self._tb = fractions.Fraction(1, fps)

    def add(self, frames: npt.NDArray[np.uint8]) -> None:
        for img in frames:
            f = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
            f.pts = self.frames
            f.time_base = self._tb
            self.frames += 1
            for p in self.stream.encode(f):
                self.container.mux(p)

    def size_mb(self) -> float:
        return self.path.stat().st_size / 1e6 if self.path.exists() else 0.0

    def close(self) -> None:
        for p in self.stream.encode(None):
            self.container.mux(p)
        self.container.close()


# -- the writer --------------------------------------------------------------------------------


class DatasetWriter:
    """Writes a new LeRobot v3.0 dataset at ``root`` (which must not exist or be empty):
    :meth:`add_episode` per episode, then :meth:`finalize` (required: it writes the metadata and
    closes the files).

    ``features``: name -> ``{"dtype", "shape", "names"}`` (``dtype`` ``video`` for a camera,
    shape ``[H, W, 3]``); :func:`yor_features` gives the robot's. ``static``: None keeps every
    frame. ``codec`` / ``video_options``: PyAV's encoder and its options."""

    def __init__(self, root: str | Path, features: Mapping[str, Mapping[str, Any]], *,
                 fps: int = 30, robot_type: str = "yor",
                 static: StaticThreshold | None = StaticThreshold(),
                 static_keys: tuple[str, str] = ("observation.state", "action"),
                 min_frames: int = 2, codec: str = "libx264",
                 video_options: Mapping[str, str] | None = None,
                 data_files_size_in_mb: float = 100, video_files_size_in_mb: float = 200,
                 chunks_size: int = 1000) -> None:
        self.root = Path(root)
        if self.root.exists() and any(self.root.iterdir()):
            raise RecordError(f"dataset root {self.root}: exists and is not empty (a new "
                              f"dataset needs an empty or new directory)")
        if not (isinstance(fps, int) and 1 <= fps <= 1000):
            raise RecordError(f"fps {fps!r}: an integer 1..1000")
        for k in DEFAULT_FEATURES:
            if k in features:
                raise RecordError(f"feature {k!r}: reserved (every frame row has it)")
        self.features = {k: dict(v) for k, v in features.items()}
        self.video_keys = [k for k, v in self.features.items() if v["dtype"] == "video"]
        self.numeric_keys = [k for k, v in self.features.items() if v["dtype"] != "video"]
        for k in self.numeric_keys:
            _arrow_type(self.features[k])  # refuses what cannot be written, now
        for k in self.video_keys:
            shape = list(self.features[k]["shape"])
            if len(shape) != 3 or shape[2] != 3 or shape[0] % 2 or shape[1] % 2:
                raise RecordError(f"video {k!r} shape {shape}: [H, W, 3] with H, W even")
        self.all_features = {**self.features, **DEFAULT_FEATURES}
        self.fps = fps
        self.robot_type = robot_type
        self.static = static
        self.static_keys = static_keys
        self.min_frames = min_frames
        self.codec = codec
        self.video_options = dict(video_options if video_options is not None
                                  else {"g": "2", "crf": "23", "preset": "veryfast"}
                                  if codec == "libx264" else {"g": "2"})
        self.data_mb = data_files_size_in_mb
        self.video_mb = video_files_size_in_mb
        self.chunks_size = chunks_size
        self.schema = pa.schema([(k, _arrow_type(ft)) for k, ft in self.all_features.items()
                                 if ft["dtype"] != "video"])
        self.tasks: list[str] = []
        self.episodes: list[dict[str, Any]] = []
        self.total_frames = 0
        self._data_at = (0, 0)
        self._data_writer: Any = None
        self._data_file_frames = 0
        self._videos: dict[str, _VideoFile] = {}
        self._video_at: dict[str, tuple[int, int]] = dict.fromkeys(self.video_keys, (0, 0))
        self._columns: dict[str, list[npt.NDArray[Any]]] = {k: [] for k in self.all_features
                                                             if k not in self.video_keys}
        self._video_acc: dict[str, _VideoAcc] = {k: _VideoAcc() for k in self.video_keys}
        self.finalized = False

    # -- episodes ------------------------------------------------------------------------------
    def _check(self, ep: Episode) -> None:
        missing = [k for k in self.numeric_keys if k not in ep.frames]
        missing += [k for k in self.video_keys if k not in ep.videos]
        if missing:
            raise RecordError(f"episode: features {missing} absent")
        n = ep.length
        for k in self.numeric_keys:
            shape = tuple(self.features[k]["shape"])
            got = np.shape(ep.frames[k])
            if got != (n, *shape) and not (shape == (1,) and got == (n,)):
                raise RecordError(f"episode: {k} shape {got}, expected ({n}, "
                                  f"{', '.join(map(str, shape))})")
        for k in self.video_keys:
            shape = tuple(self.features[k]["shape"])
            v = ep.videos[k]
            if v.shape != (n, *shape) or v.dtype != np.uint8:
                raise RecordError(f"episode: video {k} {v.dtype}{v.shape}, expected "
                                  f"uint8({n}, {', '.join(map(str, shape))})")

    def add_episode(self, ep: Episode) -> EpisodeResult:
        """Export one episode (the module docstring: discards and static frames)."""
        if self.finalized:
            raise RecordError("dataset: finalized, no more episodes")
        n = ep.length
        if ep.discard_reason:
            log.warning("episode discarded: %s (%d frames)", ep.discard_reason, n)
            return EpisodeResult(False, -1, 0, n, 0, ep.discard_reason)
        self._check(ep)
        if self.static is not None and all(k in ep.frames for k in self.static_keys):
            keep = static_mask(ep.frames[self.static_keys[0]], ep.frames[self.static_keys[1]],
                               self.static, self.fps)
        else:
            keep = np.ones(n, dtype=bool)
        length = int(keep.sum())
        dropped = n - length
        if length < self.min_frames:
            reason = (f"{length} frames after dropping {dropped} static ones, fewer than "
                      f"min_frames {self.min_frames}")
            log.warning("episode discarded: %s", reason)
            return EpisodeResult(False, -1, length, n, dropped, reason)
        if ep.task not in self.tasks:
            self.tasks.append(ep.task)
        task_index = self.tasks.index(ep.task)
        index = len(self.episodes)
        start = self.total_frames
        cols: dict[str, npt.NDArray[Any]] = {k: np.asarray(ep.frames[k])[keep]
                                             for k in self.numeric_keys}
        cols["timestamp"] = (np.arange(length) / self.fps).astype(np.float32)
        cols["frame_index"] = np.arange(length, dtype=np.int64)
        cols["episode_index"] = np.full(length, index, dtype=np.int64)
        cols["index"] = np.arange(start, start + length, dtype=np.int64)
        cols["task_index"] = np.full(length, task_index, dtype=np.int64)
        row: dict[str, Any] = {"episode_index": index, "tasks": [ep.task], "length": length}
        row.update(self._write_data(cols, length))
        row["dataset_from_index"], row["dataset_to_index"] = start, start + length
        stats: dict[str, Any] = {}
        for k in self.video_keys:
            frames = np.asarray(ep.videos[k])[keep]
            row.update(self._write_video(k, frames))
            acc = _VideoAcc()
            acc.add(frames)
            stats[k] = acc.stats()
            self._video_acc[k].merge(acc)
        for k, v in cols.items():
            stats[k] = numeric_stats(v)
            self._columns[k].append(v)
        row["meta/episodes/chunk_index"], row["meta/episodes/file_index"] = 0, 0
        for k, st in stats.items():
            for name, value in st.items():
                row[f"stats/{k}/{name}"] = value
        self.episodes.append(row)
        self.total_frames += length
        return EpisodeResult(True, index, length, n, dropped)

    def _write_data(self, cols: Mapping[str, npt.NDArray[Any]], length: int) -> dict[str, int]:
        table = pa.Table.from_arrays(
            [_column(cols[k], self.all_features[k]) for k in self.schema.names],
            schema=self.schema)
        chunk, file = self._data_at
        path = self.root / DATA_PATH.format(chunk_index=chunk, file_index=file)
        if self._data_writer is not None and self._data_file_frames > 0:
            size = path.stat().st_size / 1e6
            per = size / self._data_file_frames
            if size + per * length >= self.data_mb:
                self._data_writer.close()
                self._data_writer = None
                chunk, file = self._data_at = _next_file(chunk, file, self.chunks_size)
                path = self.root / DATA_PATH.format(chunk_index=chunk, file_index=file)
        if self._data_writer is None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._data_writer = pq.ParquetWriter(str(path), self.schema, compression="snappy")
            self._data_file_frames = 0
        self._data_writer.write_table(table)
        self._data_file_frames += length
        return {"data/chunk_index": chunk, "data/file_index": file}

    def _write_video(self, key: str, frames: npt.NDArray[np.uint8]) -> dict[str, Any]:
        chunk, file = self._video_at[key]
        vf = self._videos.get(key)
        if vf is not None and vf.frames > 0:
            size = vf.size_mb()
            if size + size / vf.frames * len(frames) >= self.video_mb:
                vf.close()
                vf = None
                chunk, file = self._video_at[key] = _next_file(chunk, file, self.chunks_size)
        if vf is None:
            shape = self.features[key]["shape"]
            vf = self._videos[key] = _VideoFile(
                self.root / VIDEO_PATH.format(video_key=key, chunk_index=chunk, file_index=file),
                self.fps, (int(shape[0]), int(shape[1])), self.codec, self.video_options)
        t0 = vf.frames / self.fps
        vf.add(frames)
        return {f"videos/{key}/chunk_index": chunk, f"videos/{key}/file_index": file,
                f"videos/{key}/from_timestamp": t0,
                f"videos/{key}/to_timestamp": t0 + len(frames) / self.fps}

    # -- metadata ------------------------------------------------------------------------------
    def finalize(self) -> dict[str, Any]:
        """Close the files and write ``meta/``; returns info.json's content."""
        if self.finalized:
            raise RecordError("dataset: already finalized")
        self.finalized = True
        if self._data_writer is not None:
            self._data_writer.close()
        for vf in self._videos.values():
            vf.close()
        meta = self.root / "meta"
        (meta / "episodes" / "chunk-000").mkdir(parents=True, exist_ok=True)
        features = {k: dict(v) for k, v in self.all_features.items()}
        for k in self.video_keys:
            features[k]["info"] = self._video_info(k)
        info = {
            "codebase_version": CODEBASE_VERSION, "robot_type": self.robot_type,
            "total_episodes": len(self.episodes), "total_frames": self.total_frames,
            "total_tasks": len(self.tasks), "chunks_size": self.chunks_size,
            "data_files_size_in_mb": self.data_mb, "video_files_size_in_mb": self.video_mb,
            "fps": self.fps, "splits": {"train": f"0:{len(self.episodes)}"},
            "data_path": DATA_PATH, "video_path": VIDEO_PATH if self.video_keys else None,
            "features": features}
        (meta / "info.json").write_text(json.dumps(info, indent=4) + "\n")
        stats: dict[str, Any] = {}
        if self.episodes:
            for k, parts in self._columns.items():
                stats[k] = numeric_stats(np.concatenate(parts))
            for k, acc in self._video_acc.items():
                stats[k] = acc.stats()
        (meta / "stats.json").write_text(json.dumps(stats, indent=4) + "\n")
        pq.write_table(_tasks_table(self.tasks), str(meta / "tasks.parquet"))
        if self.episodes:
            pq.write_table(pa.Table.from_pylist(self.episodes),
                           str(self.root / EPISODES_PATH.format(chunk_index=0, file_index=0)))
        return info

    def _video_info(self, key: str) -> dict[str, Any]:
        path = self.root / VIDEO_PATH.format(video_key=key, chunk_index=0, file_index=0)
        if not path.exists():
            return {}
        with av.open(str(path)) as c:
            s: Any = c.streams.video[0]
            return {"video.height": s.height, "video.width": s.width,
                    "video.codec": s.codec_context.codec.canonical_name,
                    "video.pix_fmt": s.pix_fmt, "video.fps": int(s.base_rate or self.fps),
                    "video.channels": 3, "video.g": int(self.video_options.get("g", 0)) or None,
                    "video.crf": (float(self.video_options["crf"])
                                  if "crf" in self.video_options else None),
                    "has_audio": False, "is_depth_map": False}

    def abort(self) -> None:
        """Close the open files and remove the root (nothing kept)."""
        if self._data_writer is not None:
            self._data_writer.close()
        for vf in self._videos.values():
            try:
                vf.close()
            except (av.FFmpegError, OSError):  # best effort: the files go anyway
                pass
        self.finalized = True
        shutil.rmtree(self.root, ignore_errors=True)


# -- the reader --------------------------------------------------------------------------------


@dataclass
class LoadedDataset:
    """A dataset read back: ``info``, ``stats``, ``tasks`` (by index), ``episodes`` (rows),
    ``data`` (every frame row, a pyarrow Table)."""

    root: Path
    info: dict[str, Any]
    stats: dict[str, Any]
    tasks: list[str]
    episodes: list[dict[str, Any]]
    data: Any

    def column(self, name: str, episode: int | None = None) -> npt.NDArray[Any]:
        """A data column as numpy ((N,) or (N, n)), of one episode or of all."""
        col = self.data.column(name)
        if episode is not None:
            ep = self.episodes[episode]
            col = col.slice(ep["dataset_from_index"],
                            ep["dataset_to_index"] - ep["dataset_from_index"])
        col = col.combine_chunks()
        if pa.types.is_fixed_size_list(col.type):
            return np.asarray(col.flatten().to_numpy(zero_copy_only=False)).reshape(
                len(col), col.type.list_size)
        return np.asarray(col.to_numpy(zero_copy_only=False))

    def video(self, key: str, episode: int) -> tuple[npt.NDArray[np.uint8], list[float]]:
        """The episode's frames of video ``key`` (N, H, W, 3) and their timestamps within the
        episode (s), decoded from the shared mp4 between its from/to timestamps."""
        ep = self.episodes[episode]
        path = self.root / str(self.info["video_path"]).format(
            video_key=key, chunk_index=ep[f"videos/{key}/chunk_index"],
            file_index=ep[f"videos/{key}/file_index"])
        t0, t1 = ep[f"videos/{key}/from_timestamp"], ep[f"videos/{key}/to_timestamp"]
        half = 0.5 / self.info["fps"]
        frames, stamps = [], []
        with av.open(str(path)) as c:
            for f in c.decode(video=0):
                if f.pts is None or f.time_base is None:
                    continue
                t = float(f.pts * f.time_base)
                if t0 - half <= t < t1 - half:
                    frames.append(f.to_ndarray(format="rgb24"))
                    stamps.append(t - t0)
        shape = tuple(self.info["features"][key]["shape"])
        return (np.stack(frames) if frames else np.zeros((0, *shape), np.uint8)), stamps


def read_dataset(root: str | Path) -> LoadedDataset:
    """Read a dataset written by :class:`DatasetWriter` (or any v3.0 one with its files in
    chunk/file order)."""
    r = Path(root)
    info = json.loads((r / "meta" / "info.json").read_text())
    if info.get("codebase_version") != CODEBASE_VERSION:
        raise RecordError(f"{r}: codebase_version {info.get('codebase_version')!r}, "
                          f"expected {CODEBASE_VERSION!r}")
    stats = json.loads((r / "meta" / "stats.json").read_text())
    tasks_t = pq.read_table(str(r / "meta" / "tasks.parquet"))
    tasks = [""] * tasks_t.num_rows
    for i, t in zip(tasks_t.column("task_index").to_pylist(), tasks_t.column("task").to_pylist(),
                    strict=True):
        tasks[i] = t
    ep_files = sorted((r / "meta" / "episodes").glob("*/*.parquet"))
    episodes: list[dict[str, Any]] = []
    for p in ep_files:
        episodes += pq.read_table(str(p)).to_pylist()
    data_files = sorted((r / "data").glob("*/*.parquet"))
    data = (pa.concat_tables([pq.read_table(str(p)) for p in data_files]) if data_files
            else None)
    return LoadedDataset(r, info, stats, tasks, episodes, data)
