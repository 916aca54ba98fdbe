"""yor lift calibrate (yor_host.hal.lift_calibrate) against the lock-step lift: the plant's encoder
has a true counts per mm other than robot.toml's, the builder's tape is the plant's true position
rounded to 0.5 mm, and calibration must find the true scale within ``SCALE_TOLERANCE``, write only
that line into the configuration directory's robot.toml, and verify by a move on the new scale.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil_sim.lift_demo import home, supervised
from hil_sim.lockstep import LiftLockstep
from yor_host.commands import Source
from yor_host.config import (
    RobotConfig,
    default_config_path,
    load_config,
    load_config_text,
    with_overrides,
)
from yor_host.hal import lift_calibrate as lc
from yor_host.runtime.lock import LOCK_NAME, SingleInstanceLock
from yor_host.safety.session import SupervisedLift

REPO = Path(__file__).resolve().parents[2]
SCALE_TOLERANCE = 0.001  # relative: a 0.25 mm reading error over a >= 500 mm rise is 0.05 %
TAPE_MM = 0.5  # the builder's tape reads to half a millimetre


def tape(sim: LiftLockstep) -> float:
    """The carriage's rise above the bottom end stop, as a tape reads it."""
    return round(sim.plant.position_m * 1000.0 / TAPE_MM) * TAPE_MM


def rig(true_counts_per_mm: float, seed: int = 1) -> LiftLockstep:
    return LiftLockstep({"initial_position_m": 0.03,
                         "encoder_counts_per_m": true_counts_per_mm * 1000.0}, seed=seed)


def run(sim: LiftLockstep, out: Path, robot: RobotConfig | None = None,
        measured: float | str | None = "tape", run_scale: float | None = None,
        verify_offset_mm: float = 0.0, ports: list[str] | None = None,
        lowest_mm: list[float] | None = None) -> lc.Calibration:
    robot = robot or load_config()
    source = default_config_path()

    def session(r: RobotConfig) -> lc.LiftSession:
        if ports is not None:
            ports.append(r.lift.port)
        if lowest_mm is not None:  # the lowest the carriage went in each session
            lowest_mm.append(math.inf)
            i = len(lowest_mm) - 1

            def low(s: LiftLockstep) -> None:
                lowest_mm[i] = min(lowest_mm[i], s.plant.position_m * 1000.0)

            sim.on_step.append(low)
        return supervised(r, sim)

    def top(_t: lc.TopReading) -> float | None:
        return tape(sim) if measured == "tape" else measured  # type: ignore[return-value]

    return lc.calibrate(session, robot, source.read_text(encoding="utf-8"),
                        str(source), out, top, lambda _mm: tape(sim) + verify_offset_mm,
                        run_scale)


@pytest.mark.parametrize("true_scale", [23.0, 19.5, 31.7])
def test_calibrate_finds_the_true_scale_writes_one_line_and_verifies(
        tmp_path: Path, true_scale: float) -> None:
    sim = rig(true_scale)
    out = tmp_path / "config" / "robot.toml"
    ports: list[str] = []
    robot = load_config()
    robot = dataclasses.replace(robot, lift=dataclasses.replace(robot.lift, port="/dev/sim"))
    lowest: list[float] = []
    cal = run(sim, out, robot=robot, ports=ports, lowest_mm=lowest)
    assert ports == ["/dev/sim", "/dev/sim"]  # the verify session keeps the run's --port
    assert lowest[1] <= 0.1  # verifying, it homed again (down to the end stop) on the new scale
    assert cal.ok, cal.lines()
    assert cal.stage == "verified"
    assert cal.counts_per_mm is not None
    assert abs(cal.counts_per_mm / true_scale - 1.0) <= SCALE_TOLERANCE, cal.to_dict()
    # The file: robot.toml with only [lift] encoder_counts_per_mm changed; it loads.
    shipped = default_config_path().read_text(encoding="utf-8").splitlines()
    written = out.read_text(encoding="utf-8").splitlines()
    changed = [(a, b) for a, b in zip(shipped, written, strict=True) if a != b]
    assert len(changed) == 1 and changed[0][1].startswith("encoder_counts_per_mm = ")
    assert load_config(out).lift.encoder_counts_per_mm == pytest.approx(cal.counts_per_mm,
                                                                        abs=1e-4)
    # Verified by a move on the new scale, measured on the plant.
    assert cal.verify_target_rise_mm is not None
    assert abs(sim.plant.position_m * 1000.0 - cal.verify_target_rise_mm) <= 1.0
    assert sim.max_abs_velocity_mps <= 0.035 + 1e-9


