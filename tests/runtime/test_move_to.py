"""Base ``move_to`` in the runtime (the paper's position controller without the planner): the
runtime's nav step drives the emulated base (eight emulated SPARKs on a virtual CAN bus, the
swerve plant) through the supervisor as ``Source.NAVIGATION``, in lock-step on one simulated
clock (the runtime's own steps called in order, as its loops would, without threads). Exclusive
with ``navigate_to``; cancelled by a stop, a lease's expiry, or the base leaving ENABLED."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from base_rig import BaseNavRig
from yor_client.client import RobotClient
from yor_client.errors import RefusedError

from yor_host.api.runtime_link import api_for, link_for
from yor_host.commands import Source
from yor_host.config import load_config
from yor_host.core.errors import CommandError
from yor_host.kinematics.se2 import SE2
from yor_host.runtime.endpoints import Endpoints
from yor_host.runtime.robot import NavSetup, RobotRuntime
from yor_host.safety.supervisor import State


class Rig(BaseNavRig):
    """A runtime with the base and navigation over an emulated base, stepped in lock-step."""

    def __init__(self, **api: Any) -> None:
        cfg = load_config()
        super().__init__(dataclasses.replace(cfg, api=dataclasses.replace(
            cfg.api, request_port=0, state_port=0, estop_port=0, **api)), "move-to")
        self.max_cmd_mps = 0.0

    def on_output(self, speed_mps: float) -> None:
        self.max_cmd_mps = max(self.max_cmd_mps, speed_mps)

    def run(self, seconds: float, until: Callable[[], bool] | None = None) -> float:
        end = self.clock.t + seconds
        while self.clock.t < end:
            self.tick()
            if until is not None and until():
                break
        return self.clock.t

    def enable_base(self) -> None:
        self.run(0.2)  # fresh feedback from every controller, odometry started
        self.rt.enable("base")
        assert self.rt.supervisor.state("base") is State.ENABLED

    def nav(self) -> dict[str, Any]:
        nav: dict[str, Any] = self.rt.state()["nav"]
        return nav

    def link_state_nav_status(self) -> str:
        nav = link_for(self.rt, self.cfg).state().nav
        assert nav is not None
        return nav.status

    def truth(self) -> SE2:
        p = self.plant.pose
        return SE2(p.x_m, p.y_m, p.yaw_rad)



@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    try:
        yield r
    finally:
        r.close()


def _speed(rig: Rig) -> float:
    tw = rig.plant.twist_body
    return math.hypot(tw.vx_mps, tw.vy_mps)


def test_a_move_to_drives_the_base_as_navigation_and_an_estop_ends_it(rig: Rig) -> None:
    """A second of driving (the default suite); arriving is the slow test below's."""
    rig.enable_base()
    start = rig.truth()
    rig.rt.move_to(SE2(0.5, 0.2, 0.0), "base")  # a delta: composed on the odometry
    nav = rig.nav()
    assert (nav["mode"], nav["phase"], nav["frame"]) == ("move_to", "moving", "odom")
    rig.run(0.8)
    # The command is the navigation's: its slot in the supervisor, none from teleop.
    slots = rig.rt.supervisor._subs["base"].slots
    assert Source.NAVIGATION in slots and Source.TELEOP not in slots
    moved = start.inverse().compose(rig.truth())
    assert moved.x > 0.05 and 0.3 < moved.y / moved.x < 0.5  # toward the target (0.5, 0.2)
    assert _speed(rig) > 0.1
    assert rig.max_cmd_mps <= rig.cfg.base.nav_v_max_mps + 1e-9  # the supervisor's nav cap
    # E-stopped on the way: the move ends, and after reset + enable nothing resumes.
    rig.rt.request_estop("test")
    rig.run(0.05)
    assert rig.nav()["mode"] == "" and "estopped" in rig.nav()["stop_reason"]
    rig.rt.reset()
    rig.run(0.3)
    rig.rt.enable("base")
    x = rig.truth().x
    rig.run(0.3)
    assert abs(rig.truth().x - x) < 0.005 and _speed(rig) < 0.01  # nothing resumed
    # Through the network interface's link: a goal needs the base enabled.
    rig.rt.disable("base")
    with pytest.raises(CommandError) as e:
        link_for(rig.rt, rig.cfg).navigate("navigator", "move_to", 0.2, 0.0, 0.0, "base")
    assert e.value.subsystem == "base" and e.value.field == "state"


