"""The config file: defaults, the round trip of every setting, the errors a person sees, the
command-line overrides and where the files live."""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
import re
import sys
import typing
from pathlib import Path

import platformdirs
import pytest

from bridge.config import (
    Config,
    ConfigError,
    apply_overrides,
    default_calibration_path,
    default_config_path,
    dumps_config,
    load_config,
    loads_config,
    save_config,
    sections,
)
from bridge.parameters import apply_parameter, parameter_specs
from bridge.settings import DEFAULT_PIPELINE_SETTINGS, PipelineSettings
from bridge.toml_file import format_value, parse, write_atomically

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

DEFAULT = DEFAULT_PIPELINE_SETTINGS


def non_default() -> PipelineSettings:
    """Settings that differ from the defaults in every table, most through the parameters."""
    s = DEFAULT
    for spec in parameter_specs():
        if spec.name.startswith(("EKF_", "R15_", "SR_", "AHRS_E", "AHRS_O", "COMPASS_DEC")):
            if spec.values:
                value = float(next(v for v in spec.values if v != spec.default))
            else:
                value = spec.minimum + 0.29 * (spec.maximum - spec.minimum)
            s = apply_parameter(s, spec.name, value)
    return dataclasses.replace(
        s,
        fmt="text",
        link_timeout_s=1.25,
        units=dataclasses.replace(s.units, text_gyro_range_dps=500, text_asa=(100, 128, 170)),
        timebase=dataclasses.replace(s.timebase, max_gap_s=0.75, text_smoothing=0.05),
        endpoint=dataclasses.replace(
            s.endpoint, outputs=("udpin:0.0.0.0:14550", "tcp:10.0.0.2:5760"), system_id=42
        ),
    )


def test_an_empty_file_is_the_defaults():
    assert loads_config("").settings == DEFAULT
    assert dumps_config(DEFAULT).count("[") == 0  # no tables: nothing differs


def test_every_setting_round_trips():
    settings = non_default()
    text = dumps_config(settings, "cal.toml")
    config = loads_config(text, "x.toml")
    assert config.settings == settings
    assert config.calibration_file == "cal.toml"
    assert re.findall(r"^\[(\w+)\]$", text, re.M) == list(sections())


def test_only_what_differs_is_written():
    s = dataclasses.replace(DEFAULT, ekf=dataclasses.replace(DEFAULT.ekf, mag_gate=20.0))
    text = dumps_config(s)
    assert [line for line in text.splitlines() if line and not line.startswith("#")] == [
        "[ekf]",
        "mag_gate = 20.0",
    ]


def test_each_field_of_each_table_is_accepted_at_its_default():
    """Writing any setting explicitly, at its default value, is valid and changes nothing."""
    for section, (attr, cls) in sections().items():
        holder = DEFAULT if attr is None else getattr(DEFAULT, attr)
        nested = {a for a, _ in sections().values() if a} | {"calibration"}
        for f in dataclasses.fields(cls):
            if attr is None and f.name in nested:
                continue
            line = f"[{section}]\n{f.name} = {format_value(getattr(holder, f.name))}\n"
            assert loads_config(line).settings == DEFAULT, line


def test_values_are_read_back_exactly():
    for value in [0.1, 1e-300, 2.5e-5, -0.0, 1e16, 123456789.123, math.pi]:
        assert tomllib.loads(f"x = {format_value(value)}")["x"] == value
    for text in ['a "quoted" \\ path', "tab\there", "line\nbreak", "ünïcödé 🧭", "\x01", "del\x7f"]:
        assert tomllib.loads(f"x = {format_value(text)}")["x"] == text
    when = dt.datetime(2026, 3, 1, 10, 0, 5, tzinfo=dt.timezone.utc)
    assert parse(f"t = {format_value(when)}")["t"] == when
    assert parse(f"x = {format_value((1, 2.5, True, 'a'))}")["x"] == [1, 2.5, True, "a"]


