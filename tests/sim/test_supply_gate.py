"""The low-voltage gate with the shipped configuration: the emulated SPARKs report the plant's
bus voltage (STATUS_0), and the base neither enables on a flat battery nor drives on through a
brown-out."""

from __future__ import annotations

import dataclasses
import logging

import pytest

from hil_sim.base_demo import BaseSim
from yor_host.commands import Source
from yor_host.config import load_config
from yor_host.kinematics.swerve import ChassisSpeeds
from yor_host.safety.supervisor import State, SupervisorError

CFG = load_config()


def _sim() -> BaseSim:
    logging.getLogger("yor_host.safety").setLevel(logging.ERROR)
    sim = BaseSim(CFG, seed=0, meter=False)
    sim.calibrate()
    assert sim.verify().ok
    return sim


def _battery(sim: BaseSim, volts: float) -> None:
    sim.plant.params = dataclasses.replace(sim.plant.params, battery_open_circuit_v=volts)
    for _ in range(10):  # the bus settles and the statuses report it
        sim.step()


def test_the_shipped_gate_is_on_below_the_base_supply() -> None:
    assert 9.0 <= CFG.safety.min_supply_v < 11.0  # a 12 V supply's low-voltage cutoff


def test_a_flat_battery_refuses_enable_naming_the_controller_and_the_limit() -> None:
    sim = _sim()
    try:
        _battery(sim, CFG.safety.min_supply_v - 0.5)
        with pytest.raises(SupervisorError, match=r"supply \d+\.\d\d V below "
                                                  r"safety.min_supply_v = 10\.00 V"):
            sim.sup.enable("base", sim.t)
        assert sim.sup.state("base") is State.DISABLED
        _battery(sim, 12.0)
        sim.sup.enable("base", sim.t)  # a charged battery: the same base enables
        assert sim.sup.state("base") is State.ENABLED
    finally:
        sim.close()


def test_a_brown_out_while_driving_latches_and_the_base_stops() -> None:
    sim = _sim()
    try:
        for _ in range(5):
            sim.step()
        sim.sup.enable("base", sim.t)
        for _ in range(60):
            sim.step(ChassisSpeeds(0.2, 0.0, 0.0), Source.TELEOP)
        assert sim.plant.twist_body.vx_mps > 0.1
        sim.plant.params = dataclasses.replace(sim.plant.params,
                                               battery_open_circuit_v=CFG.safety.min_supply_v - 1)
        for _ in range(100):  # the operator keeps asking for 0.2 m/s
            sim.step(ChassisSpeeds(0.2, 0.0, 0.0), Source.TELEOP)
        assert sim.sup.state("base") is State.FAULT
        assert "brown-out" in sim.sup.latched_reason("base")
        assert abs(sim.plant.twist_body.vx_mps) < 0.005  # stopped and staying stopped
    finally:
        sim.close()
