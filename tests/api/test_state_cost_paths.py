"""The network interface's cheaper paths give exactly what the general ones give (#11, the
``yor-api`` thread's CPU): the navigation status read without the snapshot's dict, the arms'
members from the end-effector cache (shared, read-only arrays), the encoder's frames for arrays
already in wire form, and the decoder's finiteness check by a sum for small arrays."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from yor_client import messages as m
from yor_client.errors import MessageError

from yor_host.api.runtime_link import _nav, nav_status
from yor_host.config import load_config
from yor_host.kinematics.se2 import SE2
from yor_host.runtime.robot import NavSetup, RobotRuntime
from yor_host.runtime.state import arm_arrays, nav_state

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "runtime"))


def _wire(nav: m.NavStatus) -> list[bytes]:
    return m.encode(m.RobotState(stamp_s=0.0, seq=0, nav=nav))


def test_the_nav_status_equals_the_snapshots_in_every_phase_and_follows_each_change() -> None:
    cfg = load_config()
    rt = RobotRuntime(cfg, nav=NavSetup.from_config(cfg), subsystems=())
    seen: list[m.NavStatus] = []

    def same() -> m.NavStatus:
        ours = nav_status(rt)
        for reference in (_nav(nav_state(rt, lean=True)), _nav(nav_state(rt))):
            assert ours == reference
            assert _wire(ours) == _wire(reference)
        assert not seen or ours != seen[-1], "a change shows up in the very next status"
        seen.append(ours)
        return ours

    assert same().status == "idle"
    rt.navigate_to(SE2(1.0, 0.5, 0.3))
    assert same().goal == m.Pose2(1.0, 0.5, 0.3)
    rt.move_to(SE2(0.2, 0.1, 0.0), "base")
    assert (s := same()).mode == "move_to" and s.frame == "odom"
    rt.cancel_navigation("cancelled by the test")
    assert same().message == "cancelled by the test"
    rt.move_to(SE2(-0.4, 0.0, 1.0), "map")
    assert same().frame == "map"
    rt.feed_slam(SE2(0.0, 0.0, 0.0), rt.clock.now(), ok=False)
    assert (s := same()).slam_poses == 1 and not s.slam_ok
    rt.feed_cloud(np.zeros((4, 3)), np.eye(4), rt.clock.now())
    assert same().clouds == 1
    bare = RobotRuntime(cfg, subsystems=())  # no navigation configured
    assert nav_status(bare) == _nav(nav_state(bare)) and nav_status(bare).status == "unavailable"


def _reference_frames(arrays: list[np.ndarray]) -> list[tuple[dict[str, Any], bytes]]:
    """What the encoder made of each array before its fast path: the conversion's bytes."""
    out = []
    for i, a in enumerate(arrays):
        dtype = "<f4" if a.dtype == np.float32 else "<f8"
        c = np.ascontiguousarray(a, dtype=dtype)
        out.append(({"frame": i + 1, "dtype": dtype, "shape": list(c.shape)}, c.tobytes()))
    return out


@pytest.mark.parametrize("array", [
    np.arange(6.0), np.array(2.5), np.arange(12.0)[::2], np.ones(3, np.float32),
    np.arange(3.0).astype(">f8"), np.arange(3), np.arange(6.0).reshape(2, 3).T,
    np.zeros((0, 3)), np.array((np.arange(6.0), np.ones(6)))[1]],
    ids=["f8", "0-d", "strided", "f4", "big-endian", "int", "transposed", "empty", "row"])
def test_every_array_encodes_to_the_conversions_frames(array: np.ndarray) -> None:
    arm = m.ArmState(q=array, qd=array, tau=array, ee_pos=array, ee_quat=array)
    frames = m.encode(m.RobotState(stamp_s=0.0, seq=0, arms={"left": arm}))
    header = msgspec.msgpack.decode(frames[0])["arms"]["left"]
    expected = _reference_frames([array] * 5)
    assert [header[k] for k in ("q", "qd", "tau", "ee_pos", "ee_quat")] == [e[0] for e in expected]
    assert frames[1:] == [e[1] for e in expected]


