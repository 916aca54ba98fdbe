"""The wire format: round trips, and a decoder that refuses everything else with a named error."""

from __future__ import annotations

import math
from typing import Any

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from yor_client import messages as m
from yor_client.errors import MessageError, ReplayError, StaleError

from yor_host.api.server import WireError
from yor_host.core.errors import ProtocolError, YorError

C = {"seq": 7, "stamp_s": 12.5, "lease": "abc"}

EXAMPLES: list[Any] = [
    m.LeaseAcquire(seq=1, stamp_s=0.0, source="cli", subsystems=["lift", "base"], timeout_s=0.5),
    m.LeaseRenew(**C), m.LeaseRelease(**C),
    m.BaseVelocity(**C, vx_mps=0.2, vy_mps=-0.1, omega_radps=0.3),
    m.BaseMoveTo(**C, x_m=1.0, y_m=0.0, yaw_rad=0.1, frame="base"),
    m.NavigateTo(**C, x_m=2.0, y_m=1.0, yaw_rad=-1.0),
    m.LiftHeight(**C, height_m=0.9), m.LiftVelocity(**C, v_mps=-0.01), m.LiftHome(**C),
    m.ArmJoints(**C, arm="left", q=np.linspace(-1, 1, 6)),
    m.ArmPose(**C, arm="right", pos=np.array([0.3, 0.1, 0.2]), quat=np.array([1.0, 0, 0, 0])),
    m.ArmPose(**C, arm="left", pos=np.array([0.3, 0.1, 0.2]), quat=np.array([1.0, 0, 0, 0]),
              slack_m=0.02, slack_rad=0.05),
    m.ArmPark(**C, arm="left"), m.ArmDisableParked(**C, arm="right"),
    m.ArmStiffness(**C, arm="left", kp=np.full(6, 10.0), kd=np.full(6, 0.5)),
    m.ArmHoldWorld(**C, arm="right", hold=False),
    m.ArmPoseWorld(**C, arm="left", pos=np.array([1.2, -0.3, 0.9]),
                   quat=np.array([0.0, 1.0, 0.0, 0.0])),
    m.GripperCommand(**C, side="left", position_rad=-0.1, current_ma=300.0),
    m.Stop(**C, subsystems=["lift"]),
    m.Enable(seq=2, stamp_s=1.0, source="cli", subsystems=["lift"]),
    m.Reset(seq=3, stamp_s=1.0, source="cli"), m.EStop(seq=4, stamp_s=1.0, reason="test"),
    # Sensor inputs (tests/api/test_sensors.py): a cloud's float32 points stay float32 on the wire.
    m.SlamPose(seq=5, stamp_s=1.0, source="slam", age_s=0.01, position_m=np.array([1.0, 2, 0]),
               quat_wxyz=np.array([1.0, 0, 0, 0]), ok=False, loop_closure=True),
    m.DepthCloud(seq=6, stamp_s=1.0, source="camera", age_s=0.05,
                 points_camera=np.arange(24, dtype=np.float32).reshape(8, 3),
                 base_t_camera=np.eye(4)),
]


def _eq(a: Any, b: Any) -> bool:
    if type(a) is not type(b):
        return False
    for f in a.__struct_fields__:
        x, y = getattr(a, f), getattr(b, f)
        if isinstance(x, np.ndarray):
            if not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda x: type(x).__name__)
def test_every_request_round_trips(msg: Any) -> None:
    frames = m.encode(msg)
    assert all(isinstance(f, bytes) for f in frames)
    assert _eq(m.decode_request(frames), msg)


def test_arrays_travel_as_raw_frames_named_in_the_header() -> None:
    frames = m.encode(EXAMPLES[10])  # ArmPose: pos then quat
    assert len(frames) == 3
    header = msgspec.msgpack.decode(frames[0])
    assert header["pos"] == {"frame": 1, "dtype": "<f8", "shape": [3]}
    assert np.frombuffer(frames[2], "<f8").tolist() == [1.0, 0.0, 0.0, 0.0]


