"""Behaviour cloning on a LeRobot v3.0 dataset, on the CPU with numpy only (no torch, no
scikit-learn), and the trained policy as a :class:`~yor_client.policy.PolicyServer`'s function.

:func:`train` reads a dataset written by ``yor record`` / the simulator's expert (its
``meta/info.json`` and ``data/*/*.parquet``: pyarrow, the ``train`` extra) and fits an MLP that
maps an observation to a chunk of future actions, the paper's shape:

- **Input**: the last ``context`` states in the 19-D layout (oldest first, padded at the
  episode's start with its first; default 1: the newest of the observation's, whose context
  is the paper's 3 -- a model takes any observation of ``context`` to ``MAX_CONTEXT`` states
  and uses the newest ``context``. With the older states as inputs the policy learned to go on
  doing what it had just done -- the velocity tells the demonstrations' phase apart, but in
  closed loop it is the policy's own -- and failed every synthetic trial: docs/recording.md,
  "Training"), and the environment state when the dataset has one
  (``observation.environment_state``: e.g. the box's and the bin's poses in the episode's world
  frame). Presented as the newest state, the older ones as differences from it (what moved:
  the velocity, which the raw states bury under their spread), the environment values (a
  ``*yaw_rad`` as its sin and cos: no wrap-around), and for each object with ``NAME.x_m`` and
  ``NAME.y_m`` its position in the base's frame (and ``NAME.yaw_rad`` relative to the base's
  yaw, as sin and cos): where the thing is *from the robot*, which is what a reach or a drive
  needs, without the network having to learn a rotation.
- **Output**: ``chunk`` (10) future actions (the episode's last action repeated past its end).
  ``actions="mixed"`` (the default): the arms' EE positions and rotation vectors and the lift
  relative to the newest state (the commanded minus the measured: a reach is "0.15 m further",
  the same number wherever the episode put the box), the grippers as they are (an open/closed
  command is not a displacement), the base as recorded in the episode's world frame (the frame
  the box's and the bin's poses are given in: a drop place is a fixed point there, where a
  displacement re-predicted at every chunk drifts while the base should hold); (sin, cos)
  renormalized. ``"relative"``: the base too, as the commanded position minus the measured in
  the base's own frame and the yaw change. ``"absolute"``: the 19-D actions as recorded.
- **Model**: an MLP (``hidden``, default 2 x 256, ReLU) on inputs and outputs normalized by the
  training split's mean and standard deviation (a constant component: std 1), mean squared
  error over the normalized chunk, Adam (``lr`` 1e-3), minibatches of ``batch`` (256), float32.
  **State noise** (``noise``, 0.3): each minibatch's states are moved off the demonstrations
  by Gaussian noise of ``noise`` times :data:`NOISE_SCALE_M` (per component, in the robot's
  units: 2 cm for an EE position, 0.1 rad for its rotation vector, ...; the base's yaw turned,
  its sin and cos kept on the circle), the whole context alike, fresh per minibatch, and the
  inputs *and the targets* computed from the moved states: a displacement target then says
  how to get from the moved state back to the demonstrated action, and an absolute one (the
  grippers, the base in ``mixed``) stays what was demonstrated. The policy in closed loop
  drifts off the demonstrations' states; this teaches it the way back (DART's idea, applied
  to the recorded data). The environment state is not perturbed (it is exact when the policy
  runs), but what is derived from it and the base (an object's position from the robot) moves
  with the base. Noise on the normalized inputs with the targets kept (this module before)
  taught the opposite: to keep a displacement wherever the state had drifted to
  (docs/recording.md, "Training": the synthetic task's figures of both).
- **Split**: by episode (``val_fraction``, 0.2; at least one of each), shuffled by ``seed``;
  early stopping when the held-out loss has not improved by 0.1 % for ``patience`` epochs, and
  the best epoch's weights are kept. Seeded: the same dataset, options and seed give the same
  weights (on one machine: BLAS's summation order is the machine's).

The model file is an ``.npz`` (:meth:`BCPolicy.save`; read with ``allow_pickle=False``, never
pickle): the weights, the normalization, ``context``, ``chunk``, the state, environment, input
and output names, the action representation, the dataset's fingerprint (sha256 of its
``info.json`` and data files) and the training summary as JSON. :meth:`BCPolicy.load` checks
every shape and name against each other and refuses a mismatched file naming the entry;
:meth:`BCPolicy.__call__` (the server's ``policy(obs)``) refuses an observation that does not
match the model (number of states, environment absent, of another size or other names) with a
:class:`~yor_client.errors.MessageError` naming the field, which the server answers as a
``policy_error``::

    from yor_client.policy import PolicyServer
    from yor_client.train import BCPolicy
    PolicyServer(BCPolicy.load("model.npz"), "tcp://127.0.0.1:5770").serve_forever()
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import itertools
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np
import numpy.typing as npt

from yor_client.errors import ClientError, MessageError
from yor_client.policy import ACTION_DIM, MAX_CHUNK, MAX_CONTEXT, STATE_NAMES, Observation
from yor_client.poses import rot6, rotate_by, rotation_between

__all__ = ["ACTION_KEY", "ENVIRONMENT_KEY", "FORMAT", "NOISE_SCALE_M", "NOISE_SCALE_YAW_RAD",
           "STATE_KEY", "BCPolicy", "Demonstrations", "Features", "TrainError", "TrainOptions",
           "TrainResult", "load_demonstrations", "noisy_batch", "perturb", "train"]

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]

FORMAT: Final[str] = "yor-bc-mlp/2"
STATE_KEY: Final[str] = "observation.state"
ACTION_KEY: Final[str] = "action"
ENVIRONMENT_KEY: Final[str] = "observation.environment_state"
ActionMode = Literal["mixed", "relative", "absolute"]

# the 19-D layout's indices (docs/recording.md)
_GRIPPERS: Final[tuple[int, int]] = (6, 13)
_BX, _BY, _BSIN, _BCOS, _LIFT = 14, 15, 16, 17, 18
#: relative mode: the components given as commanded minus measured (EE position, rotation
#: vector, lift); the grippers as they are; the base as (dx, dy) in its frame and dyaw.
_DELTA: Final[tuple[int, ...]] = (0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12, 18)
_DELTA_MASK: Final[F64] = np.isin(np.arange(ACTION_DIM), _DELTA).astype(np.float64)
#: The state noise's standard deviation per 19-D component at ``noise`` 1 (the module
#: docstring): EE positions 2 cm, rotation vectors 0.1 rad, grippers 0.1 (their unit: rad on
#: YOR), the base's position 10 cm, the lift 2 cm; the base's (sin, cos) 0: its yaw is turned
#: by :data:`NOISE_SCALE_YAW_RAD` instead.
NOISE_SCALE_M: Final[F64] = np.array([0.02] * 3 + [0.1] * 3 + [0.1] + [0.02] * 3 + [0.1] * 3
                                     + [0.1] + [0.1, 0.1, 0.0, 0.0] + [0.02])
NOISE_SCALE_YAW_RAD: Final[float] = 0.1


class TrainError(ClientError, ValueError):
    """A dataset, an option or a model file that cannot be used: ``field`` names what (a feature,
    an option, a model file's entry), ``limit`` the rule it broke."""

    def __init__(self, field: str, limit: str) -> None:
        self.field = field
        self.limit = limit
        super().__init__(f"{field}: {limit}")


def _parquet() -> Any:
    try:
        import pyarrow.parquet as pq  # type: ignore[import-untyped]
    except ImportError:
        raise TrainError("pyarrow", "reading a dataset's parquet files needs pyarrow: pip "
                                    "install pyarrow (or pip install 'yor-client[train]')"
                         ) from None
    return pq


# -- the dataset -------------------------------------------------------------------------------


@dataclass
class Demonstrations:
    """A dataset's episodes as arrays: per episode ``states`` (T, 19), ``actions`` (T, 19) and
    ``environment`` (T, E) (None without an environment state), in frame order."""

    root: Path
    fps: int
    states: list[F64]
    actions: list[F64]
    environment: list[F64] | None
    environment_names: tuple[str, ...]
    episode_indices: list[int]
    fingerprint: str

    @property
    def frames(self) -> int:
        return sum(len(s) for s in self.states)


def _names(info: dict[str, Any], key: str, shape: int | None) -> tuple[str, ...]:
    ft = info["features"].get(key)
    if ft is None:
        raise TrainError(key, "absent from meta/info.json's features")
    got = list(ft.get("shape", []))
    if shape is not None and got != [shape]:
        raise TrainError(key, f"shape {got}, expected [{shape}]")
    if len(got) != 1 or got[0] < 1:
        raise TrainError(key, f"shape {got}, expected [E] with E >= 1")
    names = ft.get("names")
    if names is None:
        return tuple(f"{key}[{i}]" for i in range(got[0]))
    if isinstance(names, dict):  # LeRobot's {"axes": [...]} form
        names = next(iter(names.values()), [])
    names = [str(n) for n in names]
    if len(names) != got[0]:
        raise TrainError(key, f"{len(names)} names for shape {got}")
    return tuple(names)


def _fingerprint(root: Path, files: Sequence[Path]) -> str:
    h = hashlib.sha256()
    for p in [root / "meta" / "info.json", *files]:
        h.update(str(p.relative_to(root)).encode() + b"\0")
        with p.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()[:16]


def _column(table: Any, name: str) -> F64:
    import pyarrow as pa

    col = table.column(name).combine_chunks()
    if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type):
        flat = np.asarray(col.flatten().to_numpy(zero_copy_only=False), dtype=np.float64)
        return flat.reshape(len(col), -1)
    return np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64)


