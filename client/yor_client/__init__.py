"""YOR's network client: the wire format (``messages``), the client (``RobotClient``) and a
LeRobot-shaped ``Robot`` (``lerobot``). Installs without the robot's package, MuJoCo or the
simulator (``pip install ./client``, distribution ``yor-client``); the robot's own ``yor``
distribution ships this same package. docs/api.md describes the interface.
"""

from yor_client.errors import (
    ClientError,
    ClientTimeout,
    MessageError,
    RefusedError,
    ReplayError,
    StaleError,
)

__version__ = "0.1.0"

__all__ = ["ClientError", "ClientTimeout", "MessageError", "RefusedError", "ReplayError",
           "StaleError", "__version__"]
