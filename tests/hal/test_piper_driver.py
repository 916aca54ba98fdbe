"""PiPER driver (yor_host.hal.piper) on a python-can virtual bus: feedback, ages, commands."""

from __future__ import annotations

import itertools
import math
import struct
from collections.abc import Iterator

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from yor_host.hal import piper_frames as pf
from yor_host.hal.canbus import open_bus
from yor_host.hal.piper import GROUPS, PiperDriver, PiperError

_names = itertools.count()
LIMITS = [(-2.6, 2.6), (0.0, 3.14), (-2.7, 0.0), (-1.74, 1.74), (-1.22, 1.22), (-2.09, 2.09)]


class Rig:
    """A driver on one endpoint of a virtual channel; ``arm`` is the other endpoint."""

    def __init__(self) -> None:
        url = f"virtual:test_piper_driver_{next(_names)}"
        self.host_bus = open_bus(url)
        self.arm = open_bus(url)
        self.drv = PiperDriver(self.host_bus, "left", LIMITS)

    def send(self, enc: pf.Encoded) -> None:
        self.arm.send(enc.message())

    def sent(self) -> list[can.Message]:
        out = []
        while (m := self.arm.recv(timeout=0.0)) is not None:
            out.append(m)
        return out

    def full_feedback(self, q: list[float], enabled: bool = True) -> None:
        self.send(pf.encode_arm_status())
        for k in range(3):
            self.send(pf.encode_joint_feedback(2 * k + 1, q[2 * k], q[2 * k + 1]))
        for m in range(1, 7):
            self.send(pf.encode_high_speed(m, 0.1 * m, -0.2 * m, q[m - 1]))
            self.send(pf.encode_low_speed(m, 24.0, 30, 35, pf.low_speed_status_bits(enabled)))

    def close(self) -> None:
        self.host_bus.shutdown()
        self.arm.shutdown()


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    yield r
    r.close()


Q = [0.1, 1.0, -1.2, 0.3, -0.4, 0.5]


def test_state_updates_from_feedback(rig: Rig) -> None:
    d = rig.drv
    assert all(math.isnan(v) for v in d.state.q) and d.state.enabled == [False] * 6
    rig.full_feedback(Q)
    assert d.service(1.0) == 1 + 3 + 12
    assert d.state.q == pytest.approx(Q, abs=1e-5)
    assert d.state.qd == pytest.approx([0.1 * m for m in range(1, 7)])
    assert d.state.current == pytest.approx([-0.2 * m for m in range(1, 7)])
    assert d.state.enabled == [True] * 6 and d.state.all_enabled
    assert d.state.arm_status_name == "NORMAL" and d.state.errors() == []
    lo = d.state.low_speed[2]
    assert lo is not None and lo.voltage == pytest.approx(24.0) and lo.motor_temp_c == 35
    assert d.stats.rx_frames == 16 and d.stats.foreign_frames == 0


def test_enabled_bit_and_errors_tracked(rig: Rig) -> None:
    rig.full_feedback(Q)
    faulted = pf.low_speed_status_bits(False, driver_error=True)
    rig.send(pf.encode_low_speed(4, 24.0, 30, 35, faulted))
    rig.send(pf.encode_arm_status(arm_status=pf.ArmStatus.COLLISION,
                                  joint_comm_error=[False, False, True]))
    rig.drv.service(1.0)
    st = rig.drv.state
    assert st.enabled == [True, True, True, False, True, True]
    assert not st.all_enabled and st.any_enabled
    assert st.arm_status == pf.ArmStatus.COLLISION and st.err_code == 0x0004
    assert st.errors() == ["arm status COLLISION", "joint 3 communication error",
                           "motor 4 driver_error"]


def test_staleness_per_frame_group(rig: Rig) -> None:
    d = rig.drv
    assert d.is_stale(0.0, 1.0)  # nothing ever arrived
    assert all(math.isinf(a) for a in d.ages(0.0).values())
    rig.full_feedback(Q)
    d.service(10.0)
    assert not d.is_stale(10.05, 0.1)
    assert d.age(10.05, "joints") == pytest.approx(0.05)
    assert d.stale_groups(10.05, 0.1) == []
    assert d.is_stale(10.05, 0.1, groups=("gripper",))  # never sent
    # Only joints 1/2 keep coming: the joint group is as old as its stalest frame.
    rig.send(pf.encode_joint_feedback(1, 0.0, 0.0))
    d.service(10.5)
    assert d.state.frame_age(10.5, 0x2A5) == 0.0
    assert d.age(10.5, "joints") == pytest.approx(0.5)
    assert set(d.stale_groups(10.5, 0.1)) == {"status", "joints", "high_speed", "low_speed"}
    assert d.is_stale(10.5, 0.1)
    assert set(GROUPS) >= {"status", "joints", "high_speed", "low_speed"}