def load_demonstrations(root: str | Path, *, environment: bool = True) -> Demonstrations:
    """The episodes of the dataset at ``root`` (``environment=False`` ignores its environment
    state). Refuses, naming the feature, a dataset whose state or action is not the 19-D layout
    or has non-finite values."""
    r = Path(root)
    info_path = r / "meta" / "info.json"
    if not info_path.is_file():
        raise TrainError(str(r), "not a LeRobot dataset (no meta/info.json)")
    info = json.loads(info_path.read_text())
    for key in (STATE_KEY, ACTION_KEY):
        names = _names(info, key, ACTION_DIM)
        if names != STATE_NAMES:
            wrong = next(i for i, (a, b) in enumerate(zip(names, STATE_NAMES, strict=True))
                         if a != b)
            raise TrainError(key, f"name {wrong} is {names[wrong]!r}, the 19-D layout's is "
                                  f"{STATE_NAMES[wrong]!r}")
    env_names: tuple[str, ...] = ()
    if environment and ENVIRONMENT_KEY in info["features"]:
        env_names = _names(info, ENVIRONMENT_KEY, None)
    pq = _parquet()
    files = sorted((r / "data").glob("*/*.parquet"))
    if not files:
        raise TrainError(str(r), "no data/*/*.parquet files")
    columns = [STATE_KEY, ACTION_KEY, "episode_index", "frame_index"]
    if env_names:
        columns.append(ENVIRONMENT_KEY)
    parts: dict[str, list[F64]] = {k: [] for k in columns}
    for p in files:
        t = pq.read_table(str(p), columns=columns)
        for k in columns:
            parts[k].append(_column(t, k))
    cols = {k: np.concatenate(v) for k, v in parts.items()}
    for k in (STATE_KEY, ACTION_KEY, ENVIRONMENT_KEY):
        if k in cols and not np.isfinite(cols[k]).all():
            row = int(np.flatnonzero(~np.isfinite(cols[k]).all(axis=1))[0])
            raise TrainError(k, f"not finite in frame row {row}")
    ep, fr = cols["episode_index"].astype(np.int64), cols["frame_index"].astype(np.int64)
    order = np.lexsort((fr, ep))
    ep = ep[order]
    starts = np.flatnonzero(np.r_[True, ep[1:] != ep[:-1]])
    ends = np.r_[starts[1:], len(ep)]
    states, actions, envs, indices = [], [], [], []
    for a, b in zip(starts, ends, strict=True):
        rows = order[a:b]
        states.append(cols[STATE_KEY][rows])
        actions.append(cols[ACTION_KEY][rows])
        if env_names:
            envs.append(cols[ENVIRONMENT_KEY][rows])
        indices.append(int(ep[a]))
    return Demonstrations(r, int(info.get("fps", 30)), states, actions,
                          envs if env_names else None, env_names, indices,
                          _fingerprint(r, files))


