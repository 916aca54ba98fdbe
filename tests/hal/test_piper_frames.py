"""PiPER frame codec (yor_host.hal.piper_frames) cross-checked against the vendor's piper-sdk.

(a) frames our encoders make are parsed by the SDK's own parser (C_PiperParserV2.DecodeMessage,
    the function its C_PiperInterface_V2.ParseCANFrame calls) and its fields compared;
(b) for in-range values our bytes equal the bytes the SDK's interface puts on a python-can virtual
    bus (C_PiperInterface_V2 with can_auto_init=False + CreateCanBus(bustype="virtual")), captured
    on a second endpoint of the same channel;
(c) out of range, the SDK wraps (or raises) while ours clamps and reports the clamp;
(d) our decoders on hand-built frames for every feedback ID and on SDK-built frames.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from typing import Any

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from yor_host.core.changes import Change
from yor_host.hal import piper_frames as pf

piper_sdk = pytest.importorskip("piper_sdk")
from piper_sdk.piper_msgs.msg_v2 import PiperMessage  # noqa: E402
from piper_sdk.piper_msgs.msg_v2.feedback.arm_feedback_status import (  # noqa: E402
    ArmMsgFeedbackStatusEnum,
)
from piper_sdk.protocol.protocol_v2 import C_PiperParserV2  # noqa: E402

_channels = itertools.count()
SDK_JOINT_LIMITS_DEG = [(-150, 150), (0, 180), (-170, 0), (-100, 100), (-70, 70), (-120, 120)]
SDK_JOINT_LIMITS = [(pf.mdeg_to_rad(a * 1000), pf.mdeg_to_rad(b * 1000))
                    for a, b in SDK_JOINT_LIMITS_DEG]


class SdkOnVirtualBus:
    """The SDK's interface on a virtual channel, and a second endpoint capturing its frames."""

    def __init__(self) -> None:
        name = f"yor_piper_sdk_{next(_channels)}"
        self.iface = piper_sdk.C_PiperInterface_V2(
            can_name=name, judge_flag=False, can_auto_init=False)
        self.iface.CreateCanBus(name, bustype="virtual", judge_flag=False)
        self.capture = can.Bus(interface="virtual", channel=name)

    def frames(self, call: Any, *args: Any, n: int = 1) -> list[tuple[int, bytes]]:
        call(*args)
        out = []
        for _ in range(n):
            msg = self.capture.recv(timeout=1.0)
            assert msg is not None, f"SDK sent no frame for {call.__name__}{args}"
            out.append((msg.arbitration_id, bytes(msg.data)))
        assert self.capture.recv(timeout=0.0) is None
        return out

    def close(self) -> None:
        self.capture.shutdown()
        can_port = self.iface.GetCanBus()
        if can_port is not None:
            can_port.Close()


@pytest.fixture(scope="module")
def sdk() -> Iterator[SdkOnVirtualBus]:
    s = SdkOnVirtualBus()
    yield s
    s.close()


def sdk_decode(arb_id: int, data: bytes) -> Any:
    """The SDK's parser on one of our frames (as a can.Message); returns its PiperMessage."""
    msg = PiperMessage()
    ok = C_PiperParserV2().DecodeMessage(pf.to_message(arb_id, data), msg)
    assert ok, f"SDK parser does not know {arb_id:#x}"
    return msg


def field_value(name: str) -> st.SearchStrategy[float]:
    f = pf.MIT_FIELDS[name]
    return st.floats(f.lo, f.hi, allow_nan=False, allow_infinity=False)


# -- (b) our bytes == the SDK's bytes, in range ---------------------------------------------


@settings(max_examples=300)
@given(joint=st.integers(1, 6), q=field_value("q"), qd=field_value("qd"), kp=field_value("kp"),
       kd=field_value("kd"), tau=field_value("tau"))
def test_mit_bytes_equal_sdk_interface(sdk: SdkOnVirtualBus, joint: int, q: float, qd: float,
                                       kp: float, kd: float, tau: float) -> None:
    [(arb, data)] = sdk.frames(sdk.iface.JointMitCtrl, joint, q, qd, kp, kd, tau)
    ours = pf.encode_mit(joint, q, qd, kp, kd, tau)
    assert (ours.arb_id, ours.data) == (arb, data)
    assert ours.clamps == []


