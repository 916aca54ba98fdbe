"""yor swerve verify --motion (yor_host.hal.swerve_motion) against the emulated base on blocks
(hil_sim.swerve_plant.on_blocks), in lock-step: crossed motor or absolute-encoder cables pass
plain verify and are found by the motion step; an unswapped base passes and is left stopped."""

from __future__ import annotations

import dataclasses
import io
import itertools
import json
import math
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from hil_sim.lockstep import SteppedClock
from hil_sim.spark import EmulatedBase, EmulatedBaseThread
from hil_sim.swerve_plant import MODULE_NAMES as PLANT_MODULES
from hil_sim.swerve_plant import SwervePlant, SwervePlantParams, on_blocks
from yor_host.cli import main
from yor_host.hal import spark_frames as sf
from yor_host.hal.swerve_config import Role, SwerveConfig, load_swerve_config
from yor_host.hal.swerve_motion import (
    TARGET,
    MotionError,
    check_options,
    verify_motion,
)
from yor_host.hal.swerve_tools import verify
from yor_host.runtime.lock import SingleInstanceLock

_names = itertools.count()
CFG: SwerveConfig = load_swerve_config()
EMULATOR_PERIOD_S = 0.002  # open-loop duty steps: a 2 ms controller tick halves the run time


class Rig:
    """Host bus, emulated base (plant on blocks unless told), and a tap that sees every frame
    the host sends, on one virtual channel."""

    def __init__(self, params: SwervePlantParams | None = None) -> None:
        name = f"test_swerve_motion_{next(_names)}"
        self.host = can.Bus(interface="virtual", channel=name)
        self.emu_bus = can.Bus(interface="virtual", channel=name)
        self.tap_bus = can.Bus(interface="virtual", channel=name)
        self.plant = SwervePlant(params if params is not None else on_blocks(), seed=3)
        self.emu = EmulatedBase(self.emu_bus, self.plant, CFG,
                                control_period_s=EMULATOR_PERIOD_S)
        self.clock = SteppedClock(self.emu)

    def sent(self) -> list[tuple[str, int, dict[str, sf.Value]]]:
        """Every frame the host sent so far (heartbeats and setpoints), decoded, in order."""
        out = []
        while (m := self.tap_bus.recv(timeout=0.0)) is not None:
            found = sf.identify(m.arbitration_id)
            if found is None or m.is_remote_frame:
                continue
            frame, dev = found
            if frame.name == sf.HEARTBEAT_FRAME or frame.name.endswith("_SETPOINT"):
                out.append((frame.name, dev, sf.decode(frame.name, bytes(m.data))))
        return out

    def close(self) -> None:
        for b in (self.host, self.emu_bus, self.tap_bus):
            b.shutdown()


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    yield r
    r.close()


def _enabled_ids(values: dict[str, sf.Value]) -> list[int]:
    field = int(values["ENABLED_SPARKS_BITFIELD"])
    return [d for d in range(sf.DEVICE_ID_MIN, sf.DEVICE_ID_MAX + 1)
            if field == field | sf.enabled_bitfield([d])]


def test_an_unswapped_base_passes_and_every_motor_is_left_stopped(rig: Rig) -> None:
    pose0 = rig.plant.pose
    report = verify_motion(rig.host, CFG, clock=rig.clock)
    assert report.ok, report.problems
    assert report.static is not None and report.static.ok
    assert [(s.module, s.role) for s in report.steps] == [(m, r) for m, r, _ in CFG.controllers()]
    for s in report.steps:
        own = s.moved[s.label]
        assert TARGET[s.role] * 0.5 <= own <= TARGET[s.role] * 3.0, s
        assert all(abs(v) < 0.2 * TARGET[s.role] for k, v in s.moved.items() if k != s.label)
    # Nobody enabled, every controller on duty 0, nothing turning, the chassis where it was.
    assert not any(rig.emu.enabled().values())
    for c in rig.emu.controllers.values():
        assert c.motor.setpoint == 0.0
    assert all(abs(w) < 1e-3 for w in rig.plant.wheel_speeds_radps)
    assert math.dist(rig.plant.pose[:2], pose0[:2]) < 1e-4


