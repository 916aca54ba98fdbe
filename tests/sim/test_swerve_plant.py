"""The swerve base's physical plant: motors, modules, tyres, chassis and bus, driven by voltages."""

from __future__ import annotations

import dataclasses
import math
import statistics
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil_sim.swerve_plant import (
    ModuleReading,
    SwervePlant,
    SwervePlantError,
    SwervePlantParams,
)
from yor_host.config.ceilings import BASE_HW_TRANSLATION_MAX_MPS, BASE_TRANSLATION_MAX_MPS

DT = 0.02  # s, the host's control period order of magnitude and the stated stability bound
TWO_PI = 2.0 * math.pi
QUARTER = 0.5 * math.pi


def run(plant: SwervePlant, seconds: float, dt: float = DT) -> None:
    for _ in range(round(seconds / dt)):
        plant.step(dt)


def speed(plant: SwervePlant) -> float:
    t = plant.twist_world
    return math.hypot(t.vx_mps, t.vy_mps)


def state_is_finite(plant: SwervePlant) -> bool:
    values = [*plant.pose, *plant.twist_world, plant.bus_voltage_v, *plant.module_headings_rad,
              *plant.wheel_speeds_radps]
    for r in plant.module_readings():
        values.extend(float(v) for v in dataclasses.astuple(r))
    return all(math.isfinite(v) for v in values)


def unwrap_step(prev: float, new: float) -> float:
    """The signed change between two angles in [0, 2 pi), assuming it is below pi."""
    return (new - prev + math.pi) % TWO_PI - math.pi


# -- straight line, rotation, lateral -----------------------------------------------------------


def test_full_voltage_reaches_near_free_speed_and_far_above_the_software_cap() -> None:
    plant = SwervePlant()
    free = plant.params.free_ground_speed_mps  # 6784 RPM / 4.714 x pi x 76.2 mm = 5.74 m/s (14T)
    assert free == pytest.approx(6784.0 / 60.0 / (990.0 / 210.0) * math.pi * 0.0762)
    plant.set_voltages([12.0] * 4, [0.0] * 4)
    run(plant, 4.0)
    top = plant.twist_world.vx_mps
    print(f"\ntop speed (14T pinion, 12 V): {top:.3f} m/s loaded, {free:.3f} m/s free")
    assert 0.9 * free < top < free
    assert abs(plant.twist_world.vy_mps) < 1e-9 and abs(plant.twist_world.wz_radps) < 1e-9
    # The plant is capable of far more than the paper's hardware figure and the software caps
    # (ceilings.py: 1.5 m/s hardware, 0.25 m/s teleop/policy): the cap lives in the host.
    assert top > 3.0 * BASE_HW_TRANSLATION_MAX_MPS > 10.0 * BASE_TRANSLATION_MAX_MPS


def test_a_full_voltage_launch_is_traction_limited_to_mu_g() -> None:
    plant = SwervePlant()
    mu_g = plant.params.tire_friction_coeff * plant.params.gravity_mps2
    plant.set_voltages([12.0] * 4, [0.0] * 4)
    plant.step(0.05)
    accel = plant.twist_world.vx_mps / 0.05
    assert 0.97 * mu_g < accel <= mu_g  # the tyres spin up: friction circle, minus rolling loss
    assert all(r.slip_speed_mps > 0.5 for r in plant.module_readings())  # wheelspin


def test_a_12_tooth_pinion_gives_the_4_9_mps_free_speed() -> None:
    plant = SwervePlant(SwervePlantParams(drive_pinion_teeth=12))
    free = plant.params.free_ground_speed_mps
    assert free == pytest.approx(4.92, abs=0.01)
    plant.set_voltages([12.0] * 4, [0.0] * 4)
    run(plant, 4.0)
    print(f"\ntop speed (12T pinion, 12 V): {plant.twist_world.vx_mps:.3f} m/s, free {free:.3f}")
    assert 0.9 * free < plant.twist_world.vx_mps < free


