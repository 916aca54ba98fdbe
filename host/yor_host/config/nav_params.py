"""The navigation's parameters: one frozen dataclass per module, defaults with their sources.

These are the single definition of every navigation default. ``config/robot.toml``'s ``[nav]``
table states the same values (``tests/nav/test_config_nav.py`` proves the shipped file equals
these defaults); a robot's own configuration file may then tune them, and ``yor_host.config``
builds these classes from it. The modules re-export their own class (``mapping.MappingParams``,
``planner.PlannerParams``, ``tracker.TrackerParams``, ``fusion.FusionParams``,
``mapping.LocalMapParams``).

Pure Python on purpose (no numpy, scipy or filterpy): the configuration loader imports this
module, and every ``yor`` command loads the configuration.

Sources: "paper" = the YOR paper (navigation section and the appendix table "SLAM and navigation
details"); "ours" = a project choice, with the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from yor_host.core.errors import RefusedError

LETHAL_COST: float = 1.0  # cost-map value within the robot inflation radius of an obstacle


class MappingError(RefusedError):
    """Malformed mapping input (wrong shape, non-finite value or parameter)."""


class TrackerError(RefusedError):
    """Bad tracker input or parameters."""


class NavigatorError(RefusedError):
    """Bad navigator input (non-finite goal or time, bad parameters)."""


class PlannerError(RefusedError):
    """Bad planner parameters."""


class FusionError(RefusedError):
    """Bad pose-fusion input or parameters; `field` names the offending one."""

    def __init__(self, message: str, field: str | None = None) -> None:
        self.field = field
        super().__init__(message)


def _finite_positive(cls: str, values: dict[str, float], exc: type[ValueError]) -> None:
    for name, value in values.items():
        if not (math.isfinite(value) and value > 0.0):
            raise exc(f"{cls}.{name} must be finite and > 0, got {value!r}")


def _finite_nonneg(cls: str, values: dict[str, float], exc: type[ValueError]) -> None:
    for name, value in values.items():
        if not (math.isfinite(value) and value >= 0.0):
            raise exc(f"{cls}.{name} must be finite and >= 0, got {value!r}")


# -- mapping -----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class MappingParams:
    """Voxel map, floor, occupancy grid and cost map (robot.toml ``[nav.mapping]``). SI units:
    lengths in m (the file's keys add the suffix: ``voxel_size_m`` ...), rates in Hz."""

    # Paper appendix table, Mapping Params: "Global map voxel size 0.02 m".
    voxel_size: float = 0.02
    # Paper appendix table, Mapping Params: "Outlier rejection radius 0.12 m".
    outlier_radius: float = 0.12
    # Paper appendix table, Mapping Params: "Outlier rejection neighbors 3" (not counting itself).
    outlier_min_neighbors: int = 3
    # Paper sec. navigation: "voxel filtering and outlier rejection at 5 Hz".
    update_rate_hz: float = 5.0
    # Paper appendix "Floor Filtering": "5th percentile of the vertical point-cloud coordinates".
    floor_percentile: float = 5.0
    # Paper appendix table, Mapping Params: "Floor band 0.1 m" (band above the percentile averaged).
    floor_band: float = 0.1
    # Paper appendix "Floor Filtering": "temporally smoothing the result with an EMA"; the paper
    # gives no factor. Project choice, written as the paper writes its velocity EMA:
    # z_filt = (1 - alpha) * z_new + alpha * z_filt(t-1), i.e. alpha is the weight of the past.
    floor_ema_alpha: float = 0.8
    # Paper appendix table, Occupancy Grid Params: "Cell size 0.05 m".
    grid_cell_size: float = 0.05
    # Paper appendix table, Occupancy Grid Params: "Floor band 0.25 m" (heights above the floor
    # below this are floor, not obstacles).
    grid_floor_band: float = 0.25
    # Not in the paper. Project choice: points higher than this above the floor (ceiling, lamps)
    # are not obstacles for the base.
    grid_max_height: float = 2.0
    # Paper appendix table, Occupancy Grid Params: "Robot inflation radius 0.3 m".
    inflation_radius: float = 0.3
    # Not in the paper (it says "additional voxel inflation to add higher cost near obstacles").
    # Nav2 inflation layer default cost_scaling_factor 3.0 [1/m]:
    # cost = peak * exp(-k * (d - inflation_radius)) beyond the robot radius.
    cost_scaling_factor: float = 3.0
    # Not in the paper. Nav2 inflation layer default inflation_radius 0.55 m: distance from an
    # obstacle beyond which the decay cost is zero.
    cost_decay_radius: float = 0.55
    # Not in the paper. Nav2's peak non-lethal cost is 252/254; here on the 0..1 scale.
    cost_decay_peak: float = 0.99

    def __post_init__(self) -> None:
        _finite_positive("MappingParams", {
            "voxel_size": self.voxel_size,
            "outlier_radius": self.outlier_radius,
            "update_rate_hz": self.update_rate_hz,
            "grid_cell_size": self.grid_cell_size,
            "inflation_radius": self.inflation_radius,
        }, MappingError)
        _finite_nonneg("MappingParams", {
            "floor_band": self.floor_band,
            "grid_floor_band": self.grid_floor_band,
            "cost_scaling_factor": self.cost_scaling_factor,
        }, MappingError)
        if self.outlier_min_neighbors < 0:
            raise MappingError("MappingParams.outlier_min_neighbors must be >= 0")
        if not 0.0 <= self.floor_percentile <= 100.0:
            raise MappingError("MappingParams.floor_percentile must be in [0, 100]")
        if not 0.0 <= self.floor_ema_alpha < 1.0:
            raise MappingError("MappingParams.floor_ema_alpha must be in [0, 1)")
        if not self.grid_max_height > self.grid_floor_band:
            raise MappingError("MappingParams.grid_max_height must exceed grid_floor_band")
        if not self.cost_decay_radius >= self.inflation_radius:
            raise MappingError("MappingParams.cost_decay_radius must be >= inflation_radius")
        if not 0.0 < self.cost_decay_peak < LETHAL_COST:
            raise MappingError("MappingParams.cost_decay_peak must be in (0, LETHAL_COST)")


@dataclass(frozen=True, slots=True)
class LocalMapParams:
    """The live local cost map and its fusion into the global one (robot.toml ``[nav.local_map]``).

    The paper: "The live point cloud is down-sampled, transformed to the world frame and similarly
    projected to a local 2D cost map. This is integrated with the global cost map at 10 Hz by
    linearly interpolating the cells." Only the rate is given; the rest are ours.
    """

    # Paper: "integrated with the global cost map at 10 Hz".
    rate_hz: float = 10.0
    # Ours: weight w of the new local map in live <- (1 - w) live + w local on observed cells. The
    # paper says "linearly interpolating" without the weight. 0.5 halves a vacated cell's cost on
    # every update (below 1/8 after 0.3 s at 10 Hz), so a person who walked past stops blocking
    # within a few updates, and one noisy frame moves a free cell only half-way. Obstacles do not
    # wait for the interpolation: a cell the current local map marks lethal is lethal at once.
    blend_weight: float = 0.5
    # Ours: voxel size the live cloud is down-sampled to (the paper: "down-sampled", no size):
    # the occupancy cell size, since a finer cloud lands in the same 0.05 m cells anyway.
    voxel_size_m: float = 0.05
    # Ours: live points farther than this from the camera are dropped (stereo depth error grows
    # with the square of the range; 3 m is ~8 s of travel at the navigator's 0.35 m/s).
    max_range_m: float = 3.0

    def __post_init__(self) -> None:
        _finite_positive("LocalMapParams", {
            "rate_hz": self.rate_hz,
            "voxel_size_m": self.voxel_size_m,
            "max_range_m": self.max_range_m,
        }, MappingError)
        if not (math.isfinite(self.blend_weight) and 0.0 < self.blend_weight <= 1.0):
            raise MappingError(
                f"LocalMapParams.blend_weight must be in (0, 1], got {self.blend_weight!r}")


# -- planner -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class PlannerParams:
    """Planner settings. Sources: the YOR paper's appendix table (A) or project choices (P)."""

    # (A) "Occupancy Grid Params: Cell size 0.05 m".
    resolution_m: float = 0.05
    # (P) The paper does not give its A* weighting. eps = 1.5 bounds the path cost at 1.5x optimal
    # and cuts the cells expanded on a cost gradient (bench/bench_planner.py);
    # 1.0 is plain optimal A*.
    heuristic_weight: float = 1.5
    # (P) Cost at or above which a cell is an obstacle. The mapping side scales its cost map to
    # [0, 1] with 1.0 = occupied or within the 0.3 m robot inflation radius (appendix).
    lethal_cost: float = 1.0
    # (P) Weight of a cell just outside the inflation = 1 + cost_scale * cost: how much the
    # planner prefers clearance to a shorter path (a cell at cost 1.0- costs ~11 free cells).
    cost_scale: float = 10.0
    # (P) 4-connected by default: pyastar2d's diagonal moves may cut between two obstacle corners
    # and cost the same as straight ones; Pure Pursuit's 0.2-0.4 m look-ahead smooths the staircase.
    allow_diagonal: bool = False
    # (A, text) "waypoint spacing of roughly 2x the grid cell size (0.05-0.15 m)".
    waypoint_spacing_m: float = 0.10

    def __post_init__(self) -> None:
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0.0):
            raise PlannerError(f"resolution_m must be > 0, got {self.resolution_m}")
        if not (math.isfinite(self.heuristic_weight) and self.heuristic_weight >= 1.0):
            raise PlannerError(f"heuristic_weight must be >= 1, got {self.heuristic_weight}")
        if not (math.isfinite(self.lethal_cost) and self.lethal_cost > 0.0):
            raise PlannerError(f"lethal_cost must be > 0, got {self.lethal_cost}")
        if not (math.isfinite(self.cost_scale) and self.cost_scale >= 0.0):
            raise PlannerError(f"cost_scale must be >= 0, got {self.cost_scale}")
        if not (math.isfinite(self.waypoint_spacing_m) and self.waypoint_spacing_m > 0.0):
            raise PlannerError(f"waypoint_spacing_m must be > 0, got {self.waypoint_spacing_m}")