def test_foreign_and_bad_frames_counted(rig: Rig) -> None:
    rig.arm.send(can.Message(arbitration_id=0x2A5, data=b"\x00" * 4, is_extended_id=False))
    rig.arm.send(can.Message(arbitration_id=0x123, data=b"\x00" * 8, is_extended_id=False))
    rig.arm.send(can.Message(arbitration_id=0x2A5, data=b"\x00" * 8, is_extended_id=True))
    assert rig.drv.service(1.0) == 3
    assert rig.drv.stats.bad_frames == 1 and rig.drv.stats.foreign_frames == 2
    assert math.isnan(rig.drv.state.q[0]) and rig.drv.is_stale(1.0, 10.0)


def test_service_never_blocks_on_empty_bus(rig: Rig) -> None:
    assert rig.drv.service(0.0) == 0


def test_send_mit_six_frames_ids_and_checksums(rig: Rig) -> None:
    q_ref = [0.1, 0.2, -0.3, 0.4, -0.5, 0.6]
    clamps = rig.drv.send_mit(2.0, q_ref, [0.0] * 6, [30.0] * 6, [1.0] * 6,
                              [0.0, 9.0, 0.0, 0.0, 0.0, -8.5])
    frames = rig.sent()
    assert [m.arbitration_id for m in frames] == list(range(0x15A, 0x160))
    assert all(m.dlc == 8 and not m.is_extended_id for m in frames)
    cmds = [pf.decode_mit(m.arbitration_id, bytes(m.data)) for m in frames]
    assert all(c.checksum_ok for c in cmds)
    assert all((m.data[7] & 0x0F) == pf.mit_checksum(m.data) for m in frames)
    assert [c.q for c in cmds] == pytest.approx(q_ref, abs=pf.MIT_FIELDS["q"].resolution)
    assert cmds[1].tau == pytest.approx(8.0) and cmds[5].tau == pytest.approx(-8.0)
    assert [(c.joint, c.field, c.requested, c.sent) for c in clamps] == [
        (2, "tau", 9.0, 8.0), (6, "tau", -8.5, -8.0)]
    assert rig.drv.last_clamps == clamps and rig.drv.stats.tx_frames == 6
    assert rig.drv.last_command_s["mit"] == 2.0


@pytest.mark.parametrize("field_index", range(5))
def test_send_mit_nan_refused_naming_joint_and_field(rig: Rig, field_index: int) -> None:
    cols = [[0.0] * 6 for _ in range(5)]
    cols[field_index][4] = math.nan
    name = ("q_ref", "qd_ref", "kp", "kd", "tau_ff")[field_index]
    with pytest.raises(PiperError, match=rf"left: joint 5 {name} = nan refused"):
        rig.drv.send_mit(0.0, *cols)
    assert rig.sent() == []  # nothing at all went out


def test_send_mit_inf_and_wrong_length_refused(rig: Rig) -> None:
    z = [0.0] * 6
    with pytest.raises(PiperError, match="joint 1 tau_ff"):
        rig.drv.send_mit(0.0, z, z, z, z, [math.inf, 0, 0, 0, 0, 0])
    with pytest.raises(PiperError, match="kp has 5 values"):
        rig.drv.send_mit(0.0, z, z, z[:5], z, z)
    assert rig.sent() == []


def test_enable_disable_frames(rig: Rig) -> None:
    rig.drv.enable(0.0)
    rig.drv.disable(0.1, motor=3)
    en, dis = rig.sent()
    assert (en.arbitration_id, bytes(en.data)) == (0x471, bytes((7, 2, 0, 0, 0, 0, 0, 0)))
    assert (dis.arbitration_id, bytes(dis.data)) == (0x471, bytes((3, 1, 0, 0, 0, 0, 0, 0)))
    assert rig.drv.last_command_s == {"enable": 0.0, "disable": 0.1}


def test_mode_estop_and_gripper_frames(rig: Rig) -> None:
    rig.drv.set_mode_mit(0.0)
    assert rig.drv.set_mode_joint(0.0, 120)[0].sent == 100
    rig.drv.emergency_stop(0.0)
    rig.drv.resume(0.0)
    rig.drv.send_gripper(0.0, 0.03, 1.0)
    mit, joint, stop, resume, grip = rig.sent()
    assert bytes(mit.data)[:4] == bytes((0x01, 0x04, 0, 0xAD))
    assert bytes(joint.data)[:4] == bytes((0x01, 0x01, 100, 0x00))
    assert (stop.arbitration_id, stop.data[0], resume.data[0]) == (0x150, 1, 2)
    g = pf.decode_gripper_command(grip.arbitration_id, bytes(grip.data))
    assert g.width_m == pytest.approx(0.03) and g.effort_nm == pytest.approx(1.0)


