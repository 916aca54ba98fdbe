"""A real-time fixed-rate loop: absolute deadlines, overruns counted and skipped, never a burst.

Iteration ``n`` is due at ``t0 + n * period_s`` on ``time.monotonic``; the loop sleeps until that
deadline, calls ``step(now)`` with the time it woke, and goes on to the next deadline. Deadlines
are computed from the start time and an integer index, so rounding never accumulates into drift.

When a step ends after the next deadline has passed, that iteration is an *overrun*: it is
counted, the deadlines that went by are counted as *missed*, and the loop waits for the first
deadline still in the future. It does not run the missed iterations back to back (a burst of
commands at the wrong times is worse than a late one, and the step functions take ``now``
anyway).

An exception raised by ``step`` is caught, counted, logged and handed to ``on_error`` (the
supervisor makes that the safety stop); the loop keeps running. An exception escaping the loop
machinery itself (or ``on_error``) is logged, recorded in ``failure`` and also handed to
``on_error``: the thread never dies silently, and :attr:`FixedRateLoop.alive` and
:meth:`FixedRateLoop.heartbeat_age_s` let a watchdog see a loop that stopped.
"""

from __future__ import annotations

import ctypes
import functools
import logging
import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Final

import numpy as np

log = logging.getLogger(__name__)

DEFAULT_WINDOW: Final[int] = 10_000
"""Samples kept for the period and step-time percentiles (50 s at 200 Hz)."""

ERROR_LOG_EVERY: Final[int] = 100
"""After the first few, log one step exception in this many (all are counted)."""

_ERROR_LOG_FIRST: Final[int] = 5
_SHORT_SLEEP_S: Final[float] = 0.05  # waits up to this long use time.sleep, longer the event


@dataclass(frozen=True)
class LoopStats:
    """What a loop did so far. Times in seconds; percentiles over the last ``samples`` periods.

    ``period_*`` is the time between the starts of consecutive steps (what a controller sees),
    ``step_*`` the time a step took. ``overruns`` counts iterations whose step ended after the
    next deadline; ``missed_deadlines`` the deadlines skipped because of them (a step taking 3.5
    periods is one overrun and 3 missed deadlines). ``iterations + missed_deadlines`` is the
    number of deadlines that went by. Percentiles are ``nan`` before there is a sample.
    """

    name: str
    target_period_s: float
    iterations: int
    overruns: int
    missed_deadlines: int
    errors: int
    samples: int
    period_p50_s: float
    period_p99_s: float
    period_max_s: float
    step_p50_s: float
    step_p99_s: float
    step_max_s: float
    running: bool
    last_error: str

    def to_dict(self) -> dict[str, object]:
        """JSON-ready (``nan`` becomes ``None``)."""
        out: dict[str, object] = {}
        for key, value in asdict(self).items():
            out[key] = None if isinstance(value, float) and not math.isfinite(value) else value
        return out


def set_os_thread_name(name: str) -> None:
    """Name the calling thread at the OS level (Linux ``comm``, 15 bytes: ``top -H``, ``ps -L``,
    ``/proc/<pid>/task/<tid>/comm``), which Python 3.11's threading does not do. Best effort."""
    libc = _libc()
    if libc is not None:
        libc.prctl(15, name.encode("utf-8", "replace")[:15], 0, 0, 0)  # PR_SET_NAME


@functools.cache
def _libc() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl  # noqa: B018  (present on Linux; AttributeError elsewhere)
    except (OSError, AttributeError):
        return None
    return libc


def percentile(sorted_values: Sequence[float], q: float) -> float:
    """Nearest-rank percentile (``q`` in 0..100) of an already sorted sequence; nan when empty."""
    n = len(sorted_values)
    if n == 0:
        return math.nan
    rank = math.ceil(q / 100.0 * n)
    return sorted_values[min(n - 1, max(0, rank - 1))]


def order_statistics(values: Sequence[float], qs: Sequence[float]) -> list[float]:
    """:func:`percentile` of ``values`` (unsorted) at each of ``qs``, by partial ordering
    (``numpy.partition``: the same values as sorting, in linear time); nan when empty."""
    n = len(values)
    if n == 0:
        return [math.nan] * len(qs)
    ks = [min(n - 1, max(0, math.ceil(q / 100.0 * n) - 1)) for q in qs]
    ranked = np.partition(np.asarray(values, dtype=np.float64), sorted(set(ks)))
    return [float(ranked[k]) for k in ks]


