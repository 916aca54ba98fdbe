"""Kinematics, a foundation: SE(2) value types, the swerve base's kinematics and wheel odometry.

- :mod:`~yor_host.kinematics.se2`: ``SE2`` poses, ``Twist2d``, ``wrap_angle``.
- :mod:`~yor_host.kinematics.swerve`: ``ChassisSpeeds`` (the base's one command and velocity type),
  module states, ``SwerveKinematics``, the per-module steps, the paper's eq. 1 adapter, YOR's
  base geometry.
- :mod:`~yor_host.kinematics.odometry`: SE(2) odometry from module position deltas.

Pure Python, REP-103 frame, SI units; imports only :mod:`yor_host.core`.
"""
