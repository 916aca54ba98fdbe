"""SPARK frames and parameters from REV's spec: layout, validation, a cantools cross-check."""

from __future__ import annotations

import json
import math
import re
import struct
from pathlib import Path
from typing import Any

import cantools.database.can as cdb
import pytest
from cantools.database.conversion import BaseConversion
from hypothesis import given, settings
from hypothesis import strategies as st

from yor_host.hal import spark_frames as sf
from yor_host.hal import spark_params as sp

REPO = Path(__file__).resolve().parents[2]
DATA = REPO / "firmware" / "swerve_can"
# sha256 of REV's published spark-frames-2.0.0-dev.11.json (firmware/swerve_can/README.md).
REV_SPEC_SHA256 = "5c16cd12de3c69366939c1a36f69cb48b03298ce988305b8f06c7aa7d8d78f4c"
ALL_FRAMES = sorted(sf.FRAMES.frames)


# -- the spec as loaded ---------------------------------------------------------------------------


def test_spec_loads_every_frame_of_reves_file() -> None:
    raw = json.loads((DATA / sf.FRAMES_SPEC_FILE).read_text())
    assert sf.FRAMES.version == raw["framesVersion"] == "2.0.0-dev.11"
    assert len(sf.FRAMES.frames) == len(raw["periodicFrames"]) + len(raw["nonPeriodicFrames"])
    assert len(sf.FRAMES.frames) == 327
    assert sf.data_dir() == DATA


def test_repository_copy_is_verbatim() -> None:
    import hashlib

    digest = hashlib.sha256((DATA / sf.FRAMES_SPEC_FILE).read_bytes()).hexdigest()
    assert digest == REV_SPEC_SHA256


def test_signal_types_in_the_spec_are_exactly_the_four_handled() -> None:
    types = {s.type for f in sf.FRAMES.frames.values() for s in f.signals}
    assert types == set(sf.SignalType)


def test_only_big_endian_signal_is_firmware_build() -> None:
    big = [(f.name, s.name) for f in sf.FRAMES.frames.values() for s in f.signals if s.big_endian]
    assert big == [("GET_FIRMWARE_VERSION", "BUILD")]


def test_heartbeat_is_0x02052c80_and_addressed_to_the_bus() -> None:
    assert sf.arbitration_id(sf.HEARTBEAT_FRAME) == 0x02052C80
    assert sf.arbitration_id(sf.HEARTBEAT_FRAME, 0) == 0x02052C80
    assert not sf.frame(sf.HEARTBEAT_FRAME).addressed
    with pytest.raises(sf.FrameError):
        sf.arbitration_id(sf.HEARTBEAT_FRAME, 5)


def test_no_frame_definition_uses_the_roborio_heartbeat() -> None:
    for f in sf.FRAMES.frames.values():
        assert f.arb_id != sf.ROBORIO_HEARTBEAT_ID
        assert f.arb_id & ~sf.DEVICE_ID_MASK != sf.ROBORIO_HEARTBEAT_ID & ~sf.DEVICE_ID_MASK
    assert sf.identify(sf.ROBORIO_HEARTBEAT_ID) is None


def test_protocols_md_ids() -> None:
    assert sf.arbitration_id("VELOCITY_SETPOINT", 1) == 0x02050001
    assert sf.arbitration_id("DUTY_CYCLE_SETPOINT", 2) == 0x02050082
    assert sf.arbitration_id("POSITION_SETPOINT", 5) == 0x02050105
    assert sf.arbitration_id("SET_STATUSES_ENABLED", 8) == 0x02050408
    assert sf.arbitration_id("PARAMETER_WRITE", 3) == 0x02053803
    assert sf.arbitration_id("PARAMETER_WRITE_RESPONSE", 3) == 0x02053843
    assert sf.arbitration_id("PERSIST_PARAMETERS", 62) == 0x0205FFFE
    for n in range(8):
        assert sf.arbitration_id(f"STATUS_{n}", 7) == 0x0205B800 + 0x40 * n | 7


@pytest.mark.parametrize("bad", [0, 63, -1, 64, None, True, 1.0])
def test_device_ids_outside_1_to_62_are_refused(bad: Any) -> None:
    with pytest.raises(sf.FrameError, match=r"1\.\.62"):
        sf.arbitration_id("VELOCITY_SETPOINT", bad)


