"""An EE held in the world by the runtime (yor_host.runtime.holds): the emulated PiPERs in
YOR's MuJoCo world in real time, the NavStack's fused pose moved by SLAM poses (the localizer
saying the base moved), the arm's measured EE moving the other way relative to the lift top so
that its world pose stays; ended on request, and by a refused target."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np
import pytest
from runtime_rig import api_ports, start_devices
from yor_client.client import RobotClient
from yor_client.errors import RefusedError
from yor_client.teleop.mapping import quat_down

from yor_host.api.runtime_link import api_for
from yor_host.commands import ArmCommand, Source
from yor_host.config import load_config
from yor_host.core.errors import CommandError
from yor_host.kinematics.se2 import SE2
from yor_host.runtime.robot import NavSetup, RobotRuntime
from yor_host.safety.supervisor import State

HOME = np.array([0.30, 0.25, -0.10])  # the teleop home: room all around (TeleopLimits)


def wait(pred: Callable[[], bool], timeout_s: float, what: str,
         every: Callable[[], None] | None = None) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        if every is not None:
            every()
        time.sleep(0.05)


class Localizer:
    """The base "moving" sideways as the NavStack sees it: the odometry's delta (what the base
    loop feeds it) and the SLAM pose (what the localizer streams), both consistent, at 60 Hz."""

    def __init__(self, rt: RobotRuntime) -> None:
        self.rt = rt
        self.y = 0.0

    def to(self, y: float) -> None:
        rt = self.rt
        now = rt.clock.now()
        with rt.nav_lock:
            rt.nav_stack.on_odometry(SE2(0.0, y - self.y, 0.0), now)
        self.y = y
        rt.feed_slam(SE2(0.0, y, 0.0), now)
        time.sleep(1 / 60)


def _ee(rt: RobotRuntime) -> np.ndarray | None:
    ee = rt.state()["arm_left"]["ee_pose"]
    return None if ee is None or None in ee["position_m"] else np.asarray(ee["position_m"])


# Slow: both emulated PiPERs in MuJoCo and the runtime's loops share this interpreter in real time
# (as tests/runtime/test_robot_runtime.py's slow tests); on a loaded 2-core machine the arm takes
# long to reach HOME. The hold's arithmetic is in the default suite (tests/arm/test_world_hold.py).
@pytest.mark.slow
def test_the_held_ee_moves_against_the_fused_base_pose_and_the_hold_ends_on_request() -> None:
    cfg = load_config()
    devs = start_devices()
    rt = RobotRuntime(cfg, can_buses=devs.host_buses, subsystems=("arm_left", "arm_right"),
                      nav=NavSetup.from_config(cfg))
    try:
        with rt:
            wait(lambda: _ee(rt) is not None, 10.0, "the left arm measured")
            with pytest.raises(CommandError, match="not enabled"):
                rt.holds.hold(Source.TELEOP, "arm_left", True)
            rt.enable()
            assert rt.supervisor.state("arm_left") is State.ENABLED
            go = ArmCommand.task(HOME.tolist(), quat_down("left"))
            wait(lambda: np.linalg.norm(_ee(rt) - HOME) < 0.002, 45.0, "the arm at HOME",
                 every=lambda: rt.submit(Source.TELEOP, "arm_left", go))
            loc = Localizer(rt)
            for _ in range(10):  # the localizer at the start pose
                loc.to(0.0)
            rt.holds.hold(Source.TELEOP, "arm_left", True)
            assert rt.holds.holding == ("left",)
            # The base moves 4 cm to its left over 1 s, then stays there.
            for k in range(150):
                loc.to(0.04 * min(1.0, k / 60))
            fused = rt.nav_stack.pose
            assert fused.y == pytest.approx(0.04, abs=0.002)
            moved = _ee(rt)
            assert moved is not None
            # Relative to the lift top the EE went 4 cm right, so in the world it stayed.
            assert moved - HOME == pytest.approx([0.0, -fused.y, 0.0], abs=0.003)
            rt.holds.hold(Source.TELEOP, "arm_left", False)
            assert rt.holds.holding == ()
            for k in range(90):  # the base moves back; nothing follows now
                loc.to(0.04 * max(0.0, 1.0 - k / 60))
            assert rt.nav_stack.pose.y == pytest.approx(0.0, abs=0.002)
            assert np.linalg.norm(_ee(rt) - moved) < 0.002  # the arm holds where it was
            # Over the network interface: a hold is a lease's command; a newer command for the
            # arm replaces it, and so does the lease's end.
            server = api_for(rt, dataclasses.replace(cfg, api=dataclasses.replace(
                cfg.api, request_port=0, state_port=0, estop_port=0)))
            server.start()
            try:
                with RobotClient("127.0.0.1", ports=api_ports(server), timeout_s=2.0) as c:
                    c.acquire("teleop", ["arm_left"])
                    c.arm_hold_world("left")
                    assert rt.holds.holding == ("left",)
                    c.arm_pose("left", HOME.tolist(), list(quat_down("left")))
                    assert rt.holds.holding == ()
                    # The slack over the wire: taken within its limit, refused naming it above.
                    c.arm_pose("left", HOME.tolist(), list(quat_down("left")), 0.02, 0.05)
                    with pytest.raises(RefusedError, match=r"slack_m.*\[0, 0.03\] m"):
                        c.arm_pose("left", HOME.tolist(), list(quat_down("left")), 0.5)
                    c.arm_hold_world("left")
                    c.arm_hold_world("left", False)
                    assert rt.holds.holding == ()
                    with pytest.raises(RefusedError, match="not in lease"):
                        c.arm_hold_world("right")
                    c.arm_hold_world("left")
                    c.release()
                    assert rt.holds.holding == ()
            finally:
                server.stop()
            # A hold whose target goes out of reach ends by itself: the base slides left at
            # 0.2 m/s, so the left EE's target comes in toward the body.
            rt.holds.hold(Source.TELEOP, "arm_left", True)
            for k in range(300):
                loc.to(0.2 * k / 60)
                if not rt.holds.holding:
                    break
            assert rt.holds.holding == ()
            assert any("world hold ended: target refused" in text for _t, n, text in rt.events
                       if n == "arm_left"), (rt.events[-5:], rt.supervisor.state("arm_left"),
                                             rt.loop_stats().get("hold"))
            assert rt.supervisor.state("arm_left") is State.ENABLED
    finally:
        rt.stop()
        devs.close()
