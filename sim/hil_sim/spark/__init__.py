"""Emulated REV SPARK MAX / SPARK Flex controllers on a python-can bus, driving the swerve plant.

One concept per module:

* :mod:`hil_sim.spark.params` — a controller's parameter table (REV's list and defaults,
  volatile and persisted copies, checked writes answered with the host's result codes);
* :mod:`hil_sim.spark.node` — :class:`EmulatedSpark`, the controller as the bus sees it (frames
  in and out through the host's codec, enable by heartbeat, statuses, faults, firmware 24.x);
* :mod:`hil_sim.spark.motor` — the device model (setpoints, PID, smart current limit, encoders)
  that turns sensor readings into the motor's voltage;
* :mod:`hil_sim.spark.base` — :class:`EmulatedBase`, the eight controllers of ``base.toml`` on
  one bus bound to the plant's motors, and :class:`EmulatedBaseThread` for real time.
"""

from hil_sim.spark.base import ControllerKey, EmulatedBase, EmulatedBaseThread
from hil_sim.spark.motor import DEFAULT_CONTROL_PERIOD_S, ControlType, MotorController, MotorSensors
from hil_sim.spark.node import (
    DEFAULT_FIRMWARE,
    DEFAULT_HEARTBEAT_TIMEOUT_S,
    MOTOR_INTERFACE,
    PRIMARY_SENSOR_TYPE,
    EmulatedSpark,
)
from hil_sim.spark.params import PRODUCT_ID, ParameterTable

__all__ = [
    "DEFAULT_CONTROL_PERIOD_S", "DEFAULT_FIRMWARE", "DEFAULT_HEARTBEAT_TIMEOUT_S",
    "MOTOR_INTERFACE", "PRIMARY_SENSOR_TYPE", "PRODUCT_ID",
    "ControlType", "ControllerKey", "EmulatedBase", "EmulatedBaseThread", "EmulatedSpark",
    "MotorController", "MotorSensors", "ParameterTable",
]
