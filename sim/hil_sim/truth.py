"""Ground truth of `yor sim`: what the simulated robot really does, for tests and demos to measure.

:class:`Truth` is one snapshot of the coupled world (:mod:`hil_sim.live_world`): the base plant's
pose and twist, the lift plant's travel and motor duty, both EE sites in the world and relative
to the top of the lift, the arms' fastest joint, the jaws, the box, the CAN frames the emulated
devices received. ``yor sim`` publishes it at 100 Hz (:class:`TruthPublisher`: a ZeroMQ PUB on
127.0.0.1, a random port, one msgpack frame per message) and names its URL in the endpoints file
as ``devices["truth"]`` (kind ``"zmq"``); :func:`truth_url` reads it back,
:class:`TruthSubscriber` receives. Ground truth is never a sensor of the robot: only a measuring
instrument outside it (the runtime never reads it).

Units are SI; poses ``[x, y, z, qw, qx, qy, qz]``; ``t_s`` is ``time.monotonic()`` of the
``yor sim`` process when the snapshot was taken (CLOCK_MONOTONIC: the same clock every process on
the machine reads, so a client can compare it with its own ``time.monotonic()``).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import msgspec
import zmq

from yor_host.core.errors import DeviceError

TRUTH_DEVICE = "truth"
"""The endpoints file's device name of the ground-truth channel."""
RATE_HZ = 100.0


class TruthTimeoutError(DeviceError):
    """No ground truth within the time asked (no `yor sim`, or it stopped publishing)."""


class Truth(msgspec.Struct, kw_only=True):
    """One ground-truth snapshot of `yor sim` (see the module docstring)."""

    t_s: float
    """``time.monotonic()`` of the `yor sim` process at the snapshot [s]."""
    base_pose: list[float]
    """[x_m, y_m, yaw_rad]: the swerve plant's true pose in the world (yaw wrapped to (-pi, pi])."""
    base_twist: list[float]
    """[vx_mps, vy_mps, omega_radps]: the plant's true velocity in the base frame."""
    lift_height_m: float
    """The emulated Pico's lift plant: travel from its bottom end stop [m]."""
    ee_world: dict[str, list[float]]
    """"left"/"right": the EE site in the world, [x, y, z, qw, qx, qy, qz]."""
    ee_lift_top: dict[str, list[float]]
    """"left"/"right": the EE site relative to the ``lift_top`` frame, [x, y, z, qw, qx, qy, qz]."""
    arm_qd_max_radps: dict[str, float]
    """Per arm: the largest |joint velocity| of J1..J6 [rad/s] ("holding": near 0)."""
    gripper_rad: dict[str, float]
    """Per side: the MuJoCo jaw's angle [rad] (0 = closed)."""
    gripper_torque_on: dict[str, bool]
    """Per side: the emulated servo's torque is enabled (in current-based position mode)."""
    box_pos_m: list[float]
    """[x, y, z]: the box's origin in the world."""
    frames_received: dict[str, int]
    """"base"/"arm_left"/"arm_right": CAN frames the emulated devices received since start."""
    lift_pwm_duty: float
    """The emulated Pico's motor duty, signed, in [-1, 1] (0 when its bridge is disabled)."""
    base_drive_speed_mps: float
    """The largest |wheel ground speed| of the four modules [m/s] (nominal wheel radius)."""
    # -- added by the owner (hil_sim.live_world) --
    sim_time_s: float = 0.0
    """The coupled world's simulated time [s] (runs with the wall clock; slips when behind)."""
    box_quat_wxyz: list[float] = msgspec.field(default_factory=lambda: [1.0, 0.0, 0.0, 0.0])
    """The box's orientation in the world."""
    lift_velocity_mps: float = 0.0
    """The lift plant's travel speed [m/s]."""
    overruns: int = 0
    """How often the coupled world fell behind the wall clock and slipped."""


_encoder = msgspec.msgpack.Encoder()
_decoder = msgspec.msgpack.Decoder(Truth)


def encode(truth: Truth) -> bytes:
    return _encoder.encode(truth)


def decode(data: bytes) -> Truth:
    return _decoder.decode(data)


class TruthPublisher:
    """A ZeroMQ PUB on ``host`` (loopback by default), a random port; ``url`` to connect to.
    ``publish`` never blocks (a slow subscriber loses messages, never the simulator's time).
    One thread at a time (ZeroMQ sockets are not thread-safe)."""

    def __init__(self, host: str = "127.0.0.1", context: zmq.Context[Any] | None = None) -> None:
        self._ctx: zmq.Context[Any] = context or zmq.Context.instance()
        self._sock: zmq.Socket[Any] = self._ctx.socket(zmq.PUB)
        self._sock.linger = 0
        self._sock.sndhwm = 10
        port = self._sock.bind_to_random_port(f"tcp://{host}")
        self.url = f"tcp://{host}:{port}"
        self.published = 0

    def publish(self, truth: Truth) -> None:
        try:
            self._sock.send(encode(truth), zmq.NOBLOCK)
            self.published += 1
        except zmq.Again:
            pass

    def close(self) -> None:
        self._sock.close(linger=0)


class TruthSubscriber:
    """Receives `yor sim`'s ground truth from ``url`` (:func:`truth_url`); keeps only the newest
    message (ZeroMQ CONFLATE). ``latest(timeout_s)`` returns the newest message that arrived since
    the previous call (waiting for the next one if none has), or raises
    :class:`TruthTimeoutError`."""

    def __init__(self, url: str, context: zmq.Context[Any] | None = None) -> None:
        self.url = url
        self._ctx: zmq.Context[Any] = context or zmq.Context.instance()
        self._sock: zmq.Socket[Any] = self._ctx.socket(zmq.SUB)
        self._sock.linger = 0
        self._sock.setsockopt(zmq.CONFLATE, 1)
        self._sock.setsockopt(zmq.SUBSCRIBE, b"")
        self._sock.connect(url)
        self.received = 0
        self.decode_errors = 0

    def latest(self, timeout_s: float = 1.0) -> Truth:
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0 or not self._sock.poll(max(1, int(left * 1000))):
                raise TruthTimeoutError(
                    f"no ground truth from `yor sim` at {self.url} within {timeout_s:g} s (is "
                    "`yor sim` running? it publishes at 100 Hz)")
            data = self._sock.recv()
            try:
                truth = decode(data)
            except (msgspec.DecodeError, msgspec.ValidationError):
                self.decode_errors += 1
                continue
            self.received += 1
            return truth

    def close(self) -> None:
        self._sock.close(linger=0)

    def __enter__(self) -> TruthSubscriber:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def truth_url(path: Path | None = None) -> str:
    """The ground truth's URL from the running `yor sim`'s endpoints file
    (:func:`yor_host.runtime.endpoints.read_sim_devices`); SimNotRunningError when none runs,
    ConfigError when that simulator publishes no ground truth."""
    from yor_host.core.errors import ConfigError
    from yor_host.runtime.endpoints import read_sim_devices, sim_endpoints_path

    devices = read_sim_devices(path)
    entry = devices.get(TRUTH_DEVICE)
    url = entry.get("endpoint") if isinstance(entry, dict) else None
    if not isinstance(url, str) or not url:
        raise ConfigError([("sim_endpoints", f"{path or sim_endpoints_path()}: the running "
                            f"`yor sim` publishes no ground truth (no devices.{TRUTH_DEVICE})")])
    return url


__all__ = [
    "RATE_HZ", "TRUTH_DEVICE", "Truth", "TruthPublisher", "TruthSubscriber", "TruthTimeoutError",
    "decode", "encode", "truth_url",
]
