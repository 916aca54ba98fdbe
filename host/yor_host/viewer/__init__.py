"""Looking at the robot: its state, maps, paths and images in a Rerun viewer (``--rerun``).

- :mod:`~yor_host.viewer.rerun_log`: :class:`~yor_host.viewer.rerun_log.RerunLog`, one
  :class:`~yor_host.viewer.rerun_log.ViewFrame` (the runtime's state dict and what goes with it)
  or one simulator ground-truth snapshot logged to a Rerun recording on the ``robot_time``
  timeline (the state's own stamps; the logger reads no clock); where the recording goes
  (``serve``, ``FILE.rrd``, a viewer's URL): :func:`~yor_host.viewer.rerun_log.parse_target`;
  a client's state message as that state dict:
  :func:`~yor_host.viewer.rerun_log.state_from_client`.
- :mod:`~yor_host.viewer.feed`: the thread that samples a running runtime (or the simulator) at
  ~10 Hz and logs it, off the control loops, dropping samples when behind.

Rerun is an optional extra (``pip install 'yor[rerun]'``): the robot runs without it, and
``--rerun`` without it is a one-line error naming that command. docs/viewer.md has the entity
paths.
"""

from yor_host.viewer.rerun_log import RERUN_HINT, RerunMissingError

__all__ = ["RERUN_HINT", "RerunMissingError"]
