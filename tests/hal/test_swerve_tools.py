"""yor swerve verify / configure (yor_host.hal.swerve_tools) against the emulated base, correct
and deliberately misconfigured: every problem is one line naming the module, ID and problem."""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterator
from dataclasses import dataclass

import can
import pytest

from hil_sim.lockstep import SteppedClock
from hil_sim.spark import EmulatedBase
from hil_sim.swerve_plant import SwervePlant
from yor_host.hal import spark_frames as sf
from yor_host.hal.spark import ParamResult
from yor_host.hal.swerve_config import Role, SwerveConfig, load_swerve_config
from yor_host.hal.swerve_tools import UPDATE_HINT, configure, verify

_names = itertools.count()


@dataclass
class Rig:
    bus: can.BusABC
    emu: EmulatedBase
    clock: SteppedClock
    cfg: SwerveConfig


@pytest.fixture(scope="module")
def cfg() -> SwerveConfig:
    return load_swerve_config()


def make_rig(cfg: SwerveConfig, **emu_kwargs: object) -> Iterator[Rig]:
    name = f"test_swerve_tools_{next(_names)}"
    host = can.Bus(interface="virtual", channel=name)
    emu_bus = can.Bus(interface="virtual", channel=name)
    emu = EmulatedBase(emu_bus, SwervePlant(seed=11), cfg, **emu_kwargs)  # type: ignore[arg-type]
    yield Rig(host, emu, SteppedClock(emu), cfg)
    host.shutdown()
    emu_bus.shutdown()


@pytest.fixture
def rig(cfg: SwerveConfig) -> Iterator[Rig]:
    yield from make_rig(cfg)


@pytest.fixture
def factory_rig(cfg: SwerveConfig) -> Iterator[Rig]:
    yield from make_rig(cfg, configured=False)


def run_verify(r: Rig, timeout_s: float = 2.0) -> list[str]:
    report = verify(r.bus, r.cfg, timeout_s, clock=r.clock)
    assert report.ok == (report.problems == [])
    return report.problems


def test_verify_passes_on_a_correctly_configured_base(rig: Rig) -> None:
    report = verify(rig.bus, rig.cfg, 2.0, clock=rig.clock)
    assert report.ok, report.problems
    assert [c.label for c in report.controllers][:2] == ["FL drive (ID 1)", "FL azimuth (ID 5)"]
    for c in report.controllers:
        assert c.firmware == "25.1.0"
        assert c.controller_type == ("SPARK_FLEX" if c.role == "drive" else "SPARK_MAX")
        assert c.parameters_checked == len(rig.cfg.expected_parameters(c.role, c.module))
    assert report.duration_s < 1.0
    doc = json.loads(json.dumps(report.to_dict()))
    assert doc["ok"] is True and doc["action"] == "verify" and len(doc["controllers"]) == 8
    assert report.lines()[-1].startswith("swerve verify passed")


def test_verify_never_enables_a_controller(rig: Rig) -> None:
    verify(rig.bus, rig.cfg, 2.0, clock=rig.clock)
    assert not any(rig.emu.enabled().values())


def test_swapped_ids_are_named_by_module_and_type(rig: Rig) -> None:
    rig.emu.swap_ids(("FL", Role.DRIVE), ("FL", Role.AZIMUTH))
    problems = run_verify(rig)
    assert len(problems) == 2, problems
    drive, azimuth = problems
    assert drive.startswith("FL drive (ID 1): answers as a SPARK MAX, expected a SPARK Flex")
    assert azimuth.startswith("FL azimuth (ID 5): answers as a SPARK Flex, expected a SPARK MAX")
    assert "swapped" in drive


def test_old_firmware_is_refused_with_the_update_hint(rig: Rig) -> None:
    rig.emu.controller("FR", Role.DRIVE).firmware = (24, 8, 0)
    problems = run_verify(rig)
    assert problems == [f"FR drive (ID 4): firmware 24.8.0 is older than 25: the driver "
                        f"speaks only the 25+ frame set ({UPDATE_HINT})"]


def test_24x_that_does_not_answer_the_version_request(rig: Rig) -> None:
    node = rig.emu.controller("RR", Role.AZIMUTH)
    node.firmware = (24, 0, 0)
    node.answers_firmware_request = False
    problems = run_verify(rig)
    assert problems == [f"RR azimuth (ID 7): no reply to GET_FIRMWARE_VERSION and it sends "
                        f"only pre-25 status frames: {UPDATE_HINT}"]


def test_a_latched_fault_is_named(rig: Rig) -> None:
    rig.emu.controller("RR", Role.AZIMUTH).set_fault("DRV_FAULT")
    rig.emu.controller("FL", Role.DRIVE).set_fault("CAN_FAULT", active=True)
    rig.emu.controller("FL", Role.DRIVE).set_fault("CAN_FAULT", active=False)
    problems = run_verify(rig)
    assert sorted(problems) == sorted([
        "FL drive (ID 1): sticky (latched) fault(s) CAN_FAULT: find the cause, then clear them "
        "(yor swerve configure --clear-faults)",
        "RR azimuth (ID 7): active fault(s) DRV_FAULT: find and remove the cause",
        "RR azimuth (ID 7): sticky (latched) fault(s) DRV_FAULT: find the cause, then clear "
        "them (yor swerve configure --clear-faults)",
    ])
    report = verify(rig.bus, rig.cfg, 2.0, clock=rig.clock, allow_sticky_faults=True)
    assert report.problems == ["RR azimuth (ID 7): active fault(s) DRV_FAULT: find and remove "
                               "the cause"]


