"""Lock-step simulation runs shared by a test module, computed in a background process.

The default suite's heaviest fixtures are deterministic lock-step simulations, which never read
the wall clock: the base's fault matrix, the navigation avoid run, the arms' demo. A module
declares each as a :func:`background` job at import; when collection has finished, the jobs of
every module with a selected test are started, in the order their tests will run, on one worker
process (the machine's second core) while this process runs the suite; the module's fixture
then waits for its job's :meth:`Job.result`. The same function with the same arguments and
seeds gives the same figures as a call in the test process: ``YOR_TEST_INLINE=1`` runs every
job in the test process instead (for a debugger, or to compare). Under pytest-xdist (the suite's
default, two workers, each running whole modules) every worker collects every module, so none
starts the pool: a job is computed in the worker that runs its module, when its fixture asks,
while the other worker uses the second core. A job that raises fails the
tests that use it, with the worker's traceback.

The worker is started with ``spawn`` (a fresh interpreter: nothing of this process's threads or
sockets is inherited) and sees this process's environment (the suite's private configuration,
runtime and state directories). Its logging is off: a job's figures are its result.
"""

from __future__ import annotations

import logging
import multiprocessing
import multiprocessing.pool
import os
import sys
from collections.abc import Callable, Iterable
from typing import Any

_JOBS: list[Job] = []
_pool: multiprocessing.pool.Pool | None = None


def _quiet_worker() -> None:
    logging.disable(logging.CRITICAL)


class Job:
    """One background computation: ``fn(*args, **kwargs)`` (both picklable, ``fn`` importable
    by the worker)."""

    def __init__(self, name: str, module: str, fn: Callable[..., Any], args: tuple[Any, ...],
                 kwargs: dict[str, Any]) -> None:
        self.name, self.module = name, module
        self._fn, self._args, self._kwargs = fn, args, kwargs
        self._async: multiprocessing.pool.AsyncResult[Any] | None = None
        self._done = False
        self._value: Any = None

    def submit(self, pool: multiprocessing.pool.Pool) -> None:
        if self._async is None and not self._done:
            self._async = pool.apply_async(self._fn, self._args, self._kwargs)

    def result(self) -> Any:
        """The job's value: waits for the worker, or computes it here if it was never sent."""
        if not self._done:
            if self._async is not None:
                self._value = self._async.get()
            else:
                level = logging.root.manager.disable
                logging.disable(logging.CRITICAL)  # as in the worker
                try:
                    self._value = self._fn(*self._args, **self._kwargs)
                finally:
                    logging.disable(level)
            self._done = True
        return self._value


def background(name: str, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Job:
    """Declare a job at a test module's import; its fixture returns ``job.result()``."""
    module = sys._getframe(1).f_globals.get("__name__", "?")  # the declaring test module
    job = Job(name, module, fn, args, kwargs)
    _JOBS.append(job)
    return job


def start(modules_in_order: Iterable[str]) -> int:
    """Send the jobs of these modules (the order their tests run in) to the worker; returns how
    many were sent (none with ``YOR_TEST_INLINE=1``)."""
    global _pool
    if os.environ.get("YOR_TEST_INLINE") or os.environ.get("PYTEST_XDIST_WORKER"):
        return 0
    order = {m: i for i, m in enumerate(dict.fromkeys(modules_in_order))}
    jobs = sorted((j for j in _JOBS if j.module in order), key=lambda j: order[j.module])
    if not jobs:
        return 0
    if _pool is None:
        _pool = multiprocessing.get_context("spawn").Pool(1, initializer=_quiet_worker)
    for job in jobs:
        job.submit(_pool)
    return len(jobs)


def stop() -> None:
    """End the worker (a job still running is abandoned: its tests did not run)."""
    global _pool
    if _pool is not None:
        _pool.terminate()
        _pool.join()
        _pool = None