def combine(demos: Sequence[Demonstrations]) -> Demonstrations:
    """Several datasets' episodes as one (in the order given): the same fps and environment
    names, or a :class:`TrainError` naming the dataset that differs. The fingerprint is that of
    the fingerprints; the root the first's."""
    if not demos:
        raise TrainError("datasets", "none given")
    first = demos[0]
    for d in demos[1:]:
        if d.fps != first.fps:
            raise TrainError(str(d.root), f"fps {d.fps}, {first.root} has {first.fps}")
        if d.environment_names != first.environment_names:
            raise TrainError(str(d.root), f"environment {list(d.environment_names)}, "
                                          f"{first.root} has {list(first.environment_names)}")
    h = hashlib.sha256("".join(d.fingerprint for d in demos).encode())
    env = None if first.environment is None else [e for d in demos for e in d.environment or []]
    return Demonstrations(first.root, first.fps, [s for d in demos for s in d.states],
                          [a for d in demos for a in d.actions], env, first.environment_names,
                          list(range(sum(len(d.states) for d in demos))), h.hexdigest()[:16])


# -- what the network sees and says ------------------------------------------------------------


def _yaw(s: F64) -> F64:
    return np.asarray(np.arctan2(s[..., _BSIN], s[..., _BCOS]), dtype=np.float64)


def _wrap(a: F64) -> F64:
    return np.asarray((a + math.pi) % (2.0 * math.pi) - math.pi, dtype=np.float64)


#: The components a policy's actions are clipped to their demonstrated range in (positions,
#: grippers, the base's position, the lift; not the rotations and the yaw's sin and cos).
_CLIPPED: Final[tuple[int, ...]] = (0, 1, 2, 6, 7, 8, 9, 13, 14, 15, 18)

#: The arms' rotation vectors in the 19-D layout (EE orientation relative to the top of the lift).
_ROTS: Final[tuple[int, int]] = (3, 10)


