"""The remote policy path: observations from the robot, 19-D action chunks back, and a minimal
policy server for the workstation.

The robot (``yor policy run --server tcp://HOST:PORT``) connects a DEALER socket to the
workstation's :class:`PolicyServer` (a ROUTER it binds) and sends an :class:`Observation`; the
server calls the user's function ``policy(obs) -> (K, 19) array`` and answers an
:class:`ActionChunk` with the observation's ``seq``, or a :class:`PolicyError` naming the field
and the limit (a malformed observation, a policy that raised or returned a malformed chunk; a
policy that refuses an observation raises :class:`~yor_client.errors.MessageError`, whose field
and limit the error carries: :mod:`yor_client.train`'s model naming what does not match it).

Wire format: the network interface's (:mod:`yor_client.messages`): msgspec Structs tagged by
``type``, msgpack, unknown fields refused, each numpy array a raw frame of its own named in the
header (``{"frame": i, "dtype": "<f8", "shape": [...]}``), never pickle; non-finite numbers,
wrong shapes, arrays above the limits and left-over frames refused with a
:class:`~yor_client.errors.MessageError` naming the field.

- :class:`Observation`: ``seq`` (+1 per observation), ``stamp_s`` (the robot's monotonic clock
  when sent), ``task`` (the task text), ``state`` ((C, 19): the last C = ``--context`` measured
  states in the 19-D layout of docs/recording.md, oldest first; the base in the run's world
  frame, the odometry pose when the run started), ``state_stamps_s`` ((C,): the robot's stamp of
  each state), ``absent`` (parts the robot does not have, filled with placeholders), ``images``
  (camera name -> :class:`Image`; empty when no camera), ``environment`` (optional: what the
  robot knows of its surroundings, e.g. an object's pose from a detector or, in simulation, the
  ground truth -- (E,) at the newest state or (C, E) one row per state, 1 <= E <=
  ``MAX_ENVIRONMENT``, finite; None when the robot has none) and ``environment_names`` (its E
  names in order, e.g. ``box.x_m``; empty when not named: a server that knows the names it was
  trained on refuses other names).
- :class:`Image`: ``encoding`` ``"jpeg"`` (``data``: a JPEG file's bytes) or ``"rgb8"`` (raw
  rows of ``height`` x ``width`` x 3 bytes), ``width``, ``height`` (px).
- :class:`ActionChunk`: ``seq`` (the observation's it answers), ``actions`` ((K, 19), 1 <= K <=
  ``MAX_CHUNK``; action 0 is meant for the control step right after the observation).

::

    from yor_client.policy import PolicyServer
    import numpy as np

    def policy(obs):                      # obs.state: (3, 19), obs.task, obs.images
        return np.repeat(obs.state[-1:], 10, axis=0)   # hold still: 10 x the last state

    PolicyServer(policy, "tcp://0.0.0.0:5770").serve_forever()
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from typing import Annotated, Any, ClassVar, Final, Literal, TypeAlias

import msgspec
import numpy as np
import zmq

from yor_client import messages as m
from yor_client.errors import ClientTimeout, MessageError

__all__ = ["ACTION_DIM", "ANSWER_LIMITS", "DEFAULT_PORT", "MAX_CHUNK", "MAX_CONTEXT",
           "MAX_ENVIRONMENT", "OBSERVATION_LIMITS", "STATE_NAMES", "ActionChunk", "Image",
           "Observation", "PolicyClient", "PolicyError", "PolicyServer", "decode_answer",
           "decode_observation", "encode"]

log = logging.getLogger("yor_client.policy")

ACTION_DIM: Final[int] = 19


def _arm(side: str) -> tuple[str, ...]:
    return (f"arm_{side}.ee_x_m", f"arm_{side}.ee_y_m", f"arm_{side}.ee_z_m",
            f"arm_{side}.ee_rx_rad", f"arm_{side}.ee_ry_rad", f"arm_{side}.ee_rz_rad",
            f"gripper_{side}.position_rad")


#: The 19 components of the state and of an action, in order (docs/recording.md; the robot's
#: ``yor_host.record.action.ACTION_NAMES``, which this package cannot import).
STATE_NAMES: Final[tuple[str, ...]] = (*_arm("left"), *_arm("right"), "base.x_m", "base.y_m",
                                       "base.sin_yaw", "base.cos_yaw", "lift.height_m")
DEFAULT_PORT: Final[int] = 5770
#: The longest chunk accepted (the paper's is 10) and the longest observation context (3).
MAX_CHUNK: Final[int] = 64
MAX_CONTEXT: Final[int] = 16
#: The most environment values per state (an observation's ``environment``: (E,) or (C, E)).
MAX_ENVIRONMENT: Final[int] = 32
MAX_IMAGES: Final[int] = 8
MAX_IMAGE_PX: Final[int] = 1024
#: An observation: three 256 x 256 raw images are 590 KB; the limit leaves room for larger.
OBSERVATION_LIMITS: Final[m.Limits] = m.Limits(max_message_bytes=16 << 20,
                                                max_array_elements=MAX_CONTEXT * max(
                                                    ACTION_DIM, MAX_ENVIRONMENT),
                                                name="an observation's limits")
ANSWER_LIMITS: Final[m.Limits] = m.Limits(max_message_bytes=1 << 20,
                                           max_array_elements=MAX_CHUNK * ACTION_DIM,
                                           name=f"a chunk of at most {MAX_CHUNK} actions")

Px = Annotated[int, msgspec.Meta(ge=1, le=MAX_IMAGE_PX)]


class Image(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """One camera image: ``jpeg`` (the file's bytes) or ``rgb8`` (raw rows, H x W x 3)."""

    encoding: Literal["jpeg", "rgb8"]
    width: Px
    height: Px
    data: bytes

    @classmethod
    def raw(cls, rgb: Any) -> Image:
        a = np.ascontiguousarray(rgb, dtype=np.uint8)
        if a.ndim != 3 or a.shape[2] != 3:
            raise MessageError("image", f"an RGB image is (H, W, 3), got {a.shape}")
        return cls(encoding="rgb8", width=a.shape[1], height=a.shape[0], data=a.tobytes())

    def rgb(self) -> Any:
        """The (H, W, 3) uint8 array of an ``rgb8`` image."""
        if self.encoding != "rgb8":
            raise MessageError("image.encoding", "rgb() reads rgb8 images; decode JPEG with an "
                                                 "image library")
        return np.frombuffer(self.data, np.uint8).reshape(self.height, self.width, 3)


class Observation(m._Msg, tag="observation", omit_defaults=True):
    """What the robot sends each step (the module docstring; the fields left at their defaults
    are not sent: a server from before the environment existed reads one without it)."""

    SHAPES: ClassVar[dict[str, tuple[int, ...]]] = {"state": (-1, ACTION_DIM),
                                                    "state_stamps_s": (-1,)}
    seq: m.Seq
    stamp_s: float
    task: m.Text
    state: np.ndarray
    state_stamps_s: np.ndarray
    absent: Annotated[list[m.Name], msgspec.Meta(max_length=8)] = msgspec.field(
        default_factory=list)
    images: Annotated[dict[m.Name, Image], msgspec.Meta(max_length=MAX_IMAGES)] = msgspec.field(
        default_factory=dict)
    environment: np.ndarray | None = None
    environment_names: Annotated[list[m.Name], msgspec.Meta(
        max_length=MAX_ENVIRONMENT)] = msgspec.field(default_factory=list)


class ActionChunk(m._Msg, tag="action_chunk"):
    """The policy's answer: ``actions`` (K, 19) for the observation ``seq``."""

    SHAPES: ClassVar[dict[str, tuple[int, ...]]] = {"actions": (-1, ACTION_DIM)}
    seq: m.Seq
    actions: np.ndarray


class PolicyError(m._Msg, tag="policy_error"):
    """The server could not answer observation ``seq`` (-1: unreadable): ``field``, ``limit``
    and the whole ``message``."""

    seq: int
    field: str
    limit: str
    message: str = ""


Answer: TypeAlias = ActionChunk | PolicyError

_OBS_DECODER = msgspec.msgpack.Decoder(Observation, dec_hook=m._dec_hook)
_ANSWER_DECODER = msgspec.msgpack.Decoder(Answer, dec_hook=m._dec_hook)


def decode_observation(frames: Sequence[bytes],
                       limits: m.Limits = OBSERVATION_LIMITS) -> Observation:
    """An observation, or a MessageError naming the field and the limit."""
    obs: Observation = m._decode(_OBS_DECODER, frames, limits)
    c = obs.state.shape[0]
    if not 1 <= c <= MAX_CONTEXT:
        raise MessageError("state", f"{c} states, expected 1..{MAX_CONTEXT}")
    if obs.state_stamps_s.shape != (c,):
        raise MessageError("state_stamps_s", f"one stamp per state ({c}), got "
                                             f"{obs.state_stamps_s.shape}")
    env = obs.environment
    if env is not None:
        if not (env.ndim == 1 or (env.ndim == 2 and env.shape[0] == c)):
            raise MessageError("environment", f"shape (E,) or one row per state ({c}, E), got "
                                              f"{env.shape}")
        if not 1 <= env.shape[-1] <= MAX_ENVIRONMENT:
            raise MessageError("environment", f"{env.shape[-1]} values per state, expected "
                                              f"1..{MAX_ENVIRONMENT}")
    if obs.environment_names and (env is None or len(obs.environment_names) != env.shape[-1]):
        raise MessageError("environment_names", f"one name per environment value "
                                                f"({0 if env is None else env.shape[-1]}), got "
                                                f"{len(obs.environment_names)}")
    for name, img in obs.images.items():
        if img.encoding == "rgb8" and len(img.data) != img.width * img.height * 3:
            raise MessageError(f"images.{name}.data", f"{len(img.data)} bytes; rgb8 "
                                                      f"{img.width} x {img.height} needs "
                                                      f"{img.width * img.height * 3}")
        if img.encoding == "jpeg" and not img.data.startswith(b"\xff\xd8"):
            raise MessageError(f"images.{name}.data", "a JPEG starts with FF D8")
    return obs


def decode_answer(frames: Sequence[bytes], limits: m.Limits = ANSWER_LIMITS) -> Answer:
    """An action chunk (1..MAX_CHUNK finite 19-D actions) or a policy error; else a
    MessageError naming the field and the limit."""
    msg: Answer = m._decode(_ANSWER_DECODER, frames, limits)
    if isinstance(msg, ActionChunk) and not 1 <= msg.actions.shape[0] <= MAX_CHUNK:
        raise MessageError("actions", f"{msg.actions.shape[0]} actions, expected "
                                      f"1..{MAX_CHUNK}")
    return msg


def encode(msg: Observation | ActionChunk | PolicyError) -> list[bytes]:
    """The message as ZeroMQ frames (header, then one raw frame per array)."""
    return m.encode(msg)


# -- the workstation side ----------------------------------------------------------------------


PolicyFn: TypeAlias = Callable[[Observation], Any]


class PolicyServer:
    """Binds ``bind`` (a ROUTER; ``tcp://127.0.0.1:0`` picks a port, :attr:`url` says which)
    and answers each observation with ``policy(obs)`` ((K, 19) array-like) as an ActionChunk,
    or a PolicyError (malformed observation, policy raised, malformed chunk). :meth:`serve_once`
    answers at most one message; :meth:`serve_forever` loops until :meth:`close` (or
    :meth:`start` runs it in a thread)."""

    def __init__(self, policy: PolicyFn, bind: str = f"tcp://127.0.0.1:{DEFAULT_PORT}", *,
                 context: zmq.Context[Any] | None = None) -> None:
        self.policy = policy
        self._ctx: zmq.Context[Any] = context or zmq.Context.instance()
        sock: zmq.Socket[Any] = self._ctx.socket(zmq.ROUTER)
        sock.linger = 0
        if bind.endswith(":0"):
            bind = bind[:-2] + ":*"
        if bind.startswith("tcp://["):
            sock.ipv6 = True
        sock.bind(bind)
        self.url: str = sock.getsockopt_string(zmq.LAST_ENDPOINT)
        self._sock = sock
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.served = 0
        self.errors = 0
        self.last_error = ""

    def _answer(self, frames: Sequence[bytes]) -> PolicyError | ActionChunk:
        try:
            obs = decode_observation(frames)
        except MessageError as e:
            return PolicyError(seq=-1, field=e.field, limit=e.limit, message=str(e))
        try:
            out = self.policy(obs)
        except MessageError as e:  # the policy refused the observation, naming the field
            return PolicyError(seq=obs.seq, field=e.field, limit=e.limit, message=str(e))
        except Exception as e:  # the user's code: reported to the robot, the server goes on
            return PolicyError(seq=obs.seq, field="policy", limit="the policy function "
                               "returns a (K, 19) chunk", message=f"{type(e).__name__}: {e}")
        actions = out.actions if isinstance(out, ActionChunk) else out
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError) as e:
            return PolicyError(seq=obs.seq, field="actions", limit="numbers",
                               message=f"actions: {e}")
        if a.ndim != 2 or a.shape[1] != ACTION_DIM or not 1 <= a.shape[0] <= MAX_CHUNK:
            return PolicyError(seq=obs.seq, field="actions",
                               limit=f"shape (K, {ACTION_DIM}), 1 <= K <= {MAX_CHUNK}",
                               message=f"actions: shape {a.shape}")
        if not np.isfinite(a).all():
            return PolicyError(seq=obs.seq, field="actions", limit="finite",
                               message="actions: not finite")
        return ActionChunk(seq=obs.seq, actions=a)

    def serve_once(self, timeout_s: float = 0.1) -> bool:
        """Answer one message if one arrives within ``timeout_s``; True when one did."""
        if not self._sock.poll(max(0, int(timeout_s * 1000))):
            return False
        ident, *frames = self._sock.recv_multipart()
        reply = self._answer(frames)
        if isinstance(reply, PolicyError):
            self.errors += 1
            self.last_error = reply.message
            log.warning("policy server: %s", reply.message)
        else:
            self.served += 1
        self._sock.send_multipart([ident, *encode(reply)])
        return True

    def serve_forever(self) -> None:
        while not self._stop.is_set():
            self.serve_once(0.05)

    def start(self) -> PolicyServer:
        """Serve in a background thread (until :meth:`close`)."""
        self._thread = threading.Thread(target=self.serve_forever, name="yor-policy-server",
                                        daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._sock.close(linger=0)

    def __enter__(self) -> PolicyServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# -- the robot side ----------------------------------------------------------------------------


class PolicyClient:
    """The robot's end: :meth:`send` an observation, then :meth:`poll` for its answer without
    blocking the control loop (answers to older observations are dropped)."""

    def __init__(self, url: str, *, context: zmq.Context[Any] | None = None) -> None:
        self.url = url
        self._ctx: zmq.Context[Any] = context or zmq.Context.instance()
        sock: zmq.Socket[Any] = self._ctx.socket(zmq.DEALER)
        sock.linger = 0
        sock.sndhwm = 2
        if url.startswith("tcp://["):
            sock.ipv6 = True
        sock.connect(url)
        self._sock = sock
        self.pending = -1  # the seq of the observation awaiting an answer, -1 when none
        self.stale_answers = 0

    def send(self, obs: Observation) -> None:
        try:
            self._sock.send_multipart(encode(obs), zmq.NOBLOCK)
        except zmq.Again:
            raise ClientTimeout("observation (the policy server is not connected)", 0.0,
                                self.url) from None
        self.pending = obs.seq

    def poll(self, timeout_s: float = 0.0) -> Answer | None:
        """The answer to the pending observation if it has arrived (waiting up to
        ``timeout_s``); a malformed one raises MessageError (the answer is consumed)."""
        while self.pending >= 0 and self._sock.poll(max(0, int(timeout_s * 1000))):
            try:
                ans = decode_answer(self._sock.recv_multipart())
            except MessageError:
                self.pending = -1  # the answer came, unreadable: nothing of it is executed
                raise
            if ans.seq == self.pending or (isinstance(ans, PolicyError) and ans.seq == -1):
                self.pending = -1
                return ans
            self.stale_answers += 1
        return None

    def abandon(self) -> None:
        """Forget the pending observation (its late answer will be dropped)."""
        self.pending = -1

    def close(self) -> None:
        self._sock.close(linger=0)

