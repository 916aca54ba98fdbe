"""The robot's runtime (yor_host.runtime.robot) against the simulator's devices in real time: every
loop at its rate, every subsystem under the one supervisor, devices missing and coming back."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable

import numpy as np
import pytest
from runtime_rig import Devices, DynamixelProcess, start_devices

from yor_host.api.runtime_link import measured_of
from yor_host.commands import ArmCommand, LiftCommand, Source
from yor_host.config import load_config
from yor_host.kinematics.se2 import SE2
from yor_host.kinematics.swerve import ChassisSpeeds
from yor_host.nav.planner import GridGeometry
from yor_host.runtime.robot import NavSetup, RobotRuntime
from yor_host.runtime.wiring import build_wiring
from yor_host.safety.supervisor import State

SUBSYSTEMS = ("lift", "base", "arm_left", "arm_right")
EVERYTHING = (*SUBSYSTEMS, "gripper_left", "gripper_right")


def wait(pred: Callable[[], bool], timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.01)


def _runtime(devs: Devices, **kw: object) -> RobotRuntime:
    return RobotRuntime(load_config(), lift_transport=devs.lift.open,
                        can_buses=devs.host_buses, **kw)  # type: ignore[arg-type]


def _fresh(rt: RobotRuntime, name: str) -> bool:
    age = rt.state()[name]["feedback_age_s"]
    return age is not None and age < 0.2


def test_one_supervisor_holds_every_subsystem_with_the_safety_config() -> None:
    cfg = load_config()
    devs = start_devices()
    try:
        w = build_wiring(cfg, arm_buses={s: devs.host_buses[s] for s in ("left", "right")})
        assert w.supervisor.subsystems() == ["arm_left", "arm_right"]
        sc = w.supervisor.config
        assert sc.source_timeouts_s[Source.TELEOP] == cfg.safety.teleop_timeout_s
        assert sc.control_periods_s["arm_left"] == cfg.arms.control_period_s
        w.supervisor.request_estop("test", 0.0)  # one e-stop for every subsystem
        assert all(w.supervisor.state(n) is State.ESTOPPED for n in w.supervisor.subsystems())
    finally:
        devs.close()


# Slow: every emulator and every runtime loop share one interpreter in real time here, and on a
# loaded 2-core machine the base's start-up parameter reads lose replies often enough (twice in a
# row, at a 5 s retry) to make this flaky in the default suite; the other runtime tests below and
# the three-process test (tests/runtime/test_supervise_sim.py) cover the same wiring.
@pytest.mark.slow
def test_runtime_enables_everything_commands_reach_devices_and_stop_leaves_them_stopped() -> None:
    devs = start_devices()
    nav = NavSetup(GridGeometry(-2.0, -2.0, 0.05), (80, 80))
    rt = _runtime(devs, nav=nav, subsystems=SUBSYSTEMS)
    try:
        with rt:
            assert rt.supervisor.subsystems() == list(SUBSYSTEMS)
            wait(lambda: all(_fresh(rt, n) for n in SUBSYSTEMS)
                 and rt.state()["base"]["verified"], 12.0,  # a lost reply: verified again in 5 s
                 "fresh feedback, base verified")
            st = rt.state()
            assert all(st[n]["state"] == "disabled" for n in SUBSYSTEMS), st
            json.dumps(st)  # plain data
            rt.enable()
            assert all(rt.supervisor.state(n) is State.ENABLED for n in SUBSYSTEMS)
            # Commands through the supervisor reach the devices.
            q0 = devs.arms.world.q("left").copy()
            target = np.array([0.0, 1.2, -1.0, 0.0, 0.3, 0.0])  # one of the arms demo's
            rt.submit(Source.TELEOP, "lift", LiftCommand.home())
            t_end = time.monotonic() + 1.0
            lift_states = set()
            while time.monotonic() < t_end:
                lift_states.add(rt.state()["lift"]["lift_state"])
                rt.submit(Source.TELEOP, "base", ChassisSpeeds(0.1, 0.0, 0.0))
                rt.submit(Source.TELEOP, "arm_left", ArmCommand.joint(target.tolist()))
                rt.submit(Source.TELEOP, "lift", LiftCommand.home())
                time.sleep(0.02)
            drive = devs.base.controller("FL", "drive").motor
            assert abs(drive.setpoint) > 0.0, "the base's velocity setpoints reached the SPARKs"
            assert rt.state()["base"]["last_output"]["vx_mps"] == pytest.approx(0.1)
            moved = (np.linalg.norm(q0 - target)
                     - np.linalg.norm(devs.arms.world.q("left") - target))
            assert moved > 0.02, ("the left arm moved toward its target", q0,
                                 devs.arms.world.q("left"))
            st = rt.state()
            assert "homing" in lift_states, (lift_states, rt.wiring.lift.refusal,  # type: ignore[union-attr]
                                             rt.wiring.lift.errors, rt.events[-5:])  # type: ignore[union-attr]
            assert st["arm_left"]["ee_pose"] is not None and st["arm_left"]["tau_nm"] is not None
            assert st["nav"]["configured"] and st["nav"]["phase"] == "idle"
            # The state message's measurements from the lean snapshot equal the full one's
            # (both taken at one instant: the loops wait while this thread holds the lock).
            with rt.lock:
                lean, full = measured_of(rt), measured_of(rt, rt.state())
            assert repr(lean) == repr(full)  # (numpy members: compared as printed)
            assert lean.arms and lean.base is not None
            assert set(rt.state(full=False)) < set(st)
            assert rt.feed_slam(SE2(0.0, 0.0, 0.0), rt.clock.now()) in (
                "ok", "stale", "gated", "pose_quality")
            loops = st["loops"]
            # Mapping and the live cost map run in the mapping worker's process when
            # [nav] mapping_process is set (the shipped configuration), as loops otherwise.
            worker = load_config().nav.mapping_process
            assert set(loops) == {"lift", "base", "arms", "nav", "costmap"} | (
                set() if worker else {"mapping"}), loops
            assert all(not st[n]["latched"] for n in SUBSYSTEMS), st
            q_stop = devs.arms.world.q("right").copy()
        assert rt.stop()  # idempotent after the context manager's stop
        # Every device in its stop: the lift's firmware not driving, the base at rest, the arms
        # holding where they were (not dropped).
        time.sleep(0.3)
        assert devs.lift.sim.duty == 0
        tw = devs.base.plant.twist_body
        assert math.hypot(tw.vx_mps, tw.vy_mps) < 0.01
        assert not any(devs.base.enabled().values())  # decelerated, then disabled (brake)
        # Holding, not dropped: a PiPER at zero torque falls tenths of a radian in this time; the
        # hold itself settles within a few hundredths when the loops were starved (real time, one
        # interpreter for every emulator: 0.022 rad seen on a loaded 2-core CI run).
        assert np.max(np.abs(devs.arms.world.q("right") - q_stop)) < 0.05
        assert np.max(np.abs(devs.arms.world.qd("left"))) < 0.05
        stats = rt.loop_stats()
        # Every loop ran (rates are measured in bench/bench_runtime.py with the devices in a
        # process of their own: here the emulated arms' MuJoCo shares this process's GIL).
        assert all(st["iterations"] >= 3 for st in stats.values()), stats  # type: ignore[operator]
    finally:
        rt.stop()
        devs.close()


def test_the_grippers_under_the_runtime_enable_hold_and_take_commands() -> None:
    from yor_host.commands import GripperCommand
    from yor_host.runtime.endpoints import Endpoints

    dxl = DynamixelProcess()
    rt = RobotRuntime(load_config(), subsystems=("grippers",),
                      endpoints=Endpoints(None, None, {}, dxl.port))
    grips = ["gripper_left", "gripper_right"]
    try:
        with rt:
            assert rt.supervisor.subsystems() == grips
            wait(lambda: all(rt.state()[g]["device"]["present"] for g in grips), 3.0, "grippers")
            st = rt.state()
            assert all(st[g]["state"] == "disabled" and st[g]["position_rad"] is not None
                       for g in grips), st
            rt.enable()
            p0 = st["gripper_left"]["position_rad"]
            end = time.monotonic() + 0.6
            while time.monotonic() < end:
                rt.submit(Source.TELEOP, "gripper_left", GripperCommand.position(0.5, 300.0))
                time.sleep(0.02)
            st = rt.state()
            assert st["gripper_left"]["goal_position_rad"] == pytest.approx(0.5, abs=0.01)
            assert abs(st["gripper_left"]["position_rad"] - p0) > 0.05  # the jaw moved
            assert all(st[g]["state"] == "enabled" for g in grips), st
    finally:
        rt.stop()
        dxl.stop()


def test_a_lift_missing_at_start_then_plugged_comes_back_disabled_the_rest_runs() -> None:
    devs = start_devices()
    devs.lift.present = False
    rt = _runtime(devs, subsystems=("lift", "base"))
    assert rt.supervisor.subsystems() == ["lift", "base"]
    try:
        with rt:
            wait(lambda: _fresh(rt, "base") and rt.state()["base"]["verified"], 5.0, "base")
            rt.enable("base")
            st = rt.state()
            assert not st["lift"]["device"]["present"]
            assert "no such device" in st["lift"]["device"]["error"]
            with pytest.raises(Exception, match="no fresh feedback"):
                rt.enable("lift")
            devs.lift.present = True  # plugged in
            wait(lambda: rt.state()["lift"]["device"]["present"], 3.0, "the lift back")
            assert rt.supervisor.state("lift") is State.DISABLED
            rt.enable("lift")
            # Unplugged while enabled: stopped and latched; the base runs on.
            devs.lift.sim.link.unplugged = True
            wait(lambda: rt.supervisor.state("lift") is State.FAULT, 1.0, "lift fault")
            assert rt.supervisor.state("base") is State.ENABLED
            assert not rt.state()["lift"]["device"]["present"]
            devs.lift.sim.link.unplugged = False  # plugged back
            wait(lambda: rt.supervisor.state("lift") is State.DISABLED, 3.0, "lift DISABLED")
            assert rt.state()["lift"]["device"]["present"]
            assert devs.lift.sim.duty == 0  # never moving
            assert rt.supervisor.state("base") is State.ENABLED
            assert any("device back" in e[2] for e in rt.events)
    finally:
        rt.stop()
        devs.close()


def test_an_arm_bus_that_goes_away_and_returns_comes_back_disabled() -> None:
    import can

    from hil_sim.socketcand import SocketcandServer

    devs = start_devices()
    # The left arm behind a socketcand server (as `yor sim` serves it), which goes away.
    left_dev_side = devs.host_buses.pop("left")
    server = SocketcandServer(buses={"arm_left": left_dev_side}).start()
    url = server.url("arm_left")
    from yor_host.runtime.endpoints import Endpoints

    rt = RobotRuntime(load_config(), can_buses=devs.host_buses, subsystems=("arm_left",
                                                                           "arm_right"),
                      endpoints=Endpoints(None, None, {"left": url}), bus_silence_s=0.3,
                      bus_retry_s=0.1)
    try:
        with rt:
            wait(lambda: _fresh(rt, "arm_left") and _fresh(rt, "arm_right"), 5.0, "arms")
            rt.enable()
            assert rt.supervisor.state("arm_left") is State.ENABLED
            server.stop()
            wait(lambda: rt.supervisor.state("arm_left") is State.FAULT, 2.0, "left latched")
            assert rt.supervisor.state("arm_right") is State.ENABLED  # the other runs on
            wait(lambda: not rt.state()["arm_left"]["device"]["present"], 2.0, "left lost")
            port = int(url.split(":")[2].split("/")[0])
            server = SocketcandServer(port=port, buses={"arm_left": left_dev_side}).start()
            wait(lambda: rt.supervisor.state("arm_left") is State.DISABLED, 3.0, "left back")
            assert rt.state()["arm_left"]["device"]["present"]
            assert rt.supervisor.state("arm_right") is State.ENABLED
    finally:
        rt.stop()
        server.stop()
        left_dev_side.shutdown()
        devs.close()
        del can
