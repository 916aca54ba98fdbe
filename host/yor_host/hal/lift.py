"""Lift driver: the Pico firmware's serial protocol; handshake, parameters, feedback age, reconnect.

The driver is a step function with explicit time: ``service(now_s)`` reads what arrived, runs the
handshake, keeps the link alive and reopens the port after an unplug; commands only queue
frames.
It never sleeps and never blocks (the port is opened with zero read timeout and a bounded write
timeout). ``LiftClient`` adds the blocking waits a CLI needs, on a ``Clock`` that is either real
time or the lock-step simulator. The wire layouts are the firmware's own (``yor_lift_fw.protocol``).
"""

from __future__ import annotations

import errno
import logging
import math
import os
import stat
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from yor_lift_fw import app as fwapp
from yor_lift_fw import control as fwcontrol
from yor_lift_fw import params as fwparams
from yor_lift_fw import protocol

from yor_host.config import LiftConfig
from yor_host.core.clock import Clock
from yor_host.core.errors import DeviceError

log = logging.getLogger(__name__)

RECONNECT_INTERVAL_S = 0.5
HELLO_RESEND_S = 0.25
DUTY_FULL = fwcontrol.DUTY_FULL


class LiftError(DeviceError):
    """A lift command could not be carried out; the message says why and what to do."""


class Transport(Protocol):
    """A byte pipe to the Pico: non-blocking read, bounded write."""

    def read(self) -> bytes: ...

    def write(self, data: bytes) -> None: ...

    def close(self) -> None: ...


PORT_FIX = ("set lift.port in robot.toml (or --port) to the Pico's device, e.g. /dev/ttyACM0 "
            "(ls /dev/ttyACM*)")


def not_a_serial_port(path: str) -> str:
    """What ``path`` is when the file alone shows it cannot be the Pico's port, without opening
    it: "a directory", "a regular file", "a character device of class mem" (/dev/null: Linux
    files it under another class than tty, in /sys/dev/char). "" when it may be one or does not
    exist (opening it says so)."""
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return ""
    if stat.S_ISDIR(st.st_mode):
        return "a directory"
    if stat.S_ISREG(st.st_mode):
        return "a regular file"
    if not stat.S_ISCHR(st.st_mode):
        return "not a character device"
    link = f"/sys/dev/char/{os.major(st.st_rdev)}:{os.minor(st.st_rdev)}/subsystem"
    cls = os.path.basename(os.path.realpath(link)) if os.path.exists(link) else ""
    return f"a character device of class {cls}" if cls and cls != "tty" else ""


class SerialTransport:
    """The Pico's USB CDC port (or the simulator's pty) through pyserial."""

    def __init__(self, path: str, write_timeout_s: float = 0.5) -> None:
        import serial  # pyserial; imported here so the protocol code has no hard dependency

        self.path = path
        self._serial_error = serial.SerialException
        kind = not_a_serial_port(path)
        if kind:
            raise LiftError(f"lift port {path} is {kind}, not a serial port: {PORT_FIX}")
        try:
            self._port = serial.Serial(path, baudrate=115200, timeout=0,
                                       write_timeout=write_timeout_s, exclusive=True)
        except (OSError, serial.SerialException) as e:
            if os.strerror(errno.ENOTTY) in str(e):  # opened, but it has no serial settings
                raise LiftError(f"lift port {path} is not a terminal, not a serial port ({e}): "
                                f"{PORT_FIX}") from e
            raise LiftError(f"cannot open lift port {path}: {e}") from e

    def read(self) -> bytes:
        try:
            waiting = self._port.in_waiting
            return bytes(self._port.read(waiting or 1))
        except (OSError, self._serial_error) as e:
            raise LiftError(f"lift port {self.path} failed: {e}") from e

    def write(self, data: bytes) -> None:
        try:
            self._port.write(data)
        except (OSError, self._serial_error) as e:
            raise LiftError(f"lift port {self.path} failed: {e}") from e

    def close(self) -> None:
        try:
            self._port.close()
        except (OSError, self._serial_error):
            pass


