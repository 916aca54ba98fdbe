"""SPARK driver (yor_host.hal.spark): frames through the codec, statuses with ages, parameters."""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator

import can
import pytest

from hil_sim.lockstep import SteppedClock
from hil_sim.spark import EmulatedBase
from hil_sim.swerve_plant import SwervePlant
from yor_host.hal import spark_frames as sf
from yor_host.hal.spark import (
    FeedforwardUnits,
    ParamResult,
    SparkBus,
    SparkClient,
    SparkController,
    SparkError,
    heartbeat_message,
)
from yor_host.hal.swerve_config import SwerveConfig, load_swerve_config

_names = itertools.count()


def channel() -> str:
    return f"test_spark_driver_{next(_names)}"


@pytest.fixture(scope="module")
def cfg() -> SwerveConfig:
    return load_swerve_config()


@pytest.fixture
def pair() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    name = channel()
    host = can.Bus(interface="virtual", channel=name)
    other = can.Bus(interface="virtual", channel=name)
    yield host, other
    host.shutdown()
    other.shutdown()


@pytest.fixture
def rig(cfg: SwerveConfig) -> Iterator[tuple[SparkBus, EmulatedBase, SteppedClock]]:
    name = channel()
    host = can.Bus(interface="virtual", channel=name)
    emu_bus = can.Bus(interface="virtual", channel=name)
    emu = EmulatedBase(emu_bus, SwervePlant(seed=3), cfg)
    yield SparkBus(host), emu, SteppedClock(emu)
    host.shutdown()
    emu_bus.shutdown()


def drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (msg := bus.recv(timeout=0.0)) is not None:
        out.append(msg)
    return out


# -- heartbeat --------------------------------------------------------------------------------


def test_heartbeat_is_the_secondary_heartbeat_never_the_roborio_one(cfg: SwerveConfig) -> None:
    msg = heartbeat_message(cfg.device_ids)
    assert msg.arbitration_id == 0x02052C80
    assert msg.arbitration_id != sf.ROBORIO_HEARTBEAT_ID == 0x01011840
    assert msg.is_extended_id and len(msg.data) == 8
    field = int.from_bytes(msg.data, "little")
    assert field == sum(1 << d for d in range(1, 9))  # bit N = device N, IDs 1..8
    assert heartbeat_message(()).data == bytes(8)


def test_bus_refuses_to_send_the_roborio_heartbeat(pair: tuple[can.BusABC, can.BusABC]) -> None:
    host, other = pair
    sparks = SparkBus(host)
    with pytest.raises(SparkError, match="roboRIO heartbeat"):
        sparks.send(can.Message(arbitration_id=sf.ROBORIO_HEARTBEAT_ID, data=bytes(8),
                                is_extended_id=True))
    assert drain(other) == []


# -- setpoints --------------------------------------------------------------------------------


def test_setpoints_carry_value_feedforward_and_slot(pair: tuple[can.BusABC, can.BusABC]) -> None:
    host, other = pair
    ctrl = SparkController(SparkBus(host), 7, "azimuth")
    assert ctrl.set_position(1.25, feedforward=0.5, pid_slot=2)
    assert ctrl.set_velocity(-0.3, feedforward=-0.1, pid_slot=1,
                             ff_units=FeedforwardUnits.DUTY_CYCLE)
    pos, vel = drain(other)
    assert pos.arbitration_id == 0x02050100 | 7 and vel.arbitration_id == 0x02050000 | 7
    p = sf.decode("POSITION_SETPOINT", pos.data)
    assert p["SETPOINT"] == 1.25 and p["PID_SLOT"] == 2
    assert p["ARBITRARY_FEEDFORWARD"] == pytest.approx(0.5, abs=1e-3)
    assert p["ARBITRARY_FEEDFORWARD_UNITS"] == 0
    v = sf.decode("VELOCITY_SETPOINT", vel.data)
    assert v["SETPOINT"] == pytest.approx(-0.3) and v["PID_SLOT"] == 1
    assert v["ARBITRARY_FEEDFORWARD_UNITS"] == 1


@pytest.mark.parametrize("kwargs", [{"value": math.nan}, {"value": math.inf},
                                    {"value": 1.0, "pid_slot": 4},
                                    {"value": 1.0, "feedforward": 40.0}])
def test_bad_setpoints_are_refused_not_sent(pair: tuple[can.BusABC, can.BusABC],
                                            kwargs: dict[str, float]) -> None:
    host, other = pair
    ctrl = SparkController(SparkBus(host), 1, "drive")
    with pytest.raises(SparkError, match="drive ID 1"):
        ctrl.set_velocity(**kwargs)  # type: ignore[arg-type]
    assert drain(other) == []