class Features:
    """The input and output representations (the module docstring): :meth:`inputs` of (N, C,
    19) contexts and (N, E) environments, :meth:`targets` of the newest states and (N, K, 19)
    future actions, :meth:`actions` back from targets. ``input_names`` / ``output_names``
    (per action) say what each column is."""

    def __init__(self, context: int, chunk: int, environment_names: Sequence[str],
                 actions: ActionMode) -> None:
        self.context, self.chunk = context, chunk
        self.environment_names = tuple(environment_names)
        self.mode: ActionMode = actions
        env = self.environment_names
        self._yaws = [i for i, n in enumerate(env) if n.endswith("yaw_rad")]
        objects: list[tuple[str, int, int, int | None]] = []
        for i, n in enumerate(env):
            if n.endswith(".x_m") and n[:-4] + ".y_m" in env:
                obj = n[:-4]
                yaw = obj + ".yaw_rad"
                objects.append((obj, i, env.index(obj + ".y_m"),
                                env.index(yaw) if yaw in env else None))
        self._objects = objects
        names = []
        for i, n in enumerate(STATE_NAMES):
            if i in _ROTS:  # the orientation as two columns of its matrix
                arm = n.split(".")[0]
                names += [f"{arm}.ee_R[{r},{c}]" for c in (0, 1) for r in (0, 1, 2)]
            elif i - 1 not in _ROTS and i - 2 not in _ROTS:
                names.append(n)
        for j in range(1, context):
            names += [f"{n}[t-{j}]-[t]" for n in STATE_NAMES]  # rotations: the turn from [t]
        for i, n in enumerate(env):
            names += [f"sin({n})", f"cos({n})"] if i in self._yaws else [n]
        for obj, _, _, yaw_i in objects:
            names += [f"{obj}.x_m@base", f"{obj}.y_m@base"]
            if yaw_i is not None:
                names += [f"sin({obj}.yaw_rad@base)", f"cos({obj}.yaw_rad@base)"]
        self.input_names: tuple[str, ...] = tuple(names)
        if actions == "absolute":
            self.output_names: tuple[str, ...] = STATE_NAMES
        elif actions == "mixed":
            self.output_names = tuple(f"d.{n}" if i in _DELTA else n
                                      for i, n in enumerate(STATE_NAMES))
        else:
            out = [f"d.{n}" if i in _DELTA else n for i, n in enumerate(STATE_NAMES[:14])]
            self.output_names = (*out, "d.base.x_m@base", "d.base.y_m@base", "d.base.yaw_rad",
                                 "d.lift.height_m")

    @property
    def n_in(self) -> int:
        return len(self.input_names)

    @property
    def n_out(self) -> int:
        return self.chunk * len(self.output_names)

    def inputs(self, ctx: F64, env: F64 | None) -> F64:
        s = ctx[:, -1]
        parts = []
        a = 0
        for r in _ROTS:
            parts += [s[:, a:r], rot6(s[:, r:r + 3])]
            a = r + 3
        parts.append(s[:, a:])
        for j in range(1, self.context):
            d = ctx[:, self.context - 1 - j] - s
            for r in _ROTS:
                d[:, r:r + 3] = rotation_between(s[:, r:r + 3], ctx[:, self.context - 1 - j,
                                                                    r:r + 3])
            parts.append(d)
        if self.environment_names:
            if env is None:
                raise MessageError("environment", f"the model needs "
                                   f"{len(self.environment_names)} values, got none")
            cols: list[F64] = []
            for i in range(env.shape[1]):
                if i in self._yaws:
                    cols += [np.sin(env[:, i]), np.cos(env[:, i])]
                else:
                    cols.append(env[:, i])
            yaw = _yaw(s)
            c, sn = np.cos(yaw), np.sin(yaw)
            for _, xi, yi, yaw_i in self._objects:
                dx, dy = env[:, xi] - s[:, _BX], env[:, yi] - s[:, _BY]
                cols += [c * dx + sn * dy, -sn * dx + c * dy]
                if yaw_i is not None:
                    rel = env[:, yaw_i] - yaw
                    cols += [np.sin(rel), np.cos(rel)]
            parts.append(np.stack(cols, axis=1))
        return np.concatenate(parts, axis=1)

    def targets(self, s: F64, future: F64) -> F64:
        """(N, K * D) of the newest states (N, 19) and the future actions (N, K, 19)."""
        if self.mode == "absolute":
            return future.reshape(len(future), -1)
        if self.mode == "mixed":
            y = future - s[:, None, :] * _DELTA_MASK
            self._turns(s, future, y)
            return y.reshape(len(future), -1)
        y = np.empty((*future.shape[:2], len(self.output_names)))
        sb = s[:, None, :]
        y[..., :14] = future[..., :14]
        y[..., list(_DELTA[:-1])] -= sb[..., list(_DELTA[:-1])]
        self._turns(s, future, y)
        yaw = _yaw(s)[:, None]
        c, sn = np.cos(yaw), np.sin(yaw)
        dx, dy = future[..., _BX] - sb[..., _BX], future[..., _BY] - sb[..., _BY]
        y[..., 14] = c * dx + sn * dy
        y[..., 15] = -sn * dx + c * dy
        y[..., 16] = _wrap(_yaw(future) - yaw)
        y[..., 17] = future[..., _LIFT] - sb[..., _LIFT]
        return y.reshape(len(future), -1)

    @staticmethod
    def _turns(s: F64, future: F64, y: F64) -> None:
        """The displacement targets' rotations: the turn from the measured orientation to the
        commanded one (in the EE's frame), not the difference of two rotation vectors (which
        jumps by 2 pi when one of them flips sign near pi)."""
        for r in _ROTS:
            y[..., r:r + 3] = rotation_between(
                np.broadcast_to(s[:, None, r:r + 3], future[..., r:r + 3].shape),
                future[..., r:r + 3])

    def actions(self, s: F64, y: F64) -> F64:
        """(N, K, 19) actions of the newest states (N, 19) and (N, K * D) targets."""
        y = y.reshape(len(y), self.chunk, len(self.output_names))
        if self.mode in ("absolute", "mixed"):
            a = y + s[:, None, :] * _DELTA_MASK if self.mode == "mixed" else y.copy()
            if self.mode == "mixed":
                for r in _ROTS:
                    a[..., r:r + 3] = rotate_by(
                        np.broadcast_to(s[:, None, r:r + 3], y[..., r:r + 3].shape),
                        y[..., r:r + 3])
            norm = np.hypot(a[..., _BSIN], a[..., _BCOS])
            yaw = np.where(norm > 1e-6, np.arctan2(a[..., _BSIN], a[..., _BCOS]),
                           _yaw(s)[:, None])
            a[..., _BSIN], a[..., _BCOS] = np.sin(yaw), np.cos(yaw)
            return a
        a = np.empty((*y.shape[:2], ACTION_DIM))
        sb = s[:, None, :]
        a[..., :14] = y[..., :14]
        a[..., list(_DELTA[:-1])] += sb[..., list(_DELTA[:-1])]
        for r in _ROTS:
            a[..., r:r + 3] = rotate_by(np.broadcast_to(sb[..., r:r + 3], y[..., r:r + 3].shape),
                                        y[..., r:r + 3])
        yaw = _yaw(s)[:, None]
        c, sn = np.cos(yaw), np.sin(yaw)
        a[..., _BX] = sb[..., _BX] + c * y[..., 14] - sn * y[..., 15]
        a[..., _BY] = sb[..., _BY] + sn * y[..., 14] + c * y[..., 15]
        a[..., _BSIN], a[..., _BCOS] = np.sin(yaw + y[..., 16]), np.cos(yaw + y[..., 16])
        a[..., _LIFT] = sb[..., _LIFT] + y[..., 17]
        return a


def _raw_windows(demo: Demonstrations, episodes: Sequence[int], feats: Features
                 ) -> tuple[F64, F64 | None, F64]:
    """(contexts (N, C, 19), environments (N, E) or None, future actions (N, K, 19)) of every
    frame of ``episodes``."""
    cs, es, fs = [], [], []
    for e in episodes:
        st, ac = demo.states[e], demo.actions[e]
        n = len(st)
        t = np.arange(n)
        cs.append(st[np.maximum(0, t[:, None] - np.arange(feats.context - 1, -1, -1)[None, :])])
        fs.append(ac[np.minimum(n - 1, t[:, None] + np.arange(feats.chunk)[None, :])])
        if demo.environment is not None:
            es.append(demo.environment[e])
    return np.concatenate(cs), (np.concatenate(es) if es else None), np.concatenate(fs)


def perturb(ctx: F64, noise: float, rng: np.random.Generator) -> F64:
    """The contexts (N, C, 19) moved by the state noise (the module docstring): one draw per
    context, every state of it moved alike (its velocity kept)."""
    n = len(ctx)
    out = ctx + (rng.standard_normal((n, ACTION_DIM)) * (noise * NOISE_SCALE_M))[:, None, :]
    dyaw = (rng.standard_normal(n) * (noise * NOISE_SCALE_YAW_RAD))[:, None]
    c, sn = np.cos(dyaw), np.sin(dyaw)
    out[..., _BSIN] = ctx[..., _BSIN] * c + ctx[..., _BCOS] * sn
    out[..., _BCOS] = ctx[..., _BCOS] * c - ctx[..., _BSIN] * sn
    return out


def noisy_batch(feats: Features, ctx: F64, env: F64 | None, future: F64, noise: float,
                rng: np.random.Generator) -> tuple[F64, F64]:
    """(inputs, targets) of contexts moved by the state noise (:func:`perturb`): both from the
    moved states, the environment as it is."""
    moved = perturb(ctx, noise, rng)
    return feats.inputs(moved, env), feats.targets(moved[:, -1], future)