@pytest.mark.slow  # ~8 s of simulated driving: the controller's approach to 15 mm is slow
def test_a_delta_move_to_arrives_within_the_trackers_tolerances(rig: Rig) -> None:
    rig.enable_base()
    start = rig.truth()
    target = rig.rt.move_to(SE2(0.25, 0.1, 0.3), "base")
    rig.run(10.0, until=lambda: rig.rt._move_phase == "arrived")
    assert rig.nav()["phase"] == "arrived", rig.nav()
    assert rig.rt.state()["nav"]["goal"]["x_m"] == pytest.approx(target.x)
    rig.run(0.5)
    odom = rig.rt.odometry_pose
    tol = rig.cfg.nav.tracker
    assert math.hypot(odom.x - target.x, odom.y - target.y) <= tol.pos_tolerance_m + 0.005
    assert abs(odom.theta - target.theta) <= tol.yaw_tolerance_rad + 0.01
    truth = start.inverse().compose(rig.truth())  # the plant's own motion (wheel slip)
    assert math.hypot(truth.x - 0.25, truth.y - 0.1) < 0.02 and abs(truth.theta - 0.3) < 0.02
    assert rig.max_cmd_mps <= rig.cfg.base.nav_v_max_mps + 1e-9
    assert _speed(rig) < 0.01  # at rest, and no more commands: the move is over
    assert rig.link_state_nav_status() == "reached"


def _navigation_only() -> tuple[RobotRuntime, Any]:
    cfg = load_config()
    cfg = dataclasses.replace(cfg, api=dataclasses.replace(
        cfg.api, request_port=0, state_port=0, estop_port=0, lease_timeout_s=0.3))
    rt = RobotRuntime(cfg, subsystems=(), nav=NavSetup.from_config(cfg),
                      endpoints=Endpoints(None, None, {}, None))
    return rt, cfg


def test_move_to_and_navigate_to_replace_each_other_and_a_cancel_ends_either() -> None:
    rt, cfg = _navigation_only()
    link = link_for(rt, cfg)
    try:
        link.navigate("navigator", "navigate_to", 1.0, 0.0, 0.0)
        assert rt.state()["nav"]["mode"] == "navigate_to"
        link.navigate("navigator", "move_to", 0.5, 0.0, 0.2, "odom")
        nav = rt.state()["nav"]
        assert rt.nav_stack.navigator.goal is None  # the planned goal is gone
        assert (nav["mode"], nav["phase"], nav["frame"]) == ("move_to", "moving", "odom")
        assert nav["goal"]["x_m"] == pytest.approx(0.5)
        assert link.state().nav.status == "driving"  # type: ignore[union-attr]
        link.navigate("navigator", "navigate_to", 1.0, 0.0, 0.0)  # replaces the move_to
        assert rt.state()["nav"]["mode"] == "navigate_to" and rt._move is None
        link.navigate("navigator", "move_to", 0.0, 0.0, 0.0, "map")
        assert rt.state()["nav"]["frame"] == "map"
        link.cancel_navigation()
        nav = rt.state()["nav"]
        assert (nav["mode"], nav["phase"], nav["stop_reason"]) == ("", "idle", "cancelled")
        for bad, field in (((0.2, 0.0, 0.0, "world"), "frame"),
                           ((math.inf, 0.0, 0.0, "map"), "x_m"),
                           ((0.0, math.nan, 0.0, "base"), "y_m")):
            with pytest.raises(CommandError) as e:
                link.navigate("navigator", "move_to", *bad)
            assert e.value.field == field
        assert rt.state()["nav"]["mode"] == ""  # a refused goal changes nothing
    finally:
        rt.stop()