def test_ids_outside_1_to_62_are_refused(pair: tuple[can.BusABC, can.BusABC]) -> None:
    sparks = SparkBus(pair[0])
    for bad in (0, 63):
        with pytest.raises(sf.FrameError):
            SparkController(sparks, bad)


# -- status decoding --------------------------------------------------------------------------


def test_status_frames_decode_to_typed_stamped_values(
        pair: tuple[can.BusABC, can.BusABC]) -> None:
    host, device = pair
    sparks = SparkBus(host)
    ctrl = SparkController(sparks, 5, "azimuth")
    device.send(sf.message("STATUS_0", 5, APPLIED_OUTPUT=-0.5, VOLTAGE=12.1, CURRENT=3.0,
                           MOTOR_TEMPERATURE=31, INVERTED=True))
    device.send(sf.message("STATUS_1", 5, SENSOR_FAULT=True, CAN_STICKY_FAULT=True,
                           STALL_WARNING=True, HAS_RESET_STICKY_WARNING=True,
                           RESERVED_ACTIVES=0, RESERVED_STICKIES=0))
    device.send(sf.message("STATUS_2", 5, PRIMARY_ENCODER_VELOCITY=10.0,
                           PRIMARY_ENCODER_POSITION=-2.5))
    assert sparks.service(1.0) == 3
    device.send(sf.message("STATUS_5", 5, DUTY_CYCLE_ENCODER_VELOCITY=0.5,
                           DUTY_CYCLE_ENCODER_POSITION=3.0))
    assert sparks.service(1.02) == 1
    st = ctrl.status
    assert st.status0 is not None and st.status1 is not None
    assert st.status0.applied_output == pytest.approx(-0.5, abs=1e-4)
    assert st.bus_voltage_v == pytest.approx(12.1, abs=0.01)
    assert st.status0.current_a == pytest.approx(3.0, abs=0.04)
    assert st.status0.motor_temperature_c == 31 and st.status0.inverted
    assert not st.status0.primary_heartbeat_lock
    assert st.faults == ("SENSOR_FAULT",) and st.sticky_faults == ("CAN_FAULT",)
    assert st.status1.warnings == ("STALL_WARNING",)
    assert st.status1.sticky_warnings == ("HAS_RESET_WARNING",)
    assert st.primary_encoder is not None and st.primary_encoder.position == -2.5
    assert st.duty_cycle_encoder is not None and st.duty_cycle_encoder.position == 3.0
    # arrival times are the host's now_s of the service() call that read each frame
    assert st.arrival_s("STATUS_0") == 1.0 and st.arrival_s("STATUS_5") == 1.02
    assert st.status0.age_s(1.05) == pytest.approx(0.05)
    assert st.age_s("STATUS_5", 1.05) == pytest.approx(0.03)
    assert not st.is_stale("STATUS_5", 1.05, 0.05) and st.is_stale("STATUS_0", 1.051, 0.05)
    assert st.is_stale("STATUS_3", 0.0, 1e9)  # never received: infinitely old


def test_frames_for_others_remote_requests_and_junk_are_not_taken_as_status(
        pair: tuple[can.BusABC, can.BusABC]) -> None:
    host, other = pair
    sparks = SparkBus(host)
    ctrl = SparkController(sparks, 2)
    other.send(sf.message("STATUS_0", 3, APPLIED_OUTPUT=0.0, VOLTAGE=12.0, CURRENT=0.0,
                          MOTOR_TEMPERATURE=20))  # another device
    other.send(sf.request("GET_FIRMWARE_VERSION", 2))  # someone else's RTR
    other.send(can.Message(arbitration_id=0x123, data=b"\x01"))  # 11-bit
    other.send(sf.message("VELOCITY_SETPOINT", 2, SETPOINT=1.0, ARBITRARY_FEEDFORWARD=0.0,
                          PID_SLOT=0, ARBITRARY_FEEDFORWARD_UNITS=0))  # a host frame
    other.send(can.Message(arbitration_id=sf.arbitration_id("STATUS_0", 2), data=b"\x00",
                           is_extended_id=True))  # wrong length
    sparks.service(0.5)
    assert ctrl.status.status0 is None and ctrl.firmware is None
    assert sparks.stats.remote_requests_seen == 1
    assert sparks.stats.foreign_frames == 4
    assert ctrl.decode_errors == 1


def test_no_reader_thread_and_a_flood_cannot_hold_service(
        pair: tuple[can.BusABC, can.BusABC]) -> None:
    host, other = pair
    sparks = SparkBus(host)
    for _ in range(50):
        other.send(can.Message(arbitration_id=0x7FF, data=b""))
    assert sparks.service(0.0) == 50
    assert sparks.service(0.0) == 0  # nothing waiting: returns at once


# -- against the emulated base ----------------------------------------------------------------