@pytest.mark.parametrize(("a", "b", "ids", "what"), [
    (("FL", "drive"), ("RR", "drive"), (1, 3), "drives of FL and RR swapped"),
    (("FL", "azimuth"), ("FR", "azimuth"), (5, 8), "azimuths of FL and FR swapped"),
])
def test_crossed_motors_pass_plain_verify_and_the_motion_step_finds_them(
        rig: Rig, a: tuple[str, str], b: tuple[str, str], ids: tuple[int, int],
        what: str) -> None:
    rig.emu.swap_motors(a, b)
    plain = verify(rig.host, CFG, clock=rig.clock)
    assert plain.ok, plain.problems
    report = verify_motion(rig.host, CFG, clock=rig.clock)
    assert not report.ok
    bad = [s for s in report.steps if not s.ok]
    assert [(s.module, s.role.value) for s in bad] == [a, b]
    first, second = bad
    assert first.problems == [
        f"{a[0]} {a[1]} (ID {ids[0]}): commanded CAN ID {ids[0]} but the motion appeared on "
        f"ID {ids[1]}'s encoder ({b[0]} {b[1]}): {what} (each controller moves the other's "
        + first.problems[0].split("(each controller moves the other's ", 1)[1]]
    assert f"commanded CAN ID {ids[1]} but the motion appeared on ID {ids[0]}'s" in (
        second.problems[0])
    assert len(report.problems) == 2  # one line per crossed controller, nothing else


def test_crossed_absolute_encoder_cables_are_found(rig: Rig) -> None:
    rig.emu.swap_absolute_encoders("FL", "RL")
    assert verify(rig.host, CFG, clock=rig.clock).ok
    report = verify_motion(rig.host, CFG, clock=rig.clock)
    bad = {(s.module, s.role): s for s in report.steps if not s.ok}
    assert set(bad) == {("FL", Role.AZIMUTH), ("RL", Role.AZIMUTH)}
    assert "azimuths of FL and RL swapped" in bad[("FL", Role.AZIMUTH)].problems[0]


def test_an_azimuth_motor_turning_against_its_encoder_is_the_wrong_way() -> None:
    # Azimuth motors that turn the modules clockwise for a positive voltage: every parameter is
    # as configured, yet each position loop would run away.
    r = Rig(on_blocks(SwervePlantParams(azimuth_motor_sign=-1)))
    try:
        assert verify(r.host, CFG, clock=r.clock).ok
        report = verify_motion(r.host, CFG, clock=r.clock)
        assert [p.split(":")[0] for p in report.problems] == [
            f"{m} azimuth (ID {d})" for m, role, d in CFG.controllers() if role is Role.AZIMUTH]
        assert report.problems[0].startswith("FL azimuth (ID 5): moved the wrong way (-")
        assert "absolute_encoder_inverted (or azimuth.inverted)" in report.problems[0]
    finally:
        r.close()


def test_on_the_floor_the_other_wheels_turn_too() -> None:
    r = Rig(SwervePlantParams())  # wheels on the floor: one driven wheel rolls the base
    try:
        report = verify_motion(r.host, CFG, clock=r.clock)
        bad = [s for s in report.steps if not s.ok]
        assert {s.role for s in bad} == {Role.DRIVE} and len(bad) == 4
        assert all("is the base on blocks" in s.problems[0] for s in bad)
    finally:
        r.close()


def test_nothing_moves_when_plain_verify_fails(rig: Rig) -> None:
    rig.emu.controller("RR", Role.DRIVE).set_parameter("P 0", 0.5)
    angles0 = rig.plant.module_headings_rad
    report = verify_motion(rig.host, CFG, clock=rig.clock)
    assert not report.ok and report.steps == []
    assert report.problems[-1].startswith("nothing moved: plain verify failed")
    assert any("RR drive (ID 3): parameter 13 (P 0)" in p for p in report.problems)
    frames = rig.sent()
    assert all(n == sf.HEARTBEAT_FRAME and _enabled_ids(v) == [] for n, _d, v in frames)
    assert rig.plant.module_headings_rad == angles0