def _slam(position: list[float]) -> list[bytes]:
    return m.encode(m.SlamPose(seq=1, stamp_s=1.0, source="slam",
                               position_m=np.array(position, dtype=np.float64),
                               quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0])))


def test_the_finiteness_check_by_sum_keeps_every_verdict() -> None:
    # A sum that overflows (every number finite): accepted, as by the element-wise check.
    got = m.decode_request(_slam([1e308, 1e308, -0.0]))
    assert isinstance(got, m.SlamPose) and got.position_m.tolist() == [1e308, 1e308, -0.0]
    for bad, index in (([0.0, float("nan"), float("inf")], 1), ([1.0, 2.0, -float("inf")], 2),
                       ([float("inf"), -float("inf"), 0.0], 0)):
        with pytest.raises(MessageError) as e:
            m.decode_request(_slam(bad))
        assert e.value.field == f"position_m[{index}]" and e.value.limit == "must be finite"
    # Above the small-array size, the element-wise check names the first one as ever.
    pts = np.zeros((30, 3), dtype=np.float32)
    pts[7, 2] = np.inf
    frames = m.encode(m.DepthCloud(seq=1, stamp_s=1.0, source="camera", points_camera=pts,
                                   base_t_camera=np.eye(4)))
    with pytest.raises(MessageError) as e:
        m.decode_request(frames)
    assert e.value.field == "points_camera[23]"


def test_the_arms_members_are_the_models_pose_of_the_measured_angles_at_every_read() -> None:
    from runtime_rig import start_devices

    cfg = load_config()
    devs = start_devices()
    rt = RobotRuntime(cfg, lift_transport=devs.lift.open, can_buses=devs.host_buses)
    try:
        with rt:
            model, sub = rt.wiring.arm_model, rt.wiring.arms["left"]
            reads: list[tuple[tuple[float, ...], Any]] = []
            end = time.monotonic() + 30.0
            while len({q for q, _ in reads}) < 3:  # the held arm's angles change between reads
                assert time.monotonic() < end, "the left arm measured at three poses"
                with rt.lock:
                    parts = arm_arrays(rt, "left", sub)
                    if parts is not None:
                        q = tuple(sub.driver.state.q)
                        pos, quat = model.ee_pose("left", np.asarray(q), sub.lift_travel_m())
                        np.testing.assert_array_equal(parts[0], np.asarray(q))
                        assert parts[3].tolist() == pos.tolist()  # the pose at these angles,
                        assert parts[4].tolist() == quat.tolist()  # never an older one
                        again = arm_arrays(rt, "left", sub)
                        assert again is not None and again[3] is parts[3]  # shared while still
                        assert not parts[3].flags.writeable and not parts[4].flags.writeable
                        reads.append((q, parts))
                time.sleep(0.02)
    finally:
        rt.stop()
        devs.close()


def test_the_base_twist_is_the_kinematics_answer_for_the_states_bit_for_bit() -> None:
    import can

    from yor_host.api.runtime_link import _twist_of
    from yor_host.hal.swerve import SwerveDriver
    from yor_host.hal.swerve_config import load_swerve_config
    from yor_host.kinematics.swerve import ModuleState

    bus = can.Bus(interface="virtual", channel="twist-cache")
    try:
        drv = SwerveDriver(bus, load_swerve_config())
        kin = drv.kinematics

        def bits(v: Any) -> bytes:
            import struct

            return struct.pack("<3d", *v)

        rows = [(0.1, 0.2), (0.1, 0.2), (0.0, 0.0), (-0.0, 0.0), (-0.0, -0.0), (0.3, -1.2),
                (0.1, 0.2)]
        last = None
        for speed, angle in rows:
            states = tuple(ModuleState(speed, angle + 0.1 * i) for i in range(4))
            s = kin.to_chassis_speeds(states)
            got = _twist_of(drv, states)
            assert got is not None
            assert bits(got) == bits((s.vx_mps, s.vy_mps, s.omega_radps)), (speed, angle)
            row = bits((speed, angle, 0.0))
            if last is not None and last[0] == row:
                assert got is last[1]  # the same states again: the last answer, not a solve
            last = (row, got)
    finally:
        bus.shutdown()