@given(st.sampled_from(ALL_FRAMES), st.integers(1, 62))
def test_identify_inverts_arbitration_id(name: str, device: int) -> None:
    frame = sf.frame(name)
    arb = sf.arbitration_id(name, device if frame.addressed else None)
    found = sf.identify(arb)
    assert found is not None
    assert found[0] is frame
    assert found[1] == (device if frame.addressed else 0)


@given(st.integers(0, (1 << 29) - 1))
def test_identify_only_claims_rev_motor_controller_ids(arb: int) -> None:
    found = sf.identify(arb)
    if arb >> 16 != 0x0205:
        assert found is None
    elif found is not None:
        assert found[0].arb_id == arb & ~0x3F


def test_unknown_frame_and_signal_name_close_matches() -> None:
    with pytest.raises(sf.FrameError, match="STATUS_0"):
        sf.frame("STATUS0")
    with pytest.raises(sf.FrameError, match="no signal"):
        sf.encode("STATUS_2", 1, PRIMARY_ENCODER_SPEED=1.0)


# -- known payloads -------------------------------------------------------------------------------


def test_velocity_setpoint_layout() -> None:
    data = sf.encode("VELOCITY_SETPOINT", 1, SETPOINT=1.0, ARBITRARY_FEEDFORWARD=0.0, PID_SLOT=2,
                     ARBITRARY_FEEDFORWARD_UNITS=0)
    assert data == struct.pack("<f", 1.0) + bytes([0, 0, 2, 0])
    ff = sf.encode("VELOCITY_SETPOINT", 1, SETPOINT=0.0, ARBITRARY_FEEDFORWARD=-1.0, PID_SLOT=0,
                   ARBITRARY_FEEDFORWARD_UNITS=0)
    assert struct.unpack("<h", ff[4:6])[0] == round(-1.0 / 0.0009765923) == -1024


def test_firmware_build_is_big_endian() -> None:
    data = sf.encode("GET_FIRMWARE_VERSION", 9, MAJOR=25, MINOR=1, BUILD=0x0102, DEBUG_BUILD=0,
                     HW_REV=3)
    assert data == bytes([25, 1, 0x01, 0x02, 0, 3, 0, 0])
    assert sf.decode("GET_FIRMWARE_VERSION", data)["BUILD"] == 0x0102


def test_status0_decodes_scaled_fields() -> None:
    voltage_raw, current_raw = 1638, 273  # 12.0 V, 10.0 A
    word = (16221 & 0xFFFF) | voltage_raw << 16 | current_raw << 28 | 31 << 40 | 1 << 53
    out = sf.decode("STATUS_0", word.to_bytes(8, "little"))
    assert out["APPLIED_OUTPUT"] == pytest.approx(0.5, abs=1e-4)
    assert out["VOLTAGE"] == pytest.approx(12.0, abs=0.01)
    assert out["CURRENT"] == pytest.approx(10.0, abs=0.02)
    assert out["MOTOR_TEMPERATURE"] == 31
    assert out["PRIMARY_HEARTBEAT_LOCK"] is True
    assert out["INVERTED"] is False


def test_constants_and_reserved_fields_default() -> None:
    assert sf.encode("PERSIST_PARAMETERS", 4) == (15011).to_bytes(2, "little")
    assert sf.encode("LEGACY_STATUS_0", 4) == bytes([0, 0, 0xFF, 0xFF, 0xFF, 0xFF, 0, 0])
    assert sf.encode("STATUS_1", 4) == bytes(8)  # booleans default False, reserved 0


def test_heartbeat_bitfield() -> None:
    field = sf.enabled_bitfield([1, 2, 62])
    assert field == (1 << 1) | (1 << 2) | (1 << 62)
    data = sf.encode(sf.HEARTBEAT_FRAME, None, ENABLED_SPARKS_BITFIELD=(1 << 64) - 1)
    assert data == b"\xff" * 8
    with pytest.raises(sf.FrameError):
        sf.enabled_bitfield([0])


