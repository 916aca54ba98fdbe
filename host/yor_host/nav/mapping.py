"""Mapping: a world-frame voxel map, floor estimation, a 2D occupancy grid and an inflated cost map.

Frames and units: the world frame is REP-103 (z up), metres. Point clouds arrive in the camera
frame as N x 3 arrays and are moved into the world by the SLAM pose ``T_world_camera`` (4 x 4,
p_world = R p_cam + t). Nothing here reads a clock: callers pass timestamps in seconds.

Pipeline (the paper's "SLAM and navigation details"):
  1. ``VoxelMap.integrate``: gate on pose quality and rate, transform, drop non-finite points,
     voxelize (0.02 m), radius outlier rejection on the voxelized frame (0.12 m, 3 neighbours),
     merge into the map.
  2. ``FloorEstimator``: 5th percentile of heights, mean within a 0.1 m band above it, EMA.
  3. ``occupancy_grid``: project voxels onto 0.05 m cells; points within the grid's own 0.25 m
     floor band are floor (free), points above it (up to a ceiling) are obstacles.
  4. ``cost_map``: lethal within the robot inflation radius (0.3 m) of an obstacle cell, then an
     exponential decay like Nav2's inflation layer.
  5. ``local_cost_map``: the live cloud (world frame) down-sampled, cut at the camera's range,
     projected onto the global map's grid (observed cells only) and inflated; ``CostMapFuser``
     blends it into a live layer at 10 Hz -- lethal cells at once, the rest by linear
     interpolation -- and the planner gets max(global, live).

Parameters: ``MappingParams`` and ``LocalMapParams`` (defined in
``yor_host.config.nav_params``, set in robot.toml's ``[nav.mapping]`` / ``[nav.local_map]``).

Grid convention: ``grid[iy, ix]``; cell (ix, iy) covers world x in
[origin_x + ix * res, origin_x + (ix + 1) * res) and likewise for y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage  # type: ignore[import-untyped]
from scipy.spatial import cKDTree  # type: ignore[import-untyped]

from yor_host.config.nav_params import LETHAL_COST as LETHAL_COST
from yor_host.config.nav_params import LocalMapParams as LocalMapParams
from yor_host.config.nav_params import MappingError as MappingError
from yor_host.config.nav_params import MappingParams as MappingParams

FloatArray = npt.NDArray[np.float64]
KeyArray = npt.NDArray[np.int64]

# Occupancy grid cell values.
UNKNOWN: int = 0  # never observed (the cost map treats it as traversable; the planner may not)
FREE: int = 1  # floor observed in this cell, no obstacle
OCCUPIED: int = 2  # at least one obstacle voxel projects here

# Voxel keys are packed into one int64: 21 bits per axis, biased to be non-negative.
_KEY_BITS = 21
_KEY_BIAS = 1 << (_KEY_BITS - 1)
_KEY_MASK = (1 << _KEY_BITS) - 1


# ---------------------------------------------------------------------------------------------
# Voxel map


def _as_points(points: npt.ArrayLike) -> FloatArray:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise MappingError(f"points must be N x 3, got shape {arr.shape}")
    return arr


def transform_points(points: npt.ArrayLike, pose: npt.ArrayLike) -> FloatArray:
    """p_world = R p + t for each row of `points` (N x 3) under a 4 x 4 homogeneous `pose`."""
    pts = _as_points(points)
    t = np.asarray(pose, dtype=np.float64)
    if t.shape != (4, 4):
        raise MappingError(f"pose must be 4 x 4, got shape {t.shape}")
    out: FloatArray = pts @ t[:3, :3].T + t[:3, 3]
    return out


def pose_is_rigid(pose: npt.ArrayLike, tol: float = 1e-3) -> bool:
    """True if `pose` is a finite 4 x 4 rigid transform (orthonormal R, det +1, row 3 = 0 0 0 1)."""
    t = np.asarray(pose, dtype=np.float64)
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        return False
    r = t[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=tol):
        return False
    if abs(float(np.linalg.det(r)) - 1.0) > tol:
        return False
    return bool(np.allclose(t[3], (0.0, 0.0, 0.0, 1.0), atol=tol))


def voxel_indices(points: FloatArray, voxel_size: float) -> npt.NDArray[np.int64]:
    """Integer voxel index (N x 3) of each point: floor(p / voxel_size)."""
    return np.floor(points / voxel_size).astype(np.int64)


def pack_keys(idx: npt.NDArray[np.int64]) -> KeyArray:
    """Pack N x 3 voxel indices (each within +-2^20) into one int64 key per row."""
    if idx.size and (idx.min() < -_KEY_BIAS or idx.max() >= _KEY_BIAS):
        raise MappingError("voxel index outside the packable range (+-2^20 voxels per axis)")
    b = idx + _KEY_BIAS
    out: KeyArray = (b[:, 0] << (2 * _KEY_BITS)) | (b[:, 1] << _KEY_BITS) | b[:, 2]
    return out


def unpack_keys(keys: KeyArray) -> npt.NDArray[np.int64]:
    """Inverse of `pack_keys`: N x 3 voxel indices."""
    x = (keys >> (2 * _KEY_BITS)) & _KEY_MASK
    y = (keys >> _KEY_BITS) & _KEY_MASK
    z = keys & _KEY_MASK
    return np.stack((x, y, z), axis=1) - _KEY_BIAS


def unique_sorted(keys: KeyArray) -> KeyArray:
    """Sorted unique keys (same result as np.unique, several times faster on int64 here)."""
    if keys.size == 0:
        return keys.copy()
    s = np.sort(keys)
    keep = np.empty(s.size, dtype=np.bool_)
    keep[0] = True
    np.not_equal(s[1:], s[:-1], out=keep[1:])
    out: KeyArray = s[keep]
    return out


def voxelize(points: FloatArray, voxel_size: float) -> FloatArray:
    """One point per occupied voxel, at the voxel centre (sorted by packed key)."""
    pts = _as_points(points)
    if len(pts) == 0:
        return np.empty((0, 3), dtype=np.float64)
    keys = unique_sorted(pack_keys(voxel_indices(pts, voxel_size)))
    centres: FloatArray = (unpack_keys(keys).astype(np.float64) + 0.5) * voxel_size
    return centres


def radius_outlier_mask(
    points: FloatArray, radius: float, min_neighbors: int
) -> npt.NDArray[np.bool_]:
    """True for points with at least `min_neighbors` other points within `radius` (inclusive).

    Uses a k-nearest query bounded by `radius` (k = min_neighbors + 1, the point itself included),
    which is much cheaper than counting every neighbour of a dense surface.
    """
    pts = _as_points(points)
    n = len(pts)
    if min_neighbors == 0:
        return np.ones(n, dtype=np.bool_)
    if n <= min_neighbors:
        return np.zeros(n, dtype=np.bool_)
    tree = cKDTree(pts)
    k = min_neighbors + 1
    # A hair of slack so that neighbours exactly at `radius` (lattice spacing) count.
    dist, _ = tree.query(pts, k=k, distance_upper_bound=radius * (1.0 + 1e-9))
    kth = np.asarray(dist, dtype=np.float64)[:, k - 1]
    mask: npt.NDArray[np.bool_] = np.isfinite(kth)
    return mask


def radius_outlier_mask_subset(
    points: FloatArray, subset: npt.NDArray[np.bool_], radius: float, min_neighbors: int
) -> npt.NDArray[np.bool_]:
    """`radius_outlier_mask` for points[subset] only, neighbours counted among all points."""
    pts = _as_points(points)
    query = pts[subset]
    if min_neighbors == 0:
        return np.ones(len(query), dtype=np.bool_)
    if len(pts) <= min_neighbors:
        return np.zeros(len(query), dtype=np.bool_)
    tree = cKDTree(pts, balanced_tree=False, compact_nodes=False)  # 3x faster to build
    k = min_neighbors + 1
    dist, _ = tree.query(query, k=k, distance_upper_bound=radius * (1.0 + 1e-9))
    mask: npt.NDArray[np.bool_] = np.isfinite(np.asarray(dist, dtype=np.float64)[:, k - 1])
    return mask


def _coarse_inliers(vidx: npt.NDArray[np.int64], params: MappingParams) -> npt.NDArray[np.bool_]:
    """Voxels certainly passing the radius test: they share a coarse cube with >= n others.

    Two voxel centres inside one coarse cube of side c voxels are within c * voxel_size * sqrt(3)
    of each other; with that <= outlier_radius, a cube holding at least min_neighbors + 1 voxels
    makes every one of them an inlier. On dense surfaces this settles most voxels without the
    KD-tree query; the rest are checked exactly. Sound, not complete: never keeps an outlier.
    """
    n = len(vidx)
    side = math.floor(params.outlier_radius / (params.voxel_size * math.sqrt(3.0)) + 1e-9)
    if side < 1 or n == 0:
        return np.zeros(n, dtype=np.bool_)
    coarse = pack_keys(np.floor_divide(vidx, side))
    order = np.argsort(coarse, kind="stable")
    s = coarse[order]
    starts = np.flatnonzero(np.concatenate(([True], s[1:] != s[:-1])))
    counts = np.diff(np.append(starts, n))
    per_sorted = np.repeat(counts, counts)
    keep = np.empty(n, dtype=np.bool_)
    keep[order] = per_sorted >= params.outlier_min_neighbors + 1
    return keep


@dataclass(frozen=True, slots=True)
class IntegrateResult:
    """What one `VoxelMap.integrate` call did."""

    accepted: bool
    reason: str  # "ok", "pose_quality", "pose_invalid", "rate"
    frame_voxels: int = 0  # voxels of this frame after outlier rejection
    new_voxels: int = 0  # of which not already in the map


class VoxelMap:
    """A world-frame set of occupied voxels fused from camera-frame point clouds.

    Voxels are stored as a sorted array of packed int64 keys; merging a frame costs a
    searchsorted over the map plus one insertion copy. Voxels are only ever added: moving
    obstacles are the live local cost map's job.
    """

    def __init__(self, params: MappingParams | None = None) -> None:
        self.params = params if params is not None else MappingParams()
        self._keys: KeyArray = np.empty(0, dtype=np.int64)
        self._last_stamp: float | None = None
        self.rejected_updates = 0

    def __len__(self) -> int:
        return int(self._keys.size)

    def clear(self) -> None:
        self._keys = np.empty(0, dtype=np.int64)
        self._last_stamp = None

    def integrate(
        self,
        points_camera: npt.ArrayLike,
        pose_world_camera: npt.ArrayLike,
        pose_ok: bool,
        stamp: float | None = None,
    ) -> IntegrateResult:
        """Fuse one camera-frame cloud seen from `pose_world_camera`.

        A frame is refused, and the map left untouched, if `pose_ok` is false (SLAM reports
        degraded tracking), if the pose is not a finite rigid transform, or if `stamp` [s] is
        less than 1 / update_rate_hz after the last accepted frame's stamp.
        """
        pts = _as_points(points_camera)
        if not pose_ok:
            self.rejected_updates += 1
            return IntegrateResult(False, "pose_quality")
        if not pose_is_rigid(pose_world_camera):
            self.rejected_updates += 1
            return IntegrateResult(False, "pose_invalid")
        if stamp is not None and self._last_stamp is not None:
            # Small tolerance so a camera at exactly 5 Hz is not dropped to 2.5 Hz by jitter.
            if stamp - self._last_stamp < 0.9 / self.params.update_rate_hz:
                return IntegrateResult(False, "rate")
        if stamp is not None:
            self._last_stamp = stamp
        world = transform_points(pts[np.all(np.isfinite(pts), axis=1)], pose_world_camera)
        frame_keys = self._frame_keys(world)
        new_voxels = self._merge(frame_keys)
        return IntegrateResult(True, "ok", int(frame_keys.size), new_voxels)

    def _frame_keys(self, world: FloatArray) -> KeyArray:
        p = self.params
        if len(world) == 0:
            return np.empty(0, dtype=np.int64)
        idx = voxel_indices(world, p.voxel_size)
        keys = unique_sorted(pack_keys(idx))
        vidx = unpack_keys(keys)
        centres = (vidx.astype(np.float64) + 0.5) * p.voxel_size
        keep = _coarse_inliers(vidx, p)
        rest = ~keep
        if np.any(rest):
            keep[rest] = radius_outlier_mask_subset(
                centres, rest, p.outlier_radius, p.outlier_min_neighbors
            )
        out: KeyArray = keys[keep]
        return out

    def _merge(self, frame_keys: KeyArray) -> int:
        if frame_keys.size == 0:
            return 0
        if self._keys.size == 0:
            self._keys = frame_keys.copy()
            return int(frame_keys.size)
        pos = np.searchsorted(self._keys, frame_keys)
        clipped = np.minimum(pos, self._keys.size - 1)
        fresh = self._keys[clipped] != frame_keys
        if np.any(fresh):
            self._keys = np.insert(self._keys, pos[fresh], frame_keys[fresh])
        return int(np.count_nonzero(fresh))

    def voxel_centers(self) -> FloatArray:
        """World-frame centres of all voxels in the map (M x 3)."""
        out: FloatArray = (
            unpack_keys(self._keys).astype(np.float64) + 0.5
        ) * self.params.voxel_size
        return out


# ---------------------------------------------------------------------------------------------
# Floor


def floor_height(z: npt.ArrayLike, params: MappingParams) -> float | None:
    """One frame's floor height: mean of heights within floor_band above their 5th percentile."""
    h = np.asarray(z, dtype=np.float64).ravel()
    h = h[np.isfinite(h)]
    if h.size == 0:
        return None
    p = float(np.percentile(h, params.floor_percentile))
    band = h[(h >= p) & (h <= p + params.floor_band)]
    return float(band.mean()) if band.size else p


