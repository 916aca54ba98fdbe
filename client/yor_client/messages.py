"""The wire format of the robot's network interface: one definition, shared by robot and client.

Every message is a msgspec Struct, tagged by its ``type`` field, encoded as msgpack, unknown fields
refused. A message travels as one ZeroMQ multipart message: frame 0 is the msgpack header, and each
numpy array in it is a raw frame of its own (frames 1..n) that the header names as
``{"frame": i, "dtype": "<f8", "shape": [6]}`` — never pickle. Decoding refuses, with a
:class:`~yor_client.errors.MessageError` naming the field and the limit: bytes that are not
msgpack, wrong types, unknown fields or message types, non-finite numbers (NaN, inf), arrays of the
wrong shape or dtype or above the topic's size limit, frames missing or left over. The
:class:`CommandGuard` (used by the robot per lease) refuses stale and replayed commands.

Sensor inputs (:class:`SlamPose`, :class:`DepthCloud`) travel on the request socket like every
request, from a named sensor source without a lease. A depth cloud has limits of its own
(:data:`CLOUD_LIMITS`, the robot's ``[api] max_cloud_points`` / ``max_cloud_message_bytes``):
:func:`decode_request` reads the message's ``type`` first and applies the cloud limits to a
``depth_cloud`` only, the command limits (64 elements) to everything else.

Units are SI and in the field names (``_m``, ``_mps``, ``_rad``, ``_radps``, ``_s``); poses of the
arms' end effectors are relative to the top of the lift; docs/api.md lists every message.
"""

from __future__ import annotations

import math
import re
import struct
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Final, Literal, TypeAlias

import msgspec
import numpy as np

from yor_client.errors import MessageError, ReplayError, StaleError

__all__ = [
    "CLOUD_LIMITS",
    "PROTOCOL_VERSION",
    "SENSORS",
    "ArmDisableParked",
    "ArmHoldWorld",
    "ArmJoints",
    "ArmPark",
    "ArmPose",
    "ArmPoseWorld",
    "ArmState",
    "ArmStiffness",
    "BaseMoveTo",
    "BaseState",
    "BaseVelocity",
    "Command",
    "CommandGuard",
    "DepthCloud",
    "EStop",
    "Enable",
    "GripperCommand",
    "GripperState",
    "LeaseAcquire",
    "LeaseRelease",
    "LeaseRenew",
    "LiftHeight",
    "LiftHome",
    "LiftState",
    "LiftVelocity",
    "Limits",
    "Measured",
    "NavStatus",
    "NavigateTo",
    "Pose2",
    "Reply",
    "Request",
    "Reset",
    "RobotState",
    "SlamPose",
    "Stop",
    "SubsystemStatus",
    "decode_reply",
    "decode_request",
    "decode_state",
    "encode",
]

PROTOCOL_VERSION: Final[int] = 1

#: The subsystems a lease may name (the state message has a status for each one present).
SUBSYSTEMS: Final[tuple[str, ...]] = ("lift", "base", "arm_left", "arm_right", "gripper_left",
                                      "gripper_right", "nav")
#: The array dtypes accepted on the wire (little-endian; converted to float64 on decode).
DTYPES: Final[frozenset[str]] = frozenset({"<f8", "<f4"})

Name = Annotated[str, msgspec.Meta(min_length=1, max_length=64)]
Text = Annotated[str, msgspec.Meta(max_length=512)]
Seq = Annotated[int, msgspec.Meta(ge=0, le=2**63 - 1)]
Side = Literal["left", "right"]


class _Msg(msgspec.Struct, tag_field="type", forbid_unknown_fields=True, kw_only=True):
    """The wire base: tagged by ``type``, unknown fields refused. ``SHAPES``: array field shapes
    (class attribute, not on the wire)."""


# -- requests ----------------------------------------------------------------------------------


class _Request(_Msg):
    """Every request: ``seq`` (per lease strictly increasing) and ``stamp_s`` (the client's
    monotonic clock, s; used only to refuse stale commands and to measure latency)."""

    seq: Seq
    stamp_s: float