def _windows(demo: Demonstrations, episodes: Sequence[int], feats: Features
             ) -> tuple[F64, F64, F64, F64]:
    """(inputs, targets, newest states, future actions) of every frame of ``episodes``."""
    ctx, env, fut = _raw_windows(demo, episodes, feats)
    return feats.inputs(ctx, env), feats.targets(ctx[:, -1], fut), ctx[:, -1], fut


# -- the network -------------------------------------------------------------------------------


def _forward(weights: Sequence[tuple[F32, F32]], x: F32) -> F32:
    h = x
    for i, (w, b) in enumerate(weights):
        h = h @ w + b
        if i < len(weights) - 1:
            np.maximum(h, 0.0, out=h)
    return h


def _loss_and_grads(weights: Sequence[tuple[F32, F32]], x: F32, t: F32
                    ) -> tuple[float, list[tuple[F32, F32]]]:
    acts = [x]
    h = x
    for i, (w, b) in enumerate(weights):
        h = h @ w + b
        if i < len(weights) - 1:
            np.maximum(h, 0.0, out=h)
        acts.append(h)
    err = acts[-1] - t
    loss = float(np.mean(err * err))
    d = err * np.float32(2.0 / err.size)
    grads: list[tuple[F32, F32]] = []
    for i in range(len(weights) - 1, -1, -1):
        w, _ = weights[i]
        grads.append((acts[i].T @ d, d.sum(axis=0)))
        if i > 0:
            d = (d @ w.T) * (acts[i] > 0)
    grads.reverse()
    return loss, grads


def _eval_loss(weights: Sequence[tuple[F32, F32]], x: F32, t: F32, batch: int = 4096) -> float:
    total = 0.0
    for i in range(0, len(x), batch):
        e = _forward(weights, x[i:i + batch]) - t[i:i + batch]
        total += float(np.sum(e.astype(np.float64) ** 2))
    return total / t.size


@dataclass(frozen=True)
class TrainOptions:
    """What :func:`train` does (the module docstring)."""

    context: int = 1
    chunk: int = 10
    hidden: tuple[int, ...] = (256, 256)
    epochs: int = 100
    batch: int = 256
    lr: float = 1e-3
    val_fraction: float = 0.2
    patience: int = 10
    seed: int = 0
    actions: ActionMode = "mixed"
    environment: bool = True
    noise: float = 0.3

    def check(self) -> None:
        def need(ok: bool, name: str, limit: str) -> None:
            if not ok:
                raise TrainError(name, f"{getattr(self, name)!r}: {limit}")

        need(1 <= self.context <= MAX_CONTEXT, "context", f"must be in 1..{MAX_CONTEXT}")
        need(1 <= self.chunk <= MAX_CHUNK, "chunk", f"must be in 1..{MAX_CHUNK}")
        need(1 <= len(self.hidden) <= 4 and all(1 <= h <= 4096 for h in self.hidden), "hidden",
             "1..4 layers of 1..4096 units")
        need(1 <= self.epochs <= 100_000, "epochs", "must be in 1..100000")
        need(1 <= self.batch <= 65536, "batch", "must be in 1..65536")
        need(0.0 < self.lr <= 1.0, "lr", "must be in (0, 1]")
        need(0.0 < self.val_fraction < 1.0, "val_fraction", "must be in (0, 1)")
        need(1 <= self.patience <= 100_000, "patience", "must be in 1..100000")
        need(0 <= self.seed < 2**63, "seed", "must be in 0..2**63-1")
        need(self.actions in ("mixed", "relative", "absolute"), "actions",
             "mixed, relative or absolute")
        need(0.0 <= self.noise <= 10.0, "noise", "must be in [0, 10]")


@dataclass
class TrainResult:
    """What :func:`train` did: the dataset's ``episodes`` and ``frames`` (and how many of each
    trained and were held out), the ``epochs`` run, the ``best_epoch`` kept, its ``train_loss``
    and ``val_loss`` (mean squared error over the normalized chunk), the held-out loss before
    training (``initial_val_loss``), whether it ``stopped_early``, ``seconds`` (wall), and
    ``val_errors``: the kept model's mean absolute error over the held-out frames and every
    action of their chunks, in the robot's units (EE position mm, base position mm, base yaw
    deg, lift mm, gripper rad)."""

    episodes: int
    frames: int
    train_episodes: int
    val_episodes: int
    train_frames: int
    val_frames: int
    epochs: int
    best_epoch: int
    train_loss: float
    val_loss: float
    initial_val_loss: float
    stopped_early: bool
    seconds: float
    val_errors: dict[str, float]
    fingerprint: str
    history: list[dict[str, float]] = field(default_factory=list, repr=False)

    def as_dict(self) -> dict[str, Any]:
        out = {k: v for k, v in self.__dict__.items() if k != "history"}
        return out


def action_errors(pred: F64, true: F64) -> dict[str, float]:
    """Mean absolute errors of (N, K, 19) actions, in the robot's units."""
    ee = np.concatenate([np.linalg.norm(pred[..., s] - true[..., s], axis=-1).ravel()
                         for s in (slice(0, 3), slice(7, 10))])
    yaw = _wrap(_yaw(pred) - _yaw(true))
    return {"ee_mm": round(1000.0 * float(ee.mean()), 3),
            "base_mm": round(1000.0 * float(np.linalg.norm(
                pred[..., _BX:_BY + 1] - true[..., _BX:_BY + 1], axis=-1).mean()), 3),
            "yaw_deg": round(math.degrees(float(np.abs(yaw).mean())), 4),
            "lift_mm": round(1000.0 * float(np.abs(pred[..., _LIFT] - true[..., _LIFT]).mean()), 3),
            "gripper_rad": round(float(np.abs(pred[..., list(_GRIPPERS)]
                                              - true[..., list(_GRIPPERS)]).mean()), 5)}


def _one_blas_thread() -> contextlib.AbstractContextManager[Any]:
    """BLAS on one thread while training (threadpoolctl, when installed: the ``train`` extra).
    The minibatch products are small: OpenBLAS's threads cost more than they give (measured:
    5x the CPU and 5x the wall time with two threads on two loaded cores)."""
    try:
        tp = importlib.import_module("threadpoolctl")
    except ImportError:
        return contextlib.nullcontext()
    limits: contextlib.AbstractContextManager[Any] = tp.threadpool_limits(limits=1,
                                                                          user_api="blas")
    return limits


