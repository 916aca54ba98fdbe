"""Fault injection and taps for the simulator: deterministic, seeded, switchable at run time.

One concept per module:

* :mod:`hil_sim.faults.serial` — ``SerialFaultInjector``: faults on a byte stream (garbage, bit
  flips, truncation, drops, a stuck line, duplicates);
* :mod:`hil_sim.faults.canbus` — ``FaultyBus``: a python-can bus wrapped with loss, delay,
  duplication, reordering, corruption, bus-off and silenced IDs;
* :mod:`hil_sim.faults.tap` — ``TapBus``: a pass-through bus that records every frame sent;
* :mod:`hil_sim.faults.lift` — ``FaultSpec`` and ``SERIAL_FAULTS``: the lift faults ``yor
  faults`` runs against a ``LiftLockstep``.
"""

from hil_sim.faults.canbus import CanDirectionStats, CanFaults, CanFaultStats, FaultyBus, Silence
from hil_sim.faults.lift import (
    SERIAL_FAULTS,
    SERIAL_FAULTS_BY_NAME,
    FaultSpec,
    clear_all,
    serial_injectors,
)
from hil_sim.faults.serial import (
    SerialFault,
    SerialFaultInjector,
    SerialFaultParams,
    SerialFaultStats,
)
from hil_sim.faults.tap import TapBus

__all__ = [
    "SERIAL_FAULTS", "SERIAL_FAULTS_BY_NAME", "CanDirectionStats", "CanFaultStats", "CanFaults",
    "FaultSpec", "FaultyBus", "SerialFault", "SerialFaultInjector", "SerialFaultParams",
    "SerialFaultStats", "Silence", "TapBus", "clear_all", "serial_injectors",
]
