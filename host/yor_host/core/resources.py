"""The one resolver for the files the project ships and the robot's own overrides of them.

Two places, one rule:

- **Package data** — files installed with a package (``yor_host/data/robot.toml``, the robot's MJCF,
  ``yor_firmware/swerve_can/*.json``, the lift firmware, the simulator's scenes). Found with
  :func:`importlib.resources.files`, so a wheel install, an editable install of a checkout and a
  zip import all resolve the same way; there is no "checkout" path guessed from ``__file__``.
- **The robot's configuration directory** — ``$YOR_CONFIG_DIR``, else ``$XDG_CONFIG_HOME/yor``,
  else ``~/.config/yor``. A file placed there by name (``robot.toml``, ``base.toml``) overrides the
  shipped copy; calibration tools write there, never into site-packages.
- **The robot's state directory** (:func:`state_dir`) — what must survive a restart of the
  runtime: the e-stop latch.

:func:`config_file` applies the order: an explicit environment variable naming a file (e.g.
``$YOR_CONFIG``), then the configuration directory, then the package data.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path
from typing import Final

from yor_host.core.errors import ResourceNotFoundError

CONFIG_DIR_ENV: Final[str] = "YOR_CONFIG_DIR"
STATE_DIR_ENV: Final[str] = "YOR_STATE_DIR"


def package_path(package: str, relpath: str) -> Path:
    """The file or folder ``relpath`` inside the installed ``package``, as a filesystem path."""
    try:
        root = resources.files(package)
    except ModuleNotFoundError as e:
        raise ResourceNotFoundError(
            f"{relpath}: package {package!r} is not installed ({e})") from e
    target = root.joinpath(*relpath.split("/"))
    path = Path(str(target))
    if not path.exists():
        raise ResourceNotFoundError(
            f"{relpath} not found in package {package!r} (looked in {path})")
    return path


def config_dir() -> Path:
    """The robot's configuration directory (it need not exist)."""
    explicit = os.environ.get(CONFIG_DIR_ENV)
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CONFIG_HOME")
    base = Path(xdg) if xdg else Path.home() / ".config"
    return base / "yor"


def state_dir() -> Path:
    """Where the robot keeps state across restarts (the e-stop latch): ``$YOR_STATE_DIR``, else
    ``$XDG_STATE_HOME/yor``, else ``~/.local/state/yor`` (it need not exist)."""
    explicit = os.environ.get(STATE_DIR_ENV)
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_STATE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".local" / "state"
    return base / "yor"


def config_file(name: str, *, package: str, relpath: str, env: str | None = None) -> Path:
    """The file a configuration name resolves to: ``$env`` if set, else ``config_dir()/name`` if it
    exists, else the shipped ``package``/``relpath``."""
    if env:
        chosen = os.environ.get(env)
        if chosen:
            path = Path(chosen)
            if not path.is_file():
                raise ResourceNotFoundError(f"${env} = {chosen}: no such file")
            return path
    override = config_dir() / name
    if override.is_file():
        return override
    return package_path(package, relpath)