def test_a_lower_true_scale_meets_the_top_end_is_refused_and_the_named_run_scale_fits(
        tmp_path: Path) -> None:
    sim = rig(17.0)
    out = tmp_path / "robot.toml"
    with pytest.raises(lc.LiftCalibrationError, match="met its top end") as e:
        run(sim, out)
    assert not out.exists()
    assert sim.plant.at_top
    m = re.search(r"--run-counts-per-mm ([0-9.]+)", str(e.value))
    assert m is not None
    # The operator clears the fault (as yor lift clear), then runs on the named scale.
    clear = supervised(load_config(), sim)
    clear.connect()
    clear.supervisor.reset(clear.clock.now(), Source.TELEOP)
    clear.spin(0.3)
    clear.driver.close()
    cal = run(sim, out, run_scale=float(m.group(1)))
    assert cal.ok, cal.lines()
    assert cal.counts_per_mm is not None
    assert abs(cal.counts_per_mm / 17.0 - 1.0) <= SCALE_TOLERANCE
    # With the true scale below the run's, the column moves faster than the firmware believes:
    # the run's moves are at homing speed, so it stays below the cap.
    assert sim.max_abs_velocity_mps <= 0.035 + 1e-9


def test_without_a_measurement_nothing_is_written_and_the_top_repeats(tmp_path: Path) -> None:
    sim = rig(23.0)
    out = tmp_path / "robot.toml"
    first = run(sim, out, measured=None)
    assert first.ok and first.stage == "measure" and not out.exists()
    measured = tape(sim)  # measured now, given to the next run (--measured-mm)
    second = run(sim, out, measured=measured)
    assert first.top is not None and second.top is not None
    assert abs(second.top.counts - first.top.counts) <= 6  # position tolerance: 0.3 mm
    assert second.ok and second.counts_per_mm is not None
    assert abs(second.counts_per_mm / 23.0 - 1.0) <= SCALE_TOLERANCE


@pytest.mark.parametrize(("measured", "why"), [
    (53.9, "below 100 mm"),  # the rise in cm
    (900.0, "exceeds the column's stroke"),
    (250.0, "outside the firmware's range"),  # 12400 counts / 250 mm = 49.6 counts/mm
])
def test_implausible_measurements_are_refused_and_nothing_is_written(
        tmp_path: Path, measured: float, why: str) -> None:
    sim = rig(20.0)
    out = tmp_path / "robot.toml"
    with pytest.raises(lc.LiftCalibrationError, match=why):
        run(sim, out, measured=measured)
    assert not out.exists()


def test_a_verification_measurement_that_does_not_match_fails(tmp_path: Path) -> None:
    sim = rig(23.0)
    cal = run(sim, tmp_path / "robot.toml", verify_offset_mm=lc.VERIFY_TOLERANCE_MM + 1.0)
    assert not cal.ok
    assert any("measured rise" in p for p in cal.problems), cal.problems


def test_counts_text_changes_only_the_lift_line_and_refuses_what_does_not_load() -> None:
    text = default_config_path().read_text(encoding="utf-8")
    new = lc.counts_text(text, 23.2537)
    assert load_config_text(new).lift.encoder_counts_per_mm == 23.2537
    assert [a for a, b in zip(text.splitlines(), new.splitlines(), strict=True) if a != b] == [
        line for line in text.splitlines() if line.startswith("encoder_counts_per_mm")]
    with pytest.raises(lc.LiftCalibrationError, match="no encoder_counts_per_mm line"):
        lc.counts_text(text.replace("encoder_counts_per_mm", "# encoder_counts_per_mm"), 23.0)
    with pytest.raises(Exception, match="position_tolerance_mm"):
        lc.counts_text(text, 2.0)  # one count (0.5 mm) above the position tolerance


