"""Bimanual grip and lift of the scene's box (part of ``yor demo arms``, issue 5).

Built on :class:`hil_sim.arms_demo.ArmsSim` (emulated PiPERs in the MuJoCo world, host
``ArmController`` s under the supervisor at 200 Hz, task targets relative to ``lift_top``).

The grippers take the real path as far as the emulators allow: both on one U2D2 as on the robot
(``arms.gripper_port``, IDs ``arms.left_gripper_id`` / ``right_gripper_id``), built by
:func:`yor_host.safety.gripper.build_grippers` from the configuration — a
:class:`yor_host.hal.gripper.GripperDriver` per ID sharing one port, talking Protocol 2.0 over a
pty to an :class:`hil_sim.dynamixel.EmulatedDynamixelBus` (two XM430-W350, current-based position
mode, Bus Watchdog set) — and commanded only through the supervisor, as ``gripper_left`` /
``gripper_right`` subsystems beside the arms (``GripperCommand`` from ``Source.TELEOP``, streamed
every tick like the arms' targets). Every 5 ms control tick the jaw torque in MuJoCo is
computed from the emulated servo's control table — torque enable, goal position and the current
ceiling (min(goal current, current limit)) — as the servo's position loop saturated at that
current, times the motor's torque constant, and written with ``ArmWorld.set_gripper_torque``.
The jaw is MuJoCo's alone (hinge 0 = closed = the servo's ``closed_stop_rad``): the emulated
servo reports its angle and the loop's current, which rises to the ceiling when the MuJoCo jaw
stalls on the box, so the driver reports ``gripping`` as it would on the robot.

Sequence: box placed on the table in front of the lift (its free-joint qpos), lift at
``LIFT_TRAVEL_M``, jaws opened, both EE sites to pre-grasp poses above the box's side walls
(EE z down, moving jaw outside the wall), descend so the wall's top edge is between the jaws,
close both grippers with a current limit, raise both task targets by ``LIFT_HEIGHT_M``, hold
``HOLD_S`` and measure.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np
import numpy.typing as npt

from hil_sim.arms_demo import ArmsSim
from hil_sim.dynamixel import EmulatedDynamixelBus
from hil_sim.jaw_coupling import (  # noqa: F401  (the coupling's constants, re-exported)
    POSITION_GAIN_MA_PER_RAD,
    SIDES,
    TORQUE_N_M_PER_A,
    VELOCITY_GAIN_MA_PER_RAD_S,
    JawCoupling,
    jaw_servos,
)
from yor_host.commands import ArmCommand, GripperCommand, Source
from yor_host.config import ceilings
from yor_host.hal.gripper import GripperDriver
from yor_host.safety.gripper import GripperSubsystem, build_grippers
from yor_host.safety.session import build_supervisor

FloatArray = npt.NDArray[np.float64]

BOX_POS = (0.40, 0.0, 0.81)  # box origin in the world; bottom on the table top (0.72 m)
WALL_Y_M = 0.176  # side walls' centre planes, box frame
WALL_TOP_M = 0.09  # side walls' top edge above the box origin
LIFT_TRAVEL_M = 0.40  # shoulder at 1.00 m: the side walls are within reach from above
GRASP_DEPTH_M = 0.02  # EE site below the wall's top edge at the grasp
# EE site over the wall's centre plane: the fixed jaw (its face 6 mm inward of the site) clears
# the wall's inner face (4 mm inward) by 2 mm; 3 mm outward put it 1 mm onto the wall's top edge
GRASP_OUTWARD_M = 0.0
PREGRASP_HEIGHT_M = 0.06  # pre-grasp above the grasp
LIFT_HEIGHT_M = 0.05  # both task targets raised by this much
HOLD_S = 1.0
OPEN_RAD = 0.4  # jaw opening for the approach [rad]
GRIP_CURRENT_MA = 450.0  # goal current of the close: the grip force limit
OPEN_CURRENT_MA = 600.0  # goal current of the open (the shipped arms.grip_current_ma: the most)
CLOSED_RAD = -0.1  # the close's goal: beyond where the fingers meet, so it always squeezes
GRIPPER_POLL_S = 0.05  # 20 Hz reads of each gripper (the runtime's 50 Hz is not needed here)
HOST_DEAD_S = 1.0  # watched after the host is killed, holding the box
MIN_GAIN_M = 0.03
MAX_SLIP_M = 0.005


@dataclass
class ArmGrip:
    arm: str
    jaw_contact: bool
    fixed_jaw_contact: bool
    jaw_angle_rad: float
    jaw_torque_nm: float
    goal_current_ma: float
    driver_current_ma: float
    """Present current the host driver reads (signed in servo ticks' direction: closing < 0)."""
    driver_gripping: bool
    ee_pos_error_mm: float


@dataclass
class HostDead:
    """The host killed while the box is held, ``HOST_DEAD_S`` of simulated time watched."""

    watchdog_stop_s: dict[str, float]
    """Per gripper: from its last instruction packet to its Bus Watchdog stop [s, simulated]."""
    grip_current_ma: dict[str, tuple[float, float]]
    """Per gripper: the servo's present current (closing) before the host died and at the end."""
    box_drop_m: float
    """Box origin height when the host died minus at the end of the watch [m]."""
    box_slip_m: float
    """Largest change of the box height relative to the mean EE height during the watch [m]."""


@dataclass
class GripResult:
    box_height_gain_m: float
    """Box origin height at the end of the hold minus before the raise [m]."""
    slip_m: float
    """Largest change of the box height relative to the mean EE height, or drop of the box,
    during the hold [m]."""
    held_s: float
    """Time of the hold with the box at least ``MIN_GAIN_M`` above its start [s]."""
    arms: list[ArmGrip]
    notes: list[str] = field(default_factory=list)
    gripper_states: dict[str, str] = field(default_factory=dict)
    """The grippers' supervisor states at the end of the hold (before the host dies)."""
    host_dead: HostDead | None = None
    """After the hold, the host dies (nothing stepped but the world, the emulated arms and
    servos): what the grippers' Bus Watchdog does to the held box."""

    @property
    def both_in_contact(self) -> bool:
        return all(a.jaw_contact and a.fixed_jaw_contact for a in self.arms)

    @property
    def ok(self) -> bool:
        return (self.box_height_gain_m >= MIN_GAIN_M and self.held_s >= HOLD_S - 1e-9
                and self.slip_m <= MAX_SLIP_M)


def _quat_down(side: str) -> FloatArray:
    """EE z down, EE x outward (world +y for the left arm): the moving jaw outside the wall."""
    sy = 1.0 if side == "left" else -1.0
    xe = np.array([0.0, sy, 0.0])
    ze = np.array([0.0, 0.0, -1.0])
    r = np.column_stack([xe, np.cross(ze, xe), ze])
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, r.reshape(-1))
    return q


