"""The lift plant (hil_sim/mp/lift_plant.py): speeds, self-locking, end stops, encoder, seeds."""

import itertools
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from yor_host.core.resources import package_path

MP_DIR = package_path("hil_sim", "mp")
sys.path.insert(0, str(MP_DIR))

import lift_plant  # noqa: E402
from lift_plant import LiftPlant  # noqa: E402

SPEED_FLOOR_MPS = 0.035 * 1.3  # 30 % above the paper's 35 mm/s cap = 45.5 mm/s
MID = {"initial_position_m": 0.32}


def full_duty_speed(plant: LiftPlant, duty: float, seconds: float = 1.0) -> float:
    """Speed after `seconds` at `duty` from rest, stepped at 20 ms (the largest supported dt)."""
    for _ in range(round(seconds / 0.02)):
        plant.step(0.02, duty, True)
    return plant.velocity_mps


def hold(plant: LiftPlant, enabled: bool, seconds: float) -> None:
    for _ in range(round(seconds / 0.01)):
        plant.step(0.01, 0.0, enabled)


@pytest.mark.parametrize("seed", [None, *range(10)])
def test_full_duty_speed_exceeds_cap_by_30_percent_both_ways(seed: int | None) -> None:
    up = full_duty_speed(LiftPlant(MID, seed), 1.0)
    down = full_duty_speed(LiftPlant(MID, seed), -1.0)
    assert up >= SPEED_FLOOR_MPS
    assert -down >= SPEED_FLOOR_MPS


def test_nominal_full_duty_speed_is_60_to_75_mm_s() -> None:
    assert 0.060 <= full_duty_speed(LiftPlant(MID), 1.0) <= 0.075
    assert 0.060 <= -full_duty_speed(LiftPlant(MID), -1.0) <= 0.075


def test_speed_floor_holds_at_every_corner_of_the_variation() -> None:
    """Every combination of +-20 % on the parameters that set the steady speed."""
    nominal = LiftPlant().params
    names = [
        "winding_resistance_ohm",
        "torque_constant_nm_per_a",
        "gear_efficiency",
        "screw_friction_coeff",
        "motor_coulomb_friction_nm",
        "motor_viscous_friction_nms",
        "payload_kg",
        "column_moving_kg",
    ]
    assert set(names) <= set(lift_plant.VARIED)
    slowest = math.inf
    for factors in itertools.product((0.8, 1.2), repeat=len(names)):
        overrides = {n: nominal[n] * f for n, f in zip(names, factors, strict=True)}
        overrides.update(MID)
        for duty in (1.0, -1.0):
            slowest = min(slowest, abs(full_duty_speed(LiftPlant(overrides), duty, 0.4)))
    assert slowest >= SPEED_FLOOR_MPS


@pytest.mark.parametrize("seed", [None, *range(10)])
def test_lowering_is_faster_than_raising_because_gravity_helps(seed: int | None) -> None:
    up = full_duty_speed(LiftPlant(MID, seed), 1.0)
    down = -full_duty_speed(LiftPlant(MID, seed), -1.0)
    assert down > up
    # ...and raising draws more current than lowering.
    p_up, p_down = LiftPlant(MID, seed), LiftPlant(MID, seed)
    full_duty_speed(p_up, 1.0)
    full_duty_speed(p_down, -1.0)
    assert abs(p_up.current_a) > abs(p_down.current_a)


def test_heavier_payload_raises_slower() -> None:
    light = full_duty_speed(LiftPlant({"payload_kg": 6.0, **MID}), 1.0)
    heavy = full_duty_speed(LiftPlant({"payload_kg": 18.0, **MID}), 1.0)
    assert heavy < light


@pytest.mark.parametrize("seed", [None, *range(10)])
@pytest.mark.parametrize("enabled", [False, True], ids=["coast", "brake"])
def test_self_locking_no_drift_over_10_s_after_a_move(seed: int | None, enabled: bool) -> None:
    for duty in (1.0, -1.0):
        plant = LiftPlant({"payload_kg": 18.0, **MID}, seed)  # extra heavy payload
        full_duty_speed(plant, duty, 0.5)
        hold(plant, enabled, 1.0)
        assert plant.velocity_mps == 0.0  # came to rest
        rest_m, rest_counts = plant.position_m, plant.encoder_counts()
        hold(plant, enabled, 10.0)
        assert plant.position_m == rest_m
        assert plant.encoder_counts() == rest_counts
        assert plant.velocity_mps == 0.0


