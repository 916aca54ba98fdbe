"""Weighted A* on the 2D cost map, path checks on every cost-map update, event-driven replanning.

The search itself is pyastar2d's compiled A* (C++; a pure-Python A* is ~15-20x slower on a
400x400 grid, see bench/bench_planner.py). This module only maps the cost map onto the weights
pyastar2d expects, converts the result to metres, checks a path against a fresh cost map, and
decides *when* to plan again: whenever the current path is blocked or the goal changes -- never
on a fixed timer (the paper: "plan again if new obstacles block the current path").

Cost-map convention (shared with the mapping side): a float32 (H, W) array, row ``r`` / column
``c``; 0 is free floor, larger is more expensive (the inflation gradient near obstacles); a cell
with cost >= ``PlannerParams.lethal_cost`` (occupied or inside the robot's 0.3 m inflation) or NaN
(unknown) is an obstacle. Cell (r, c) has its centre at world
``x = origin_x + (c + 0.5) * resolution``, ``y = origin_y + (r + 0.5) * resolution``.

pyastar2d's cost model: moving into a cell costs that cell's weight (diagonal moves, if allowed,
cost the same as orthogonal ones), the heuristic is the L1 (4-connected) or L-inf (8-connected)
cell distance, and weights must be >= 1 for it to be admissible, inf for walls. Free cells get
weight 1, cells on the gradient ``1 + cost_scale * cost``. A heuristic weight eps > 1 (weighted
A*) is applied by dividing every weight by eps, which orders the queue exactly as
``g + eps * h`` does; the returned path then costs at most eps times the optimum.

Nothing here reads a clock: times are passed in (``now``), or an injected ``clock`` stamps the end
of a replan so a demo can measure the obstacle-to-new-path latency including the search time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
import numpy.typing as npt
import pyastar2d  # type: ignore[import-untyped]

from yor_host.config.nav_params import PlannerParams as PlannerParams

Cell = tuple[int, int]
FloatMap = npt.NDArray[np.float32]


@dataclass(frozen=True)
class GridGeometry:
    """Where the cost map lies in the world: the corner of cell (0, 0) and the cell size."""

    origin_x_m: float = 0.0
    origin_y_m: float = 0.0
    resolution_m: float = 0.05

    def cell_center(self, r: int, c: int) -> tuple[float, float]:
        return (self.origin_x_m + (c + 0.5) * self.resolution_m,
                self.origin_y_m + (r + 0.5) * self.resolution_m)

    def cell_of(self, x: float, y: float) -> Cell:
        return (math.floor((y - self.origin_y_m) / self.resolution_m),
                math.floor((x - self.origin_x_m) / self.resolution_m))


@dataclass(frozen=True, eq=False)
class Path:
    """A planned path: cells (N, 2) int (row, col) from start to goal, their centres (N, 2) in
    metres (x, y), and its cost in pyastar2d's model (sum of the weights of the cells entered)."""

    cells: npt.NDArray[np.int64]
    points_m: npt.NDArray[np.float64]
    cost: float

    def __len__(self) -> int:
        return int(self.cells.shape[0])

    def waypoints(self, spacing_m: float) -> npt.NDArray[np.float64]:
        """Points along the path about ``spacing_m`` apart (by arc length), first and last kept."""
        pts = self.points_m
        if len(pts) <= 2:
            return pts.copy()
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s = np.concatenate(([0.0], np.cumsum(seg)))
        keep = [0]
        next_s = spacing_m
        for i in range(1, len(pts) - 1):
            if s[i] >= next_s - 1e-9:
                keep.append(i)
                next_s = s[i] + spacing_m
        keep.append(len(pts) - 1)
        return pts[keep].copy()


def obstacle_mask(cost_map: FloatMap, lethal: float) -> npt.NDArray[np.bool_]:
    """Cells the planner must not enter: cost >= lethal, or unknown (NaN)."""
    with np.errstate(invalid="ignore"):
        return ~(cost_map < lethal)


def weights_for(cost_map: FloatMap, params: PlannerParams) -> FloatMap:
    """pyastar2d weights: 1 + cost_scale * cost (>= 1) on traversable cells, inf on obstacles."""
    if cost_map.ndim != 2:
        raise ValueError(f"cost map must be 2D, got shape {cost_map.shape}")
    blocked = obstacle_mask(cost_map, params.lethal_cost)
    free_cost = np.where(blocked, 0.0, np.maximum(cost_map, 0.0))
    w = (1.0 + params.cost_scale * free_cost).astype(np.float32)
    w[blocked] = np.inf
    return w


def _in_bounds(cell: Cell, shape: tuple[int, ...]) -> bool:
    return 0 <= cell[0] < shape[0] and 0 <= cell[1] < shape[1]