def test_joint_targets_clamped_to_driver_limits(rig: Rig) -> None:
    clamps = rig.drv.send_joint_targets(0.0, [3.0, 1.0, 0.5, 0.0, 0.0, 0.0])
    assert [(c.joint, c.sent) for c in clamps] == [(1, 2.6), (3, 0.0)]
    frames = rig.sent()
    assert [m.arbitration_id for m in frames] == [0x155, 0x156, 0x157]
    pairs = [pf.decode_joint_targets(m.arbitration_id, bytes(m.data)) for m in frames]
    q = [v for p in pairs for v in p.q]
    assert q == pytest.approx([2.6, 1.0, 0.0, 0.0, 0.0, 0.0], abs=1e-5)
    with pytest.raises(PiperError, match="joint 2 q_target"):
        rig.drv.send_joint_targets(0.0, [0.0, math.nan, 0, 0, 0, 0])


def test_bad_limits_refused() -> None:
    bus = can.Bus(interface="virtual", channel=f"test_piper_driver_{next(_names)}")
    try:
        with pytest.raises(PiperError, match="joint 2 limits"):
            PiperDriver(bus, "right", [(-1, 1), (1, -1), (-1, 1), (-1, 1), (-1, 1), (-1, 1)])
        with pytest.raises(PiperError, match="need 6"):
            PiperDriver(bus, "right", [(-1, 1)])
    finally:
        bus.shutdown()


class _FailingBus(can.BusABC):
    def __init__(self) -> None:
        super().__init__(channel="fail")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise can.CanOperationError("tx buffer full")

    def _recv_internal(self, timeout: float | None) -> tuple[None, bool]:
        raise can.CanOperationError("bus off")


def test_send_and_receive_failures_counted_not_raised() -> None:
    d = PiperDriver(_FailingBus(), "left", LIMITS)
    assert d.enable(0.0) is False
    d.send_mit(0.0, *([[0.0] * 6] * 5))
    assert d.stats.tx_errors == 7 and "tx buffer full" in d.stats.last_error
    assert d.service(0.0) == 0 and d.stats.rx_errors == 1


HOLD = ([0.1, 0.2, -0.3, 0.4, -0.5, 0.6], [0.0] * 6, [30.0] * 6, [1.0] * 6,
        [0.0, 2.0, 1.0, 0.0, 0.0, 0.0])


def test_an_unchanged_mit_command_is_repeated_only_at_the_refresh_period() -> None:
    r = Rig()
    try:
        r.drv = PiperDriver(r.host_bus, "left", LIMITS, mit_refresh_s=0.1)
        r.drv.send_mit(1.0, *HOLD)
        assert len(r.sent()) == 6
        for k in range(1, 20):  # 5 ms periods, the same command: nothing new on the bus
            r.drv.send_mit(1.0 + 0.005 * k, *HOLD)
        assert r.sent() == [] and r.drv.stats.mit_repeats_skipped == 19
        r.drv.send_mit(1.1, *HOLD)  # the refresh: the six frames again, byte for byte
        again = r.sent()
        assert [m.arbitration_id for m in again] == list(range(0x15A, 0x160))
        changed = (HOLD[0], HOLD[1], HOLD[2], HOLD[3], [0.0, 2.1, 1.0, 0, 0, 0])
        r.drv.send_mit(1.105, *changed)  # any change goes out at once
        assert len(r.sent()) == 6
        r.drv.set_mode_mit(1.11)  # a mode frame may clear the arm's MIT command: resend
        r.sent()
        r.drv.send_mit(1.115, *changed)
        assert len(r.sent()) == 6
        assert r.drv.stats.tx_frames == 6 * 4 + 1
    finally:
        r.close()


def _data(msgs: list[can.Message]) -> list[tuple[int, bytes]]:
    return [(m.arbitration_id, bytes(m.data)) for m in msgs]


