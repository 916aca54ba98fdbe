"""Swerve driver (yor_host.hal.swerve) against the emulated base: 9 frames a tick, the base moves
as commanded, feedback per controller with its age, modules keep their heading at rest."""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass

import can
import pytest

from hil_sim.spark import EmulatedBase
from hil_sim.swerve_plant import SwervePlant
from yor_host.hal import spark_frames as sf
from yor_host.hal.swerve import FRAMES_PER_TICK, SwerveDriver
from yor_host.hal.swerve_config import SwerveConfig, load_swerve_config
from yor_host.kinematics.swerve import ChassisSpeeds
from yor_host.safety.base import BaseDriver

_names = itertools.count()
TWO_PI = 2.0 * math.pi


def calibrated(cfg: SwerveConfig, plant: SwervePlant) -> SwerveConfig:
    """base.toml with each module's host offset = the plant's absolute reading at heading 0.

    The plant's encoder reads wrap(theta - plant_offset) after inversion, so with the host's
    convention (angle = reading - offset) the offset is -plant_offset mod 2 pi."""
    offsets = plant.params.azimuth_encoder_offset_rad
    modules = tuple(dataclasses.replace(m, azimuth_offset_rad=(-o) % TWO_PI)
                    for m, o in zip(cfg.modules, offsets, strict=True))
    return dataclasses.replace(cfg, modules=modules)


@dataclass
class Rig:
    driver: SwerveDriver
    emu: EmulatedBase
    plant: SwervePlant
    tap: can.BusABC
    t: float = 0.0
    running: bool = True

    def tick(self, speeds: ChassisSpeeds, n: int = 1) -> None:
        period = self.driver.control_period_s
        for _ in range(n):
            self.driver.drive(speeds, self.t)
            self.driver.poll_feedback(self.t)
            self.t += period
            if self.running:
                self.emu.step(self.t)

    def tapped(self) -> list[can.Message]:
        out = []
        while (msg := self.tap.recv(timeout=0.0)) is not None:
            out.append(msg)
        return out


@pytest.fixture
def rig() -> Iterator[Rig]:
    name = f"test_swerve_driver_{next(_names)}"
    buses = [can.Bus(interface="virtual", channel=name) for _ in range(3)]
    plant = SwervePlant(seed=7)
    cfg = calibrated(load_swerve_config(), plant)
    emu = EmulatedBase(buses[1], plant, cfg)
    r = Rig(SwerveDriver(buses[0], cfg), emu, plant, buses[2])
    yield r
    for b in buses:
        b.shutdown()


def host_frames(msgs: list[can.Message], cfg: SwerveConfig) -> list[can.Message]:
    """The frames the host sent (setpoints and heartbeats), not the emulator's statuses."""
    host_ids = {sf.arbitration_id("SECONDARY_HEARTBEAT")}
    for d in cfg.device_ids:
        host_ids |= {sf.arbitration_id("VELOCITY_SETPOINT", d),
                     sf.arbitration_id("POSITION_SETPOINT", d)}
    return [m for m in msgs if m.arbitration_id in host_ids or
            m.arbitration_id == sf.ROBORIO_HEARTBEAT_ID]


def test_implements_the_base_driver_protocol(rig: Rig) -> None:
    driver: BaseDriver = rig.driver
    assert driver.devices == ("FL_drive", "FL_azimuth", "FR_drive", "FR_azimuth",
                              "RR_drive", "RR_azimuth", "RL_drive", "RL_azimuth")


def test_every_tick_is_nine_frames_with_one_secondary_heartbeat(rig: Rig) -> None:
    cfg = rig.driver.cfg
    rig.tick(ChassisSpeeds(0.1, 0.05, 0.2), n=20)
    sent = host_frames(rig.tapped(), cfg)
    assert len(sent) == 20 * FRAMES_PER_TICK == 180
    assert rig.driver.frames_last_tick == 9
    assert not any(m.arbitration_id == sf.ROBORIO_HEARTBEAT_ID for m in sent)
    for k in range(20):
        tick = sent[9 * k: 9 * (k + 1)]
        beats = [m for m in tick if m.arbitration_id == 0x02052C80]
        assert len(beats) == 1
        assert int.from_bytes(beats[0].data, "little") == cfg.heartbeat_bitfield()
        names = sorted(sf.identify(m.arbitration_id)[0].name for m in tick  # type: ignore[index]
                       if m.arbitration_id != 0x02052C80)
        assert names == ["POSITION_SETPOINT"] * 4 + ["VELOCITY_SETPOINT"] * 4


def settle_and_measure(rig: Rig, speeds: ChassisSpeeds, seconds: float = 1.2) -> tuple[
        float, float, float]:
    rig.tick(ChassisSpeeds(), n=10)  # first statuses: optimize against measured angles
    rig.tick(speeds, n=round(seconds / rig.driver.control_period_s))
    tw = rig.plant.twist_body
    return tw.vx_mps, tw.vy_mps, tw.wz_radps


