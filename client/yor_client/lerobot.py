"""YOR in LeRobot's ``Robot`` interface shape, without importing LeRobot or torch.

A policy written against LeRobot's ``Robot`` (``observation_features``, ``action_features``,
``connect``, ``get_observation``, ``send_action``, ``disconnect``) drives YOR through the network
interface with :class:`YorRobot`. Features are flat names with float values (LeRobot's
convention for motors): ``arm_left.q0`` … ``arm_left.q5`` (rad), ``gripper_left.position_rad``,
``lift.height_m``, ``base.x_m`` / ``base.y_m`` / ``base.yaw_rad`` (odometry) as observations;
the same arm, gripper and lift names plus ``base.vx_mps`` / ``base.vy_mps`` /
``base.omega_radps`` as actions. An action may carry any subset: each subsystem whose keys are
all present gets one command, and ``send_action`` returns what was sent.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from yor_client.client import RobotClient
from yor_client.errors import ClientError

__all__ = ["YorRobot"]

ARMS = ("left", "right")
SUBSYSTEMS = ("base", "lift", "arm_left", "arm_right", "gripper_left", "gripper_right")


def _arm_keys(side: str) -> list[str]:
    return [f"arm_{side}.q{i}" for i in range(6)]


class YorRobot:
    """LeRobot's ``Robot`` shape over a :class:`RobotClient` (a lease as ``source``)."""

    name = "yor"

    def __init__(self, client: RobotClient, *, source: str = "policy",
                 subsystems: Sequence[str] = SUBSYSTEMS, grip_current_ma: float = 300.0) -> None:
        self.client = client
        self.source = source
        self.subsystems = tuple(subsystems)
        self.grip_current_ma = grip_current_ma
        self._connected = False

    # -- features ------------------------------------------------------------------------------
    @property
    def observation_features(self) -> dict[str, type]:
        keys = ["lift.height_m", "base.x_m", "base.y_m", "base.yaw_rad"]
        for side in ARMS:
            keys += [*_arm_keys(side), f"gripper_{side}.position_rad"]
        return dict.fromkeys(keys, float)

    @property
    def action_features(self) -> dict[str, type]:
        keys: list[str] = []
        if "base" in self.subsystems:
            keys += ["base.vx_mps", "base.vy_mps", "base.omega_radps"]
        if "lift" in self.subsystems:
            keys.append("lift.height_m")
        for side in ARMS:
            if f"arm_{side}" in self.subsystems:
                keys += _arm_keys(side)
            if f"gripper_{side}" in self.subsystems:
                keys.append(f"gripper_{side}.position_rad")
        return dict.fromkeys(keys, float)

    # -- life cycle ----------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._connected

    @property
    def is_calibrated(self) -> bool:
        return True  # the robot's own configuration holds its calibration

    def calibrate(self) -> None:
        """Nothing to do from a client: calibration is the robot's configuration."""

    def configure(self) -> None:
        """Nothing to do from a client: the robot configures its devices itself."""

    def connect(self, calibrate: bool = True) -> None:
        self.client.connect()
        self.client.acquire(self.source, self.subsystems)
        self._connected = True

    def disconnect(self) -> None:
        if not self._connected:
            return
        try:
            self.client.stop()
            self.client.release()
        finally:
            self.client.close()
            self._connected = False

    # -- data ----------------------------------------------------------------------------------
    def get_observation(self) -> dict[str, Any]:
        if not self._connected:
            raise ClientError("YorRobot is not connected: call connect()")
        s = self.client.state()
        obs: dict[str, Any] = dict.fromkeys(self.observation_features, float("nan"))
        if s.lift is not None:
            obs["lift.height_m"] = s.lift.height_m
        if s.base is not None:
            obs["base.x_m"], obs["base.y_m"] = s.base.odom.x_m, s.base.odom.y_m
            obs["base.yaw_rad"] = s.base.odom.yaw_rad
        for side in ARMS:
            arm = s.arms.get(side)
            if arm is not None:
                for i, k in enumerate(_arm_keys(side)):
                    obs[k] = float(arm.q[i])
            grip = s.grippers.get(side)
            if grip is not None:
                obs[f"gripper_{side}.position_rad"] = grip.position_rad
        return obs

    def send_action(self, action: Mapping[str, Any]) -> dict[str, Any]:
        if not self._connected:
            raise ClientError("YorRobot is not connected: call connect()")
        unknown = sorted(set(action) - set(self.action_features))
        if unknown:
            raise ClientError(f"unknown action keys {unknown} (see action_features)")
        sent: dict[str, Any] = {}

        def group(keys: list[str]) -> list[float] | None:
            if all(k in action for k in keys):
                sent.update({k: float(action[k]) for k in keys})
                return [float(action[k]) for k in keys]
            return None

        c = self.client
        base = group(["base.vx_mps", "base.vy_mps", "base.omega_radps"])
        if base is not None:
            c.base_velocity(*base)
        lift = group(["lift.height_m"])
        if lift is not None:
            c.lift_height(lift[0])
        for side in ARMS:
            q = group(_arm_keys(side))
            if q is not None:
                c.arm_joints(side, q)
            g = group([f"gripper_{side}.position_rad"])
            if g is not None:
                c.gripper(side, g[0], self.grip_current_ma)
        return sent
