"""The one record of a value changed before it was sent (by a cap, a rate limit, an encoder).

Every layer that changes a value on its way to a wire reports it with a :class:`Change`, so the
supervisor's report, a driver's clamp log and the CLI's output read the same way.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Change:
    """One field a limit changed: what was requested, what is sent, and the limit that did it.

    ``limit`` names the limit and its value (e.g. ``"lift.speed_max_mps = 0.035"`` or
    ``"range -2.618..2.618 rad"``); ``joint`` is 1..6 for an arm's per-joint field, else None.
    """

    field: str
    requested: float
    sent: float
    limit: str
    joint: int | None = None

    def __str__(self) -> str:
        where = f"joint {self.joint} " if self.joint is not None else ""
        return f"{where}{self.field}: {self.requested:g} -> {self.sent:g} ({self.limit})"
