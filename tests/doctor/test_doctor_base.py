"""``yor doctor``'s base checks against the emulated SPARKs on a python-can virtual bus, in
lock-step (the doctor's sleeps advance the emulator): a healthy base passes every check, and each
broken one fails the right check with its fix; the doctor only ever sends remote requests."""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import can
import pytest

from hil_sim.spark import EmulatedBase
from hil_sim.swerve_plant import SwervePlant, SwervePlantParams
from yor_host.config import RobotConfig, load_config
from yor_host.doctor import DoctorReport, run_doctor
from yor_host.hal.canbus import open_bus
from yor_host.hal.swerve_config import Role, SwerveConfig, load_swerve_config

_names = itertools.count()
BASE_CHECKS = ("bus_opens", "sparks_answer", "spark_types", "spark_faults", "spark_parameters",
               "status_frames", "bus_voltage", "absolute_encoders")


@dataclass
class Rig:
    cfg: RobotConfig
    swerve: SwerveConfig
    emu: EmulatedBase
    t: float = 0.0
    sent: list[can.Message] = field(default_factory=list)  # every frame the doctor sent

    def open_bus(self, url: str) -> can.BusABC:
        bus = open_bus(url)
        send = bus.send

        def recording_send(msg: can.Message, timeout: float | None = None) -> None:
            self.sent.append(msg)
            send(msg, timeout)

        bus.send = recording_send  # type: ignore[method-assign]
        return bus

    def now(self) -> float:
        return self.t

    def sleep(self, dt_s: float) -> None:
        self.t += dt_s
        self.emu.step(self.t)

    def doctor(self) -> DoctorReport:
        return run_doctor(self.cfg, self.now, sleep_fn=self.sleep, only=["base"],
                          swerve_cfg=self.swerve, bus_opener=self.open_bus)


@pytest.fixture(scope="module")
def swerve() -> SwerveConfig:
    return load_swerve_config()


def make_rig(swerve: SwerveConfig, plant: SwervePlant | None = None) -> Iterator[Rig]:
    name = f"test_doctor_base_{next(_names)}"
    emu_bus = can.Bus(interface="virtual", channel=name)
    # 5 ms ticks (the statuses' periods are multiples): a fifth of the emulator's default work
    emu = EmulatedBase(emu_bus, plant or SwervePlant(seed=3), swerve, control_period_s=0.005)
    cfg = load_config()
    yield Rig(replace(cfg, base=replace(cfg.base, bus=f"virtual:{name}")), swerve, emu)
    emu_bus.shutdown()


@pytest.fixture
def rig(swerve: SwerveConfig) -> Iterator[Rig]:
    yield from make_rig(swerve)


def statuses(report: DoctorReport) -> dict[str, str]:
    return {c.check: c.status for c in report.checks if c.device == "base"}


def problems(report: DoctorReport, check: str) -> list[str]:
    return [p.line() for p in report.problems if p.check == check]


def test_a_healthy_base_passes_every_check_and_is_only_asked(rig: Rig) -> None:
    before = {k: dict(c.params.values) for k, c in rig.emu.controllers.items()}
    report = rig.doctor()
    assert report.ok, report.text()
    assert statuses(report) == dict.fromkeys(BASE_CHECKS, "ok")
    base = report.devices["base"]
    assert len(base["controllers"]) == 8  # type: ignore[arg-type]
    assert set(base["bus_voltage_v"].values()) == {12.0}  # type: ignore[attr-defined]
    rates = base["status_rates"]["FL azimuth (ID 5)"]  # type: ignore[index]
    assert rates["STATUS_5"]["mean_interval_ms"] == pytest.approx(10.0, abs=1.0)
    assert rates["STATUS_1"]["max_gap_ms"] <= 150.0
    # Read-only: nothing enabled, no parameter changed, and every frame sent a remote request.
    assert not any(rig.emu.enabled().values())
    assert {k: dict(c.params.values) for k, c in rig.emu.controllers.items()} == before
    assert rig.sent and all(m.is_remote_frame for m in rig.sent), [
        hex(m.arbitration_id) for m in rig.sent if not m.is_remote_frame]
    assert "yor doctor: all checks passed" in report.text()


