"""The lift's serial wire format, used unchanged by the firmware and by the host.

A frame on the wire is ``0x00 | COBS(body) | 0x00`` with
``body = version u8 | type u8 | seq u16 | length u16 | payload | crc32 u32`` (little-endian).
The CRC-32 covers version..payload. The leading 0x00 ends any garbage before a frame, so the
receiver resynchronises on the next valid frame. A frame is accepted only when the COBS block
decodes, the version matches, the length field equals the payload length, the CRC matches, the
type is known and the payload size is legal for that type. Every layout is defined here once.
"""

import struct

from . import cobs
from .crc32 import crc32

VERSION = 1
MAX_PAYLOAD = 96
_HDR = "<BBHH"
HEADER_SIZE = 6
CRC_SIZE = 4
MIN_BODY = HEADER_SIZE + CRC_SIZE
MAX_BODY = MIN_BODY + MAX_PAYLOAD
# COBS adds one byte per 254 plus one; anything longer between delimiters is garbage.
MAX_ENCODED = MAX_BODY + MAX_BODY // 254 + 1

# Host -> lift
HELLO = 0x01  # u32 host nonce; starts a session, (re)establishes the link
PARAMS = 0x02  # the parameter set, see params.py
HOME = 0x03
MOVE = 0x04  # i32 target travel in um
VELOCITY = 0x05  # i32 velocity in um/s (+ = up); expires after vel_timeout_ms
STOP = 0x06
CLEAR = 0x07  # clears a latched e-stop (input released) and latched faults
STATUS_REQ = 0x08
MAINT = 0x09  # u32 MAINT_MAGIC: stop, reset into maintenance (REPL, no WDT)
# Lift -> host
HELLO_REPLY = 0x81
ACK = 0x82
STATUS = 0x83
REFUSAL = 0x84  # sent just before a BAD_PARAM ACK: which field, which bound, the limit

MAINT_MAGIC = 0x4D41494E  # "MAIN"

HELLO_FMT = "<I"
MOVE_FMT = "<i"
VELOCITY_FMT = "<i"
MAINT_FMT = "<I"
# proto version, boot id, param hash, then "fw_version\0implementation"
HELLO_REPLY_FMT = "<BII"
HELLO_REPLY_FIXED = 9
# acked type, acked seq, result, detail (the offending parameter's index for BAD_PARAM)
ACK_FMT = "<BHBB"
# state, flags, faults, travel_um, velocity_um_s, target_um, duty, param_hash, boot_id,
# uptime_ms, rx_bad_frames, last_seq
STATUS_FMT = "<BBHiiihIIIHH"
STATUS_SIZE = 34
# acked type, acked seq, field index, bound kind (params.BELOW_MIN/ABOVE_MAX/RELATION), limit
# as float32 (exact for every integer bound: all are below 2**24)
REFUSAL_FMT = "<BHBBf"
REFUSAL_SIZE = 9

# Result codes in ACK
OK = 0
BAD_STATE = 1
OUT_OF_RANGE = 2
ESTOPPED = 3
FAULTED = 4
NO_LINK = 5
BAD_PARAM = 6
BAD_SEQ = 7
NOT_HOMED = 8
BAD_PAYLOAD = 9

RESULT_NAMES = {
    OK: "ok",
    BAD_STATE: "not allowed in this state",
    OUT_OF_RANGE: "target outside the soft limits",
    ESTOPPED: "e-stop latched",
    FAULTED: "fault latched",
    NO_LINK: "no session: handshake first",
    BAD_PARAM: "parameter rejected",
    BAD_SEQ: "sequence number not newer than the last accepted",
    NOT_HOMED: "not homed",
    BAD_PAYLOAD: "payload value rejected",
}

# Legal payload sizes per type: (min, max)
SIZES = {
    HELLO: (4, 4),
    PARAMS: (0, MAX_PAYLOAD),  # checked exactly against params.SIZE by the receiver
    HOME: (0, 0),
    MOVE: (4, 4),
    VELOCITY: (4, 4),
    STOP: (0, 0),
    CLEAR: (0, 0),
    STATUS_REQ: (0, 0),
    MAINT: (4, 4),
    HELLO_REPLY: (HELLO_REPLY_FIXED, MAX_PAYLOAD),
    ACK: (5, 5),
    STATUS: (STATUS_SIZE, STATUS_SIZE),
    REFUSAL: (REFUSAL_SIZE, REFUSAL_SIZE),
}

