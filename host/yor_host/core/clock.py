"""Time for the runners: the one clock protocol and the real clock.

Control code never reads a clock: it receives ``now``. The runners (drivers' blocking clients,
fixed-rate loops, tools) take a :class:`Clock`, so the same code runs against :class:`RealClock`
on the robot and against the lock-step simulator's clock, which has the same two calls.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    """Monotonic seconds and a sleep that lets that time pass."""

    def now(self) -> float: ...

    def sleep(self, dt_s: float) -> None: ...


class RealClock:
    """Monotonic seconds; ``sleep`` really sleeps."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, dt_s: float) -> None:
        time.sleep(max(0.0, dt_s))
