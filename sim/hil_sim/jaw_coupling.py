"""The grippers' emulated Dynamixels on the MuJoCo jaws: one coupling for the demos and `yor sim`.

The custom gripper's jaw is a hinge in the MuJoCo world (``{side}_gripper``, 0 = closed, the
servo's ``JawModel.closed_stop_rad``) moved by a torque actuator
(:meth:`hil_sim.piper.world.ArmWorld.set_gripper_torque`); the servo that moves it on the robot is
an :class:`hil_sim.dynamixel.EmulatedServo` on an :class:`hil_sim.dynamixel.EmulatedDynamixelBus`,
which the host's gripper driver talks to over its pty. :class:`JawCoupling` joins the two:

* :meth:`JawCoupling.update` (once per control tick) computes each jaw's torque from the emulated
  servo's control table — torque enable and operating mode, goal position and the current ceiling
  (min(goal current, current limit)) — as the servo's position loop saturated at that current,
  times the motor's torque constant, and writes it to the MuJoCo jaw.
* The jaw is MuJoCo's, and only MuJoCo's: each servo's ``external_plant`` is this coupling, so
  the servo reports the MuJoCo jaw's angle and velocity and the current its position loop draws
  here (at the ceiling while the jaw is stalled on the box: the host driver reports
  ``gripping`` as it would on the robot), and where the servo's Bus Watchdog stops it (goal =
  present position) is where the MuJoCo jaw is. (Before, the servo's own jaw model ran beside
  MuJoCo's: a watchdog stop aimed the MuJoCo jaw at the servo's angle, which lagged the moving
  jaw, and pulled it back.)

The servo's position loop is lumped: the emulator's 10000 mA/rad is softened here so a 200 Hz
zero-order hold of the torque (the grip demo's 5 ms control tick) stays stable.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import mujoco

from hil_sim.dynamixel import EmulatedDynamixelBus, EmulatedServo, JawModel
from hil_sim.piper.world import ArmWorld
from yor_host.hal import gripper as g

SIDES: tuple[str, str] = ("left", "right")
SERVO_MODEL = "XM430-W350"
# XM430-W350: 4.1 N*m stall at 2.3 A (12 V) -> torque constant; the servo's position loop,
# lumped (the emulator's 10000 mA/rad softened so the 200 Hz zero-order hold stays stable).
TORQUE_N_M_PER_A = 4.1 / 2.3
POSITION_GAIN_MA_PER_RAD = 3000.0
VELOCITY_GAIN_MA_PER_RAD_S = 20.0
BOX_BODY = "box"


def _gid(m: mujoco.MjModel, name: str) -> int:
    i = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name))
    if i < 0:
        raise ValueError(f"model has no geom {name!r}")
    return i


def _jaw_joint(m: mujoco.MjModel, side: str) -> tuple[int, int]:
    """(qpos address, dof address) of a side's jaw hinge."""
    j = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{side}_gripper"))
    if j < 0:
        raise ValueError(f"model has no joint {side}_gripper")
    return int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])


def jaw_servos(world: ArmWorld, ids: Mapping[str, int]) -> dict[int, EmulatedServo]:
    """One emulated XM430-W350 per side (``ids``: side -> Dynamixel ID), its jaw starting at the
    MuJoCo jaw's angle, for an :class:`EmulatedDynamixelBus`."""
    out: dict[int, EmulatedServo] = {}
    for s in SIDES:
        qadr, _ = _jaw_joint(world.model, s)
        q0 = float(world.data.qpos[qadr])
        out[ids[s]] = EmulatedServo(ids[s], g.MODEL_BY_NAME[SERVO_MODEL],
                                    JawModel(initial_rad=q0))
    return out


