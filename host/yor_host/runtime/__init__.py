"""Runners that own time on the robot: the real-time fixed-rate loop, the single-instance lock and
clean shutdown on SIGINT/SIGTERM.

Control code stays step functions with explicit ``now`` (docs/architecture.md, principle 2); this
package is where the wall clock, threads, sleeping and signals live.

- :mod:`yor_host.runtime.loop`: :class:`FixedRateLoop` (absolute deadlines, overrun counting
  without bursts, period and step-time statistics, exceptions in a step counted and reported).
- :mod:`yor_host.runtime.lock`: :class:`SingleInstanceLock` (one ``yor supervise`` per user).
- :mod:`yor_host.runtime.signals`: :class:`ShutdownSignals` (SIGINT/SIGTERM set an event).
- :mod:`yor_host.runtime.robot`: the robot's wiring (:func:`build_wiring`: every subsystem under
  ONE supervisor, the one place it is built) and :class:`RobotRuntime` (the devices opened and
  retried, a loop per rate, ``state()``), which ``yor supervise`` runs.
- :mod:`yor_host.runtime.devices`: :class:`ReconnectingBus` (a CAN bus missing at start or
  dropping out, reopened in the background).
- :mod:`yor_host.runtime.endpoints`: where the devices are (configuration, or a running
  ``yor sim``'s endpoints file for ``yor supervise --sim``).
"""