class Grippers:
    """Both grippers' servos on one emulated U2D2, the host's gripper subsystems on it (added to
    the arms' supervisor: one supervisor for all four), coupled to the MuJoCo jaws by a
    :class:`hil_sim.jaw_coupling.JawCoupling`."""

    def __init__(self, sim: ArmsSim) -> None:
        self.sim = sim
        arms = sim.cfg.arms
        self.ids = {"left": arms.left_gripper_id, "right": arms.right_gripper_id}
        self.drivers: dict[str, GripperDriver] = {}
        servos = jaw_servos(sim.world, self.ids)
        # The servos on the simulation's clock: the lock-step run is slower than the wall clock
        # in places (IK solves), which must not look like a silent host to the Bus Watchdog.
        self.bus = EmulatedDynamixelBus(servos, clock=lambda: sim.t).start()
        self.jaws = JawCoupling(sim.world, self.bus, self.ids)
        self.host_bus, self.subs = build_grippers(arms, self.bus.port,
                                                  poll_period_s=GRIPPER_POLL_S)
        for s in SIDES:
            self.drivers[s] = self.subs[f"gripper_{s}"].driver
        # One supervisor for the arms and the grippers (the arms' configuration and subsystems).
        sim.sup = build_supervisor(sim.cfg, [*sim.subs.values(), *self.subs.values()])

    @property
    def tau(self) -> dict[str, float]:
        """The jaw torques last written [N*m]."""
        return self.jaws.tau

    def connect(self) -> None:
        for d in self.drivers.values():
            d.connect()

    def enable(self) -> None:
        for s in SIDES:
            self.sim.sup.enable(f"gripper_{s}", self.sim.t)

    def submit(self, cmds: dict[str, GripperCommand]) -> None:
        for s, cmd in cmds.items():
            self.sim.sup.submit(Source.TELEOP, f"gripper_{s}", cmd, self.sim.t)

    def sub(self, side: str) -> GripperSubsystem:
        return self.subs[f"gripper_{side}"]

    def close(self) -> None:
        for d in self.drivers.values():
            d.disconnect()
        self.bus.stop()

    def jaw(self, side: str) -> float:
        return self.jaws.jaw(side)

    def update(self) -> None:
        """The servo's current-limited position loop on the MuJoCo jaw (once per tick)."""
        self.jaws.update()

    def contacts(self) -> dict[str, tuple[bool, bool]]:
        """Per arm: (moving jaw touches the box, fixed jaw touches the box)."""
        return self.jaws.contacts()



