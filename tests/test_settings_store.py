"""The settings store: a PARAM_SET or a calibration survives a restart, files are changed one
value at a time on what they hold, and a read-only or corrupt file is reported and left alone."""

from __future__ import annotations

import dataclasses
import datetime as dt
import re
from pathlib import Path

import pytest

from bridge.calibration.model import CalibrationSet
from bridge.calibration.store import KIND_PARAMETERS, CalibrationFileError, load_history
from bridge.config import ConfigError, apply_overrides, load_config
from bridge.parameters import CAL_VERSION
from bridge.records import CalibrationKind
from bridge.settings import DEFAULT_PIPELINE_SETTINGS
from bridge.settings_store import SettingsStore, SettingsWriteError

T0 = dt.datetime(2026, 3, 1, 10, 0, tzinfo=dt.timezone.utc)


class Ticks:
    """A clock that advances one minute per reading (deterministic times in the file)."""

    def __init__(self) -> None:
        self.n = 0

    def __call__(self) -> dt.datetime:
        self.n += 1
        return T0 + dt.timedelta(minutes=self.n)


def same(a: CalibrationSet, b: CalibrationSet) -> bool:
    """Equal sets (the unset reference temperature is NaN, which never equals itself)."""
    return all(
        x == y or (x != x and y != y)
        for x, y in zip(dataclasses.astuple(a), dataclasses.astuple(b), strict=True)
    )


def open_store(folder: Path) -> SettingsStore:
    return SettingsStore.open(
        folder / "config.toml", folder / "calibration.toml", clock=Ticks(), missing_ok=True
    )


def make_files(folder: Path) -> None:
    (folder / "config.toml").write_text("[ekf]\nmag_gate = 20.0\n", encoding="utf-8")


def files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_nothing_on_disk_is_the_defaults_never_calibrated(tmp_path):
    make_files(tmp_path)
    store = open_store(tmp_path)
    assert store.settings().ekf.mag_gate == 20.0
    assert store.history.versions == (0,)
    assert store.problems() == []
    assert store.parameter_table(store.settings()).value(CAL_VERSION) == 0


def test_a_parameter_set_survives_a_restart(tmp_path):
    make_files(tmp_path)
    store = open_store(tmp_path)
    running = store.set_parameter(store.settings(), "R15_CF", 0.05)
    assert running.report2015.cutoff_hz == 0.05
    again = open_store(tmp_path).settings()
    assert again.report2015.cutoff_hz == 0.05 and again.ekf.mag_gate == 20.0


def test_command_line_overrides_are_not_written_to_the_file(tmp_path):
    make_files(tmp_path)
    store = open_store(tmp_path)
    running = apply_overrides(store.settings(), {"estimator": "report2015"})
    running = store.set_parameter(running, "SR_IMU_HZ", 25)
    assert running.estimator == "report2015" and running.endpoint.imu_rate_hz == 25.0
    on_disk = load_config(tmp_path / "config.toml").settings
    assert on_disk.estimator == "ekf" and on_disk.endpoint.imu_rate_hz == 25.0


def test_edits_made_to_the_file_while_running_are_kept(tmp_path):
    make_files(tmp_path)
    store = open_store(tmp_path)
    (tmp_path / "config.toml").write_text("[ekf]\nmag_gate = 30.0\n", encoding="utf-8")
    store.set_parameter(store.settings(), "EKF_ACC_GATE", 12.0)
    ekf = load_config(tmp_path / "config.toml").settings.ekf
    assert (ekf.mag_gate, ekf.accel_gate) == (30.0, 12.0)


def test_calibration_parameters_make_one_new_version(tmp_path):
    store = open_store(tmp_path)
    first = CalibrationSet(gyro_bias_rads=(0.01, 0.0, 0.0))
    store.apply_calibration(first, CalibrationKind.GYRO)
    s = store.set_parameter(store.settings(), "INS_ACCOFFS_X", 0.2)
    s = store.set_parameter(s, "COMPASS_OFS_Y", -150.0)
    assert s.calibration.accel_offset_mps2[0] == 0.2 and s.calibration.mag_offset_ut[1] == 15.0
    h = load_history(tmp_path / "calibration.toml")
    assert h.versions == (0, 1, 2) and h.current.kind == KIND_PARAMETERS
    assert h.calibration.gyro_bias_rads == (0.01, 0.0, 0.0)  # edits start from the set in force
    assert same(h.entry(1).calibration, first)
    assert not (tmp_path / "config.toml").exists()  # calibration terms stay out of the config


def test_calibrations_are_versioned_and_roll_back_through_cal_version(tmp_path):
    store = open_store(tmp_path)
    sets = [CalibrationSet(accel_offset_mps2=(0.1 * i, 0.0, 0.0)) for i in (1, 2, 3)]
    for c in sets:
        store.apply_calibration(c, CalibrationKind.ACCEL)
    assert store.history.current_version == 3
    s = store.set_parameter(store.settings(), CAL_VERSION, 1)
    assert same(s.calibration, sets[0])
    table = store.parameter_table(s)
    assert table.value(CAL_VERSION) == 1 and table.value("INS_ACCOFFS_X") == pytest.approx(0.1)
    reopened = open_store(tmp_path)
    assert reopened.history.current_version == 1
    assert same(reopened.settings().calibration, sets[0])
    assert same(reopened.roll_back(3).calibration, sets[2])
    assert same(reopened.roll_back().calibration, sets[1])
    h = load_history(tmp_path / "calibration.toml")
    assert h.current_version == 2 and h.current.time == T0 + dt.timedelta(minutes=2)
    with pytest.raises(ValueError, match=r"CAL_VERSION must be one of 0\.\.3, got 7"):
        reopened.set_parameter(reopened.settings(), CAL_VERSION, 7)