class FloorEstimator:
    """Floor height [m, world z] smoothed over frames by the EMA in `MappingParams`."""

    def __init__(self, params: MappingParams | None = None) -> None:
        self.params = params if params is not None else MappingParams()
        self.estimate: float | None = None

    def update(self, z: npt.ArrayLike) -> float | None:
        """Feed one frame's heights (or an N x 3 cloud's third column); returns the estimate."""
        raw = floor_height(z, self.params)
        if raw is None:
            return self.estimate
        if self.estimate is None:
            self.estimate = raw
        else:
            a = self.params.floor_ema_alpha
            self.estimate = (1.0 - a) * raw + a * self.estimate
        return self.estimate


# ---------------------------------------------------------------------------------------------
# Occupancy grid and cost map


def _height_classes(
    pts: FloatArray, floor_z: float, p: MappingParams
) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """(floor, obstacle) masks of finite world points by their height above `floor_z`."""
    h = pts[:, 2] - floor_z
    floor_mask = np.abs(h) < p.grid_floor_band
    obst_mask = (h >= p.grid_floor_band) & (h <= p.grid_max_height)
    return floor_mask, obst_mask


def _mark(
    grid: npt.NDArray[np.uint8],
    cells: npt.NDArray[np.int64],
    floor_mask: npt.NDArray[np.bool_],
    obst_mask: npt.NDArray[np.bool_],
) -> None:
    """Floor cells FREE, then obstacle cells OCCUPIED (an obstacle wins over floor)."""
    fc = cells[floor_mask]
    grid[fc[:, 1], fc[:, 0]] = FREE
    oc = cells[obst_mask]
    grid[oc[:, 1], oc[:, 0]] = OCCUPIED


