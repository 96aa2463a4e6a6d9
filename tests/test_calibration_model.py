"""Applying a calibration set, and its file round trip."""

import dataclasses
import math

import numpy as np
import pytest

from bridge.calibration import CalibrationSet, Calibrator
from bridge.calibration.store import CalibrationFileError, load, loads, save
from bridge.records import ImuSample


def sample(gyro=(0.1, 0.2, 0.3), accel=(1.0, 2.0, -9.0), mag=(10.0, 20.0, 30.0), temp=30.0):
    return ImuSample(
        time_s=0.0,
        dt_s=0.005,
        gyro_rads=np.array(gyro),
        accel_mps2=np.array(accel),
        mag_ut=None if mag is None else np.array(mag),
        temperature_c=temp,
    )


def test_identity_changes_nothing():
    s = Calibrator().apply(sample())
    assert s.gyro_rads == pytest.approx([0.1, 0.2, 0.3])
    assert s.mag_ut == pytest.approx([10, 20, 30])


def test_model_against_hand_computation():
    cal = CalibrationSet(
        gyro_bias_rads=(0.01, -0.02, 0.03),
        gyro_temp_coeff_rads_per_degc=(0.001, 0.0, 0.0),
        reference_temperature_c=25.0,
        accel_offset_mps2=(0.5, -0.5, 0.0),
        accel_scale=(1.1, 0.9, 1.0),
        mag_offset_ut=(5.0, -5.0, 10.0),
        mag_diag=(1.0, 2.0, 1.0),
        mag_offdiag=(0.5, 0.0, 0.0),
    )
    s = Calibrator(cal).apply(sample())
    assert s.gyro_rads == pytest.approx([0.1 - 0.01 - 0.005, 0.22, 0.27])
    assert s.accel_mps2 == pytest.approx([0.55, 2.25, -9.0])
    m = np.array([5.0, 25.0, 20.0])
    assert s.mag_ut == pytest.approx([m[0] + 0.5 * m[1], 0.5 * m[0] + 2 * m[1], m[2]])


def test_random_sets_against_the_model_in_matrices():
    # The slow, obvious reference: the module docstring's model, in numpy matrices.
    rng = np.random.default_rng(7)
    for _ in range(50):
        cal = CalibrationSet(
            gyro_bias_rads=tuple(rng.normal(0, 0.02, 3)),
            gyro_scale=tuple(1 + rng.normal(0, 0.01, 3)),
            gyro_temp_coeff_rads_per_degc=tuple(rng.normal(0, 1e-4, 3)),
            reference_temperature_c=25.0,
            accel_offset_mps2=tuple(rng.normal(0, 0.3, 3)),
            accel_scale=tuple(1 + rng.normal(0, 0.02, 3)),
            accel_offdiag=tuple(rng.normal(0, 0.01, 3)),
            mag_offset_ut=tuple(rng.normal(0, 20, 3)),
            mag_diag=tuple(1 + rng.normal(0, 0.05, 3)),
            mag_offdiag=tuple(rng.normal(0, 0.02, 3)),
            level_trim_rad=tuple(rng.normal(0, 0.02, 2)),
        ).check()
        gyro, accel, mag = rng.normal(0, 1, 3), rng.normal(0, 9, 3), rng.normal(0, 40, 3)
        temp = float(rng.uniform(10, 40))
        s = Calibrator(cal).apply(sample(gyro, accel, mag, temp))
        trim = cal.trim_matrix()
        bias = np.array(cal.gyro_bias_rads) + np.array(cal.gyro_temp_coeff_rads_per_degc) * (
            temp - 25.0
        )
        want_gyro = trim @ np.diag(cal.gyro_scale) @ (gyro - bias)
        want_accel = trim @ cal.accel_matrix() @ (accel - np.array(cal.accel_offset_mps2))
        want_mag = trim @ cal.mag_matrix() @ (mag - np.array(cal.mag_offset_ut))
        np.testing.assert_allclose(s.gyro_rads, want_gyro, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(s.accel_mps2, want_accel, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(s.mag_ut, want_mag, rtol=1e-12, atol=1e-12)
        assert isinstance(s.gyro_rads, np.ndarray) and s.gyro_rads.shape == (3,)


def test_no_temperature_no_temperature_term():
    cal = CalibrationSet(
        gyro_temp_coeff_rads_per_degc=(1.0, 1.0, 1.0), reference_temperature_c=20.0
    )
    s = Calibrator(cal).apply(sample(temp=math.nan, mag=None))
    assert s.gyro_rads == pytest.approx([0.1, 0.2, 0.3])
    assert s.mag_ut is None


def test_file_round_trip(tmp_path):
    cal = CalibrationSet(gyro_bias_rads=(0.01, 0.02, -0.03), mag_offdiag=(0.1, -0.2, 0.3))
    path = tmp_path / "sub" / "cal.toml"
    save(cal, path)
    back = load(path)
    assert back.gyro_bias_rads == cal.gyro_bias_rads
    assert back.mag_offdiag == cal.mag_offdiag
    assert math.isnan(back.reference_temperature_c)
    assert [p.name for p in path.parent.iterdir()] == ["cal.toml"]  # no temp file left behind


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("not toml [", "not valid TOML"),
        ("x = 1", "expected a [calibration] table"),
        ("[calibration]\nbogus = 1", "unknown key 'bogus'"),
        ("[calibration]\ngyro_bias_rads = [1, 2]", "list of 3 numbers"),
        ("[calibration]\nreference_temperature_c = 'hot'", "must be a number"),
    ],
)
def test_bad_files_are_explained(text, message):
    with pytest.raises(CalibrationFileError, match=message.replace("[", r"\[")):
        loads(text)