def test_a_wrong_parameter_names_module_parameter_and_key(rig: Rig) -> None:
    rig.emu.controller("FL", Role.DRIVE).set_parameter("P 0", 0.5)
    rig.emu.controller("RL", Role.AZIMUTH).set_parameter("Duty Cycle Offset", 0.25)
    problems = run_verify(rig)
    assert problems == [
        "FL drive (ID 1): parameter 13 (P 0) = 0.5, expected 0.04 (drive.kp in base.toml): "
        "run yor swerve configure",
        "RL azimuth (ID 6): parameter 154 (Duty Cycle Offset) = 0.25, expected 0 "
        "(azimuth.absolute_encoder_zero in base.toml): run yor swerve configure",
    ]


def test_a_silent_node_is_named_and_does_not_hang_verify(rig: Rig) -> None:
    rig.emu.controller("RL", Role.DRIVE).silent = True
    report = verify(rig.bus, rig.cfg, 2.0, clock=rig.clock)
    assert len(report.problems) == 1
    assert report.problems[0].startswith("RL drive (ID 2): silent: no frame at all within")
    assert UPDATE_HINT in report.problems[0]
    assert report.duration_s < 1.0
    assert report.controllers[-2].to_dict()["answered"] is False


def test_a_controller_on_an_unexpected_id_is_reported(rig: Rig) -> None:
    rig.emu.controller("FR", Role.AZIMUTH).set_parameter("CAN ID", 9)
    problems = run_verify(rig)
    assert problems[0].startswith("FR azimuth (ID 8): silent")
    assert problems[1].startswith("unexpected SPARK on ID 9: not in base.toml")


def test_configure_fixes_a_wrong_parameter_and_verify_then_passes(rig: Rig) -> None:
    node = rig.emu.controller("FL", Role.DRIVE)
    node.set_parameter("P 0", 0.5)
    assert not verify(rig.bus, rig.cfg, 2.0, clock=rig.clock).ok
    report = configure(rig.bus, rig.cfg, persist=True, clock=rig.clock)
    assert report.ok, report.problems
    assert all(c.persisted for c in report.controllers)
    assert report.controllers[0].parameters_written == len(rig.cfg.parameter_settings("drive"))
    assert node.parameter("P 0") == pytest.approx(0.04)
    assert node.persisted_parameter("P 0") == pytest.approx(0.04)
    assert verify(rig.bus, rig.cfg, 2.0, clock=rig.clock).ok


def test_configure_brings_a_factory_default_base_up(factory_rig: Rig) -> None:
    r = factory_rig
    before = verify(r.bus, r.cfg, 2.0, clock=r.clock)
    assert not before.ok
    assert any("STATUS_5 not received" in p and p.startswith("FL azimuth (ID 5)")
               for p in before.problems)
    report = configure(r.bus, r.cfg, clock=r.clock)
    assert report.ok, report.problems
    r.emu.power_cycle()  # persisted: statuses and parameters survive a power cycle
    after = verify(r.bus, r.cfg, 2.0, clock=r.clock, allow_sticky_faults=False)
    assert after.ok, after.problems


def test_configure_refuses_old_firmware_and_wrong_types(rig: Rig) -> None:
    rig.emu.controller("FR", Role.DRIVE).firmware = (24, 8, 0)
    rig.emu.swap_ids(("RR", Role.DRIVE), ("RR", Role.AZIMUTH))
    wrong = rig.emu.controller("RR", Role.DRIVE)
    kp_before = wrong.parameter("P 0")
    report = configure(rig.bus, rig.cfg, clock=rig.clock)
    assert not report.ok
    assert [p.split(":")[0] for p in report.problems] == [
        "FR drive (ID 4)", "RR drive (ID 3)", "RR azimuth (ID 7)"]
    assert wrong.parameter("P 0") == kp_before  # nothing written into the wrong controller
    assert report.controllers[0].persisted and not report.controllers[2].persisted


def test_configure_reports_a_refused_write_by_result_code(
        rig: Rig, monkeypatch: pytest.MonkeyPatch) -> None:
    # an emulated controller whose firmware rejects one parameter (result code INVALID_ID)
    node = rig.emu.controller("RL", Role.AZIMUTH)
    original = node._write
    wrap_enable = sf.parameter("Position PID Wrap Enable").id

    def refuse(param_id: int, raw: int) -> ParamResult:
        return ParamResult.INVALID_ID if param_id == wrap_enable else original(param_id, raw)

    monkeypatch.setattr(node, "_write", refuse)
    node.set_parameter("Position PID Wrap Enable", False)
    report = configure(rig.bus, rig.cfg, clock=rig.clock)
    assert ("RL azimuth (ID 6): write of parameter 149 (Position PID Wrap Enable) = True "
            "refused: INVALID_ID") in report.problems
    assert not report.controllers[7].persisted  # never persist a half-configured controller
    assert report.controllers[0].persisted


def test_verify_over_socketcand_in_real_time(cfg: SwerveConfig) -> None:
    """RTR requests cross socketcand as ``< send ID 8 >`` (python-can has no true RTR there)."""
    from hil_sim.socketcand import SocketcandServer
    from hil_sim.spark import EmulatedBaseThread
    from yor_host.hal.canbus import open_bus, socketcand_url

    name = f"test_swerve_tools_sc_{next(_names)}"
    backing = can.Bus(interface="virtual", channel=name)
    emu_bus = can.Bus(interface="virtual", channel=name)
    server = SocketcandServer(buses={"swerve": backing}).start()
    runner = EmulatedBaseThread(EmulatedBase(emu_bus, SwervePlant(seed=5), cfg)).start()
    client = open_bus(socketcand_url("127.0.0.1", server.port, "swerve"))
    try:
        report = verify(client, cfg, 3.0)
        assert report.ok, report.problems
        assert runner.error is None
    finally:
        client.shutdown()
        runner.stop()
        server.stop()
        backing.shutdown()
        emu_bus.shutdown()