def test_mit_bytes_equal_sdk_at_field_edges(sdk: SdkOnVirtualBus) -> None:
    f = pf.MIT_FIELDS
    for pick in itertools.product((0, 1), repeat=5):
        vals = [(fl.lo, fl.hi)[k] for fl, k in zip(f.values(), pick, strict=True)]
        [(arb, data)] = sdk.frames(sdk.iface.JointMitCtrl, 4, *vals)
        ours = pf.encode_mit(4, *vals)
        assert (ours.arb_id, ours.data, ours.clamps) == (arb, data, [])


@settings(max_examples=100)
@given(mdeg=st.tuples(*(st.integers(round(a * 1000), round(b * 1000))
                        for a, b in SDK_JOINT_LIMITS_DEG)))
def test_joint_target_bytes_equal_sdk(sdk: SdkOnVirtualBus, mdeg: tuple[int, ...]) -> None:
    theirs = sdk.frames(sdk.iface.JointCtrl, *mdeg, n=3)
    q = [pf.mdeg_to_rad(m) for m in mdeg]
    ours = pf.encode_joint_targets(q, SDK_JOINT_LIMITS)
    assert [(e.arb_id, e.data) for e in ours] == theirs
    assert all(e.clamps == [] for e in ours)
    assert [(e.arb_id, e.data) for e in pf.encode_joint_targets_mdeg(mdeg)] == theirs


def test_enable_disable_bytes_equal_sdk(sdk: SdkOnVirtualBus) -> None:
    for motor in range(1, 8):
        assert sdk.frames(sdk.iface.EnableArm, motor) == [pf.encode_enable(True, motor)[:2]]
        assert sdk.frames(sdk.iface.DisableArm, motor) == [pf.encode_enable(False, motor)[:2]]
    assert pf.encode_enable(True).data[:2] == bytes((7, 2))
    assert pf.encode_enable(False).data[:2] == bytes((7, 1))


@settings(max_examples=150)
@given(ctrl=st.sampled_from([0x00, 0x01, 0x03, 0x04, 0x07]),
       move=st.sampled_from([0, 1, 2, 3, 4, 5]), speed=st.integers(0, 100),
       mit=st.sampled_from([0x00, 0xAD, 0xFF]), install=st.sampled_from([0, 1, 2, 3]))
def test_mode_bytes_equal_sdk(sdk: SdkOnVirtualBus, ctrl: int, move: int, speed: int, mit: int,
                              install: int) -> None:
    theirs = sdk.frames(sdk.iface.MotionCtrl_2, ctrl, move, speed, mit, 0, install)
    ours = pf.encode_mode(ctrl, move, speed, mit, 0, install)
    assert [ours[:2]] == theirs and ours.clamps == []


def test_mode_helpers_equal_sdk_demo_frames(sdk: SdkOnVirtualBus) -> None:
    # The SDK's MIT demo: MotionCtrl_2(0x01, 0x04, 0, 0xAD); joint mode: ModeCtrl(1, 1, speed, 0).
    assert sdk.frames(sdk.iface.MotionCtrl_2, 0x01, 0x04, 0, 0xAD) == [pf.encode_mode_mit()[:2]]
    assert sdk.frames(sdk.iface.ModeCtrl, 0x01, 0x01, 30, 0x00) == [pf.encode_mode_joint(30)[:2]]


def test_estop_and_resume_bytes_equal_sdk(sdk: SdkOnVirtualBus) -> None:
    assert sdk.frames(sdk.iface.EmergencyStop, 0x01) == [pf.encode_estop()[:2]]
    assert sdk.frames(sdk.iface.EmergencyStop, 0x02) == [pf.encode_resume()[:2]]


@settings(max_examples=100)
@given(width=st.integers(0, 70_000), effort=st.integers(0, 5000), code=st.integers(0, 3),
       zero=st.booleans())
def test_gripper_bytes_equal_sdk(sdk: SdkOnVirtualBus, width: int, effort: int, code: int,
                                 zero: bool) -> None:
    theirs = sdk.frames(sdk.iface.GripperCtrl, width, effort, code, 0xAE if zero else 0)
    ours = pf.encode_gripper(width * 1e-6, effort * 1e-3, code, zero)
    assert [ours[:2]] == theirs and ours.clamps == []


@settings(max_examples=2000)
@given(q=field_value("q"), qd=field_value("qd"), kp=field_value("kp"), kd=field_value("kd"),
       tau=field_value("tau"))
