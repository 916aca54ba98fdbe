"""The robot's configuration, the foundation every layer reads: ``robot.toml`` validated into typed,
SI tables, and the hard ceilings no configuration may loosen.

- :mod:`~yor_host.config.schema`: key specs, value and table checks, TOML reading.
- :mod:`~yor_host.config.ceilings`: the hard ceilings (hardware and paper limits) and tightening.
- :mod:`~yor_host.config.lift`, :mod:`~yor_host.config.base`, :mod:`~yor_host.config.arms`,
  :mod:`~yor_host.config.safety`, :mod:`~yor_host.config.nav` (with
  :mod:`~yor_host.config.nav_params`): one module per table.
- :mod:`~yor_host.config.loader`: finding, loading, overriding and dumping the whole file.

This package imports only :mod:`yor_host.core`; everything above it imports from here.
"""

from yor_host.config.api import ApiConfig
from yor_host.config.arms import ArmsConfig, JointLimits, tighten_joint_limits
from yor_host.config.base import BaseConfig
from yor_host.config.lift import LiftConfig
from yor_host.config.loader import (
    ENV_VAR,
    RobotConfig,
    default_config_path,
    load_config,
    load_config_text,
    to_dict,
    with_overrides,
)
from yor_host.config.nav import NavConfig
from yor_host.config.safety import SafetyConfig
from yor_host.core.errors import ConfigError

__all__ = [
    "ENV_VAR",
    "ApiConfig",
    "ArmsConfig",
    "BaseConfig",
    "ConfigError",
    "JointLimits",
    "LiftConfig",
    "NavConfig",
    "RobotConfig",
    "SafetyConfig",
    "default_config_path",
    "load_config",
    "load_config_text",
    "tighten_joint_limits",
    "to_dict",
    "with_overrides",
]
