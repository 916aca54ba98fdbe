"""The lift firmware core (firmware/pico_lift/lib/lift/) at edges its own tests leave out (found by
mutation testing, scripts/mutation.py). CPython only: the core is imported as the host does
(``yor_lift_fw``)."""

from __future__ import annotations

import importlib
import struct
import zlib
from collections.abc import Callable
from typing import Any

import pytest
from yor_lift_fw import control, params, protocol
from yor_lift_fw import crc32 as fwcrc
from yor_lift_fw.app import FLAG_BOTTOM_SWITCH, FLAG_LINK_OK, LiftApp

from hil_sim.lift_demo import home, supervised
from hil_sim.lockstep import LiftLockstep
from yor_host.config import load_config
from yor_host.hal.lift import LiftDriver


def test_the_table_crc_of_a_fresh_boot_is_the_standard_crc32() -> None:
    """The table is built on first use: a freshly imported module (as on a booted Pico without
    binascii.crc32) must build the IEEE 802.3 table, not reuse one built earlier."""
    fresh = importlib.reload(fwcrc)
    assert fresh.crc32_table(b"123456789") == 0xCBF43926  # the CRC-32 check value
    data = bytes(range(256)) * 3
    assert fresh.crc32_table(data) == zlib.crc32(data)
    assert fresh.crc32_table(b"tail", fresh.crc32_table(b"head")) == zlib.crc32(b"headtail")


def test_a_relation_refusal_names_the_field_and_the_bound_the_other_field_sets() -> None:
    p = params.defaults()
    p["travel_um"] = 600000  # a shorter column: its soft maximum must stay 10 mm below
    p["soft_max_um"] = p["travel_um"] - params.SOFT_MARGIN_UM + 1
    index, message, kind, limit = params.validate(p)  # type: ignore[misc]
    assert (index, kind, limit) == (params.INDEX["soft_max_um"], params.RELATION,
                                    p["travel_um"] - params.SOFT_MARGIN_UM)
    assert message == f"soft_max_um beyond {limit}: at least SOFT_MARGIN_UM below travel_um"


def test_a_below_minimum_refusal_names_the_field_the_value_and_the_minimum() -> None:
    p = params.defaults()
    p["counts_per_m"] = 5000
    assert params.validate(p) == (
        params.INDEX["counts_per_m"], "counts_per_m=5000 below the firmware's minimum 10000",
        params.BELOW_MIN, 10000)


def test_the_speed_cap_is_symmetric_and_includes_the_cap_itself() -> None:
    ctl = control.LiftControl(params.defaults())
    ctl.homed = True  # as after a verified homing: only the cap is under test here
    vmax = params.defaults()["v_max_um_s"]
    assert ctl.set_velocity(vmax, 0) == 0
    assert ctl.set_velocity(-vmax, 0) == 0
    assert ctl.set_velocity(vmax + 1, 0) == protocol.BAD_PAYLOAD
    assert ctl.set_velocity(-vmax - 1, 0) == protocol.BAD_PAYLOAD


def test_a_parameter_set_of_the_wrong_length_is_refused_with_its_own_ack() -> None:
    app = LiftApp(0x1234, "test-impl")
    app.feed(protocol.encode_frame(protocol.HELLO, 1, struct.pack(protocol.HELLO_FMT, 7)), 1000)
    app.take_output()
    app.feed(protocol.encode_frame(protocol.PARAMS, 2, params.pack(params.defaults())[:-1]), 1005)
    frames = protocol.FrameReader().feed(app.take_output())
    ack_list = [protocol.unpack_ack(pl) for t, _s, pl in frames if t == protocol.ACK]
    assert ack_list == [(protocol.PARAMS, 2, protocol.BAD_PARAM, 0xFF)]


def _connected_app() -> LiftApp:
    app = LiftApp(0x1234, "test-impl")
    app.feed(protocol.encode_frame(protocol.HELLO, 1, struct.pack(protocol.HELLO_FMT, 7)), 1000)
    app.take_output()
    return app


@pytest.mark.parametrize(("field", "other", "value", "limit_of"), [
    ("soft_min_um", "soft_max_um", 620000, lambda p: p["soft_max_um"]),
    ("v_cruise_um_s", "v_max_um_s", 10001, lambda p: p["v_max_um_s"]),
    ("v_home_um_s", "v_max_um_s", 10001, lambda p: p["v_max_um_s"]),
    ("telem_ms", "link_timeout_ms", 250, lambda p: p["link_timeout_ms"]),
])
def test_every_relation_between_fields_is_refused_naming_the_field_and_its_bound(
        field: str, other: str, value: int, limit_of: Callable[[dict[str, Any]], int]) -> None:
    p = params.defaults()
    p[field] = value
    bad = params.validate(p)
    assert bad is not None
    index, message, kind, limit = bad
    assert (index, kind, limit) == (params.INDEX[field], params.RELATION, limit_of(p))
    assert message.startswith(f"{field} beyond {limit!r}: ") and other in message


