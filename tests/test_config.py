"""config/robot.toml and yor_host.config: the shipped file loads; bad input names its key."""

import dataclasses
import math
import re
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from yor_host.config import (
    LiftConfig,
    RobotConfig,
    ceilings,
    default_config_path,
    load_config,
    load_config_text,
    schema,
    to_dict,
    with_overrides,
)
from yor_host.config import nav as cfgnav
from yor_host.core import resources
from yor_host.core.errors import ConfigError, ResourceNotFoundError

REPO = Path(__file__).resolve().parent.parent
SHIPPED = REPO / "config" / "robot.toml"
TEXT = SHIPPED.read_text(encoding="utf-8")
BASE = load_config(SHIPPED)
LIFT_KEYS = [f.name for f in dataclasses.fields(LiftConfig)]
NUMERIC_KEYS = [k for k in LIFT_KEYS if k != "port"]
INT_KEYS = [k for k in LIFT_KEYS if k.endswith("_ms")]


def error_for(overrides: dict[str, object]) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        with_overrides(BASE, overrides)
    return info.value


def without_line(key: str) -> str:
    text, n = re.subn(rf"^{key} = .*$\n", "", TEXT, flags=re.MULTILINE)
    assert n == 1
    return text


# -- the shipped file --------------------------------------------------------------------------


def test_shipped_file_loads_with_the_papers_numbers() -> None:
    lift = BASE.lift
    assert lift.port == "/dev/ttyACM0"
    assert (lift.shoulder_height_min_m, lift.shoulder_height_max_m) == (0.60, 1.24)
    assert lift.travel_m == pytest.approx(0.64)
    assert lift.speed_max_mm_s == 35.0
    assert lift.speed_max_mps == pytest.approx(ceilings.LIFT_SPEED_MAX_MPS)
    assert lift.encoder_counts_per_mm == 20.0
    assert lift.encoder_counts_per_m == 20000.0
    assert lift.link_timeout_ms <= 300


def test_shipped_file_sets_every_lift_key_once() -> None:
    for key in LIFT_KEYS:
        assert len(re.findall(rf"^{key} = ", TEXT, flags=re.MULTILINE)) == 1, key


def test_every_key_is_commented() -> None:
    lines = TEXT.splitlines()
    for i, line in enumerate(lines):
        if re.match(r"^\w+ = ", line):
            above = lines[i - 1] if i else ""
            assert above.startswith("#") or re.match(r"^\w+ = ", above), line


def test_si_views_convert_units() -> None:
    lift = BASE.lift
    assert lift.cruise_speed_mps == pytest.approx(lift.cruise_speed_mm_s / 1000)
    assert lift.accel_mps2 == pytest.approx(lift.accel_mm_s2 / 1000)
    assert lift.homing_speed_mps == pytest.approx(lift.homing_speed_mm_s / 1000)
    assert lift.position_tolerance_m == pytest.approx(lift.position_tolerance_mm / 1000)
    assert lift.link_timeout_s == pytest.approx(lift.link_timeout_ms / 1000)
    assert lift.velocity_timeout_s == pytest.approx(lift.velocity_timeout_ms / 1000)
    assert lift.telemetry_period_s == pytest.approx(lift.telemetry_period_ms / 1000)
    assert lift.stall_time_s == pytest.approx(lift.stall_time_ms / 1000)
    assert lift.kp_vel_duty_per_mps == pytest.approx(lift.kp_vel_duty_per_mm_s * 1000)
    assert lift.ki_vel_duty_per_m == pytest.approx(lift.ki_vel_duty_per_mm * 1000)
    assert lift.kff_vel_duty_per_mps == pytest.approx(lift.kff_vel_duty_per_mm_s * 1000)


