"""The versioned calibration file: history, rollback, the file format (old and new), and files
that cannot be read."""

from __future__ import annotations

import dataclasses
import datetime as dt
import math

import pytest

from bridge.calibration.model import IDENTITY_CALIBRATION, CalibrationSet
from bridge.calibration.store import (
    KEEP_PREVIOUS,
    KIND_IMPORTED,
    KIND_NONE,
    KIND_PARAMETERS,
    CalibrationEntry,
    CalibrationFileError,
    CalibrationHistory,
    dumps,
    dumps_history,
    load,
    load_history,
    loads,
    loads_history,
    save,
    save_history,
)
from bridge.records import CalibrationKind

T0 = dt.datetime(2026, 3, 1, 10, 0, tzinfo=dt.timezone.utc)
OLD_FORMAT = """# imu-bridge calibration (body frame FRD; see bridge/calibration/model.py)

[calibration]
gyro_bias_rads = [0.01, 0.02, -0.03]
reference_temperature_c = nan
mag_offset_ut = [25.0, -18.0, 32.0]
"""


def cal(i: float) -> CalibrationSet:
    """A distinct, fully populated set for each i."""
    return CalibrationSet(
        gyro_bias_rads=(0.001 * i, -0.002, 0.003),
        gyro_temp_coeff_rads_per_degc=(1e-5, 0.0, -2e-5 * i),
        reference_temperature_c=20.0 + i,
        gyro_scale=(1.0 + 0.001 * i, 0.999, 1.002),
        accel_offset_mps2=(0.25, -0.32 * i, 0.38),
        accel_scale=(1.008, 0.988, 1.01),
        accel_offdiag=(0.001, -0.002, 0.0005 * i),
        level_trim_rad=(0.01 * i, -0.02),
        mag_offset_ut=(25.0 + i, -18.0, 32.0),
        mag_diag=(1.03, 0.97, 1.01),
        mag_offdiag=(0.02, -0.015, 0.01 * i),
    )


def same_set(a: CalibrationSet, b: CalibrationSet) -> bool:
    """Equality with NaN equal to NaN."""
    return all(
        (math.isnan(x) and math.isnan(y)) if isinstance(x, float) and x != x else x == y
        for x, y in zip(dataclasses.astuple(a), dataclasses.astuple(b), strict=True)
    )


def same_history(a: CalibrationHistory, b: CalibrationHistory) -> bool:
    return (
        a.current_version == b.current_version
        and [(e.version, e.kind, e.time) for e in a.entries]
        == [(e.version, e.kind, e.time) for e in b.entries]
        and all(
            same_set(x.calibration, y.calibration)
            for x, y in zip(a.entries, b.entries, strict=True)
        )
    )


def made(n: int) -> CalibrationHistory:
    h = CalibrationHistory.fresh()
    for i in range(1, n + 1):
        h = h.applied(cal(i), CalibrationKind.ACCEL, T0 + dt.timedelta(hours=i))
    return h


# --- history ---------------------------------------------------------------------------------


def test_a_fresh_history_is_the_identity_at_version_0():
    h = CalibrationHistory.fresh()
    assert h.versions == (0,) and h.current_version == 0
    assert h.current.kind == KIND_NONE and h.calibration is IDENTITY_CALIBRATION


def test_applying_keeps_the_previous_sets_up_to_the_limit():
    h = made(3)
    assert h.versions == (0, 1, 2, 3) and h.current_version == 3
    assert h.calibration == cal(3) and h.entry(2).calibration == cal(2)
    assert h.current.kind == "accel" and h.current.time == T0 + dt.timedelta(hours=3)
    h = made(KEEP_PREVIOUS + 4)
    assert len(h.entries) == KEEP_PREVIOUS + 1
    assert h.versions == tuple(range(4, KEEP_PREVIOUS + 5))


def test_rollback_moves_back_and_forward_without_new_versions():
    h = made(3)
    back = h.rolled_back()
    assert back.current_version == 2 and back.calibration == cal(2)
    assert back.versions == h.versions
    assert back.rolled_back().current_version == 1
    assert back.rolled_back(3).calibration == cal(3)  # forward again
    with pytest.raises(ValueError, match=r"calibration version 9 is not kept \(kept: 0, 1, 2, 3\)"):
        h.rolled_back(9)
    with pytest.raises(ValueError, match="no calibration older than version 0"):
        CalibrationHistory.fresh().rolled_back()


def test_a_new_set_after_a_rollback_keeps_the_rolled_back_one_and_trims_the_oldest():
    h = made(KEEP_PREVIOUS + 1).rolled_back(3)  # versions 1..6, 3 in force
    h = h.applied(cal(9), "gyro", T0)
    assert h.current_version == 7 and h.versions == (2, 3, 4, 5, 6, 7)


def test_parameter_edits_make_one_version_and_amend_it():
    h = made(1)
    e1 = h.amended(cal(5), T0)
    assert e1.current_version == 2 and e1.current.kind == KIND_PARAMETERS
    e2 = e1.amended(cal(6), T0 + dt.timedelta(seconds=5))
    assert e2.versions == e1.versions and e2.calibration == cal(6)
    assert e2.current.time == T0 + dt.timedelta(seconds=5)
    assert e2.entry(1).calibration == cal(1)  # the calibration before the edits stays
    # After a rollback to an older version, an edit starts a new version again.
    e3 = e2.rolled_back(1).amended(cal(7), T0)
    assert e3.current_version == 3 and e3.entry(2).calibration == cal(6)


def test_histories_refuse_inconsistent_versions():
    entry = CalibrationEntry(1, IDENTITY_CALIBRATION, "gyro")
    with pytest.raises(ValueError, match="not kept"):
        CalibrationHistory((entry,), 2)
    with pytest.raises(ValueError, match="distinct and ascending"):
        CalibrationHistory((entry, entry), 1)


