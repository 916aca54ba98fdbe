"""The arms' control on the host, above the safety layer: every command still reaches a PiPER only
through the supervisor's arm subsystem (:mod:`yor_host.safety.arm`).

- :mod:`~yor_host.arm.model`: YOR's MuJoCo model — gravity torques g(q), end-effector poses
  relative to the top of the lift, self-collision. It loads the robot's own MJCF, package data of
  this package (``yor_host/data/models/yor.xml``: the robot alone, no scene); the simulator attaches
  the same file to its room (``hil_sim.scene``), so the host's gravity compensation and the
  simulated physics agree by construction. It needs the ``mujoco`` wheel, not the simulator.
- :mod:`~yor_host.arm.ik`: Mink differential IK for EE targets relative to the lift top.
- :mod:`~yor_host.arm.trajectory`: Ruckig joint trajectories within the joint limits.
- :mod:`~yor_host.arm.stiffness`: the 200 Hz joint stiffness law with gravity feed-forward, as
  PiPER MIT commands.
- :mod:`~yor_host.arm.controller`: the per-arm controller the arm subsystem steps (plan, hold,
  task targets through IK).
- :mod:`~yor_host.arm.setup`: the arms' host side built from ``[arms]`` (drivers, controllers,
  subsystems, supervisor); :mod:`~yor_host.arm.session`: the park-and-disable session
  (``yor arms park``).
"""
