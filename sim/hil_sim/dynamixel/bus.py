"""Emulated Dynamixel servos on one emulated U2D2: a pseudo-terminal served by a thread.

``EmulatedDynamixelBus`` opens a pty (raw) and serves it from a background thread: the host opens
``.port`` exactly like ``/dev/ttyUSB0`` (a U2D2), with the official SDK or anything else. Each
emulated ID is an :class:`hil_sim.dynamixel.servo.EmulatedServo`.

Instructions: ping (model number, firmware version), read, write, reg write, action, reboot, sync
read/write, bulk read/write; others get an instruction error. Packets the parser drops (bad CRC,
cut short) get no reply, as on a real bus. The reply to ``action`` is not sent (the SDK never
reads it; a late one would be taken for the next transaction's reply), nor is the return delay
time modelled.

Each servo's Bus Watchdog (:meth:`EmulatedServo.check_watchdog`) is fed by the instruction packets
addressed to it (its ID, or broadcast naming it or all); whether a real servo also counts packets
for other IDs the e-Manual does not say, so the emulator takes the stricter reading.
"""

from __future__ import annotations

import errno
import math
import os
import select
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from types import TracebackType
from typing import Self

import yor_host.hal.gripper as g
from hil_sim.dynamixel.protocol import (
    BROADCAST_ID,
    ERR_DATA_LENGTH,
    ERR_INSTRUCTION,
    INST_ACTION,
    INST_BULK_READ,
    INST_BULK_WRITE,
    INST_PING,
    INST_READ,
    INST_REBOOT,
    INST_REG_WRITE,
    INST_SYNC_READ,
    INST_SYNC_WRITE,
    INST_WRITE,
    Packet,
    PacketParser,
    encode_status,
)
from hil_sim.dynamixel.servo import EmulatedServo, JawModel
from hil_sim.pty_port import close_fds, open_raw_pty


@dataclass
class BusStats:
    instructions: dict[int, int] = field(default_factory=dict)
    replies: int = 0
    ignored_while_booting: int = 0
    dropped_replies: int = 0
    """Replies the host did not read fast enough (pty buffer full)."""
    corrupted_replies: int = 0
    bytes_in: int = 0
    """Bytes the host sent (instruction packets, as they arrived)."""
    bytes_out: int = 0
    """Bytes of the status packets sent back."""


def _u16(b: bytes, i: int) -> int:
    return b[i] | (b[i + 1] << 8)


# The most physics one wake steps (a thread stalled longer loses the rest: the jaw does not
# teleport); the longest poll_s.
MAX_STEP_S = 0.25


