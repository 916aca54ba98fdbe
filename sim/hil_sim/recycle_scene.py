"""The recycling task's scene: the box on the table, a bin on the floor, a pillar between them.

The paper's recycling task in simulation (``yor demo recycle``): pick the cardboard box from the
table with both grippers, lift it, carry it around an obstacle and drop it into a bin. One
:class:`RecycleLayout` per episode, drawn from a seed by :func:`layout` (the same seed gives the
same layout in every process: ``yor sim --scene recycle --scene-seed N`` builds it into its
worlds, the demo's scripted expert and judge draw it again), world frame, the robot starting at
the origin facing +x:

- **the box** (models/box.xml, 0.26 x 0.36 x 0.18 m) on the table at ``BOX_X_M`` ahead (its
  back overhanging the table's edge by 4 cm, its centre of mass 9 cm on it) moved by up to
  ``BOX_DX_M`` forward/back, ``BOX_DY_M`` sideways and turned by up to ``BOX_YAW_RAD``: the
  ranges within which both arms reach the grasp with the EE pointing down (an IK sweep of the
  expert's targets from the arms' home pose; farther or more turned boxes leave some targets
  beyond the PiPER's reach);
- **the bin**: an open-top crate on the floor, ``BIN_OUTER_M`` outside, ``BIN_HEIGHT_M`` high,
  ``BIN_WALL_M`` walls, behind the robot on its left (centre ``BIN_CENTRE`` moved by up to
  ``BIN_JITTER_M``; its -y wall towards the robot coming from ``BACKUP``, turned from that by up
  to ``BIN_YAW_RAD``). Its geoms are in contact group 2: they touch
  the box (whose geoms take groups 1 and 2, box.xml) and not the robot, whose base follows the
  swerve plant (which collides with nothing) through stiff servos -- a chassis grazing the bin
  would otherwise fight the plant. In the navigation world the bin is seen by the depth camera
  like any obstacle;
- **the pillar** (``PILLAR_RADIUS_M``, 1 m tall, seen only by the depth camera and the judge's
  clearance, as the navigation demos' obstacles: nothing collides with it) on the straight line
  from where the robot backs away from the table (``BACKUP``) to where it stands to drop the box
  (:func:`drop_pose`), at its middle moved sideways by up to ``PILLAR_JITTER_M``: the expert must
  go around it.

Numbers are project choices, sized so the task is feasible for the arms (the box within
``yor demo remote``'s grasp reach), the bin's inside leaves the dropped box ``>= 5 cm`` each side
when the robot stands square to it, and every layout keeps the pillar ``>= 0.45 m`` (the robot's
half diagonal plus the pillar) from the backup pose and the bin.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, Final

import mujoco
import numpy as np

BOX_POS: Final[tuple[float, float, float]] = (0.40, 0.0, 0.81)  # = hil_sim.grip_demo.BOX_POS
BOX_X_M: Final[float] = 0.39  # the nominal's x: 1 cm nearer than BOX_POS's, for the arms' reach
BOX_DX_M: Final[float] = 0.015
BOX_DY_M: Final[float] = 0.04
BOX_YAW_RAD: Final[float] = 0.10
BIN_OUTER_M: Final[tuple[float, float]] = (0.50, 0.60)  # x, y in the bin's frame
BIN_HEIGHT_M: Final[float] = 0.40
BIN_WALL_M: Final[float] = 0.01
BIN_CENTRE: Final[tuple[float, float]] = (-1.60, 1.25)
BIN_JITTER_M: Final[float] = 0.20
BIN_YAW_RAD: Final[float] = 0.30
BACKUP: Final[tuple[float, float]] = (-0.40, 0.0)  # the base after backing away from the table
HOLD_REACH_M: Final[float] = 0.40  # the held box's centre ahead of the base's (as on the table)
PILLAR_RADIUS_M: Final[float] = 0.15
PILLAR_JITTER_M: Final[float] = 0.10
PILLAR_NAME: Final[str] = "recycle_pillar"
BIN_BODY: Final[str] = "recycle_bin"
BIN_CONTACT_GROUP: Final[int] = 2  # contype/conaffinity bit of the bin (box.xml: 1 | 2)
_BIN_RGBA: Final[list[float]] = [0.25, 0.45, 0.30, 1.0]


@dataclass(frozen=True)
class RecycleLayout:
    """One episode's placement (world frame, m and rad)."""

    seed: int
    box_x_m: float
    box_y_m: float
    box_yaw_rad: float
    bin_x_m: float
    bin_y_m: float
    bin_yaw_rad: float
    pillar_x_m: float
    pillar_y_m: float

    @property
    def box_qpos(self) -> tuple[float, ...]:
        """The box's free joint (x, y, z, qw, qx, qy, qz): on the table, turned by its yaw."""
        h = 0.5 * self.box_yaw_rad
        return (self.box_x_m, self.box_y_m, BOX_POS[2], math.cos(h), 0.0, 0.0, math.sin(h))

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def inside_bin(self, xyz: Sequence[float], margin_m: float = 0.0) -> bool:
        """A point in the bin's inside (shrunk by ``margin_m``), below its rim."""
        dx, dy = float(xyz[0]) - self.bin_x_m, float(xyz[1]) - self.bin_y_m
        c, s = math.cos(self.bin_yaw_rad), math.sin(self.bin_yaw_rad)
        u, v = c * dx + s * dy, -s * dx + c * dy
        hx = 0.5 * BIN_OUTER_M[0] - BIN_WALL_M - margin_m
        hy = 0.5 * BIN_OUTER_M[1] - BIN_WALL_M - margin_m
        return abs(u) <= hx and abs(v) <= hy and float(xyz[2]) < BIN_HEIGHT_M