def test_a_refused_value_changes_nothing(tmp_path):
    make_files(tmp_path)
    store = open_store(tmp_path)
    before = files(tmp_path)
    for name, value in [("R15_CF", float("nan")), ("NOPE", 1.0), ("AHRS_ORIENTATION", 38)]:
        with pytest.raises(ValueError):
            store.set_parameter(store.settings(), name, value)
    assert files(tmp_path) == before


def test_a_corrupt_file_at_start_is_an_error_naming_it(tmp_path):
    (tmp_path / "config.toml").write_text("[ekf]\nmag_gate = 'x'\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=re.escape(f"{tmp_path / 'config.toml'}: [ekf] mag_gate")):
        open_store(tmp_path)
    (tmp_path / "config.toml").unlink()
    (tmp_path / "calibration.toml").write_text("format = 2\n", encoding="utf-8")
    with pytest.raises(CalibrationFileError, match=re.escape(str(tmp_path / "calibration.toml"))):
        open_store(tmp_path)


def test_a_file_corrupted_while_running_is_not_overwritten(tmp_path):
    make_files(tmp_path)
    store = open_store(tmp_path)
    store.apply_calibration(CalibrationSet(), CalibrationKind.GYRO)
    (tmp_path / "config.toml").write_text("[ekf\n", encoding="utf-8")
    (tmp_path / "calibration.toml").write_text("not = toml = at all\n", encoding="utf-8")
    before, history = files(tmp_path), store.history
    with pytest.raises(SettingsWriteError, match=r"not saving R15_CF: .*config.toml: not valid"):
        store.set_parameter(store.settings(), "R15_CF", 0.05)
    with pytest.raises(SettingsWriteError, match=r"not saving INS_GYROFFS_X: .*calibration.toml"):
        store.set_parameter(store.settings(), "INS_GYROFFS_X", 0.01)
    with pytest.raises(SettingsWriteError, match="fix or remove the file"):
        store.apply_calibration(CalibrationSet(), CalibrationKind.ACCEL)
    assert files(tmp_path) == before and store.history is history


def test_a_read_only_file_is_reported_and_left_alone(tmp_path):
    make_files(tmp_path)
    config = tmp_path / "config.toml"
    config.chmod(0o444)
    store = open_store(tmp_path)
    assert store.problems() == [
        f"config file {config}: the file is read-only; changes will not be saved"
    ]
    with pytest.raises(SettingsWriteError, match=f"cannot save R15_TS to {config}: .*read-only"):
        store.set_parameter(store.settings(), "R15_TS", 0.2)
    assert config.read_text(encoding="utf-8") == "[ekf]\nmag_gate = 20.0\n"
    assert store.file_settings.report2015.truncation == 0.1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.toml"]


def test_a_calibration_path_under_a_file_is_an_error_at_start(tmp_path):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("", encoding="utf-8")
    with pytest.raises(CalibrationFileError, match=r"not-a-folder/calibration\.toml: Not a dir"):
        SettingsStore.open(tmp_path / "config.toml", blocker / "calibration.toml", missing_ok=True)


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")
def test_a_failed_write_is_reported_and_changes_nothing(tmp_path):
    """/proc takes no new files, whoever asks (the tests may run as root, who may write
    anywhere else)."""
    path = Path("/proc/imu-bridge-test/calibration.toml")
    store = SettingsStore.open(tmp_path / "config.toml", path, missing_ok=True)
    with pytest.raises(SettingsWriteError, match=f"cannot save the calibration to {path}: "):
        store.apply_calibration(CalibrationSet(), CalibrationKind.GYRO)
    assert store.history.versions == (0,)
    running = store.settings()
    with pytest.raises(SettingsWriteError, match="cannot save INS_GYROFFS_X"):
        store.set_parameter(running, "INS_GYROFFS_X", 0.01)
    assert store.settings() == running


def test_the_config_names_the_calibration_file(tmp_path):
    (tmp_path / "config.toml").write_text('calibration_file = "cal/imu.toml"\n', encoding="utf-8")
    store = SettingsStore.open(tmp_path / "config.toml")
    assert store.calibration_path == tmp_path / "cal" / "imu.toml"
    store.apply_calibration(CalibrationSet(gyro_scale=(1.01, 1.0, 1.0)), "gyro-scale")
    store.set_parameter(store.settings(), "R15_MU", 0.02)  # the config keeps the key
    assert 'calibration_file = "cal/imu.toml"' in (tmp_path / "config.toml").read_text()
    reopened = SettingsStore.open(tmp_path / "config.toml")
    assert reopened.settings().calibration.gyro_scale == (1.01, 1.0, 1.0)
    assert reopened.settings().report2015.mu == 0.02


def test_an_in_memory_store_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    store = SettingsStore.in_memory()
    s = store.set_parameter(DEFAULT_PIPELINE_SETTINGS, "INS_GYROFFS_Z", 0.02)
    s = store.set_parameter(s, "SR_POS_HZ", 5)
    assert s.calibration.gyro_bias_rads[2] == 0.02 and s.endpoint.position_rate_hz == 5.0
    assert store.history.versions == (0, 1) and store.file_settings.endpoint.position_rate_hz == 5
    assert list(tmp_path.iterdir()) == []
    assert dataclasses.replace(store.settings(), calibration=s.calibration) == s


def test_a_config_file_given_by_name_must_exist(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        SettingsStore.open(tmp_path / "typo.toml")