def occupancy_grid(
    points: npt.ArrayLike,
    floor_z: float,
    params: MappingParams | None = None,
    padding: float | None = None,
) -> tuple[npt.NDArray[np.uint8], tuple[float, float], float]:
    """Project world points onto a 2D grid: (grid uint8 [iy, ix], origin_xy [m], resolution [m]).

    Heights h = z - floor_z: |h| < grid_floor_band is floor (FREE), grid_floor_band <= h <=
    grid_max_height is an obstacle (OCCUPIED, wins over FREE), anything else is ignored. The grid
    covers the points' xy extent plus `padding` (default cost_decay_radius) on every side, so the
    inflation of a border obstacle fits; its origin is snapped to multiples of the cell size.
    """
    p = params if params is not None else MappingParams()
    pts = _as_points(points)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    res = p.grid_cell_size
    pad = p.cost_decay_radius if padding is None else padding
    if len(pts) == 0:
        return np.zeros((0, 0), dtype=np.uint8), (0.0, 0.0), res
    floor_mask, obst_mask = _height_classes(pts, floor_z, p)
    lo = np.floor((pts[:, :2].min(axis=0) - pad) / res).astype(np.int64)
    hi = np.floor((pts[:, :2].max(axis=0) + pad) / res).astype(np.int64)
    nx, ny = (hi - lo + 1).tolist()
    grid = np.full((ny, nx), UNKNOWN, dtype=np.uint8)
    cells = np.floor(pts[:, :2] / res).astype(np.int64) - lo
    _mark(grid, cells, floor_mask, obst_mask)
    origin = (float(lo[0]) * res, float(lo[1]) * res)
    return grid, origin, res


