"""Emulated AgileX PiPER arms on python-can buses, moving YOR's two arms in one MuJoCo world.

One concept per module:

* :mod:`hil_sim.piper.world` — :class:`ArmWorld`, the device model: one ``MjModel``/``MjData`` of
  YOR in its scene (:func:`hil_sim.scene.build_scene`) shared by both arms, stepped at 1 kHz;
  joint torques in, joint state out, external pushes. No CAN.
* :mod:`hil_sim.piper.arm` — :class:`EmulatedPiper`, one arm's controller: the frames a real
  PiPER accepts (decoded with the host's codec, :mod:`yor_host.hal.piper_frames`), its control
  law (MIT, joint targets, hold, limp when disabled or e-stopped) and the feedback it publishes;
  the emulated behaviour and its assumptions are listed there.
* :mod:`hil_sim.piper.bus` — :class:`EmulatedArms`, both arms and the world with explicit time
  (``step(now_s)``: read both buses, 1 ms ticks, feedback that fell due), and
  :class:`EmulatedArmsThread`, its real-time wrapper.
"""

from hil_sim.piper.arm import (
    ARM_JOINT_LIMITS_DEG,
    ARM_JOINT_LIMITS_RAD,
    DEFAULT_HIGH_SPEED_PERIOD_S,
    DEFAULT_LOW_SPEED_PERIOD_S,
    DEFAULT_STATUS_PERIOD_S,
    DISABLED_DAMPING,
    EmulatedPiper,
    EmulatedPiperStats,
)
from hil_sim.piper.bus import EmulatedArms, EmulatedArmsThread
from hil_sim.piper.world import (
    DEFAULT_LIFT_TRAVEL_M,
    DEFAULT_TIMESTEP_S,
    ArmJoints,
    ArmWorld,
    PiperEmulatorError,
    Push,
)

__all__ = [
    "ARM_JOINT_LIMITS_DEG", "ARM_JOINT_LIMITS_RAD", "DEFAULT_HIGH_SPEED_PERIOD_S",
    "DEFAULT_LIFT_TRAVEL_M", "DEFAULT_LOW_SPEED_PERIOD_S", "DEFAULT_STATUS_PERIOD_S",
    "DEFAULT_TIMESTEP_S", "DISABLED_DAMPING", "ArmJoints", "ArmWorld", "EmulatedArms",
    "EmulatedArmsThread", "EmulatedPiper", "EmulatedPiperStats", "PiperEmulatorError", "Push",
]