def test_labels_say_what_and_when():
    h = made(1)
    assert h.current.label() == "1: accel, 2026-03-01 11:00 UTC"
    assert h.entry(0).label() == "0: none"


# --- the file --------------------------------------------------------------------------------


def test_file_round_trip_keeps_every_version_kind_and_time(tmp_path):
    h = made(KEEP_PREVIOUS + 2).rolled_back(5).amended(cal(42), T0)
    path = tmp_path / "cal.toml"
    save_history(h, path)
    back = load_history(path)
    assert same_history(back, h)
    assert dumps_history(back) == path.read_text(encoding="utf-8")
    assert [p.name for p in tmp_path.iterdir()] == ["cal.toml"]  # no temporary file left


def test_the_file_shows_the_set_in_force_first_and_the_others_newest_first():
    text = dumps_history(made(3).rolled_back(2))
    assert text.index("[calibration]\nversion = 2\n") < text.index("version = 3")
    assert text.index("version = 3") < text.index("version = 1") < text.index("version = 0")
    assert 'kind = "accel"' in text and "time = 2026-03-01T12:00:00Z" in text
    assert text.startswith("# imu-bridge calibration") and "format = 2" in text


def test_old_format_files_still_load(tmp_path):
    path = tmp_path / "old.toml"
    path.write_text(OLD_FORMAT, encoding="utf-8")
    h = load_history(path)
    assert h.versions == (1,) and h.current.kind == KIND_IMPORTED and h.current.time is None
    c = load(path)
    assert c.gyro_bias_rads == (0.01, 0.02, -0.03) and c.mag_offset_ut == (25.0, -18.0, 32.0)
    assert math.isnan(c.reference_temperature_c) and c.mag_diag == (1.0, 1.0, 1.0)
    # The next change rewrites it in the new format and keeps the old set.
    new = save(cal(1), path, CalibrationKind.COMPASS)
    assert new.versions == (1, 2) and new.current.kind == "compass"
    again = load_history(path)
    assert same_history(again, new) and again.entry(1).calibration.gyro_bias_rads[0] == 0.01


def test_the_single_set_interface_round_trips(tmp_path):
    assert same_set(loads(dumps(cal(3))), cal(3))
    path = tmp_path / "sub" / "cal.toml"
    h1 = save(cal(1), path)
    h2 = save(cal(2), path)
    assert (h1.versions, h2.versions) == ((0, 1), (0, 1, 2))
    assert same_set(load(path), cal(2))
    assert same_set(load_history(path).entry(1).calibration, cal(1))


def test_a_missing_file_is_an_error_unless_allowed(tmp_path):
    with pytest.raises(CalibrationFileError, match="not found"):
        load(tmp_path / "none.toml")
    assert load_history(tmp_path / "none.toml", missing_ok=True).versions == (0,)


def test_a_file_that_cannot_be_read_is_named(tmp_path):
    with pytest.raises(CalibrationFileError, match=f"cannot read calibration file {tmp_path}"):
        load(tmp_path)  # a folder
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(CalibrationFileError, match="not UTF-8"):
        load(binary)


def test_save_never_overwrites_a_file_it_cannot_read(tmp_path):
    path = tmp_path / "cal.toml"
    path.write_text("[calibration\n", encoding="utf-8")
    with pytest.raises(CalibrationFileError, match="not valid TOML"):
        save(cal(1), path)
    assert path.read_text(encoding="utf-8") == "[calibration\n"


ENTRY = '[calibration]\nversion = 1\nkind = "gyro"\n'


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("format = 3\n" + ENTRY, "format 3 is not one this imu-bridge reads"),
        ("format = true\n" + ENTRY, "format must be a whole number"),
        ("format = 2\nextra = 1\n" + ENTRY, "unknown key 'extra'"),
        ("format = 2\n", "expected a [calibration] table"),
        ("format = 2\n[calibration]\nkind = 'x'\n", "version must be a whole number >= 0"),
        ("format = 2\n[calibration]\nversion = -1\n", "version must be a whole number >= 0"),
        ("format = 2\n[calibration]\nversion = 1\nkind = ''\n", "kind must be a name"),
        (
            "format = 2\n[calibration]\nversion = 1\ntime = 2026-03-01T10:00:00\n",
            "time must be a date and time with a zone",
        ),
        ("format = 2\n" + ENTRY + "[[history]]\nversion = 1\n", "version 1 appears twice"),
        ("format = 2\n" + ENTRY + "history = 3\n", "unknown key 'history'"),
        ("format = 2\n" + ENTRY + "[[history]]\nversion = 0\nbogus = 1\n", "#1 unknown key"),
        (
            "format = 2\n" + ENTRY + "gyro_scale = [1, 1, nan]\n",
            "gyro_scale[2] must be a finite number",
        ),
        (
            "format = 2\n" + ENTRY + "mag_diag = [1, true, 1]\n",
            "mag_diag[1] must be a number, got bool",
        ),
        ("[calibration]\nversion = 1\n", "unknown key 'version'"),  # format 1 has no versions
        ("x = 1\n[calibration]\n", "unknown key 'x'"),
    ],
)
def test_bad_files_are_explained(text, message):
    with pytest.raises(CalibrationFileError, match=message.replace("[", r"\[")):
        loads_history(text, "cal.toml")


def test_errors_name_the_file(tmp_path):
    path = tmp_path / "cal.toml"
    path.write_text("format = 2\n" + ENTRY + "gyro_bias_rads = [1, 2]\n", encoding="utf-8")
    with pytest.raises(CalibrationFileError, match=rf"^{path}: \[calibration\] gyro_bias_rads"):
        load_history(path)