def test_messages_for_python_can() -> None:
    msg = sf.message("POSITION_SETPOINT", 5, SETPOINT=3.0, ARBITRARY_FEEDFORWARD=0.0, PID_SLOT=0,
                     ARBITRARY_FEEDFORWARD_UNITS=0)
    assert msg.arbitration_id == 0x02050105 and msg.is_extended_id and msg.dlc == 8
    req = sf.request("GET_FIRMWARE_VERSION", 5)
    assert req.is_remote_frame and req.dlc == 8 and req.arbitration_id == 0x02052605
    with pytest.raises(sf.FrameError, match="remote"):
        sf.request("VELOCITY_SETPOINT", 5)


# -- refusal --------------------------------------------------------------------------------------

_SETPOINT = {"SETPOINT": 0.0, "ARBITRARY_FEEDFORWARD": 0.0, "PID_SLOT": 0,
             "ARBITRARY_FEEDFORWARD_UNITS": 0}


@pytest.mark.parametrize(
    ("name", "signal", "value", "limit"),
    [
        ("VELOCITY_SETPOINT", "SETPOINT", math.nan, "NaN"),
        ("VELOCITY_SETPOINT", "SETPOINT", math.inf, "NaN/inf"),
        ("VELOCITY_SETPOINT", "SETPOINT", 1e39, "float32"),
        ("VELOCITY_SETPOINT", "ARBITRARY_FEEDFORWARD", 40.0, "encodedMax 32767"),
        ("VELOCITY_SETPOINT", "ARBITRARY_FEEDFORWARD", -40.0, "encodedMin -32768"),
        ("VELOCITY_SETPOINT", "PID_SLOT", 4, "encodedMax 3"),
        ("VELOCITY_SETPOINT", "PID_SLOT", "0", "not a number"),
    ],
)
def test_out_of_range_values_name_frame_signal_and_limit(
    name: str, signal: str, value: object, limit: str
) -> None:
    with pytest.raises(sf.FrameValueError, match=re.escape(f"{name}.{signal}")) as info:
        sf.encode(name, 1, **{**_SETPOINT, signal: value})
    assert limit in str(info.value)


def test_decoded_and_fixed_limits() -> None:
    with pytest.raises(sf.FrameValueError, match=r"STATUS_0\.APPLIED_OUTPUT.*decodedMax 1"):
        sf.encode("STATUS_0", 1, APPLIED_OUTPUT=1.5, VOLTAGE=12.0, CURRENT=1.0,
                  MOTOR_TEMPERATURE=30)
    with pytest.raises(sf.FrameValueError, match=r"PERSIST_PARAMETERS\.MAGIC_NUMBER.*15011"):
        sf.encode("PERSIST_PARAMETERS", 1, MAGIC_NUMBER=15012)
    with pytest.raises(sf.FrameValueError, match=r"STATUS_3\.ANALOG_VOLTAGE.*encodedMax 1020"):
        sf.encode("STATUS_3", 1, ANALOG_VOLTAGE=4.999, ANALOG_VELOCITY=0.0, ANALOG_POSITION=0.0)
    with pytest.raises(sf.FrameValueError, match="boolean"):
        sf.encode("STATUS_0", 1, APPLIED_OUTPUT=0.0, VOLTAGE=12.0, CURRENT=1.0,
                  MOTOR_TEMPERATURE=30, INVERTED=2)


def test_required_signals_must_be_given() -> None:
    with pytest.raises(sf.FrameValueError, match=r"VELOCITY_SETPOINT\.SETPOINT: required"):
        sf.encode("VELOCITY_SETPOINT", 1, ARBITRARY_FEEDFORWARD=0.0, PID_SLOT=0,
                  ARBITRARY_FEEDFORWARD_UNITS=0)


def test_decode_checks_length() -> None:
    with pytest.raises(sf.FrameError, match="expected 8"):
        sf.decode("STATUS_2", bytes(7))


def test_clamp_saturates_to_the_encodable_range() -> None:
    ff = sf.frame("VELOCITY_SETPOINT").signal("ARBITRARY_FEEDFORWARD")
    assert ff.clamp(100.0) == pytest.approx(32767 * 0.0009765923)
    assert ff.to_raw(ff.clamp(100.0)) == 32767
    out = sf.frame("STATUS_0").signal("APPLIED_OUTPUT")
    assert out.clamp(-3.0) == pytest.approx(-32442 * out.scale)
    with pytest.raises(sf.FrameValueError):
        out.clamp(math.nan)


