"""Declarative lift faults, for ``yor faults``: what to do to a ``LiftLockstep`` and how to undo it.

``FaultSpec`` names one fault (a ``SerialFault`` on the serial line, or the cable unplugged,
frozen telemetry, a board reset, an encoder glitch, the host killed) with ``apply(sim, now)`` and
``clear(sim, now)`` against a :class:`hil_sim.lockstep.LiftLockstep`; ``SERIAL_FAULTS`` is the
list ``yor faults`` runs.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from hil_sim.faults.serial import PARAM_NAMES, SerialFault, SerialFaultInjector

if TYPE_CHECKING:
    from hil_sim.lockstep import LiftLockstep

TX_TARGET = "lift.tx"  # host -> board bytes
RX_TARGET = "lift.rx"  # board -> host bytes
BOTH_TARGET = "lift.both"  # both directions of the serial line
LINK_TARGET = "lift.link"  # the USB cable
BOARD_TARGET = "lift.board"  # the Pico
PLANT_TARGET = "lift.plant"  # the mechanism (encoder)
HOST_TARGET = "lift.host"  # the host process

_SERIAL_KINDS = frozenset(k.value for k in SerialFault)
_ONE_SHOT_KINDS = frozenset({"reset", "glitch"})
_KINDS = _SERIAL_KINDS | _ONE_SHOT_KINDS | {"unplug", "freeze", "host_killed"}
_TARGETS = {TX_TARGET, RX_TARGET, BOTH_TARGET, LINK_TARGET, BOARD_TARGET, PLANT_TARGET,
            HOST_TARGET}


def serial_injectors(sim: LiftLockstep, seed: int = 0) -> tuple[SerialFaultInjector,
                                                                 SerialFaultInjector]:
    """The (host->board, board->host) injectors on ``sim.link``, installed if not there yet.

    Installed injectors are clean (nothing enabled) and read time from ``sim.now``; the board->
    host one is seeded ``seed + 1`` so the two directions draw independent random numbers.
    """
    link = sim.link
    if not isinstance(link.tx_filter, SerialFaultInjector):
        link.tx_filter = SerialFaultInjector(seed, clock=sim.now)
    if not isinstance(link.rx_filter, SerialFaultInjector):
        link.rx_filter = SerialFaultInjector(seed + 1, clock=sim.now)
    assert isinstance(link.tx_filter, SerialFaultInjector)
    assert isinstance(link.rx_filter, SerialFaultInjector)
    return link.tx_filter, link.rx_filter


@dataclass(frozen=True)
class FaultSpec:
    """One lift fault: ``kind`` done to ``target`` with ``params``; start/stop on a LiftLockstep.

    Kinds: the ``SerialFault`` values (params: ``SerialFaultParams`` fields; target lift.tx,
    lift.rx or lift.both), ``unplug`` (lift.link), ``freeze`` (lift.rx: frozen telemetry),
    ``reset`` (lift.board, one shot), ``glitch`` (lift.plant, one shot, params ``counts``),
    ``host_killed`` (lift.host). One-shot faults happen at ``apply``; their ``clear`` does nothing
    (a reset board stays reset, lost encoder counts stay lost).
    """

    name: str
    kind: str
    params: Mapping[str, Any] = field(default_factory=dict)
    target: str = BOTH_TARGET
    description: str = ""

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ValueError(f"fault {self.name}: unknown kind {self.kind!r}")
        if self.target not in _TARGETS:
            raise ValueError(f"fault {self.name}: unknown target {self.target!r}")
        if self.kind in _SERIAL_KINDS:
            bad = set(self.params) - PARAM_NAMES
            if bad:
                raise ValueError(f"fault {self.name}: unknown parameter(s) {sorted(bad)}")
            if self.target not in (TX_TARGET, RX_TARGET, BOTH_TARGET):
                raise ValueError(f"fault {self.name}: a serial fault needs target lift.tx, "
                                 "lift.rx or lift.both")

    @property
    def one_shot(self) -> bool:
        return self.kind in _ONE_SHOT_KINDS

    def _injectors(self, sim: LiftLockstep) -> list[SerialFaultInjector]:
        tx, rx = serial_injectors(sim)
        return {TX_TARGET: [tx], RX_TARGET: [rx], BOTH_TARGET: [tx, rx]}[self.target]

    def apply(self, sim: LiftLockstep, now: float) -> None:
        """Start the fault at ``now`` (the simulator's time, ``sim.now()``)."""
        k = self.kind
        if k in _SERIAL_KINDS:
            for inj in self._injectors(sim):
                inj.enable(k, **self.params)
        elif k == "unplug":
            sim.link.unplugged = True
        elif k == "freeze":
            sim.link.freeze_rx = True
        elif k == "reset":
            sim.reset_board()
        elif k == "glitch":
            sim.plant.inject_glitch(int(self.params.get("counts", 200)))
        elif k == "host_killed":
            sim.host_alive = False  # a runner stops servicing the driver
            tx, _rx = serial_injectors(sim)
            tx.enable(SerialFault.STUCK)  # and nothing it writes gets through

    def clear(self, sim: LiftLockstep, now: float) -> None:
        """Stop the fault (no-op for one-shot kinds)."""
        k = self.kind
        if k in _SERIAL_KINDS:
            for inj in self._injectors(sim):
                inj.disable(k)
        elif k == "unplug":
            sim.link.unplugged = False
        elif k == "freeze":
            sim.link.freeze_rx = False
        elif k == "host_killed":
            sim.host_alive = True
            tx, _rx = serial_injectors(sim)
            tx.disable(SerialFault.STUCK)


SERIAL_FAULTS: tuple[FaultSpec, ...] = (
    FaultSpec("serial_garbage", SerialFault.GARBAGE.value,
              {"garbage_rate": 0.02, "garbage_max_len": 8}, BOTH_TARGET,
              "random bytes inserted into both directions (2 % per byte, bursts of 1..8)"),
    FaultSpec("serial_bit_flips", SerialFault.BIT_FLIP.value, {"bit_flip_prob": 0.002},
              BOTH_TARGET, "one bit flipped in 0.2 % of bytes, both directions"),
    FaultSpec("serial_truncation", SerialFault.TRUNCATE.value, {"truncate_prob": 0.1},
              BOTH_TARGET, "the tail of 10 % of writes lost, both directions"),
    FaultSpec("serial_byte_drop", SerialFault.DROP.value, {"drop_prob": 0.005}, BOTH_TARGET,
              "0.5 % of bytes lost, both directions"),
    FaultSpec("disconnect", "unplug", {}, LINK_TARGET, "USB cable unplugged (port disappears)"),
    FaultSpec("silent_board", SerialFault.STUCK.value, {}, RX_TARGET,
              "the board's output never reaches the host"),
    FaultSpec("frozen_feedback", "freeze", {}, RX_TARGET,
              "the board repeats its last STATUS frame unchanged"),
    FaultSpec("pico_reset", "reset", {}, BOARD_TARGET,
              "the Pico resets (mid-move): firmware state lost, plant keeps its position"),
    FaultSpec("encoder_glitch", "glitch", {"counts": 200}, PLANT_TARGET,
              "200 encoder counts (10 mm) gained at once, permanently"),
    FaultSpec("host_killed", "host_killed", {}, HOST_TARGET,
              "the host process dies: nothing more is sent to the board"),
)

SERIAL_FAULTS_BY_NAME: dict[str, FaultSpec] = {f.name: f for f in SERIAL_FAULTS}


def clear_all(sim: LiftLockstep, now: float) -> None:
    """Every non-one-shot lift fault off, and every serial injector on the link cleared."""
    for spec in SERIAL_FAULTS:
        spec.clear(sim, now)
    for filt in (sim.link.tx_filter, sim.link.rx_filter):
        if isinstance(filt, SerialFaultInjector):
            filt.clear()


__all__ = ["BOARD_TARGET", "BOTH_TARGET", "HOST_TARGET", "LINK_TARGET", "PLANT_TARGET",
           "RX_TARGET", "SERIAL_FAULTS", "SERIAL_FAULTS_BY_NAME", "TX_TARGET", "FaultSpec",
           "clear_all", "serial_injectors"]