def test_one_controller_at_a_time_each_stopped_on_a_neutral_setpoint(rig: Rig) -> None:
    assert verify_motion(rig.host, CFG, clock=rig.clock).ok
    enabled: list[int] = []
    order: list[int] = []
    last: dict[int, float] = {}
    for name, dev, v in rig.sent():
        if name == sf.HEARTBEAT_FRAME:
            now = _enabled_ids(v)
            assert len(now) <= 1
            if enabled and now != enabled:  # a controller is disabled: it was on duty 0
                assert last[enabled[0]] == 0.0, enabled
            if now and now != enabled:
                order.append(now[0])
            enabled = now
        else:
            assert name == "DUTY_CYCLE_SETPOINT" and [dev] == enabled
            assert 0.0 <= float(v["SETPOINT"]) <= 0.05 + 1e-6
            last[dev] = float(v["SETPOINT"])
    assert enabled == []
    assert order == [d for _m, _r, d in CFG.controllers()]


class _Interrupting(SteppedClock):
    """Ctrl-C in the middle of the first motion (once a non-zero duty went out)."""

    def __init__(self, rig: Rig) -> None:
        super().__init__(rig.emu)
        self.rig = rig
        self.frames: list[tuple[str, int, dict[str, sf.Value]]] = []

    def sleep(self, dt_s: float) -> None:
        self.frames += self.rig.sent()
        if any(n == "DUTY_CYCLE_SETPOINT" and float(v["SETPOINT"]) > 0 for n, _d, v in
               self.frames[-2:]):
            raise KeyboardInterrupt
        super().sleep(dt_s)


def test_an_interrupt_mid_motion_sends_neutral_and_disables_at_once(rig: Rig) -> None:
    clock = _Interrupting(rig)
    with pytest.raises(KeyboardInterrupt):
        verify_motion(rig.host, CFG, clock=clock)
    frames = clock.frames + rig.sent()
    go = max(i for i, (n, _d, v) in enumerate(frames)
             if n == "DUTY_CYCLE_SETPOINT" and float(v["SETPOINT"]) > 0)
    (n1, d1, v1), *after = frames[go + 1:]
    first = CFG.controllers()[0][2]
    assert (n1, d1, float(v1["SETPOINT"])) == ("DUTY_CYCLE_SETPOINT", first, 0.0)
    assert after and all(n == sf.HEARTBEAT_FRAME and _enabled_ids(v) == []
                         for n, _d, v in after)
    rig.emu.step(clock.t + 0.01)
    assert not any(rig.emu.enabled().values())


class Builder:
    """The builder's eyes for --watch: which wheel or module of the plant moved, and which way,
    between the announcement of a step and its question."""

    def __init__(self, plant: SwervePlant) -> None:
        self.plant = plant
        self.before = self._look()
        self.questions: list[str] = []

    def _look(self) -> list[tuple[float, float]]:
        return [(r.drive_position_rot, h) for r, h in zip(
            self.plant.module_readings(), self.plant.module_headings_rad, strict=True)]

    def announce(self, _line: str) -> None:
        self.before = self._look()

    def confirm(self, question: str) -> bool:
        self.questions.append(question)
        module, role = question.split()[:2]
        now = self._look()
        moved = [(a[0] - b[0], a[1] - b[1]) for a, b in zip(now, self.before, strict=True)]
        k = PLANT_MODULES.index(module)
        i = 0 if role == "drive" else 1
        return moved[k][i] > 0.1 and all(abs(m[i]) < 0.01 for j, m in enumerate(moved) if j != k)