def test_mit_field_integers_equal_sdk_converter(q: float, qd: float, kp: float, kd: float,
                                                tau: float) -> None:
    """The SDK's pure float->uint converter (FloatToUint) over many more values."""
    parser = C_PiperParserV2()
    enc = pf.encode_mit(1, q, qd, kp, kd, tau)
    got = pf.unpack_mit(enc.data)[:5]
    want = tuple(parser.FloatToUint(v, f.lo, f.hi, f.bits)
                 for v, f in zip((q, qd, kp, kd, tau), pf.MIT_FIELDS.values(), strict=True))
    assert got == want


# -- (a) the SDK's parser on our command frames -------------------------------------------


@settings(max_examples=200)
@given(mdeg=st.tuples(*(st.integers(round(a * 1000), round(b * 1000))
                        for a, b in SDK_JOINT_LIMITS_DEG)))
def test_sdk_parses_our_joint_targets(mdeg: tuple[int, ...]) -> None:
    frames = pf.encode_joint_targets([pf.mdeg_to_rad(m) for m in mdeg], SDK_JOINT_LIMITS)
    parsed = []
    for e in frames:
        jc = sdk_decode(e.arb_id, e.data).arm_joint_ctrl
        k = pf.ID_JOINT_CTRL.index(e.arb_id)
        parsed += [getattr(jc, f"joint_{2 * k + 1}"), getattr(jc, f"joint_{2 * k + 2}")]
        ours = pf.decode_joint_targets(e.arb_id, e.data)
        assert list(ours.mdeg) == parsed[-2:]
    assert tuple(parsed) == mdeg


@given(speed=st.integers(0, 100), mit=st.booleans())
def test_sdk_parses_our_mode_frame(speed: int, mit: bool) -> None:
    e = pf.encode_mode_mit(speed) if mit else pf.encode_mode_joint(speed)
    m = sdk_decode(e.arb_id, e.data).arm_motion_ctrl_2
    assert m.ctrl_mode == pf.CtrlMode.CAN
    assert m.move_mode == (pf.MoveMode.M if mit else pf.MoveMode.J)
    assert m.move_spd_rate_ctrl == speed
    assert m.mit_mode == (0xAD if mit else 0x00)
    assert pf.decode_mode(e.arb_id, e.data).is_mit == mit


@given(width=st.floats(0.0, 0.07), effort=st.floats(0.0, 5.0), code=st.integers(0, 3),
       zero=st.booleans())
def test_sdk_parses_our_gripper_command(width: float, effort: float, code: int,
                                        zero: bool) -> None:
    e = pf.encode_gripper(width, effort, code, zero)
    g = sdk_decode(e.arb_id, e.data).arm_gripper_ctrl
    assert g.grippers_angle == round(width * 1e6)
    assert g.grippers_effort == round(effort * 1e3)
    assert g.status_code == code
    assert g.set_zero == (0xAE if zero else 0)
    back = pf.decode_gripper_command(e.arb_id, e.data)
    assert back.width_m == pytest.approx(width, abs=1e-6) and back.set_zero == zero


# -- (c) out of range: the SDK wraps, ours clamps and reports ------------------------------


def test_torque_out_of_range_sdk_wraps_ours_clamps(sdk: SdkOnVirtualBus) -> None:
    [(arb, sdk_data)] = sdk.frames(sdk.iface.JointMitCtrl, 2, 0.0, 0.0, 0.0, 0.0, 9.0)
    wrapped = pf.decode_mit(arb, sdk_data)
    assert wrapped.tau == pytest.approx(-7.1, abs=0.1)  # +9 N*m arrives as about -7 N*m
    assert wrapped.checksum_ok

    ours = pf.encode_mit(2, 0.0, 0.0, 0.0, 0.0, 9.0)
    assert ours.data != sdk_data
    assert pf.decode_mit(ours.arb_id, ours.data).tau == pytest.approx(8.0)
    assert ours.clamps == [Change("tau", 9.0, 8.0, "range -8..8 N*m", 2)]
    assert str(ours.clamps[0]) == "joint 2 tau: 9 -> 8 (range -8..8 N*m)"


