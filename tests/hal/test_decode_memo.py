"""The drivers' repeat shortcuts keep their values: a SPARK status payload equal to the previous
one is not decoded again (yor_host.hal.spark), a PiPER MIT command equal to the previous one is
not encoded again (yor_host.hal.piper); a changed payload or command is, every time."""

from __future__ import annotations

import itertools
import math
import random
from dataclasses import fields

import can
import pytest

from yor_host.hal import spark_frames as sf
from yor_host.hal.canbus import open_bus
from yor_host.hal.piper import PiperDriver, PiperError
from yor_host.hal.spark import SparkBus, SparkController

_names = itertools.count()
LIMITS = [(-2.6, 2.6), (0.0, 3.14), (-2.7, 0.0), (-1.74, 1.74), (-1.22, 1.22), (-2.09, 2.09)]
HOT = {"STATUS_0": "status0", "STATUS_1": "status1", "STATUS_2": "primary_encoder",
       "STATUS_5": "duty_cycle_encoder"}


def _values(v: object) -> dict[str, object]:
    """A stamped value's fields but its stamp and sequence."""
    return {f.name: getattr(v, f.name) for f in fields(v)  # type: ignore[arg-type]
            if f.name not in ("arrival_s", "seq")}


def test_spark_status_payloads_repeated_or_changed_give_what_a_fresh_decode_gives() -> None:
    bus = can.Bus(interface="virtual", channel=f"test_decode_memo_{next(_names)}")
    try:
        ctrl = SparkController(SparkBus(bus), 7)
        rnd = random.Random(3)
        payloads = {n: [bytes(rnd.getrandbits(8) for _ in range(sf.FRAMES.frame(n).length))
                        for _ in range(3)] for n in HOT}
        for k in range(400):
            name = rnd.choice(sorted(HOT))
            data = rnd.choice(payloads[name])  # repeats and changes, in any order
            assert ctrl.handle(sf.FRAMES.frame(name), data, 0.01 * k)
            got = getattr(ctrl.status, HOT[name])
            fresh_bus = can.Bus(interface="virtual", channel=f"test_decode_memo_{next(_names)}")
            try:
                fresh = SparkController(SparkBus(fresh_bus), 7)
                assert fresh.handle(sf.FRAMES.frame(name), data, 0.0)
                assert _values(got) == _values(getattr(fresh.status, HOT[name])), (name, data)
            finally:
                fresh_bus.shutdown()
            assert (got.arrival_s, got.seq) == (0.01 * k, k + 1)
            assert ctrl.status.last_frame_s == 0.01 * k
        assert not ctrl.handle(sf.FRAMES.frame("STATUS_0"), b"\x00\x01", 5.0)  # short: refused
        assert ctrl.decode_errors == 1 and ctrl.rx_seq == 400
    finally:
        bus.shutdown()


def test_a_repeated_mit_command_keeps_its_clamps_and_a_nan_after_it_is_still_refused() -> None:
    url = f"virtual:test_decode_memo_{next(_names)}"
    host, arm = open_bus(url), open_bus(url)
    try:
        drv = PiperDriver(host, "left", LIMITS)  # mit_refresh_s = 0: every command goes out
        hold = ([0.1, 0.2, -0.3, 0.4, -0.5, 0.6], [0.0] * 6, [900.0] * 6, [1.0] * 6,
                [0.0, 2.0, 1.0, 0.0, 0.0, 0.0])  # kp above its field: clamped on every joint
        first = drv.send_mit(0.0, *hold)
        frames = [arm.recv(timeout=1.0) for _ in range(6)]
        assert len(first) == 6 and all(c is not None for c in frames)
        again = drv.send_mit(0.005, *hold)
        assert again == first and drv.last_clamps == first
        assert [bytes(m.data) for m in (arm.recv(timeout=1.0) for _ in range(6))  # type: ignore[union-attr]
                ] == [bytes(m.data) for m in frames]  # type: ignore[union-attr]
        again.clear()  # the caller's copy: the next repeat still reports every clamp
        assert drv.send_mit(0.01, *hold) == first
        for _ in range(6):
            arm.recv(timeout=1.0)
        bad = (hold[0], hold[1], hold[2], hold[3], [0.0, math.nan, 1.0, 0.0, 0.0, 0.0])
        with pytest.raises(PiperError, match="joint 2 tau_ff"):
            drv.send_mit(0.015, *bad)
        assert arm.recv(timeout=0.05) is None  # nothing sent
        with pytest.raises(PiperError, match="joint 2 tau_ff"):
            drv.send_mit(0.02, *bad)  # not taken from a cache either
    finally:
        host.shutdown()
        arm.shutdown()