def test_a_sequence_number_half_the_space_ahead_is_not_newer() -> None:
    assert protocol.seq_newer(1, 0) and protocol.seq_newer(0, 0xFFFF)  # across the wrap
    assert protocol.seq_newer(0x7FFF, 0)
    assert not protocol.seq_newer(0x8000, 0)  # ambiguous: as likely 0x8000 behind
    assert not protocol.seq_newer(0, 0) and not protocol.seq_newer(0, 1)


@pytest.mark.parametrize("msg_type", [0x80, protocol.HELLO_REPLY, protocol.STATUS, 0xFF])
def test_a_lift_to_host_type_sent_to_the_lift_is_ignored_without_an_answer(msg_type: int) -> None:
    def home_ack(app: LiftApp) -> list[tuple[int, ...]]:
        app.feed(protocol.encode_frame(protocol.HOME, 2, b""), 1010)
        return [protocol.unpack_ack(pl) for t, _s, pl in
                protocol.FrameReader().feed(app.take_output()) if t == protocol.ACK]

    app = _connected_app()
    app.feed(protocol.encode_frame(msg_type, 2, b""), 1005)
    assert app.take_output() == b""
    acks_seen = home_ack(app)  # seq 2 was not used up: the HOME is answered as without it
    assert acks_seen == home_ack(_connected_app())
    assert acks_seen[0][2] != protocol.BAD_SEQ


def test_the_uptime_counts_elapsed_milliseconds_only() -> None:
    app = _connected_app()
    app.step(2000, 0, False)
    start = app.uptime_ms
    app.step(2000, 0, False)  # a second step in the same millisecond
    assert app.uptime_ms == start
    app.step(2007, 0, False)
    assert app.uptime_ms == start + 7


def test_a_closed_bottom_switch_reaches_the_control_and_the_telemetry() -> None:
    app = _connected_app()
    app.step(1010, 0, False, False)
    assert not app.flags() & FLAG_BOTTOM_SWITCH
    app.step(1015, 0, False, True)
    assert app.flags() & FLAG_BOTTOM_SWITCH
    assert app.flags() & FLAG_LINK_OK  # the other flags are kept beside it


def test_a_fresh_boot_reports_no_watchdog_reset_and_no_fault() -> None:
    app = LiftApp(0x1234, "test-impl")
    assert app.ctl.faults == 0


def test_the_frame_reader_counts_every_damaged_frame() -> None:
    reader = protocol.FrameReader()
    good = protocol.encode_frame(protocol.STATUS_REQ, 5, b"")
    damaged = bytearray(good)
    i = len(good) - 2  # a byte of the CRC, never a delimiter
    damaged[i] = 0x55 if good[i] != 0x55 else 0x56
    frames = reader.feed(b"\x00\x07\x00" + bytes(damaged) + bytes(damaged) + good)
    assert [f[:2] for f in frames] == [(protocol.STATUS_REQ, 5)]
    assert (reader.bad, reader.good) == (3, 1)  # a one-byte body is damaged too


def _homed_lockstep() -> tuple[LiftLockstep, LiftDriver]:
    cfg = load_config()
    sim = LiftLockstep({"initial_position_m": 0.03}, seed=0)
    session = supervised(cfg, sim)
    driver = session.driver
    session.connect()
    session.enable()
    home(session)
    return sim, driver


def test_a_velocity_frame_is_acked_with_its_result_and_a_lost_link_cuts_the_duty() -> None:
    sim, driver = _homed_lockstep()
    vmax = driver.cfg.speed_max_mps
    seq = driver.set_velocity(vmax + 0.002, sim.now())  # beyond the firmware's own cap
    sim.sleep(0.02)
    driver.service(sim.now())
    assert driver.acks[seq][:2] == (protocol.VELOCITY, protocol.BAD_PAYLOAD)
    seq = driver.set_velocity(0.01, sim.now())
    sim.sleep(0.02)
    driver.service(sim.now())
    assert driver.acks[seq][:2] == (protocol.VELOCITY, protocol.OK)
    for _ in range(10):  # moving up, the host keeps the link and the command alive
        driver.set_velocity(0.01, sim.now())
        sim.sleep(0.02)
        driver.service(sim.now())
    assert sim.plant.velocity_mps > 0.005 and sim.duty > 0
    sim.link.unplugged = True  # the host's frames stop arriving
    duties = []
    for _ in range(round(0.4 / 0.005)):
        sim.step()
        duties.append((sim.app.link_ok, sim.duty))
    after = [d for ok, d in duties[duties.index(next(x for x in duties if not x[0])):]]
    assert after and all(d == 0 for d in after), after[:5]


def test_the_duty_never_exceeds_full_scale_whatever_the_gains() -> None:
    p = params.defaults()
    p["kff_vel"] = 1.0  # the firmware's ceilings for the gains: u far above full scale
    p["kp_vel"] = 1.0
    ctl = control.LiftControl(p)
    ctl.homed = True  # as after a verified homing: only the output bound is under test here
    ctl.step(0, 1000, False)  # the encoder's first reading: at rest
    assert ctl.set_velocity(p["v_max_um_s"], 0) == 0
    # The speed governor lets |duty| grow by GOV_SLEW_PER_S: full scale after 20 periods.
    duties = [ctl.step(5 * i, 1000, False)[0] for i in range(1, 26)]
    assert max(duties) == control.DUTY_FULL, duties  # saturated at full scale, not beyond
