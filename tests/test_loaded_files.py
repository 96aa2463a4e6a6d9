"""The config and calibration files as a user may leave them: hand-edited, cut short, huge, not
UTF-8, a FIFO. Each is refused at once with an error that names the file (and the key, or the
byte offset), quotes at most a short excerpt of a bad value, and is never overwritten."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
import time
import tracemalloc
from pathlib import Path

import pytest
from bridge_harness import REPO, raised_within

from bridge.calibration.model import IDENTITY_CALIBRATION, CalibrationSet
from bridge.calibration.store import CalibrationFileError, CalibrationHistory, load_history, save
from bridge.config import Config, ConfigError, load_config
from bridge.regular_files import EXCERPT_CHARS, TEXT_FILE_MAX_BYTES
from bridge.settings import DEFAULT_PIPELINE_SETTINGS
from bridge.settings_store import SettingsStore, SettingsWriteError

ENTRY = 'format = 2\n[calibration]\nversion = 1\nkind = "accel"\n'

LOADERS = {
    "calibration": (lambda p: load_history(p), CalibrationFileError, "calibration file"),
    "config": (lambda p: load_config(p), ConfigError, "config file"),
}


@pytest.fixture(params=sorted(LOADERS))
def loader(request):
    return LOADERS[request.param]


def test_a_file_that_is_not_utf8_names_the_file_and_the_offset(tmp_path: Path, loader) -> None:
    load, error, what = loader
    path = tmp_path / "f.toml"
    path.write_bytes(b"# ok\n\xff\xfe nonsense\n")
    with pytest.raises(error) as info:
        load(path)
    message = str(info.value)
    assert f"cannot read {what} {path}: not UTF-8 text" in message
    assert "byte 0xff at offset 5" in message
    assert "Traceback" not in message


def test_a_huge_file_is_refused_before_it_is_read(tmp_path: Path, loader) -> None:
    load, error, what = loader
    path = tmp_path / "huge.toml"
    with path.open("wb") as fh:
        fh.write(b'x = "')
        fh.truncate(50_000_000)  # 50 MB (sparse: costs no disk)
    tracemalloc.start()
    try:
        started = time.perf_counter()
        with pytest.raises(error, match="too large") as info:
            load(path)
        took_s = time.perf_counter() - started
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert f"{what} {path}" in str(info.value) and str(TEXT_FILE_MAX_BYTES) in str(info.value)
    assert peak < 5_000_000  # not a byte of it was read
    assert took_s < 5.0  # generous on a busy machine; it takes microseconds


def test_a_huge_value_in_a_small_file_is_quoted_short(tmp_path: Path, loader) -> None:
    load, error, _ = loader
    path = tmp_path / "long.toml"
    long_value = "A" * 500_000
    if load is LOADERS["config"][0]:
        path.write_text(f'[pipeline]\nestimator = "{long_value}"\n', encoding="utf-8")
    else:
        path.write_text(ENTRY + f'accel_scale = "{long_value}"\n', encoding="utf-8")
    with pytest.raises(error) as info:
        load(path)
    message = str(info.value)
    assert str(path) in message
    assert "A" * (EXCERPT_CHARS + 1) not in message and len(message) < 400


def test_a_fifo_is_refused_not_waited_on(tmp_path: Path, loader) -> None:
    load, error, what = loader
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    exc = raised_within(10.0, lambda: load(fifo))
    assert exc is not None, "the loader did not refuse the file"
    assert isinstance(exc, error)
    assert f"cannot read {what} {fifo}: it is a FIFO (named pipe)" in str(exc)


def test_a_folder_is_refused(tmp_path: Path, loader) -> None:
    load, error, _ = loader
    with pytest.raises(error, match="it is a directory"):
        load(tmp_path)


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("gyro_bias_rads = [nan, 0.0, 0.0]", "gyro_bias_rads[0] must be a finite number"),
        ("accel_scale = [1.0, inf, 1.0]", "accel_scale[1] must be a finite number, got inf"),
        ("mag_offset_ut = [1e308, 0.0, 0.0]", "mag_offset_ut[0] must be in -4912..4912 uT"),
        ("accel_scale = [1.0, 1.0, 7.0]", "accel_scale[2] must be in 0.5..2, got 7"),
        ("gyro_scale = [true, 1.0, 1.0]", "gyro_scale[0] must be a number, got bool"),
        ("reference_temperature_c = -400.0", "reference_temperature_c must be in -273.15..150"),
        ("reference_temperature_c = false", "reference_temperature_c must be a number, got bool"),
        ("mag_diag = [1.0, 1.0, 0.0]", "mag_diag[2] must be in 0.2..5"),
        ("level_trim_rad = [2.0, 0.0]", "level_trim_rad[0] must be in"),
    ],
)
def test_a_hand_edited_calibration_names_the_file_and_the_key(
    tmp_path: Path, line: str, message: str
) -> None:
    path = tmp_path / "calibration.toml"
    path.write_text(ENTRY + line + "\n", encoding="utf-8")
    with pytest.raises(CalibrationFileError) as info:
        load_history(path)
    assert str(info.value).startswith(f"{path}: [calibration] ")
    assert message in str(info.value)


@pytest.mark.parametrize("kind", ["k" * 41, "line\\nbreak", ""])
def test_what_made_a_set_is_a_short_printable_name(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "calibration.toml"
    path.write_text(f'format = 2\n[calibration]\nversion = 1\nkind = "{kind}"\n', "utf-8")
    with pytest.raises(CalibrationFileError, match="kind must be a name of at most 40"):
        load_history(path)


def test_a_bad_value_in_the_history_is_refused_too(tmp_path: Path) -> None:
    path = tmp_path / "calibration.toml"
    path.write_text(
        ENTRY + "[[history]]\nversion = 0\nkind = 'none'\ngyro_scale = [1.0, -inf, 1.0]\n",
        encoding="utf-8",
    )
    with pytest.raises(CalibrationFileError, match=r"\[\[history\]\] #1 gyro_scale\[1\]"):
        load_history(path)


@pytest.mark.parametrize(
    ("table", "line", "message"),
    [
        ("ekf", "declination_rad = nan", "must be a finite number"),
        ("ekf", "declination_rad = 1e308", "must be in"),
        ("units", "board_orientation = true", "must be one of"),
        ("endpoint", "heartbeat_rate_hz = true", "must be a number, got True"),
    ],
)
def test_a_hand_edited_config_names_the_file_and_the_key(
    tmp_path: Path, table: str, line: str, message: str
) -> None:
    path = tmp_path / "config.toml"
    path.write_text(f"[{table}]\n{line}\n", encoding="utf-8")
    key = line.split(" = ")[0]
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(info.value).startswith(f"{path}: [{table}] {key}")
    assert message in str(info.value)


# -- the store never overwrites a file it could not read, nor writes a bad set ---------------


def test_a_hand_edited_bad_calibration_is_never_overwritten(tmp_path: Path) -> None:
    cal = tmp_path / "calibration.toml"
    save(IDENTITY_CALIBRATION, cal)
    store = SettingsStore.open(tmp_path / "config.toml", cal, missing_ok=True)
    edited = cal.read_text(encoding="utf-8").replace(
        "accel_scale = [1.0, 1.0, 1.0]", "accel_scale = [1.0, nan, 1.0]"
    )
    assert edited != cal.read_text(encoding="utf-8")
    cal.write_text(edited, encoding="utf-8")
    with pytest.raises(SettingsWriteError) as info:
        store.set_parameter(DEFAULT_PIPELINE_SETTINGS, "INS_ACCOFFS_X", 0.5)
    assert f"not saving INS_ACCOFFS_X: {cal}: [calibration] accel_scale[1]" in str(info.value)
    assert "fix or remove the file" in str(info.value)
    with pytest.raises(SettingsWriteError, match="not saving the calibration"):
        store.apply_calibration(IDENTITY_CALIBRATION, "accel")
    with pytest.raises(SettingsWriteError, match="not saving the rollback"):
        store.roll_back()
    assert cal.read_text(encoding="utf-8") == edited  # untouched


@pytest.mark.parametrize("value", [math.nan, math.inf, 1e308, -1e308])
def test_a_calibration_with_a_bad_term_is_refused_before_anything_is_written(
    tmp_path: Path, value: float
) -> None:
    cal = tmp_path / "calibration.toml"
    store = SettingsStore.open(tmp_path / "config.toml", cal, missing_ok=True)
    good = CalibrationSet(gyro_bias_rads=(0.01, 0.0, 0.0))
    store.apply_calibration(good, "gyro")
    before = cal.read_bytes()
    bad = CalibrationSet(gyro_bias_rads=(value, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"calibration refused: gyro_bias_rads\[0\]"):
        store.apply_calibration(bad, "gyro")
    assert cal.read_bytes() == before
    assert store.history.calibration.gyro_bias_rads == good.gyro_bias_rads
    assert load_history(cal).calibration.gyro_bias_rads == good.gyro_bias_rads
    # In memory too: a store without files refuses the same set.
    with pytest.raises(ValueError, match="calibration refused"):
        SettingsStore.in_memory().apply_calibration(bad, "gyro")


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, 1e308, True])
def test_param_set_of_a_bad_value_changes_no_file(tmp_path: Path, value: float) -> None:
    cal = tmp_path / "calibration.toml"
    config = tmp_path / "config.toml"
    store = SettingsStore.open(config, cal, missing_ok=True)
    store.set_parameter(DEFAULT_PIPELINE_SETTINGS, "INS_GYROFFS_X", 0.01)
    before = cal.read_bytes()
    for name in ("INS_GYROFFS_Y", "INS_ACCSCAL_X", "COMPASS_DIA_Z", "INS_GYR1_CALTEMP"):
        with pytest.raises(ValueError, match=name):
            store.set_parameter(store.settings(), name, value)
    assert cal.read_bytes() == before
    assert not config.exists()


# -- atomic writes: a write that fails leaves the old file as it was -------------------------

FAILING_WRITE = textwrap.dedent(
    """
    import resource, signal, sys
    from pathlib import Path
    from bridge.calibration.model import CalibrationSet
    from bridge.settings_store import SettingsStore, SettingsWriteError

    folder = Path(sys.argv[1])
    store = SettingsStore.open(folder / "config.toml", folder / "calibration.toml")
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (64, 64))  # each file written is longer
    try:
        store.apply_calibration(CalibrationSet(gyro_bias_rads=(0.02, 0.0, 0.0)), "gyro")
    except SettingsWriteError as exc:
        print(exc)
    try:
        store.set_parameter(store.settings(), "EKF_GYR_NOISE", 0.01)
    except SettingsWriteError as exc:
        print(exc)
    """
)


def test_a_write_that_fails_leaves_the_old_file_intact(tmp_path: Path) -> None:
    cal = tmp_path / "calibration.toml"
    config = tmp_path / "config.toml"
    store = SettingsStore.open(config, cal, missing_ok=True)
    store.apply_calibration(CalibrationSet(gyro_bias_rads=(0.01, 0.0, 0.0)), "gyro")
    config.write_text("# a config a person wrote\n[ekf]\n" + "# padding\n" * 200, encoding="utf-8")
    before_cal, before_config = cal.read_bytes(), config.read_bytes()
    env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONDONTWRITEBYTECODE="1")
    done = subprocess.run(
        [sys.executable, "-c", FAILING_WRITE, str(tmp_path)],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    assert lines[0] == f"cannot save the calibration to {cal}: File too large"
    assert lines[1] == f"cannot save EKF_GYR_NOISE to {config}: File too large"
    assert len(lines) == 2
    assert cal.read_bytes() == before_cal and config.read_bytes() == before_config
    assert sorted(p.name for p in tmp_path.iterdir()) == ["calibration.toml", "config.toml"]


def test_a_pipeline_refuses_an_applied_set_with_a_bad_term(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    from bridge.mavlink.requests import ApplyCalibration
    from bridge.pipeline import Pipeline
    from bridge.sources.capture import MAGIC, CaptureSource

    capture = tmp_path / "empty.capture"
    capture.write_bytes(MAGIC)
    pipeline = Pipeline(CaptureSource(capture))
    for value in (math.nan, math.inf, 1e308):
        bad = CalibrationSet(accel_scale=(1.0, value, 1.0))
        pipeline.control.handle(ApplyCalibration(255, 190, "udpin:test", bad))
        assert pipeline.settings.calibration.is_identity()
        assert pipeline.calibrator.calibration.is_identity()
        assert pipeline.control.store.history.versions == (0,)
    assert caplog.text.count("calibration refused: accel_scale[1]") == 3
    good = CalibrationSet(accel_scale=(1.0, 1.01, 1.0))
    pipeline.control.handle(ApplyCalibration(255, 190, "udpin:test", good))
    assert pipeline.calibrator.calibration.accel_scale == (1.0, 1.01, 1.0)
    assert pipeline.control.store.history.versions == (0, 1)


def test_a_bad_set_is_never_written_to_a_calibration_file(tmp_path: Path) -> None:
    path = tmp_path / "calibration.toml"
    save(CalibrationSet(mag_diag=(1.1, 1.0, 1.0)), path)
    before = path.read_bytes()
    for bad in (
        CalibrationSet(mag_diag=(math.nan, 1.0, 1.0)),
        CalibrationSet(gyro_bias_rads=(0.0, 1e308, 0.0)),
        CalibrationSet(accel_scale=(1.0, 1.0, 0.1)),
    ):
        with pytest.raises(CalibrationFileError, match="refused"):
            save(bad, path)
    assert path.read_bytes() == before


@pytest.mark.parametrize("nesting", ["[" * 100_000, "{a = " * 100_000])
def test_deeply_nested_values_are_invalid_toml_not_a_crash(
    tmp_path: Path, loader, nesting: str
) -> None:
    load, error, _ = loader
    path = tmp_path / "nested.toml"
    path.write_text(f"x = {nesting}\n", encoding="utf-8")
    with pytest.raises(error, match=f"{path}: not valid TOML: arrays or tables nested too deeply"):
        load(path)


def test_a_truncated_calibration_file_is_named_and_never_overwritten(tmp_path: Path) -> None:
    cal = tmp_path / "calibration.toml"
    save(CalibrationSet(gyro_bias_rads=(0.01, 0.02, 0.03)), cal)
    text = cal.read_bytes()
    cut = text[: text.index(b"gyro_bias_rads") + len(b"gyro_bias_rads = [0.01, 0.")]
    cal.write_bytes(cut)
    with pytest.raises(CalibrationFileError, match=f"{cal}: not valid TOML"):
        load_history(cal)
    # A store opened before the file was cut: it reads the file again before it writes.
    store = SettingsStore(Config(), CalibrationHistory.fresh(), None, cal)
    with pytest.raises(SettingsWriteError, match="fix or remove the file"):
        store.apply_calibration(IDENTITY_CALIBRATION, "gyro")
    assert cal.read_bytes() == cut