def cost_map(
    occupancy: npt.NDArray[np.uint8], params: MappingParams | None = None
) -> npt.NDArray[np.float32]:
    """Cost per cell in [0, LETHAL_COST] (float32) from the distance d to the nearest OCCUPIED cell.

    d <= inflation_radius: LETHAL_COST (the robot's footprint would touch the obstacle);
    inflation_radius < d <= cost_decay_radius: cost_decay_peak * exp(-k (d - inflation_radius));
    beyond: 0. Distances are cell-centre to cell-centre (Euclidean distance transform), computed
    only on the obstacles' bounding box grown by the decay radius (every cell outside it costs 0;
    the result is the same as over the whole grid, and a live map's few obstacles cost little).
    """
    p = params if params is not None else MappingParams()
    occ = np.asarray(occupancy)
    if occ.ndim != 2:
        raise MappingError(f"occupancy must be 2D, got shape {occ.shape}")
    costs = np.zeros(occ.shape, dtype=np.float32)
    obstacle = occ == OCCUPIED
    if occ.size == 0:
        return costs
    rows = np.flatnonzero(obstacle.any(axis=1))
    if rows.size == 0:
        return costs
    cols = np.flatnonzero(obstacle.any(axis=0))
    res = p.grid_cell_size
    # A cell outside the window is >= pad + 1 cells from every obstacle: > cost_decay_radius.
    pad = math.ceil(p.cost_decay_radius / res)
    r0, r1 = max(int(rows[0]) - pad, 0), min(int(rows[-1]) + pad + 1, occ.shape[0])
    c0, c1 = max(int(cols[0]) - pad, 0), min(int(cols[-1]) + pad + 1, occ.shape[1])
    window = obstacle[r0:r1, c0:c1]
    dist = np.asarray(ndimage.distance_transform_edt(~window), dtype=np.float64) * res
    eps = 1e-9
    lethal = dist <= p.inflation_radius + eps
    decay = (~lethal) & (dist <= p.cost_decay_radius + eps)
    out = costs[r0:r1, c0:c1]
    out[lethal] = LETHAL_COST
    out[decay] = (
        p.cost_decay_peak * np.exp(-p.cost_scaling_factor * (dist[decay] - p.inflation_radius))
    ).astype(np.float32)
    return costs