@pytest.mark.parametrize(("speeds", "axis"), [
    (ChassisSpeeds(0.25, 0.0, 0.0), 0),  # straight
    (ChassisSpeeds(0.0, -0.2, 0.0), 1),  # strafe right
    (ChassisSpeeds(0.0, 0.0, 1.0), 2),   # spin in place, CCW
])
def test_a_drive_command_moves_the_emulated_base_as_commanded(
        rig: Rig, speeds: ChassisSpeeds, axis: int) -> None:
    got = settle_and_measure(rig, speeds)
    want = (speeds.vx_mps, speeds.vy_mps, speeds.omega_radps)
    # REV's template gains (P + feed-forward 1/free speed, no I) leave a steady-state lag of
    # about 10 % on the emulated plant: the direction must be right, the size within 20 %.
    assert got[axis] == pytest.approx(want[axis], rel=0.2)
    for other in range(3):
        if other != axis:
            scale = 0.5 if other == 2 else 0.05  # rad/s vs m/s of cross-talk allowed
            assert abs(got[other]) < scale * max(abs(want[axis]), 0.1), (other, got)
    assert rig.driver.frames_last_tick == 9


def test_measured_module_angles_include_the_host_offset(rig: Rig) -> None:
    settle_and_measure(rig, ChassisSpeeds(0.0, 0.2, 0.0), seconds=0.6)
    states = rig.driver.module_states()
    assert states is not None
    truth = rig.plant.module_headings_rad
    for s, theta in zip(states, truth, strict=True):
        assert math.remainder(s.angle_rad - theta, TWO_PI) == pytest.approx(0.0, abs=0.01)
        # a strafe to the left: each wheel at +90 deg, or at -90 deg driving backwards
        assert abs(math.remainder(s.angle_rad - math.pi / 2, math.pi)) < 0.05


def test_modules_keep_their_heading_at_zero_speed(rig: Rig) -> None:
    settle_and_measure(rig, ChassisSpeeds(0.0, 0.2, 0.0), seconds=0.6)
    before = [s.angle_rad for s in rig.driver.last_states]
    rig.tick(ChassisSpeeds(), n=50)
    after = rig.driver.last_states
    assert all(s.speed_mps == 0.0 for s in after)
    for a, s in zip(before, after, strict=True):
        assert math.remainder(s.angle_rad - a, math.pi) == pytest.approx(0.0, abs=1e-9)
    headings = rig.plant.module_headings_rad
    assert all(abs(math.remainder(h - math.pi / 2, math.pi)) < 0.05 for h in headings)


def test_module_positions_follow_the_wheels(rig: Rig) -> None:
    rig.tick(ChassisSpeeds(), n=10)
    start = rig.driver.module_positions()
    assert start is not None
    settle_and_measure(rig, ChassisSpeeds(0.25, 0.0, 0.0), seconds=1.0)
    end = rig.driver.module_positions()
    assert end is not None
    travelled = rig.plant.pose.x_m
    for a, b in zip(start, end, strict=True):
        assert abs(b.distance_m - a.distance_m) == pytest.approx(travelled, rel=0.05)


def test_feedback_per_controller_with_voltage_and_faults(rig: Rig) -> None:
    rig.tick(ChassisSpeeds(), n=15)
    rig.emu.step(rig.t + 0.001)
    fbs = rig.driver.poll_feedback(rig.t + 0.001)
    assert sorted(f.device for f in fbs) == sorted(rig.driver.devices)
    for f in fbs:
        assert f.supply_v == pytest.approx(12.0, abs=0.1)
        assert f.faults == ()
        assert f.device_stamp == f.arrival_s <= rig.t + 0.001
        assert rig.t + 0.001 - f.arrival_s < 0.03  # the oldest fast status: 20 ms period
    assert rig.driver.bus_voltage_v(rig.t) == pytest.approx(12.0, abs=0.1)
    assert rig.driver.stale(rig.t) == {}
    # a fault on one controller shows in its feedback, by name
    rig.emu.controller("RR", "azimuth").set_fault("DRV_FAULT")
    faults: dict[str, tuple[str, ...]] = {}
    for _ in range(25):
        rig.tick(ChassisSpeeds())
        faults.update({f.device: f.faults for f in rig.driver.poll_feedback(rig.t)})
    assert faults["RR_azimuth"] == ("DRV_FAULT",)
    assert all(v == () for k, v in faults.items() if k != "RR_azimuth")


def test_no_feedback_before_every_relied_on_status_arrived(rig: Rig) -> None:
    assert rig.driver.poll_feedback(0.0) == []
    assert set(rig.driver.stale(0.0)) == set(rig.driver.devices)


def test_a_stopped_emulator_goes_stale_within_the_timeout(rig: Rig) -> None:
    rig.tick(ChassisSpeeds(), n=30)
    assert rig.driver.stale(rig.t) == {}
    rig.running = False
    stopped = rig.t
    stale_at = None
    new_feedback_after = []
    while rig.t < stopped + 0.5:
        rig.tick(ChassisSpeeds())
        new_feedback_after += rig.driver.poll_feedback(rig.t)
        if stale_at is None and rig.driver.is_stale(rig.t):
            stale_at = rig.t
    assert stale_at is not None and stale_at - stopped <= 0.1 + 2 * rig.driver.control_period_s
    assert new_feedback_after == []  # nothing new: the supervisor's feedback age keeps growing
    stale = rig.driver.stale(rig.t)
    assert set(stale) == set(rig.driver.devices)
    assert set(stale["FL_drive"]) == {"STATUS_0", "STATUS_1", "STATUS_2"}
    assert set(stale["FL_azimuth"]) == {"STATUS_0", "STATUS_1", "STATUS_5"}


def test_a_controller_without_heartbeat_disables(rig: Rig) -> None:
    rig.tick(ChassisSpeeds(0.2, 0.0, 0.0), n=30)
    assert all(rig.emu.enabled().values())
    rig.driver.send_disable(rig.t)
    rig.emu.step(rig.t + 0.001)
    assert not any(rig.emu.enabled().values())
