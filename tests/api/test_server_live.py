"""A live server on 127.0.0.1 in front of a real supervisor and the real lift (lock-step firmware
and plant, paced to wall time), driven through RobotClient."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator

import pytest
import zmq
from api_rig import LiftRobot
from yor_client import messages as m
from yor_client.client import RobotClient
from yor_client.errors import ClientError, ClientTimeout, RefusedError
from yor_client.lerobot import YorRobot


@pytest.fixture(scope="module")
def robot() -> Iterator[LiftRobot]:
    with LiftRobot(lease_timeout_s=0.3).start(home=True) as r:
        yield r


@pytest.fixture()
def ready(robot: LiftRobot) -> LiftRobot:
    """The robot reset (no e-stop, lift disabled) and every lease gone."""
    time.sleep(0.15)  # one reset is one press: not within reset_release_s of the last one
    with RobotClient(**robot.client_kwargs()) as c:
        c.reset("cli")
    robot.server.leases.clear()
    return robot


def _plant_moving(r: LiftRobot) -> bool:
    return abs(r.sim.plant.velocity_mps) > 1e-4


def test_a_command_is_accepted_and_reaches_the_device(ready: LiftRobot) -> None:
    r = ready
    with RobotClient(**r.client_kwargs()) as c:
        state = c.state()
        assert state.subsystems["lift"].state == "disabled"
        assert state.lift is not None and state.lift.homed
        c.acquire("cli", ["lift"])
        c.enable(["lift"])
        before = r.motion_frames.get("move", 0)
        start = r.sim.plant.position_m
        reply = c.lift_height(0.63)
        assert reply.ok and reply.lease == c.lease
        s = c.wait_for(lambda s: s.lift is not None and s.lift.moving, 2.0, "the lift moving")
        assert s.subsystems["lift"].state == "enabled"
        assert r.motion_frames["move"] == before + 1  # one MOVE frame on the wire (a target)
        c.wait_for(lambda s: s.lift is not None and not s.lift.moving
                   and abs(s.lift.height_m - 0.63) < 0.002, 5.0, "the lift at 0.63 m")
        travel = r.cfg.lift.height_to_travel_m(0.63)
        assert r.sim.plant.position_m == pytest.approx(travel, abs=0.002)  # the plant's truth
        assert r.sim.plant.position_m > start + 0.02
    # Leaving the client: stop and release; the lease is gone.
    assert not r.server.leases


def test_a_refused_command_names_field_and_limit_and_sends_nothing(ready: LiftRobot) -> None:
    r = ready
    with RobotClient(**r.client_kwargs()) as c:
        c.acquire("cli", ["lift"])
        c.enable(["lift"])
        frames = r.motion_frame_count
        with pytest.raises(RefusedError) as e:
            c.lift_height(1.5)
        assert (e.value.subsystem, e.value.field) == ("lift", "height_m")
        assert "lift.operating_height_max_m" in e.value.limit and e.value.value == "1.5"
        with pytest.raises(RefusedError) as e2:  # not in the lease
            c.base_velocity(0.1, 0, 0)
        assert e2.value.field == "subsystem"
        seq = c._next()["seq"]
        c.request(m.LiftHeight(seq=seq, stamp_s=time.monotonic(), lease=c.lease, height_m=0.64))
        with pytest.raises(RefusedError) as e3:  # the same seq again: a replay
            c.request(m.LiftHeight(seq=seq, stamp_s=time.monotonic(), lease=c.lease,
                                   height_m=0.64))
        assert e3.value.field == "seq" and "replay" in e3.value.limit
        with pytest.raises(RefusedError) as e4:  # held back 2 s (or replayed late): stale
            c.request(m.LiftHeight(seq=c._next()["seq"], stamp_s=time.monotonic() - 2.0,
                                   lease=c.lease, height_m=0.7))
        assert e4.value.field == "stamp_s" and "older than" in e4.value.limit
        time.sleep(0.15)
        assert r.motion_frame_count == frames + 1  # only the one accepted target went out
        c.stop()


def test_an_expired_lease_brings_the_lift_to_its_stop(ready: LiftRobot) -> None:
    r = ready
    c = RobotClient(**r.client_kwargs()).connect()
    try:
        lease_s = 0.5  # longer than the supervisor's 0.25 s command watchdog, by a margin
        c.acquire("cli", ["lift"], timeout_s=lease_s, renew=False)  # a client then silent
        c.enable(["lift"])
        # 10 mm/s: under the homing speed, the firmware's cap above the travel explored so far.
        c.lift_velocity(0.01)
        t_cmd = time.monotonic()
        c.wait_for(lambda s: s.lift is not None and s.lift.velocity_mps > 0.007, 2.0, "rising")
        # The standing velocity is re-submitted while the lease lives (past the supervisor's
        # 0.25 s command watchdog)...
        time.sleep(max(0.0, t_cmd + 0.35 - time.monotonic()))
        assert _plant_moving(r) and c.lease in r.server.leases
        # ... and the lease's expiry stops it.
        c.wait_for(lambda s: s.lift is not None and not s.lift.moving
                   and abs(s.lift.velocity_mps) < 1e-3, 2.0, "the lift stopped")
        took = time.monotonic() - t_cmd
        assert c.lease not in r.server.leases
        assert any("expired" in text for _, text in r.server.events)
        assert lease_s <= took <= lease_s + 0.6, took  # lease timeout + the lift's stop
        assert not _plant_moving(r)
        with pytest.raises(RefusedError, match="expired"):
            c.lift_velocity(0.02)
    finally:
        c.close()


def test_estop_from_a_second_client_and_reset_only_by_an_operator(ready: LiftRobot) -> None:
    r = ready
    with RobotClient(**r.client_kwargs()) as a, RobotClient(**r.client_kwargs()) as b:
        a.acquire("cli", ["lift"])
        a.enable(["lift"])
        a.lift_velocity(0.02)
        a.wait_for(lambda s: s.lift is not None and s.lift.moving, 2.0, "moving")
        assert b.estop("test").ok  # no lease needed
        s = b.wait_for(lambda s: s.estopped, 1.0, "the e-stop")
        assert s.subsystems["lift"].state == "estopped" and "test" in s.estop_reason
        b.wait_for(lambda s: s.lift is not None and not s.lift.moving, 2.0, "stopped")
        with pytest.raises(RefusedError) as e:
            b.reset("policy")
        assert e.value.field == "source" and "operator" in e.value.limit
        assert r.supervisor.estop.latched
        with pytest.raises(RefusedError, match="not enabled"):
            a.lift_velocity(0.02)
        time.sleep(0.15)  # a new press: not within reset_release_s of the fixture's reset
        assert b.reset("cli").ok
        s = b.wait_for(lambda s: not s.estopped, 1.0, "the reset")
        assert s.subsystems["lift"].state == "disabled"
        a.enable(["lift"])
        time.sleep(0.1)  # nothing resumes by itself after the reset
        assert not _plant_moving(r)


def test_lease_rules(ready: LiftRobot) -> None:
    with RobotClient(**ready.client_kwargs()) as a, RobotClient(**ready.client_kwargs()) as b:
        a.acquire("cli", ["lift"])
        with pytest.raises(RefusedError, match="already leased"):
            b.acquire("teleop", ["lift"])  # same supervisor source
        b.acquire("policy", ["lift"])  # another source: the supervisor arbitrates
        with pytest.raises(RefusedError) as e:
            RobotClient.acquire(b, "nobody", ["lift"])
        assert e.value.field == "source"
        with pytest.raises(RefusedError) as e:
            a.request(m.LeaseAcquire(seq=a._next()["seq"], stamp_s=0.0, source="cli",
                                     subsystems=["base"]))
        assert e.value.field == "subsystems"
        with pytest.raises(RefusedError) as e:
            a.request(m.LeaseAcquire(seq=a._next()["seq"], stamp_s=0.0, source="teleop",
                                     subsystems=["lift"], timeout_s=100.0))
        assert e.value.field == "timeout_s" and "lease_timeout_max_s" in e.value.limit


def test_malformed_requests_get_a_refusal_and_the_server_stays_up(ready: LiftRobot) -> None:
    r = ready
    ctx = zmq.Context.instance()
    d = ctx.socket(zmq.DEALER)
    d.linger = 0
    d.connect(r.server.endpoints["request"])
    try:
        for frames in ([b"\x00\xff\xfe"], [b"x"] * 40, m.encode(m.LiftHeight(
                seq=1, stamp_s=0.0, lease="zz", height_m=0.7))):
            d.send_multipart(frames)
            assert d.poll(1000)
            reply = m.decode_reply(d.recv_multipart())
            assert reply.status == "refused" and (reply.field or reply.message)
    finally:
        d.close()
    # Raw TCP garbage at the socket: the connection is dropped, nothing else.
    host, port = r.server.endpoints["request"].removeprefix("tcp://").rsplit(":", 1)
    with socket.create_connection((host, int(port)), timeout=1.0) as s:
        s.sendall(bytes(range(256)) * 4)
    with RobotClient(**r.client_kwargs()) as c:
        assert c.state().subsystems["lift"].state == "disabled"


def test_the_lerobot_shape_over_the_live_robot(ready: LiftRobot) -> None:
    robot = YorRobot(RobotClient(**ready.client_kwargs()), source="cli", subsystems=["lift"])
    assert robot.action_features == {"lift.height_m": float}
    assert "arm_left.q0" in robot.observation_features
    robot.connect()
    try:
        assert robot.is_connected
        robot.client.enable(["lift"])
        obs = robot.get_observation()
        assert set(obs) == set(robot.observation_features)
        assert obs["lift.height_m"] == pytest.approx(ready.driver.telemetry.height_m, abs=1e-3)
        assert robot.send_action({"lift.height_m": 0.64}) == {"lift.height_m": 0.64}
        with pytest.raises(ClientError, match="unknown action"):
            robot.send_action({"base.vx_mps": 1.0})
        robot.client.wait_for(lambda s: s.lift is not None and s.lift.moving, 2.0, "moving")
    finally:
        robot.disconnect()
    assert not robot.is_connected and not ready.server.leases


def test_state_stream_rate(ready: LiftRobot) -> None:
    with RobotClient(**ready.client_kwargs()) as c:
        first = c.state()
        time.sleep(0.5)
        last = c.state(newer_than=first.seq)
        rate = (last.seq - first.seq) / (last.stamp_s - first.stamp_s)
        assert rate >= 90.0, rate  # configured at 100 Hz


def test_a_renewal_refused_for_another_reason_keeps_the_lease_renewed(ready: LiftRobot) -> None:
    """One renewal refused as stale (a client stalled for a moment) must not end the client's
    renewals: the lease outlives many of its timeouts and commands are still accepted."""
    r = ready
    c = RobotClient(**r.client_kwargs()).connect()
    try:
        c.acquire("cli", ["lift"], timeout_s=0.3)
        real = c._next
        calls = {"n": 0}

        def stale_once() -> dict[str, object]:
            d = real()
            calls["n"] += 1
            if calls["n"] == 1:  # the first renewal: stamped 10 s before the lease's freshest
                d["stamp_s"] = float(d["stamp_s"]) - 10.0  # type: ignore[arg-type]
            return d

        c._next = stale_once  # type: ignore[method-assign]
        time.sleep(1.2)  # four lease timeouts
        assert isinstance(c.renew_error, RefusedError) and c.renew_error.field != "lease"
        assert calls["n"] >= 4
        assert c.lease in r.server.leases
        assert c.stop().status == "accepted"  # the lease is live
    finally:
        c.close()


def test_a_busy_runtime_skips_state_messages_with_one_warning_not_a_trace_per_tick(
        ready: LiftRobot, caplog: pytest.LogCaptureFixture) -> None:
    """The runtime holding its lock past the reply bound (a device connecting) costs state
    messages, counted, said once -- not a traceback every 10 ms -- and the stream comes back."""
    r = ready
    skipped = r.server.stats["skipped_busy"]
    with caplog.at_level("WARNING", logger="yor_host.api.server"):
        with r.lock:
            time.sleep(0.5)  # ten times the 50 ms bound: several ticks find the lock held
        with RobotClient(**r.client_kwargs()) as c:
            c.state()  # the stream is back
    assert r.server.stats["skipped_busy"] >= skipped + 2
    said = [rec for rec in caplog.records if rec.name == "yor_host.api.server"]
    assert len([x for x in said if "state message skipped" in x.getMessage()]) <= 1
    assert not [x for x in said if x.exc_info or "state tick failed" in x.getMessage()]


def test_a_wait_on_the_state_that_never_holds_says_so_not_no_reply(ready: LiftRobot) -> None:
    """The state stream flowed and the condition never held: "not reached", with the count of
    states seen -- not "no reply", which sends a user looking for a dead server."""
    with RobotClient(**ready.client_kwargs()) as c:
        with pytest.raises(ClientTimeout) as e:
            c.wait_for(lambda s: False, 0.3, "the impossible")
    assert e.value.states_seen >= 5  # 100 Hz for 0.3 s, loosely
    assert str(e.value).startswith("the impossible: not reached within 0.300 s (")
    assert "no reply" not in str(e.value)


def test_a_wait_on_a_silent_state_stream_is_no_reply() -> None:
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ports = {"request": port, "state": port, "estop": port}
    c = RobotClient("127.0.0.1", ports=ports, timeout_s=0.1).connect()
    try:
        with pytest.raises(ClientTimeout, match=r"^state up: no reply from .* within 0\.300 s$"):
            c.wait_for(lambda s: True, 0.3, "state up")
    finally:
        c.close()
