"""One error root: every exception class the project defines derives from YorError, and each of the
families derives from the builtin a caller would expect."""

from __future__ import annotations

import importlib
import pkgutil

import pytest

import hil_sim
import yor_host
from yor_host.core import errors


def _modules() -> list[str]:
    names: list[str] = []
    for pkg in (yor_host, hil_sim):
        for info in pkgutil.walk_packages(pkg.__path__, prefix=pkg.__name__ + "."):
            if info.name.startswith("hil_sim.mp") or info.name.endswith(".__main__"):
                continue  # the simulated Pico's MicroPython modules; `python -m` entry points
            names.append(info.name)
    return names


def test_every_project_exception_is_a_yor_error() -> None:
    strays: list[str] = []
    seen = 0
    for name in _modules():
        mod = importlib.import_module(name)
        for obj in vars(mod).values():
            if (isinstance(obj, type) and issubclass(obj, BaseException)
                    and obj.__module__ == name):
                seen += 1
                if not issubclass(obj, errors.YorError):
                    strays.append(f"{name}.{obj.__qualname__}")
    assert seen >= 40  # the walk found the project's exception classes at all
    assert strays == [], strays


@pytest.mark.parametrize(("family", "builtin"), [
    (errors.ConfigError, ValueError),
    (errors.ProtocolError, ValueError),
    (errors.DeviceError, RuntimeError),
    (errors.RefusedError, ValueError),
    (errors.CommandError, errors.RefusedError),
    (errors.UnreachableError, errors.RefusedError),
    (errors.ToolError, RuntimeError),
    (errors.ResourceNotFoundError, FileNotFoundError),
])
def test_each_family_is_also_the_builtin_a_caller_expects(family: type, builtin: type) -> None:
    assert issubclass(family, errors.YorError) and issubclass(family, builtin)


def test_command_error_names_the_field_and_the_limit() -> None:
    e = errors.CommandError("lift", "height_m", 1.5, "outside the operating range")
    assert (e.subsystem, e.field, e.value, e.limit) == ("lift", "height_m", 1.5,
                                                        "outside the operating range")
    assert str(e) == "lift.height_m = 1.5 refused: outside the operating range"