def test_height_and_travel_convert_both_ways() -> None:
    lift = BASE.lift
    assert lift.height_to_travel_m(0.60) == pytest.approx(0.0)
    assert lift.height_to_travel_m(1.24) == pytest.approx(lift.travel_m)
    assert lift.operating_travel_min_m == pytest.approx(0.02)
    assert lift.operating_travel_max_m == pytest.approx(0.62)
    for h in (0.6, 0.75, 1.0, 1.24):
        assert lift.travel_to_height_m(lift.height_to_travel_m(h)) == pytest.approx(h)


def test_config_is_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        BASE.lift.speed_max_mm_s = 50.0  # type: ignore[misc]


def test_ints_stay_ints_and_floats_become_floats() -> None:
    cfg = load_config_text(TEXT.replace("speed_max_mm_s = 35.0", "speed_max_mm_s = 35"))
    assert isinstance(cfg.lift.speed_max_mm_s, float)
    assert isinstance(cfg.lift.link_timeout_ms, int)


# -- finding the file --------------------------------------------------------------------------


def test_default_path_is_the_shipped_file(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("YOR_CONFIG", raising=False)
    path = default_config_path()
    assert path.parts[-3:] == ("yor_host", "data", "robot.toml")
    assert path.resolve() == SHIPPED.resolve()  # in a checkout, config/robot.toml
    assert load_config().lift == BASE.lift


def test_env_var_names_the_file(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    alt = tmp_path / "alt.toml"
    alt.write_text(TEXT.replace('port = "/dev/ttyACM0"', 'port = "/dev/pts/7"'))
    monkeypatch.setenv("YOR_CONFIG", str(alt))
    assert default_config_path() == alt
    cfg = load_config()
    assert cfg.lift.port == "/dev/pts/7"
    assert cfg.source == str(alt)


def test_env_var_naming_a_missing_file_says_so(monkeypatch: pytest.MonkeyPatch,
                                               tmp_path: Path) -> None:
    monkeypatch.setenv("YOR_CONFIG", str(tmp_path / "absent.toml"))
    with pytest.raises(ResourceNotFoundError, match=r"YOR_CONFIG.*absent\.toml"):
        default_config_path()


def test_robot_config_dir_overrides_the_shipped_file(monkeypatch: pytest.MonkeyPatch,
                                                     tmp_path: Path) -> None:
    monkeypatch.delenv("YOR_CONFIG", raising=False)
    monkeypatch.setenv("YOR_CONFIG_DIR", str(tmp_path))
    assert default_config_path().resolve() == SHIPPED.resolve()  # nothing there yet
    (tmp_path / "robot.toml").write_text(TEXT.replace('port = "/dev/ttyACM0"',
                                                      'port = "/dev/ttyACM9"'))
    assert default_config_path() == tmp_path / "robot.toml"
    assert load_config().lift.port == "/dev/ttyACM9"
    # $YOR_CONFIG still wins over the directory.
    alt = tmp_path / "alt.toml"
    alt.write_text(TEXT)
    monkeypatch.setenv("YOR_CONFIG", str(alt))
    assert default_config_path() == alt


def test_config_dir_defaults_to_xdg(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("YOR_CONFIG_DIR", raising=False)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    assert resources.config_dir() == tmp_path / "yor"
    monkeypatch.delenv("XDG_CONFIG_HOME")
    assert resources.config_dir() == Path.home() / ".config" / "yor"


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read configuration"):
        load_config(tmp_path / "nope.toml")


def test_invalid_toml_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_config_text("[lift\nport = 1", "x.toml")


# -- overrides ---------------------------------------------------------------------------------


def test_with_overrides_changes_one_key_and_leaves_the_original() -> None:
    cfg = with_overrides(BASE, {"lift.kp_pos_per_s": 3.0})
    assert cfg.lift.kp_pos_per_s == 3.0
    assert BASE.lift.kp_pos_per_s != 3.0
    assert dataclasses.replace(cfg.lift, kp_pos_per_s=BASE.lift.kp_pos_per_s) == BASE.lift


def test_to_dict_round_trips() -> None:
    raw = to_dict(BASE)
    assert set(raw) == {"lift", "safety", "base", "arms", "api", "camera", "nav"}
    assert set(raw["nav"]) == {"mapping", "local_map", "planner", "tracker", "fusion",
                               "navigator", "grid", "mapping_process"}
    assert with_overrides(BASE, {}) == BASE
    assert isinstance(BASE, RobotConfig)


def test_override_without_a_key_is_rejected() -> None:
    assert error_for({"lift": 1.0}).key == "lift"


# -- bad input names the key -------------------------------------------------------------------


@pytest.mark.parametrize("key", LIFT_KEYS)
def test_missing_key_is_named(key: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config_text(without_line(key), "robot.toml")
    assert info.value.key == f"lift.{key}"
    assert f"lift.{key} missing" in str(info.value)
    assert str(info.value).startswith("robot.toml: ")


def test_missing_table_is_named() -> None:
    with pytest.raises(ConfigError, match=r"missing table \[lift\]"):
        load_config_text('title = "x"\n')


def test_lift_must_be_a_table() -> None:
    with pytest.raises(ConfigError, match="lift must be a table"):
        load_config_text("lift = 3\n")


@pytest.mark.parametrize(
    ("typo", "suggestion"),
    [
        ("speed_max_mm_ss", "lift.speed_max_mm_s"),
        ("prot", "lift.port"),
        ("kp_pos_per_sec", "lift.kp_pos_per_s"),
    ],
)
def test_unknown_key_suggests_the_closest(typo: str, suggestion: str) -> None:
    err = error_for({f"lift.{typo}": 1.0})
    assert err.key == f"lift.{typo}"
    assert f"unknown key lift.{typo} (did you mean {suggestion}?)" in str(err)


def test_unknown_key_without_a_close_match_has_no_hint() -> None:
    err = error_for({"lift.zzzzzz": 1})
    assert str(err).endswith("unknown key lift.zzzzzz")


def test_unknown_table_is_named() -> None:
    with pytest.raises(ConfigError, match=r"unknown table lfit \(did you mean lift\?\)"):
        load_config_text(TEXT + "\n[lfit]\nx = 1\n")
    assert error_for({"lfit.port": "x"}).key == "lfit.port"


@pytest.mark.parametrize("key", NUMERIC_KEYS)
@pytest.mark.parametrize("value", ["fast", True, [1.0], {"a": 1}])
def test_numbers_of_the_wrong_type_are_named(key: str, value: object) -> None:
    err = error_for({f"lift.{key}": value})
    assert err.key == f"lift.{key}"
    assert "must be a number" in str(err)


@pytest.mark.parametrize("key", INT_KEYS)
def test_millisecond_keys_must_be_integers(key: str) -> None:
    err = error_for({f"lift.{key}": 100.5})
    assert err.key == f"lift.{key}"
    assert "must be an integer" in str(err)


@pytest.mark.parametrize("value", [3, "", "  ", 1.5])
def test_port_must_be_a_non_empty_string(value: object) -> None:
    assert error_for({"lift.port": value}).key == "lift.port"


@given(
    key=st.sampled_from([k for k in NUMERIC_KEYS if k not in INT_KEYS]),
    value=st.sampled_from([math.inf, -math.inf, math.nan]),
)
def test_non_finite_numbers_are_named(key: str, value: float) -> None:
    err = error_for({f"lift.{key}": value})
    assert err.key == f"lift.{key}"
    assert "must be finite" in str(err)


@pytest.mark.parametrize("literal", ["inf", "-inf", "nan", "+inf"])
def test_non_finite_toml_literals_are_named(literal: str) -> None:
    text = TEXT.replace("accel_mm_s2 = 150.0", f"accel_mm_s2 = {literal}")
    with pytest.raises(ConfigError, match=r"lift\.accel_mm_s2 = .* must be finite"):
        load_config_text(text)


POSITIVE_KEYS = [
    k
    for k in NUMERIC_KEYS
    if k
    not in (
        "kp_pos_per_s",
        "kp_vel_duty_per_mm_s",
        "ki_vel_duty_per_mm",
        "kff_vel_duty_per_mm_s",
        "integral_max_duty",
    )
]
# Fractions of full duty: at most 1.
DUTY_KEYS = [
    "kp_vel_duty_per_mm_s",
    "kff_vel_duty_per_mm_s",
    "integral_max_duty",
    "stall_duty_min",
]
GAIN_KEYS = [
    "kp_pos_per_s",
    "kp_vel_duty_per_mm_s",
    "ki_vel_duty_per_mm",
    "kff_vel_duty_per_mm_s",
    "integral_max_duty",
]


@given(key=st.sampled_from(POSITIVE_KEYS), value=st.floats(max_value=0.0, allow_nan=False))
def test_non_positive_values_are_named(key: str, value: float) -> None:
    v: object = math.floor(value) if key in INT_KEYS and math.isfinite(value) else value
    err = error_for({f"lift.{key}": v})
    assert err.key == f"lift.{key}"


@given(key=st.sampled_from(GAIN_KEYS), value=st.floats(max_value=-1e-12, allow_nan=False))
def test_negative_gains_are_named(key: str, value: float) -> None:
    assert error_for({f"lift.{key}": value}).key == f"lift.{key}"


@given(
    key=st.sampled_from(DUTY_KEYS),
    value=st.floats(min_value=1.0, exclude_min=True, allow_nan=False),
)
def test_duty_fractions_above_one_are_named(key: str, value: float) -> None:
    assert error_for({f"lift.{key}": value}).key == f"lift.{key}"


@given(
    key=st.sampled_from(["speed_max_mm_s", "cruise_speed_mm_s"]),
    value=st.floats(min_value=35.0, exclude_min=True, allow_nan=False),
)
def test_speeds_above_the_ceiling_are_named(key: str, value: float) -> None:
    err = error_for({f"lift.{key}": value})
    assert err.key == f"lift.{key}"
    assert "exceeds the ceiling LIFT_SPEED_MAX_MPS" in str(err) or math.isinf(value)


@given(value=st.floats(min_value=20.0, exclude_min=True, allow_nan=False))
def test_homing_speed_above_20_mm_s_is_named(value: float) -> None:
    assert error_for({"lift.homing_speed_mm_s": value}).key == "lift.homing_speed_mm_s"


@given(value=st.integers(min_value=301, max_value=10**6))
def test_link_timeout_above_300_ms_is_named(value: int) -> None:
    err = error_for({"lift.link_timeout_ms": value})
    assert err.key == "lift.link_timeout_ms"
    assert "exceeds the ceiling LIFT_LINK_TIMEOUT_MAX_S" in str(err)


@given(
    key=st.sampled_from(["shoulder_height_min_m", "shoulder_height_max_m"]),
    value=st.one_of(
        st.floats(min_value=1.24, exclude_min=True, max_value=1e6),
        st.floats(min_value=-1e6, max_value=0.60, exclude_max=True),
    ),
)
def test_shoulder_heights_outside_the_papers_range_are_named(key: str, value: float) -> None:
    if abs(value - 1.24) <= 1e-9 or abs(value - 0.60) <= 1e-9:
        return  # inside the comparison slack
    assert error_for({f"lift.{key}": value}).key == f"lift.{key}"


@given(
    speed_max=st.floats(min_value=1.0, max_value=35.0),
    cruise_frac=st.floats(min_value=0.0, max_value=1.0),
    homing_frac=st.floats(min_value=0.0, max_value=1.0),
)
def test_any_speeds_ordered_below_the_ceiling_are_accepted(
    speed_max: float, cruise_frac: float, homing_frac: float
) -> None:
    cruise = min(speed_max, 0.5 + (speed_max - 0.5) * cruise_frac)
    homing = min(cruise, 0.5 + (min(cruise, 20.0) - 0.5) * homing_frac)
    cfg = with_overrides(
        BASE,
        {
            "lift.speed_max_mm_s": speed_max,
            "lift.cruise_speed_mm_s": cruise,
            "lift.homing_speed_mm_s": homing,
        },
    )
    assert cfg.lift.speed_max_mps <= ceilings.LIFT_SPEED_MAX_MPS
    assert cfg.lift.homing_speed_mm_s <= cfg.lift.cruise_speed_mm_s <= cfg.lift.speed_max_mm_s


# -- relations between keys --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("overrides", "key", "text"),
    [
        (
            {"lift.speed_max_mm_s": 20.0},
            "lift.cruise_speed_mm_s",
            "lift.cruise_speed_mm_s = 30.0 exceeds lift.speed_max_mm_s = 20.0",
        ),
        (
            {"lift.cruise_speed_mm_s": 10.0},
            "lift.homing_speed_mm_s",
            "lift.homing_speed_mm_s = 12.0 exceeds lift.cruise_speed_mm_s = 10.0",
        ),
        (
            {"lift.operating_height_min_m": 0.60},
            "lift.operating_height_min_m",
            "must exceed lift.shoulder_height_min_m = 0.6",
        ),
        (
            {"lift.operating_height_max_m": 1.24},
            "lift.operating_height_max_m",
            "must be below lift.shoulder_height_max_m = 1.24",
        ),
        (
            {"lift.operating_height_min_m": 1.0, "lift.operating_height_max_m": 0.9},
            "lift.operating_height_max_m",
            "must exceed lift.operating_height_min_m = 1.0",
        ),
        (
            {"lift.shoulder_height_min_m": 1.0, "lift.shoulder_height_max_m": 0.9},
            "lift.shoulder_height_max_m",
            "must exceed lift.shoulder_height_min_m = 1.0",
        ),
        (
            {"lift.telemetry_period_ms": 250},
            "lift.telemetry_period_ms",
            "lift.telemetry_period_ms = 250 must be below lift.link_timeout_ms = 250",
        ),
        (
            {"lift.telemetry_timeout_s": 0.03},
            "lift.telemetry_timeout_s",
            "must be at least two lift.telemetry_period_ms = 20 periods",
        ),
        (
            {"lift.position_tolerance_mm": 0.01},
            "lift.position_tolerance_mm",
            "below one encoder count",
        ),
    ],
)
def test_relations_between_keys_are_checked(
    overrides: dict[str, object], key: str, text: str
) -> None:
    err = error_for(overrides)
    assert err.key == key
    assert text in str(err)


def test_several_problems_are_reported_together() -> None:
    err = error_for({"lift.accel_mm_s2": -1.0, "lift.port": "", "lift.bogus": 1})
    keys = {k for k, _ in err.problems}
    assert keys == {"lift.accel_mm_s2", "lift.port", "lift.bogus"}


def test_config_error_is_a_value_error() -> None:
    assert issubclass(ConfigError, ValueError)


# -- [nav] -------------------------------------------------------------------------------------

# (section, key, spec) for every key of every [nav] sub-table.
NAV_KEYS = [
    (section, key, spec)
    for section, (_, table) in cfgnav.NAV_SECTIONS.items()
    for key, (_, spec) in table.items()
]
NAV_NUMERIC = [(s, k) for s, k, spec in NAV_KEYS if isinstance(spec, schema.Num)]
NAV_FLOAT = [(s, k) for s, k, spec in NAV_KEYS
             if isinstance(spec, schema.Num) and not spec.integer]


def without_nav_line(section: str, key: str) -> str:
    """The shipped text without `key`'s line in [nav.<section>] (keys repeat across sections)."""
    head = f"[nav.{section}]\n"
    start = TEXT.index(head)
    nxt = TEXT.find("\n[", start + len(head))
    end = len(TEXT) if nxt < 0 else nxt
    body, n = re.subn(rf"^{key} = .*$\n", "", TEXT[start:end], flags=re.MULTILINE)
    assert n == 1
    return TEXT[:start] + body + TEXT[end:]


@pytest.mark.parametrize(("section", "key"), [(s, k) for s, k, _ in NAV_KEYS])
def test_missing_nav_key_is_named(section: str, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config_text(without_nav_line(section, key), "robot.toml")
    assert info.value.key == f"nav.{section}.{key}"
    assert f"nav.{section}.{key} missing" in str(info.value)


def test_missing_nav_table_and_sub_table_are_named() -> None:
    start = TEXT.index("[nav]\n")
    with pytest.raises(ConfigError, match=r"missing table \[nav\]"):
        load_config_text(TEXT[:start])
    fusion = TEXT.index("[nav.fusion]\n")
    with pytest.raises(ConfigError, match=r"missing table \[nav.fusion\]") as info:
        load_config_text(TEXT[:fusion])
    assert info.value.key == "nav.fusion"


def test_unknown_nav_sub_table_and_key_suggest_the_closest() -> None:
    err = error_for({"nav.mapp.voxel_size_m": 0.02})
    assert "unknown table nav.mapp (did you mean nav.mapping?)" in str(err)
    err = error_for({"nav.mapping.voxel_size": 0.02})
    assert err.key == "nav.mapping.voxel_size"
    assert "(did you mean nav.mapping.voxel_size_m?)" in str(err)
    with pytest.raises(ConfigError, match=r"unknown table nav.extra"):
        load_config_text(TEXT + "\n[nav.extra]\nx = 1\n")


@given(key=st.sampled_from(NAV_FLOAT), value=st.sampled_from([math.nan, math.inf, -math.inf]))
def test_non_finite_nav_values_are_named(key: tuple[str, str], value: float) -> None:
    section, name = key
    err = error_for({f"nav.{section}.{name}": value})
    assert err.key == f"nav.{section}.{name}"
    assert "must be finite" in str(err)


@given(key=st.sampled_from(NAV_NUMERIC),
       value=st.floats(max_value=-1e-9, allow_nan=False, allow_infinity=False))
def test_negative_nav_values_are_named(key: tuple[str, str], value: float) -> None:
    section, name = key
    spec = dict(cfgnav.NAV_SECTIONS[section][1])[name][1]
    assert isinstance(spec, schema.Num)
    v: object = math.floor(value) if spec.integer else value
    err = error_for({f"nav.{section}.{name}": v})
    assert err.key == f"nav.{section}.{name}"
    assert "must be >" in str(err)


@pytest.mark.parametrize(("section", "key"), NAV_NUMERIC)
def test_nav_numbers_of_the_wrong_type_are_named(section: str, key: str) -> None:
    err = error_for({f"nav.{section}.{key}": "fast"})
    assert err.key == f"nav.{section}.{key}"
    assert "must be a number" in str(err)


def test_nav_bool_and_integer_keys_are_typed() -> None:
    err = error_for({"nav.planner.allow_diagonal": 1})
    assert err.key == "nav.planner.allow_diagonal"
    assert "must be true or false" in str(err)
    err = error_for({"nav.mapping.outlier_min_neighbors": 3.0})
    assert err.key == "nav.mapping.outlier_min_neighbors"
    assert "must be an integer" in str(err)
    cfg = with_overrides(BASE, {"nav.planner.allow_diagonal": True})
    assert cfg.nav.planner.allow_diagonal is True
    assert isinstance(BASE.nav.mapping.outlier_min_neighbors, int)
    assert isinstance(BASE.nav.mapping.voxel_size, float)


@pytest.mark.parametrize(
    ("overrides", "key", "text"),
    [
        ({"base.nav_v_max_mps": 0.3}, "nav.tracker.v_max_mps",
         "nav.tracker.v_max_mps = 0.35 exceeds base.nav_v_max_mps = 0.3"),
        ({"base.nav_yaw_rate_max_radps": 0.8}, "nav.tracker.omega_max_radps",
         "nav.tracker.omega_max_radps = 1.0 exceeds base.nav_yaw_rate_max_radps = 0.8"),
        ({"nav.tracker.v_max_mps": 0.5}, "nav.tracker.v_max_mps",
         "exceeds the ceiling NAV_TRANSLATION_MAX_MPS"),
        ({"nav.planner.resolution_m": 0.1}, "nav.planner.resolution_m",
         "nav.planner.resolution_m = 0.1 must equal nav.mapping.grid_cell_size_m = 0.05"),
        ({"nav.mapping.grid_cell_size_m": 0.1}, "nav.planner.resolution_m",
         "must equal nav.mapping.grid_cell_size_m = 0.1"),
        ({"nav.tracker.lookahead_min_m": 0.5}, "nav.tracker.lookahead_min_m",
         "nav.tracker.lookahead_min_m = 0.5 must not exceed nav.tracker.lookahead_max_m = 0.4"),
        ({"nav.mapping.cost_decay_radius_m": 0.2}, "nav.mapping.cost_decay_radius_m",
         "must be at least nav.mapping.inflation_radius_m = 0.3"),
        ({"nav.mapping.grid_max_height_m": 0.2}, "nav.mapping.grid_max_height_m",
         "must exceed nav.mapping.grid_floor_band_m = 0.25"),
        ({"nav.mapping.voxel_size_m": 0.1}, "nav.mapping.voxel_size_m",
         "must not exceed nav.mapping.grid_cell_size_m = 0.05"),
        ({"nav.local_map.voxel_size_m": 0.1}, "nav.local_map.voxel_size_m",
         "must not exceed nav.mapping.grid_cell_size_m = 0.05"),
        ({"nav.planner.waypoint_spacing_m": 0.02}, "nav.planner.waypoint_spacing_m",
         "must be at least nav.planner.resolution_m = 0.05"),
        ({"nav.tracker.rate_hz": 200.0}, "nav.tracker.rate_hz",
         "exceeds the base's control rate (1 / base.control_period_s = 100 Hz)"),
        ({"nav.tracker.rate_hz": 5.0}, "nav.tracker.rate_hz",
         "must fit in safety.navigation_timeout_s = 0.25"),
        ({"nav.planner.lethal_cost": 1.5}, "nav.planner.lethal_cost",
         "exceeds the cost map's LETHAL_COST = 1.0"),
        ({"nav.local_map.blend_weight": 0.0}, "nav.local_map.blend_weight", "must be > 0"),
        ({"nav.tracker.ema_alpha": 1.0}, "nav.tracker.ema_alpha", "must be < 1"),
        ({"nav.mapping.cost_decay_peak": 1.0}, "nav.mapping.cost_decay_peak", "must be < 1"),
        ({"nav.fusion.history_s": 0.0}, "nav.fusion.history_s", "must be > 0"),
        ({"nav.fusion.odom_sigma_floor_xy_m": 0.0}, "nav.fusion.odom_sigma_floor_xy_m",
         "must be > 0"),
    ],
)
def test_nav_relations_and_limits_are_checked(
    overrides: dict[str, object], key: str, text: str
) -> None:
    err = error_for(overrides)
    assert err.key == key
    assert text in str(err)


@given(v=st.floats(min_value=1e-3, max_value=0.35), w=st.floats(min_value=1e-3, max_value=1.0))
def test_tracker_caps_at_or_below_the_base_caps_are_accepted(v: float, w: float) -> None:
    cfg = with_overrides(BASE, {"nav.tracker.v_max_mps": v, "nav.tracker.omega_max_radps": w})
    assert cfg.nav.tracker.v_max_mps == v <= cfg.base.nav_v_max_mps
    assert cfg.nav.tracker.omega_max_radps == w <= cfg.base.nav_yaw_rate_max_radps


def test_nav_override_changes_one_parameter() -> None:
    cfg = with_overrides(BASE, {"nav.mapping.inflation_radius_m": 0.35})
    assert cfg.nav.mapping.inflation_radius == 0.35
    assert dataclasses.replace(cfg.nav.mapping, inflation_radius=0.3) == BASE.nav.mapping
    assert cfg.nav.tracker == BASE.nav.tracker
    assert error_for({"nav.mapping": 1.0}).key == "nav.mapping"