def test_left_back_right_forward_turns_counter_clockwise_in_place() -> None:
    plant = SwervePlant()
    plant.set_voltages([-6.0, 6.0, 6.0, -6.0], [0.0] * 4)  # FL, FR, RR, RL
    run(plant, 2.0)
    tw = plant.twist_world
    assert tw.wz_radps > 2.0
    assert math.hypot(plant.pose.x_m, plant.pose.y_m) < 1e-6
    assert math.hypot(tw.vx_mps, tw.vy_mps) < 1e-6
    # Wheels at 0 deg are not tangent to the turn: they skid sideways (skid steer), with heat.
    assert all(r.slip_speed_mps > 0.1 and r.slip_power_w > 1.0 for r in plant.module_readings())


def test_modules_at_90_degrees_drive_the_base_to_the_left() -> None:
    plant = SwervePlant()
    plant.reset(module_headings_rad=[QUARTER] * 4)
    plant.set_voltages([4.0] * 4, [0.0] * 4)
    run(plant, 1.5)
    tw = plant.twist_body
    assert tw.vy_mps > 1.0
    assert abs(tw.vx_mps) < 1e-6 and abs(tw.wz_radps) < 1e-6
    assert plant.pose.y_m > 0.5 and abs(plant.pose.x_m) < 1e-6


def test_motion_is_expressed_in_the_world_frame_after_a_yawed_reset() -> None:
    plant = SwervePlant()
    plant.reset((1.0, 2.0, QUARTER))  # base faces +y of the world
    plant.set_voltages([4.0] * 4, [0.0] * 4)
    run(plant, 1.0)
    assert plant.twist_world.vy_mps > 1.0 and abs(plant.twist_world.vx_mps) < 1e-6
    assert plant.twist_body.vx_mps == pytest.approx(plant.twist_world.vy_mps)
    assert plant.pose.x_m == pytest.approx(1.0, abs=1e-6) and plant.pose.y_m > 2.5
    qpos = plant.to_mujoco_qpos()
    assert qpos[:2] == (plant.pose.x_m, plant.pose.y_m)
    assert 2.0 * math.atan2(qpos[6], qpos[3]) == pytest.approx(QUARTER)


# -- azimuth and encoders ----------------------------------------------------------------------


@pytest.mark.parametrize("inverted", [True, False])
def test_azimuth_voltage_turns_the_module_ccw_and_the_encoder_wraps(inverted: bool) -> None:
    params = SwervePlantParams(azimuth_encoder_inverted=(inverted,) * 4)
    plant = SwervePlant(params)
    plant.set_voltages([0.0] * 4, [3.0] * 4)
    prev = [r.azimuth_abs_rad for r in plant.module_readings()]
    travelled = [0.0] * 4
    wrapped = [False] * 4
    for _ in range(150):  # 3 s at ~5 rad/s: almost 2.5 turns
        plant.step(DT)
        for k, r in enumerate(plant.module_readings()):
            assert 0.0 <= r.azimuth_abs_rad < TWO_PI and 0.0 <= r.azimuth_abs_raw_rad < TWO_PI
            delta = unwrap_step(prev[k], r.azimuth_abs_rad)
            wrapped[k] |= abs(r.azimuth_abs_rad - prev[k]) > math.pi
            travelled[k] += delta
            prev[k] = r.azimuth_abs_rad
    heads = plant.module_headings_rad
    assert all(h > TWO_PI for h in heads)  # positive voltage: CCW (theta increases)
    assert all(wrapped)
    for k in range(4):
        expected = heads[k] if inverted else -heads[k]  # the REV template's inversion: same sense
        assert travelled[k] == pytest.approx(expected, abs=1e-9)


def test_absolute_encoder_reads_the_module_angle_minus_its_zero_offset() -> None:
    offsets = (0.3, 2.0, 4.5, 6.0)
    plant = SwervePlant(SwervePlantParams(azimuth_encoder_offset_rad=offsets))
    heads = [0.0, QUARTER, -1.0, 7.0]
    plant.reset(module_headings_rad=heads)
    for r, h, off in zip(plant.module_readings(), heads, offsets, strict=True):
        assert r.azimuth_abs_rad == pytest.approx((h - off) % TWO_PI)
        assert r.azimuth_abs_raw_rad == pytest.approx((off - h) % TWO_PI)
    # The defaults are non-zero: a host that skips calibration is visibly wrong.
    default = SwervePlant().module_readings()
    assert all(r.azimuth_abs_rad > 0.1 for r in default)