# -- tracker -----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class TrackerParams:
    """Tracker parameters; defaults are the paper's appendix table unless marked "ours"."""

    lookahead_min_m: float = 0.2  # paper: look-ahead distance range 0.2 - 0.4 m
    lookahead_max_m: float = 0.4  # paper
    pos_kp: float = 1.5  # paper: position PID
    pos_ki: float = 0.02  # paper
    pos_kd: float = 0.15  # paper
    yaw_kp: float = 2.1  # paper: yaw PID
    yaw_ki: float = 0.01  # paper
    yaw_kd: float = 0.2  # paper
    rate_hz: float = 50.0  # paper: 50 Hz tracking loop
    pos_tolerance_m: float = 0.015  # paper
    yaw_tolerance_rad: float = 0.03  # paper
    v_max_mps: float = 0.35  # paper: velocity max
    omega_max_radps: float = 1.0  # paper: omega max
    ema_alpha: float = 0.2  # paper: velocity smoothing factor
    slowdown_radius_m: float = 0.3  # ours: below this distance to the goal, v <= v_max * d / r
    pos_integral_limit: float = 0.5  # ours: anti-windup clamp on the position integral [m s]
    yaw_integral_limit: float = 0.5  # ours: anti-windup clamp on the yaw integral [rad s]
    dock_pos_tolerance_m: float = 0.02  # paper (tally mark): docking stage 1, 2 cm
    dock_yaw_tolerance_rad: float = 0.04  # paper (tally mark): docking stage 2, 0.04 rad

    def __post_init__(self) -> None:
        for name in (
            "lookahead_min_m",
            "lookahead_max_m",
            "rate_hz",
            "pos_tolerance_m",
            "yaw_tolerance_rad",
            "v_max_mps",
            "omega_max_radps",
            "slowdown_radius_m",
            "dock_pos_tolerance_m",
            "dock_yaw_tolerance_rad",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise TrackerError(f"TrackerParams.{name} = {value!r} must be finite and > 0")
        for name in (
            "pos_kp", "pos_ki", "pos_kd", "yaw_kp", "yaw_ki", "yaw_kd",
            "pos_integral_limit", "yaw_integral_limit",
        ):  # fmt: skip
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise TrackerError(f"TrackerParams.{name} = {value!r} must be finite and >= 0")
        if self.lookahead_min_m > self.lookahead_max_m:
            raise TrackerError("TrackerParams.lookahead_min_m > lookahead_max_m")
        if not 0.0 <= self.ema_alpha < 1.0:
            raise TrackerError(f"TrackerParams.ema_alpha = {self.ema_alpha!r} not in [0, 1)")

    @property
    def dt_s(self) -> float:
        """The nominal control period, 1 / rate_hz."""
        return 1.0 / self.rate_hz


# -- pose fusion -------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class FusionParams:
    """Wheel odometry fused with the SLAM pose (robot.toml ``[nav.fusion]``); SI units.

    Odometry noise is a random walk in the distance travelled, so it does not depend on how often
    odometry is reported: an increment of d metres and a radians adds the variances
    ``odom_sigma_xy_per_m**2 * d + odom_sigma_floor_xy_m**2`` (each of x, y) and
    ``odom_sigma_theta_per_rad**2 * |a| + odom_sigma_floor_theta_rad**2`` (heading), i.e. the
    standard deviation after 1 m of travel is ``odom_sigma_xy_per_m``. The floors are per
    increment (per `PoseFusion.predict` call), so the uncertainty still grows when the base
    stands still and SLAM keeps a hold on the estimate.
    """

    # Ours: 2 cm after 1 m of travel -- swerve wheel odometry on a hard floor slips ~1-2 %.
    odom_sigma_xy_per_m: float = 0.02
    # Ours: 0.03 rad after one radian turned (the wheelbase's heading error from slip).
    odom_sigma_theta_per_rad: float = 0.03
    # Ours: 0.1 mm per increment; at the base's 100 Hz that is 1 mm per sqrt(s) standing still.
    odom_sigma_floor_xy_m: float = 1e-4
    # Paper: "the positional accuracy (50 mm) of our SLAM pipeline" (tally-mark experiment).
    slam_sigma_xy_m: float = 0.05
    # Ours: the paper gives no heading accuracy; 0.02 rad (~1.1 deg).
    slam_sigma_theta_rad: float = 0.02
    # Ours: how far back (s) a delayed SLAM pose may land; the ZED's pose latency is tens of ms,
    # and 0.5 s also covers a dropped frame or a slow loop of the SLAM process.
    history_s: float = 0.5
    # Ours: Mahalanobis gate on SLAM updates (3 degrees of freedom: a Gaussian measurement is
    # outside 5 sigma with probability ~2e-5; wide because SLAM errors are correlated, not
    # white). Loop closures bypass it.
    gate_sigma: float = 5.0
    # Ours: 0.1 mrad per increment, the heading's counterpart of odom_sigma_floor_xy_m.
    odom_sigma_floor_theta_rad: float = 1e-4

    def __post_init__(self) -> None:
        _finite_nonneg("FusionParams", {
            "odom_sigma_xy_per_m": self.odom_sigma_xy_per_m,
            "odom_sigma_theta_per_rad": self.odom_sigma_theta_per_rad,
        }, FusionError)
        _finite_positive("FusionParams", {
            "odom_sigma_floor_xy_m": self.odom_sigma_floor_xy_m,
            "odom_sigma_floor_theta_rad": self.odom_sigma_floor_theta_rad,
            "slam_sigma_xy_m": self.slam_sigma_xy_m,
            "slam_sigma_theta_rad": self.slam_sigma_theta_rad,
            "history_s": self.history_s,
            "gate_sigma": self.gate_sigma,
        }, FusionError)


@dataclass(frozen=True, slots=True)
class NavigatorParams:
    """The navigator between planner and tracker (robot.toml ``[nav.navigator]``)."""

    # Paper appendix (tally experiment): "planning terminates once the robot is within 0.02 m of
    # the goal"; a docking goal then hands over to the two-stage docking.
    arrive_radius_m: float = 0.02
    # Project choice: five missed 10 Hz cost-map updates and the navigator no longer moves.
    map_timeout_s: float = 0.5
    # Project choice: a fused pose older than this (no odometry) stops the base.
    pose_timeout_s: float = 0.1
    # Project choice: the longest time step the tracker integrates (a stalled loop is not a
    # reason for a PID lurch); shorter steps are taken as they come.
    max_dt_s: float = 0.1
    # Project choice: the paper's docking tolerances (2 cm, then 0.04 rad) say when a stage may
    # end; each stage keeps converging to these tighter settle tolerances for up to
    # dock_settle_timeout_s after it first got within the paper's, so the marks do not all sit
    # on the 2 cm circle on the side the robot came from.
    dock_settle_m: float = 0.005
    dock_settle_rad: float = 0.01
    dock_settle_timeout_s: float = 3.0

    def __post_init__(self) -> None:
        for name in ("arrive_radius_m", "map_timeout_s", "pose_timeout_s", "max_dt_s",
                     "dock_settle_m", "dock_settle_rad", "dock_settle_timeout_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise NavigatorError(f"NavigatorParams.{name} = {v!r} must be finite and > 0")


# -- the navigation grid -----------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class GridParams:
    """Where the navigation's fixed grid lies in the map frame (robot.toml ``[nav.grid]``): the
    corner of cell (0, 0) and the extent along x (columns) and y (rows); the cell size is
    ``[nav.mapping] grid_cell_size_m``. The map frame starts at the base's odometry origin (where
    ``yor supervise`` started, or where SLAM puts it)."""

    # Project choice: the simulator's 6 x 6 m room (walls at +-3 m) with a 0.2 m margin, centred
    # on the start: 128 x 128 cells of 0.05 m.
    origin_x_m: float = -3.2
    origin_y_m: float = -3.2
    size_x_m: float = 6.4
    size_y_m: float = 6.4

    def __post_init__(self) -> None:
        for name in ("origin_x_m", "origin_y_m"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"GridParams.{name} must be finite")
        _finite_positive("GridParams", {"size_x_m": self.size_x_m, "size_y_m": self.size_y_m},
                         ValueError)

    def shape(self, cell_m: float) -> tuple[int, int]:
        """(rows, cols) of the grid with ``cell_m`` cells."""
        return (round(self.size_y_m / cell_m), round(self.size_x_m / cell_m))
