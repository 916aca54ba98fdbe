"""Navigation: the base's pose, maps, planning and tracking, between the sensors and the supervisor.

- :mod:`~yor_host.nav.fusion`: wheel odometry and the SLAM pose in one extended Kalman filter,
  latency-compensated.
- :mod:`~yor_host.nav.mapping`: the voxel map, floor estimation, the occupancy grid, the inflated
  cost map and the live local cost map fused into it.
- :mod:`~yor_host.nav.planner`: weighted A* on the cost map, path checks, event-driven replanning.
- :mod:`~yor_host.nav.tracker`: Pure Pursuit on the holonomic base, ``move_to`` and docking.
- :mod:`~yor_host.nav.navigator`: goals in, base velocity commands out.
- :mod:`~yor_host.nav.stack`: ``NavStack``, the one object the robot (or the simulator) feeds with
  odometry, SLAM poses and depth clouds; its base commands go to the supervisor as the navigation
  source, never to a driver.
- :mod:`~yor_host.nav.render`: pictures of the maps (PNG).

Swerve kinematics, SE(2) types and wheel odometry are foundations in :mod:`yor_host.kinematics`;
the navigation parameters are ``[nav]`` in the configuration (:mod:`yor_host.config`). Everything
here is in the REP-103 frame (x forward, y left, yaw counter-clockwise seen from above), SI units,
step functions with explicit time: nothing reads a clock. The layering: ``docs/architecture.md``.
"""
