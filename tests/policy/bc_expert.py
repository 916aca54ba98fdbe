"""A synthetic, physically shaped pick-and-place for the behaviour-cloning tests: a piecewise-
constant scripted expert whose targets depend on the environment state (the box's and the bin's
poses), and a first-order, rate-limited plant that tracks them at 30 Hz.

Phases (each target held until the state is within tolerance of it, then 5 frames more):
drive to 0.55 m in front of the box, facing it; reach both arms to its sides; close the grippers;
raise the lift; drive to 0.5 m before the bin, facing it; open the grippers. The episode's
world frame is the base's first pose (the origin). Episodes are written with the project's own
DatasetWriter (the static-frame drop included) with ``observation.environment_state``."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from yor_host.record.action import ACTION_NAMES
from yor_host.record.dataset import DatasetWriter, Episode, yor_features

ENV_NAMES = ["box.x_m", "box.y_m", "box.yaw_rad", "bin.x_m", "bin.y_m"]
OPEN, CLOSED = 1.0, 0.25
#: the largest change per 30 Hz step: EE position, rotation, gripper, base position, yaw, lift
MAX_STEP = {"ee": 0.3 / 30, "rot": 1.0 / 30, "grip": 3.0 / 30, "base": 0.6 / 30,
            "yaw": 1.2 / 30, "lift": 0.15 / 30}


def features() -> dict[str, dict[str, Any]]:
    return yor_features(environment=ENV_NAMES)


def random_environment(rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.uniform(1.0, 1.8), rng.uniform(-0.7, 0.7), rng.uniform(-0.6, 0.6),
                     rng.uniform(-0.6, 0.4), rng.uniform(1.2, 1.9)])


def home() -> np.ndarray:
    s = np.zeros(19)
    s[0:3], s[3:6], s[6] = (0.30, 0.25, -0.10), (0.0, 1.2, 0.0), OPEN
    s[7:10], s[10:13], s[13] = (0.30, -0.25, -0.10), (0.0, 1.2, 0.0), OPEN
    s[16], s[17], s[18] = 0.0, 1.0, 0.55
    return s


def _with_base(a: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    a = a.copy()
    a[14], a[15], a[16], a[17] = x, y, math.sin(yaw), math.cos(yaw)
    return a


def targets(env: np.ndarray) -> list[np.ndarray]:
    """The expert's six targets for this environment, in order."""
    bx, by, byaw, nx, ny = env
    t = home()
    t[18] = 0.45
    t = _with_base(t, bx - 0.55 * math.cos(byaw), by - 0.55 * math.sin(byaw), byaw)
    out = [t]
    t = t.copy()
    t[0:3], t[7:10] = (0.45, 0.18, -0.20), (0.45, -0.18, -0.20)
    out.append(t)
    t = t.copy()
    t[6] = t[13] = CLOSED
    out.append(t)
    t = t.copy()
    t[18] = 0.75
    out.append(t)
    x0, y0 = t[14], t[15]
    heading = math.atan2(ny - y0, nx - x0)
    t = _with_base(t, nx - 0.5 * math.cos(heading), ny - 0.5 * math.sin(heading), heading)
    out.append(t)
    t = t.copy()
    t[6] = t[13] = OPEN
    out.append(t)
    return out


def _toward(x: np.ndarray, target: np.ndarray, limit: float) -> np.ndarray:
    d = target - x
    n = float(np.linalg.norm(d))
    step = 0.25 * d
    if n * 0.25 > limit:
        step = d * (limit / n)
    return np.asarray(x + step)