# ---------------------------------------------------------------------------------------------
# Live local cost map, fused with the global one at 10 Hz


def downsample_cloud(
    points_world: npt.ArrayLike,
    sensor_xyz: npt.ArrayLike,
    local: LocalMapParams | None = None,
) -> FloatArray:
    """The live cloud as used for the local map: finite points within max_range_m of the camera
    (`sensor_xyz`, world frame [m]), one point kept per voxel_size_m voxel (the first one seen;
    real points rather than voxel centres, so heights are not quantized near the floor band)."""
    lp = local if local is not None else LocalMapParams()
    pts = _as_points(points_world)
    sensor = np.asarray(sensor_xyz, dtype=np.float64)
    if sensor.shape != (3,) or not np.all(np.isfinite(sensor)):
        raise MappingError(f"sensor_xyz must be 3 finite numbers, got {sensor!r}")
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    d2 = np.einsum("ij,ij->i", pts - sensor, pts - sensor)
    pts = pts[d2 <= lp.max_range_m * lp.max_range_m]
    if len(pts) == 0:
        return np.empty((0, 3), dtype=np.float64)
    keys = pack_keys(voxel_indices(pts, lp.voxel_size_m))
    _, first = np.unique(keys, return_index=True)
    out: FloatArray = pts[np.sort(first)]
    return out


