"""`yor sim`'s coupled world (hil_sim/live_world.py) and the jaw coupling it shares with the grip
demo (hil_sim/jaw_coupling.py): the swerve plant's true pose and the Pico's lift travel reach the
MuJoCo world, the Dynamixels' control tables move the MuJoCo jaws and a jaw stalled on the box
becomes the servo's object; the SLAM and depth feed reaches a real runtime's network interface.

Lock-step (explicit time) in the default suite; the real `yor sim` process is behind -m slow.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import mujoco
import numpy as np
import pytest

import yor_host.hal.gripper as g
from hil_sim.dynamixel import EmulatedDynamixelBus
from hil_sim.grip_demo import BOX_POS
from hil_sim.jaw_coupling import JawCoupling, jaw_servos
from hil_sim.live_world import LiveWorld, PicoTruthFile, SensorFeed
from hil_sim.piper import EmulatedArms
from hil_sim.piper.world import ArmWorld
from hil_sim.spark import EmulatedBase
from hil_sim.swerve_plant import SwervePlant
from hil_sim.truth import Truth

IDS = {"left": 1, "right": 2}


def _write_lift_truth(path: Path, position_m: float, velocity_mps: float = 0.0,
                      duty: float = 0.0) -> None:
    """The file as the Pico's simulated hardware writes it (hil_sim/mp/simhw.py: truth())."""
    body = {"position_m": position_m, "velocity_mps": velocity_mps, "current_a": 0.0,
            "encoder_counts": int(position_m * 20000) + 1000, "duty_frac": duty,
            "bridge_enabled": duty != 0.0, "motor_powered": duty != 0.0, "estop_open": False,
            "maint_held": False}
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(body))
    os.replace(tmp, path)
    st = path.stat()  # a new mtime even within the filesystem's timestamp granularity
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))


class Rig:
    def __init__(self, lift_path: Path) -> None:
        self.buses = [can.Bus(interface="virtual", channel=f"yor-live-test-{os.getpid()}-{k}")
                      for k in range(3)]
        self.base = EmulatedBase(self.buses[0], SwervePlant(seed=0))
        self.arms = EmulatedArms(self.buses[1], self.buses[2])
        self.t = 0.0
        self.dxl = EmulatedDynamixelBus(jaw_servos(self.arms.world, IDS), clock=lambda: self.t)
        self.truths: list[Truth] = []
        self.live = LiveWorld(self.base, self.arms, JawCoupling(self.arms.world, self.dxl, IDS),
                              PicoTruthFile(lift_path), publish=self.truths.append,
                              clock=lambda: self.t)

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / 0.001)):
            self.t += 0.001
            self.live.step(self.t)
            self.dxl.advance(self.t)

    def base_q(self) -> list[float]:
        d, m = self.arms.world.data, self.arms.world.model
        return [float(d.qpos[m.jnt_qposadr[m.joint(j).id]]) for j in ("base_x", "base_y",
                                                                      "base_yaw")]

    def close(self) -> None:
        for b in self.buses:
            b.shutdown()


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = Rig(tmp_path / "lift_truth.json")
    try:
        yield r
    finally:
        r.close()


def test_the_base_plants_pose_and_the_lift_plants_travel_reach_the_arm_world(
        rig: Rig, tmp_path: Path) -> None:
    lift = tmp_path / "lift_truth.json"
    rig.run(0.05)
    assert rig.truths and rig.truths[-1].base_pose == [0.0, 0.0, 0.0]
    box = rig.truths[-1].box_pos_m
    assert np.allclose(box, BOX_POS, atol=2e-3)  # on the table where the grip demo grasps it
    # No Pico reading yet: the MuJoCo lift stays where the world started it.
    assert rig.arms.world.lift_travel_m == pytest.approx(0.30, abs=3e-3)  # its servo sags
    _write_lift_truth(lift, 0.35, duty=0.25)
    rig.run(0.05)
    assert rig.arms.world.lift_travel_m == pytest.approx(0.35, abs=3e-3)  # first reading: there
    tr = rig.live.truth()  # now (the last published one is up to 10 ms old)
    assert tr.lift_height_m == 0.35 and tr.lift_pwm_duty == 0.25
    top_z = rig.arms.world.site_pos("lift_top")[2]
    for s in ("left", "right"):  # EE relative to the lift top = world EE minus the lift top
        assert tr.ee_lift_top[s][2] == pytest.approx(tr.ee_world[s][2] - top_z, abs=1e-6)
    _write_lift_truth(lift, 0.45, duty=0.5)
    rig.run(0.6)
    assert rig.arms.world.lift_travel_m == pytest.approx(0.45, abs=1e-3)  # its servo followed
    # The base plant moves (put elsewhere, turned by more than half a turn: yaw is unwrapped).
    rig.base.plant.reset((-0.8, 0.6, 2.5))
    rig.run(0.4)
    rig.base.plant.reset((-0.8, 0.6, -2.9))  # wrapped: the MuJoCo hinge turns 0.88 rad, not 5.4
    rig.run(1.0)
    q = rig.base_q()
    assert q[0] == pytest.approx(-0.8, abs=3e-3) and q[1] == pytest.approx(0.6, abs=3e-3)
    assert math.remainder(q[2] - (-2.9), 2 * math.pi) == pytest.approx(0.0, abs=5e-3)
    assert abs(q[2]) < 4.0  # no full extra turn: the plant's unwrapped yaw, not a jump
    tr = rig.truths[-1]
    assert tr.base_pose == pytest.approx([-0.8, 0.6, -2.9])
    assert tr.sim_time_s == pytest.approx(rig.t, abs=0.011)  # the last one, <= 10 ms old
    assert set(tr.frames_received) == {"base", "arm_left", "arm_right"}
    assert tr.gripper_torque_on == {"left": False, "right": False}
    # The ground truth at 100 Hz of the (here simulated) clock.
    assert len(rig.truths) == pytest.approx(rig.t / 0.01, abs=3)