def _box_qpos(sim: ArmsSim) -> tuple[int, int]:
    m = sim.world.model
    j = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "box"))
    return int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])


def run_grip(progress: Callable[[str], None] | None = None, hold_s: float = HOLD_S,
             kill_the_host: bool = True) -> GripResult:
    """The sequence of the module docstring; ``hold_s`` of simulated time held and measured
    (then, with ``kill_the_host``, the host killed holding the box)."""
    say = progress or (lambda _s: None)
    sim = ArmsSim()
    grippers: Grippers | None = None
    try:
        grippers = Grippers(sim)
        return _run(sim, grippers, say, hold_s, kill_the_host)
    finally:
        if grippers is not None:
            grippers.close()
        sim.close()


def _run(sim: ArmsSim, gr: Grippers, say: Callable[[str], None], hold_s: float = HOLD_S,
         kill_the_host: bool = True) -> GripResult:
    world = sim.world
    m, d = world.model, world.data
    notes: list[str] = []
    # Set-up: lift, box on the table in front of the lift.
    world.set_lift_travel(LIFT_TRAVEL_M, teleport=True)
    bq, bv = _box_qpos(sim)
    d.qpos[bq:bq + 3] = BOX_POS
    d.qpos[bq + 3:bq + 7] = (1.0, 0.0, 0.0, 0.0)
    d.qvel[bv:bv + 6] = 0.0
    mujoco.mj_forward(m, d)
    gr.connect()
    sim.bring_up()
    gr.enable()
    top_z = ceilings.LIFT_SHOULDER_HEIGHT_MIN_M + LIFT_TRAVEL_M  # the lift top at zero travel
    jaws: dict[str, GripperCommand] = {}

    def tick(cmds: dict[str, ArmCommand] | None, n: int = 1) -> None:
        for _ in range(n):
            gr.update()
            gr.submit(jaws)  # streamed like the arms' targets: a silent stream gets the hold
            sim.tick(cmds)

    def targets(dz: float) -> dict[str, ArmCommand]:
        out: dict[str, ArmCommand] = {}
        for s in SIDES:
            sy = 1.0 if s == "left" else -1.0
            pos = (BOX_POS[0], sy * (WALL_Y_M + GRASP_OUTWARD_M),
                   BOX_POS[2] + WALL_TOP_M - GRASP_DEPTH_M - top_z + dz)
            out[s] = ArmCommand.task(pos, _quat_down(s).tolist())
        return out

    def ee_err_mm(cmds: dict[str, ArmCommand]) -> dict[str, float]:
        return {s: float(np.linalg.norm(sim.ee_true(s)[0] - np.array(cmds[s].pos))) * 1000.0
                for s in SIDES}

    jaws.update({s: GripperCommand.position(OPEN_RAD, OPEN_CURRENT_MA) for s in SIDES})
    pre = targets(PREGRASP_HEIGHT_M)
    tick(pre, int(4.0 / sim.period))
    e = ee_err_mm(pre)
    say(f"pre-grasp: EE error left {e['left']:.2f} mm, right {e['right']:.2f} mm; jaws "
        f"{gr.jaw('left'):.2f} / {gr.jaw('right'):.2f} rad")
    grasp = targets(0.0)
    tick(grasp, int(2.0 / sim.period))
    e = ee_err_mm(grasp)
    say(f"grasp pose: EE error left {e['left']:.2f} mm, right {e['right']:.2f} mm")
    jaws.update({s: GripperCommand.position(CLOSED_RAD, GRIP_CURRENT_MA) for s in SIDES})
    tick(grasp, int(1.2 / sim.period))
    c = gr.contacts()
    say("closed: " + ", ".join(f"{s} jaw {gr.jaw(s):.3f} rad, {gr.tau[s]:.2f} N*m, contact "
                               f"moving={c[s][0]} fixed={c[s][1]}" for s in SIDES))
    def rel() -> float:  # box height relative to the mean EE height
        return float(d.qpos[bq + 2]) - 0.5 * sum(float(sim.ee_true(s)[0][2]) for s in SIDES)

    z0, rel_closed = float(d.qpos[bq + 2]), rel()
    up = targets(LIFT_HEIGHT_M)
    tick(up, int(2.0 / sim.period))
    z_hold0, rel0 = float(d.qpos[bq + 2]), rel()
    notes.append(f"box moved {(rel0 - rel_closed) * 1000:+.1f} mm relative to the EEs while "
                 "being raised (grip settling and arm sag under the load)")
    held, slip = 0.0, 0.0
    for _ in range(int(hold_s / sim.period)):
        tick(up)
        slip = max(slip, abs(rel() - rel0), z_hold0 - float(d.qpos[bq + 2]))
        if float(d.qpos[bq + 2]) - z0 >= MIN_GAIN_M:
            held += sim.period
    gain = float(d.qpos[bq + 2]) - z0
    c = gr.contacts()
    e = ee_err_mm(up)
    arms: list[ArmGrip] = []
    for s in SIDES:
        st = gr.drivers[s].read_state()
        arms.append(ArmGrip(s, c[s][0], c[s][1], gr.jaw(s), gr.tau[s], st.goal_current_ma,
                            st.current_ma, st.gripping, e[s]))
    if not math.isfinite(gain):
        notes.append("box state not finite")
    res = GripResult(gain, slip, held, arms, notes,
                     {s: sim.sup.state(f"gripper_{s}").value for s in SIDES})
    say(f"lifted: box +{gain * 1000:.1f} mm, slip {slip * 1000:.2f} mm, held {held:.2f} s, "
        f"both jaws in contact: {res.both_in_contact}")
    if not kill_the_host:
        return res
    res.host_dead = _kill_the_host(sim, gr, rel, bq)
    hd = res.host_dead
    say("host killed holding the box: Bus Watchdog stop after "
        + ", ".join(f"{s} {hd.watchdog_stop_s[s] * 1000:.0f} ms" for s in SIDES)
        + f"; box dropped {hd.box_drop_m * 1000:.1f} mm, slipped {hd.box_slip_m * 1000:.1f} mm "
        f"in {HOST_DEAD_S:.1f} s")
    return res


def _kill_the_host(sim: ArmsSim, gr: Grippers, rel: Callable[[], float],
                   bq: int) -> HostDead:
    """Nothing of the host runs any more: the world, the emulated PiPERs (holding their last MIT
    command) and the emulated servos (their position loop on the MuJoCo jaw) go on."""
    d = sim.world.data
    servos = {s: gr.bus.servo(gr.ids[s]) for s in SIDES}
    before = {s: servos[s].current_ma for s in SIDES}
    last = {s: servos[s].last_instruction_s for s in SIDES}
    z0, rel0, slip = float(d.qpos[bq + 2]), rel(), 0.0
    for _ in range(round(HOST_DEAD_S / sim.period)):
        sim.t += sim.period
        gr.bus.advance(sim.t)  # the servos' own time (the bus thread does it too)
        gr.update()
        sim.arms.step(sim.t)
        slip = max(slip, abs(rel() - rel0))
    stop = {s: (servos[s].watchdog_fired_s or math.inf) - last[s] for s in SIDES}
    return HostDead(stop, {s: (before[s], servos[s].current_ma) for s in SIDES},
                    z0 - float(d.qpos[bq + 2]), slip)
