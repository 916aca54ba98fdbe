"""Run a lock-step emulator in real time on a daemon thread (what ``yor sim`` needs).

Every ``period_s`` of ``clock`` it calls ``target.step`` with the elapsed time. When a step falls
behind by more than ``max_lag_s`` the simulated clock slips (counted in ``overruns``) instead of
running an ever longer catch-up. An exception in the target ends the thread and is kept in
``error`` for the owner (never swallowed).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Protocol, Self


class Steppable(Protocol):
    @property
    def time_s(self) -> float: ...

    def step(self, now_s: float) -> None: ...


class RealTimeStepper:
    def __init__(self, target: Steppable, period_s: float, *, name: str,
                 clock: Callable[[], float] = time.monotonic, max_lag_s: float = 0.1) -> None:
        self.target = target
        self.period_s = period_s
        self.name = name
        self.clock = clock
        self.max_lag_s = max_lag_s
        self.overruns = 0
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> Self:
        if self._thread is not None:
            raise RuntimeError(f"{type(self).__name__} already started")
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        wall0 = self.clock()
        sim0 = self.target.time_s
        try:
            while not self._stop.is_set():
                now = self.clock()
                goal = sim0 + (now - wall0)
                if goal - self.target.time_s > self.max_lag_s:
                    self.overruns += 1
                    sim0 -= goal - self.target.time_s - self.max_lag_s
                    goal = sim0 + (now - wall0)
                self.target.step(goal)
                self._stop.wait(max(0.0, self.period_s - (self.clock() - now)))
        except BaseException as exc:  # surfaced to the owner via .error
            self.error = exc
            raise