_slam_values = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**63), 2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=4),
    st.sampled_from(["<f8", "<f4", ">f8", "<i8"]),
    st.lists(st.integers(-1, 5), max_size=5),
    st.fixed_dictionaries({"frame": st.integers(-1, 3), "dtype": st.sampled_from(["<f8", "<f4"]),
                           "shape": st.lists(st.integers(0, 5), max_size=2)}))


def _cmp_fields(a: Any, b: Any) -> None:
    assert type(a) is type(b) is m.SlamPose
    for f in a.__struct_fields__:
        x, y = getattr(a, f), getattr(b, f)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), f
        else:
            assert type(x) is type(y) and x == y, f


@settings(max_examples=300)
@given(st.data())
def test_the_slam_fast_path_accepts_only_what_the_general_decoder_accepts_as_the_same(
        data: st.DataObject) -> None:
    """Whenever the short path returns a pose, the general decoder accepts the same frames and
    gives the same message, bit for bit; whatever the short path declines goes the general way
    (so every refusal is the general decoder's, as before)."""
    dtype = data.draw(st.sampled_from([np.float64, np.float32]))
    odd = data.draw(st.booleans())  # NaN and inf among the numbers, or only finite ones
    floats = st.floats(allow_nan=odd, allow_infinity=odd, width=32 if dtype is np.float32
                       else 64)
    msg = m.SlamPose(seq=data.draw(st.integers(0, 2**63 - 1)),
                     stamp_s=data.draw(st.floats(allow_nan=odd, allow_infinity=odd)),
                     source="slam", age_s=data.draw(st.floats(-1.0, 1.0)),
                     position_m=np.array(data.draw(st.lists(floats, min_size=3, max_size=3)),
                                         dtype=dtype),
                     quat_wxyz=np.array(data.draw(st.lists(floats, min_size=4, max_size=4)),
                                        dtype=dtype),
                     ok=data.draw(st.booleans()), loop_closure=data.draw(st.booleans()))
    frames = m.encode(msg)
    header: dict[str, Any] = msgspec.msgpack.decode(frames[0])
    kind = data.draw(st.sampled_from(["none", "field", "entry", "frames", "limits"]))
    if kind == "field":  # a header field (or a new one) given another value
        for _ in range(data.draw(st.integers(1, 2))):
            header[data.draw(st.sampled_from([*header, "bogus"]))] = data.draw(_slam_values)
    if kind == "entry":  # an array's own entry: its frame, dtype or shape
        ref = header[data.draw(st.sampled_from(["position_m", "quat_wxyz"]))]
        ref[data.draw(st.sampled_from(["frame", "dtype", "shape"]))] = data.draw(
            st.sampled_from([1, 2, 0, 3, True, "<f4", "<f8", ">f8", [3], [4], [1, 3], [3, 1],
                             [2, 2], [], [1, 4], 3.0]))
    out = [msgspec.msgpack.encode(header), *frames[1:]]
    if kind == "frames":  # frames missing, or one more
        out = out[:data.draw(st.integers(1, 3))] + data.draw(st.lists(st.binary(max_size=40),
                                                                      max_size=1))
    limits = m.REQUEST_LIMITS
    if kind == "limits":
        limits = data.draw(st.sampled_from([m.Limits(100, 64), m.Limits(65536, 3),
                                            m.Limits(len(b"".join(out)), 4),
                                            m.Limits(len(b"".join(out)) - 1, 4)]))
    fast = m._slam_fast(out, limits)
    try:
        general = m._decode_request(out, limits, m.CLOUD_LIMITS)
    except MessageError:
        assert fast is None
        return
    if fast is not None:
        _cmp_fields(fast, general)
    assert m.decode_request(out, limits) is not None