class LeaseAcquire(_Request, tag="lease_acquire"):
    """Ask for a lease: ``source`` (a configured source name: it decides the supervisor's
    priority), the ``subsystems`` it commands, ``timeout_s`` (0 = the robot's default)."""

    source: Name
    subsystems: Annotated[list[Name], msgspec.Meta(min_length=1, max_length=8)]
    timeout_s: float = 0.0


class LeaseRenew(_Request, tag="lease_renew"):
    lease: Name


class LeaseRelease(_Request, tag="lease_release"):
    """Release a lease: its subsystems get their stop."""

    lease: Name


class _Command(_Request):
    lease: Name


class BaseVelocity(_Command, tag="base_velocity"):
    """Base velocity in the base frame: ``vx_mps`` forward, ``vy_mps`` left, ``omega_radps``
    counter-clockwise."""

    vx_mps: float
    vy_mps: float
    omega_radps: float


class BaseMoveTo(_Command, tag="base_move_to"):
    """Drive the base to a pose with the position controller (no planner). ``frame``: ``map``
    (absolute, in the fused map frame), ``odom`` (absolute, wheel odometry frame) or ``base``
    (a delta relative to the base's pose when the command arrives)."""

    x_m: float
    y_m: float
    yaw_rad: float
    frame: Literal["map", "odom", "base"] = "map"


class NavigateTo(_Command, tag="navigate_to"):
    """Plan and drive to a goal pose in the map frame around obstacles."""

    x_m: float
    y_m: float
    yaw_rad: float


class LiftHeight(_Command, tag="lift_height"):
    """Move the lift to a shoulder height (m)."""

    height_m: float


class LiftVelocity(_Command, tag="lift_velocity"):
    """Lift velocity (m/s, + = up)."""

    v_mps: float


class LiftHome(_Command, tag="lift_home"):
    """Home the lift onto its bottom end stop."""


class ArmJoints(_Command, tag="arm_joints"):
    """Joint targets, rad, shape (6,)."""

    SHAPES: ClassVar[dict[str, tuple[int, ...]]] = {"q": (6,)}
    arm: Side
    q: np.ndarray


class ArmPose(_Command, tag="arm_pose"):
    """End-effector target relative to the top of the lift: ``pos`` (m, (3,)), ``quat`` (wxyz,
    (4,), normalised by the robot). ``slack_m`` / ``slack_rad`` (default 0: exact, else
    refused): a pose the IK cannot reach but comes within this position and this rotation of
    is taken as the nearest pose it found (the measured EE then shows how near), not refused --
    for a policy's or an operator's target at the edge of the arm's workspace. At most
    ``ARM_SLACK_MAX_M`` (0.03 m) and ``ARM_SLACK_MAX_RAD`` (0.1 rad)."""

    SHAPES: ClassVar[dict[str, tuple[int, ...]]] = {"pos": (3,), "quat": (4,)}
    arm: Side
    pos: np.ndarray
    quat: np.ndarray
    slack_m: float = 0.0
    slack_rad: float = 0.0


class ArmPark(_Command, tag="arm_park"):
    """Onto the park rest (approach, then seat)."""

    arm: Side


class ArmDisableParked(_Command, tag="arm_disable_parked"):
    """Disable the motors of an arm seated and at rest on its park rest."""

    arm: Side


class ArmStiffness(_Command, tag="arm_stiffness"):
    """Joint stiffness ``kp`` (N*m/rad, (6,)) and damping ``kd`` (N*m*s/rad, (6,)), within the
    ceilings (0..500, 0..5)."""

    SHAPES: ClassVar[dict[str, tuple[int, ...]]] = {"kp": (6,), "kd": (6,)}
    arm: Side
    kp: np.ndarray
    kd: np.ndarray


class ArmHoldWorld(_Command, tag="arm_hold_world"):
    """``hold`` true: keep the arm's end effector where it is now in the world (the map frame)
    while the base and the lift move -- the robot recomputes its target relative to the lift top
    at 120 Hz from the fused base pose; false, or any other command for that arm: the hold ends
    and the arm holds where it is."""

    arm: Side
    hold: bool = True


