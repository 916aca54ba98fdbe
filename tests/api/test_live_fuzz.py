"""Slow: random bytes and mutated messages at a live server's sockets: it stays up, nothing
moves."""

from __future__ import annotations

import random

import msgspec
import pytest
import zmq
from api_rig import LiftRobot
from yor_client import messages as m
from yor_client.client import RobotClient


@pytest.mark.slow
def test_fuzz_the_live_router_socket() -> None:
    rng = random.Random(11)
    with LiftRobot().start(home=True) as r:
        with RobotClient(**r.client_kwargs()) as owner:
            owner.enable(["lift"])  # enabled and still: any motion frame would be the fuzz's
        frames_before = r.motion_frame_count
        ctx = zmq.Context.instance()
        d = ctx.socket(zmq.DEALER)
        d.linger = 0
        d.connect(r.server.endpoints["request"])
        e = ctx.socket(zmq.DEALER)
        e.linger = 0
        e.connect(r.server.endpoints["estop"])
        template = msgspec.msgpack.decode(m.encode(m.LiftVelocity(
            seq=1, stamp_s=0.0, lease="nope", v_mps=0.01))[0])
        answered = 0
        for i in range(20000):
            kind = rng.random()
            if kind < 0.4:
                frames = [rng.randbytes(rng.randint(0, 300)) for _ in range(rng.randint(1, 5))]
            else:
                h = dict(template)
                key = rng.choice([*h, "extra"])
                h[key] = rng.choice([None, True, -1, 2**63, 1e308, float("nan"), "x" * 70,
                                     b"\x00", [1.0] * 7, {"frame": 1}])
                frames = [msgspec.msgpack.encode(h)]
            sock = e if i % 10 == 0 else d
            sock.send_multipart(frames)
            if sock.poll(1000):
                reply = m.decode_reply(sock.recv_multipart())
                assert reply.status == "refused"
                answered += 1
        d.close()
        e.close()
        assert answered == 20000  # every request answered
        with RobotClient(**r.client_kwargs()) as c:  # still up
            assert c.state().subsystems["lift"].state == "enabled"
        assert r.motion_frame_count == frames_before  # nothing moved
        assert not r.supervisor.estop.latched