class FixedRateLoop:
    """Call ``step(now)`` every ``period_s`` seconds, in its own thread (``start``/``stop``) or in
    the calling thread (``run``).

    ``clock`` and ``sleep`` are injectable for tests (a fake clock whose sleep advances it makes
    the loop deterministic). By default a wait of up to 50 ms is ``time.sleep`` and a longer one
    waits on the stop event, so ``stop()`` takes effect within max(50 ms, one step).
    ``on_error(exc)`` is called (in the loop's thread) for every exception a step raises.
    """

    def __init__(
        self,
        name: str,
        period_s: float,
        step: Callable[[float], None],
        clock: Callable[[], float] = time.monotonic,
        *,
        sleep: Callable[[float], None] | None = None,
        on_error: Callable[[BaseException], None] | None = None,
        window: int = DEFAULT_WINDOW,
        daemon: bool = True,
    ) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"loop {name!r}: period_s must be a positive number, got {period_s}")
        if window < 1:
            raise ValueError(f"loop {name!r}: window must be at least 1, got {window}")
        self.name = name
        self.period_s = float(period_s)
        self._step = step
        self._clock = clock
        self._stop = threading.Event()
        self._sleep = sleep if sleep is not None else self._wait
        self.on_error = on_error
        self.daemon = daemon
        self._lock = threading.Lock()
        self._periods: deque[float] = deque(maxlen=window)
        self._steps: deque[float] = deque(maxlen=window)
        self._iterations = 0
        self._overruns = 0
        self._missed = 0
        self._errors = 0
        self._last_error = ""
        self._last_start = math.nan
        self._heartbeat = math.nan
        self._running = False
        self._thread: threading.Thread | None = None
        self.failure: BaseException | None = None
        """An exception that ended the loop (not a step's: those are caught and counted)."""

    # -- control -------------------------------------------------------------------------------
    def start(self) -> None:
        """Run the loop in a new thread named after the loop. A loop runs once at a time."""
        with self._lock:
            if self._running or (self._thread is not None and self._thread.is_alive()):
                raise RuntimeError(f"loop {self.name!r} is already running")
            self._stop.clear()
            self._thread = threading.Thread(target=self._thread_main, name=self.name,
                                            daemon=self.daemon)
            self._running = True
        self._thread.start()

    def stop(self, timeout: float | None = 1.0) -> bool:
        """Ask the loop to end after the current step; wait up to ``timeout`` s for its thread.

        True when the loop is no longer running. Safe to call more than once, and from the
        loop's own step (it then only asks, and returns False: the loop ends after the step).
        Not from a signal handler (it joins a thread): set an event there (ShutdownSignals)
        and stop the loop from the main thread.
        """
        self._stop.set()
        thread = self._thread
        if thread is None or thread is threading.current_thread():
            return not self._running
        thread.join(timeout)
        return not thread.is_alive()

    @property
    def alive(self) -> bool:
        """True while the loop runs (in its thread or in ``run``)."""
        return self._running

    @property
    def thread_id(self) -> int | None:
        """The OS thread id of the loop's thread (None before ``start``): for per-thread CPU."""
        thread = self._thread
        return thread.native_id if thread is not None else None

    @property
    def stop_requested(self) -> bool:
        return self._stop.is_set()

    def heartbeat_age_s(self, now: float) -> float:
        """Seconds since the last step ended (inf before the first): a watchdog's input."""
        beat = self._heartbeat
        return math.inf if math.isnan(beat) else now - beat

    def run(self, max_iterations: int | None = None) -> None:
        """Run in the calling thread until ``stop()`` (or ``max_iterations`` steps)."""
        with self._lock:
            if self._running and self._thread is not threading.current_thread():
                raise RuntimeError(f"loop {self.name!r} is already running")
            self._running = True
        try:
            self._loop(max_iterations, reraise=True)
        finally:
            with self._lock:
                self._running = False

    # -- statistics ----------------------------------------------------------------------------
    def stats(self) -> LoopStats:
        """The counters and the window's percentiles. The window is copied under the loop's
        lock (a C-level copy, tens of microseconds for 10 000 samples) and ranked outside it,
        so the loop is never held up by a reader."""
        with self._lock:
            periods = list(self._periods)
            steps = list(self._steps)
            counters = (self._iterations, self._overruns, self._missed, self._errors,
                        self._running, self._last_error)
        iterations, overruns, missed, errors, running, last_error = counters
        p50, p99, pmax = order_statistics(periods, (50, 99, 100))
        s50, s99, smax = order_statistics(steps, (50, 99, 100))
        return LoopStats(
            name=self.name,
            target_period_s=self.period_s,
            iterations=iterations,
            overruns=overruns,
            missed_deadlines=missed,
            errors=errors,
            samples=len(periods),
            period_p50_s=p50,
            period_p99_s=p99,
            period_max_s=pmax,
            step_p50_s=s50,
            step_p99_s=s99,
            step_max_s=smax,
            running=running,
            last_error=last_error,
        )

    # -- internals -----------------------------------------------------------------------------
    def _wait(self, dt_s: float) -> None:
        # time.sleep wakes a little more precisely (measured p99 jitter ~20 us vs ~90 us at
        # 200 Hz); a long wait goes through the stop event so stop() is prompt.
        if dt_s <= _SHORT_SLEEP_S:
            time.sleep(dt_s)
        else:
            self._stop.wait(dt_s)

    def _thread_main(self) -> None:
        set_os_thread_name(self.name)
        try:
            self._loop(None, reraise=False)  # logged, recorded and reported: nothing to add
        finally:
            with self._lock:
                self._running = False

    def _loop(self, max_iterations: int | None, reraise: bool) -> None:
        try:
            self._iterate(max_iterations)
        except BaseException as exc:  # the machinery itself failed: say so, loudly
            self.failure = exc
            log.critical("loop %s ended by an exception outside its step: %r", self.name, exc,
                         exc_info=True)
            self._report(exc)
            if reraise and not isinstance(exc, Exception):
                raise  # KeyboardInterrupt / SystemExit in run(): let the caller see it

    def _iterate(self, max_iterations: int | None) -> None:
        # Everything the loop touches per iteration is bound once: after each sleep it runs on
        # a cold CPU (other threads and processes ran meanwhile), where every attribute lookup
        # counts (an empty 200 Hz loop here: ~85 -> ~75 us of thread CPU per iteration).
        period = self.period_s
        clock = self._clock
        sleep = self._sleep
        is_set = self._stop.is_set
        step = self._step
        lock = self._lock
        add_period = self._periods.append
        add_step = self._steps.append
        floor = math.floor
        t0 = clock()
        index = 0  # deadline of the coming step: t0 + index * period
        done = 0
        while not is_set():
            if max_iterations is not None and done >= max_iterations:
                return
            deadline = t0 + index * period
            now = clock()
            if now < deadline:
                sleep(deadline - now)
                if is_set():
                    return
                now = clock()
                if now < deadline:  # woke early (a short sleep): wait again, do not step early
                    continue
            try:
                step(now)
            except Exception as exc:  # counted and reported; the loop keeps running
                self._step_failed(exc)
            end = clock()
            done += 1
            # The first deadline strictly after the step's end (never one already passed).
            late = floor((end - t0) / period) - index
            if late < 0:
                late = 0
            with lock:
                self._iterations += 1
                last = self._last_start
                if last == last:  # not NaN: a period since the previous step's start
                    add_period(now - last)
                self._last_start = now
                add_step(end - now)
                if late > 0:
                    self._overruns += 1
                    self._missed += late
                self._heartbeat = end
            index += late + 1

    def _step_failed(self, exc: Exception) -> None:
        with self._lock:
            self._errors += 1
            count = self._errors
            self._last_error = f"{type(exc).__name__}: {exc}"
        if count <= _ERROR_LOG_FIRST or count % ERROR_LOG_EVERY == 0:
            log.error("loop %s: step raised (error %d): %r", self.name, count, exc,
                      exc_info=exc)
        self._report(exc)

    def _report(self, exc: BaseException) -> None:
        callback = self.on_error
        if callback is None:
            return
        try:
            callback(exc)
        except Exception as cb_exc:  # a failing handler must not end the loop either
            with self._lock:
                self._errors += 1
                self._last_error = f"on_error raised {type(cb_exc).__name__}: {cb_exc}"
            log.critical("loop %s: on_error raised %r", self.name, cb_exc, exc_info=cb_exc)
