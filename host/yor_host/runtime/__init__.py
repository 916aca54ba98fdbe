"""Runners that own time on the robot: the real-time fixed-rate loop, the single-instance lock and
clean shutdown on SIGINT/SIGTERM.

Control code stays step functions with explicit ``now`` (docs/architecture.md, principle 2); this
package is where the wall clock, threads, sleeping and signals live.

- :mod:`yor_host.runtime.loop`: :class:`FixedRateLoop` (absolute deadlines, overrun counting
  without bursts, period and step-time statistics, exceptions in a step counted and reported).
- :mod:`yor_host.runtime.lock`: :class:`SingleInstanceLock` (one ``yor supervise`` per user).
- :mod:`yor_host.runtime.signals`: :class:`ShutdownSignals` (SIGINT/SIGTERM set an event).
"""