def test_missing_file(tmp_path):
    with pytest.raises(CalibrationFileError, match="not found"):
        load(tmp_path / "nope.toml")


def test_scale_misalignment_and_trim_against_hand_computation():
    """w = trim @ (scale * (w_raw - bias)); a = trim @ A (a_raw - offset) with A symmetric;
    m = trim @ S (m_raw - offset); trim = Ry(pitch) Rx(roll)."""
    roll, pitch = 0.1, -0.05
    cal = CalibrationSet(
        gyro_bias_rads=(0.01, 0.0, 0.0),
        gyro_scale=(1.1, 0.9, 1.0),
        accel_offset_mps2=(0.5, 0.0, 0.0),
        accel_scale=(1.0, 2.0, 1.0),
        accel_offdiag=(0.1, 0.0, -0.2),
        level_trim_rad=(roll, pitch),
        mag_diag=(1.0, 1.0, 2.0),
    )
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    trim = ry @ rx
    s = Calibrator(cal).apply(sample())
    assert s.gyro_rads == pytest.approx(trim @ [1.1 * 0.09, 0.9 * 0.2, 0.3])
    a = np.array([[1.0, 0.1, 0.0], [0.1, 2.0, -0.2], [0.0, -0.2, 1.0]])
    assert s.accel_mps2 == pytest.approx(trim @ (a @ [0.5, 2.0, -9.0]))
    assert s.mag_ut == pytest.approx(trim @ [10.0, 20.0, 60.0])
    assert not cal.is_identity()
    assert CalibrationSet(level_trim_rad=(0.0, 0.0)).is_identity()


def test_new_terms_round_trip_through_the_file(tmp_path):
    cal = CalibrationSet(
        gyro_scale=(1.01, 0.99, 1.002),
        accel_offdiag=(0.01, -0.02, 0.003),
        level_trim_rad=(0.02, -0.01),
    )
    save(cal, tmp_path / "cal.toml")
    back = load(tmp_path / "cal.toml")
    assert math.isnan(back.reference_temperature_c)
    assert dataclasses.replace(back, reference_temperature_c=0.0) == dataclasses.replace(
        cal, reference_temperature_c=0.0
    )