def test_negative_torque_out_of_range_sdk_wraps_positive() -> None:
    parser = C_PiperParserV2()
    t_u = parser.FloatToUint(-9.0, -8.0, 8.0, 8)  # negative: the SDK's masks make it positive
    data = pf.pack_mit(0, 0, 0, 0, t_u)
    assert pf.decode_mit(0x15A, data).tau > 6.0
    ours = pf.encode_mit(1, 0.0, 0.0, 0.0, 0.0, -9.0)
    assert pf.decode_mit(0x15A, ours.data).tau == pytest.approx(-8.0)
    assert [c.field for c in ours.clamps] == ["tau"]


def test_velocity_and_gain_out_of_range_sdk_wraps_ours_clamps(sdk: SdkOnVirtualBus) -> None:
    [(arb, sdk_data)] = sdk.frames(sdk.iface.JointMitCtrl, 5, 0.0, 50.0, 600.0, 0.0, 0.0)
    wrapped = pf.decode_mit(arb, sdk_data)
    assert wrapped.qd < 0 and wrapped.kp < 500  # 50 rad/s and kp 600 wrap
    ours = pf.encode_mit(5, 0.0, 50.0, 600.0, 0.0, 0.0)
    back = pf.decode_mit(ours.arb_id, ours.data)
    assert back.qd == pytest.approx(45.0) and back.kp == pytest.approx(500.0)
    assert {(c.field, c.requested, c.sent) for c in ours.clamps} == {
        ("qd", 50.0, 45.0), ("kp", 600.0, 500.0)}


def test_position_out_of_range_sdk_raises_ours_clamps(sdk: SdkOnVirtualBus) -> None:
    with pytest.raises(OverflowError):  # the SDK's 16-bit packer is unmasked for position
        sdk.iface.JointMitCtrl(1, 13.0, 0.0, 0.0, 0.0, 0.0)
    ours = pf.encode_mit(1, 13.0, 0.0, 0.0, 0.0, 0.0)
    assert pf.decode_mit(ours.arb_id, ours.data).q == pytest.approx(12.5)
    assert ours.clamps[0].limit == "range -12.5..12.5 rad"


@given(vals=st.tuples(*(st.floats(-1e6, 1e6) for _ in range(5))))
def test_every_out_of_range_field_is_clamped_and_reported(vals: tuple[float, ...]) -> None:
    enc = pf.encode_mit(6, *vals)
    back = pf.decode_mit(enc.arb_id, enc.data)
    reported = {c.field: c for c in enc.clamps}
    for (name, f), v, got in zip(pf.MIT_FIELDS.items(), vals,
                                 (back.q, back.qd, back.kp, back.kd, back.tau), strict=True):
        assert f.lo - 1e-9 <= got <= f.hi + 1e-9
        if v < f.lo or v > f.hi:
            assert reported[name].requested == v
            assert reported[name].sent == min(max(v, f.lo), f.hi)
            assert reported[name].joint == 6
        else:
            assert name not in reported
            assert abs(got - v) <= f.resolution + 1e-9
    assert back.checksum_ok


def test_joint_targets_clamped_to_given_limits() -> None:
    q = [3.0, -0.5, 0.2, 0.0, 0.0, 0.0]
    frames = pf.encode_joint_targets(q, SDK_JOINT_LIMITS)
    clamps = [c for f in frames for c in f.clamps]
    assert [(c.joint, c.field) for c in clamps] == [(1, "q_target"), (2, "q_target"),
                                                    (3, "q_target")]
    assert clamps[0].sent == SDK_JOINT_LIMITS[0][1]
    pairs = [pf.decode_joint_targets(f.arb_id, f.data) for f in frames]
    assert pairs[0].mdeg == (150_000, 0) and pairs[1].mdeg[0] == 0


def test_mode_speed_clamped() -> None:
    enc = pf.encode_mode_joint(150)
    assert enc.data[2] == 100 and enc.clamps[0].field == "speed_pct"


# -- refusals --------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("index", range(5))
def test_mit_non_finite_refused_naming_joint_and_field(bad: float, index: int) -> None:
    vals = [0.0] * 5
    vals[index] = bad
    name = list(pf.MIT_FIELDS)[index]
    with pytest.raises(pf.PiperFrameError, match=rf"joint 3 {name}\b"):
        pf.encode_mit(3, *vals)