@given(counts=st.integers(0, 26400), counts_per_m=st.integers(10000, 40000))
def test_counts_from_travel_recovers_the_firmware_count(counts: int, counts_per_m: int) -> None:
    travel_um = int(counts * (1000000.0 / counts_per_m))  # as yor_lift_fw.control._measure
    assert lc.counts_from_travel(travel_um / 1e6, counts_per_m) == counts


def test_run_scale_outside_the_firmware_range_is_refused() -> None:
    with pytest.raises(lc.LiftCalibrationError, match=re.escape("10..40 counts/mm")):
        lc.run_config(load_config(), 45.0)


def test_calibrate_refuses_while_yor_supervise_holds_the_lift(tmp_path: Path) -> None:
    env = dict(os.environ, XDG_RUNTIME_DIR=str(tmp_path), YOR_CONFIG_DIR=str(tmp_path / "cfg"))
    with SingleInstanceLock(str(tmp_path / LOCK_NAME)):
        r = subprocess.run([sys.executable, "-m", "yor_host.cli", "lift", "calibrate",
                            "--measured-mm", "600", "--port", "/dev/null", "--json"],
                           capture_output=True, text=True, timeout=60, cwd=REPO, env=env)
    assert r.returncode == 1, r.stderr
    assert "yor lift calibrate refused" in r.stderr
    assert json.loads(r.stdout)["ok"] is False
    assert not (tmp_path / "cfg").exists()


def stepped(overrides: dict[str, float] | None = None) -> tuple[LiftLockstep, SupervisedLift]:
    """A homed lift at 0.90 m, on robot.toml's gains with ``overrides`` ([lift] keys)."""
    robot = with_overrides(load_config(), {f"lift.{k}": v for k, v in (overrides or {}).items()})
    sim = LiftLockstep({"initial_position_m": 0.03}, seed=1)
    session = supervised(robot, sim)
    session.connect()
    session.enable()
    home(session)
    first = lc.step_response(session, robot.lift, 1.22)  # the whole travel once: verified
    # Above the travel explored since homing the firmware went at homing speed, and says so.
    assert not first.travel_verified and "travel not verified" in first.line()
    assert first.rise_time_s is not None and first.rise_time_s > 2 * first.profile_rise_time_s
    lc.step_response(session, robot.lift, 0.90)
    return sim, session


def test_step_response_reads_what_the_plant_did() -> None:
    sim, session = stepped()
    lift = session.cfg.lift
    for height in (0.91, 0.70):
        sim.samples.clear()
        sim.record = True
        r = lc.step_response(session, lift, height)
        sim.record = False
        target = lift.height_to_travel_m(height)
        sign = 1.0 if r.step_mm > 0 else -1.0
        plant_over = max([(s.position_m - target) * sign for s in sim.samples] + [0.0]) * 1e3
        plant_final = (sim.plant.position_m - target) * 1e3
        count_mm = 1.0 / lift.encoder_counts_per_mm
        assert abs(r.overshoot_mm - plant_over) <= 2 * count_mm, r
        assert abs(r.steady_state_error_mm - plant_final) <= 2 * count_mm, r
        # The shipped gains follow the firmware's reference within a telemetry period or two.
        assert r.rise_time_s is not None
        assert abs(r.rise_time_s - r.profile_rise_time_s) <= 2.5 * lift.telemetry_period_s, r
        assert r.settle_time_s is not None and abs(r.steady_state_error_mm) <= 0.3
        assert r.peak_duty < 1.0 and r.travel_verified