def test_firmware_version_is_an_rtr_request_with_dlc_8(
        rig: tuple[SparkBus, EmulatedBase, SteppedClock]) -> None:
    sparks, _emu, clock = rig
    ctrl = SparkController(sparks, 1, "drive", "FL drive (ID 1)")
    req = sf.request("GET_FIRMWARE_VERSION", 1)
    assert req.is_remote_frame and req.dlc == 8 and len(req.data) == 0
    fw = SparkClient(sparks, clock).firmware_version(ctrl)
    assert (fw.major, fw.minor, fw.build) == (25, 1, 0)
    assert str(fw) == "25.1.0"


def test_statuses_arrive_at_their_configured_periods_and_go_stale_when_the_node_stops(
        rig: tuple[SparkBus, EmulatedBase, SteppedClock]) -> None:
    sparks, _emu, clock = rig
    drive = SparkController(sparks, 1, "drive")
    azimuth = SparkController(sparks, 5, "azimuth")
    SparkClient(sparks, clock).spin(0.3)
    now = clock.now()
    for ctrl, feedback in ((drive, "STATUS_2"), (azimuth, "STATUS_5")):
        for name in ("STATUS_0", "STATUS_1", feedback):
            assert not ctrl.status.is_stale(name, now, 0.1), (ctrl.name, name)
    assert drive.status.bus_voltage_v == pytest.approx(12.0, abs=0.1)
    assert azimuth.status.duty_cycle_encoder is not None
    # the emulated base stops (the clock still runs): everything goes stale within 0.1 s
    clock.target = None
    client = SparkClient(sparks, clock)
    client.spin(0.05)
    assert not drive.status.is_stale("STATUS_0", clock.now(), 0.1)
    client.spin(0.1)
    for name in ("STATUS_0", "STATUS_2"):
        assert drive.status.is_stale(name, clock.now(), 0.1)
    assert azimuth.status.is_stale("STATUS_5", clock.now(), 0.1)


def test_parameter_write_read_persist_with_result_codes(
        rig: tuple[SparkBus, EmulatedBase, SteppedClock]) -> None:
    sparks, emu, clock = rig
    ctrl = SparkController(sparks, 1, "drive", "FL drive (ID 1)")
    client = SparkClient(sparks, clock)
    res = client.write_parameter(ctrl, "P 0", 0.5)
    assert res.ok and res.result == "SUCCESS" and res.param_id == 13
    assert res.param_type == sf.ParamType.FLOAT32
    assert client.read_parameter(ctrl, "P 0").value == 0.5
    assert emu.controller("FL", "drive").parameter("P 0") == 0.5
    assert emu.controller("FL", "drive").persisted_parameter("P 0") == pytest.approx(0.04)
    assert client.persist(ctrl).result_code == 0
    assert emu.controller("FL", "drive").persisted_parameter("P 0") == 0.5
    # a read-only parameter: the result code comes back and is reported by name
    with pytest.raises(SparkError, match=r"parameter 155 \(Product Id\).*ACCESS_MODE"):
        client.write_parameter(ctrl, "Product Id", 1)
    refused = client.write_parameter(ctrl, "Product Id", 1, check=False)
    assert refused.result_code == ParamResult.ACCESS_MODE and not refused.ok
    # the dual read gives both parameters of the pair; Product Id tells a Flex
    pid = client.read_parameter(ctrl, "Product Id")
    assert pid.value == 2159 and ctrl.params[154].param_id == 154


def test_a_silent_node_times_out_with_a_clear_error(
        rig: tuple[SparkBus, EmulatedBase, SteppedClock]) -> None:
    sparks, emu, clock = rig
    emu.controller("RL", "drive").silent = True
    ctrl = SparkController(sparks, 2, "drive", "RL drive (ID 2)")
    client = SparkClient(sparks, clock)
    with pytest.raises(SparkError, match=r"timed out .* RL drive \(ID 2\).*firmware"):
        client.firmware_version(ctrl, timeout_s=0.05)
    with pytest.raises(SparkError, match=r"RL drive \(ID 2\).*parameter 13"):
        client.write_parameter(ctrl, "P 0", 0.1, timeout_s=0.05)


def test_clear_faults_clears_sticky_faults(
        rig: tuple[SparkBus, EmulatedBase, SteppedClock]) -> None:
    sparks, emu, clock = rig
    node = emu.controller("FR", "azimuth")
    node.set_fault("CAN_FAULT", active=False, sticky=True)
    node.set_fault("CAN_FAULT", active=True)
    node.set_fault("CAN_FAULT", active=False)
    ctrl = SparkController(sparks, 8, "azimuth")
    client = SparkClient(sparks, clock)
    client.spin(0.25)
    assert ctrl.status.sticky_faults == ("CAN_FAULT",) and ctrl.status.faults == ()
    assert ctrl.clear_faults()
    client.spin(0.25)
    assert ctrl.status.sticky_faults == ()
