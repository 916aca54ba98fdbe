"""One error root: every exception the project raises on purpose derives from :class:`YorError`.

A caller that must stay up (the CLI, the robot's runtime, a network server) catches ``YorError``;
a caller that cares about the kind catches one of the four families below it. Each family also
derives from the builtin a Python caller would expect (``ValueError`` for bad values,
``RuntimeError`` for a device or tool that failed, ``FileNotFoundError`` for a missing resource),
so ``except ValueError`` keeps working where it is the natural reading.

- :class:`ConfigError`: a configuration value, table or file is wrong; names the key and the limit.
- :class:`ProtocolError`: bytes on a wire (a frame, a message, a spec file) do not decode, or a
  value cannot be encoded into its field.
- :class:`DeviceError`: a device is missing, silent, refuses, or reports a fault.
- :class:`RefusedError`: a command or target refused before any motion, naming the field and the
  limit (non-finite, out of range, unreachable, not allowed in this state).
  :class:`UnreachableError` is the refusal of a target no IK solution or plan reaches.
- :class:`ToolError`: an external program the project drives (mpy-cross, mpremote) is missing or
  failed.
- :class:`ResourceNotFoundError`: a package data file or configuration file is not where the
  resolver looked; names every place it looked.
"""

from __future__ import annotations


class YorError(Exception):
    """The root of every error the project raises on purpose."""


class ConfigError(YorError, ValueError):
    """A configuration problem: ``problems`` lists (key, message) pairs; ``key`` is the first."""

    def __init__(self, problems: list[tuple[str, str]], source: str = "") -> None:
        self.problems = list(problems)
        self.source = source
        self.key = problems[0][0] if problems else ""
        text = "; ".join(message for _, message in self.problems)
        super().__init__(f"{source}: {text}" if source else text)


class ProtocolError(YorError, ValueError):
    """Bytes that do not decode as their wire format says, or a value that cannot be encoded."""


class DeviceError(YorError, RuntimeError):
    """A device is missing, silent, refuses a request, or reports a fault."""


class RefusedError(YorError, ValueError):
    """A command or target refused before any driver saw it."""


class CommandError(RefusedError):
    """A command a subsystem refused before any driver saw it; ``field`` and ``limit`` say why."""

    def __init__(self, subsystem: str, field: str, value: object, limit: str) -> None:
        self.subsystem = subsystem
        self.field = field
        self.value = value
        self.limit = limit
        super().__init__(f"{subsystem}.{field} = {value!r} refused: {limit}")


class UnreachableError(RefusedError):
    """A target no IK solution or plan reaches: how far the best attempt stayed, and why."""

    def __init__(self, message: str, *, pos_err_m: float, rot_err_rad: float,
                 reason: str) -> None:
        self.pos_err_m = pos_err_m
        self.rot_err_rad = rot_err_rad
        self.reason = reason
        super().__init__(message)


class ToolError(YorError, RuntimeError):
    """An external program the project drives is missing or failed."""


class ResourceNotFoundError(YorError, FileNotFoundError):
    """A package data or configuration file was not found; the message names where it looked."""