def drop_pose(bin_x_m: float, bin_y_m: float, bin_yaw_rad: float,
              reach_m: float = HOLD_REACH_M) -> tuple[float, float, float]:
    """Where the base stands to drop the box (x, y, yaw): square to the bin's -y wall (facing
    its +y axis, yaw = the bin's + pi/2), the held box's centre ``reach_m`` ahead of the base,
    over the bin's centre."""
    yaw = math.remainder(bin_yaw_rad + 0.5 * math.pi, 2.0 * math.pi)
    return (bin_x_m - reach_m * math.cos(yaw), bin_y_m - reach_m * math.sin(yaw), yaw)


def layout(seed: int) -> RecycleLayout:
    """The layout of episode ``seed`` (deterministic; see the module docstring)."""
    rng = np.random.default_rng([0x7EC7C1E, int(seed)])
    u = rng.uniform(-1.0, 1.0, size=7)
    bx, by = BIN_CENTRE[0] + BIN_JITTER_M * u[3], BIN_CENTRE[1] + BIN_JITTER_M * u[4]
    # The bin turned to face the robot coming from BACKUP (its -y wall towards it), +- jitter.
    heading = math.atan2(by - BACKUP[1], bx - BACKUP[0])
    byaw = math.remainder(heading - 0.5 * math.pi + BIN_YAW_RAD * float(u[6]), 2.0 * math.pi)
    dx, dy, _ = drop_pose(bx, by, byaw)
    px, py = BACKUP
    n = math.hypot(dx - px, dy - py)
    nx, ny = -(dy - py) / n, (dx - px) / n  # the line's left normal
    off = PILLAR_JITTER_M * u[5]
    return RecycleLayout(
        seed=int(seed),
        box_x_m=BOX_X_M + BOX_DX_M * float(u[0]),
        box_y_m=BOX_POS[1] + BOX_DY_M * float(u[1]),
        box_yaw_rad=BOX_YAW_RAD * float(u[2]),
        bin_x_m=float(bx), bin_y_m=float(by), bin_yaw_rad=byaw,
        pillar_x_m=float(0.5 * (px + dx) + off * nx), pillar_y_m=float(0.5 * (py + dy) + off * ny))


def add_bin(spec: mujoco.MjSpec, lay: RecycleLayout, *, collide: bool = True) -> None:
    """The bin as a static body of ``spec``'s world (``collide``: in contact group 2, touching
    the box only; False: visual only, as the depth camera's world needs)."""
    body = spec.worldbody.add_body(name=BIN_BODY, pos=[lay.bin_x_m, lay.bin_y_m, 0.0],
                                   quat=[math.cos(0.5 * lay.bin_yaw_rad), 0.0, 0.0,
                                         math.sin(0.5 * lay.bin_yaw_rad)])
    hx, hy = 0.5 * BIN_OUTER_M[0], 0.5 * BIN_OUTER_M[1]
    hw, hz = 0.5 * BIN_WALL_M, 0.5 * BIN_HEIGHT_M
    bits = BIN_CONTACT_GROUP if collide else 0
    parts = {
        "bottom": ([hx, hy, hw], [0.0, 0.0, hw]),
        "wall_px": ([hw, hy, hz], [hx - hw, 0.0, hz]),
        "wall_nx": ([hw, hy, hz], [-(hx - hw), 0.0, hz]),
        "wall_py": ([hx - 2 * hw, hw, hz], [0.0, hy - hw, hz]),
        "wall_ny": ([hx - 2 * hw, hw, hz], [0.0, -(hy - hw), hz]),
    }
    for name, (size, pos) in parts.items():
        body.add_geom(name=f"{BIN_BODY}_{name}", type=mujoco.mjtGeom.mjGEOM_BOX, size=size,
                      pos=pos, rgba=_BIN_RGBA, contype=bits, conaffinity=bits)


def add_pillar(spec: mujoco.MjSpec, lay: RecycleLayout, height_m: float = 1.0) -> None:
    """The pillar (for the depth camera's world: collides with nothing)."""
    h = 0.5 * height_m
    spec.worldbody.add_geom(name=PILLAR_NAME, type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                            size=[PILLAR_RADIUS_M, h, 0.0], pos=[lay.pillar_x_m, lay.pillar_y_m, h],
                            rgba=[0.55, 0.6, 0.7, 1.0], contype=0, conaffinity=0)


__all__ = [
    "BACKUP", "BIN_BODY", "BIN_HEIGHT_M", "BIN_OUTER_M", "BOX_POS", "HOLD_REACH_M", "PILLAR_NAME",
    "PILLAR_RADIUS_M", "RecycleLayout", "add_bin", "add_pillar", "drop_pose", "layout",
]