def test_bad_numbers_refused() -> None:
    with pytest.raises(pf.PiperFrameError):
        pf.encode_mit(0, 0, 0, 0, 0, 0)
    with pytest.raises(pf.PiperFrameError):
        pf.encode_mit(7, 0, 0, 0, 0, 0)
    with pytest.raises(pf.PiperFrameError):
        pf.encode_enable(True, 8)
    with pytest.raises(pf.PiperFrameError, match="joint 4 q_target"):
        pf.encode_joint_targets([0, 0, 0, math.nan, 0, 0], SDK_JOINT_LIMITS)
    with pytest.raises(pf.PiperFrameError, match="8"):
        pf.decode_arm_status(pf.ID_ARM_STATUS, b"\x00" * 7)


def test_mit_checksum_detects_corruption() -> None:
    enc = pf.encode_mit(2, 1.0, -2.0, 30.0, 1.0, 3.0)
    assert pf.decode_mit(enc.arb_id, enc.data).checksum_ok
    bad = bytearray(enc.data)
    bad[4] ^= 0x01
    assert not pf.decode_mit(enc.arb_id, bytes(bad)).checksum_ok
    assert pf.mit_checksum(enc.data) == enc.data[7] & 0x0F


# -- (d) feedback decoders: hand-built frames, and the SDK's parser on our frames -------------


def test_decode_arm_status_by_hand() -> None:
    # CAN mode, COLLISION, MOVE M, teach off, not reached, traj 3, J2 limit, J5 comm error.
    fb = pf.decode_feedback(0x2A1, bytes((0x01, 0x07, 0x04, 0x00, 0x01, 0x03, 0x02, 0x10)))
    assert isinstance(fb, pf.ArmStatusFeedback)
    assert fb.arm_status_name == "COLLISION" and fb.ctrl_mode_name == "CAN"
    assert fb.mode_feed_name == "M" and fb.trajectory_num == 3
    assert fb.joint_limit == (False, True, False, False, False, False)
    assert fb.joint_comm_error == (False, False, False, False, True, False)
    assert fb.is_error
    assert fb.errors() == ["arm status COLLISION", "joint 2 angle limit",
                           "joint 5 communication error"]
    ok = pf.decode_arm_status(0x2A1, bytes((1, 0, 4, 0, 0, 0, 0, 0)))
    assert not ok.is_error and ok.errors() == []
    assert pf.arm_status_name(0x42) == "UNKNOWN_0x42"


def test_decode_joint_feedback_by_hand() -> None:
    # J3 = -90.000 deg, J4 = +12.345 deg
    data = (-90_000).to_bytes(4, "big", signed=True) + (12_345).to_bytes(4, "big", signed=True)
    fb = pf.decode_feedback(0x2A6, data)
    assert isinstance(fb, pf.JointPair) and fb.joints == (3, 4)
    assert fb.q[0] == pytest.approx(-math.pi / 2)
    assert fb.q[1] == pytest.approx(math.radians(12.345))


def test_decode_high_speed_by_hand() -> None:
    # motor 6: -1.5 rad/s, -2.25 A, position 1234
    data = bytes.fromhex("FA24") + bytes.fromhex("F736") + (1234).to_bytes(4, "big")
    fb = pf.decode_feedback(0x256, data)
    assert isinstance(fb, pf.HighSpeedFeedback) and fb.motor == 6
    assert fb.speed == pytest.approx(-1.5) and fb.current == pytest.approx(-2.25)
    assert fb.position_raw == 1234


def test_decode_low_speed_by_hand() -> None:
    # motor 1: 24.5 V, driver -3 degC, motor 41 degC, enabled + collision, bus 1.2 A
    data = bytes((0x00, 0xF5, 0xFF, 0xFD, 41, 0x50, 0x04, 0xB0))
    fb = pf.decode_feedback(0x261, data)
    assert isinstance(fb, pf.LowSpeedFeedback) and fb.motor == 1
    assert fb.voltage == pytest.approx(24.5) and fb.driver_temp_c == -3
    assert fb.motor_temp_c == 41 and fb.bus_current == pytest.approx(1.2)
    assert fb.enabled and fb.faults == ("collision_protection",)
    disabled = pf.decode_low_speed(0x264, bytes((0, 240, 0, 30, 30, 0x00, 0, 0)))
    assert not disabled.enabled and disabled.motor == 4


def test_decode_gripper_feedback_by_hand() -> None:
    data = (35_000).to_bytes(4, "big") + (-500).to_bytes(2, "big", signed=True) + b"\x40\x00"
    fb = pf.decode_feedback(0x2A8, data)
    assert isinstance(fb, pf.GripperFeedback)
    assert fb.width == pytest.approx(0.035) and fb.effort == pytest.approx(-0.5) and fb.enabled