TYPE_NAMES = {
    HELLO: "hello",
    PARAMS: "params",
    HOME: "home",
    MOVE: "move",
    VELOCITY: "velocity",
    STOP: "stop",
    CLEAR: "clear",
    STATUS_REQ: "status_req",
    MAINT: "maint",
    HELLO_REPLY: "hello_reply",
    ACK: "ack",
    STATUS: "status",
    REFUSAL: "refusal",
}


def encode_frame(msg_type, seq, payload=b""):
    """Bytes for one frame on the wire, delimiters included."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError("payload longer than MAX_PAYLOAD")
    body = struct.pack(_HDR, VERSION, msg_type, seq & 0xFFFF, len(payload)) + payload
    body = body + struct.pack("<I", crc32(body))
    return b"\x00" + cobs.encode(body) + b"\x00"


def decode_body(block):
    """Check one COBS block (between delimiters). Returns (type, seq, payload) or None."""
    if len(block) > MAX_ENCODED:
        return None
    body = cobs.decode(block)
    if body is None or len(body) < MIN_BODY or len(body) > MAX_BODY:
        return None
    version, msg_type, seq, length = struct.unpack_from(_HDR, body, 0)
    if version != VERSION or length != len(body) - MIN_BODY:
        return None
    end = HEADER_SIZE + length
    (crc,) = struct.unpack_from("<I", body, end)
    if crc != crc32(body[:end]):
        return None
    size = SIZES.get(msg_type)
    if size is None or length < size[0] or length > size[1]:
        return None
    return msg_type, seq, bytes(body[HEADER_SIZE:end])


class FrameReader:
    """Incremental receiver: feed() any bytes, get back the valid frames they complete.

    Memory is bounded: a run of more than MAX_ENCODED bytes without a delimiter is dropped and the
    reader waits for the next 0x00. ``bad`` counts rejected blocks (garbage, corruption, overflow).
    """

    def __init__(self):
        self._buf = bytearray()
        self._overflow = False
        self.bad = 0
        self.good = 0

    def feed(self, data):
        frames = []
        buf = self._buf
        for b in data:
            if b == 0:
                if self._overflow:
                    self._overflow = False
                    self.bad += 1
                elif len(buf) > 0:
                    frame = decode_body(buf)
                    if frame is None:
                        self.bad += 1
                    else:
                        self.good += 1
                        frames.append(frame)
                buf[:] = b""
            elif not self._overflow:
                if len(buf) >= MAX_ENCODED:
                    self._overflow = True
                    buf[:] = b""
                else:
                    buf.append(b)
        return frames


def seq_newer(seq, last):
    """True when seq comes after last on the 16-bit wrapped sequence (within half the space)."""
    d = (seq - last) & 0xFFFF
    return 0 < d < 0x8000


def pack_hello_reply(boot_id, param_hash, fw_version, implementation):
    text = (fw_version + "\x00" + implementation).encode()
    room = MAX_PAYLOAD - HELLO_REPLY_FIXED
    return struct.pack(HELLO_REPLY_FMT, VERSION, boot_id, param_hash) + text[:room]


def unpack_hello_reply(payload):
    """Returns (protocol_version, boot_id, param_hash, fw_version, implementation)."""
    proto, boot_id, param_hash = struct.unpack_from(HELLO_REPLY_FMT, payload, 0)
    text = bytes(payload[HELLO_REPLY_FIXED:]).decode()
    parts = text.split("\x00")
    fw = parts[0]
    impl = parts[1] if len(parts) > 1 else ""
    return proto, boot_id, param_hash, fw, impl


def pack_ack(acked_type, acked_seq, result, detail=0):
    return struct.pack(ACK_FMT, acked_type, acked_seq & 0xFFFF, result, detail & 0xFF)


def unpack_ack(payload):
    """Returns (acked_type, acked_seq, result, detail)."""
    return struct.unpack(ACK_FMT, payload)


def pack_refusal(acked_type, acked_seq, field, kind, limit):
    return struct.pack(REFUSAL_FMT, acked_type, acked_seq & 0xFFFF, field & 0xFF, kind & 0xFF,
                       limit)


def unpack_refusal(payload):
    """Returns (acked_type, acked_seq, field_index, kind, limit)."""
    return struct.unpack(REFUSAL_FMT, payload)


def pack_status(state, flags, faults, travel_um, velocity_um_s, target_um, duty, param_hash,
                boot_id, uptime_ms, rx_bad, last_seq):
    return struct.pack(STATUS_FMT, state, flags, faults, travel_um, velocity_um_s, target_um,
                       duty, param_hash, boot_id, uptime_ms & 0xFFFFFFFF, rx_bad & 0xFFFF,
                       last_seq & 0xFFFF)


def unpack_status(payload):
    return struct.unpack(STATUS_FMT, payload)