def plan(cost_map: FloatMap, start_rc: Cell, goal_rc: Cell, params: PlannerParams | None = None,
         geometry: GridGeometry | None = None) -> Path | None:
    """Weighted A* from ``start_rc`` to ``goal_rc`` (row, col). None if the goal is out of the map,
    an obstacle, or unreachable. The start cell itself may be an obstacle (the robot inside an
    inflated band must still be able to plan its way out); every other path cell is traversable."""
    p = params if params is not None else PlannerParams()
    g = geometry if geometry is not None else GridGeometry(resolution_m=p.resolution_m)
    if not _in_bounds(start_rc, cost_map.shape):
        raise ValueError(f"start {start_rc} lies outside the {cost_map.shape} map")
    if not _in_bounds(goal_rc, cost_map.shape):
        return None
    w = weights_for(cost_map, p)
    if not math.isfinite(float(w[goal_rc])):
        return None
    h, wd = w.shape
    start_idx = start_rc[0] * wd + start_rc[1]
    goal_idx = goal_rc[0] * wd + goal_rc[1]
    if start_rc == goal_rc:
        raw: npt.NDArray[np.int32] | None = np.array([start_rc], dtype=np.int32)
    else:
        # The binding behind pyastar2d.astar_path, called directly: the wrapper rejects weights < 1,
        # which the eps-scaling needs (see the module docstring). Same arguments otherwise.
        scaled = np.ascontiguousarray((w / np.float32(p.heuristic_weight)).ravel(), np.float32)
        raw = pyastar2d.astar.astar(scaled, h, wd, start_idx, goal_idx, p.allow_diagonal,
                                    int(pyastar2d.Heuristic.DEFAULT))
    if raw is None:
        return None
    cells = np.asarray(raw, dtype=np.int64).reshape(-1, 2)
    cost = float(w[cells[1:, 0], cells[1:, 1]].astype(np.float64).sum())
    pts = np.column_stack((g.origin_x_m + (cells[:, 1] + 0.5) * g.resolution_m,
                           g.origin_y_m + (cells[:, 0] + 0.5) * g.resolution_m))
    return Path(cells=cells, points_m=pts, cost=cost)


def path_blocked(path: Path, cost_map: FloatMap, lethal: float, from_index: int = 0) -> bool:
    """True if any path cell from ``from_index`` on is now an obstacle (or off the map). Cheap
    (one gather over the path), meant to run on every cost-map update."""
    cells = path.cells[from_index:]
    if cells.shape[0] == 0:
        return False
    rows, cols = cells[:, 0], cells[:, 1]
    h, w = cost_map.shape
    if rows.min() < 0 or cols.min() < 0 or rows.max() >= h or cols.max() >= w:
        return True
    vals = cost_map[rows, cols]
    with np.errstate(invalid="ignore"):
        return bool(np.any(~(vals < lethal)))


class Reason(Enum):
    """Why `Replanner.update` did (or did not) plan."""

    KEPT = "kept"  # the current path is still valid; no search ran
    INITIAL = "initial"  # first goal
    GOAL_CHANGED = "goal_changed"
    BLOCKED = "blocked"  # an obstacle landed on the remaining path
    NO_PATH = "no_path"  # planning was needed but found nothing; retried on every update


@dataclass(frozen=True)
class ReplanEvent:
    """One blocked-path recovery: when the block was first seen in the cost map, when the new
    collision-free path was ready, and the latency between the two (s)."""

    blocked_at: float
    path_at: float

    @property
    def latency_s(self) -> float:
        return self.path_at - self.blocked_at


@dataclass
class Replanner:
    """Holds the current path and re-plans only when it is blocked or the goal changed.

    Call `update` on every cost-map update. ``pose`` and ``goal`` are world (x, y, ...) in metres
    (extra entries such as yaw are ignored); a goal "changes" when it falls in another cell.
    ``clock`` (optional) stamps the end of a replan; without it the update's ``now`` is used."""

    params: PlannerParams = field(default_factory=PlannerParams)
    geometry: GridGeometry = field(default_factory=GridGeometry)
    clock: Callable[[], float] | None = None
    path: Path | None = None
    events: list[ReplanEvent] = field(default_factory=list)
    plans: int = 0  # searches run, for tests and telemetry
    _goal_cell: Cell | None = None
    _progress: int = 0  # index of the path cell nearest the robot (only moves forward)
    _blocked_since: float | None = None

    def _nearest_index(self, path: Path, cell: Cell) -> int:
        rest = path.cells[self._progress:]
        d = np.abs(rest[:, 0] - cell[0]) + np.abs(rest[:, 1] - cell[1])
        return self._progress + int(np.argmin(d))

    def update(self, cost_map: FloatMap, pose: tuple[float, ...], goal: tuple[float, ...],
               now: float) -> tuple[Path | None, bool, Reason]:
        """Returns (path, replanned, reason): ``replanned`` is True when a search ran this call."""
        robot = self.geometry.cell_of(pose[0], pose[1])
        goal_cell = self.geometry.cell_of(goal[0], goal[1])
        lethal = self.params.lethal_cost
        if self._goal_cell is None:
            reason = Reason.INITIAL
        elif goal_cell != self._goal_cell:
            reason = Reason.GOAL_CHANGED
        elif self.path is None:
            reason = Reason.NO_PATH
        else:
            self._progress = self._nearest_index(self.path, robot)
            # The robot's own cell is exempt: it is inflated whenever something comes close.
            if not path_blocked(self.path, cost_map, lethal, from_index=self._progress + 1):
                return self.path, False, Reason.KEPT
            reason = Reason.BLOCKED
            if self._blocked_since is None:
                self._blocked_since = now
        if reason in (Reason.INITIAL, Reason.GOAL_CHANGED):
            self._blocked_since = None
        self._goal_cell = goal_cell
        start = (min(max(robot[0], 0), cost_map.shape[0] - 1),
                 min(max(robot[1], 0), cost_map.shape[1] - 1))
        new = plan(cost_map, start, goal_cell, self.params, self.geometry)
        self.plans += 1
        self.path = new
        self._progress = 0
        if new is None:
            return None, True, Reason.NO_PATH
        if self._blocked_since is not None:
            done = self.clock() if self.clock is not None else now
            self.events.append(ReplanEvent(blocked_at=self._blocked_since, path_at=done))
            self._blocked_since = None
        return new, True, reason