class EmulatedDynamixelBus:
    """Servos on one emulated U2D2: ``EmulatedDynamixelBus({1: "XM430-W350"}).start().port``.

    ``servos`` maps an ID to a model name, a ``DynamixelModel`` or an ``EmulatedServo``.
    ``boot_time_s`` is how long a servo stays silent after a reboot. ``tick_s`` is the physics
    step; ``poll_s`` the thread's longest wait for a packet (on the wall clock): a packet wakes
    it at once, and every wake steps the physics in ``tick_s`` steps up to now, so a quiet bus
    costs one wake per ``poll_s`` and the Bus Watchdog is looked at at least that often
    (default: ``tick_s``). ``clock``: the servos' time
    base (physics, Realtime Tick, Bus Watchdog, boot time), default the wall clock; a lock-step
    simulation passes its own, so a host that falls behind the wall clock is not "silent".
    """

    def __init__(self, servos: Mapping[int, str | g.DynamixelModel | EmulatedServo],
                 *, boot_time_s: float = 0.1, tick_s: float = 0.001,
                 poll_s: float | None = None, jaw: JawModel | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.servos: dict[int, EmulatedServo] = {}
        for dxl_id, spec in servos.items():
            if isinstance(spec, EmulatedServo):
                servo = spec
            else:
                model = g.MODEL_BY_NAME[spec] if isinstance(spec, str) else spec
                servo = EmulatedServo(dxl_id, model,
                                      JawModel(**vars(jaw)) if jaw is not None else None)
            servo.set_clock(clock)
            self.servos[dxl_id] = servo
        self.clock = clock
        self.boot_time_s = boot_time_s
        self.tick_s = tick_s
        self.poll_s = tick_s if poll_s is None else poll_s
        if not 0.0 < self.poll_s <= MAX_STEP_S:
            raise ValueError(f"poll_s = {self.poll_s} s must be in (0, {MAX_STEP_S}] s: a longer "
                             "wait would lose physics time (one wake steps at most that much)")
        self.parser = PacketParser()
        self.stats = BusStats()
        self.lock = threading.RLock()
        self._corrupt_next = 0
        self._misplaced_next = 0
        self._master: int | None = None
        self._slave: int | None = None
        self._port: str | None = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self._last_step_s = clock()

    # -- lifecycle --------------------------------------------------------------------------
    @property
    def port(self) -> str:
        if self._port is None:
            raise RuntimeError("the emulated Dynamixel bus is not started")
        return self._port

    def start(self) -> Self:
        if self._master is not None:
            raise RuntimeError("the emulated Dynamixel bus is already started")
        master, slave, self._port = open_raw_pty()
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self._stopping.clear()
        self._last_step_s = self.clock()
        self._thread = threading.Thread(target=self._run, name="emulated-dynamixel",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        close_fds(self._master, self._slave)
        self._master = self._slave = None

    def __enter__(self) -> Self:
        return self.start() if self._master is None else self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    # -- scenario hooks ---------------------------------------------------------------------
    def servo(self, dxl_id: int) -> EmulatedServo:
        return self.servos[dxl_id]

    def place_object(self, dxl_id: int, angle_rad: float) -> None:
        with self.lock:
            self.servos[dxl_id].place_object(angle_rad)

    def remove_object(self, dxl_id: int) -> None:
        with self.lock:
            self.servos[dxl_id].remove_object()

    def inject_hardware_error(self, dxl_id: int, bits: int) -> None:
        with self.lock:
            self.servos[dxl_id].inject_hardware_error(bits)

    def misplaced_replies(self, count: int) -> None:
        """Answer the next ``count`` requests with a valid status of the wrong length (one data
        byte more): what a host sees when a late reply to an earlier, longer request arrives in
        place of the one it waits for."""
        with self.lock:
            self._misplaced_next = count

    def corrupt_replies(self, count: int) -> None:
        """Send the next ``count`` status packets with a wrong CRC (noise on the bus)."""
        with self.lock:
            self._corrupt_next = count

    def advance(self, now_s: float | None = None, *, idle_until_s: float | None = None) -> None:
        """Step the physics up to ``now_s`` (the thread does this; tests may too) and check the
        Bus Watchdogs as of ``idle_until_s`` (default ``now_s``): the last time the bus was seen
        without a pending packet."""
        now = self.clock() if now_s is None else now_s
        with self.lock:
            elapsed = now - self._last_step_s
            if elapsed <= 0:
                return
            self._last_step_s = now
            elapsed = min(elapsed, MAX_STEP_S)  # a stalled thread does not teleport the jaw
            steps = max(1, math.ceil(elapsed / self.tick_s))
            dt = elapsed / steps
            for servo in self.servos.values():
                for _ in range(steps):
                    servo.step(dt)
                servo.check_watchdog(now if idle_until_s is None else idle_until_s)
                if servo.booting_until_s != -math.inf and now >= servo.booting_until_s:
                    servo.booting_until_s = -math.inf
                    servo._boot()

    # -- the thread -------------------------------------------------------------------------
    def _run(self) -> None:
        master = self._master
        assert master is not None
        looked = self.clock()
        while not self._stopping.is_set():
            try:
                ready, _, _ = select.select([master], [], [], self.poll_s)
            except (OSError, ValueError):
                return
            now = self.clock()
            data = b""
            if ready:
                try:
                    data = os.read(master, 4096)
                except BlockingIOError:
                    data = b""
                except OSError as e:
                    if e.errno == errno.EIO:  # no slave open right now (the host is gone)
                        # The servos run on without a host: their physics and Bus Watchdogs
                        # too (a killed host's jaw stops within the watchdog, not at its goal).
                        self.advance(now)
                        looked = now
                        time.sleep(self.tick_s)
                        continue
                    return
            # Bytes found now arrived after the last look (``looked``), perhaps long ago if this
            # thread was not scheduled: the watchdogs are checked as of that look, so a host
            # that did send in time is never taken for a silent one.
            self.advance(now, idle_until_s=looked if data else now)
            looked = now
            with self.lock:
                self.stats.bytes_in += len(data)
                packets = self.parser.feed(data, time.monotonic())  # bytes on the wall clock
                replies: list[bytes] = []
                for packet in packets:
                    replies += self.handle(packet, now)
            for reply in replies:
                self._send(reply)

    def _send(self, reply: bytes) -> None:
        if self._master is None:
            return
        with self.lock:
            if self._misplaced_next > 0 and len(reply) >= 11:
                self._misplaced_next -= 1
                reply = encode_status(reply[4], reply[8], bytes(reply[9:-2]) + b"\x00")
            if self._corrupt_next > 0:
                self._corrupt_next -= 1
                self.stats.corrupted_replies += 1
                reply = reply[:-1] + bytes([reply[-1] ^ 0xFF])
        # Counted before the write: the host may read the reply and look at the counters before
        # this thread runs again (a count after the write raced a test's snapshot on a loaded
        # machine); a reply that could not be written is taken back out.
        self.stats.replies += 1
        self.stats.bytes_out += len(reply)
        try:
            os.write(self._master, reply)
        except (BlockingIOError, OSError):
            self.stats.replies -= 1
            self.stats.bytes_out -= len(reply)
            self.stats.dropped_replies += 1

    # -- instructions -----------------------------------------------------------------------
    def _live(self, dxl_id: int, now_s: float) -> EmulatedServo | None:
        servo = self.servos.get(dxl_id)
        if servo is None or not servo.responsive:
            return None
        if now_s < servo.booting_until_s:
            self.stats.ignored_while_booting += 1
            return None
        return servo

    def _status(self, servo: EmulatedServo, error: int, data: bytes = b"",
                *, level: int = 2, srl: int | None = None) -> list[bytes]:
        """A status packet if the status return level (``srl``, default the servo's present
        one) allows it: 0 ping only, 1 ping and reads, 2 all."""
        if (servo.table[g.ADDR_STATUS_RETURN_LEVEL] if srl is None else srl) < level:
            return []
        return [encode_status(servo.dxl_id, servo.status_error(error), data)]

    def handle(self, p: Packet, now_s: float) -> list[bytes]:
        """Carry out one instruction packet; the status packets to send, in order."""
        self.stats.instructions[p.instruction] = self.stats.instructions.get(p.instruction, 0) + 1
        inst, params = p.instruction, p.params
        if p.dxl_id == BROADCAST_ID:
            return self._broadcast(inst, params, now_s)
        servo = self._live(p.dxl_id, now_s)
        if servo is None:
            return []
        servo.note_instruction(now_s)
        if inst == INST_PING:
            return [encode_status(servo.dxl_id, servo.status_error(),
                                  bytes([servo.model.number & 0xFF, servo.model.number >> 8,
                                         servo.table[g.ADDR_FIRMWARE_VERSION]]))]
        if inst == INST_READ:
            if len(params) != 4:
                return self._status(servo, ERR_DATA_LENGTH, level=1)
            err, data = servo.read(_u16(params, 0), _u16(params, 2), now_s)
            return self._status(servo, err, data, level=1)
        if inst in (INST_WRITE, INST_REG_WRITE):
            if len(params) < 3:
                return self._status(servo, ERR_DATA_LENGTH)
            address, data = _u16(params, 0), bytes(params[2:])
            if inst == INST_WRITE:
                srl = servo.table[g.ADDR_STATUS_RETURN_LEVEL]  # the level before this write
                err = servo.write(address, data, now_s)
                replies = self._status(servo, err, srl=srl)
                if not err and address <= g.ADDR_ID < address + len(data):
                    self._rekey(servo)
                return replies
            err = servo.check_write(address, data)
            if not err:
                servo.registered = (address, data)
                servo.table[g.ADDR_REGISTERED_INSTRUCTION] = 1
            return self._status(servo, err)
        if inst == INST_ACTION:
            self._action(servo, now_s)
            return []  # see the module docstring
        if inst == INST_REBOOT:
            replies = self._status(servo, 0)
            self._reboot(servo, now_s)
            return replies
        return self._status(servo, ERR_INSTRUCTION)

    def _rekey(self, servo: EmulatedServo) -> None:
        for key, value in list(self.servos.items()):
            if value is servo and key != servo.dxl_id:
                del self.servos[key]
                self.servos[servo.dxl_id] = servo

    def _reboot(self, servo: EmulatedServo, now_s: float) -> None:
        servo.reboots += 1
        servo.booting_until_s = now_s + self.boot_time_s
        servo.table[g.ADDR_TORQUE_ENABLE] = 0

    def _action(self, servo: EmulatedServo, now_s: float) -> None:
        if servo.registered is None:
            return
        address, data = servo.registered
        servo.registered = None
        servo.table[g.ADDR_REGISTERED_INSTRUCTION] = 0
        servo.write(address, data, now_s)

    def _note_broadcast(self, inst: int, params: bytes, now_s: float) -> None:
        """Feed the Bus Watchdog of every servo a broadcast instruction names."""
        ids: set[int]
        if inst in (INST_SYNC_READ, INST_SYNC_WRITE):
            if len(params) < 4:
                return
            body = params[4:]
            chunk = 1 if inst == INST_SYNC_READ else 1 + _u16(params, 2)
            ids = {body[k] for k in range(0, len(body), chunk)}
        elif inst == INST_BULK_READ:
            ids = {params[k] for k in range(0, len(params) - 4, 5)}
        elif inst == INST_BULK_WRITE:
            ids = set()
            k = 0
            while k + 5 <= len(params):
                ids.add(params[k])
                k += 5 + _u16(params, k + 3)
        else:
            ids = set(self.servos)
        for dxl_id in ids:
            servo = self.servos.get(dxl_id)
            if servo is not None and servo.responsive and now_s >= servo.booting_until_s:
                servo.note_instruction(now_s)

    def _in_id_order(self, now_s: float) -> Iterable[EmulatedServo]:
        for dxl_id in sorted(self.servos):
            servo = self._live(dxl_id, now_s)
            if servo is not None:
                yield servo

    def _broadcast(self, inst: int, params: bytes, now_s: float) -> list[bytes]:
        self._note_broadcast(inst, params, now_s)
        replies: list[bytes] = []
        servo: EmulatedServo | None
        if inst == INST_PING:
            for servo in self._in_id_order(now_s):
                replies.append(encode_status(
                    servo.dxl_id, servo.status_error(),
                    bytes([servo.model.number & 0xFF, servo.model.number >> 8,
                           servo.table[g.ADDR_FIRMWARE_VERSION]])))
        elif inst in (INST_WRITE, INST_REG_WRITE) and len(params) >= 3:
            address, data = _u16(params, 0), bytes(params[2:])
            for servo in self._in_id_order(now_s):
                if inst == INST_WRITE:
                    servo.write(address, data, now_s)
                elif not servo.check_write(address, data):
                    servo.registered = (address, data)
                    servo.table[g.ADDR_REGISTERED_INSTRUCTION] = 1
        elif inst == INST_ACTION:
            for servo in self._in_id_order(now_s):
                self._action(servo, now_s)
        elif inst == INST_REBOOT:
            for servo in self._in_id_order(now_s):
                self._reboot(servo, now_s)
        elif inst == INST_SYNC_READ and len(params) >= 4:
            address, length = _u16(params, 0), _u16(params, 2)
            for dxl_id in params[4:]:
                servo = self._live(dxl_id, now_s)
                if servo is not None:
                    err, data = servo.read(address, length, now_s)
                    replies += self._status(servo, err, data, level=1)
        elif inst == INST_SYNC_WRITE and len(params) >= 4:
            address, length = _u16(params, 0), _u16(params, 2)
            chunk = 1 + length
            body = params[4:]
            if length and len(body) % chunk == 0:
                for k in range(0, len(body), chunk):
                    servo = self._live(body[k], now_s)
                    if servo is not None:
                        servo.write(address, bytes(body[k + 1: k + chunk]), now_s)
        elif inst == INST_BULK_READ and len(params) % 5 == 0:
            for k in range(0, len(params), 5):
                servo = self._live(params[k], now_s)
                if servo is not None:
                    err, data = servo.read(_u16(params, k + 1), _u16(params, k + 3), now_s)
                    replies += self._status(servo, err, data, level=1)
        elif inst == INST_BULK_WRITE:
            k = 0
            while k + 5 <= len(params):
                address, length = _u16(params, k + 1), _u16(params, k + 3)
                servo = self._live(params[k], now_s)
                data = bytes(params[k + 5: k + 5 + length])
                if servo is not None and len(data) == length:
                    servo.write(address, data, now_s)
                k += 5 + length
        return replies


__all__ = ["BusStats", "EmulatedDynamixelBus"]