# -- round trips and the cantools cross-check -----------------------------------------------------


def _value_strategy(sig: sf.SignalDef) -> st.SearchStrategy[Any]:
    if sig.type is sf.SignalType.BOOL:
        return st.booleans()
    if sig.type is sf.SignalType.FLOAT:
        return st.floats(width=32, allow_nan=False, allow_infinity=False)
    lo, hi = sig.raw_limits
    raws = st.integers(lo, hi)
    if sig.is_integer_valued:
        return raws
    # off-grid values inside +-0.4 of a step round to the same raw, in both codecs
    return st.tuples(raws, st.floats(-0.4, 0.4)).map(
        lambda rj: (rj[0] + rj[1]) * sig.scale + sig.offset
    )


def _cantools_signal(sig: sf.SignalDef) -> cdb.Signal:
    # cantools numbers little-endian signals by their LSB (same as REV's bitPosition) but
    # big-endian (Motorola) ones by their MSB in "sawtooth" order: bit 7 of the first byte,
    # i.e. bitPosition + 7 for a byte-aligned field (GET_FIRMWARE_VERSION.BUILD: 16 -> 23).
    start = sig.bit_position + 7 if sig.big_endian else sig.bit_position
    return cdb.Signal(
        name=sig.name,
        start=start,
        length=sig.length_bits,
        byte_order="big_endian" if sig.big_endian else "little_endian",
        is_signed=sig.type is sf.SignalType.INT,
        conversion=BaseConversion.factory(
            scale=sig.scale, offset=sig.offset, is_float=sig.type is sf.SignalType.FLOAT
        ),
    )


DEVICE = 11
CANTOOLS_DB = cdb.Database(
    messages=[
        cdb.Message(
            frame_id=sf.arbitration_id(f.name, DEVICE if f.addressed else None),
            name=f.name,
            length=f.length,
            signals=[_cantools_signal(s) for s in f.signals],
            is_extended_frame=True,
        )
        for f in sf.FRAMES.frames.values()
    ]
)


def _close(a: Any, b: Any) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    return int(a) == int(b)


@pytest.mark.parametrize("name", ALL_FRAMES)
def test_codec_matches_cantools(name: str) -> None:
    frame = sf.frame(name)
    ct = CANTOOLS_DB.get_message_by_name(name)
    assert ct.frame_id == sf.arbitration_id(name, DEVICE if frame.addressed else None)
    strategy = st.fixed_dictionaries({s.name: _value_strategy(s) for s in frame.signals})

    @settings(max_examples=10 if frame.range_name else 60, database=None)
    @given(strategy)
    def check(values: dict[str, Any]) -> None:
        ours = sf.encode(name, DEVICE if frame.addressed else None, **values)
        theirs = ct.encode({k: int(v) if isinstance(v, bool) else v for k, v in values.items()},
                           strict=False)
        assert ours == bytes(theirs)
        decoded = sf.decode(name, ours)
        by_cantools = ct.decode(ours, decode_choices=False)
        assert set(decoded) == set(by_cantools)
        for key, value in decoded.items():
            assert _close(value, by_cantools[key]), (key, value, by_cantools[key])
        # and our own round trip returns what was sent (to float32 / one step)
        for key, value in values.items():
            sig = frame.signal(key)
            if sig.type is sf.SignalType.FLOAT:
                assert decoded[key] == struct.unpack("<f", struct.pack("<f", value))[0]
            elif sig.is_integer_valued or sig.type is sf.SignalType.BOOL:
                assert decoded[key] == value
            else:
                assert abs(decoded[key] - value) <= 0.5 * sig.scale + 1e-12

    check()