def train(dataset: str | Path | Demonstrations, options: TrainOptions = TrainOptions(), *,
          progress: Callable[[dict[str, float]], None] | None = None
          ) -> tuple[BCPolicy, TrainResult]:
    """Fit the policy to the dataset (a path or loaded :class:`Demonstrations`); ``progress``
    gets one dict per epoch (``epoch``, ``train_loss``, ``val_loss``, ``best_val_loss``,
    ``seconds``)."""
    options.check()
    with _one_blas_thread():
        return _train(dataset, options, progress)


def _train(dataset: str | Path | Demonstrations, options: TrainOptions,
           progress: Callable[[dict[str, float]], None] | None
           ) -> tuple[BCPolicy, TrainResult]:
    t_start = time.perf_counter()
    demo = dataset if isinstance(dataset, Demonstrations) else load_demonstrations(
        dataset, environment=options.environment)
    n_ep = len(demo.states)
    if n_ep < 2:
        raise TrainError("episodes", f"{n_ep}: a held-out split by episode needs at least 2")
    rng = np.random.default_rng(options.seed)
    order = rng.permutation(n_ep)
    n_val = min(n_ep - 1, max(1, round(options.val_fraction * n_ep)))
    val_eps, train_eps = sorted(order[:n_val].tolist()), sorted(order[n_val:].tolist())
    env_names = demo.environment_names if options.environment else ()
    feats = Features(options.context, options.chunk, env_names, options.actions)
    c_tr, e_tr, f_tr = _raw_windows(demo, train_eps, feats)
    x_tr, y_tr = feats.inputs(c_tr, e_tr), feats.targets(c_tr[:, -1], f_tr)
    x_va, y_va, s_va, f_va = _windows(demo, val_eps, feats)
    x_mean, y_mean = x_tr.mean(axis=0), y_tr.mean(axis=0)
    x_std, y_std = x_tr.std(axis=0), y_tr.std(axis=0)
    x_std[x_std < 1e-9] = 1.0
    y_std[y_std < 1e-9] = 1.0
    xn_tr = ((x_tr - x_mean) / x_std).astype(np.float32)
    yn_tr = ((y_tr - y_mean) / y_std).astype(np.float32)
    xn_va = ((x_va - x_mean) / x_std).astype(np.float32)
    yn_va = ((y_va - y_mean) / y_std).astype(np.float32)

    sizes = [feats.n_in, *options.hidden, feats.n_out]
    weights: list[tuple[F32, F32]] = []
    for n_a, n_b in itertools.pairwise(sizes):  # He initialization for ReLU
        w = (rng.standard_normal((n_a, n_b)) * math.sqrt(2.0 / n_a)).astype(np.float32)
        weights.append((w, np.zeros(n_b, np.float32)))
    m1 = [(np.zeros_like(w), np.zeros_like(b)) for w, b in weights]
    m2 = [(np.zeros_like(w), np.zeros_like(b)) for w, b in weights]
    b1, b2, eps = 0.9, 0.999, 1e-8
    step = 0
    initial = _eval_loss(weights, xn_va, yn_va)
    best = (initial, 0, math.nan, [(w.copy(), b.copy()) for w, b in weights])
    since_better, epoch = 0, 0
    history: list[dict[str, float]] = []
    n = len(xn_tr)
    for epoch in range(1, options.epochs + 1):
        t_epoch = time.perf_counter()
        perm = rng.permutation(n)
        total = 0.0
        for i in range(0, n, options.batch):
            idx = perm[i:i + options.batch]
            if options.noise > 0:  # the states moved, inputs and targets from them
                x_b, y_b = noisy_batch(feats, c_tr[idx], None if e_tr is None else e_tr[idx],
                                       f_tr[idx], options.noise, rng)
                xb = ((x_b - x_mean) / x_std).astype(np.float32)
                yb = ((y_b - y_mean) / y_std).astype(np.float32)
            else:
                xb, yb = xn_tr[idx], yn_tr[idx]
            loss, grads = _loss_and_grads(weights, xb, yb)
            total += loss * len(idx)
            step += 1
            lr_t = options.lr * math.sqrt(1.0 - b2 ** step) / (1.0 - b1 ** step)
            for k, ((w, b), (gw, gb)) in enumerate(zip(weights, grads, strict=True)):
                for p, g, mm, vv in ((w, gw, m1[k][0], m2[k][0]), (b, gb, m1[k][1], m2[k][1])):
                    mm *= b1
                    mm += (1.0 - b1) * g
                    vv *= b2
                    vv += (1.0 - b2) * (g * g)
                    p -= np.float32(lr_t) * mm / (np.sqrt(vv) + np.float32(eps))
        train_loss = total / n
        val_loss = _eval_loss(weights, xn_va, yn_va)
        if val_loss < best[0]:
            if val_loss < best[0] * (1.0 - 1e-3):
                since_better = 0
            else:
                since_better += 1
            best = (val_loss, epoch, train_loss, [(w.copy(), b.copy()) for w, b in weights])
        else:
            since_better += 1
        row = {"epoch": epoch, "train_loss": train_loss, "val_loss": val_loss,
               "best_val_loss": best[0], "seconds": time.perf_counter() - t_epoch}
        history.append(row)
        if progress is not None:
            progress(row)
        if since_better >= options.patience:
            break
    val_loss, best_epoch, train_loss, kept = best
    policy = BCPolicy(kept, x_mean, x_std, y_mean, y_std, feats, demo.fingerprint,
                      str(demo.root), action_range=_inward(f_tr.min(axis=(0, 1)),
                                                           f_tr.max(axis=(0, 1))))
    pred = feats.actions(s_va, policy._raw(x_va))
    result = TrainResult(
        episodes=n_ep, frames=demo.frames, train_episodes=len(train_eps),
        val_episodes=len(val_eps), train_frames=len(x_tr), val_frames=len(x_va), epochs=epoch,
        best_epoch=best_epoch, train_loss=round(train_loss, 6), val_loss=round(val_loss, 6),
        initial_val_loss=round(initial, 6), stopped_early=epoch < options.epochs,
        seconds=round(time.perf_counter() - t_start, 3),
        val_errors=action_errors(pred, f_va), fingerprint=demo.fingerprint, history=history)
    policy.summary = {**result.as_dict(), "options": {
        k: (list(v) if isinstance(v, tuple) else v) for k, v in options.__dict__.items()}}
    return policy, result


