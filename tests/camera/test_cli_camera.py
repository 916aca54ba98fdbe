"""``yor camera`` on a machine without the ZED SDK (as here): one line naming the SDK's install,
exit status 1, nothing bound; a bad [camera] key is a configuration error naming it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from yor_host.cli import main

SHIPPED = Path(__file__).resolve().parents[2] / "config" / "robot.toml"


def test_without_the_sdk_it_says_how_to_install_it(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["camera"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("yor: error: the ZED SDK's Python API (pyzed)")
    assert "get_python_api.py" in err and "not on PyPI" in err
    assert main(["camera", "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] is False and "ZED SDK" in out["error"]


def test_a_bad_camera_key_is_a_configuration_error_naming_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "robot.toml"
    bad.write_text(SHIPPED.read_text().replace('resolution = "HD720"', 'resolution = "4K"'))
    assert main(["camera", "--config", str(bad), "--json"]) == 2
    out = json.loads(capsys.readouterr().out)
    assert "camera.resolution = '4K' must be one of HD2K, HD1080, HD720, VGA" in out["error"]
