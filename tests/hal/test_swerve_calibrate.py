"""yor swerve calibrate (yor_host.hal.swerve_calibrate) against the emulated base, whose plant
has non-zero "as assembled" encoder offsets: the zeros read with the wheels pointed forward are
the plant's offsets, the file written keeps everything else, and verification tells a
calibrated base from an uncalibrated one."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from hil_sim.lockstep import SteppedClock
from hil_sim.spark import EmulatedBase, EmulatedBaseThread
from hil_sim.swerve_plant import SwervePlant
from yor_host.cli import main
from yor_host.hal.swerve_calibrate import (
    CalibrationError,
    measure_offsets,
    offsets_text,
    verify_offsets,
)
from yor_host.hal.swerve_config import (
    SwerveConfig,
    default_swerve_config_path,
    load_swerve_config,
    load_swerve_config_text,
)
from yor_host.kinematics.se2 import wrap_angle

_names = itertools.count()
Rig = tuple[can.BusABC, SwervePlant, SteppedClock, SwerveConfig]


@pytest.fixture
def rig() -> Iterator[Rig]:
    name = f"test_swerve_calibrate_{next(_names)}"
    host = can.Bus(interface="virtual", channel=name)
    emu_bus = can.Bus(interface="virtual", channel=name)
    cfg = load_swerve_config()
    plant = SwervePlant(seed=3)
    emu = EmulatedBase(emu_bus, plant, cfg)
    yield host, plant, SteppedClock(emu), cfg
    host.shutdown()
    emu_bus.shutdown()


def test_the_zeros_are_the_plants_as_assembled_offsets(rig: Rig) -> None:
    bus, plant, clock, cfg = rig
    assert any(abs(o) > 0.1 for o in plant.params.azimuth_encoder_offset_rad)  # a real calibration
    cal = measure_offsets(bus, cfg, clock=clock)
    assert cal.ok, cal.problems
    for m, truth in zip(cal.modules, plant.params.azimuth_encoder_offset_rad, strict=True):
        assert m.samples >= 10
        # reading = wrap(theta - offset) at theta = 0
        assert abs(wrap_angle(m.offset_rad + truth)) < math.radians(0.2), m  # type: ignore[operator]
        assert 0.0 <= m.offset_rad < 2 * math.pi  # type: ignore[operator]
    # Uncalibrated (the shipped zeros) fails verification; the new offsets pass it.
    assert len(verify_offsets(bus, cfg, clock=clock)) == 4
    new = load_swerve_config_text(offsets_text(default_swerve_config_path().read_text(),
                                               cal.offsets()))
    assert verify_offsets(bus, new, clock=clock) == []


def test_a_silent_module_is_refused_and_nothing_is_offered(rig: Rig) -> None:
    bus, _plant, clock, cfg = rig
    modules = list(cfg.modules)
    modules[2] = dataclasses.replace(modules[2], azimuth_id=40)  # nobody answers as ID 40
    cal = measure_offsets(bus, dataclasses.replace(cfg, modules=tuple(modules)), clock=clock,
                          listen_s=0.2)
    assert not cal.ok
    assert len(cal.problems) == 1
    assert cal.problems[0].startswith(f"{modules[2].name} azimuth (ID 40): no absolute-encoder")
    with pytest.raises(CalibrationError, match="ID 40"):
        cal.offsets()


def test_the_text_changes_only_the_four_offset_lines() -> None:
    text = default_swerve_config_path().read_text()
    offsets = {"FL": 1.0, "FR": 2.0, "RR": 3.0, "RL": 4.25}
    new = offsets_text(text, offsets)
    changed = [(a, b) for a, b in zip(text.splitlines(), new.splitlines(), strict=True)
               if a != b]
    assert len(changed) == 4
    assert all(b.lstrip().startswith("azimuth_offset_rad = ") for _, b in changed)
    cfg = load_swerve_config_text(new)
    assert {m.name: m.azimuth_offset_rad for m in cfg.modules} == offsets
    with pytest.raises(CalibrationError, match="XX"):
        offsets_text(text, {"XX": 1.0})


def test_yor_swerve_calibrate_writes_the_configuration_directory(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    name = f"test_swerve_calibrate_cli_{next(_names)}"
    emu_bus = can.Bus(interface="virtual", channel=name)
    plant = SwervePlant(seed=4)
    monkeypatch.setenv("YOR_CONFIG_DIR", str(tmp_path))
    with EmulatedBaseThread(EmulatedBase(emu_bus, plant, load_swerve_config())):
        rc = main(["swerve", "calibrate", "--bus", f"virtual:{name}", "--json"])
    emu_bus.shutdown()
    out = json.loads(capsys.readouterr().out)
    assert rc == 0, out
    assert out["ok"] and out["verify_problems"] == []
    assert out["written"] == str(tmp_path / "base.toml")
    # The robot's configuration directory now overrides the shipped file.
    assert default_swerve_config_path() == tmp_path / "base.toml"
    got = {m.name: m.azimuth_offset_rad for m in load_swerve_config().modules}
    truths = plant.params.azimuth_encoder_offset_rad
    for (mod, value), truth in zip(got.items(), truths, strict=True):
        assert abs(wrap_angle(value + truth)) < math.radians(0.5), mod