class JawCoupling:
    """Both grippers' emulated servos (``bus``, ``ids``: side -> ID) on the MuJoCo jaws of
    ``world``; see the module docstring. Not thread-safe by itself: the caller holds the world's
    lock (the servos' reads take the bus's lock)."""

    def __init__(self, world: ArmWorld, bus: EmulatedDynamixelBus,
                 ids: Mapping[str, int]) -> None:
        self.world = world
        self.bus = bus
        self.ids: dict[str, int] = {s: int(ids[s]) for s in SIDES}
        m = world.model
        self.jaw_qpos: dict[str, int] = {}
        self.jaw_dof: dict[str, int] = {}
        for s in SIDES:
            self.jaw_qpos[s], self.jaw_dof[s] = _jaw_joint(m, s)
        self.tau: dict[str, float] = {s: 0.0 for s in SIDES}
        """The jaw torque last written [N*m] (closing < 0)."""
        self.current_ma: dict[str, float] = {s: 0.0 for s in SIDES}
        """The position loop's motor current at the last update [mA] (closing < 0)."""
        self.torque_on: dict[str, bool] = {s: False for s in SIDES}
        """The servo's torque enable (in current-based position mode) at the last update."""
        self.moving_geom = {s: _gid(m, f"{s}_moving_jaw_col") for s in SIDES}
        self.fixed_geom = {s: _gid(m, f"{s}_fixed_jaw_col") for s in SIDES}
        box = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, BOX_BODY))
        self.box_geoms = {i for i in range(m.ngeom) if int(m.geom_bodyid[i]) == box}
        for s in SIDES:
            servo = bus.servo(self.ids[s])
            closing = 1.0 if servo.jaw.close_direction >= 0 else -1.0
            servo.external_plant = self._plant_of(s, closing)

    def _plant_of(self, side: str, closing: float) -> Callable[[], tuple[float, float, float]]:
        def plant() -> tuple[float, float, float]:  # the servo's jaw: MuJoCo's
            return self.jaw(side), self.jaw_velocity(side), closing * self.current_ma[side]
        return plant

    def jaw(self, side: str) -> float:
        """The MuJoCo jaw's angle [rad] (0 = closed)."""
        return float(self.world.data.qpos[self.jaw_qpos[side]])

    def jaw_velocity(self, side: str) -> float:
        return float(self.world.data.qvel[self.jaw_dof[side]])

    def update(self) -> None:
        """The servo's current-limited position loop on the MuJoCo jaw (once per tick)."""
        bus = self.bus
        for s in SIDES:
            with bus.lock:
                # The host-written items, straight from the table (``register`` would publish
                # the servo's present values first: four times per servo per millisecond here).
                servo = bus.servo(self.ids[s])
                get = servo._get
                on = (servo.torque_enabled
                      and get(g.ADDR_OPERATING_MODE) == g.MODE_CURRENT_BASED_POSITION)
                if not on:
                    self.torque_on[s] = False
                    self.current_ma[s] = 0.0
                    if self.tau[s] != 0.0:
                        self.tau[s] = 0.0
                        self.world.set_gripper_torque(s, 0.0)  # type: ignore[arg-type]
                    continue
                unit = servo.model.current_unit_ma or 1.0
                limit = get(g.ADDR_CURRENT_LIMIT) * unit
                ceiling = min(abs(get(g.ADDR_GOAL_CURRENT)) * unit, limit)
                goal_ticks = get(g.ADDR_GOAL_POSITION)
            if goal_ticks >= 1 << 31:
                goal_ticks -= 1 << 32
            goal = (goal_ticks - 2048) * g.RAD_PER_TICK
            theta = self.jaw(s)
            omega = self.jaw_velocity(s)
            demand = (POSITION_GAIN_MA_PER_RAD * (goal - theta)
                      - VELOCITY_GAIN_MA_PER_RAD_S * omega)
            current = max(-ceiling, min(ceiling, demand))
            self.torque_on[s] = True
            self.current_ma[s] = current
            self.tau[s] = current / 1000.0 * TORQUE_N_M_PER_A
            self.world.set_gripper_torque(s, self.tau[s])  # type: ignore[arg-type]

    def contacts(self) -> dict[str, tuple[bool, bool]]:
        """Per arm: (moving jaw touches the box, fixed jaw touches the box)."""
        d = self.world.data
        out = {s: [False, False] for s in SIDES}
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom[0]), int(c.geom[1])
            for a, b in ((g1, g2), (g2, g1)):
                if b not in self.box_geoms:
                    continue
                for s in SIDES:
                    if a == self.moving_geom[s]:
                        out[s][0] = True
                    if a == self.fixed_geom[s]:
                        out[s][1] = True
        return {s: (v[0], v[1]) for s, v in out.items()}


__all__ = [
    "POSITION_GAIN_MA_PER_RAD", "SERVO_MODEL", "SIDES", "TORQUE_N_M_PER_A",
    "VELOCITY_GAIN_MA_PER_RAD_S", "JawCoupling", "jaw_servos",
]