def test_one_command_object_sent_every_period_goes_out_as_its_values_do() -> None:
    """A held arm's stop hands the driver one command object every period: read-only, it is
    sent as the same frames (refresh period honoured, clamps reported every time); a
    writeable one changed in place, or other values sent in between, go out as they are."""
    import numpy as np

    def frozen(*cols: list[float]) -> pf.MitCommand:
        arrs = [np.array(c, dtype=np.float64) for c in cols]
        for a in arrs:
            a.flags.writeable = False
        return pf.MitCommand(*arrs)

    r = Rig()
    try:
        r.drv = PiperDriver(r.host_bus, "left", LIMITS, mit_refresh_s=0.1)
        big = (HOLD[0], HOLD[1], HOLD[2], HOLD[3], [0.0, 9.0, 1.0, 0.0, 0.0, 0.0])  # clamped
        cmd = frozen(*big)
        first_clamps = r.drv.send_mit_command(1.0, cmd)
        first = _data(r.sent())
        assert len(first) == 6 and [c.field for c in first_clamps] == ["tau"]
        for k in range(1, 5):
            assert r.drv.send_mit_command(1.0 + 0.005 * k, cmd) == first_clamps
        assert r.sent() == []  # within the refresh: the arm executes these already
        r.drv.send_mit_command(1.1, cmd)
        assert _data(r.sent()) == first  # the refresh, byte for byte
        r.drv.send_mit(1.105, *HOLD)  # other values in between
        assert len(r.sent()) == 6
        r.drv.send_mit_command(1.11, cmd)  # the object again: its own values go out
        assert _data(r.sent()) == first
        loose = pf.MitCommand(*[np.array(c, dtype=np.float64) for c in HOLD])
        r.drv.send_mit_command(1.115, loose)
        before = _data(r.sent())
        loose.tau_ff[1] = 3.0  # writeable: changed in place
        r.drv.send_mit_command(1.12, loose)
        after = _data(r.sent())
        assert len(after) == 6 and after != before
        assert after == _data([pf.to_message(a, d) for a, d in zip(
            pf.ID_MIT_CTRL, pf.encode_mit_arm(*[list(c) for c in (
                loose.q_ref, loose.qd_ref, loose.kp, loose.kd, loose.tau_ff)])[0],
            strict=True)])
    finally:
        r.close()


def test_a_failed_mit_send_is_sent_again_next_period() -> None:
    d = PiperDriver(_FailingBus(), "left", LIMITS, mit_refresh_s=0.1)
    d.send_mit(0.0, *HOLD)
    d.send_mit(0.005, *HOLD)
    assert d.stats.tx_errors == 12 and d.stats.mit_repeats_skipped == 0


@pytest.mark.parametrize("bad", [-0.01, 0.6, math.nan, math.inf])
def test_a_bad_mit_refresh_is_refused_naming_it(bad: float) -> None:
    with pytest.raises(PiperError, match=r"mit_refresh_s = .* must be within 0\.\.0\.5 s"):
        PiperDriver(_FailingBus(), "left", LIMITS, mit_refresh_s=bad)


@settings(max_examples=200, deadline=None)
@given(mdeg=st.lists(st.integers(-(2**31), 2**31 - 1), min_size=6, max_size=6),
       raw=st.lists(st.tuples(st.integers(-32768, 32767), st.integers(-32768, 32767),
                              st.integers(-(2**31), 2**31 - 1)), min_size=6, max_size=6))
def test_driver_state_equals_the_codec_decode(mdeg: list[int],
                                              raw: list[tuple[int, int, int]]) -> None:
    """The driver unpacks joint and high-speed frames itself (the dispatch knows their kind):
    its state must be exactly what the codec's decoders give."""
    bus = can.Bus(interface="virtual", channel=f"test_piper_driver_{next(_names)}")
    d = PiperDriver(bus, "left", LIMITS)
    try:
        for k, arb in enumerate(pf.ID_JOINT_FEEDBACK):
            data = struct.pack(">ii", mdeg[2 * k], mdeg[2 * k + 1])
            assert d.handle(pf.to_message(arb, data), 1.0)
            fb = pf.decode_feedback(arb, data)
            assert isinstance(fb, pf.JointPair)
            assert (d.state.q[2 * k], d.state.q[2 * k + 1]) == fb.q
        for m, (s, c, p) in enumerate(raw):
            arb = pf.ID_HIGH_SPEED[m]
            data = struct.pack(">hhi", s, c, p)
            assert d.handle(pf.to_message(arb, data), 2.0)
            hs = pf.decode_high_speed(arb, data)
            assert d.state.high_speed[m] == hs
            assert (d.state.qd[m], d.state.current[m], d.state.motor_position[m]) == (
                hs.speed, hs.current, hs.position)
        assert d.state.arrival[pf.ID_HIGH_SPEED[0]] == 2.0
    finally:
        bus.shutdown()


def test_short_joint_and_speed_frames_are_bad_not_applied(rig: Rig) -> None:
    rig.arm.send(can.Message(arbitration_id=0x2A6, data=b"\x00" * 7, is_extended_id=False))
    rig.arm.send(can.Message(arbitration_id=0x253, data=b"\x00" * 3, is_extended_id=False))
    assert rig.drv.service(1.0) == 2
    assert rig.drv.stats.bad_frames == 2 and "expected 8" in rig.drv.stats.last_error
    assert math.isnan(rig.drv.state.q[2]) and math.isnan(rig.drv.state.qd[2])
    assert rig.drv.state.arrival == {}