def step(s: np.ndarray, a: np.ndarray) -> np.ndarray:
    """The plant: each part moves a quarter of the way to its target, at most MAX_STEP."""
    s = s.copy()
    for arm in (0, 7):
        s[arm:arm + 3] = _toward(s[arm:arm + 3], a[arm:arm + 3], MAX_STEP["ee"])
        s[arm + 3:arm + 6] = _toward(s[arm + 3:arm + 6], a[arm + 3:arm + 6], MAX_STEP["rot"])
        s[arm + 6:arm + 7] = _toward(s[arm + 6:arm + 7], a[arm + 6:arm + 7], MAX_STEP["grip"])
    s[14:16] = _toward(s[14:16], a[14:16], MAX_STEP["base"])
    yaw, goal = math.atan2(s[16], s[17]), math.atan2(a[16], a[17])
    d = (goal - yaw + math.pi) % (2 * math.pi) - math.pi
    yaw += float(np.clip(0.25 * d, -MAX_STEP["yaw"], MAX_STEP["yaw"]))
    s[16], s[17] = math.sin(yaw), math.cos(yaw)
    s[18:19] = _toward(s[18:19], a[18:19], MAX_STEP["lift"])
    return s


def reached(s: np.ndarray, t: np.ndarray) -> bool:
    ee = max(float(np.linalg.norm(s[i:i + 3] - t[i:i + 3])) for i in (0, 7))
    grip = float(np.max(np.abs(s[[6, 13]] - t[[6, 13]])))
    base = float(np.linalg.norm(s[14:16] - t[14:16]))
    dyaw = abs((math.atan2(s[16], s[17]) - math.atan2(t[16], t[17]) + math.pi) % (2 * math.pi)
               - math.pi)
    return ee < 0.005 and grip < 0.02 and base < 0.01 and dyaw < 0.01 and abs(s[18] - t[18]) < 0.003


def episode(env: np.ndarray, max_steps: int = 2000) -> tuple[np.ndarray, np.ndarray]:
    """(states, actions) of the expert in ``env``: action i is the target commanded at frame i."""
    s = home()
    states, actions = [], []
    for t in targets(env):
        extra = 5
        for _ in range(max_steps):
            states.append(s)
            actions.append(t)
            s = step(s, t)
            if reached(s, t):
                extra -= 1
                if extra == 0:
                    break
        else:
            raise AssertionError(f"the expert did not reach {t}")
    return np.array(states), np.array(actions)


def write_dataset(root: Path, episodes: int, seed: int) -> list[np.ndarray]:
    """A LeRobot dataset of the expert's episodes; returns their environments."""
    rng = np.random.default_rng(seed)
    w = DatasetWriter(root, features())
    envs = []
    for _ in range(episodes):
        env = random_environment(rng)
        st, ac = episode(env)
        n = len(st)
        res = w.add_episode(Episode("pick the box, drop it in the bin", {
            "observation.state": st.astype(np.float32), "action": ac.astype(np.float32),
            "observation.environment_state": np.repeat(env[None], n, 0).astype(np.float32)}))
        assert res.saved, res
        envs.append(env)
    w.finalize()
    return envs


assert len(ACTION_NAMES) == 19


def rollout(policy: Any, env: np.ndarray, steps: int = 600, lead: int = 2) -> np.ndarray:
    """The states of ``policy`` (a ``yor_client.train.BCPolicy``) driving the plant from home in
    ``env`` for ``steps`` steps: one action per step, the next chunk asked for when ``lead``
    actions of the current one are left (as ``yor policy run`` over loopback)."""
    s = home()
    hist = [s]
    queue: list[np.ndarray] = []
    for _ in range(steps):
        if len(queue) <= lead:
            ctx = np.array([hist[max(0, len(hist) - policy.context + i)]
                            for i in range(policy.context)])
            queue = list(policy.predict(ctx, env))
        s = step(s, queue.pop(0))
        hist.append(s)
    return np.array(hist)


def drop_error_m(states: np.ndarray, env: np.ndarray) -> float | None:
    """How far from the bin's place the grippers opened after holding the box at its place
    (None: the box was never held there, or never let go)."""
    t = targets(env)
    held = ((np.linalg.norm(states[:, 14:16] - t[3][14:16], axis=1) < 0.05)
            & (states[:, 6] < 0.35) & (states[:, 18] > 0.7))
    if not held.any():
        return None
    k0 = int(np.flatnonzero(held)[0])
    opened = np.flatnonzero(states[k0:, 6] > 0.9)
    if not len(opened):
        return None
    return float(np.linalg.norm(states[k0 + opened[0], 14:16] - t[4][14:16]))