def test_drive_and_azimuth_encoders_are_the_integral_of_their_velocities() -> None:
    plant = SwervePlant(seed=3)
    h = plant.params.max_substep_s  # one substep per step: the position update is exact
    pattern = [(6.0, -2.0), (-3.0, 4.0), (9.0, 0.5), (0.0, -6.0)]
    prev = plant.module_readings()
    abs_travel = [0.0] * 4
    for i in range(1000):
        dv, av = pattern[(i // 100) % 4]
        plant.set_voltages([dv, -dv, dv, 0.5 * dv], [av, -av, 0.3 * av, av])
        plant.step(h)
        now = plant.module_readings()
        for k in range(4):
            assert now[k].drive_position_rot - prev[k].drive_position_rot == pytest.approx(
                now[k].drive_velocity_rpm / 60.0 * h, rel=1e-9, abs=1e-12)
            assert now[k].azimuth_motor_position_rot - prev[k].azimuth_motor_position_rot == (
                pytest.approx(now[k].azimuth_motor_velocity_rpm / 60.0 * h, rel=1e-9, abs=1e-12))
            abs_travel[k] += unwrap_step(prev[k].azimuth_abs_rad, now[k].azimuth_abs_rad)
        prev = now
    g_az = plant.params.azimuth_reduction
    for k in range(4):  # the motor's own encoder and the absolute encoder agree through the gear
        assert prev[k].azimuth_motor_position_rot == pytest.approx(abs_travel[k] * g_az / TWO_PI,
                                                                   abs=1e-6)


def test_rolling_without_slip_the_drive_encoder_measures_the_distance() -> None:
    plant = SwervePlant()
    plant.set_voltages([2.0] * 4, [0.0] * 4)  # gentle: the tyres barely slip
    run(plant, 3.0)
    g = plant.params.drive_reduction
    circumference = math.pi * plant.params.wheel_diameter_m
    for r in plant.module_readings():
        wheel_distance = r.drive_position_rot / g * circumference
        assert wheel_distance == pytest.approx(plant.pose.x_m, rel=0.01)
        assert r.drive_velocity_rpm / 60.0 / g * circumference == pytest.approx(
            plant.twist_world.vx_mps, rel=0.01)


# -- fighting modules, energy, bus -------------------------------------------------------------


def test_fighting_modules_slip_and_heat_but_the_state_stays_finite_and_bounded() -> None:
    plant = SwervePlant(seed=5)
    plant.reset(module_headings_rad=[0.0, QUARTER, 0.0, -QUARTER])
    plant.set_voltages([12.0] * 4, [0.0] * 4)
    free = plant.params.free_ground_speed_mps
    for _ in range(250):
        plant.step(DT)
        assert state_is_finite(plant)
        assert speed(plant) < free
        for r in plant.module_readings():
            assert r.slip_speed_mps < 2.0 * free
    readings = plant.module_readings()
    assert sum(r.slip_power_w for r in readings) > 100.0  # sliding turns the motors' work to heat
    assert all(r.slip_energy_j > 0.0 for r in readings)
    assert all(r.drive_temperature_c > plant.params.ambient_temperature_c for r in readings)


def coast_from_speed(brake: bool) -> tuple[float, float]:
    """Drive to ~1.4 m/s, release (coast or brake); (time to rest s, largest KE rise J)."""
    plant = SwervePlant()
    plant.set_voltages([3.0] * 4, [0.0] * 4)
    run(plant, 2.0)
    assert plant.twist_world.vx_mps > 1.0
    plant.set_voltages([0.0 if brake else None] * 4, [0.0] * 4)
    energy = plant.kinetic_energy_j()
    rise, t = 0.0, 0.0
    while speed(plant) > 1e-4:
        assert t < 10.0, "the base never came to rest"
        plant.step(DT)
        t += DT
        rise = max(rise, plant.kinetic_energy_j() - energy)
        energy = plant.kinetic_energy_j()
    run(plant, 1.0)
    assert speed(plant) < 1e-4 and all(abs(w) < 0.1 for w in plant.wheel_speeds_radps)
    return t, rise


def test_with_the_bridges_off_the_base_coasts_to_rest_without_creating_energy() -> None:
    t_coast, rise = coast_from_speed(brake=False)
    print(f"\ncoast from 1.4 m/s to rest: {t_coast:.2f} s")
    assert rise <= 0.0
    assert 1.0 < t_coast < 8.0  # rolling resistance and gear friction, not a brake


def test_zero_volts_is_a_short_brake_that_stops_sooner_than_coasting() -> None:
    t_brake, rise = coast_from_speed(brake=True)
    t_coast, _ = coast_from_speed(brake=False)
    print(f"\nbrake (0 V) from 1.4 m/s to rest: {t_brake:.2f} s")
    assert rise <= 0.0
    assert t_brake < 0.5 * t_coast


def test_steering_while_coasting_never_adds_kinetic_energy() -> None:
    plant = SwervePlant(seed=11)
    plant.set_voltages([4.0, 4.0, 4.0, 4.0], [0.0] * 4)
    run(plant, 1.0)
    plant.set_voltages([None] * 4, [4.0, -4.0, 2.0, -6.0])  # modules swing apart, drives coast
    energy = plant.kinetic_energy_j(steering=False)
    for _ in range(200):
        plant.step(DT)
        now = plant.kinetic_energy_j(steering=False)
        assert now <= energy * (1.0 + 1e-12)
        energy = now
    assert state_is_finite(plant)


def test_the_bus_sags_under_load_and_recovers_at_rest() -> None:
    plant = SwervePlant()
    v_oc = plant.params.battery_open_circuit_v
    assert plant.bus_voltage_v == v_oc
    plant.set_voltages([12.0] * 4, [0.0] * 4)
    plant.step(0.002)  # launch: the motors are nearly stalled, the tyres spinning up
    launch = plant.module_readings()
    assert plant.bus_voltage_v < 0.8 * v_oc
    stall_a = plant.params.drive_stall_current_a
    assert all(0.2 * stall_a < r.drive_current_a < stall_a for r in launch)
    assert all(r.drive_voltage_v == pytest.approx(plant.bus_voltage_v) for r in launch)  # clipped
    plant.set_voltages([None] * 4, [None] * 4)
    plant.step(DT)
    assert plant.bus_voltage_v == pytest.approx(v_oc)
    assert all(r.drive_current_a == 0.0 and r.azimuth_current_a == 0.0
               for r in plant.module_readings())


def test_free_spinning_draws_about_the_free_current() -> None:
    plant = SwervePlant()
    plant.reset(module_headings_rad=[0.0, 0.0, 0.0, 0.0])
    plant.set_voltages([12.0] * 4, [0.0] * 4)
    run(plant, 6.0)
    # At top speed the tyres carry no force: the motor sees its own losses plus rolling resistance.
    for r in plant.module_readings():
        assert plant.params.drive_free_current_a < r.drive_current_a < 2.0 * (
            plant.params.drive_free_current_a)


# -- integration, determinism, inputs ----------------------------------------------------------


def test_large_steps_agree_with_small_ones() -> None:
    coarse, fine = SwervePlant(seed=2), SwervePlant(seed=2)
    for plant in (coarse, fine):
        plant.set_voltages([8.0, 7.0, 8.0, 7.5], [1.0, 1.0, 1.0, 1.0])
    for _ in range(50):
        coarse.step(DT)
        for _ in range(20):
            fine.step(DT / 20)
    assert coarse.pose.x_m == pytest.approx(fine.pose.x_m, rel=0.02)
    assert coarse.pose.yaw_rad == pytest.approx(fine.pose.yaw_rad, abs=0.02)
    assert speed(coarse) == pytest.approx(speed(fine), rel=0.02)
    huge = SwervePlant(seed=2)
    huge.reset(module_headings_rad=[0.0, QUARTER, 0.0, -QUARTER])
    huge.set_voltages([12.0] * 4, [12.0, -12.0, 6.0, 0.0])
    for _ in range(10):
        huge.step(0.5)
        assert state_is_finite(huge)


def trajectory(seed: int | None) -> list[tuple[float, ...]]:
    plant = SwervePlant(seed=seed)
    out: list[tuple[float, ...]] = []
    for i in range(60):
        plant.set_voltages([6.0, 5.0 + i % 3, 6.0, 4.0], [1.0, -1.0, 0.5, 0.0])
        plant.step(DT)
        out.append((*plant.pose, plant.bus_voltage_v,
                    *(r.drive_velocity_rpm for r in plant.module_readings())))
    return out


def test_each_seed_is_deterministic_and_seeds_differ() -> None:
    assert trajectory(7) == trajectory(7)
    assert trajectory(7) != trajectory(8)
    assert trajectory(None) == trajectory(None)
    assert trajectory(None) != trajectory(7)


def test_seeded_variation_stays_within_ten_percent_of_nominal() -> None:
    def top(seed: int | None) -> float:
        plant = SwervePlant(seed=seed)
        plant.set_voltages([6.0] * 4, [0.0] * 4)
        run(plant, 3.0)
        return min(r.drive_velocity_rpm for r in plant.module_readings())

    nominal = top(None)
    tops = [top(s) for s in range(6)]
    assert len(set(tops)) == len(tops)
    assert all(0.85 * nominal < t < 1.15 * nominal for t in tops)


def test_bad_inputs_and_parameters_are_rejected_with_the_name() -> None:
    plant = SwervePlant()
    with pytest.raises(SwervePlantError, match="drive_v"):
        plant.set_voltages([1.0, 2.0, 3.0], [0.0] * 4)
    with pytest.raises(SwervePlantError, match="azimuth_v"):
        plant.set_voltages([0.0] * 4, [0.0, math.nan, 0.0, 0.0])
    with pytest.raises(SwervePlantError, match="dt"):
        plant.step(-0.01)
    with pytest.raises(SwervePlantError, match="dt"):
        plant.step(math.inf)
    with pytest.raises(SwervePlantError, match="pose"):
        plant.reset((0.0, math.nan, 0.0))
    with pytest.raises(SwervePlantError, match="mass_kg"):
        SwervePlant(SwervePlantParams(mass_kg=0.0))
    with pytest.raises(SwervePlantError, match="azimuth_encoder_offset_rad"):
        SwervePlant(SwervePlantParams(azimuth_encoder_offset_rad=(0.0, 0.0, 0.0)))  # type: ignore[arg-type]
    with pytest.raises(SwervePlantError, match="drive_free_current_a"):
        SwervePlant(SwervePlantParams(drive_free_current_a=300.0))
    plant.step(0.0)  # a zero step is a no-op
    assert plant.time_s == 0.0


@settings(max_examples=25, deadline=None)
@given(
    drive=st.lists(st.floats(-12.0, 12.0) | st.none(), min_size=4, max_size=4),
    azimuth=st.lists(st.floats(-12.0, 12.0) | st.none(), min_size=4, max_size=4),
    heads=st.lists(st.floats(-7.0, 7.0), min_size=4, max_size=4),
    dt=st.floats(0.0005, 0.02),
    seed=st.integers(0, 2**31),
)
def test_any_voltages_keep_the_state_finite_and_physical(
    drive: list[float | None], azimuth: list[float | None], heads: list[float], dt: float,
    seed: int,
) -> None:
    plant = SwervePlant(seed=seed)
    plant.reset(module_headings_rad=heads)
    plant.set_voltages(drive, azimuth)
    free = plant.params.free_ground_speed_mps
    v_oc = plant.params.battery_open_circuit_v
    for _ in range(40):
        plant.step(dt)
    assert state_is_finite(plant)
    assert speed(plant) < free
    assert 0.0 < plant.bus_voltage_v < 1.5 * v_oc
    for r in plant.module_readings():
        assert isinstance(r, ModuleReading)
        assert abs(r.drive_current_a) < 1.2 * plant.params.drive_stall_current_a
        assert abs(r.azimuth_current_a) < 1.2 * plant.params.azimuth_stall_current_a
        assert abs(r.drive_voltage_v) <= plant.bus_voltage_v + 1e-9


def test_the_worst_case_keeps_the_clock_and_stays_finite_at_every_step_size(
        capsys: pytest.CaptureFixture[str]) -> None:
    """Modules fighting at full voltage, stepped at 1, 2 and 20 ms: the plant's clock exact and
    its state finite. The step's cost is printed for information (~30-60x real time here); speed
    is measured by the benchmarks, never asserted in a test."""
    plant = SwervePlant(seed=1)
    plant.reset(module_headings_rad=[0.0, QUARTER, 0.0, -QUARTER])  # fighting: the worst case
    plant.set_voltages([12.0] * 4, [3.0, -3.0, 3.0, -3.0])
    lines = []
    simulated = 0.0
    for dt in (0.001, 0.002, 0.02):
        samples = []
        for _ in range(200):
            t0 = time.perf_counter()
            plant.step(dt)
            samples.append(time.perf_counter() - t0)
            simulated += dt
        med = statistics.median(samples)
        lines.append(f"step({dt * 1e3:g} ms): median {med * 1e6:.0f} us "
                     f"({dt / med:.0f}x real time)")
        assert plant.time_s == pytest.approx(simulated, rel=1e-12)
        assert state_is_finite(plant)
    with capsys.disabled():
        print("\nswerve plant " + "; ".join(lines))


# -- a base at rest is not recomputed --------------------------------------------------------
def _stepped_through(plant: SwervePlant, seconds: float, dt: float = 0.001) -> None:
    """Every substep run, as step() would without skipping a fixed point (the reference)."""
    for _ in range(round(seconds / dt)):
        n = max(1, math.ceil(dt / plant.params.max_substep_s - 1e-9))
        for _ in range(n):
            plant._substep(dt / n)
        plant._version += 1
        plant._time_s += dt


def test_a_base_at_rest_skips_its_substeps_and_reads_exactly_as_if_stepped() -> None:
    """At rest (as `yor sim` idles before a runtime attaches), after an identical substep the
    plant skips the rest (one substep in 2 s); the readings and the pose stay those of a plant
    stepped through every substep, at rest, through a drive (the voltages change: it moves at
    once), a coast and a brake (after a motion the speeds decay towards zero without reaching
    it exactly: every substep runs again)."""
    fast, ref = SwervePlant(seed=3), SwervePlant(seed=3)
    runs = [0]
    inner = fast._substep

    def counted(h: float) -> None:
        runs[0] += 1
        inner(h)
    fast._substep = counted  # type: ignore[method-assign]
    for p in (fast, ref):
        p.reset((0.2, -0.1, 0.3))
    phases = [([0.0] * 4, [0.0] * 4, 2.0), ([3.0, 3.0, 3.0, 3.0], [0.0] * 4, 0.5),
              ([None] * 4, [None] * 4, 1.5), ([0.0] * 4, [0.0] * 4, 2.0)]
    counts = []
    for drive, az, secs in phases:
        runs[0] = 0
        for p in (fast, ref):
            p.set_voltages(drive, az)
        run(fast, secs, 0.001)
        _stepped_through(ref, secs)
        assert fast.module_readings() == ref.module_readings()
        assert fast.pose == ref.pose
        counts.append(runs[0])
    assert counts[0] == 1, counts  # at rest from the start: one substep, then none
    assert counts[1] >= 0.5 / fast.params.max_substep_s - 1, counts  # moving: every substep


def test_a_changed_parameter_ends_the_skip() -> None:
    p = SwervePlant(seed=0)
    run(p, 0.1, 0.001)
    v0 = p.bus_voltage_v
    p.params = dataclasses.replace(p.params, battery_open_circuit_v=p.params.battery_open_circuit_v
                                   - 2.0)
    run(p, 0.1, 0.001)
    assert p.bus_voltage_v < v0 - 1.0
