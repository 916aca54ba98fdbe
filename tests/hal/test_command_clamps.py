"""What the drivers' encoders report when they clamp or refuse a command (found by mutation testing,
scripts/mutation.py): every clamp is a Change naming the field, the requested and the sent value,
the range with its unit and the joint; every refusal names the field; the lift driver says why it
cannot send. Pure encoders, no bus."""

from __future__ import annotations

import math

import pytest
from yor_lift_fw import protocol

from hil_sim.lockstep import LiftLockstep
from yor_host.config import load_config
from yor_host.core.changes import Change
from yor_host.hal import piper_frames as pf
from yor_host.hal.lift import LiftDriver, LiftError
from yor_host.hal.piper_frames.codec import clamp, clamp_int, finite, range_text
from yor_host.hal.piper_frames.commands import (
    decode_mode,
    encode_estop,
    encode_gripper,
    encode_mode,
    encode_mode_mit,
)
from yor_host.hal.piper_frames.joints import encode_joint_targets, encode_joint_targets_mdeg
from yor_host.hal.piper_frames.mit import encode_mit, encode_mit_arm
from yor_host.hal.spark_frames import FrameError, FrameValueError, SparkFrames


def test_a_clamp_reports_field_values_range_with_unit_and_joint() -> None:
    cl: list[Change] = []
    assert clamp(9.5, -8.0, 8.0, "tau", 3, cl, "N*m") == 8.0
    assert clamp(1.0, -8.0, 8.0, "tau", 3, cl, "N*m") == 1.0  # inside: nothing reported
    assert cl == [Change("tau", 9.5, 8.0, "range -8..8 N*m", 3)]
    assert range_text(0, 255) == "range 0..255"  # no unit: no trailing space
    cl = []
    assert clamp_int(300, 0, 255, "raw", 2, cl, "counts") == 255
    assert cl == [Change("raw", 300.0, 255.0, "range 0..255 counts", 2)]


def test_a_value_that_is_not_a_number_is_refused_naming_joint_and_field() -> None:
    with pytest.raises(pf.PiperFrameError) as e:
        finite("fast", "qd", 4)
    assert (e.value.joint, e.value.field, e.value.value) == (4, "qd", "fast")
    assert "PiPER joint 4 qd: 'fast' is not a number" in str(e.value)
    with pytest.raises(pf.PiperFrameError) as e:
        finite(math.inf, "q", 2)
    assert (e.value.joint, e.value.field) == (2, "q")


@pytest.mark.parametrize("bad", [True, 1.0, 256, -1])
def test_a_mode_byte_that_is_not_a_byte_is_refused_naming_it(bad: object) -> None:
    with pytest.raises(pf.PiperFrameError, match=rf"move_mode={bad!r} is not a byte"):
        encode_mode(move_mode=bad)  # type: ignore[arg-type]


def test_the_mit_mode_frame_keeps_the_install_position_it_is_given() -> None:
    enc = encode_mode_mit(0, pf.InstallPos.SIDE_LEFT)
    assert decode_mode(enc.arb_id, enc.data).install_pos == pf.InstallPos.SIDE_LEFT


def test_the_estop_frame_reports_no_clamp_and_a_bad_action_is_named() -> None:
    assert encode_estop(pf.EStop.STOP).clamps == []
    with pytest.raises(pf.PiperFrameError, match="e-stop action 7 not 0, 1 or 2"):
        encode_estop(7)


def test_the_gripper_frame_reports_width_and_effort_clamps_with_their_units() -> None:
    enc = encode_gripper(0.09, 9.0)
    assert [(c.field, c.requested, c.sent, c.limit) for c in enc.clamps] == [
        ("gripper_width", 0.09, 0.07, "range 0..0.07 m"),
        ("gripper_effort", 9.0, 5.0, "range 0..5 N*m")]