def test_a_lease_that_expires_or_stops_cancels_its_move_to() -> None:
    """The real server and client: a client's move_to, then the client goes silent; the lease
    expires and the move ends. A client's stop of "nav" ends it too."""
    rt, cfg = _navigation_only()
    server = api_for(rt, cfg)
    try:
        server.start()
        ports = {k: int(v.rsplit(":", 1)[1]) for k, v in server.endpoints.items()}
        with RobotClient("127.0.0.1", ports=ports, timeout_s=2.0) as c:
            c.acquire("cli", ["nav"])
            with pytest.raises(RefusedError) as e:
                c.base_move_to(0.5, 0.0, 0.0, "sideways")  # the wire knows no such frame
            assert e.value.field == "frame"
            r = c.base_move_to(1.0, 0.0, 0.0, "base")
            s = c.wait_for(lambda s: s.stamp_s >= r.robot_stamp_s and s.nav is not None
                           and s.nav.mode == "move_to", 2.0, "the move in the state")
            assert s.nav is not None and (s.nav.status, s.nav.frame) == ("driving", "odom")
            c.stop(["nav"])
            assert rt.state()["nav"]["mode"] == ""
            c.release()
            c.acquire("cli", ["nav"], renew=False)  # a client that then goes silent
            c.base_move_to(0.3, 0.0, 0.0, "odom")
            assert rt.state()["nav"]["mode"] == "move_to"
            end = time.monotonic() + 3.0
            while rt.state()["nav"]["mode"] == "move_to" and time.monotonic() < end:
                time.sleep(0.01)
            assert rt.state()["nav"]["mode"] == ""
            assert any("expired" in text for _, text in server.events)
            c.lease = ""  # gone already
    finally:
        server.stop()
        rt.stop()


def test_without_navigation_move_to_is_refused_naming_it() -> None:
    cfg = load_config()
    rt = RobotRuntime(cfg, subsystems=(), endpoints=Endpoints(None, None, {}, None))
    try:
        with pytest.raises(CommandError) as e:
            link_for(rt, cfg).navigate("navigator", "move_to", 0.1, 0.0, 0.0, "base")
        assert e.value.field == "move_to" and "no navigation" in str(e.value)
    finally:
        rt.stop()


@pytest.mark.slow  # seconds of real time: the base driven by `yor goto` until it arrives
def test_yor_goto_drives_the_base_with_move_to_and_waits_for_this_goal(
        tmp_path: Any, capsys: pytest.CaptureFixture[str]) -> None:
    import json
    import re
    import threading

    from yor_host.cli import main
    from yor_host.config import default_config_path

    # A lease of 2 s (robot.toml: 0.5): the stepping thread shares this interpreter with the
    # server's, and on a loaded machine a renewal may wait its turn that long.
    rig = Rig(lease_timeout_s=2.0)
    server = api_for(rig.rt, rig.cfg)
    stop = threading.Event()

    def paced() -> None:  # the lock-step rig at real time (the lease's clock is the rig's)
        w0, s0 = time.monotonic(), rig.clock.t
        while not stop.is_set():
            rig.tick()
            ahead = (rig.clock.t - s0) - (time.monotonic() - w0)
            time.sleep(max(ahead, 0.0))  # at least a turn for the server's thread

    try:
        rig.enable_base()
        server.start()
        text = default_config_path().read_text()
        for name, endpoint in server.endpoints.items():
            text, n = re.subn(rf"(?m)^{name}_port = \d+$",
                              f"{name}_port = {endpoint.rsplit(':', 1)[1]}", text)
            assert n == 1
        config = tmp_path / "robot.toml"
        config.write_text(text)
        stepper = threading.Thread(target=paced, daemon=True)
        stepper.start()
        start = rig.truth()
        rc = main(["goto", "0.1", "0.05", "0.2", "--frame", "base", "--wait", "30", "--json",
                   "--config", str(config)])
        obj = json.loads(capsys.readouterr().out)
        assert rc == 0 and obj["ok"], (obj["nav"], server.events[-4:])
        assert obj["nav"]["mode"] == "move_to" and obj["nav"]["frame"] == "odom"
        moved = start.inverse().compose(rig.truth())
        assert math.hypot(moved.x - 0.1, moved.y - 0.05) < 0.02 and abs(moved.theta - 0.2) < 0.03
        # The previous goal's "reached" is not this one's: a second goal is waited for.
        rc = main(["goto", "0.0", "0.0", "0.0", "--frame", "odom", "--wait", "30", "--json",
                   "--config", str(config)])
        obj = json.loads(capsys.readouterr().out)
        assert rc == 0 and obj["ok"], (obj["nav"], server.events[-4:])
        assert math.hypot(rig.rt.odometry_pose.x, rig.rt.odometry_pose.y) < 0.02
        with pytest.raises(SystemExit) as usage:  # --plan plans in the map frame
            main(["goto", "1", "0", "--plan", "--frame", "base", "--config", str(config)])
        assert usage.value.code == 2
    finally:
        stop.set()
        server.stop()
        rig.close()