def test_swapped_can_ids_are_blind_to_the_encoders_but_the_builder_sees_them(rig: Rig) -> None:
    rig.emu.swap_ids(("FL", "drive"), ("RR", "drive"))  # each controller takes its wheel along
    assert verify(rig.host, CFG, clock=rig.clock).ok
    assert verify_motion(rig.host, CFG, clock=rig.clock).ok  # every encoder agrees
    eyes = Builder(rig.plant)
    report = verify_motion(rig.host, CFG, clock=rig.clock, progress=eyes.announce,
                           confirm=eyes.confirm)
    assert len(eyes.questions) == 8
    assert eyes.questions[0] == "FL drive (ID 1): did the front-left wheel roll forward?"
    assert [p.split(":")[0] for p in report.problems] == [
        "FL drive (ID 1)", "RR drive (ID 3)", "FL drive (ID 1) and RR drive (ID 3)"]
    assert "the front-left wheel did not roll forward: another module's wheel moved" in (
        report.problems[0])
    assert report.problems[2].endswith("their CAN IDs are probably swapped")


def test_with_the_builder_watching_an_unswapped_base_passes(rig: Rig) -> None:
    eyes = Builder(rig.plant)
    report = verify_motion(rig.host, CFG, clock=rig.clock, progress=eyes.announce,
                           confirm=eyes.confirm)
    assert report.ok, report.problems
    assert all(s.seen for s in report.steps)


@pytest.mark.parametrize(("duty", "timeout", "match"), [
    (0.3, 1.0, r"--duty 0.3: must be > 0 and <= 0.2"),
    (0.0, 1.0, r"--duty 0.0"),
    (math.nan, 1.0, r"--duty nan"),
    (0.05, 5.0, r"--step-timeout 5.0: must be > 0 and <= 3.0 s"),
])
def test_options_outside_their_limits_are_refused(duty: float, timeout: float,
                                                  match: str) -> None:
    with pytest.raises(MotionError, match=match):
        check_options(duty, timeout)


def test_without_yes_nothing_is_opened_or_moved(capsys: pytest.CaptureFixture[str]) -> None:
    # A bus that cannot open: the preview never opens it.
    rc = main(["swerve", "verify", "--motion", "--bus", "socketcan:yor-no-such-can", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1
    assert out["dry_run"] is True and out["ok"] is False
    assert any("on blocks" in line for line in out["plan"])
    assert out["plan"][-1] == "nothing moved: run again with --yes to move the motors"


def test_refused_while_supervise_holds_the_bus(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    with SingleInstanceLock():
        rc = main(["swerve", "verify", "--motion", "--yes", "--bus", "virtual:yor-unused"])
    assert rc == 1
    assert "yor swerve verify --motion refused: yor supervise is running" in (
        capsys.readouterr().err)


def test_yor_swerve_verify_motion_in_real_time_finds_swapped_drives(
        capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO("y\n" * 8))  # --watch: the builder saw each
    name = f"test_swerve_motion_cli_{next(_names)}"
    emu_bus = can.Bus(interface="virtual", channel=name)
    emu = EmulatedBase(emu_bus, SwervePlant(on_blocks(), seed=4), CFG)
    emu.swap_motors(("FR", "drive"), ("RL", "drive"))
    try:
        with EmulatedBaseThread(emu):
            rc = main(["swerve", "verify", "--motion", "--yes", "--watch", "--bus",
                       f"virtual:{name}", "--json"])
    finally:
        emu_bus.shutdown()
    got = capsys.readouterr()
    out = json.loads(got.out)
    # Asked only where the encoders agreed: the six controllers that are not crossed.
    assert got.err.count("? [y/n] ") == 6
    assert "FR drive (ID 4): did" not in got.err
    assert rc == 1
    assert out["static"]["ok"] is True  # plain verify passed
    assert [p.split(":")[0] for p in out["problems"]] == ["FR drive (ID 4)", "RL drive (ID 2)"]
    assert "drives of FR and RL swapped" in out["problems"][0]
    assert not any(emu.enabled().values())


def test_the_plants_blocks_keep_the_chassis_still_while_a_wheel_spins() -> None:
    plant = SwervePlant(dataclasses.replace(on_blocks(), variation_frac=0.0))
    plant.set_voltages([3.0, None, None, None], [None] * 4)
    plant.step(0.5)
    assert plant.wheel_speeds_radps[0] > 10.0
    assert math.hypot(plant.pose.x_m, plant.pose.y_m) < 1e-6
