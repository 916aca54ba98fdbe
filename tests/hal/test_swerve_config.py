"""The swerve base's controller configuration: base.toml, its parameters and its bus load."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import pytest

from yor_host.core.errors import ConfigError
from yor_host.hal import spark_frames as sf
from yor_host.hal import swerve_config as sc

BASE_TOML = Path(__file__).resolve().parents[2] / "firmware" / "swerve_can" / "base.toml"
TEXT = BASE_TOML.read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def cfg() -> sc.SwerveConfig:
    return sc.load_swerve_config()


def f32(value: float) -> int:
    return int.from_bytes(struct.pack("<f", value), "little")


def test_shipped_file_is_the_default(cfg: sc.SwerveConfig) -> None:
    assert Path(cfg.source) == BASE_TOML
    assert cfg.firmware_major_min == 25


def test_can_ids_of_the_public_yor_host(cfg: sc.SwerveConfig) -> None:
    ids = {m.name: (m.drive_id, m.azimuth_id) for m in cfg.modules}
    assert ids == {"FL": (1, 5), "FR": (4, 8), "RR": (3, 7), "RL": (2, 6)}
    assert sorted(cfg.device_ids) == list(range(1, 9))
    assert cfg.controllers()[0] == ("FL", sc.Role.DRIVE, 1)
    assert cfg.controllers()[1] == ("FL", sc.Role.AZIMUTH, 5)


def test_controller_types(cfg: sc.SwerveConfig) -> None:
    assert (cfg.drive.controller, cfg.drive.motor) == ("SPARK_FLEX", "NEO_VORTEX")
    assert (cfg.azimuth.controller, cfg.azimuth.motor) == ("SPARK_MAX", "NEO_550")
    assert cfg.drive.idle_mode == cfg.azimuth.idle_mode == "BRAKE"
    assert cfg.azimuth.absolute_encoder_inverted is True
    assert cfg.azimuth.absolute_encoder_zero == "host"


def test_conversion_factors_from_wheel_and_pinion(cfg: sc.SwerveConfig) -> None:
    g = cfg.geometry
    assert g.drive_reduction == pytest.approx(45 * 22 / (14 * 15)) == pytest.approx(4.7142857)
    assert g.drive_position_factor_m_per_rev == pytest.approx(math.pi * 0.0762 / 4.7142857)
    assert g.drive_position_factor_m_per_rev == pytest.approx(0.050780, abs=1e-6)
    assert g.drive_velocity_factor_mps_per_rpm == pytest.approx(0.050780 / 60, rel=1e-5)


def test_drive_feedforward_is_one_over_free_wheel_speed(cfg: sc.SwerveConfig) -> None:
    free_mps = cfg.drive.motor_free_speed_rpm * cfg.geometry.drive_velocity_factor_mps_per_rpm
    assert cfg.drive.kff == pytest.approx(1.0 / free_mps, rel=1e-3)


def test_drive_parameters(cfg: sc.SwerveConfig) -> None:
    p = sc.expected_parameters("drive")
    assert p == cfg.expected_parameters(sc.Role.DRIVE)
    assert p[sf.parameter("Motor Type").id] == sf.enum_value("MotorType", "BRUSHLESS")
    assert p[6] == sf.enum_value("IdleMode", "BRAKE") == 1
    assert p[45] == 0
    assert p[59] == p[60] == 50
    assert p[9] == sf.enum_value("Sensor", "MAIN_ENCODER")
    assert p[112] == f32(cfg.geometry.drive_position_factor_m_per_rev)
    assert p[113] == f32(cfg.geometry.drive_velocity_factor_mps_per_rpm)
    assert p[13] == f32(0.04) and p[16] == f32(cfg.drive.kff)
    assert p[158] == 20 and p[159] == 100 and p[160] == 10  # status 0, 1, 2 periods (ms)
    assert [p[186 + n] for n in range(8)] == [1, 1, 1, 0, 0, 0, 0, 0]
    assert 163 not in p and 149 not in p


def test_azimuth_parameters(cfg: sc.SwerveConfig) -> None:
    p = cfg.expected_parameters("azimuth")
    assert p[59] == p[60] == 20
    assert p[9] == sf.enum_value("Sensor", "DUTY_CYCLE") == 4
    assert p[139] == f32(2 * math.pi) and p[140] == f32(2 * math.pi / 60)
    assert p[141] == 1  # absolute encoder inverted
    assert p[149] == 1 and p[150] == f32(0.0) and p[151] == f32(2 * math.pi)
    assert p[154] == f32(0.0)  # the zero lives on the host
    assert p[163] == 10  # status 5 period
    assert [p[186 + n] for n in range(8)] == [1, 1, 0, 0, 0, 1, 0, 0]
    assert 112 not in p


def test_module_parameters_include_its_can_id(cfg: sc.SwerveConfig) -> None:
    assert cfg.expected_parameters("azimuth", "FR")[0] == 8
    assert cfg.expected_parameters("drive", "RL")[0] == 2


def test_every_setting_is_a_writable_parameter_and_round_trips(cfg: sc.SwerveConfig) -> None:
    for role in sc.Role:
        settings = cfg.parameter_settings(role)
        assert len({s.param_id for s in settings}) == len(settings)
        for s in settings:
            p = sf.parameter(s.param_id)
            assert p.writable and p.name == s.name
            back = sf.unpack_parameter_value(s.param_id, s.raw)
            if p.type is sf.ParamType.FLOAT32:
                assert back == pytest.approx(float(s.value), rel=1e-6, abs=1e-30)
            else:
                assert back == s.value
            assert s.key


def test_status_enable_masks(cfg: sc.SwerveConfig) -> None:
    assert cfg.status_enable("drive") == (0xFF, 0b0000_0111)
    assert cfg.status_enable("azimuth") == (0xFF, 0b0010_0011)
    mask, enabled = cfg.status_enable("azimuth")
    data = sf.encode("SET_STATUSES_ENABLED", 5, MASK=mask, ENABLED_BITFIELD=enabled)
    assert data == bytes([0xFF, 0, 0x23, 0])


def test_shipped_bus_load_is_within_budget_and_as_stated(cfg: sc.SwerveConfig) -> None:
    load = cfg.bus_load()
    assert load.bitrate_bps == 1_000_000
    assert load.fraction <= 0.5
    assert load.fraction == pytest.approx(cfg.bus.bus_load_stated, abs=5e-4)
    assert load.fraction == pytest.approx(0.351, abs=5e-4)
    assert load.frames_per_s == pytest.approx(9 * 100 + 8 * 160 + 8 * 2)
    by = load.by_label()
    assert by["setpoints"] == 8 * 100 * 160 and by["heartbeat"] == 100 * 160


def test_schedule_heartbeat_id_and_never_the_roborio_one(cfg: sc.SwerveConfig) -> None:
    ids = [f.arb_id for f in cfg.bus_schedule()]
    assert ids.count(0x02052C80) == 1
    assert sf.ROBORIO_HEARTBEAT_ID not in ids
    assert all(f.extended for f in cfg.bus_schedule())
    assert cfg.heartbeat_bitfield() == sum(1 << n for n in range(1, 9))


# -- validation: errors name the key ------------------------------------------------------------


def _load(text: str) -> sc.SwerveConfig:
    return sc.load_swerve_config_text(text, "test.toml")


def _error(text: str) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        _load(text)
    return info.value


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("[modules.FR]\ndrive_id = 4", "[modules.FR]\ndrive_id = 1", "modules.FR.drive_id"),
        ("azimuth_id = 6", "azimuth_id = 63", "modules.RL.azimuth_id"),
        ('idle_mode = "BRAKE"\ninverted = false\n# 20 A',
         'idle_mode = "BRAKED"\ninverted = false\n# 20 A', "azimuth.idle_mode"),
        ("STATUS_5 = 10 }", "STATUS_6 = 10 }", "azimuth.status_periods_ms.STATUS_5"),
        ("STATUS_2 = 10 }", "STATUS_2 = 0 }", "drive.status_periods_ms.STATUS_2"),
        ("smart_current_stall_limit_a = 20", "smart_current_stall_limit_a = 60",
         "azimuth.smart_current_stall_limit_a"),
        ("pid_wrap_max_rad = 6.283185307179586", "pid_wrap_max_rad = 3.14159",
         "azimuth.pid_wrap_max_rad"),
        ("control_rate_hz = 100", "control_rate_hz = 250", "bus.bus_load_max"),
        ("bus_load_stated = 0.351", "bus_load_stated = 0.30", "bus.bus_load_stated"),
        ("drive_pinion_teeth = 14", "drive_pinion_teeth = 14.0", "geometry.drive_pinion_teeth"),
        ("kp = 0.04", "kp = nan", "drive.kp"),
        ("kp = 0.04", "kp_rad = 0.04", "drive.kp_rad"),
        ('absolute_encoder_zero = "host"', 'absolute_encoder_zero = "controller"',
         "azimuth.absolute_encoder_zero"),
        ("[modules.RL]", "[modules.XX]", "modules.XX"),
        ("major_min = 25", "major_min = 24", "firmware.major_min"),
    ],
)
def test_bad_values_are_named_by_key(old: str, new: str, key: str) -> None:
    assert old in TEXT
    err = _error(TEXT.replace(old, new, 1))
    assert key in [k for k, _ in err.problems], err.problems
    assert "test.toml" in str(err)


def test_missing_table_and_bad_toml() -> None:
    start = TEXT.index("[modules.RL]")
    err = _error(TEXT[:start])
    assert "modules.RL" in err.key
    assert _error("schema = [").key == ""


def test_control_rate_250_would_exceed_the_budget() -> None:
    err = _error(TEXT.replace("control_rate_hz = 100", "control_rate_hz = 250"))
    assert "exceeds bus.bus_load_max" in str(err)