def test_every_feedback_id_decodes_and_others_do_not() -> None:
    for arb in pf.FEEDBACK_IDS:
        assert pf.decode_feedback(arb, bytes(8)) is not None
    for arb in pf.COMMAND_IDS:
        assert pf.decode_feedback(arb, bytes(8)) is None
        assert pf.decode_command(arb, bytes(8)) is not None
    assert pf.decode_feedback(0x2A2, bytes(8)) is None  # end pose: not used


@given(ctrl=st.integers(0, 7), status=st.integers(0, 0x0F), mode=st.integers(0, 5),
       teach=st.integers(0, 7), motion=st.integers(0, 1), traj=st.integers(0, 255),
       lim=st.lists(st.booleans(), min_size=6, max_size=6),
       com=st.lists(st.booleans(), min_size=6, max_size=6))
def test_sdk_parses_our_status_frame(ctrl: int, status: int, mode: int, teach: int, motion: int,
                                     traj: int, lim: list[bool], com: list[bool]) -> None:
    e = pf.encode_arm_status(ctrl, status, mode, teach, motion, traj, lim, com)
    s = sdk_decode(e.arb_id, e.data).arm_status_msgs
    assert (int(s.ctrl_mode), int(s.arm_status), int(s.mode_feed)) == (ctrl, status, mode)
    assert (int(s.teach_status), int(s.motion_status), s.trajectory_num) == (teach, motion, traj)
    ours = pf.decode_arm_status(e.arb_id, e.data)
    assert ours.err_code == s.err_code
    es = s.err_status
    assert list(ours.joint_limit) == lim == [
        getattr(es, f"joint_{i}_angle_limit") for i in range(1, 7)]
    assert list(ours.joint_comm_error) == com == [
        getattr(es, f"communication_status_joint_{i}") for i in range(1, 7)]
    assert ours.arm_status_name == pf.arm_status_name(status)


def test_arm_status_codes_match_sdk_enum() -> None:
    sdk_codes = {int(m) for m in ArmMsgFeedbackStatusEnum.ArmStatus if m.name != "UNKNOWN"}
    assert sdk_codes == {int(m) for m in pf.ArmStatus}
    assert {int(m) for m in ArmMsgFeedbackStatusEnum.CtrlMode if m.name != "UNKNOWN"} == {
        int(m) for m in pf.CtrlMode}


@given(first=st.sampled_from([1, 3, 5]), a=st.integers(-180_000, 180_000),
       b=st.integers(-180_000, 180_000))
def test_sdk_parses_our_joint_feedback(first: int, a: int, b: int) -> None:
    e = pf.encode_joint_feedback(first, pf.mdeg_to_rad(a), pf.mdeg_to_rad(b))
    jf = sdk_decode(e.arb_id, e.data).arm_joint_feedback
    assert (getattr(jf, f"joint_{first}"), getattr(jf, f"joint_{first + 1}")) == (a, b)
    assert pf.decode_joint_feedback(e.arb_id, e.data).mdeg == (a, b)


@given(motor=st.integers(1, 6), speed=st.integers(-32768, 32767),
       current=st.integers(-32768, 32767), pos=st.integers(-(2**31), 2**31 - 1))
def test_sdk_parses_our_high_speed_feedback(motor: int, speed: int, current: int,
                                            pos: int) -> None:
    e = pf.encode_high_speed(motor, speed * pf.SPEED_SCALE, current * pf.CURRENT_SCALE,
                             pos * pf.HIGH_SPEED_POSITION_SCALE)
    hs = getattr(sdk_decode(e.arb_id, e.data), f"arm_high_spd_feedback_{motor}")
    ours = pf.decode_high_speed(e.arb_id, e.data)
    assert (hs.motor_speed, hs.current, hs.pos) == (speed, current, pos)
    assert (ours.speed_raw, ours.current_raw, ours.position_raw) == (speed, current, pos)
    assert ours.motor == motor and e.clamps == []


@given(motor=st.integers(1, 6), vol=st.integers(0, 65535), td=st.integers(-32768, 32767),
       tm=st.integers(-128, 127), status=st.integers(0, 255), ib=st.integers(0, 65535))