# The robot.toml key ([lift]) behind each firmware parameter, for refusals that name both.
CONFIG_KEYS = {
    "counts_per_m": "encoder_counts_per_mm", "travel_um": "shoulder_height_min_m/max_m",
    "soft_min_um": "operating_height_min_m", "soft_max_um": "operating_height_max_m",
    "v_max_um_s": "speed_max_mm_s", "v_cruise_um_s": "cruise_speed_mm_s",
    "a_max_um_s2": "accel_mm_s2", "v_home_um_s": "homing_speed_mm_s", "max_lag_um": "max_lag_mm",
    "pos_tol_um": "position_tolerance_mm", "kp_pos_per_s": "kp_pos_per_s",
    "kff_vel": "kff_vel_duty_per_mm_s", "kp_vel": "kp_vel_duty_per_mm_s",
    "ki_vel": "ki_vel_duty_per_mm", "i_max": "integral_max_duty", "stall_duty": "stall_duty_min",
    "stall_ms": "stall_time_ms", "link_timeout_ms": "link_timeout_ms",
    "vel_timeout_ms": "velocity_timeout_ms", "telem_ms": "telemetry_period_ms",
}


def refusal_text(field: int, kind: int, limit: float, value: float | None = None) -> str:
    """A parameter refusal (the firmware's REFUSAL frame, or the same check on the host) naming
    the firmware field, its robot.toml key, the bound and the limit."""
    name = fwparams.NAMES[field] if field < len(fwparams.NAMES) else f"field {field}"
    key = CONFIG_KEYS.get(name, name)
    bound = (fwparams.BOUND_NAMES[kind] if kind < len(fwparams.BOUND_NAMES)
             else f"bound kind {kind}")
    shown = f" = {value:g}" if value is not None else ""
    return (f"lift parameter {name}{shown} (lift.{key} in robot.toml) is {bound} {limit:g}: "
            "the firmware's bounds are ceilings, robot.toml may only be tighter")


def firmware_params(cfg: LiftConfig) -> dict[str, float | int]:
    """The firmware's parameter set from robot.toml's [lift] table (SI to the firmware's units)."""
    um = 1e6
    p: dict[str, float | int] = {
        "counts_per_m": round(cfg.encoder_counts_per_m),
        "travel_um": round(cfg.travel_m * um),
        "soft_min_um": round(cfg.operating_travel_min_m * um),
        "soft_max_um": round(cfg.operating_travel_max_m * um),
        "v_max_um_s": round(cfg.speed_max_mps * um),
        "v_cruise_um_s": round(cfg.cruise_speed_mps * um),
        "a_max_um_s2": round(cfg.accel_mps2 * um),
        "v_home_um_s": round(cfg.homing_speed_mps * um),
        "max_lag_um": round(cfg.max_lag_mm * 1000),
        "pos_tol_um": round(cfg.position_tolerance_m * um),
        "kp_pos_per_s": cfg.kp_pos_per_s,
        "kff_vel": cfg.kff_vel_duty_per_mm_s,
        "kp_vel": cfg.kp_vel_duty_per_mm_s,
        "ki_vel": cfg.ki_vel_duty_per_mm,
        "i_max": cfg.integral_max_duty,
        "stall_duty": cfg.stall_duty_min,
        "stall_ms": cfg.stall_time_ms,
        "link_timeout_ms": cfg.link_timeout_ms,
        "vel_timeout_ms": cfg.velocity_timeout_ms,
        "telem_ms": cfg.telemetry_period_ms,
    }
    # Round floats through the wire format so the hash we expect is the one the Pico computes.
    packed = fwparams.unpack(fwparams.pack(p))
    bad = fwparams.validate(packed)
    if bad is not None:
        value = packed[fwparams.NAMES[bad[0]]]
        raise LiftError("lift parameters rejected before sending: "
                        + refusal_text(bad[0], bad[2], bad[3], value))
    return dict(packed)


@dataclass(frozen=True)
class LiftTelemetry:
    """One STATUS frame in SI units, stamped with the host time it arrived (``stamp_s``)."""

    stamp_s: float
    state: str
    homed: bool
    estop_input: bool
    link_ok: bool
    params_set: bool
    at_target: bool
    faults: tuple[str, ...]
    travel_m: float
    height_m: float
    velocity_mps: float
    target_height_m: float
    duty: float
    param_hash: int
    boot_id: int
    uptime_s: float
    rx_bad_frames: int
    # Homed on evidence of the whole operating range (a bottom switch, or one ascent to the soft
    # maximum since homing); until then the firmware enters unexplored travel at homing speed.
    travel_verified: bool = False
    bottom_switch: bool = False  # a bottom limit switch is fitted and reads closed


def fault_names(bits: int) -> tuple[str, ...]:
    return tuple(name for bit, name in fwcontrol.FAULT_NAMES if bits & bit)


