"""Lock-step lift simulation: firmware core, plant and host driver on one simulated clock.

Deterministic and faster than real time, for tests, CI and ``yor demo lift``. It runs the same
firmware source as the Pico (``yor_lift_fw.app.LiftApp``, with the clock injected) against the
motor-and-screw plant in ``hil_sim/mp/lift_plant.py``; the host's ``LiftDriver`` talks to it through
an in-memory byte pipe carrying exactly the bytes a serial port would. The real-time simulator
(``yor sim``) instead runs ``main.py`` under the MicroPython unix port on a pty.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from yor_lift_fw import protocol, ticks
from yor_lift_fw.app import LiftApp

from yor_host.config import LiftConfig
from yor_host.core.resources import package_path
from yor_host.hal.lift import LiftClient, LiftDriver, LiftError

_MP_DIR = str(package_path("hil_sim", "mp"))
if _MP_DIR not in sys.path:
    sys.path.append(_MP_DIR)  # appended: hil_sim/mp's machine/rp2 must not shadow anything here

from lift_plant import LiftPlant  # type: ignore[import-not-found]  # noqa: E402

FIRMWARE_PERIOD_MS = 5  # main.py's control period


class Steppable(Protocol):
    def step(self, now_s: float) -> None: ...


class SteppedClock:
    """A :class:`~yor_host.core.clock.Clock` for driving host code that blocks (the swerve
    tools, a SPARK client) against an emulator in lock-step: ``sleep(dt)`` advances the time and
    steps ``target`` to it (``target`` None: time passes, nothing answers)."""

    def __init__(self, target: Steppable | None = None, t_s: float = 0.0) -> None:
        self.t = t_s
        self.target = target

    def now(self) -> float:
        return self.t

    def sleep(self, dt_s: float) -> None:
        self.t += dt_s
        if self.target is not None:
            self.target.step(self.t)


class PipeEnd:
    """One end of an in-memory serial line (implements the driver's Transport)."""

    def __init__(self, rx: bytearray, tx: bytearray, link: SimLink) -> None:
        self._rx = rx
        self._tx = tx
        self._link = link

    def read(self) -> bytes:
        if self._link.unplugged:
            raise LiftError("simulated port unplugged")
        data = bytes(self._rx)
        self._rx.clear()
        return data

    def write(self, data: bytes) -> None:
        if self._link.unplugged:
            raise LiftError("simulated port unplugged")
        if self._link.tx_filter is not None:
            data = self._link.tx_filter(data)
        self._tx.extend(data)

    def close(self) -> None:
        pass


@dataclass
class SimLink:
    """The serial line between host and firmware, with the hooks a fault layer uses.

    ``tx_filter`` rewrites each host write (host->board), ``rx_filter`` each chunk the board
    emits in a control period (board->host); both are ``bytes -> bytes`` (``hil_sim.faults``).
    ``freeze_rx``: the board keeps sending its last STATUS frame unchanged in place of whatever it
    would send now (frozen feedback); nothing is sent if no STATUS was seen yet.
    """

    to_board: bytearray = field(default_factory=bytearray)
    to_host: bytearray = field(default_factory=bytearray)
    unplugged: bool = False
    tx_filter: Callable[[bytes], bytes] | None = None
    rx_filter: Callable[[bytes], bytes] | None = None
    freeze_rx: bool = False
    last_status_frame: bytes = b""

    def host_end(self) -> PipeEnd:
        """Open the host's end, as opening /dev/ttyACM0 would; fails while unplugged."""
        if self.unplugged:
            raise LiftError("simulated port unplugged")
        return PipeEnd(self.to_host, self.to_board, self)

    def board_output(self, out: bytes) -> None:
        """Carry one control period's board output to the host (freeze, filter, deliver)."""
        if self.unplugged:
            return
        if self.freeze_rx:
            out = self.last_status_frame if out else b""
        elif out:
            for block in out.split(b"\x00"):
                if block:
                    frame = protocol.decode_body(block)
                    if frame is not None and frame[0] == protocol.STATUS:
                        self.last_status_frame = b"\x00" + block + b"\x00"
        if out and self.rx_filter is not None:
            out = self.rx_filter(out)
        if out:
            self.to_host.extend(out)


@dataclass
class Sample:
    t_s: float
    position_m: float
    velocity_mps: float
    duty: float


class LiftLockstep:
    """Firmware + plant + link, advanced in firmware periods; also the driver's Clock."""

    def __init__(self, plant_overrides: dict[str, Any] | None = None, seed: int | None = None,
                 start_ms: int = 0, boot_id: int = 0x5EED0001) -> None:
        self.plant = LiftPlant(plant_overrides, seed)
        self.link = SimLink()
        self.now_ms = start_ms
        self.t_s = 0.0
        self.estop = False
        self.host_alive = True
        self._boot_id = boot_id
        self.app = self._boot()
        self.duty = 0
        self.enable = False
        self.samples: list[Sample] = []
        self.record = False
        self.on_step: list[Callable[[LiftLockstep], None]] = []
        self.max_abs_velocity_mps = 0.0

    def _boot(self) -> LiftApp:
        impl = "cpython-lockstep " + sys.version.split()[0]
        return LiftApp(self._boot_id, impl)

    def reset_board(self) -> None:
        """A Pico reset: firmware state is lost, the plant keeps its position."""
        self._boot_id = (self._boot_id * 1103515245 + 12345) & 0xFFFFFFFF
        self.app = self._boot()
        self.duty, self.enable = 0, False
        self.link.to_board.clear()

    # -- Clock ---------------------------------------------------------------------------------
    def now(self) -> float:
        return self.t_s

    def sleep(self, dt_s: float) -> None:
        steps = max(1, round(dt_s * 1000 / FIRMWARE_PERIOD_MS))
        for _ in range(steps):
            self.step()

    def step(self) -> None:
        dt = FIRMWARE_PERIOD_MS / 1000.0
        self.plant.step(dt, self.duty / 10000.0, self.enable)
        self.now_ms = ticks.add(self.now_ms, FIRMWARE_PERIOD_MS)
        self.t_s += dt
        if self.link.to_board:
            data = bytes(self.link.to_board)
            self.link.to_board.clear()
            if not self.link.unplugged:
                self.app.feed(data, self.now_ms)
        self.duty, self.enable = self.app.step(self.now_ms, self.plant.encoder_counts(),
                                               self.estop)
        self.link.board_output(self.app.take_output())
        v = self.plant.velocity_mps
        self.max_abs_velocity_mps = max(self.max_abs_velocity_mps, abs(v))
        if self.record:
            self.samples.append(Sample(self.t_s, self.plant.position_m, v, self.duty / 10000.0))
        for hook in self.on_step:
            hook(self)


def make_client(cfg: LiftConfig, sim: LiftLockstep) -> LiftClient:
    driver = LiftDriver(cfg, open_transport=sim.link.host_end)
    return LiftClient(driver, sim)
