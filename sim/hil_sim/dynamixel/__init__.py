"""Emulated Dynamixel X-series servos on a pseudo-terminal, speaking Protocol 2.0.

One concept per module:

* :mod:`hil_sim.dynamixel.protocol` — packets on the wire (header, stuffing, CRC, instruction and
  error numbers) and a parser that resynchronises after damage;
* :mod:`hil_sim.dynamixel.table` — a model's control table (items, defaults, ranges);
* :mod:`hil_sim.dynamixel.servo` — :class:`EmulatedServo`, one servo's table behaviour, protections
  and the jaw on its shaft (:class:`JawModel`);
* :mod:`hil_sim.dynamixel.bus` — :class:`EmulatedDynamixelBus`, the servos behind one U2D2: the
  pty, its thread and the instructions (unicast and broadcast).
"""

from hil_sim.dynamixel.bus import BusStats, EmulatedDynamixelBus
from hil_sim.dynamixel.servo import EmulatedServo, JawModel

__all__ = ["BusStats", "EmulatedDynamixelBus", "EmulatedServo", "JawModel"]
