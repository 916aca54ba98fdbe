"""Foundations every other layer stands on, importing nothing of the project above them.

- :mod:`yor_host.core.errors`: :class:`~yor_host.core.errors.YorError`, the root of every error the
  project raises, with the configuration, protocol, device and refusal errors below it.
- :mod:`yor_host.core.clock`: the one ``Clock`` protocol and the real clock.
- :mod:`yor_host.core.resources`: the one resolver for package data and the robot's configuration
  directory.
- :mod:`yor_host.core.changes`: :class:`~yor_host.core.changes.Change`, the one record of a value a
  limit, a clamp or an encoder changed before it was sent.
"""
