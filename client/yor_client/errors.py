"""The client distribution's one error root, :class:`ClientError`, mirroring the robot's names.

``yor_client`` installs on a workstation without the robot's package, so it cannot derive from
``yor_host.core.errors``. Its errors mirror the robot's families instead:

- :class:`MessageError` (a :class:`ValueError`): bytes that do not decode as a message, or a value
  that cannot be sent — the counterpart of ``yor_host.core.errors.ProtocolError``. ``field`` names
  the field (``$.q`` style paths are reduced to ``q``), ``limit`` the rule it broke.
  :class:`StaleError` and :class:`ReplayError` are its refusals of old and repeated commands.
- :class:`RefusedError`: the robot answered "refused" (its subsystem, field, value and limit) —
  the counterpart of ``yor_host.core.errors.CommandError``.
- :class:`ClientTimeout` (a :class:`TimeoutError`): no answer within the time waited; names the
  request and the time.

On the robot, ``yor_host.api`` wraps a :class:`MessageError` into ``ProtocolError`` (keeping
``field`` and ``limit``), so the robot still has one root (``YorError``) and the workstation one
(``ClientError``).
"""

from __future__ import annotations


class ClientError(Exception):
    """The root of every error ``yor_client`` raises on purpose."""


class MessageError(ClientError, ValueError):
    """A message that does not decode, or a value that cannot be encoded: names field and limit."""

    def __init__(self, field: str, limit: str, value: object = None) -> None:
        self.field = field
        self.limit = limit
        self.value = value
        shown = "" if value is None else f" = {_short(value)}"
        super().__init__(f"{field}{shown} refused: {limit}")


class StaleError(MessageError):
    """A command whose client stamp is older than the limit relative to its lease's last."""


class ReplayError(MessageError):
    """A command whose sequence number is not above its lease's last (a replay or duplicate)."""


class RefusedError(ClientError):
    """The robot refused a request: ``subsystem``, ``field``, ``value`` and ``limit`` say why."""

    def __init__(self, request: str, subsystem: str, field: str, value: str, limit: str,
                 message: str = "") -> None:
        self.request = request
        self.subsystem = subsystem
        self.field = field
        self.value = value
        self.limit = limit
        where = ".".join(p for p in (subsystem, field) if p)
        text = message or f"{where} = {value} refused: {limit}"
        super().__init__(f"{request}: {text}")


class ClientTimeout(ClientError, TimeoutError):  # noqa: N818  (reads as the condition)
    """No reply within the time waited."""

    def __init__(self, request: str, waited_s: float, endpoint: str = "", *,
                 states_seen: int = 0) -> None:
        self.request = request
        self.waited_s = waited_s
        self.states_seen = states_seen
        at = f" from {endpoint}" if endpoint else ""
        if states_seen:  # a wait on the state stream: it flowed, the condition never held
            super().__init__(f"{request}: not reached within {waited_s:.3f} s "
                             f"({states_seen} states{at} seen, none of them had it)")
        else:
            super().__init__(f"{request}: no reply{at} within {waited_s:.3f} s")


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