@given(st.sampled_from(ALL_FRAMES), st.data())
def test_decode_then_encode_is_identity_in_range(name: str, data: st.DataObject) -> None:
    frame = sf.frame(name)
    word = 0
    for sig in frame.signals:
        if sig.type is sf.SignalType.FLOAT:
            raw = int.from_bytes(struct.pack("<f", data.draw(
                st.floats(width=32, allow_nan=False, allow_infinity=False))), "little")
        else:
            lo, hi = sig.raw_limits
            raw = data.draw(st.integers(lo, hi)) & ((1 << sig.length_bits) - 1)
        if sig.big_endian:
            raw = int.from_bytes(raw.to_bytes(sig.length_bits // 8, "little"), "big")
        word |= raw << sig.bit_position
    payload = word.to_bytes(frame.length, "little")
    values = sf.decode(name, payload)
    assert sf.encode(name, 1 if frame.addressed else None, **values) == payload


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return struct.pack("<d", a) == struct.pack("<d", b)  # NaN, -0.0: bit for bit
    return type(a) is type(b) and a == b


@given(st.sampled_from(ALL_FRAMES), st.data())
def test_the_decode_plan_gives_exactly_the_signal_by_signal_values(name: str,
                                                                   data: st.DataObject) -> None:
    # Every frame, any payload (NaN floats, sign bits, reserved bits set): the fast path and
    # the reference (SignalDef.from_raw per signal) agree value for value and type for type.
    frame = sf.frame(name)
    payload = data.draw(st.binary(min_size=frame.length, max_size=frame.length))
    fast, generic = sf.FRAMES.decode(name, payload), sf.FRAMES.decode_generic(name, payload)
    assert list(fast) == list(generic)
    assert all(_same(fast[k], generic[k]) for k in generic), [
        (k, fast[k], generic[k]) for k in generic if not _same(fast[k], generic[k])]


def test_every_frame_of_the_spec_has_a_decode_plan_over_every_signal() -> None:
    for name in ALL_FRAMES:
        frame = sf.frame(name)
        ones = b"\xff" * frame.length
        fast, generic = sf.FRAMES.decode(name, ones), sf.FRAMES.decode_generic(name, ones)
        assert all(_same(fast[k], generic[k]) for k in generic), name


# -- parameters -----------------------------------------------------------------------------------


def test_parameter_data_file_matches_reves_markdown() -> None:
    md = (DATA / sp.PARAMETERS_MARKDOWN_FILE).read_text(encoding="utf-8")
    stored = json.loads((DATA / sp.PARAMETERS_FILE).read_text(encoding="utf-8"))
    parsed = sp.parse_parameters_markdown(md)
    assert stored["parameters"] == parsed["parameters"]
    assert stored["enums"] == parsed["enums"]
    assert stored["reserved"] == parsed["reserved"]
    assert len(sp.PARAMETERS) + len(stored["reserved"]) == 199  # IDs 0..198, none missing
    assert sorted([*sp.PARAMETERS, *stored["reserved"]]) == list(range(199))


def test_parameter_table_facts() -> None:
    assert sf.parameter("Idle Mode").id == 6
    assert sf.parameter(154).name == "Duty Cycle Offset"
    assert sf.parameter(154).type is sf.ParamType.FLOAT32
    assert sf.parameter(141).type is sf.ParamType.BOOL
    assert sf.parameter(155).mode == "R" and not sf.parameter(155).writable
    assert sf.parameter("Motor Type").default == sf.enum_value("MotorType", "BRUSHLESS") == 1
    assert sf.enum_value("IdleMode", "BRAKE") == 1
    assert sf.enum_value("Sensor", "DUTY_CYCLE") == 4
    names = [sf.parameter(158 + n).name for n in range(8)]
    assert names == [f"Status {n} Period" for n in range(8)]
    # the types' codes are those of PARAMETER_WRITE_RESPONSE.PARAMETER_TYPE
    desc = sf.frame("PARAMETER_WRITE_RESPONSE").signal("PARAMETER_TYPE").description
    assert desc == "0: Unused, 1: Int, 2: Uint, 3: Float, 4: Boolean"
    assert [t.value for t in sf.ParamType] == [1, 2, 3, 4]


def test_pack_parameter_values() -> None:
    assert sf.pack_parameter_value(13, 1.0) == 0x3F800000
    assert sf.pack_parameter_value(19, -1.0) == 0xBF800000
    assert sf.pack_parameter_value(141, True) == 1
    assert sf.pack_parameter_value(59, 50) == 50
    assert sf.unpack_parameter_value(13, 0x3F800000) == 1.0
    assert sf.unpack_parameter_value(141, 1) is True
    for pid, bad in [(13, math.nan), (13, math.inf), (13, 1e39), (59, -1), (59, 1 << 32),
                     (59, 1.5), (141, 2), (141, 0.5), (4, 0), (59, "1")]:
        with pytest.raises(sf.ParameterValueError):
            sf.pack_parameter_value(pid, bad)
    with pytest.raises(sf.ParameterValueError):
        sf.unpack_parameter_value(13, -1)


@given(st.sampled_from(sorted(sp.PARAMETERS)), st.data())
def test_parameter_pack_unpack_round_trip(pid: int, data: st.DataObject) -> None:
    ptype = sp.PARAMETERS[pid].type
    value: Any
    if ptype is sf.ParamType.FLOAT32:
        value = data.draw(st.floats(width=32, allow_nan=False, allow_infinity=False))
    elif ptype is sf.ParamType.BOOL:
        value = data.draw(st.booleans())
    elif ptype is sf.ParamType.UINT32:
        value = data.draw(st.integers(0, 0xFFFFFFFF))
    else:
        value = data.draw(st.integers(-(1 << 31), (1 << 31) - 1))
    raw = sf.pack_parameter_value(pid, value)
    assert 0 <= raw <= 0xFFFFFFFF
    assert sf.unpack_parameter_value(pid, raw) == value


def _outcome(fn: Any, name: str, values: dict[str, object]) -> tuple[str, object]:
    try:
        return "bytes", fn(name, 1 if sf.frame(name).addressed else None, **values)
    except (sf.FrameError, sf.FrameValueError) as e:
        return type(e).__name__, str(e)


_ANY_VALUE = st.one_of(
    st.floats(width=64), st.floats(width=32), st.integers(-(1 << 40), 1 << 40),
    st.integers(-3, 3), st.booleans(),
    st.sampled_from([0.5, -0.0, 1e39, -1e39, math.inf, -math.inf, math.nan, "1", None]))


_NASTY = (math.inf, -math.inf, math.nan, 1e39, -1e39, -0.0, 0.5, -1, 1 << 40, True, False,
          "1", None)


def test_the_encode_plan_refuses_exactly_what_the_reference_refuses_signal_by_signal() -> None:
    # Each signal of each frame, one bad or edge value at a time (the rest valid), plus each
    # signal's decoded limits and just past them.
    for name in ALL_FRAMES:
        frame = sf.frame(name)
        valid = sf.decode(name, bytes(frame.length))
        for sig in frame.signals:
            edges: list[object] = list(_NASTY)
            for lim in (sig.decoded_min, sig.decoded_max):
                if lim is not None:
                    edges += [lim, lim - abs(sig.scale), lim + abs(sig.scale)]
            for value in edges:
                values = {**valid, sig.name: value}
                assert _outcome(sf.FRAMES.encode, name, values) == _outcome(
                    sf.FRAMES.encode_generic, name, values), (name, sig.name, value)


@settings(max_examples=200)
@given(st.sampled_from(ALL_FRAMES), st.data())
def test_the_encode_plan_gives_exactly_the_signal_by_signal_bytes_and_errors(
        name: str, data: st.DataObject) -> None:
    # Every frame, valid values (decoded from any payload) and any values (NaN, inf, out of
    # range, wrong types, missing or unknown signals): the fast path and the reference
    # (SignalDef.to_raw per signal) give the same bytes, or the same error with the same text.
    frame = sf.frame(name)
    payload = data.draw(st.binary(min_size=frame.length, max_size=frame.length))
    valid = sf.decode(name, payload)
    assert _outcome(sf.FRAMES.encode, name, valid) == _outcome(sf.FRAMES.encode_generic, name,
                                                               valid)
    values: dict[str, object] = dict(valid)
    for sig in frame.signal_names:
        choice = data.draw(st.sampled_from(["keep", "replace", "drop"]))
        if choice == "replace":
            values[sig] = data.draw(_ANY_VALUE)
        elif choice == "drop":
            del values[sig]
    if data.draw(st.booleans()):
        values["no_such_signal"] = 1
    assert _outcome(sf.FRAMES.encode, name, values) == _outcome(sf.FRAMES.encode_generic, name,
                                                                values)