@dataclass
class _Session:
    hello_seq: int = -1
    hello_sent_s: float = -math.inf
    hello_first_s: float = -math.inf
    params_seq: int = -1
    params_sent_s: float = -math.inf
    ready: bool = False


@dataclass
class DriverEvents:
    """Counters a supervisor or doctor reads: what happened to the link."""

    reconnects: int = 0
    board_restarts: int = 0
    transport_errors: int = 0
    refused: int = 0
    log: list[str] = field(default_factory=list)


class LiftDriver:
    """The lift over one serial port, named in configuration (``lift.port``)."""

    def __init__(self, cfg: LiftConfig,
                 open_transport: Callable[[], Transport] | None = None) -> None:
        self.cfg = cfg
        self._open = open_transport or (lambda: SerialTransport(cfg.port, cfg.serial_timeout_s))
        self._transport: Transport | None = None
        self._next_open_s = -math.inf
        self._reader = protocol.FrameReader()
        self._seq = 0
        self._session = _Session()
        self._last_tx_s = -math.inf
        self.expected_params = firmware_params(cfg)
        self.expected_hash = fwparams.param_hash(self.expected_params)
        self.telemetry: LiftTelemetry | None = None
        self.now_s = -math.inf  # the newest service() time
        self.firmware_version = ""
        self.implementation = ""
        self.boot_id: int | None = None
        self.last_error = ""
        self.acks: dict[int, tuple[int, int, int]] = {}  # seq -> (type, result, detail)
        self.refusals: dict[int, str] = {}  # seq -> the firmware's REFUSAL, as text
        self.events = DriverEvents()
        self._keepalive_s = cfg.link_timeout_s / 3.0

    # -- state ---------------------------------------------------------------------------------
    @property
    def port_open(self) -> bool:
        return self._transport is not None

    @property
    def ready(self) -> bool:
        """Handshake done and the configured parameter set active on the board."""
        return self._session.ready

    @property
    def rx_bad_frames(self) -> int:
        """Frames this host rejected (corrupt, truncated, garbage) since the port was opened."""
        return int(self._reader.bad)

    def telemetry_age_s(self, now_s: float) -> float:
        return math.inf if self.telemetry is None else now_s - self.telemetry.stamp_s

    def is_stale(self, now_s: float) -> bool:
        return self.telemetry_age_s(now_s) > self.cfg.telemetry_timeout_s

    def _note(self, text: str) -> None:
        log.info("lift: %s", text)
        self.events.log.append(text)
        del self.events.log[:-50]

    # -- link ----------------------------------------------------------------------------------
    def service(self, now_s: float) -> None:
        """Read, parse, handshake, keep alive, reconnect. Call every control period."""
        self.now_s = now_s
        if self._transport is None:
            if now_s < self._next_open_s:
                return
            self._next_open_s = now_s + RECONNECT_INTERVAL_S
            try:
                self._transport = self._open()
            except LiftError as e:
                self.last_error = str(e)
                return
            self.events.reconnects += 1
            self._reader = protocol.FrameReader()
            self._session = _Session()
            self._note("port opened")
        try:
            data = self._transport.read()
            while data:
                for msg_type, seq, payload in self._reader.feed(data):
                    self._handle(msg_type, seq, payload, now_s)
                data = self._transport.read()
            self._handshake(now_s)
            if self._session.ready and now_s - self._last_tx_s >= self._keepalive_s:
                self._send(protocol.STATUS_REQ, b"", now_s)
        except LiftError as e:
            self._drop(str(e))

    def _drop(self, why: str) -> None:
        self.last_error = why
        self.events.transport_errors += 1
        self._note(f"link dropped: {why}")
        if self._transport is not None:
            self._transport.close()
        self._transport = None
        self._session = _Session()
        self.telemetry = None

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
        self._transport = None
        self._session = _Session()

    def _send(self, msg_type: int, payload: bytes, now_s: float) -> int:
        if self._transport is None:
            raise LiftError(f"lift port {self.cfg.port} is not open: {self.last_error}")
        self._seq = (self._seq + 1) & 0xFFFF
        self._transport.write(protocol.encode_frame(msg_type, self._seq, payload))
        self._last_tx_s = now_s
        return self._seq

    def _handshake(self, now_s: float) -> None:
        s = self._session
        if s.ready:
            return
        if s.params_seq >= 0:
            if now_s - s.params_sent_s < 2 * HELLO_RESEND_S:
                return
            # The PARAMS frame or its ACK was lost (it is the longest frame: noise hits it
            # first): start the handshake again rather than wait forever.
            self._note("no acknowledgement of the parameter set: handshaking again")
            first = s.hello_first_s
            self._session = s = _Session(hello_first_s=first)
        if s.hello_first_s == -math.inf:
            s.hello_first_s = now_s
        if now_s - s.hello_sent_s >= HELLO_RESEND_S:
            s.hello_seq = self._send(protocol.HELLO, struct.pack(protocol.HELLO_FMT, 0), now_s)
            s.hello_sent_s = now_s
            if now_s - s.hello_first_s > self.cfg.handshake_timeout_s:
                self.last_error = (f"no handshake reply from {self.cfg.port} within "
                                   f"{self.cfg.handshake_timeout_s} s: is the YOR lift firmware "
                                   "running? (yor firmware flash lift)")

    def _handle(self, msg_type: int, seq: int, payload: bytes, now_s: float) -> None:
        if msg_type == protocol.HELLO_REPLY:
            proto, boot_id, _hash, fw, impl = protocol.unpack_hello_reply(payload)
            if proto != protocol.VERSION:
                self.last_error = (f"lift firmware speaks protocol {proto}, this host speaks "
                                   f"{protocol.VERSION}: reflash (yor firmware flash lift)")
                return
            self._saw_boot(boot_id)
            self.firmware_version, self.implementation = fw, impl
            if self._session.params_seq < 0 and not self._session.ready:
                self._session.params_seq = self._send(
                    protocol.PARAMS, fwparams.pack(self.expected_params), now_s)
                self._session.params_sent_s = now_s
        elif msg_type == protocol.ACK:
            acked_type, acked_seq, result, detail = protocol.unpack_ack(payload)
            self.acks[acked_seq] = (acked_type, result, detail)
            if len(self.acks) > 256:
                del self.acks[min(self.acks)]
            if acked_type == protocol.PARAMS and acked_seq == self._session.params_seq:
                if result == protocol.OK:
                    self._session.ready = True
                    self.last_error = ""
                    self._note(f"session up: firmware {self.firmware_version} "
                               f"({self.implementation}), parameters {self.expected_hash:08x}")
                elif acked_seq in self.refusals:
                    self.last_error = f"lift firmware refused: {self.refusals[acked_seq]}"
                elif result == protocol.BAD_PARAM:
                    name = (fwparams.NAMES[detail] if detail < len(fwparams.NAMES)
                            else "parameter block")
                    self.last_error = (f"lift firmware rejected parameter {name}: check "
                                       "[lift] in robot.toml")
                else:  # not the values: the board's state or the link (sent again shortly)
                    self.last_error = ("lift firmware did not take the parameter set: "
                                       f"{result_text(result)}; handshaking again")
            elif result == protocol.NO_LINK and self._session.ready:
                # The board dropped the link (our silence, or its reset): handshake again.
                self._note("board reports no session: handshaking again")
                self._session = _Session()
            if result != protocol.OK:
                self.events.refused += 1
        elif msg_type == protocol.STATUS:
            self._status(payload, now_s)
        elif msg_type == protocol.REFUSAL:
            _t, r_seq, r_field, r_kind, r_limit = protocol.unpack_refusal(payload)
            value = None
            if r_field < len(fwparams.NAMES):
                value = self.expected_params.get(fwparams.NAMES[r_field])
            self.refusals[r_seq] = refusal_text(r_field, r_kind, r_limit, value)
            if len(self.refusals) > 16:
                del self.refusals[min(self.refusals)]

    def _saw_boot(self, boot_id: int) -> None:
        if self.boot_id is not None and boot_id != self.boot_id:
            self.events.board_restarts += 1
            self._note("board restarted: cached state forgotten")
            self.telemetry = None
            self.acks.clear()
            self._session = _Session()
        self.boot_id = boot_id

    def _status(self, payload: bytes, now_s: float) -> None:
        (state, flags, faults, travel_um, vel_um_s, target_um, duty, phash, boot_id, up_ms,
         bad, _last_seq) = protocol.unpack_status(payload)
        self._saw_boot(boot_id)
        travel = travel_um / 1e6
        self.telemetry = LiftTelemetry(
            stamp_s=now_s,
            state=fwcontrol.STATE_NAMES[state] if state < len(fwcontrol.STATE_NAMES) else "?",
            homed=bool(flags & fwapp.FLAG_HOMED), estop_input=bool(flags & fwapp.FLAG_ESTOP_IN),
            link_ok=bool(flags & fwapp.FLAG_LINK_OK),
            params_set=bool(flags & fwapp.FLAG_PARAMS_SET),
            at_target=bool(flags & fwapp.FLAG_AT_TARGET),
            faults=fault_names(faults), travel_m=travel,
            height_m=self.cfg.travel_to_height_m(travel), velocity_mps=vel_um_s / 1e6,
            target_height_m=self.cfg.travel_to_height_m(target_um / 1e6),
            duty=duty / DUTY_FULL, param_hash=phash, boot_id=boot_id, uptime_s=up_ms / 1000.0,
            rx_bad_frames=bad, travel_verified=bool(flags & fwapp.FLAG_TRAVEL_VERIFIED),
            bottom_switch=bool(flags & fwapp.FLAG_BOTTOM_SWITCH))
        if self._session.ready and not flags & fwapp.FLAG_LINK_OK:
            self._note("board reports its link down (host silence or reset): handshaking again")
            self._session = _Session()
        elif self._session.ready and phash != self.expected_hash:
            self._note(f"parameter hash {phash:08x} != expected {self.expected_hash:08x}: "
                       "resending")
            self._session = _Session()

    # -- commands (queue a frame, return its sequence number) ----------------------------------
    def _command(self, msg_type: int, payload: bytes, now_s: float) -> int:
        if not self._session.ready:
            raise LiftError(f"lift not connected: {self.last_error or 'handshake pending'}")
        return self._send(msg_type, payload, now_s)

    def home(self, now_s: float) -> int:
        return self._command(protocol.HOME, b"", now_s)

    def move_to_travel(self, travel_m: float, now_s: float) -> int:
        um = round(travel_m * 1e6)
        return self._command(protocol.MOVE, struct.pack(protocol.MOVE_FMT, um), now_s)

    def set_velocity(self, velocity_mps: float, now_s: float) -> int:
        um_s = round(velocity_mps * 1e6)
        return self._command(protocol.VELOCITY, struct.pack(protocol.VELOCITY_FMT, um_s), now_s)

    def stop(self, now_s: float) -> int | None:
        """Stop is sent whenever the port is open, session or not."""
        if self._transport is None:
            return None
        try:
            return self._send(protocol.STOP, b"", now_s)
        except LiftError as e:
            self._drop(str(e))
            return None

    def clear(self, now_s: float) -> int:
        return self._command(protocol.CLEAR, b"", now_s)

    def request_maintenance(self, now_s: float) -> int:
        return self._send(protocol.MAINT, struct.pack(protocol.MAINT_FMT, protocol.MAINT_MAGIC),
                          now_s)