def _check_grid_shape(shape: tuple[int, ...], name: str = "shape") -> tuple[int, int]:
    if len(shape) != 2 or shape[0] < 0 or shape[1] < 0:
        raise MappingError(f"{name} must be (rows, cols) >= 0, got {shape!r}")
    return int(shape[0]), int(shape[1])


def project_local(
    points_world: npt.ArrayLike,
    floor_z: float,
    shape: tuple[int, int],
    origin_xy: tuple[float, float],
    params: MappingParams | None = None,
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.bool_]]:
    """Project a world-frame live cloud onto a fixed grid (the global cost map's `shape`, corner
    `origin_xy` [m] and grid_cell_size): (occupancy uint8, observed bool), both (rows, cols).

    Heights are classified as in `occupancy_grid`. A cell is *observed* when at least one live
    point falls in it as floor or obstacle; every other cell (outside the camera's view or range,
    occluded, or off the grid) is UNKNOWN and unobserved. Points off the grid are dropped."""
    p = params if params is not None else MappingParams()
    ny, nx = _check_grid_shape(tuple(shape))
    pts = _as_points(points_world)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not (math.isfinite(floor_z) and all(math.isfinite(v) for v in origin_xy)):
        raise MappingError(f"floor_z {floor_z!r} and origin_xy {origin_xy!r} must be finite")
    grid = np.full((ny, nx), UNKNOWN, dtype=np.uint8)
    if len(pts):
        floor_mask, obst_mask = _height_classes(pts, floor_z, p)
        res = p.grid_cell_size
        cells = np.floor((pts[:, :2] - np.asarray(origin_xy)) / res).astype(np.int64)
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < nx) & (cells[:, 1] >= 0) & (cells[:, 1] < ny)
        _mark(grid, cells[inside], floor_mask[inside], obst_mask[inside])
    return grid, grid != UNKNOWN


@dataclass(frozen=True, slots=True)
class LocalCostMap:
    """One live frame on the global grid: inflated cost (float32 in [0, LETHAL_COST]), the cells
    the camera observed (bool) and the occupancy they came from (uint8), all (rows, cols)."""

    cost: npt.NDArray[np.float32]
    observed: npt.NDArray[np.bool_]
    occupancy: npt.NDArray[np.uint8]


def local_cost_map(
    points_world: npt.ArrayLike,
    sensor_xyz: npt.ArrayLike,
    floor_z: float,
    shape: tuple[int, int],
    origin_xy: tuple[float, float],
    params: MappingParams | None = None,
    local: LocalMapParams | None = None,
) -> LocalCostMap:
    """Down-sample the world-frame live cloud (`downsample_cloud`), project it onto the global
    grid (`project_local`) and inflate it (`cost_map`): the local cost map of one frame."""
    cloud = downsample_cloud(points_world, sensor_xyz, local)
    occ, observed = project_local(cloud, floor_z, shape, origin_xy, params)
    return LocalCostMap(cost_map(occ, params), observed, occ)


