"""The gripper's errors (one root: :class:`GripperError`, a
:class:`~yor_host.core.errors.DeviceError`); re-exported by :mod:`yor_host.hal.gripper`."""

from __future__ import annotations

from yor_host.core.errors import DeviceError


class GripperError(DeviceError):
    """A gripper operation failed; the message says why and what to check."""


class GripperPortError(GripperError):
    """The serial port (the U2D2) could not be opened or failed."""


class GripperTimeoutError(GripperError):
    """The servo did not answer (wrong ID or baud rate, no power, unplugged bus)."""


class GripperCommError(GripperError):
    """Replies arrived corrupt (CRC errors, truncated packets) on every try."""


class GripperModelError(GripperError):
    """The servo's model is unknown or cannot do what the gripper needs."""


class GripperRefusedError(GripperError):
    """The servo answered with an error in its status packet (range, limit, access...).

    A device error, not a :class:`~yor_host.core.errors.RefusedError`: the servo refused a
    request on its bus; nothing on the host refused a command before it was sent."""

    def __init__(self, message: str, error: int) -> None:
        super().__init__(message)
        self.error = error


class GripperHardwareError(GripperError):
    """The servo latched a hardware error (torque is off until a reboot)."""

    def __init__(self, message: str, flags: tuple[str, ...]) -> None:
        super().__init__(message)
        self.flags = flags