def test_friction_holds_more_than_the_load_alone() -> None:
    """The static holding torque downward exceeds what gravity applies (self-locking margin)."""
    p = LiftPlant({"payload_kg": 40.0})
    assert p.friction_down_nm > 0.0
    weight_torque = (
        (p.params["payload_kg"] + p.params["column_moving_kg"])
        * p.params["gravity_mps2"]
        * p.params["screw_lead_m"]
        / (2 * math.pi * p.params["gear_ratio"])
    )
    assert p.friction_up_nm > weight_torque  # raising must overcome more than the weight


def test_not_self_locking_parameters_are_rejected() -> None:
    with pytest.raises(ValueError, match="self-locking"):
        LiftPlant({"screw_friction_coeff": 0.05})


def test_coast_stops_quickly_and_brake_stops_sooner() -> None:
    def stop_distance(enabled: bool) -> float:
        plant = LiftPlant(MID)
        full_duty_speed(plant, 1.0)
        start = plant.position_m
        hold(plant, enabled, 1.0)
        assert plant.velocity_mps == 0.0
        return plant.position_m - start

    coast, brake = stop_distance(False), stop_distance(True)
    assert 0.0 < brake < coast < 0.005


@pytest.mark.parametrize("duty", [1.0, -1.0])
def test_stops_at_the_end_and_stalls_with_rising_current(duty: float) -> None:
    plant = LiftPlant(MID)
    travel = plant.params["travel_m"]
    moving_current = abs(full_duty_speed(plant, duty, 0.5) and plant.current_a)
    for _ in range(1000):  # 20 s: far longer than the stroke takes
        plant.step(0.02, duty, True)
        assert 0.0 <= plant.position_m <= travel
    if duty > 0:
        assert plant.at_top and not plant.at_bottom and plant.position_m == travel
    else:
        assert plant.at_bottom and not plant.at_top and plant.position_m == 0.0
    assert plant.velocity_mps == 0.0
    assert abs(plant.current_a) == pytest.approx(plant.stall_current_a)
    assert abs(plant.current_a) > 4 * moving_current


def test_leaves_the_end_stop_when_driven_away() -> None:
    plant = LiftPlant({"initial_position_m": 0.0})
    assert plant.at_bottom
    plant.step(0.02, -1.0, True)
    assert plant.position_m == 0.0
    full_duty_speed(plant, 1.0, 0.5)
    assert plant.position_m > 0.02 and not plant.at_bottom


def test_small_duty_does_not_break_away_but_large_duty_does() -> None:
    plant = LiftPlant(MID)
    start = plant.position_m
    full_duty_speed(plant, 0.05, 1.0)
    assert plant.position_m == start and plant.current_a > 0.0  # stuck, current flows
    full_duty_speed(plant, 0.5, 1.0)
    assert plant.position_m > start


def test_step_size_does_not_change_the_result_much() -> None:
    a, b = LiftPlant(MID), LiftPlant(MID)
    for _ in range(50):
        a.step(0.02, 0.8, True)
    for _ in range(1000):
        b.step(0.001, 0.8, True)
    assert a.position_m == pytest.approx(b.position_m, abs=1e-4)
    assert a.velocity_mps == pytest.approx(b.velocity_mps, rel=1e-3)


def test_encoder_counts_are_the_floor_of_position_plus_offset() -> None:
    plant = LiftPlant({"encoder_offset_counts": 777, "initial_position_m": 0.0})
    cpm = plant.params["encoder_counts_per_m"]
    assert cpm == 20000.0
    assert plant.encoder_counts() == 777
    seen = set()
    for i in range(1000):
        plant.step(0.0005, 0.6 if i < 700 else -0.8, True)
        counts = plant.encoder_counts()
        assert counts == math.floor(plant.position_m * cpm) + 777
        seen.add(counts)
    assert len(seen) > 200  # many distinct counts passed, each one quantised


def test_power_on_count_is_not_zero_by_default() -> None:
    plant = LiftPlant()
    assert plant.encoder_counts() != 0
    bottom = LiftPlant({"initial_position_m": 0.0})
    assert bottom.encoder_counts() != 0


def test_injected_glitch_is_a_permanent_offset() -> None:
    plant = LiftPlant(MID)
    before = plant.encoder_counts()
    plant.inject_glitch(-37)
    assert plant.encoder_counts() == before - 37
    full_duty_speed(plant, 1.0, 0.2)
    cpm = plant.params["encoder_counts_per_m"]
    offset = plant.params["encoder_offset_counts"]
    assert plant.encoder_counts() == math.floor(plant.position_m * cpm) + offset - 37