def _write(dxl: EmulatedDynamixelBus, side: str, addr: int, value: int, size: int) -> None:
    rc = dxl.servo(IDS[side]).write(addr, value.to_bytes(size, "little", signed=value < 0), 0.0)
    assert rc == 0, (addr, rc)


def _command(dxl: EmulatedDynamixelBus, side: str, goal_rad: float, current_ma: float) -> None:
    unit = dxl.servo(IDS[side]).model.current_unit_ma
    assert unit is not None
    _write(dxl, side, g.ADDR_GOAL_CURRENT, round(current_ma / unit), 2)
    _write(dxl, side, g.ADDR_GOAL_POSITION, round(goal_rad / g.RAD_PER_TICK) + 2048, 4)


def test_the_servos_control_table_moves_the_mujoco_jaw_and_reports_it_squeezing_the_box() -> None:
    world = ArmWorld()
    m, d = world.model, world.data
    m.opt.gravity[:] = 0.0  # the arms stay at home unpowered; the box floats where it is put
    t = [0.0]
    dxl = EmulatedDynamixelBus(jaw_servos(world, IDS), clock=lambda: t[0])
    jaws = JawCoupling(world, dxl, IDS)

    def run(seconds: float) -> None:  # as the live world does it
        for _ in range(round(seconds / 0.001)):
            jaws.update()
            world.step()
            t[0] += 0.001
            dxl.advance(t[0])

    run(0.05)
    assert jaws.tau == {"left": 0.0, "right": 0.0}  # torque off: the jaw is free
    for s in IDS:
        _write(dxl, s, g.ADDR_OPERATING_MODE, g.MODE_CURRENT_BASED_POSITION, 1)
        _write(dxl, s, g.ADDR_TORQUE_ENABLE, 1, 1)
        _command(dxl, s, 0.4, 600.0)
    run(0.5)
    assert jaws.torque_on == {"left": True, "right": True}
    assert jaws.jaw("left") == pytest.approx(0.4, abs=0.01)
    assert jaws.jaw("right") == pytest.approx(0.4, abs=0.01)
    # The box's left wall against the left gripper's fixed jaw, facing the open moving jaw, as
    # in a grasp: the wall's top edge 1 cm on the flange's side of the fixed jaw's middle (3 cm
    # in from its tip), the rest of the box beyond the tips, touching nothing of the arm.
    mg, fg = jaws.moving_geom["left"], jaws.fixed_geom["left"]
    rf = d.geom_xmat[fg].reshape(3, 3)
    n = rf[:, 0] * (1.0 if np.dot(d.geom_xpos[mg] - d.geom_xpos[fg], rf[:, 0]) > 0 else -1.0)
    tip = rf[:, 2] - np.dot(rf[:, 2], n) * n  # along the jaw, from the flange to its tip
    tip /= np.linalg.norm(tip)
    r_box = np.column_stack([np.cross(n, -tip), n, -tip])  # the box's top toward the flange
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, r_box.reshape(-1))
    wall = m.geom("box_wall_left")
    centre = (d.geom_xpos[fg] + n * (m.geom_size[fg][0] + 0.004 + 0.0015)
              + tip * (float(m.geom_size[wall.id][2]) - 0.010))
    qa, da = int(m.jnt_qposadr[m.joint("box").id]), int(m.jnt_dofadr[m.joint("box").id])
    d.qpos[qa:qa + 3] = centre - r_box @ m.geom_pos[m.geom("box_wall_left").id]
    d.qpos[qa + 3:qa + 7] = q
    d.qvel[da:da + 6] = 0.0
    mujoco.mj_forward(m, d)
    assert jaws.contacts()["left"][0] is False
    box_geoms = {m.geom(n_).id for n_ in ("box_bottom", "box_wall_left", "box_wall_right",
                                          "box_wall_front", "box_wall_back")}
    assert not [c for c in d.contact[:d.ncon]
                if (int(c.geom[0]) in box_geoms) != (int(c.geom[1]) in box_geoms)]
    for s in IDS:
        _command(dxl, s, -0.1, 450.0)  # close, squeezing with at most 450 mA
    run(1.0)
    servo = dxl.servo(IDS["left"])
    assert jaws.contacts()["left"] == (True, True)  # the wall pinched between both jaws
    assert jaws.jaw("left") > 0.01  # stopped on the wall, not closed
    # What the servo reports is the MuJoCo jaw, and the current of a loop held at its ceiling.
    servo.publish(t[0])
    present = servo._get(g.ADDR_PRESENT_POSITION)
    assert (present - 2048) * g.RAD_PER_TICK == pytest.approx(jaws.jaw("left"), abs=0.002)
    unit = servo.model.current_unit_ma
    assert unit is not None
    # Squeezing: near the 450 mA ceiling, in the closing direction (negative ticks).
    assert -servo._get(g.ADDR_PRESENT_CURRENT) * unit > 400.0
    # The servo's position loop, limited by the 450 mA ceiling (4.1 N*m at 2.3 A).
    assert -0.45 * 4.1 / 2.3 - 1e-9 <= jaws.tau["left"] < -0.5
    assert jaws.jaw("right") < 0.0  # closed on nothing
    # Let go: open, the box taken away.
    _command(dxl, "left", 0.4, 600.0)
    d.qpos[qa:qa + 3] = (0.0, 2.0, 0.5)
    mujoco.mj_forward(m, d)
    run(0.3)
    assert jaws.jaw("left") == pytest.approx(0.4, abs=0.01)
    servo.publish(t[0])
    assert abs(servo._get(g.ADDR_PRESENT_CURRENT) * unit) < 100.0