def test_a_detuned_loop_shows_in_the_step() -> None:
    _, good = stepped()
    ref = lc.step_response(good, good.cfg.lift, 0.91)
    _, weak_ff = stepped({"kff_vel_duty_per_mm_s": 0.005, "ki_vel_duty_per_mm": 0.02})
    lagging = lc.step_response(weak_ff, weak_ff.cfg.lift, 0.91)
    assert lagging.rise_time_s is not None and ref.rise_time_s is not None
    assert lagging.rise_time_s >= 1.5 * lagging.profile_rise_time_s  # too little feed-forward
    # A weak position gain shows where the column lags its reference (here a little less
    # feed-forward than the plant needs): the last mm crawls in (kp_pos 4 settles it in 0.5 s).
    _, weak_kp = stepped({"kp_pos_per_s": 0.5, "kff_vel_duty_per_mm_s": 0.013})
    creeping = lc.step_response(weak_kp, weak_kp.cfg.lift, 0.91)
    assert ref.settle_time_s is not None and creeping.settle_time_s is not None
    assert creeping.settle_time_s >= 4.0 * ref.settle_time_s  # the last mm crawls in


def test_step_metrics_and_the_reference_profile_on_known_curves() -> None:
    # 0 -> 10 mm linearly over 1 s, 1 mm beyond, back to 10 mm at 1.5 s, then held.
    xs = [(t / 100.0, min(t / 100.0, 1.1) * 0.01 if t <= 110 else 0.0101 - (t - 110) * 2.5e-6)
          for t in range(0, 150)] + [(t / 100.0, 0.01) for t in range(150, 200)]
    samples = [lc.StepSample(t, x, 0.0, 0.0) for t, x in xs]
    rise, over, settle, sse = lc.step_metrics(samples, 0.0, 0.0, 0.01, 0.0003, 1.6)
    assert rise == pytest.approx(0.8, abs=0.011)
    assert over == pytest.approx(0.001, abs=1e-4)
    assert settle is not None and 1.0 < settle < 1.5
    assert sse == pytest.approx(0.0, abs=1e-9)
    # The trapezoid: 10 mm at 30 mm/s and 150 mm/s^2 takes 10/30 + 30/150 s; a triangle below.
    assert lc.profile_time_s(0.01, 0.01, 0.03, 0.15) == pytest.approx(0.01 / 0.03 + 0.2)
    # 3 mm to cruise speed in 0.2 s, then 2 mm more at 30 mm/s.
    assert lc.profile_time_s(0.005, 0.01, 0.03, 0.15) == pytest.approx(0.2 + 0.002 / 0.03)
    assert lc.profile_time_s(0.002, 0.004, 0.03, 0.15) == pytest.approx(math.sqrt(0.004 / 0.15))


@pytest.mark.slow
def test_cli_against_the_emulated_pico_in_real_time(tmp_path: Path) -> None:
    """``yor sim``'s Pico (MicroPython) with a true 23 counts/mm; ~3 min of real time."""
    from hil_sim.pico import EmulatedPico
    from yor_host.core.resources import package_path

    true = 23.0
    # The run ends at the soft maximum on robot.toml's 20 counts/mm: 12400 counts, so the
    # carriage stands 12400 / 23 mm above the bottom end; a tape reads it to 0.5 mm.
    measured = round(12400 / true / TAPE_MM) * TAPE_MM
    env = {"YOR_SIM_PLANT": json.dumps({"encoder_counts_per_m": true * 1000.0,
                                        "initial_position_m": 0.02})}
    pico = EmulatedPico(env=env)
    pico.install_firmware(package_path("yor_firmware", "pico_lift"))
    with pico:
        cfg_dir = tmp_path / "cfg"
        r = subprocess.run(
            [sys.executable, "-m", "yor_host.cli", "lift", "calibrate", "--port", pico.port,
             "--measured-mm", str(measured), "--json"], capture_output=True, text=True,
            timeout=600, cwd=REPO,
            env=dict(os.environ, XDG_RUNTIME_DIR=str(tmp_path), YOR_CONFIG_DIR=str(cfg_dir)))
    assert r.returncode == 0, (r.stdout, r.stderr)
    obj = json.loads(r.stdout)
    assert obj["ok"] and obj["stage"] == "verified"
    assert abs(obj["counts_per_mm"] / true - 1.0) <= SCALE_TOLERANCE
    assert load_config(cfg_dir / "robot.toml").lift.encoder_counts_per_mm == pytest.approx(
        obj["counts_per_mm"], abs=1e-4)
