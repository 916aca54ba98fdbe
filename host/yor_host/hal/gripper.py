"""Gripper driver: one Dynamixel X-series servo per jaw through the official ``dynamixel_sdk``.

The gripper runs in current-based position mode (operating mode 5): the servo drives the jaw to a
goal position but never pushes harder than the goal current, so closing on an object stops at the
object and squeezes it with a bounded force. The current limit (address 38, EEPROM) is the grip
force ceiling, written once with torque off; each ``close()`` chooses a goal current at or below it.

Current units and mode support differ by model, so the model number from the ping picks them
(``MODELS``); a model without current sensing (XL430) is refused with an error naming it.

Angles are the servo shaft's, in radians from the servo's centre position (``center_ticks``,
2048 by default, 4096 ticks per turn), so the jaw's travel stays well inside one turn and a
reboot (which folds the multi-turn position back into 0..4095) never wraps it.

The periodic state read is short: ``connect()`` maps the items ``read_state`` decodes
(``STATE_ITEMS``: 25 bytes) into the servo's Indirect Data 1..25 through its Indirect Address
table (written with torque off), ``verify_state_block()`` (or the first ``read_state``) reads the
table back and compares it, and from then on ``read_state`` reads those 25 bytes (36 bytes
back, 50 on the wire with the request: 8.7 ms at 57 600 baud, where the whole 64..146 was 108
bytes, 18.8 ms). A servo found running with torque on and without the mapping
(adopted: a torque-off would let go), or a model with fewer slots (the XL330's 20), is read whole
(64..146) as before; a block that reads an input voltage of 0 (no servo answering reads that: the
servo restarted and its table is back at its defaults) is read whole at once, and the mapping is
written again at the next connect (``state_block`` says which read is in use).

Every transaction is bounded by the SDK's packet timeout (about 34 ms plus the bytes' time on
the wire) and retried ``retries`` times; corrupt replies and timeouts are counted in ``stats``.
The driver never sleeps except in ``reboot()``, which waits (bounded) for the servo to come back.

Both grippers share one U2D2 (one port, IDs 1 and 2): :class:`GripperBus` owns the port and the
one lock every transaction on it takes, and a ``GripperDriver`` per ID uses it (``bus=``), so
the two never interleave packets on the wire. ``connect()`` sets the servo's Bus Watchdog
(address 98, ``bus_watchdog_ms``): a host that stops talking for that long and the servo stops
in place, torque on (see ``ADDR_BUS_WATCHDOG``).

Every READ (the state read, and the reads of a connect) goes out in the driver's own Protocol
2.0 framing (:mod:`yor_host.hal.gripper_packets`: the SDK's bytes, rules and timeouts, the status
read whole in a few system calls instead of the SDK's byte lists; cross-checked against the SDK
in tests/hal/test_gripper_packets.py); pings, writes and reboots stay the SDK's.

The module is split: the control table and the models in :mod:`yor_host.hal.gripper_table`, the
errors in :mod:`yor_host.hal.gripper_errors`, the shared port (and its waiting port handler) in
:mod:`yor_host.hal.gripper_bus`, the READ's framing in :mod:`yor_host.hal.gripper_packets`, the
state read's layouts, its decode and the state in :mod:`yor_host.hal.gripper_state`; every
public name is re-exported here, so ``yor_host.hal.gripper`` is the one module its users import.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any, Self

import dynamixel_sdk as dxl

from yor_host.core.changes import Change
from yor_host.hal import gripper_table as _table
from yor_host.hal.gripper_bus import GripperBus, WaitingPortHandler, latency_timer_ms
from yor_host.hal.gripper_errors import (
    GripperCommError,
    GripperError,
    GripperHardwareError,
    GripperModelError,
    GripperPortError,
    GripperRefusedError,
    GripperTimeoutError,
)
from yor_host.hal.gripper_packets import packet_timeout_s, read_transaction
from yor_host.hal.gripper_state import (
    FULL_LAYOUT,
    GripperState,
    GripperStats,
    StateLayout,
    block_layout,
    decode_state,
    indirect_addresses,
)
from yor_host.hal.gripper_table import *  # noqa: F403 (re-exported: g.ADDR_*, MODELS, ...)
from yor_host.hal.gripper_table import (
    ADDR_BUS_WATCHDOG,
    ADDR_CURRENT_LIMIT,
    ADDR_GOAL_CURRENT,
    ADDR_GOAL_POSITION,
    ADDR_HARDWARE_ERROR,
    ADDR_INDIRECT_ADDRESS_1,
    ADDR_OPERATING_MODE,
    ADDR_PRESENT_POSITION,
    ADDR_PROFILE_VELOCITY,
    ADDR_TORQUE_ENABLE,
    BUS_WATCHDOG_MAX_UNITS,
    BUS_WATCHDOG_UNIT_MS,
    MODE_CURRENT_BASED_POSITION,
    MODELS,
    PROFILE_VELOCITY_RPM_PER_UNIT,
    RAD_PER_TICK,
    STATE_BLOCK_SIZE,
    STATUS_ALERT,
    DynamixelModel,
    hardware_error_names,
    status_error_text,
)

# Protocol 2.0 packet layout (ROBOTIS e-Manual: header FF FF FD 00, ID, length L/H, instruction,
# parameters; a status has the error byte as its first parameter).
_PKT_ID, _PKT_LENGTH_L, _PKT_LENGTH_H, _PKT_INSTRUCTION, _PKT_ERROR = 4, 5, 6, 7, 8
_PKT_PARAMETER0 = 8

log = logging.getLogger(__name__)


def _no_value(reply: tuple[int, int]) -> tuple[None, int, int]:
    """``(None, result, error)`` for an SDK call that answers only ``(result, error)``."""
    result, error = reply
    return None, result, error



# -- driver -----------------------------------------------------------------------------------
class GripperDriver:
    """One gripper servo on its own port (``/dev/ttyUSB0``, ``/dev/serial/by-id/...``, a pty).

    ``connect()`` opens the port, pings (model check), writes operating mode 5 and the current
    limit with torque off, puts the goal at the present position and enables torque. Commands
    then write goals; ``read_state()`` reads everything in one transaction.

    ``current_limit_ma`` is the grip force ceiling (current limit, address 38), clamped to the
    model's range (reported in ``clamps``). ``open_rad``/``closed_rad`` are the jaw's open and
    closed goals; ``closed_rad`` should lie a little beyond where the fingers meet so a close
    always squeezes. ``open_current_ma`` is the goal current used to open (and for
    ``set_position`` without a current); None means the full current limit.
    ``fingers_meet_rad`` is where the fingers touch with nothing between them: a jaw stalled
    there has closed on nothing (``closed_empty``), anywhere else on an object (``gripping``).
    ``bus``: the shared port of several servos (both grippers on one U2D2); without one the driver
    opens ``port`` for itself. ``bus_watchdog_ms``: the servo's Bus Watchdog set by ``connect()``
    (rounded down to its 20 ms unit, at most 2540 ms; 0 leaves it off). ``indirect``: read the
    state through the indirect block (module docstring); False reads 64..146 whole.
    """

    def __init__(
        self,
        port: str,
        dxl_id: int,
        *,
        baudrate: int = 57600,
        current_limit_ma: float = 1000.0,
        grip_current_ma: float = 600.0,
        open_current_ma: float | None = None,
        open_rad: float = 1.2,
        closed_rad: float = -0.1,
        center_ticks: int = 2048,
        profile_velocity_rad_s: float = 0.0,
        retries: int = 1,
        reboot_timeout_s: float = 2.0,
        fingers_meet_rad: float = 0.0,
        indirect: bool = True,
        grip_current_fraction: float = 0.7,
        grip_position_error_rad: float = 0.03,
        bus_watchdog_ms: float = 0.0,
        bus: GripperBus | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not 0 <= dxl_id <= 252:
            raise GripperError(f"Dynamixel ID {dxl_id} is out of range 0..252")
        if not (math.isfinite(bus_watchdog_ms) and bus_watchdog_ms >= 0):
            raise GripperError(f"bus_watchdog_ms = {bus_watchdog_ms} must be finite and >= 0")
        self.bus = bus if bus is not None else GripperBus(port, baudrate)
        self.port = self.bus.port
        self.dxl_id = dxl_id
        self.baudrate = self.bus.baudrate
        self.bus_watchdog_request_ms = bus_watchdog_ms
        self.bus_watchdog_ms = 0.0
        """The Bus Watchdog in force (after rounding to its unit), ms; 0 = off."""
        self.current_limit_request_ma = current_limit_ma
        self.grip_current_ma = grip_current_ma
        self.open_current_ma = open_current_ma
        self.open_rad = open_rad
        self.closed_rad = closed_rad
        self.center_ticks = center_ticks
        self.profile_velocity_rad_s = profile_velocity_rad_s
        self.retries = retries
        self.reboot_timeout_s = reboot_timeout_s
        self.fingers_meet_rad = fingers_meet_rad
        self.grip_current_fraction = grip_current_fraction
        self.grip_position_error_rad = grip_position_error_rad
        self._clock = clock
        self.model: DynamixelModel | None = None
        self.firmware_version: int | None = None
        self.current_limit_ma = 0.0
        """The current limit in force (after clamping), mA."""
        self.clamps: list[Change] = []
        """The newest 50 values the driver changed before sending them (``limit`` says why)."""
        self.stats = GripperStats()
        self.alert = False
        """The last status packet carried the hardware alert bit."""
        self.latency_timer_ms: int | None = None
        self.adopted = False
        """The last connect found the servo running as configured (torque on) and left it so."""
        self._port: Any = None
        self._ph: Any = dxl.PacketHandler(2.0)
        self._lock = self.bus.lock
        self.bus.drivers.append(self)
        self.answering = True
        """The last transaction was answered (a timeout: False): ``GripperBus.keep_others_alive``
        pings only answering servos."""
        self.use_indirect = indirect
        self._layout: StateLayout = FULL_LAYOUT
        self.state_block_pending = False
        """The indirect mapping is written (or may be there, adopted) but not read back yet:
        ``verify_state_block`` (or the next ``read_state``, one transaction more) does."""

    @property
    def state_block(self) -> tuple[int, int]:
        """(address, length) of the state read in use: the indirect block or 64..146."""
        return self._layout.block

    # -- naming -----------------------------------------------------------------------------
    @property
    def _who(self) -> str:
        model = f" ({self.model.name})" if self.model else ""
        return f"Dynamixel ID {self.dxl_id}{model} on {self.port}"

    @property
    def connected(self) -> bool:
        return self._port is not None and self.model is not None

    # -- lifecycle --------------------------------------------------------------------------
    def open_port(self) -> None:
        """Open the serial port at the configured baud rate (no traffic); shared with the other
        drivers on the same ``bus``."""
        with self._lock:
            if self._port is not None:
                return
            self._port = self.bus.acquire()
            self.latency_timer_ms = self.bus.latency_timer_ms

    def connect(self, ping_retries: int | None = None) -> DynamixelModel:
        """Open, ping, check the model, configure (mode 5, current limit), enable torque. A servo
        found running as configured (torque on: a host restarting) is adopted as it is — no
        torque-off, its goal kept — so a jaw holding an object keeps holding it (``adopted``).
        ``ping_retries``: the first ping's (default the driver's); 0 for a periodic reconnect on
        a shared bus (a missing servo then blocks it one ping timeout, and is tried again at the
        next reconnect)."""
        with self._lock:
            self.open_port()
            try:
                model = self.ping(ping_retries)
                self._configure()
            except GripperHardwareError:
                raise  # port kept open: reboot() clears the error
            except GripperError:
                self.disconnect()
                raise
            return model

    def disconnect(self) -> None:
        """Close the port (torque stays as it is: the jaw keeps its grip)."""
        with self._lock:
            if self._port is not None:
                self._port = None
                self.bus.release()

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.disconnect()

    # -- transactions -----------------------------------------------------------------------
    def _txrx(self, what: str, call: Callable[[], tuple[Any, int, int]],
              *, check_error: bool = True, retries: int | None = None) -> Any:
        """Run one SDK transaction with retries (``retries``, default the driver's); returns its
        value. Raises a clear error."""
        if self._port is None:
            raise GripperPortError(f"the gripper port {self.port} is not open (connect() first)")
        last = dxl.COMM_SUCCESS
        tries = (self.retries if retries is None else retries) + 1
        with self._lock:
            t0 = self._clock()
            for attempt in range(tries):
                if attempt:
                    self.stats.retries += 1
                self.stats.transactions += 1
                try:
                    value, result, error = call()
                except OSError as e:  # the port vanished (U2D2 unplugged)
                    self._port.is_using = False  # the SDK's flag; left set after an exception
                    raise GripperPortError(f"{self._who}: port failed during {what}: {e}") from e
                self.answering = result != dxl.COMM_RX_TIMEOUT
                if result == dxl.COMM_SUCCESS:
                    self.alert = bool(error & STATUS_ALERT)
                    if check_error and error & 0x7F:
                        self.stats.refused += 1
                        raise GripperRefusedError(
                            f"{self._who} refused {what}: {status_error_text(error)}", error)
                    return value
                last = result
                if result == dxl.COMM_RX_TIMEOUT:
                    self.stats.timeouts += 1
                elif result == dxl.COMM_RX_CORRUPT:
                    self.stats.corrupt_replies += 1
                else:  # port busy, tx fail: not worth retrying
                    break
            waited = self._clock() - t0
        if last == dxl.COMM_RX_TIMEOUT:
            raise GripperTimeoutError(
                f"no answer from {self._who} at {self.baudrate} baud to {what} "
                f"({tries} tries, {waited:.3f} s): check the ID, the baud rate and the servo's "
                "power")
        if last == dxl.COMM_RX_CORRUPT:
            raise GripperCommError(
                f"corrupt replies from {self._who} to {what} on all {tries} tries "
                f"({self.stats.corrupt_replies} so far): check the bus wiring, the baud rate, "
                "and for a second servo with the same ID")
        raise GripperCommError(f"{self._who}: {what} failed: {self._ph.getTxRxResult(last)}")

    def _read(self, address: int, length: int, what: str, retries: int | None = None) -> bytes:
        data: bytes = self._txrx(f"read of {what} (addr {address}, {length} bytes)",
                                 lambda: self._read_once(address, length), retries=retries)
        return data

    def _read_once(self, address: int, length: int) -> tuple[bytes, int, int]:
        """One READ in the project's own framing (:mod:`yor_host.hal.gripper_packets`: the SDK's
        bytes, rules and timeouts, in a few system calls), the reply's length checked: a late
        reply to an earlier request (one that had timed out) of another length is a corrupt
        reply (retried), never this one's data."""
        return read_transaction(self._port.ser.fileno(), self.dxl_id, address, length,
                                packet_timeout_s(self.baudrate, 11 + length))

    def _write(self, address: int, size: int, value: int, what: str,
               retries: int | None = None) -> None:
        raw = value & ((1 << (8 * size)) - 1)
        self._write_bytes(address, raw.to_bytes(size, "little"), what, value, retries)

    def _write_bytes(self, address: int, raw: bytes, what: str, value: object = None,
                     retries: int | None = None) -> None:
        data = list(raw)
        shown = raw.hex(" ") if value is None else value
        if b"\xff\xff\xfd" in bytes([0x03, address & 0xFF, address >> 8, *data]):
            # Such a packet needs byte stuffing, which dynamixel_sdk's Python txPacket drops
            # (it discards addStuffing's result): the servo would misread it. Never send it.
            raise GripperError(f"{self._who}: {what} = {shown} would put FF FF FD on the wire "
                               "unstuffed (dynamixel_sdk defect); refused")
        self._txrx(f"write of {what} (addr {address}) = {shown}",
                   lambda: _no_value(self._ph.writeTxRx(self._port, self.dxl_id, address,
                                                        len(data), data)), retries=retries)

    def answers(self) -> bool:
        """One ping, no retry: whether the servo answers at all (the SDK's ping timeout, about
        36 ms, is the longest it blocks the shared bus). For probing a servo that went silent."""
        if self._port is None:
            return False
        with self._lock:
            self.stats.transactions += 1
            try:
                _number, result, _error = self._ph.ping(self._port, self.dxl_id)
            except OSError:
                return False
        if result == dxl.COMM_RX_TIMEOUT:
            self.stats.timeouts += 1
        self.answering = result != dxl.COMM_RX_TIMEOUT
        return bool(result == dxl.COMM_SUCCESS)

    def ping(self, retries: int | None = None) -> DynamixelModel:
        """Ping; look the model number up; refuse models that cannot do current-based position."""
        number, firmware = self._txrx("ping", self._ping_once, check_error=False,
                                      retries=retries)
        model = MODELS.get(number)
        if model is None:
            known = ", ".join(f"{m.name} ({m.number})" for m in MODELS.values())
            raise GripperModelError(
                f"Dynamixel ID {self.dxl_id} on {self.port} reports model number {number}, "
                f"which this driver does not know (current units and modes differ by model); "
                f"known: {known}")
        if not model.current_sensing or MODE_CURRENT_BASED_POSITION not in model.operating_modes:
            raise GripperModelError(
                f"Dynamixel ID {self.dxl_id} on {self.port} is a {model.name} (model "
                f"{number}), which has no current sensing and cannot run current-based position "
                "mode (5): the gripper needs a current-sensing model such as XM430-W350 or "
                "XL330-M288")
        self.model = model
        self.firmware_version = firmware
        return model

    def _ping_once(self) -> tuple[tuple[int, int], int, int]:
        """One PING through the SDK's ``txRxPacket``: its status carries the model number and
        the firmware version (e-Manual, Protocol 2.0 "Ping"), so no read of address 6 follows
        (the SDK's ``ping`` keeps only the model number). A status of another length is a
        corrupt reply (as for a read)."""
        tx = [0] * 10
        tx[_PKT_ID] = self.dxl_id
        tx[_PKT_LENGTH_L], tx[_PKT_LENGTH_H] = 3, 0
        tx[_PKT_INSTRUCTION] = dxl.INST_PING
        rx, result, error = self._ph.txRxPacket(self._port, tx)
        if result != dxl.COMM_SUCCESS:
            return (0, 0), result, error
        if (rx[_PKT_LENGTH_L] | rx[_PKT_LENGTH_H] << 8) != 7:  # instr, error, 3 data, CRC
            return (0, 0), dxl.COMM_RX_CORRUPT, 0
        p = _PKT_PARAMETER0 + 1
        return (rx[p] | rx[p + 1] << 8, rx[p + 2]), result, rx[_PKT_ERROR]

    # -- unit conversion --------------------------------------------------------------------
    def _unit(self) -> float:
        if self.model is None or self.model.current_unit_ma is None:
            raise GripperError(f"{self._who}: not connected (connect() first)")
        return self.model.current_unit_ma

    def ticks_to_rad(self, ticks: int) -> float:
        return (ticks - self.center_ticks) * RAD_PER_TICK

    def rad_to_ticks(self, rad: float) -> int:
        return round(rad / RAD_PER_TICK) + self.center_ticks

    def _clamp(self, name: str, requested: float, lo: float, hi: float, unit: str,
               reason: str) -> float:
        applied = min(max(requested, lo), hi)
        if applied != requested:
            self.clamps.append(Change(name, requested, applied, reason))  # reason has the unit
            del self.clamps[:-50]
            log.warning("gripper %s: %s %.4g %s clamped to %.4g %s (%s)", self.dxl_id, name,
                        requested, unit, applied, unit, reason)
        return applied

    # -- configuration ----------------------------------------------------------------------
    def _configure(self) -> None:
        assert self.model is not None and self.model.current_limit_max is not None
        self._read_whole()  # until the indirect block is checked (_refuse_to_release reads)
        unit = self._unit()
        # A Bus Watchdog error left by a host that died (goals read-only) is cleared by 0 first.
        self._write(ADDR_BUS_WATCHDOG, 1, 0, "bus watchdog")
        max_ma = self.model.current_limit_max * unit
        limit_ma = self._clamp("current_limit", self.current_limit_request_ma, 0.0, max_ma, "mA",
                               f"{self.model.name} current limit range 0..{max_ma:.0f} mA")
        limit_units = min(round(limit_ma / unit), self.model.current_limit_max)
        torque = self._read(ADDR_TORQUE_ENABLE, 1, "torque enable")[0]
        mode = self._read(ADDR_OPERATING_MODE, 1, "operating mode")[0]
        limit_now = int.from_bytes(self._read(ADDR_CURRENT_LIMIT, 2, "current limit"), "little")
        adopt = bool(torque) and mode == MODE_CURRENT_BASED_POSITION and limit_now == limit_units
        if not adopt:
            if torque:
                self._refuse_to_release()
                self._write(ADDR_TORQUE_ENABLE, 1, 0, "torque enable")
            self._write(ADDR_OPERATING_MODE, 1, MODE_CURRENT_BASED_POSITION, "operating mode")
            self._write(ADDR_CURRENT_LIMIT, 2, limit_units, "current limit")
        self._map_state_block(torque_off=not adopt)
        self.bus.keep_others_alive(self)  # half of a connect done (GripperBus)
        self.current_limit_ma = limit_units * unit
        if self.profile_velocity_rad_s > 0:
            rpm = self.profile_velocity_rad_s * 60.0 / (2 * math.pi)
            units = max(1, round(rpm / PROFILE_VELOCITY_RPM_PER_UNIT))
            self._write(ADDR_PROFILE_VELOCITY, 4, units, "profile velocity")
        if not adopt:
            # Goal = present position and a gentle current before torque on: no jump at enable.
            present = self._read_signed(ADDR_PRESENT_POSITION, 4, "present position")
            self._write(ADDR_GOAL_POSITION, 4, present, "goal position")
            self._write_goal_current(self._open_current_ma(), "goal_current")
            self._write(ADDR_TORQUE_ENABLE, 1, 1, "torque enable")
        # Adopted (a host restarting while the servo runs as configured, maybe squeezing what it
        # holds): torque, goal and goal current are left as they are, so nothing is let go.
        self.adopted = adopt
        self._check_alert("enabling torque")
        self._write_bus_watchdog()

    def _read_whole(self) -> None:
        self._layout = FULL_LAYOUT
        self.state_block_pending = False

    def _map_state_block(self, torque_off: bool) -> None:
        """Write the Indirect Address table that maps ``STATE_ITEMS`` into Indirect Data 1..
        (module docstring); only with torque off (``torque_off``; adopted, a previous host's
        mapping may be there). Read back later (``verify_state_block``): a connect is kept short,
        for the other servo's Bus Watchdog waits through it on the shared bus."""
        assert self.model is not None
        self.state_block_pending = False
        if not self.use_indirect or self.model.indirect_slots < STATE_BLOCK_SIZE:
            return
        if torque_off:
            try:
                self._write_bytes(ADDR_INDIRECT_ADDRESS_1, indirect_addresses(),
                                  "indirect addresses")
            except GripperRefusedError as e:  # a firmware without them: read whole
                log.warning("gripper %s: %s; its state is read whole (64..146)", self.dxl_id, e)
                return
        self.state_block_pending = True

    def verify_state_block(self, retries: int | None = None) -> bool:
        """Read the Indirect Address table back: the state is read through the indirect block
        from now on if it is the mapping, else whole (64..146). Returns whether the block is in
        use. ``retries``: as for ``read_state``."""
        with self._lock:
            if self.state_block_pending:
                assert self.model is not None
                want = indirect_addresses()
                try:
                    have = self._read(ADDR_INDIRECT_ADDRESS_1, len(want), "indirect addresses",
                                      retries)
                except GripperRefusedError as e:
                    have = b""
                    log.warning("gripper %s: %s", self.dxl_id, e)
                self.state_block_pending = False
                if have == want:
                    self._layout = block_layout(self.model.indirect_data_1)
                else:
                    log.warning("gripper %s: the indirect address table is not the state "
                                "mapping (adopted with torque on, or not kept); its state is "
                                "read whole (64..146)", self.dxl_id)
            return self._layout is not FULL_LAYOUT

    def _refuse_to_release(self) -> None:
        """Torque is on with another configuration, which only a torque-off can change: refused
        while the jaw squeezes something (the torque-off would drop it)."""
        state = self.read_state()
        if self.squeezing(state):
            raise GripperError(
                f"{self._who} is squeezing (torque on, {abs(state.current_ma):.0f} mA) with an "
                "operating mode or current limit other than configured; changing them needs a "
                "torque-off, which would drop what it holds: open it first, or power-cycle it")

    def _bus_watchdog_units(self) -> int:
        ms = self._clamp("bus_watchdog_ms", self.bus_watchdog_request_ms, 0.0,
                         BUS_WATCHDOG_MAX_UNITS * BUS_WATCHDOG_UNIT_MS, "ms",
                         f"Bus Watchdog range 0..{BUS_WATCHDOG_MAX_UNITS * BUS_WATCHDOG_UNIT_MS}"
                         " ms")
        units = int(ms // BUS_WATCHDOG_UNIT_MS)  # rounded down: never longer than asked
        if ms > 0 and units == 0:
            units = 1
        return units

    def _write_bus_watchdog(self, retries: int | None = None) -> None:
        units = self._bus_watchdog_units()
        self._write(ADDR_BUS_WATCHDOG, 1, units, "bus watchdog", retries)
        self.bus_watchdog_ms = float(units * BUS_WATCHDOG_UNIT_MS)

    @property
    def bus_watchdog_armed(self) -> bool:
        """The Bus Watchdog as last written: on (``bus_watchdog_ms`` > 0) or off."""
        return self.bus_watchdog_ms > 0

    def arm_bus_watchdog(self, armed: bool, retries: int | None = None) -> None:
        """Switch the Bus Watchdog on (at ``bus_watchdog_ms``) or off (0), e.g. off while the jaw
        squeezes an object (the watchdog's stop would loosen the grip), on before it moves.
        ``retries``: as for ``hold``."""
        with self._lock:
            if armed:
                self._write_bus_watchdog(retries)
            else:
                self._write(ADDR_BUS_WATCHDOG, 1, 0, "bus watchdog", retries)
                self.bus_watchdog_ms = 0.0

    def clear_bus_watchdog(self) -> None:
        """After the servo's Bus Watchdog fired (the host went silent): 0 clears its error (the
        goals writable again), then the watchdog is set again. The jaw stays where it stopped."""
        with self._lock:
            self._write(ADDR_BUS_WATCHDOG, 1, 0, "bus watchdog")
            self._write_bus_watchdog()

    def _open_current_ma(self) -> float:
        return self.current_limit_ma if self.open_current_ma is None else self.open_current_ma

    def _read_signed(self, address: int, size: int, what: str) -> int:
        return int.from_bytes(self._read(address, size, what), "little", signed=True)

    def _write_goal_current(self, current_ma: float, name: str,
                            retries: int | None = None) -> float:
        unit = self._unit()
        ma = self._clamp(name, current_ma, 0.0, self.current_limit_ma, "mA",
                         f"the grip force ceiling (current limit) {self.current_limit_ma:.0f} mA")
        units = round(ma / unit)
        self._write(ADDR_GOAL_CURRENT, 2, units, "goal current", retries)
        return units * unit

    def _check_alert(self, doing: str, retries: int | None = None) -> None:
        if not self.alert:
            return
        bits = self._read(ADDR_HARDWARE_ERROR, 1, "hardware error status", retries)[0]
        flags = hardware_error_names(bits)
        raise GripperHardwareError(
            f"{self._who} reports a hardware error while {doing}: {', '.join(flags) or 'alert'} "
            "(torque is off; reboot() clears it once the cause is gone)", flags)

    # -- commands ---------------------------------------------------------------------------
    def set_position(self, position_rad: float, current_ma: float | None = None,
                     retries: int | None = None) -> float:
        """Move the jaw to ``position_rad`` (clamped to the open..closed travel) pushing with at
        most ``current_ma`` (default: the open current). Returns the goal current applied, mA.
        ``retries``: as for ``hold``."""
        lo, hi = sorted((self.open_rad, self.closed_rad))
        rad = self._clamp("position", position_rad, lo, hi, "rad",
                          f"jaw travel {lo:.3f}..{hi:.3f} rad")
        with self._lock:
            applied = self._write_goal_current(
                self._open_current_ma() if current_ma is None else current_ma, "goal_current",
                retries)
            self._write(ADDR_GOAL_POSITION, 4, self.rad_to_ticks(rad), "goal position", retries)
            self._check_alert("moving the jaw", retries)
        return applied

    def open(self) -> float:
        return self.set_position(self.open_rad)

    def close(self, current_limit_ma: float | None = None) -> float:
        """Close on whatever is between the jaws, squeezing with at most ``current_limit_ma``
        (default ``grip_current_ma``, clamped to the current limit). Returns the mA applied."""
        return self.set_position(self.closed_rad,
                                 self.grip_current_ma if current_limit_ma is None
                                 else current_limit_ma)

    def hold(self, retries: int | None = None) -> GripperState:
        """The gripper's stop: stay where the jaw is and keep the grip current.

        A jaw squeezing an object keeps its goal (beyond the object) and goal current, so the
        grip does not loosen; a moving jaw gets its present position as the goal. Torque stays on.
        Squeezing is read conservatively: a jaw at rest short of a goal on the closing side keeps
        that goal even before its current has risen to count as ``gripping`` (mistaking a squeeze
        for a free jaw would loosen the grip: the box drops; the other mistake only lets a jaw at
        rest push on at its current limit).

        ``retries``: each transaction's, default the driver's; 0 on a shared bus, where a
        timeout retried at once is a second one that the other servos wait through.
        """
        with self._lock:
            state = self.read_state(retries)
            if not self.squeezing(state):
                ticks = self.rad_to_ticks(state.position_rad)
                self._write(ADDR_GOAL_POSITION, 4, ticks, "goal position", retries)
            return state

    def squeezing(self, state: GripperState) -> bool:
        """Pushing closed on something (or on the other finger): gripping, closed on nothing, or
        at rest with the goal beyond the jaw on the closing side and torque on."""
        if state.gripping or state.closed_empty:
            return True
        opening = 1.0 if self.open_rad >= self.closed_rad else -1.0
        closing_goal = (state.goal_position_rad - state.position_rad) * opening \
            < -self.grip_position_error_rad
        return state.torque_enabled and closing_goal and not state.moving

    def torque_off(self) -> None:
        self._write(ADDR_TORQUE_ENABLE, 1, 0, "torque enable")

    def read_state(self, retries: int | None = None) -> GripperState:
        """Read the state in one transaction (``state_block``: the indirect block, or 64..146)
        and decode it. ``retries``: default the driver's; 0 for a periodic poll on a shared bus
        (a silent servo then blocks it one timeout only)."""
        unit = self._unit()
        if self.state_block_pending:
            self.verify_state_block(retries)
        layout = self._layout
        raw = self._read(layout.address, layout.length, "state", retries)
        volts = layout.voltage_at
        if layout is not FULL_LAYOUT and raw[volts] == raw[volts + 1] == 0:
            # The servo restarted behind the host's back: its Indirect Data reads itself.
            log.warning("gripper %s: the indirect block reads 0 V (the servo restarted); read "
                        "whole until the next connect maps it again", self.dxl_id)
            self._read_whole()
            return self.read_state(retries)
        return decode_state(layout.unpack(raw), unit, self, self._clock(), self.alert)

    def reboot(self) -> tuple[str, ...]:
        """Reboot the servo (clears a latched hardware error), wait for it, configure it again.

        Returns the hardware errors that were latched before the reboot. Raises
        ``GripperTimeoutError`` if the servo does not answer within ``reboot_timeout_s`` and
        ``GripperHardwareError`` if the error is back straight away (the cause is still there).
        """
        with self._lock:
            try:
                before = hardware_error_names(
                    self._read(ADDR_HARDWARE_ERROR, 1, "hardware error status")[0])
            except GripperRefusedError:
                before = ()
            self._txrx("reboot", lambda: _no_value(self._ph.reboot(self._port, self.dxl_id)),
                       check_error=False)
            self.stats.reboots += 1
            deadline = self._clock() + self.reboot_timeout_s
            while True:
                _model, result, _error = self._ph.ping(self._port, self.dxl_id)
                if result == dxl.COMM_SUCCESS:
                    break
                if self._clock() >= deadline:
                    raise GripperTimeoutError(
                        f"{self._who} did not answer within {self.reboot_timeout_s} s of a "
                        "reboot: check its power")
                self.bus.keep_others_alive(self)  # its wait is the other servos' too
                time.sleep(0.01)
            self.ping()
            self._configure()
            return before

    def clear_hardware_error(self) -> tuple[str, ...]:
        """Alias of ``reboot()``: the only way to clear a latched hardware error on X-series."""
        return self.reboot()


__all__ = [
    "GripperBus",
    "GripperCommError",
    "GripperDriver",
    "GripperError",
    "GripperHardwareError",
    "GripperModelError",
    "GripperPortError",
    "GripperRefusedError",
    "GripperState",
    "GripperStats",
    "GripperTimeoutError",
    "WaitingPortHandler",
    "indirect_addresses",
    "latency_timer_ms",
]
__all__ += _table.__all__  # the control table and the models, re-exported