class ArmPoseWorld(_Command, tag="arm_pose_world"):
    """The arm's end effector to a pose in the world (``pos`` m, ``quat`` wxyz, the map frame:
    the navigation's fused pose), reached by the whole body -- the base, the lift and both arms
    by whole-body IK, the base and the lift moving only as much as the arm needs; the other arm
    keeps its EE where it is in the world. Needs a lease on base, lift, arm_left and arm_right;
    any other command to one of them, its stop or the lease's end ends it."""

    SHAPES: ClassVar[dict[str, tuple[int, ...]]] = {"pos": (3,), "quat": (4,)}
    arm: Side
    pos: np.ndarray
    quat: np.ndarray


class GripperCommand(_Command, tag="gripper"):
    """A gripper's jaw position (``position_rad``: the jaw servo's shaft angle from its centre,
    larger = more open) and grip effort (``current_ma``: the servo's goal current, the grip force
    limit, at most ``arms.grip_current_ma``)."""

    side: Side
    position_rad: float
    current_ma: float


class Stop(_Command, tag="stop"):
    """The stop of each named subsystem of the lease (all of them when empty)."""

    subsystems: Annotated[list[Name], msgspec.Meta(max_length=8)] = []


class Enable(_Request, tag="enable"):
    """Enable subsystems (all when empty): operator sources only."""

    source: Name
    subsystems: Annotated[list[Name], msgspec.Meta(max_length=8)] = []


class Reset(_Request, tag="reset"):
    """Clear the e-stop latch and latched faults (everything DISABLED): operator sources only."""

    source: Name


class EStop(_Request, tag="estop"):
    """E-stop every subsystem (sent on the e-stop socket; any authenticated client)."""

    reason: Text = "e-stop from a client"


# -- sensor inputs (no lease; a configured sensor source) -----------------------------------------


class _Sensor(_Request, kw_only=True):
    """A sensor input: ``source`` (a name in the robot's ``[api] sensor_sources``) and
    ``age_s``: how long before sending the measurement was true (the sensor's latency, s,
    0..``api.sensor_age_max_s``). The robot stamps it with its own clock on arrival minus
    ``age_s``; ``stamp_s`` (the sender's clock) only orders the sender's messages."""

    source: Name
    age_s: float = 0.0


class SlamPose(_Sensor, tag="slam_pose", kw_only=True):
    """A SLAM base pose in the map frame: ``position_m`` (x, y, z; (3,)) and ``quat_wxyz`` (the
    base's orientation, (4,), unit norm within 1 %; navigation uses its yaw). ``ok``: the
    localizer's tracking is good (False: the pose is not fused and mapping pauses);
    ``loop_closure``: the pose jumped by a loop closure (not gated)."""

    SHAPES: ClassVar[dict[str, tuple[int, ...]]] = {"position_m": (3,), "quat_wxyz": (4,)}
    position_m: np.ndarray
    quat_wxyz: np.ndarray
    ok: bool = True
    loop_closure: bool = False


class DepthCloud(_Sensor, tag="depth_cloud", kw_only=True):
    """One depth frame: ``points_camera`` ((N, 3), m, the camera's optical frame: x right, y
    down, z forward; float32 or float64 on the wire) and ``base_t_camera`` ((4, 4), the camera's
    pose on the base at capture time; it moves with the lift)."""

    SHAPES: ClassVar[dict[str, tuple[int, ...]]] = {"points_camera": (-1, 3),
                                                    "base_t_camera": (4, 4)}
    points_camera: np.ndarray
    base_t_camera: np.ndarray


SENSORS: Final[tuple[type[_Sensor], ...]] = (SlamPose, DepthCloud)

Command: TypeAlias = (BaseVelocity | BaseMoveTo | NavigateTo | LiftHeight | LiftVelocity | LiftHome
                      | ArmJoints | ArmPose | ArmPark | ArmDisableParked | ArmStiffness
                      | ArmHoldWorld | ArmPoseWorld | GripperCommand | Stop)
Request: TypeAlias = (LeaseAcquire | LeaseRenew | LeaseRelease | Enable | Reset | EStop | Command
                      | SlamPose | DepthCloud)