def test_a_bus_watchdog_stop_holds_the_mujoco_jaw_where_it_is() -> None:
    """A dead host mid-motion: the servo's Bus Watchdog sets its goal to its present position,
    which is the MuJoCo jaw's, so the jaw stops where it was and is not pulled back."""
    world = ArmWorld()
    world.model.opt.gravity[:] = 0.0
    t = [0.0]
    dxl = EmulatedDynamixelBus(jaw_servos(world, IDS), clock=lambda: t[0])
    jaws = JawCoupling(world, dxl, IDS)
    servo = dxl.servo(IDS["left"])

    def run(seconds: float, trace: list[float] | None = None) -> None:
        for _ in range(round(seconds / 0.001)):
            if trace is None:
                servo.note_instruction(t[0])  # the host polls it
            jaws.update()
            world.step()
            t[0] += 0.001
            dxl.advance(t[0])
            if trace is not None:
                trace.append(jaws.jaw("left"))

    _write(dxl, "left", g.ADDR_OPERATING_MODE, g.MODE_CURRENT_BASED_POSITION, 1)
    _write(dxl, "left", g.ADDR_BUS_WATCHDOG, 1, 1)  # 20 ms
    _write(dxl, "left", g.ADDR_TORQUE_ENABLE, 1, 1)
    _command(dxl, "left", 1.0, 600.0)
    servo.note_instruction(t[0])
    run(0.4)
    _command(dxl, "left", -0.1, 600.0)  # close; then the host goes silent
    servo.note_instruction(t[0])
    trace: list[float] = []
    run(0.5, trace)
    assert servo.watchdog_fired_s is not None
    fired = round((servo.watchdog_fired_s - (t[0] - 0.5)) / 0.001)
    assert 20 <= fired <= 30  # 20 ms after the last instruction
    assert trace[0] - trace[fired] > 0.1  # it was closing fast when the watchdog fired
    at_stop = trace[fired]
    after = trace[fired:]
    # Within 50 ms the jaw is at rest within 0.03 rad of where it was; never pulled back open.
    # It stops within 0.1 rad (the jaw's momentum against the 600 mA ceiling) and rests within
    # 0.03 rad of where it was (the loop's error against the jaw's return spring).
    assert all(abs(q - at_stop) < 0.1 for q in after)
    assert all(abs(q - at_stop) < 0.03 for q in after[-100:])
    assert abs(jaws.jaw_velocity("left")) < 0.01