# -- the trained policy ------------------------------------------------------------------------


def _inward(lo: F64, hi: F64) -> tuple[F64, F64]:
    """The actions' range moved inward by 1e-6 (relative, at least 1e-6 absolute): a dataset
    stores float32, and the float32 of a limit lies just beyond it (a closed gripper's -0.1 rad
    is -0.1000000015, which the supervisor refuses as outside the jaw's travel)."""
    pad = 1e-6 * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
    pad = np.minimum(pad, 0.5 * (hi - lo))
    return lo + pad, hi - pad


def _text(z: Any, key: str) -> str:
    a = z[key]
    if a.dtype.kind != "U" or a.ndim != 0:
        raise TrainError(key, f"a text, got {a.dtype}{a.shape}")
    return str(a[()])


def _texts(z: Any, key: str) -> tuple[str, ...]:
    a = z[key]
    if a.ndim != 1 or (a.size and a.dtype.kind != "U"):
        raise TrainError(key, f"a list of names, got {a.dtype}{a.shape}")
    return tuple(str(x) for x in a)


def _int(z: Any, key: str) -> int:
    a = z[key]
    if a.dtype.kind not in "iu" or a.ndim != 0:
        raise TrainError(key, f"an integer, got {a.dtype}{a.shape}")
    return int(a)