def test_each_broken_spark_fails_its_own_check_with_its_fix(rig: Rig) -> None:
    rig.emu.controller("RL", Role.DRIVE).silent = True  # unpowered, or off the bus
    rig.emu.swap_ids(("FR", Role.DRIVE), ("FR", Role.AZIMUTH))  # CAN IDs swapped
    node = rig.emu.controller("RR", Role.AZIMUTH)
    node.set_fault("SENSOR_FAULT", active=True)
    node.set_fault("SENSOR_FAULT", active=False)  # gone, but latched
    rig.emu.controller("FL", Role.DRIVE).set_parameter("Status 1 Period", 400)
    report = rig.doctor()
    text = report.text()

    missing = problems(report, "sparks_answer")
    assert len(missing) == 1 and missing[0].startswith("base: RL drive (ID 2): silent"), text
    assert "120 ohm terminations" in missing[0] and "1 Mbit/s" in missing[0]

    swapped = problems(report, "spark_types")
    assert [line.split(":")[1].strip() for line in swapped] == ["FR drive (ID 4)",
                                                                "FR azimuth (ID 8)"], text
    assert "swapped" in swapped[0] and "CAN ID base.toml names" in swapped[0]

    sticky = problems(report, "spark_faults")
    assert len(sticky) == 1 and sticky[0].startswith("base: RR azimuth (ID 7): sticky"), text
    assert sticky[0].endswith("yor swerve configure --clear-faults")

    params = problems(report, "spark_parameters")
    assert len(params) == 1 and "Status 1 Period" in params[0], text
    assert params[0].startswith("base: FL drive (ID 1): parameter")
    assert params[0].endswith("yor swerve configure (writes base.toml's settings and persists "
                              "them)")
    slow = problems(report, "status_frames")  # measured: 400 ms where 100 ms are configured
    assert len(slow) == 1 and slow[0].startswith("base: FL drive (ID 1): STATUS_1 every"), slow
    assert statuses(report)["bus_voltage"] == statuses(report)["absolute_encoders"] == "ok"
    assert len(report.problems) == 6


def test_nothing_answering_is_one_problem_about_the_bus(rig: Rig) -> None:
    for node in rig.emu.controllers.values():
        node.silent = True
    report = rig.doctor()
    assert [p.check for p in report.problems] == ["sparks_answer"], report.text()
    assert "no SPARK answered" in report.problems[0].message
    assert "scripts/can-up.sh --check" in report.problems[0].fix
    st = statuses(report)
    assert all(st[c] == "skipped" for c in BASE_CHECKS[2:])


def test_a_flat_battery_fails_the_bus_voltage(swerve: SwerveConfig) -> None:
    plant = SwervePlant(SwervePlantParams(battery_open_circuit_v=9.5), seed=3)
    for rig in make_rig(swerve, plant):
        report = rig.doctor()
        assert [p.check for p in report.problems] == ["bus_voltage"], report.text()
        assert "below 11.0..14.8 V" in report.problems[0].message
        assert "charge" in report.problems[0].fix


def test_an_absolute_encoder_reading_nothing(rig: Rig, monkeypatch: pytest.MonkeyPatch) -> None:
    node = rig.emu.controller("FR", Role.AZIMUTH)
    monkeypatch.setattr(node.motor, "absolute", lambda s: (0.0, 0.0))  # no encoder signal
    report = rig.doctor()
    lines = problems(report, "absolute_encoders")
    assert len(lines) == 1 and lines[0].startswith("base: FR azimuth (ID 8): absolute encoder "
                                                   "reads exactly 0 rad"), report.text()
    assert "data port" in lines[0]


@pytest.mark.parametrize(("url", "fix"), [
    ("socketcand://127.0.0.1:9/swerve", "is yor sim running?"),
    ("socketcan:yordoesnotexist", "sudo scripts/can-up.sh yordoesnotexist"),
    ("serial:/dev/ttyACM0", "set base.bus in robot.toml"),
])
def test_a_bus_that_does_not_open(url: str, fix: str) -> None:
    cfg = load_config()
    report = run_doctor(replace(cfg, base=replace(cfg.base, bus=url)), only=["base"])
    assert [p.check for p in report.problems] == ["bus_opens"], report.text()
    assert url in report.problems[0].message and fix in report.problems[0].fix
    assert statuses(report)["sparks_answer"] == "skipped"
    assert report.duration_s < 1.0


def test_a_status_slow_on_every_controller_is_one_line(rig: Rig) -> None:
    for node in rig.emu.controllers.values():
        node.set_parameter("Status 0 Period", 60)
    report = rig.doctor()
    slow = problems(report, "status_frames")
    assert slow == [
        "base: STATUS_0 every 60 ms on average from all 8 controllers sending it, configured "
        "20 ms (over 0.50 s) — check the bus for errors and load (ip -details -statistics link "
        "show; scripts/can-up.sh --check) and the host's load; yor swerve configure sets the "
        "periods"], report.text()
    assert len(problems(report, "spark_parameters")) == 8