# -- the sensors, into a real runtime -------------------------------------------------------------
def _api_ports(server: Any) -> dict[str, int]:
    return {k: int(v.rsplit(":", 1)[1]) for k, v in server.endpoints.items()}


@pytest.fixture
def runtime() -> Iterator[tuple[Any, Any]]:
    from yor_host.api.runtime_link import api_for
    from yor_host.config import load_config
    from yor_host.nav.planner import GridGeometry
    from yor_host.runtime.endpoints import Endpoints
    from yor_host.runtime.robot import NavSetup, RobotRuntime

    cfg = load_config()
    cfg = dataclasses.replace(cfg, api=dataclasses.replace(
        cfg.api, bind="127.0.0.1", request_port=0, state_port=0, estop_port=0))
    rt = RobotRuntime(cfg, subsystems=(), nav=NavSetup(GridGeometry(-2.0, -2.0, 0.05), (80, 80)),
                      endpoints=Endpoints(None, None, {}, None))
    server = api_for(rt, cfg)
    try:
        rt.start()
        server.start()
        yield rt, server
    finally:
        server.stop()
        rt.stop()


def test_the_sensor_feed_reaches_the_runtimes_navigation(rig: Rig,
                                                         runtime: tuple[Any, Any]) -> None:
    from yor_client.client import RobotClient

    from yor_host.api.runtime_link import measured_of

    rt, server = runtime
    ports = _api_ports(server)
    rig.base.plant.reset((0.05, -0.03, 0.1))  # a little off the runtime's start (its gate)
    rig.run(0.3)
    said: list[str] = []
    feed = SensorFeed(rig.live, lambda: RobotClient("127.0.0.1", ports=ports, timeout_s=1.0),
                      seed=0, obstacles="tally", say=said.append)
    pts, base_t_cam = feed.capture(rig.live.sample)  # type: ignore[arg-type]
    assert pts.dtype == np.float32 and pts.shape[1] == 3 and len(pts) > 1000
    assert base_t_cam.shape == (4, 4) and base_t_cam[2, 3] > 0.5  # on top of the lift
    with feed:
        end = time.monotonic() + 20.0
        while time.monotonic() < end:
            rig.run(0.02)  # the world goes on (faster than real time here)
            nav = measured_of(rt, lock_timeout_s=5.0).nav
            if nav is not None and nav.slam_poses >= 20 and nav.clouds >= 2:
                break
            time.sleep(0.005)
    st = feed.stats
    assert feed.error is None
    nav = measured_of(rt, lock_timeout_s=5.0).nav
    assert nav is not None and nav.slam_poses >= 20 and nav.clouds >= 2, (nav, st, said)
    assert st.refused == 0 and st.connections == 1 and st.connected, (st, said)
    assert st.slam_sent >= 20 and st.clouds_sent >= 2
    assert said and "SLAM" in said[0]
    # Fused, and the fused pose is the plant's (the SLAM's noise is millimetres here).
    assert rt.nav_stack.fusion.results.get("ok", 0) >= 20, rt.nav_stack.fusion.results
    pose = rt.nav_stack.pose
    assert math.hypot(pose.x - 0.05, pose.y + 0.03) < 0.02 and abs(pose.theta - 0.1) < 0.02, pose


def test_a_depth_rate_of_zero_sends_slam_poses_and_no_clouds(rig: Rig,
                                                          runtime: tuple[Any, Any]) -> None:
    """``yor sim --depth-rate 0`` (yor demo hold): the fused pose, no mapping."""
    from yor_client.client import RobotClient

    from yor_host.api.runtime_link import measured_of

    rt, server = runtime
    ports = _api_ports(server)
    with pytest.raises(ValueError, match="depth_rate_hz"):
        SensorFeed(rig.live, lambda: None, depth_rate_hz=-1.0)
    rig.run(0.3)
    feed = SensorFeed(rig.live, lambda: RobotClient("127.0.0.1", ports=ports, timeout_s=1.0),
                      seed=0, obstacles="tally", depth_rate_hz=0.0, say=lambda _s: None)
    with feed:
        end = time.monotonic() + 20.0
        while time.monotonic() < end:
            rig.run(0.02)
            nav = measured_of(rt, lock_timeout_s=5.0).nav
            if nav is not None and nav.slam_poses >= 40:
                break
            time.sleep(0.005)
    nav = measured_of(rt, lock_timeout_s=5.0).nav
    assert feed.error is None
    assert nav is not None and nav.slam_poses >= 40 and nav.clouds == 0, (nav, feed.stats)
    assert feed.stats.clouds_sent == 0