def test_joint_targets_report_their_clamps_with_units_and_none_in_range() -> None:
    limits = [(-1e9, 1e9)] * 6  # wide enough that only the int32 of 0.001 deg saturates
    enc = encode_joint_targets([0.0, 0.0, 0.0, 0.0, 0.0, 1e8], limits)
    (change,) = enc[2].clamps
    assert (change.field, change.joint) == ("q_target_mdeg", 6)
    assert change.limit == f"range {-(1 << 31)}..{(1 << 31) - 1} x 0.001 deg"
    assert [e.clamps for e in encode_joint_targets_mdeg([0, 1, 2, 3, 4, 5])] == [[], [], []]


def test_the_lift_driver_says_why_it_cannot_send_before_the_handshake() -> None:
    sim = LiftLockstep({"initial_position_m": 0.03}, seed=0)
    driver = LiftDriver(load_config().lift, open_transport=sim.link.host_end)
    with pytest.raises(LiftError, match=r"^lift not connected: handshake pending$"):
        driver.set_velocity(0.01, 0.0)
    assert driver.stop(0.0) is None  # no port open: nothing to send it on
    driver.service(0.0)  # the port opens; the handshake is not done yet
    assert driver.port_open and not driver.ready
    sent = bytearray()
    sim.link.tx_filter = lambda data: sent.extend(data) or data
    assert driver.stop(0.0) is not None  # a STOP goes out whenever the port is open
    sim.step()
    assert protocol.STOP in [t for t, _s, _p in protocol.FrameReader().feed(bytes(sent))]


def test_a_spark_float_setpoint_saturates_at_the_float32_range_and_passes_in_range() -> None:
    sig = SparkFrames.load().frame("VELOCITY_SETPOINT").signal("SETPOINT")
    f32_max = 3.4028234663852886e38
    assert sig.clamp(1e40) == f32_max and sig.clamp(-1e40) == -f32_max
    assert sig.clamp(1.5) == 1.5
    with pytest.raises(FrameValueError, match="NaN refused"):
        sig.clamp(math.nan)


def test_a_fresh_frame_set_encodes_a_setpoint_as_the_general_encoder_does() -> None:
    fresh = SparkFrames.load()  # its encode plans are built on first use, here
    values = {"SETPOINT": 12.5, "ARBITRARY_FEEDFORWARD": -0.25, "PID_SLOT": 1,
              "ARBITRARY_FEEDFORWARD_UNITS": 0}
    fast = fresh.encode("VELOCITY_SETPOINT", 3, **values)
    assert fast == SparkFrames.load().encode_generic("VELOCITY_SETPOINT", 3, **values)
    assert fresh.decode("VELOCITY_SETPOINT", fast)["SETPOINT"] == 12.5


def test_an_unaddressed_spark_frame_refuses_a_device_id_naming_it() -> None:
    frames = SparkFrames.load()
    assert frames.arbitration_id("SECONDARY_HEARTBEAT") == frames.arbitration_id(
        "SECONDARY_HEARTBEAT", 0)
    with pytest.raises(FrameError, match="SECONDARY_HEARTBEAT is not addressed to one device; "
                                         "got device 3"):
        frames.arbitration_id("SECONDARY_HEARTBEAT", 3)


def test_a_joint_number_that_is_not_an_integer_is_refused() -> None:
    for joint in (2.0, True, 0, 7):
        with pytest.raises(pf.PiperFrameError, match="joint number"):
            encode_mit(joint, 0.0, 0.0, 0.0, 0.0, 0.0)  # type: ignore[arg-type]


def test_a_numeric_string_mit_value_encodes_as_the_number_and_a_short_column_is_named() -> None:
    assert encode_mit(2, "0.5", 0, 10, "1", 0) == encode_mit(2, 0.5, 0.0, 10.0, 1.0, 0.0)
    six = [0.0] * 6
    with pytest.raises(pf.PiperFrameError) as e:
        encode_mit_arm(six, six, six, [0.0] * 5, six)
    assert (e.value.field, str(e.value)) == ("kd", "PiPER MIT kd: 5 values, need 6")