def _state() -> m.RobotState:
    arm = m.ArmState(q=np.arange(6.0), qd=np.zeros(6), tau=np.ones(6),
                     ee_pos=np.array([.1, .2, .3]), ee_quat=np.array([1.0, 0, 0, 0]))
    return m.RobotState(
        stamp_s=3.0, seq=9, estopped=True, estop_reason="x",
        subsystems={"lift": m.SubsystemStatus(state="enabled", faults=["a"])},
        lift=m.LiftState(height_m=0.8, velocity_mps=0.0, homed=True, moving=False),
        base=m.BaseState(odom=m.Pose2(1, 2, 3), fused=m.Pose2(1.1, 2, 3), vx_mps=0.1),
        arms={"left": arm}, grippers={"left": m.GripperState(position_rad=0.2, current_ma=50)},
        nav=m.NavStatus(status="idle"))


def test_state_and_reply_round_trip() -> None:
    s = _state()
    back = m.decode_state(m.encode(s))
    assert back.lift == s.lift and back.base == s.base and back.nav == s.nav
    assert np.array_equal(back.arms["left"].ee_pos, s.arms["left"].ee_pos)
    r = m.Reply(seq=3, status="refused", subsystem="lift", field="height_m", value="2.0",
                limit="range")
    assert m.decode_reply(m.encode(r)) == r


def test_the_state_says_which_arms_are_held_in_the_world_and_which_reach() -> None:
    s = _state()
    assert s.world_holds == [] and s.reaching == []  # by default: none
    s.world_holds, s.reaching = ["left"], ["right"]
    back = m.decode_state(m.encode(s))
    assert back.world_holds == ["left"] and back.reaching == ["right"]
    bad = msgspec.msgpack.decode(m.encode(s)[0])
    bad["world_holds"] = ["middle"]
    with pytest.raises(MessageError, match="world_holds"):
        m.decode_state([msgspec.msgpack.encode(bad), *m.encode(s)[1:]])


def _refused(frames: list[bytes]) -> MessageError:
    with pytest.raises(MessageError) as info:
        m.decode_request(frames)
    return info.value


def _header(msg: Any) -> dict[str, Any]:
    h: dict[str, Any] = msgspec.msgpack.decode(m.encode(msg)[0])
    return h


def test_nan_and_inf_are_refused_naming_the_field() -> None:
    e = _refused(m.encode(m.BaseVelocity(**C, vx_mps=0.0, vy_mps=math.nan, omega_radps=0.0)))
    assert e.field == "vy_mps" and "finite" in e.limit
    e = _refused(m.encode(m.ArmJoints(**C, arm="left", q=np.array([0, 0, 0, np.inf, 0, 0]))))
    assert e.field == "q[3]" and "finite" in e.limit
    e = _refused(m.encode(m.LeaseAcquire(seq=1, stamp_s=math.inf, source="cli",
                                         subsystems=["lift"])))
    assert e.field == "stamp_s"


def test_wrong_types_unknown_fields_and_types_are_refused() -> None:
    h = _header(EXAMPLES[6]) | {"height_m": "high"}
    assert _refused([msgspec.msgpack.encode(h)]).field == "height_m"
    h = _header(EXAMPLES[6]) | {"speed": 1.0}
    e = _refused([msgspec.msgpack.encode(h)])
    assert "speed" in str(e)
    h = _header(EXAMPLES[6]) | {"type": "lift_teleport"}
    assert _refused([msgspec.msgpack.encode(h)]).field == "type"
    h = _header(EXAMPLES[6]) | {"seq": True}
    assert _refused([msgspec.msgpack.encode(h)]).field == "seq"
    assert _refused([b"\xc1garbage"]).field == "message"
    assert _refused([]).field == "frames"