def test_the_sensor_feed_waits_quietly_for_a_runtime_that_is_not_there(rig: Rig) -> None:
    import socket

    from yor_client.client import RobotClient

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    said: list[str] = []
    ports = {"request": port, "state": port, "estop": port}
    feed = SensorFeed(rig.live, lambda: RobotClient("127.0.0.1", ports=ports, timeout_s=0.1),
                      retry_s=0.2, say=said.append)
    rig.run(0.05)
    with feed:
        end = time.monotonic() + 0.7
        while time.monotonic() < end:
            rig.run(0.01)
            time.sleep(0.005)
        assert feed._thread is not None and feed._thread.is_alive()
    st = feed.stats
    assert feed.error is None and not st.connected and st.connections == 0
    assert st.slam_sent == 0 and st.clouds_sent == 0 and st.timeouts >= 2  # retried, quietly
    assert said == []


# -- the real process (slow) ----------------------------------------------------------------------
@pytest.mark.slow
def test_yor_sim_publishes_the_coupled_worlds_ground_truth(tmp_path: Path) -> None:
    from hil_sim.truth import TruthSubscriber, truth_url

    env = dict(os.environ, YOR_SIM_ENDPOINTS=str(tmp_path / "sim.json"))
    proc = subprocess.Popen([sys.executable, "-m", "yor_host.cli", "sim", "--json",
                             "--no-sensors"], env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        info = json.loads(proc.stdout.readline())
        assert info["devices"]["truth"]["kind"] == "zmq"
        url = truth_url(tmp_path / "sim.json")
        assert url == info["devices"]["truth"]["endpoint"]
        with TruthSubscriber(url) as sub:
            first = sub.latest(10.0)
            end = time.monotonic() + 20.0
            tr = first
            while time.monotonic() < end and tr.lift_height_m == 0.0:
                tr = sub.latest(2.0)
            n, t0 = 0, time.monotonic()
            while time.monotonic() - t0 < 2.0:
                tr = sub.latest(2.0)
                n += 1
        # 100 Hz of the wall clock while the world keeps up (a step per millisecond); a machine
        # with many times more runnable threads than cores slows every step, and this with it.
        assert n / 2.0 > 5.0
        # The Pico's lift plant (its seeded power-on travel, 0.20 m) reached the truth.
        assert tr.lift_height_m == pytest.approx(0.20, abs=0.01)
        assert tr.base_pose == [0.0, 0.0, 0.0]
        assert abs(time.monotonic() - tr.t_s) < 1.0  # yor sim's monotonic clock is ours
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=20)
    assert not (tmp_path / "sim.json").exists()


def test_a_catch_up_hands_the_plants_move_to_the_mujoco_base_slice_by_slice(
        tmp_path: Path) -> None:
    """With the base on a thread of its own (``yor sim``), a world step that catches up after its
    thread was held up spreads the plant's move over its 1 ms slices: a stiff servo given the
    whole jump at once would yank the MuJoCo base and whatever the grippers hold."""
    buses = [can.Bus(interface="virtual", channel=f"yor-live-catchup-{os.getpid()}-{k}")
             for k in range(3)]
    try:
        base = EmulatedBase(buses[0], SwervePlant(seed=0))
        arms = EmulatedArms(buses[1], buses[2])
        dxl = EmulatedDynamixelBus(jaw_servos(arms.world, IDS), clock=lambda: 0.0)
        live = LiveWorld(base, arms, JawCoupling(arms.world, dxl, IDS),
                         PicoTruthFile(tmp_path / "none.json"), step_base=False,
                         clock=lambda: 0.0)
        act = arms.world.model.actuator("base_x").id
        seen: list[float] = []
        step = arms.step

        def watched(now_s: float) -> None:  # the servo's target as each slice runs
            seen.append(float(arms.world.data.ctrl[act]))
            step(now_s)

        arms.step = watched  # type: ignore[method-assign]
        t = arms.time_s
        live.step(t + 0.002)  # the last pose it was given: x = 0
        base.plant.reset((0.05, 0.0, 0.0))  # the plant moved on meanwhile
        seen.clear()
        live.step(t + 0.022)  # held up 20 ms: 20 slices
        assert len(seen) == 20
        assert seen[0] == pytest.approx(0.05 / 20, abs=1e-6)  # a twentieth of the move
        assert seen[-1] == pytest.approx(0.05, abs=1e-9)
        assert all(b >= a for a, b in itertools.pairwise(seen))
    finally:
        for b in buses:
            b.shutdown()