def test_sdk_parses_our_low_speed_feedback(motor: int, vol: int, td: int, tm: int, status: int,
                                           ib: int) -> None:
    e = pf.encode_low_speed(motor, vol * pf.VOLTAGE_SCALE, td, tm, status, ib * pf.CURRENT_SCALE)
    ls = getattr(sdk_decode(e.arb_id, e.data), f"arm_low_spd_feedback_{motor}")
    ours = pf.decode_low_speed(e.arb_id, e.data)
    assert (ls.vol, ls.foc_temp, ls.motor_temp, ls.bus_current) == (vol, td, tm, ib)
    assert ls.foc_status_code == ours.status == status
    assert ls.foc_status.driver_enable_status == ours.enabled
    assert ls.foc_status.collision_status == ours.bit("collision_protection")
    assert ls.foc_status.stall_status == ours.bit("stall_protection")
    assert (ours.voltage_raw, ours.driver_temp_c, ours.motor_temp_c) == (vol, td, tm)


@given(width=st.integers(-(2**31), 2**31 - 1), effort=st.integers(-32768, 32767),
       status=st.integers(0, 255))
def test_sdk_parses_our_gripper_feedback(width: int, effort: int, status: int) -> None:
    e = pf.encode_gripper_feedback(width * 1e-6, effort * 1e-3, status)
    g = sdk_decode(e.arb_id, e.data).gripper_feedback
    ours = pf.decode_gripper_feedback(e.arb_id, e.data)
    assert (g.grippers_angle, g.grippers_effort, g.status_code) == (width, effort, status)
    assert (ours.width_raw, ours.effort_raw, ours.status) == (width, effort, status)


def test_low_speed_status_helper_sets_enabled_bit() -> None:
    assert pf.low_speed_status_bits() == 0x40
    assert pf.low_speed_status_bits(False, driver_error=True) == 0x20
    with pytest.raises(pf.PiperFrameError):
        pf.low_speed_status_bits(bogus=True)


def test_decode_frames_the_sdk_builds(sdk: SdkOnVirtualBus) -> None:
    """Our command decoders (the emulator's side) on frames the SDK itself sends."""
    [(arb, data)] = sdk.frames(sdk.iface.JointMitCtrl, 3, 1.25, -3.0, 20.0, 0.5, -2.0)
    cmd = pf.decode_mit(arb, data)
    assert cmd.joint == 3 and cmd.checksum_ok
    for got, want, name in ((cmd.q, 1.25, "q"), (cmd.qd, -3.0, "qd"), (cmd.kp, 20.0, "kp"),
                            (cmd.kd, 0.5, "kd"), (cmd.tau, -2.0, "tau")):
        assert abs(got - want) <= pf.MIT_FIELDS[name].resolution + 1e-9
    [(arb, data)] = sdk.frames(sdk.iface.EnableArm, 7)
    en = pf.decode_enable(arb, data)
    assert en.enable and en.motors == (1, 2, 3, 4, 5, 6)
    [(arb, data)] = sdk.frames(sdk.iface.MotionCtrl_2, 0x01, 0x04, 0, 0xAD)
    assert pf.decode_mode(arb, data).is_mit
    frames = sdk.frames(sdk.iface.JointCtrl, 1000, 2000, -3000, 4000, 5000, -6000, n=3)
    assert [pf.decode_joint_targets(a, d).mdeg for a, d in frames] == [
        (1000, 2000), (-3000, 4000), (5000, -6000)]
    [(arb, data)] = sdk.frames(sdk.iface.EmergencyStop, 0x01)
    assert pf.decode_motion_ctrl_1(arb, data).estop == pf.EStop.STOP


# -- the one-pass arm encoder (the 200 Hz path) ----------------------------------------------


joint_cols = st.lists(st.tuples(field_value("q"), field_value("qd"), field_value("kp"),
                                field_value("kd"), field_value("tau")), min_size=6, max_size=6)


@settings(max_examples=100)
@given(rows=joint_cols)
def test_mit_arm_encoder_bytes_equal_sdk_interface(sdk: SdkOnVirtualBus,
                                                  rows: list[tuple[float, ...]]) -> None:
    cols = [[r[k] for r in rows] for k in range(5)]
    data, clamps = pf.encode_mit_arm(*cols)
    assert clamps == []
    for j, r in enumerate(rows):
        [(arb, sdk_data)] = sdk.frames(sdk.iface.JointMitCtrl, j + 1, *r)
        assert (pf.ID_MIT_CTRL[j], data[j]) == (arb, sdk_data)


