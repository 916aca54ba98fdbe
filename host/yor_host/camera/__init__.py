"""The ZED 2i head camera's process (``yor camera``): the SDK's tracked pose, depth clouds and
images onto the robot's network interface, as ``yor sim`` sends its simulated ones.

- :mod:`~yor_host.camera.source`: what a camera gives the process (:class:`CameraSource`, one
  :class:`Grab` per frame); the ZED SDK implements it in :mod:`~yor_host.camera.zed`, the only
  module that imports ``pyzed``.
- :mod:`~yor_host.camera.frames`: pure conversions (the SDK's REP-103 frames to the map and
  optical frames, the mount, tracking state to pose quality, cloud cropping and decimation,
  images).
- :mod:`~yor_host.camera.process`: the loop (rates, tracking loss, reconnect, status lines).

An app-level process like ``yor supervise`` (scripts/import_graph.py): it talks to the runtime
only through ``yor_client``, the network interface's client.
"""