def test_oversized_and_malformed_arrays_are_refused_naming_the_field_and_limit() -> None:
    e = _refused(m.encode(m.ArmJoints(**C, arm="left", q=np.zeros(1000))))
    assert e.field == "q" and "limit of 64" in e.limit
    e = _refused(m.encode(m.ArmJoints(**C, arm="left", q=np.zeros(5))))
    assert e.field == "q" and "(6,)" in e.limit
    frames = m.encode(EXAMPLES[9])
    assert _refused([frames[0], frames[1][:-1]]).field == "q"  # truncated frame
    assert _refused([frames[0]]).field == "q"  # missing frame
    assert _refused([*frames, b"x"]).field == "frames"  # a frame the header does not name
    h = _header(EXAMPLES[9])
    h["q"]["dtype"] = "|O"
    assert "dtype" in _refused([msgspec.msgpack.encode(h), frames[1]]).limit
    big = m.Limits(max_message_bytes=100)
    with pytest.raises(MessageError, match="limit of 100"):
        m.decode_request(m.encode(EXAMPLES[9]), big)


def test_replays_and_stale_commands_are_refused() -> None:
    g = m.CommandGuard(max_age_s=0.2)
    g.check(1, 100.0, now_s=5.0)
    g.check(2, 100.1, now_s=5.1)
    with pytest.raises(ReplayError) as r:
        g.check(2, 100.2, now_s=5.2)
    assert r.value.field == "seq" and "replay" in r.value.limit
    with pytest.raises(ReplayError):
        g.check(1, 100.3, now_s=5.3)
    with pytest.raises(StaleError) as s:  # sent at 100.15, arrives 0.35 s later than the best
        g.check(3, 100.15, now_s=5.5)
    assert s.value.field == "stamp_s" and "0.200" in s.value.limit
    with pytest.raises(StaleError, match="ran back"):
        g.check(4, 99.0, now_s=5.5)
    g.check(5, 100.5, now_s=5.5)  # a refused request does not poison the lease


def test_the_robot_wraps_message_errors_into_its_own_root() -> None:
    e = WireError(MessageError("q[2]", "must be finite", math.nan))
    assert isinstance(e, ProtocolError) and isinstance(e, YorError)
    assert e.field == "q[2]" and e.limit == "must be finite"


# -- the decoder under fuzzing ---------------------------------------------------------------


def _all_finite(value: Any) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, np.ndarray):
        return bool(np.all(np.isfinite(value)))
    if isinstance(value, msgspec.Struct):
        return all(_all_finite(getattr(value, f)) for f in value.__struct_fields__)
    if isinstance(value, dict):
        return all(_all_finite(v) for v in value.values())
    if isinstance(value, list):
        return all(_all_finite(v) for v in value)
    return True


def _decode_or_refuse(frames: list[bytes]) -> None:
    try:
        msg = m.decode_request(frames)
    except MessageError:
        return
    assert _all_finite(msg)


@settings(max_examples=150)
@given(st.lists(st.binary(max_size=200), min_size=0, max_size=4))
def test_random_frames_decode_or_are_refused(frames: list[bytes]) -> None:
    _decode_or_refuse(frames)


_values = st.one_of(st.none(), st.booleans(), st.integers(-(2**63), 2**64 - 1),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
                    st.binary(max_size=8), st.lists(st.floats(), max_size=7),
                    st.dictionaries(st.text(max_size=6), st.integers(-(2**63), 2**63 - 1),
                                    max_size=3))


@settings(max_examples=200)
@given(st.sampled_from(EXAMPLES), st.data())
def test_mutated_valid_messages_decode_or_are_refused(msg: Any, data: st.DataObject) -> None:
    frames = m.encode(msg)
    header = _header(msg)
    keys = [*header, "bogus"]
    for _ in range(data.draw(st.integers(1, 3))):
        header[data.draw(st.sampled_from(keys))] = data.draw(_values)
    out = [msgspec.msgpack.encode(header), *frames[1:]]
    if data.draw(st.booleans()) and len(frames) > 1:  # and flip bytes in an array frame
        i = data.draw(st.integers(1, len(frames) - 1))
        raw = bytearray(out[i])
        for _ in range(data.draw(st.integers(1, 4))):
            if raw:
                raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
        out[i] = bytes(raw)
    _decode_or_refuse(out)


@pytest.mark.slow
@settings(max_examples=20000)
@given(st.lists(st.binary(max_size=400), min_size=1, max_size=6))
def test_long_random_frames_fuzz(frames: list[bytes]) -> None:
    _decode_or_refuse(frames)
