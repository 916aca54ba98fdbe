"""The firmware's own ceilings: no parameter set from the host can loosen them, and a refusal
names the field, the kind of bound and the limit on the wire (REFUSAL, then the BAD_PARAM ACK)."""

from lift import params, protocol

from fwtest import parse, tuned_params


def _refused(p):
    bad = params.validate(p)
    assert bad is not None
    return bad


def test_travel_beyond_the_column_is_refused_naming_the_ceiling():
    p = tuned_params()
    p["travel_um"] = 2000000
    p["soft_max_um"] = 1900000
    i, msg, kind, limit = _refused(p)
    assert params.NAMES[i] == "travel_um" and kind == params.ABOVE_MAX
    assert limit == params.TRAVEL_MAX_UM == 660000  # the 0.64 m column + 20 mm
    assert "travel_um" in msg and "660000" in msg


def test_the_soft_maximum_has_its_own_ceiling_and_stays_clear_of_the_top():
    p = tuned_params()
    p["soft_max_um"] = 640000
    i, _msg, kind, limit = _refused(p)
    assert params.NAMES[i] == "soft_max_um" and kind == params.ABOVE_MAX
    assert limit == params.SOFT_MAX_CEIL_UM
    p = tuned_params()
    p["travel_um"] = 600000
    p["soft_max_um"] = 595000  # within its ceiling, but 5 mm from the configured top
    i, _msg, kind, limit = _refused(p)
    assert params.NAMES[i] == "soft_max_um" and kind == params.RELATION and limit == 590000


def test_stall_detection_cannot_be_switched_off():
    for name, value, ceiling in (("stall_duty", 1.0, 0.5), ("stall_ms", 5000, 500)):
        p = tuned_params()
        p[name] = value  # 1.0 duty or 5 s: stall detection as good as off
        i, _msg, kind, limit = _refused(p)
        assert params.NAMES[i] == name and kind == params.ABOVE_MAX and limit == ceiling
    assert (params.STALL_DUTY_CEIL, params.STALL_MS_CEIL) == (0.5, 500)


def test_the_speed_cap_is_a_ceiling():
    for name in ("v_max_um_s", "v_cruise_um_s"):
        p = tuned_params()
        p[name] = 40000
        i, _msg, kind, limit = _refused(p)
        assert params.NAMES[i] == name and kind == params.ABOVE_MAX and limit == 35000


def test_the_encoder_scale_is_bounded():
    p = tuned_params()
    p["counts_per_m"] = 1000  # would make every distance 20x too short
    i, _msg, kind, limit = _refused(p)
    assert params.NAMES[i] == "counts_per_m" and kind == params.BELOW_MIN and limit == 10000


def test_tighter_sets_are_accepted():
    p = tuned_params()
    p["travel_um"] = 500000
    p["soft_max_um"] = 480000
    p["stall_duty"] = 0.2
    p["stall_ms"] = 100
    p["v_max_um_s"] = 20000
    p["v_cruise_um_s"] = 15000
    assert params.validate(params.unpack(params.pack(p))) is None


def test_a_refusal_carries_field_bound_and_limit_on_the_wire():
    from test_app import Bench

    b = Bench()
    b.send(b.host.hello())
    b.take()
    p = tuned_params()
    p["stall_ms"] = 5000
    b.send(b.host.frame(protocol.PARAMS, params.pack(p)))
    frames = parse(b.take())
    kinds = [f[0] for f in frames]
    assert kinds == [protocol.REFUSAL, protocol.ACK]
    acked_type, acked_seq, field, kind, limit = protocol.unpack_refusal(frames[0][2])
    assert acked_type == protocol.PARAMS and acked_seq == b.host.seq
    assert params.NAMES[field] == "stall_ms" and kind == params.ABOVE_MAX
    assert limit == params.STALL_MS_CEIL
    ack = protocol.unpack_ack(frames[1][2])
    assert ack[2] == protocol.BAD_PARAM and ack[3] == field
    assert b.app.params == params.defaults()  # nothing of the refused set was taken