COMMANDS: Final[tuple[type[_Command], ...]] = (
    BaseVelocity, BaseMoveTo, NavigateTo, LiftHeight, LiftVelocity, LiftHome, ArmJoints, ArmPose,
    ArmPark, ArmDisableParked, ArmStiffness, ArmHoldWorld, ArmPoseWorld, GripperCommand, Stop)


class Reply(_Msg, tag="reply"):
    """The answer to every request: ``status`` accepted or refused; a refusal names the
    ``subsystem``, ``field``, ``value`` and ``limit`` (``message`` is the whole sentence);
    ``lease`` is the lease granted (lease_acquire)."""

    seq: int
    status: Literal["accepted", "refused"]
    lease: str = ""
    subsystem: str = ""
    field: str = ""
    value: str = ""
    limit: str = ""
    message: str = ""
    robot_stamp_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.status == "accepted"


# -- state -------------------------------------------------------------------------------------


class SubsystemStatus(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """One subsystem's supervisor state (disabled, enabled, fault, estopped), its latched fault
    (``latched``: the reason, "" when none) and the devices' current faults and notices."""

    state: str
    latched: str = ""
    faults: list[str] = []


class Pose2(msgspec.Struct, forbid_unknown_fields=True):
    x_m: float
    y_m: float
    yaw_rad: float


class LiftState(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Shoulder height (m) and velocity (m/s, + = up) as measured by the lift's encoder."""

    height_m: float
    velocity_mps: float
    homed: bool
    moving: bool


class BaseState(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Wheel odometry pose (odom frame), the fused pose (map frame; None without SLAM), and the
    measured base velocity in the base frame."""

    odom: Pose2
    fused: Pose2 | None = None
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    omega_radps: float = 0.0


class ArmState(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Measured joints ``q`` (rad), ``qd`` (rad/s), ``tau`` (N*m), each (6,); the end effector
    ``ee_pos`` (m, (3,)) and ``ee_quat`` (wxyz, (4,)) relative to the top of the lift."""

    SHAPES: ClassVar[dict[str, tuple[int, ...]]] = {
        "q": (6,), "qd": (6,), "tau": (6,), "ee_pos": (3,), "ee_quat": (4,)}
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    ee_pos: np.ndarray
    ee_quat: np.ndarray


class GripperState(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The jaw servo's measured position (rad from its centre) and current (mA: the effort)."""

    position_rad: float
    current_ma: float


class NavStatus(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The navigation: ``status`` (idle, planning, driving, reached, failed; unavailable without
    navigation), its ``goal`` (in ``frame``: map, or odom for a move_to in odom or base), a
    sentence, ``mode`` (``navigate_to``, ``move_to`` or ""), and the sensor inputs received
    (``slam_poses`` fused, ``clouds``; ``slam_ok``: the newest SLAM pose's tracking quality,
    True before any); ``mapper``: the mapping worker's state (``running``,
    ``down: exit code -9, restarting in 1.0 s``; ``threads`` when mapping runs in the runtime)."""

    status: str
    goal: Pose2 | None = None
    message: str = ""
    mode: str = ""
    frame: str = "map"
    slam_poses: int = 0
    clouds: int = 0
    mapper: str = ""
    slam_ok: bool = True


class Measured(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The measured part of the state, as the runtime's state function returns it."""

    lift: LiftState | None = None
    base: BaseState | None = None
    arms: dict[str, ArmState] = {}
    grippers: dict[str, GripperState] = {}
    nav: NavStatus | None = None
    world_holds: list[Side] = []
    reaching: list[Side] = []


class RobotState(_Msg, tag="state"):
    """The robot's state, published at the configured rate: ``stamp_s`` (the robot's monotonic
    clock), ``seq`` (+1 per message: a gap is a lost message), the e-stop, a status per
    subsystem, and the measured values (absent when that device is not configured or silent)."""

    stamp_s: float
    seq: int
    estopped: bool = False
    estop_reason: str = ""
    subsystems: dict[str, SubsystemStatus] = {}
    lift: LiftState | None = None
    base: BaseState | None = None
    arms: dict[str, ArmState] = {}
    grippers: dict[str, GripperState] = {}
    nav: NavStatus | None = None
    world_holds: list[Side] = []
    """The arms whose EE the runtime holds in the world now (``arm_hold_world``): an arm leaves
    it when the hold ends for any reason -- asked, replaced, or a held target refused."""
    reaching: list[Side] = []
    """The arms with a whole-body world target now (``arm_pose_world``): empty again once the
    reach ended (reached, given up, replaced); the runtime's events say why."""


# -- limits ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Limits:
    """Per topic: the largest message (bytes, all frames) and array (elements) accepted;
    ``name``: where the limit is configured (named in a refusal)."""

    max_message_bytes: int = 65536
    max_array_elements: int = 64
    name: str = ""


REQUEST_LIMITS: Final[Limits] = Limits()
STATE_LIMITS: Final[Limits] = Limits(max_message_bytes=1 << 20, max_array_elements=4096)
#: A depth cloud's limits (the robot's defaults: 65536 points, float64 fits in 2 MiB).
CLOUD_LIMITS: Final[Limits] = Limits(max_message_bytes=1 << 21, max_array_elements=3 * 65536)


# -- encoding ----------------------------------------------------------------------------------

_tls = threading.local()


_LE_F8: Final = np.dtype("<f8")


def _enc_hook(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        frames: list[bytes] = _tls.frames
        if obj.dtype is _LE_F8 and obj.ndim and obj.flags.c_contiguous:
            # Already what the frame holds (the state message's arrays): its bytes as they are,
            # exactly what the conversion below would return.
            frames.append(obj.tobytes())
            return {"frame": len(frames), "dtype": "<f8", "shape": list(obj.shape)}
        # float32 stays float32 (a depth cloud: half the bytes); everything else as float64.
        dtype = "<f4" if obj.dtype == np.float32 else "<f8"
        arr = np.ascontiguousarray(obj, dtype=dtype)
        frames.append(arr.tobytes())
        return {"frame": len(frames), "dtype": dtype, "shape": list(arr.shape)}
    raise TypeError(f"cannot encode {type(obj).__name__}")


def encode(msg: _Msg) -> list[bytes]:
    """The message as ZeroMQ frames: the msgpack header, then one raw frame per array."""
    _tls.frames = []
    try:
        header = msgspec.msgpack.encode(msg, enc_hook=_enc_hook)
        return [header, *_tls.frames]
    except (TypeError, ValueError, OverflowError) as e:
        raise MessageError(type(msg).__name__, f"cannot be encoded: {e}") from e
    finally:
        _tls.frames = []


# -- decoding ----------------------------------------------------------------------------------

_PATH = re.compile(r" - at `\$\.?(.*)`$")


_ARRAY_KEYS: Final[frozenset[str]] = frozenset({"frame", "dtype", "shape"})
_ITEMSIZE: Final[dict[str, int]] = {d: np.dtype(d).itemsize for d in DTYPES}


def _dec_hook(tp: type, obj: Any) -> Any:
    if tp is not np.ndarray:
        raise TypeError(f"unsupported type {tp!r}")
    tls = _tls
    limits: Limits = tls.limits
    frames: Sequence[bytes] = tls.in_frames
    if type(obj) is not dict or obj.keys() != _ARRAY_KEYS:
        raise ValueError("an array must be {frame, dtype, shape}")
    index, dtype, shape = obj["frame"], obj["dtype"], obj["shape"]
    if type(index) is not int or not 1 <= index < len(frames):
        raise ValueError(f"array frame {index!r} not among frames 1..{len(frames) - 1}")
    itemsize = _ITEMSIZE.get(dtype)  # an unhashable dtype: TypeError, as `in DTYPES` raised
    if itemsize is None:
        raise ValueError(f"dtype {dtype!r} not one of {', '.join(sorted(DTYPES))}")
    if (not isinstance(shape, list) or len(shape) > 4
            or not all(type(n) is int and n >= 0 for n in shape)):
        raise ValueError("shape must be a list of at most 4 non-negative integers")
    count = math.prod(shape)
    if count > limits.max_array_elements:
        raise ValueError(f"{count} elements above the topic's limit of "
                         f"{limits.max_array_elements}"
                         + (f" ({limits.name})" if limits.name else ""))
    used: set[int] = tls.used
    if index in used:
        raise ValueError(f"frame {index} used twice")
    used.add(index)
    buf = frames[index]
    want = count * itemsize
    if len(buf) != want:
        raise ValueError(f"frame {index} holds {len(buf)} bytes; shape {shape} {dtype} needs "
                         f"{want}")
    return np.frombuffer(buf, dtype=dtype).astype(np.float64).reshape(shape)


class _Tag(msgspec.Struct):
    """Only a message's ``type`` (the rest ignored): which limits apply."""

    type: str = ""


_REQUEST_DECODER = msgspec.msgpack.Decoder(Request, dec_hook=_dec_hook)
_TAG_DECODER = msgspec.msgpack.Decoder(_Tag)
_STATE_DECODER = msgspec.msgpack.Decoder(RobotState, dec_hook=_dec_hook)
_REPLY_DECODER = msgspec.msgpack.Decoder(Reply, dec_hook=_dec_hook)


def _decode(decoder: msgspec.msgpack.Decoder[Any], frames: Sequence[bytes],
            limits: Limits) -> Any:
    if not frames:
        raise MessageError("frames", "a message needs at least its header frame")
    total = sum(len(f) for f in frames)
    if total > limits.max_message_bytes:
        raise MessageError("message", f"{total} bytes above the topic's limit of "
                                      f"{limits.max_message_bytes}"
                                      + (f" ({limits.name})" if limits.name else ""))
    _tls.limits, _tls.in_frames, _tls.used = limits, frames, set()
    try:
        msg = decoder.decode(frames[0])
    except msgspec.ValidationError as e:
        text = str(e)
        m = _PATH.search(text)
        field = m.group(1) if m and m.group(1) else "message"
        raise MessageError(field, _PATH.sub("", text)) from None
    except msgspec.DecodeError as e:
        raise MessageError("message", f"not a msgpack message: {e}") from None
    finally:
        used: set[int] = _tls.used
        _tls.in_frames, _tls.used = (), set()
    if len(used) != len(frames) - 1:
        raise MessageError("frames", f"{len(frames) - 1 - len(used)} frames not named by the "
                                     "header")
    _check(msg, "")
    return msg


_PLAIN: Final[frozenset[type]] = frozenset({int, str, bool, bytes, type(None)})
_SUM_CHECK_MAX: Final[int] = 64  # arrays up to this size: finite by their sum (plain floats)


def _check(value: Any, path: str) -> None:
    """Every float finite and every array of its declared shape, anywhere in the message."""
    t = type(value)
    if t in _PLAIN:
        return
    if t is np.ndarray:
        # A few numbers (a pose, a joint vector): their sum is finite only when every one is
        # (a sum that overflows, or any NaN / inf, goes on to the element-wise check below).
        if value.size <= _SUM_CHECK_MAX and math.isfinite(sum(value.ravel().tolist())):
            return
        if not np.isfinite(value).all():
            i = int(np.flatnonzero(~np.isfinite(value.ravel()))[0])
            raise MessageError(f"{path}[{i}]", "must be finite", float(value.ravel()[i]))
    elif isinstance(value, float):
        if not math.isfinite(value):
            raise MessageError(path or "value", "must be finite", value)
    elif isinstance(value, msgspec.Struct):
        shapes: dict[str, tuple[int, ...]] = getattr(t, "SHAPES", {})
        for name in value.__struct_fields__:
            v = getattr(value, name)
            vt = type(v)
            if vt in _PLAIN:  # the usual field: nothing to check, no path built
                continue
            if vt is float and math.isfinite(v):
                continue
            want = shapes.get(name)
            if (vt is np.ndarray and (want is None or v.shape == want)
                    and v.size <= _SUM_CHECK_MAX and math.isfinite(sum(v.ravel().tolist()))):
                continue  # a small array of its shape, every number finite: no path built
            sub = f"{path}.{name}" if path else name
            if (want is not None and vt is np.ndarray and v.shape != want
                    and not _shape_ok(v.shape, want)):
                shown = "(" + ", ".join("N" if n < 0 else str(n) for n in want) + (
                    ",)" if len(want) == 1 else ")")
                raise MessageError(sub, f"shape must be {shown}, got {v.shape}")
            _check(v, sub)
    elif isinstance(value, dict):
        for k, v in value.items():
            _check(v, f"{path}.{k}")
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _check(v, f"{path}[{i}]")


def _shape_ok(got: tuple[int, ...], want: tuple[int, ...]) -> bool:
    """``want``'s -1 entries match any length."""
    return len(got) == len(want) and all(w < 0 or g == w for g, w in zip(got, want, strict=True))


def message_type(frames: Sequence[bytes], limits: Limits = REQUEST_LIMITS) -> str:
    """The ``type`` of a request's header ("" when it cannot be read; the full decode then
    refuses it). The header frame alone must fit the command limits."""
    if not frames or len(frames[0]) > limits.max_message_bytes:
        return ""
    try:
        return _TAG_DECODER.decode(frames[0]).type
    except (msgspec.ValidationError, msgspec.DecodeError):
        return ""


class _ArrayRef(msgspec.Struct, forbid_unknown_fields=True):
    """An array's entry in a header, as :func:`_dec_hook` reads it."""

    frame: int
    dtype: str
    shape: list[int]


class _SlamHeader(_Request, tag="slam_pose", kw_only=True):
    """:class:`SlamPose`'s header with its two arrays' entries left unread (the fast path)."""

    source: Name
    age_s: float = 0.0
    position_m: _ArrayRef
    quat_wxyz: _ArrayRef
    ok: bool = True
    loop_closure: bool = False


_SLAM_HEADER_DECODER = msgspec.msgpack.Decoder(_SlamHeader)
_UNPACK: Final[dict[tuple[str, int], struct.Struct]] = {
    (dtype, n): struct.Struct(f"<{n}{code}")
    for dtype, code in (("<f8", "d"), ("<f4", "f")) for n in (3, 4)}


def _slam_values(ref: _ArrayRef, frames: Sequence[bytes], n: int) -> list[float] | None:
    unpack = _UNPACK.get((ref.dtype, n))
    if unpack is None or ref.shape != [n] or type(ref.frame) is not int:
        return None
    buf = frames[ref.frame]
    if len(buf) != unpack.size:
        return None
    values = list(unpack.unpack(buf))
    return values if math.isfinite(sum(values)) else None


def _slam_fast(frames: Sequence[bytes], limits: Limits) -> SlamPose | None:
    """The SLAM pose (120 Hz: the most frequent request) when it is exactly a well-formed one --
    three frames within ``limits``, its header a ``slam_pose`` with every field valid, the two
    arrays float64 or float32 of shapes (3,) and (4,) in frames 1 and 2, every number finite --
    read without the general decoder's array hook and walk; None for anything else, which the
    general decoder then accepts or refuses as ever. The same values: float32 widened exactly."""
    if len(frames) != 3 or limits.max_array_elements < 4:
        return None
    header = frames[0]
    if len(header) + len(frames[1]) + len(frames[2]) > limits.max_message_bytes:
        return None
    try:
        h = _SLAM_HEADER_DECODER.decode(header)
    except (msgspec.ValidationError, msgspec.DecodeError):
        return None
    p, q = h.position_m, h.quat_wxyz
    if {p.frame, q.frame} != {1, 2} or not (math.isfinite(h.stamp_s)
                                            and math.isfinite(h.age_s)):
        return None
    pos, quat = _slam_values(p, frames, 3), _slam_values(q, frames, 4)
    if pos is None or quat is None:
        return None
    return SlamPose(seq=h.seq, stamp_s=h.stamp_s, source=h.source, age_s=h.age_s,
                    position_m=np.array(pos, dtype=np.float64),
                    quat_wxyz=np.array(quat, dtype=np.float64), ok=h.ok,
                    loop_closure=h.loop_closure)


def decode_request(frames: Sequence[bytes], limits: Limits = REQUEST_LIMITS,
                   cloud_limits: Limits = CLOUD_LIMITS) -> Request:
    """A request (or refuses it with a MessageError naming the field and the limit). A
    ``depth_cloud`` is held to ``cloud_limits``, every other request to ``limits``. A
    well-formed SLAM pose takes a shorter path to the same message (:func:`_slam_fast`)."""
    fast = _slam_fast(frames, limits)
    if fast is not None:
        return fast
    return _decode_request(frames, limits, cloud_limits)


def _decode_request(frames: Sequence[bytes], limits: Limits, cloud_limits: Limits) -> Request:
    """:func:`decode_request` by the general decoder, for every request."""
    tag = message_type(frames, limits)
    msg: Request = _decode(_REQUEST_DECODER, frames,
                           cloud_limits if tag == "depth_cloud" else limits)
    if isinstance(msg, DepthCloud) and tag != "depth_cloud":  # cannot happen; never trust it
        raise MessageError("type", "a depth_cloud must say so in its header")
    if not isinstance(msg, DepthCloud):
        _within(msg, frames, limits)
    return msg


def _within(msg: Any, frames: Sequence[bytes], limits: Limits) -> None:
    """Every other request within the command limits (so a header whose ``type`` reads one way
    to the tag and another to the decoder, a duplicated key, never carries a cloud's size)."""
    total = sum(len(f) for f in frames)
    if total > limits.max_message_bytes:
        raise MessageError("message", f"{total} bytes above the topic's limit of "
                                      f"{limits.max_message_bytes}")
    for name in getattr(type(msg), "SHAPES", {}):
        v = getattr(msg, name)
        if isinstance(v, np.ndarray) and v.size > limits.max_array_elements:
            raise MessageError(name, f"{v.size} elements above the topic's limit of "
                                     f"{limits.max_array_elements}")


def decode_state(frames: Sequence[bytes], limits: Limits = STATE_LIMITS) -> RobotState:
    msg: RobotState = _decode(_STATE_DECODER, frames, limits)
    return msg


def decode_reply(frames: Sequence[bytes], limits: Limits = REQUEST_LIMITS) -> Reply:
    msg: Reply = _decode(_REPLY_DECODER, frames, limits)
    return msg


# -- stale and replayed commands ---------------------------------------------------------------


class CommandGuard:
    """One lease's guard against replayed and stale requests (the robot keeps one per lease).

    Replays: ``seq`` must be strictly above the lease's last accepted one. Staleness: the robot
    cannot read the client's clock, so it tracks the smallest ``robot_now - stamp_s`` seen on
    this lease (the clocks' offset plus the fastest delivery); a request whose ``robot_now -
    stamp_s`` exceeds that by more than ``max_age_s`` was delayed (or held back and replayed) for
    longer than the limit. A client stamp running backwards is refused the same way.
    """

    def __init__(self, max_age_s: float) -> None:
        self.max_age_s = max_age_s
        self.last_seq = -1
        self.last_stamp_s = -math.inf
        self.offset_s = math.inf

    def check(self, seq: int, stamp_s: float, now_s: float) -> None:
        """Accept (and record) one request or raise ReplayError / StaleError."""
        if seq <= self.last_seq:
            raise ReplayError("seq", f"must be above the lease's last sequence number "
                                     f"{self.last_seq} (a replay or duplicate)", seq)
        if stamp_s < self.last_stamp_s:
            raise StaleError("stamp_s", f"older than the lease's last stamp "
                                        f"{self.last_stamp_s:.6f} s (the client clock ran back)",
                             stamp_s)
        lag = now_s - stamp_s
        offset = min(self.offset_s, lag)
        age = lag - offset
        if age > self.max_age_s:
            raise StaleError("stamp_s", f"{age:.3f} s older than the lease's freshest request; "
                                        f"limit {self.max_age_s:.3f} s (api.command_age_max_s)",
                             stamp_s)
        self.offset_s = offset
        self.last_seq = seq
        self.last_stamp_s = stamp_s