@settings(max_examples=500)
@given(rows=st.lists(st.tuples(*(st.floats(-1e4, 1e4) for _ in range(5))), min_size=6,
                     max_size=6))
def test_mit_arm_encoder_equals_six_single_frames_clamps_included(
        rows: list[tuple[float, ...]]) -> None:
    cols = [[r[k] for r in rows] for k in range(5)]
    data, clamps = pf.encode_mit_arm(*cols)
    singles = [pf.encode_mit(j + 1, *r) for j, r in enumerate(rows)]
    assert data == [s.data for s in singles]
    assert clamps == [c for s in singles for c in s.clamps]
    for d in data:  # the word packing equals the byte-wise reference packer
        assert d == pf.pack_mit(*pf.unpack_mit(d)[:5])


@settings(max_examples=300)
@given(ints=st.tuples(st.integers(0, 0xFFFF), st.integers(0, 0xFFF), st.integers(0, 0xFFF),
                      st.integers(0, 0xFFF), st.integers(0, 0xFF)))
def test_mit_word_checksum_equals_reference_xor(ints: tuple[int, int, int, int, int]) -> None:
    """Every field integer through the encoder (values at exact field steps) packs to the bytes
    of the byte-wise packer, checksum included."""
    vals = [f.to_float(u) for f, u in zip(pf.MIT_FIELDS.values(), ints, strict=True)]
    ours = pf.encode_mit(2, *vals).data
    got = pf.unpack_mit(ours)
    assert ours == pf.pack_mit(*got[:5]) and got[5] == pf.mit_checksum(ours)
    assert all(abs(a - b) <= 1 for a, b in zip(got[:5], ints, strict=True))


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_mit_arm_encoder_refuses_the_first_non_finite_joint_by_joint(bad: float) -> None:
    cols = [[0.0] * 6 for _ in range(5)]
    cols[4][3] = bad  # joint 4 tau
    cols[0][5] = bad  # joint 6 q: later in joint order
    with pytest.raises(pf.PiperFrameError, match=r"joint 4 tau\b") as e:
        pf.encode_mit_arm(*cols)
    assert (e.value.joint, e.value.field) == (4, "tau") and math.isnan(e.value.value) == (
        math.isnan(bad))


def test_mit_arm_encoder_converts_non_float_numbers_and_refuses_non_numbers() -> None:
    cols: list[list[Any]] = [[0.0] * 6 for _ in range(5)]
    cols[2] = [30] * 6  # ints
    cols[0][1] = "0.5"  # a numeric string, as float() takes it
    data, _ = pf.encode_mit_arm(*cols)
    assert pf.decode_mit(0x15B, data[1]).q == pytest.approx(0.5, abs=pf.MIT_FIELDS["q"].resolution)
    assert data[0] == pf.encode_mit(1, 0.0, 0.0, 30.0, 0.0, 0.0).data
    cols[3][2] = "x"
    with pytest.raises(pf.PiperFrameError, match="joint 3 kd") as e:
        pf.encode_mit_arm(*cols)
    assert e.value.value == "x"
    with pytest.raises(pf.PiperFrameError, match="5 values"):
        pf.encode_mit_arm([0.0] * 5, *cols[1:])


def test_feedback_decoder_table_covers_every_feedback_id_and_checks_length() -> None:
    assert set(pf.FEEDBACK_DECODERS) == pf.FEEDBACK_IDS
    for arb in pf.FEEDBACK_IDS:
        with pytest.raises(pf.PiperFrameError, match="expected 8"):
            pf.decode_feedback(arb, bytes(7))


def test_status_and_motor_fault_fast_paths_match_the_bit_lists() -> None:
    for err in range(0, 1 << 16, 97):
        fb = pf.decode_arm_status(0x2A1, bytes((1, 0, 4, 0, 0, 0, err >> 8, err & 0xFF)))
        assert fb.is_error == (any(fb.joint_limit) or any(fb.joint_comm_error))
        assert (fb.errors() == []) == (not fb.is_error)
    for status in range(256):
        lo = pf.decode_low_speed(0x262, bytes((0, 240, 0, 30, 30, status, 0, 0)))
        assert lo.faults == tuple(n for n, b in pf.LOW_SPEED_BITS.items()
                                  if n != "enabled" and status & (1 << b))
