"""The firmware's parameter set: names, wire layout, built-in conservative defaults, validation, hash.

The host sends this set (derived from config/robot.toml) right after the handshake; until then the
firmware runs on DEFAULTS, which are deliberately slow. The hash is the CRC-32 of the packed set, so
host and firmware agree on it bit for bit (floats travel as float32, the Pico's own precision).

Units: travel in um, velocity in um/s, acceleration in um/s^2, time in ms, duty as a fraction of
full scale (0..1). Velocity-loop gains act on mm/s: duty = kff*v + kp*(v - v_meas) + ki*integral(mm).

Firmware ceilings: each field's [min, max] in FIELDS is the firmware's own bound, and for the
fields that keep the column safe it is the physical one, not a wire-format range: the column's
travel (0.64 m plus a 20 mm margin), the soft limits (clear of both end stops), the stall
detection (it can be made more sensitive, never switched off) and the speed cap (35 mm/s). The
host's set may only be tighter; a field beyond its bound is refused naming the field and the bound
(``validate`` returns it, the firmware sends it in a REFUSAL frame, see protocol.py).
"""

import struct

from .crc32 import crc32

TRAVEL_MAX_UM = 660000  # the column's 0.64 m stroke + 20 mm: no host set may claim more
SOFT_MARGIN_UM = 10000  # the soft limits stay at least 10 mm clear of either end stop
SOFT_MAX_CEIL_UM = 630000  # 0.64 m - SOFT_MARGIN_UM
STALL_DUTY_CEIL = 0.5  # stall detection engages at half duty at the latest (1.0: off)
STALL_MS_CEIL = 500  # and within half a second (17 mm at the 35 mm/s cap)

# Kinds of bound in a refusal (REFUSAL frame, validate()'s third item).
BELOW_MIN = 0
ABOVE_MAX = 1  # above the firmware's ceiling for the field
RELATION = 2  # against another field (the limit is the value the other field allows)
BOUND_NAMES = ("below the firmware's minimum", "above the firmware's ceiling",
               "beyond the bound another field sets")

# name, struct code, default, min, max. Order is the wire order; never reorder, only append
# with a protocol version bump.
FIELDS = (
    # the encoder's scale sets every distance: bounded to 0.5x..2x of the column's 20 counts/mm
    ("counts_per_m", "I", 20000, 10000, 40000),
    ("travel_um", "I", 640000, 10000, TRAVEL_MAX_UM),  # the 0.64 m column + 20 mm
    ("soft_min_um", "I", 20000, SOFT_MARGIN_UM, SOFT_MAX_CEIL_UM),
    ("soft_max_um", "I", 620000, SOFT_MARGIN_UM, SOFT_MAX_CEIL_UM),
    ("v_max_um_s", "I", 10000, 1000, 35000),  # 35 mm/s: the paper's cap, a firmware ceiling too
    ("v_cruise_um_s", "I", 8000, 500, 35000),
    ("a_max_um_s2", "I", 50000, 1000, 2000000),
    ("v_home_um_s", "I", 5000, 500, 20000),
    ("max_lag_um", "I", 5000, 500, 50000),
    ("pos_tol_um", "I", 300, 10, 5000),
    ("kp_pos_per_s", "f", 2.0, 0.0, 100.0),
    ("kff_vel", "f", 0.012, 0.0, 1.0),
    ("kp_vel", "f", 0.01, 0.0, 1.0),
    ("ki_vel", "f", 0.05, 0.0, 10.0),
    ("i_max", "f", 0.3, 0.0, 1.0),
    ("stall_duty", "f", 0.15, 0.01, STALL_DUTY_CEIL),  # detection cannot be switched off
    ("stall_ms", "H", 300, 50, STALL_MS_CEIL),
    ("link_timeout_ms", "H", 250, 50, 300),
    ("vel_timeout_ms", "H", 200, 20, 1000),
    ("telem_ms", "H", 20, 5, 1000),
)

NAMES = tuple(f[0] for f in FIELDS)
FMT = "<" + "".join(f[1] for f in FIELDS)
SIZE = struct.calcsize(FMT)
INDEX = {}
for _i, _f in enumerate(FIELDS):
    INDEX[_f[0]] = _i


def defaults():
    """A fresh dict of the built-in defaults, rounded through the wire format."""
    return unpack(pack_values([f[2] for f in FIELDS]))


def pack_values(values):
    return struct.pack(FMT, *values)


def pack(p):
    """Pack a dict name -> value (every name required) into the wire layout."""
    return pack_values([p[name] for name in NAMES])


def unpack(payload):
    vals = struct.unpack(FMT, payload)
    p = {}
    for i, name in enumerate(NAMES):
        p[name] = vals[i]
    return p


def param_hash(p):
    return crc32(pack(p))


def _relation(name, limit, why):
    return INDEX[name], "%s beyond %r: %s" % (name, limit, why), RELATION, limit


def validate(p):
    """None when the set is acceptable, else (field index, message naming the field and limit,
    kind (BELOW_MIN, ABOVE_MAX, RELATION), the limit)."""
    for i, f in enumerate(FIELDS):
        v = p[f[0]]
        if v != v or v < f[3]:  # v != v catches NaN
            return i, "%s=%r below the firmware's minimum %r" % (f[0], v, f[3]), BELOW_MIN, f[3]
        if v > f[4]:
            return i, "%s=%r above the firmware's ceiling %r" % (f[0], v, f[4]), ABOVE_MAX, f[4]
    if p["soft_max_um"] > p["travel_um"] - SOFT_MARGIN_UM:
        return _relation("soft_max_um", p["travel_um"] - SOFT_MARGIN_UM,
                         "at least SOFT_MARGIN_UM below travel_um")
    if p["soft_min_um"] >= p["soft_max_um"]:
        return _relation("soft_min_um", p["soft_max_um"], "soft_min_um not below soft_max_um")
    if p["v_cruise_um_s"] > p["v_max_um_s"]:
        return _relation("v_cruise_um_s", p["v_max_um_s"], "v_cruise_um_s above v_max_um_s")
    if p["v_home_um_s"] > p["v_max_um_s"]:
        return _relation("v_home_um_s", p["v_max_um_s"], "v_home_um_s above v_max_um_s")
    if p["telem_ms"] >= p["link_timeout_ms"]:
        return _relation("telem_ms", p["link_timeout_ms"], "telem_ms not below link_timeout_ms")
    return None
