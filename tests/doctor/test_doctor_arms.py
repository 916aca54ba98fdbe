"""``yor doctor``'s arm checks against both emulated PiPERs (one MuJoCo world) on python-can
virtual buses, in lock-step: healthy arms pass, a silent, faulted or teaching arm fails the right
check with its fix, and the doctor sends no frame at all."""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass, replace

import can
import pytest

from hil_sim.piper import EmulatedArms
from yor_host.config import RobotConfig, load_config
from yor_host.doctor import DoctorReport, run_doctor
from yor_host.hal import piper_frames as pf

_names = itertools.count()
ARM_CHECKS = ("bus_opens", "feedback", "feedback_rates", "arm_status", "mode", "motors")


@dataclass
class Rig:
    cfg: RobotConfig
    emu: EmulatedArms
    buses: list[can.BusABC]
    t: float

    def now(self) -> float:
        return self.t

    def sleep(self, dt_s: float) -> None:
        self.t += dt_s
        self.emu.step(self.t)

    def doctor(self, cfg: RobotConfig | None = None) -> DoctorReport:
        return run_doctor(cfg or self.cfg, self.now, sleep_fn=self.sleep, only=["arms"])


@pytest.fixture(scope="module")
def rig() -> Iterator[Rig]:
    n = next(_names)
    urls = {side: f"virtual:test_doctor_arms_{side}_{n}" for side in ("left", "right")}
    buses = [can.Bus(interface="virtual", channel=u.removeprefix("virtual:"))
             for u in urls.values()]
    emu = EmulatedArms(buses[0], buses[1])  # one world for the module: ~2 s to build
    cfg = load_config()
    cfg = replace(cfg, arms=replace(cfg.arms, left_bus=urls["left"], right_bus=urls["right"]))
    yield Rig(cfg, emu, buses, emu.time_s)
    for b in buses:
        b.shutdown()


@pytest.fixture
def arms(rig: Rig) -> Iterator[Rig]:
    yield rig
    for side in ("left", "right"):  # undo what a test injected
        a = rig.emu[side]
        a.inject_status(None)
        for j in range(1, 7):
            a.inject_comm_error(j, False)
        a.ctrl_mode = int(pf.CtrlMode.STANDBY)


def statuses(report: DoctorReport, device: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for c in report.checks:
        if c.device == device and out.get(c.check) != "problem":
            out[c.check] = c.status
    return out


def test_healthy_arms_pass_and_are_only_listened_to(arms: Rig) -> None:
    frames_in = {s: arms.emu[s].stats.frames_in for s in ("left", "right")}
    report = arms.doctor()
    assert report.ok, report.text()
    for device in ("arm_left", "arm_right"):
        assert statuses(report, device) == {**dict.fromkeys(ARM_CHECKS, "ok"), "motors": "info"}
        d = report.devices[device]
        assert d["arm_status"] == "NORMAL" and d["ctrl_mode"] == "STANDBY"
        assert d["enabled"] == [False] * 6
        assert d["rates_hz"]["joints"] == pytest.approx(200.0, rel=0.05)  # type: ignore[index]
    assert "all 6 disabled; supply 24.0 V" in report.text()
    # Nothing sent: not an enable, not a mode, not a single frame.
    assert {s: arms.emu[s].stats.frames_in for s in ("left", "right")} == frames_in


def test_an_arm_that_does_not_answer(arms: Rig) -> None:
    cfg = replace(arms.cfg, arms=replace(arms.cfg.arms, right_bus="virtual:test_doctor_no_arm"))
    report = arms.doctor(cfg)
    assert [(p.device, p.check) for p in report.problems] == [("arm_right", "feedback")]
    p = report.problems[0]
    assert p.message.startswith("no frame from the right PiPER on virtual:test_doctor_no_arm")
    assert "powered" in p.fix and "1 Mbit/s" in p.fix and "termination" in p.fix
    st = statuses(report, "arm_right")
    assert all(st[c] == "skipped" for c in ARM_CHECKS[2:])
    assert statuses(report, "arm_left")["feedback"] == "ok"


def test_a_joint_that_lost_its_link_is_named(arms: Rig) -> None:
    arms.emu["left"].inject_comm_error(3)
    report = arms.doctor()
    lines = [p.line() for p in report.problems if p.device == "arm_left"]
    assert "arm_left: no motor speed/current frame 0x253 (motor 3) in 0.50 s — a joint motor " \
           "that does not report: check the arm's internal cable to that joint, then " \
           "power-cycle the arm" in lines, lines
    status = [p for p in report.problems if p.check == "arm_status"]
    assert [p.message for p in status] == ["arm status JOINT_COMM_ERROR",
                                           "joint 3 communication error"]
    assert "internal cable" in status[1].fix
    assert not [p for p in report.problems if p.device == "arm_right"]


def test_an_estopped_arm_and_a_teaching_arm(arms: Rig) -> None:
    arms.emu["right"].inject_status(int(pf.ArmStatus.EMERGENCY_STOP))
    arms.emu["left"].ctrl_mode = int(pf.CtrlMode.TEACHING)
    report = arms.doctor()
    by = {(p.device, p.check): p for p in report.problems}
    assert set(by) == {("arm_right", "arm_status"), ("arm_left", "mode")}, report.text()
    assert by[("arm_right", "arm_status")].message == "arm status EMERGENCY_STOP"
    assert "power-cycle" in by[("arm_right", "arm_status")].fix
    assert "TEACHING" in by[("arm_left", "mode")].message
    assert "teach button" in by[("arm_left", "mode")].fix


def test_frames_of_something_else_on_the_bus(arms: Rig) -> None:
    url = f"virtual:test_doctor_other_{next(_names)}"
    other = can.Bus(interface="virtual", channel=url.removeprefix("virtual:"))
    try:
        cfg = replace(arms.cfg, arms=replace(arms.cfg.arms, left_bus=url))

        def sleep(dt_s: float) -> None:
            other.send(can.Message(arbitration_id=0x123, data=b"\x00" * 8, is_extended_id=False))
            arms.sleep(dt_s)

        report = run_doctor(cfg, arms.now, sleep_fn=sleep, only=["arm_left"])
    finally:
        other.shutdown()
    assert [p.check for p in report.problems] == ["feedback"]
    assert "none is PiPER feedback" in report.problems[0].message
    assert "left arm's bus" in report.problems[0].fix