def test_a_failed_replacement_leaves_no_temporary_file(tmp_path):
    target = tmp_path / "config.toml"
    target.mkdir()  # a folder where the file should go: the rename fails
    with pytest.raises(OSError):
        write_atomically(target, "x = 1\n")
    assert [p.name for p in tmp_path.iterdir()] == ["config.toml"] and target.is_dir()
    target.rmdir()
    target.write_text("old\n", encoding="utf-8")
    target.chmod(0o640)
    write_atomically(target, "new\n")
    assert target.read_text(encoding="utf-8") == "new\n"
    assert target.stat().st_mode & 0o777 == 0o640  # the file keeps its permissions


# --- errors ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[ekf\n", "my.toml: not valid TOML"),
        ("bogus = 1", "my.toml: unknown table or key 'bogus'"),
        ("[calibration]\nx = 1", "calibration values live in the calibration file"),
        ("calibration_file = 3", "calibration_file must be a file path"),
        ("ekf = 3", "my.toml: ekf must be a table ([ekf])"),
        ("[ekf]\naccel_gat = 1.0", "[ekf] unknown key 'accel_gat'; did you mean accel_gate"),
        ("[ekf]\naccel_lag_model = 1", "[ekf] accel_lag_model: must be true or false, got 1"),
        ("[ekf]\nmag_gate = true", "[ekf] mag_gate: must be a number, got True"),
        ("[ekf]\nmag_gate = nan", "[ekf] mag_gate: must be a finite number, got nan"),
        ("[ekf]\nmag_gate = inf", "[ekf] mag_gate: must be a finite number, got inf"),
        ("[ekf]\nmag_gate = -1", "[ekf] mag_gate: must be in 0.1..1000, got -1"),
        ("[ekf]\nmag_gate = '16'", "[ekf] mag_gate: must be a number, got '16'"),
        ("[report2015]\ncutoff_hz = 0", "[report2015] cutoff_hz: must be in 0.001..50 Hz"),
        ("[report2015]\nyaw_reference = 'south'", "yaw_reference: must be one of north, initial"),
        ("[pipeline]\nestimator = 'vqf'", "[pipeline] estimator: must be one of ekf, report2015"),
        ("[pipeline]\nfmt = 'hex'", "[pipeline] fmt: must be one of auto, text, binary"),
        ("[pipeline]\nekf = 1", "[pipeline] unknown key 'ekf'"),
        ("[units]\nboard_orientation = 'SIDEWAYS'", "board_orientation: must be one of NONE"),
        ("[units]\nboard_orientation = 38", "board_orientation: must be one of NONE"),
        ("[units]\ntext_gyro_range_dps = 300", "must be one of 250, 500, 1000, 2000, got 300"),
        ("[units]\ntext_gyro_range_dps = 250.0", "text_gyro_range_dps: must be a whole number"),
        ("[units]\ntext_asa = [128, 128]", "text_asa: must be a list of 3 values"),
        ("[units]\ntext_asa = [128, 128, 256]", "text_asa: must be in 0..255, got 256"),
        ("[endpoint]\noutputs = 'udpout:x:1'", "[endpoint] outputs: must be a list"),
        ("[endpoint]\noutputs = [1]", "[endpoint] outputs: must be a string, got 1"),
        ("[endpoint]\nsystem_id = 0", "[endpoint] system_id: must be in 1..255, got 0"),
        ("[endpoint]\nheartbeat_rate_hz = 0", "heartbeat_rate_hz: must be in 0.2..10 Hz"),
        ("[timebase]\nmax_dt_s = 0", "[timebase] max_dt_s: must be in 0.0001..10 s"),
    ],
)
def test_bad_files_name_the_file_table_and_key(text, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        loads_config(text, "my.toml")


def test_names_and_numbers_for_enumerations():
    s = loads_config("[units]\nboard_orientation = 'roll_180'\n[pipeline]\nestimator = 1").settings
    assert s.units.board_orientation == "ROLL_180" and s.estimator == "report2015"
    assert loads_config("[units]\nboard_orientation = 8").settings.units.board_orientation == (
        "ROLL_180"
    )


# --- files and where they are ----------------------------------------------------------------


def test_default_locations_are_platformdirs():
    folder = Path(platformdirs.user_config_dir("imu-bridge"))
    assert default_config_path() == folder / "config.toml"
    assert default_calibration_path() == folder / "calibration.toml"


def test_the_calibration_path_is_relative_to_the_config_file(tmp_path):
    path = tmp_path / "robot" / "config.toml"
    assert Config(calibration_file="cal/x.toml", path=path).calibration_path == (
        tmp_path / "robot" / "cal" / "x.toml"
    )
    assert Config(calibration_file="/abs/x.toml", path=path).calibration_path == Path("/abs/x.toml")
    assert Config(calibration_file="~/x.toml").calibration_path == Path.home() / "x.toml"
    assert Config(path=path).calibration_path == default_calibration_path()


def test_load_and_save(tmp_path):
    path = tmp_path / "new" / "config.toml"
    with pytest.raises(ConfigError, match=f"config file {re.escape(str(path))} not found"):
        load_config(path)
    assert load_config(path, missing_ok=True).settings == DEFAULT
    settings = non_default()
    save_config(settings, path, "cal.toml")
    config = load_config(path)
    assert config.settings == settings and config.path == path
    assert config.calibration_path == tmp_path / "new" / "cal.toml"
    assert [p.name for p in path.parent.iterdir()] == ["config.toml"]
    with pytest.raises(ConfigError, match=f"cannot read config file {re.escape(str(tmp_path))}"):
        load_config(tmp_path)  # a folder


def test_a_missing_default_file_means_the_defaults(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    assert default_config_path() == tmp_path / "imu-bridge" / "config.toml"
    config = load_config()
    assert config.settings == DEFAULT and config.path == default_config_path()


# --- command-line overrides ------------------------------------------------------------------


def test_only_the_flags_given_override_the_file():
    from_file = loads_config(
        "[pipeline]\nestimator = 'report2015'\n[ekf]\nmag_gate = 20.0"
    ).settings
    s = apply_overrides(
        from_file,
        {
            "estimator": None,  # not given: the file's value stands
            "units.board_orientation": "10",
            "ekf.declination_rad": 0.05,
            "report2015.declination_rad": 0.05,
            "endpoint.outputs": ["udpin:0.0.0.0:14550"],
            "endpoint.system_id": None,
        },
    )
    assert s.estimator == "report2015" and s.ekf.mag_gate == 20.0
    assert s.units.board_orientation == "ROLL_180_YAW_90"
    assert s.ekf.declination_rad == s.report2015.declination_rad == 0.05
    assert s.endpoint.outputs == ("udpin:0.0.0.0:14550",) and s.endpoint.system_id == 1


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"ekf.mag_gat": 1.0}, "command line: unknown setting 'ekf.mag_gat'; did you mean"),
        ({"nope.x": 1}, "command line: unknown setting 'nope.x': no table 'nope'"),
        ({"estimator": "vqf"}, "command line: estimator: must be one of ekf, report2015"),
        ({"endpoint.system_id": 300}, "command line: endpoint.system_id: must be in 1..255"),
        ({"ekf.accel_lag_model": 0}, "ekf.accel_lag_model: must be true or false, got 0"),
        ({"report2015.cutoff_hz": math.nan}, "must be a finite number"),
    ],
)
def test_bad_overrides_are_explained(overrides, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        apply_overrides(DEFAULT, overrides)


def test_sections_cover_the_settings_tree():
    hints = typing.get_type_hints(PipelineSettings)
    nested = {
        f.name
        for f in dataclasses.fields(PipelineSettings)
        if dataclasses.is_dataclass(hints[f.name])
    }
    assert set(sections()) == {"pipeline"} | (nested - {"calibration"})