class CostMapFuser:
    """The planner's cost map: the static global map (from the voxel map) and a live layer from
    the local maps, fused at LocalMapParams.rate_hz (the paper: 10 Hz, "linearly interpolating
    the cells").

    Per accepted update, with w = blend_weight:
      * observed cells: live <- (1 - w) * live + w * local (obstacles fade out over a few updates
        once they are gone);
      * cells the local map marks lethal: live <- LETHAL_COST at once (safety bias: an obstacle
        blocks within one update, whether or not `observed_mask` includes its inflation);
      * every other cell keeps its live value;
      * fused = max(global, live), so the live layer only ever adds cost to the static map.
    Updates closer than 0.9 / rate_hz to the last accepted one are refused (like
    `VoxelMap.integrate`), leaving everything unchanged. All maps are float32 (rows, cols) in
    [0, LETHAL_COST]; the grid geometry is the global map's (`origin_xy`, grid_cell_size).
    Not thread-safe; one owner calls it.
    """

    def __init__(
        self,
        global_cost: npt.ArrayLike,
        origin_xy: tuple[float, float],
        local: LocalMapParams | None = None,
        params: MappingParams | None = None,
    ) -> None:
        self.local_params = local if local is not None else LocalMapParams()
        self.params = params if params is not None else MappingParams()
        self._global = self._check_global(global_cost)
        self._origin = self._check_origin(origin_xy)
        self._live: npt.NDArray[np.float32] = np.zeros(self._global.shape, dtype=np.float32)
        self._fused = self._fuse()
        self._last_stamp: float | None = None
        self.accepted_updates = 0
        self.rejected_updates = 0
        self.last_accepted = False

    # -- views ---------------------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self._global.shape[0]), int(self._global.shape[1]))

    @property
    def origin_xy(self) -> tuple[float, float]:
        return self._origin

    @property
    def global_cost(self) -> npt.NDArray[np.float32]:
        """The static layer (read-only view)."""
        v = self._global.view()
        v.flags.writeable = False
        return v

    @property
    def live(self) -> npt.NDArray[np.float32]:
        """The live layer (read-only view)."""
        v = self._live.view()
        v.flags.writeable = False
        return v

    @property
    def fused(self) -> npt.NDArray[np.float32]:
        """max(global, live) as of the last change (read-only; a new array after each change)."""
        return self._fused

    @property
    def last_stamp(self) -> float | None:
        """Stamp [s] of the last accepted update."""
        return self._last_stamp

    # -- inputs --------------------------------------------------------------------------------

    @staticmethod
    def _check_global(global_cost: npt.ArrayLike) -> npt.NDArray[np.float32]:
        g = np.array(global_cost, dtype=np.float32)
        if g.ndim != 2:
            raise MappingError(f"global_cost must be 2D, got shape {g.shape}")
        if not np.all(np.isfinite(g)):
            raise MappingError("global_cost must be finite")
        out: npt.NDArray[np.float32] = np.clip(g, 0.0, LETHAL_COST, out=g)
        return out

    @staticmethod
    def _check_origin(origin_xy: tuple[float, float]) -> tuple[float, float]:
        if len(origin_xy) != 2 or not all(math.isfinite(v) for v in origin_xy):
            raise MappingError(f"origin_xy must be two finite numbers, got {origin_xy!r}")
        return (float(origin_xy[0]), float(origin_xy[1]))

    def _fuse(self) -> npt.NDArray[np.float32]:
        fused: npt.NDArray[np.float32] = np.maximum(self._global, self._live)
        fused.flags.writeable = False
        return fused

    def set_global(self, global_cost: npt.ArrayLike, origin_xy: tuple[float, float]) -> None:
        """Replace the static layer (the voxel map's cost map, rebuilt as the map grows). The live
        layer is carried over cell by cell where the grids overlap (origins on the same lattice),
        and starts empty elsewhere; off-lattice it is cleared."""
        g = self._check_global(global_cost)
        origin = self._check_origin(origin_xy)
        res = self.params.grid_cell_size
        if g.shape != self._global.shape or origin != self._origin:
            live: npt.NDArray[np.float32] = np.zeros(g.shape, dtype=np.float32)
            fc = (self._origin[0] - origin[0]) / res
            fr = (self._origin[1] - origin[1]) / res
            dc, dr = round(fc), round(fr)
            if abs(fc - dc) < 1e-6 and abs(fr - dr) < 1e-6:
                h, w = int(self._live.shape[0]), int(self._live.shape[1])
                r0, r1 = max(0, dr), min(g.shape[0], h + dr)
                c0, c1 = max(0, dc), min(g.shape[1], w + dc)
                if r0 < r1 and c0 < c1:
                    live[r0:r1, c0:c1] = self._live[r0 - dr:r1 - dr, c0 - dc:c1 - dc]
            self._live = live
        self._global = g
        self._origin = origin
        self._fused = self._fuse()

    def clear_live(self) -> None:
        """Forget the live layer (e.g. after relocalization): fused = global."""
        self._live = np.zeros(self._global.shape, dtype=np.float32)
        self._fused = self._fuse()

    def due(self, stamp: float) -> bool:
        """True if an update stamped `stamp` [s] would pass the rate gate."""
        if self._last_stamp is None:
            return True
        return stamp - self._last_stamp >= 0.9 / self.local_params.rate_hz

    def update(
        self,
        local_cost: npt.ArrayLike,
        observed_mask: npt.ArrayLike,
        stamp: float,
    ) -> npt.NDArray[np.float32]:
        """Fuse one local cost map (`local_cost_map(...).cost` and `.observed`); returns the fused
        map. A refused update (rate) returns the current fused map and sets `last_accepted`
        False. Raises MappingError naming the argument for a wrong shape or non-finite input."""
        if not math.isfinite(stamp):
            raise MappingError(f"stamp must be finite, got {stamp!r}")
        local = np.asarray(local_cost, dtype=np.float32)
        if local.shape != self._global.shape:
            raise MappingError(f"local_cost has shape {local.shape}, expected "
                               f"{self._global.shape} (the global cost map's)")
        mask = np.asarray(observed_mask)
        if mask.shape != self._global.shape:
            raise MappingError(f"observed_mask has shape {mask.shape}, expected "
                               f"{self._global.shape} (the global cost map's)")
        if mask.dtype != np.bool_:
            raise MappingError(f"observed_mask must be boolean, got dtype {mask.dtype}")
        if not np.all(np.isfinite(local)):
            raise MappingError("local_cost must be finite")
        if not self.due(stamp):
            self.rejected_updates += 1
            self.last_accepted = False
            return self._fused
        local = np.clip(local, 0.0, LETHAL_COST)
        w = np.float32(self.local_params.blend_weight)
        blended = self._live + w * (local - self._live)
        live = np.where(mask, blended, self._live)
        live[local >= LETHAL_COST] = LETHAL_COST
        self._live = np.clip(live, 0.0, LETHAL_COST, out=live).astype(np.float32, copy=False)
        self._fused = self._fuse()
        self._last_stamp = float(stamp)
        self.accepted_updates += 1
        self.last_accepted = True
        return self._fused

    def update_from_cloud(
        self,
        points_world: npt.ArrayLike,
        sensor_xyz: npt.ArrayLike,
        floor_z: float,
        stamp: float,
    ) -> npt.NDArray[np.float32]:
        """`local_cost_map` of a world-frame live cloud on this grid, then `update`; the
        projection is skipped when the rate gate would refuse the update anyway."""
        if not math.isfinite(stamp):
            raise MappingError(f"stamp must be finite, got {stamp!r}")
        if not self.due(stamp):
            self.rejected_updates += 1
            self.last_accepted = False
            return self._fused
        lm = local_cost_map(points_world, sensor_xyz, floor_z, self.shape, self._origin,
                            self.params, self.local_params)
        return self.update(lm.cost, lm.observed, stamp)