def result_text(result: int, detail: int = 0) -> str:
    return str(protocol.RESULT_NAMES.get(result, f"result {result}"))


class LiftClient:
    """Blocking helpers over a LiftDriver: connect, command-and-wait-for-ack, wait for a state."""

    def __init__(self, driver: LiftDriver, clock: Clock, period_s: float = 0.005) -> None:
        self.driver = driver
        self.clock = clock
        self.period_s = period_s

    def spin(self, duration_s: float) -> None:
        end = self.clock.now() + duration_s
        while self.clock.now() < end:
            self.driver.service(self.clock.now())
            self.clock.sleep(self.period_s)

    def wait_until(self, pred: Callable[[], bool], timeout_s: float, what: str) -> None:
        end = self.clock.now() + timeout_s
        while not pred():
            if self.clock.now() >= end:
                detail = f" ({self.driver.last_error})" if self.driver.last_error else ""
                raise LiftError(f"timed out after {timeout_s:.1f} s waiting for {what}{detail}")
            self.driver.service(self.clock.now())
            self.clock.sleep(self.period_s)

    def connect(self, timeout_s: float | None = None) -> None:
        t = timeout_s if timeout_s is not None else self.driver.cfg.handshake_timeout_s + 1.0
        drv = self.driver
        self.wait_until(lambda: drv.ready, t, "the lift handshake")
        self.wait_until(lambda: drv.telemetry is not None and drv.telemetry.params_set
                        and drv.telemetry.param_hash == drv.expected_hash, t,
                        "telemetry confirming the parameter set")

    def command(self, send: Callable[[float], int | None], timeout_s: float = 1.0) -> None:
        seq = send(self.clock.now())
        if seq is None:
            raise LiftError("lift port is not open")
        self.wait_until(lambda: seq in self.driver.acks, timeout_s, "the lift's acknowledgement")
        _type, result, detail = self.driver.acks.pop(seq)
        if result != protocol.OK:
            raise LiftError(f"lift refused the command: {result_text(result, detail)}")
