"""Where the robot's devices are: from the configuration, or from a running ``yor sim``.

``yor sim`` writes its endpoints (the lift's pty, the base's and the arms' socketcand URLs, the
grippers' pty) and its PID to :func:`sim_endpoints_path` while it runs, and removes the file when
it ends; ``yor supervise --sim`` reads it (:func:`read_sim_endpoints`) and refuses clearly when
no simulator is running (no file, or the PID in it is not alive).

The file lives beside the supervisor's single-instance lock, in ``$XDG_RUNTIME_DIR`` (the
per-user runtime directory: private to the user, on tmpfs, emptied at logout, so a stale file
cannot outlive a reboot), else in ``/tmp/yor-<uid>/``; ``$YOR_SIM_ENDPOINTS`` names another file
(tests, two simulators side by side). Not the configuration directory: endpoints are runtime
state that changes every run, not configuration.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Final

from yor_host.config import RobotConfig
from yor_host.core.errors import ConfigError, DeviceError

SIM_ENDPOINTS_ENV: Final[str] = "YOR_SIM_ENDPOINTS"


class SimNotRunningError(DeviceError):
    """``--sim`` asked for, but no ``yor sim`` is running; the message says where it looked."""
FORMAT: Final[int] = 1


@dataclass(frozen=True)
class Endpoints:
    """The devices' addresses: a serial path for the lift and the grippers' U2D2, a CAN bus URL
    (:func:`yor_host.hal.canbus.open_bus`) for the base and each arm. None: not present."""

    lift_port: str | None
    base_bus: str | None
    arm_buses: dict[str, str] = field(default_factory=dict)  # "left" / "right" -> bus URL
    gripper_port: str | None = None

    @staticmethod
    def from_config(cfg: RobotConfig) -> Endpoints:
        return Endpoints(cfg.lift.port, cfg.base.bus,
                         {"left": cfg.arms.left_bus, "right": cfg.arms.right_bus},
                         cfg.arms.gripper_port)

    def to_dict(self) -> dict[str, Any]:
        return {"lift": self.lift_port, "base": self.base_bus,
                "arm_left": self.arm_buses.get("left"), "arm_right": self.arm_buses.get("right"),
                "grippers": self.gripper_port}

    def applied_to(self, cfg: RobotConfig) -> RobotConfig:
        """``cfg`` with these endpoints in place of its own (the other settings unchanged)."""
        return replace(
            cfg, lift=replace(cfg.lift, port=self.lift_port or cfg.lift.port),
            base=replace(cfg.base, bus=self.base_bus or cfg.base.bus),
            arms=replace(cfg.arms, left_bus=self.arm_buses.get("left", cfg.arms.left_bus),
                         right_bus=self.arm_buses.get("right", cfg.arms.right_bus),
                         gripper_port=self.gripper_port or cfg.arms.gripper_port))


def sim_endpoints_path() -> Path:
    """See the module docstring."""
    named = os.environ.get(SIM_ENDPOINTS_ENV, "")
    if named:
        return Path(named)
    runtime = os.environ.get("XDG_RUNTIME_DIR", "")
    if runtime and Path(runtime).is_dir():
        return Path(runtime) / "yor" / "sim.json"
    return Path("/tmp") / f"yor-{os.getuid()}" / "sim.json"


def pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # alive, another user's
    return True


def write_sim_endpoints(devices: dict[str, dict[str, Any]], pid: int | None = None,
                        path: Path | None = None) -> Path:
    """Write ``yor sim``'s device table (name -> {"kind", "endpoint", ...}) atomically."""
    target = path or sim_endpoints_path()
    target.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    body = {"format": FORMAT, "pid": os.getpid() if pid is None else pid, "devices": devices}
    fd, tmp = tempfile.mkstemp(prefix=".sim-", dir=target.parent)
    with os.fdopen(fd, "w") as f:
        json.dump(body, f, indent=1)
    os.replace(tmp, target)
    return target


def remove_sim_endpoints(pid: int | None = None, path: Path | None = None) -> None:
    """Remove the file if it is this process's (a newer simulator's file is left alone)."""
    target = path or sim_endpoints_path()
    try:
        body = json.loads(target.read_text())
    except (OSError, ValueError):
        return
    if body.get("pid") == (os.getpid() if pid is None else pid):
        target.unlink(missing_ok=True)


def read_sim_endpoints(path: Path | None = None) -> Endpoints:
    """The running simulator's endpoints; SimNotRunningError naming the file when none runs."""
    target = path or sim_endpoints_path()
    try:
        body = json.loads(target.read_text())
    except FileNotFoundError:
        raise SimNotRunningError(f"no running `yor sim`: {target} does not exist (start `yor sim` "
                               "first; it writes its endpoints there)") from None
    except (OSError, ValueError) as e:
        raise ConfigError([("sim_endpoints", f"{target}: unreadable simulator endpoints ({e})")]
                          ) from e
    pid = body.get("pid")
    if not isinstance(pid, int) or not pid_alive(pid):
        raise SimNotRunningError(f"no running `yor sim`: {target} names PID {pid}, which is not "
                               "running (a simulator that ended without cleaning up); start "
                               "`yor sim`")
    devices = body.get("devices")
    if body.get("format") != FORMAT or not isinstance(devices, dict):
        raise ConfigError([("sim_endpoints", f"{target}: not a format-{FORMAT} endpoints file")])

    def endpoint(name: str) -> str | None:
        d = devices.get(name)
        v = d.get("endpoint") if isinstance(d, dict) else None
        return v if isinstance(v, str) and v else None

    arms = {side: url for side in ("left", "right") if (url := endpoint(f"arm_{side}"))}
    return Endpoints(endpoint("lift"), endpoint("base"), arms, endpoint("grippers"))


# -- the raw device table (for hil_sim.truth; added for issue 11's ground truth) -----------------
def read_sim_devices(path: Path | None = None) -> dict[str, Any]:
    """The running simulator's whole device table (name -> {"kind", "endpoint", ...}), also the
    entries :func:`read_sim_endpoints` does not know (e.g. ``"truth"``); the same errors."""
    target = path or sim_endpoints_path()
    read_sim_endpoints(target)  # SimNotRunningError / ConfigError as there
    try:
        devices: dict[str, Any] = json.loads(target.read_text())["devices"]
    except (OSError, ValueError, KeyError) as e:  # replaced or removed in between
        raise SimNotRunningError(f"no running `yor sim`: {target} went away ({e})") from e
    return devices