class BCPolicy:
    """A trained policy: ``policy(obs) -> (chunk, 19)`` actions (a PolicyServer's function),
    :meth:`predict` of arrays, :meth:`save` / :meth:`load` its ``.npz``."""

    def __init__(self, weights: Sequence[tuple[F32, F32]], x_mean: F64, x_std: F64,
                 y_mean: F64, y_std: F64, features: Features, fingerprint: str,
                 dataset: str = "", summary: dict[str, Any] | None = None,
                 action_range: tuple[F64, F64] | None = None) -> None:
        self.weights = [(np.asarray(w, np.float32), np.asarray(b, np.float32))
                        for w, b in weights]
        #: (lowest, highest) of each 19-D component over the training actions: the chunk's
        #: positions, grippers, base position and lift are clipped to it (a regressor's output
        #: past a closed gripper's -0.1 rad is refused by the supervisor, naming the travel)
        self.action_range = (None if action_range is None else
                             (np.asarray(action_range[0], np.float64),
                              np.asarray(action_range[1], np.float64)))
        self.x_mean, self.x_std = np.asarray(x_mean, np.float64), np.asarray(x_std, np.float64)
        self.y_mean, self.y_std = np.asarray(y_mean, np.float64), np.asarray(y_std, np.float64)
        self.features = features
        self.fingerprint = fingerprint
        self.dataset = dataset
        self.summary: dict[str, Any] = summary or {}

    @property
    def context(self) -> int:
        return self.features.context

    @property
    def chunk(self) -> int:
        return self.features.chunk

    @property
    def environment_names(self) -> tuple[str, ...]:
        return self.features.environment_names

    def _raw(self, x: F64) -> F64:
        xn = ((x - self.x_mean) / self.x_std).astype(np.float32)
        return np.asarray(_forward(self.weights, xn), np.float64) * self.y_std + self.y_mean

    def predict(self, states: npt.ArrayLike, environment: npt.ArrayLike | None = None) -> F64:
        """The (chunk, 19) actions for ``states`` ((C, 19), oldest first, C from the model's
        context to ``MAX_CONTEXT``: the newest ``context`` are used) and the environment ((E,),
        or (C, E): its newest row), checked as :meth:`__call__`."""
        st = np.asarray(states, dtype=np.float64)
        if (st.ndim != 2 or st.shape[1] != ACTION_DIM
                or not self.context <= st.shape[0] <= MAX_CONTEXT):
            raise MessageError("state", f"the model takes {self.context} to {MAX_CONTEXT} "
                                        f"states of {ACTION_DIM} (the newest {self.context} "
                                        f"used: yor policy run --context {self.context} or "
                                        f"more), got shape {st.shape}")
        st = st[-self.context:]
        names = self.environment_names
        env: F64 | None = None
        if environment is not None:
            env = np.asarray(environment, dtype=np.float64)
            if not names:
                raise MessageError("environment", f"the model was trained without an "
                                                  f"environment state; got shape {env.shape}")
            if env.ndim == 2 and env.shape[0] == len(np.asarray(states)):
                env = env[-1]
            if env.shape != (len(names),):
                raise MessageError("environment", f"the model takes {len(names)} values "
                                                  f"({', '.join(names)}), got shape {env.shape}")
        elif names:
            raise MessageError("environment", f"the model needs {len(names)} values "
                                              f"({', '.join(names)}), got none")
        for what, a in (("state", st), ("environment", env)):
            if a is not None and not np.isfinite(a).all():
                raise MessageError(what, "must be finite")
        x = self.features.inputs(st[None], None if env is None else env[None])
        out = np.asarray(self.features.actions(st[-1:], self._raw(x))[0], np.float64)
        if self.action_range is not None:
            lo, hi = self.action_range
            idx = list(_CLIPPED)
            out[:, idx] = np.clip(out[:, idx], lo[idx], hi[idx])
        if not np.isfinite(out).all():
            raise MessageError("actions", "the model's chunk is not finite")
        return out

    def __call__(self, obs: Observation) -> F64:
        names = self.environment_names
        if obs.environment_names and names and tuple(obs.environment_names) != names:
            raise MessageError("environment_names", f"the model's are {list(names)}, got "
                                                    f"{list(obs.environment_names)}")
        return self.predict(obs.state, obs.environment)

    # -- the file ------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the ``.npz`` at ``path`` exactly (no suffix added; atomically: a temporary
        file renamed)."""
        p = Path(path)
        arrays: dict[str, Any] = {
            "format": np.array(FORMAT), "context": np.array(self.context),
            "chunk": np.array(self.chunk), "actions": np.array(self.features.mode),
            "layers": np.array(len(self.weights)),
            "state_names": np.array(STATE_NAMES),
            "environment_names": np.array(self.environment_names, dtype=np.str_),
            "input_names": np.array(self.features.input_names),
            "output_names": np.array(self.features.output_names),
            "x_mean": self.x_mean, "x_std": self.x_std, "y_mean": self.y_mean,
            "y_std": self.y_std, "dataset_fingerprint": np.array(self.fingerprint),
            "dataset": np.array(self.dataset),
            "summary": np.array(json.dumps(self.summary, sort_keys=True))}
        if self.action_range is not None:
            arrays["action_min"], arrays["action_max"] = self.action_range
        for i, (w, b) in enumerate(self.weights):
            arrays[f"w{i}"], arrays[f"b{i}"] = w, b
        tmp = p.with_name(p.name + ".tmp")
        with tmp.open("wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, p)
        return p

    @classmethod
    def load(cls, path: str | Path) -> BCPolicy:
        """A model file written by :meth:`save`; a file that is not one, or whose entries do
        not fit together, is refused naming the entry (:class:`TrainError`)."""
        p = Path(path)
        try:
            z = np.load(p, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise TrainError(str(p), f"not a model file (.npz): {e}") from None
        with z:
            need = ["format", "context", "chunk", "actions", "layers", "state_names",
                    "environment_names", "input_names", "output_names", "x_mean", "x_std",
                    "y_mean", "y_std", "dataset_fingerprint"]
            try:
                missing = [k for k in need if k not in z.files]
                if missing:
                    raise TrainError(missing[0], f"absent from {p} (not a {FORMAT} model)")
                if (fmt := _text(z, "format")) != FORMAT:
                    raise TrainError("format", f"{fmt!r}, this reader knows {FORMAT!r}")
                if _texts(z, "state_names") != STATE_NAMES:
                    raise TrainError("state_names", "not the 19-D layout of docs/recording.md")
                mode = _text(z, "actions")
                if mode not in ("mixed", "relative", "absolute"):
                    raise TrainError("actions", f"{mode!r}: mixed, relative or absolute")
                context, chunk = _int(z, "context"), _int(z, "chunk")
                if not 1 <= context <= MAX_CONTEXT:
                    raise TrainError("context", f"{context}: must be in 1..{MAX_CONTEXT}")
                if not 1 <= chunk <= MAX_CHUNK:
                    raise TrainError("chunk", f"{chunk}: must be in 1..{MAX_CHUNK}")
                feats = Features(context, chunk, _texts(z, "environment_names"),
                                 "mixed" if mode == "mixed" else
                                 "relative" if mode == "relative" else "absolute")
                for key, want in (("input_names", feats.input_names),
                                  ("output_names", feats.output_names)):
                    if _texts(z, key) != want:
                        raise TrainError(key, f"not the {FORMAT} {key} of context {context} "
                                              f"and environment {list(feats.environment_names)}")
                layers = _int(z, "layers")
                if not 1 <= layers <= 5:
                    raise TrainError("layers", f"{layers}: must be in 1..5")
                weights = []
                width = feats.n_in
                for i in range(layers):
                    for key in (f"w{i}", f"b{i}"):
                        if key not in z.files:
                            raise TrainError(key, f"absent ({layers} layers)")
                    w, b = z[f"w{i}"], z[f"b{i}"]
                    out = feats.n_out if i == layers - 1 else (w.shape[1] if w.ndim == 2 else -1)
                    if w.ndim != 2 or w.shape != (width, out) or w.dtype != np.float32:
                        raise TrainError(f"w{i}", f"{w.dtype}{w.shape}, expected float32"
                                                  f"({width}, {out if out > 0 else 'H'})")
                    if b.shape != (out,) or b.dtype != np.float32:
                        raise TrainError(f"b{i}", f"{b.dtype}{b.shape}, expected float32"
                                                  f"({out},)")
                    weights.append((w, b))
                    width = out
                norm = {}
                for key, size in (("x_mean", feats.n_in), ("x_std", feats.n_in),
                                  ("y_mean", feats.n_out), ("y_std", feats.n_out)):
                    a = z[key]
                    if a.shape != (size,) or a.dtype.kind != "f":
                        raise TrainError(key, f"{a.dtype}{a.shape}, expected ({size},)")
                    norm[key] = np.asarray(a, np.float64)
                for key, arr in [*norm.items(), *((f"w{i}", w) for i, (w, _) in
                                                  enumerate(weights))]:
                    if not np.isfinite(arr).all():
                        raise TrainError(key, "not finite")
                for key in ("x_std", "y_std"):
                    if not (norm[key] > 0).all():
                        raise TrainError(key, "must be positive")
                action_range = None
                if "action_min" in z.files or "action_max" in z.files:
                    lo, hi = z["action_min"], z["action_max"]
                    for key, a in (("action_min", lo), ("action_max", hi)):
                        if a.shape != (ACTION_DIM,) or a.dtype.kind != "f" \
                                or not np.isfinite(a).all():
                            raise TrainError(key, f"{a.dtype}{a.shape}, expected finite "
                                                  f"({ACTION_DIM},)")
                    if not (lo <= hi).all():
                        raise TrainError("action_min", "above action_max")
                    action_range = (np.asarray(lo, np.float64), np.asarray(hi, np.float64))
                summary = json.loads(_text(z, "summary")) if "summary" in z.files else {}
                dataset = _text(z, "dataset") if "dataset" in z.files else ""
                fingerprint = _text(z, "dataset_fingerprint")
            except ValueError as e:  # an object array (allow_pickle=False) or a bad JSON
                if isinstance(e, TrainError):
                    raise
                raise TrainError(str(p), f"not a {FORMAT} model: {e}") from None
        return cls(weights, norm["x_mean"], norm["x_std"], norm["y_mean"], norm["y_std"], feats,
                   fingerprint, dataset, summary, action_range)
