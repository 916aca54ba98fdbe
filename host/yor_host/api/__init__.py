"""The robot's network interface (app layer): the server and its link to the running robot.

- :mod:`~yor_host.api.link`: :class:`~yor_host.api.link.SupervisorLink`, the thin handle on the
  runtime's supervisor, clock and lock that the server calls.
- :mod:`~yor_host.api.server`: :class:`~yor_host.api.server.ApiServer`, the ZeroMQ sockets
  (requests, state, e-stop), the leases and CURVE authentication.
- :mod:`~yor_host.api.keys`: the CURVE keys (``yor keys``).

The wire format is ``yor_client.messages`` (one definition, shipped in both distributions); its
``MessageError`` is wrapped into :class:`yor_host.core.errors.ProtocolError` here
(:class:`~yor_host.api.server.WireError`). docs/api.md describes every message.
"""