def test_same_seed_gives_identical_parameters() -> None:
    for seed in range(10):
        assert LiftPlant(seed=seed).params == LiftPlant(seed=seed).params


def test_seeds_vary_only_physical_parameters_within_20_percent() -> None:
    nominal = LiftPlant().params
    all_params = [LiftPlant(seed=s).params for s in range(50)]
    for name in lift_plant.NAMES:
        values = [p[name] for p in all_params]
        if name in lift_plant.VARIED:
            assert len(set(values)) == len(values), name  # each seed differs
            for v in values:
                assert 0.8 * nominal[name] <= v <= 1.2 * nominal[name], name
            spread = (max(values) - min(values)) / nominal[name]
            assert spread > 0.2, name  # the range is actually used
        else:
            assert set(values) == {nominal[name]}, name


def test_overrides_are_exact_and_applied_after_the_seed() -> None:
    plant = LiftPlant({"payload_kg": 10.0}, seed=3)
    assert plant.params["payload_kg"] == 10.0
    assert (
        plant.params["winding_resistance_ohm"] == LiftPlant(seed=3).params["winding_resistance_ohm"]
    )


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"payload_kgs": 1.0}, "unknown"),
        ({"payload_kg": float("nan")}, "finite"),
        ({"payload_kg": "heavy"}, "number"),
        ({"gear_efficiency": 1.5}, "exceeds 1"),
        ({"initial_position_m": 0.9}, "outside"),
    ],
)
def test_bad_overrides_are_rejected_by_name(overrides: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        LiftPlant(overrides)


def test_bad_step_arguments_are_rejected() -> None:
    plant = LiftPlant()
    with pytest.raises(ValueError):
        plant.step(-0.001, 0.0, True)
    with pytest.raises(ValueError):
        plant.step(0.001, float("nan"), True)


def test_coast_draws_no_current_and_brake_draws_back_emf_current() -> None:
    coast, brake = LiftPlant(MID), LiftPlant(MID)
    for p in (coast, brake):
        full_duty_speed(p, 1.0, 0.5)
    coast.step(0.001, 1.0, False)
    brake.step(0.001, 0.0, True)
    assert coast.current_a == 0.0
    assert brake.current_a < -1.0  # generating: opposite sign to the motoring current


SCRIPT = """
from lift_plant import LiftPlant
for seed in (None, 0, 7):
    p = LiftPlant({"initial_position_m": 0.3}, seed)
    for i in range(300):
        d = 1.0 if i < 100 else (0.0 if i < 150 else -0.7)
        p.step(0.02 if i % 3 else 0.0013, d, i < 250)
        if i % 25 == 0:
            print(i, repr(p.position_m), repr(p.velocity_mps), repr(p.current_a),
                  p.encoder_counts())
"""


def run_script_cpython() -> list[list[float]]:
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        env={**os.environ, "PYTHONPATH": str(MP_DIR)},
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    ).stdout
    return [[float(f) for f in line.split()] for line in out.splitlines()]


@pytest.mark.skipif(shutil.which("micropython") is None, reason="micropython not installed")
def test_micropython_gives_the_same_numbers_as_cpython() -> None:
    out = subprocess.run(
        ["micropython", "-c", SCRIPT],
        env={**os.environ, "MICROPYPATH": str(MP_DIR)},
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    ).stdout
    mp = [[float(f) for f in line.split()] for line in out.splitlines()]
    cp = run_script_cpython()
    assert len(mp) == len(cp) == 36
    for row_mp, row_cp in zip(mp, cp, strict=True):
        assert row_mp[0] == row_cp[0] and row_mp[-1] == row_cp[-1]  # step index, counts
        assert row_mp == pytest.approx(row_cp, rel=1e-9, abs=1e-12)


@pytest.mark.skipif(shutil.which("mpy-cross") is None, reason="mpy-cross not installed")
def test_mpy_cross_compiles_the_plant_for_the_pico(tmp_path: Path) -> None:
    out = tmp_path / "lift_plant.mpy"
    subprocess.run(
        ["mpy-cross", "-march=armv6m", "-o", str(out), str(MP_DIR / "lift_plant.py")],
        check=True,
        capture_output=True,
        timeout=60,
    )
    assert out.stat().st_size > 0
