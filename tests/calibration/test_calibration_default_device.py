"""Every calibration recovers the default simulated device's errors (``DEFAULT_DEVICE_ERRORS``),
through its session, from uncalibrated body-frame samples only. The errors are read here, in the
assertions, never by the routines.

The simulator's errors live in IMU axes; ``true_calibration`` turns them into the body frame
(offsets ``R o``, matrices ``R M R^T``) for the comparison.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from calibration_sim import POSES_DEG, Operator, run_gyro_scale, run_six_position, true_calibration

from bridge.calibration.model import CalibrationSet, Calibrator
from bridge.calibration.sessions import DEFAULT_SESSION_SETTINGS, start_session
from bridge.records import (
    STANDARD_GRAVITY_MPS2,
    AccelPosition,
    CalibrationKind,
    CalibrationProgress,
    CalibrationState,
)
from bridge.sim import DEFAULT_DEVICE_ERRORS

TRUTH = true_calibration(DEFAULT_DEVICE_ERRORS)
G = STANDARD_GRAVITY_MPS2


def succeeded(op: Operator) -> CalibrationSet:
    assert op.session is not None
    p = op.session.progress
    assert p.state is CalibrationState.SUCCESS, p.message
    assert isinstance(p.result, CalibrationSet)
    return p.result


@pytest.fixture(scope="module")
def six_position() -> tuple[Operator, CalibrationSet]:
    op = Operator(seed=11)
    op.session = start_session(CalibrationKind.ACCEL, CalibrationSet())
    run_six_position(op, yaw_deg=35.0)
    return op, succeeded(op)


@pytest.fixture(scope="module")
def compass() -> tuple[Operator, CalibrationSet, CalibrationProgress]:
    op = Operator(seed=12, rate_hz=100.0)
    op.session = start_session(CalibrationKind.COMPASS, CalibrationSet())
    op.tumble(300.0, seed=5)
    return op, succeeded(op), op.session.progress


def test_gyro_bias_within_0_05_deg_per_s() -> None:
    op = Operator(seed=10)
    op.session = start_session(CalibrationKind.GYRO, CalibrationSet())
    op.recording = True
    op.hold(4.5)
    result = succeeded(op)
    n = round(DEFAULT_SESSION_SETTINGS.gyro_still_s * op.rate_hz)
    true_bias = np.mean(op.true_bias[:n], axis=0)
    error = np.degrees(np.array(result.gyro_bias_rads) - true_bias)
    assert np.all(np.abs(error) < 0.05), error
    assert np.degrees(np.abs(true_bias)).max() > 1.0  # there was a bias to find
    assert not math.isnan(result.reference_temperature_c)
    assert result.gyro_temp_coeff_rads_per_degc == (0.0, 0.0, 0.0)  # 4 s span 0.04 degC: none


def test_accel_offsets_within_0_05_and_scales_within_half_a_percent(six_position) -> None:
    _, result = six_position
    assert np.abs(np.array(result.accel_offset_mps2) - TRUTH.accel_offset).max() < 0.05
    scale_error = np.array(result.accel_scale) / np.diag(TRUTH.accel_matrix) - 1
    assert np.abs(scale_error).max() < 0.005, scale_error
    assert np.abs(result.accel_offdiag).max() < 0.002  # the default device has none
    assert np.degrees(np.abs(result.level_trim_rad)).max() < 0.1  # positions were square


def test_g_at_rest_within_half_a_percent_in_all_six_orientations(six_position) -> None:
    op, result = six_position
    op.session = None
    before, after = Calibrator(), Calibrator(result)
    for position in (*AccelPosition.__members__.values(),)[:6]:
        op.move_to(*POSES_DEG[position], 80.0)
        samples = list(op.still_samples(1.0))
        raw = np.mean([np.linalg.norm(before.apply(s).accel_mps2) for s in samples])
        cal = np.mean([np.linalg.norm(after.apply(s).accel_mps2) for s in samples])
        assert abs(cal / G - 1) < 0.005, (position, cal)
        assert abs(raw / G - 1) > 0.005 or position in (AccelPosition.LEFT, AccelPosition.RIGHT)


def test_hard_iron_within_1_ut_and_soft_iron_within_1_percent(compass) -> None:
    _, result, _ = compass
    assert np.abs(np.array(result.mag_offset_ut) - TRUTH.mag_offset).max() < 1.0
    product = result.mag_matrix() @ TRUTH.soft_iron_body  # the identity, for a perfect S
    assert np.abs(product - np.eye(3)).max() < 0.01, product


def test_mag_magnitude_varies_under_1_percent_over_a_tumble_after_calibration(compass) -> None:
    op, result, _ = compass
    op.session = None
    raw, cal = [], []
    calibrator = Calibrator(result)
    for s in op.tumble_samples(60.0, seed=8):
        if s.mag_ut is not None:
            raw.append(float(np.linalg.norm(s.mag_ut)))
            cal.append(float(np.linalg.norm(calibrator.apply(s).mag_ut)))
    assert np.std(cal) / np.mean(cal) < 0.01
    assert np.std(raw) / np.mean(raw) > 0.1  # uncalibrated, the hard iron swings it


def test_compass_reports_the_fit_as_mag_cal_report_carries_it(compass) -> None:
    _, result, progress = compass
    fit = progress.fit
    assert fit is not None
    assert fit.offsets_mgauss == pytest.approx(-10 * np.array(result.mag_offset_ut))
    assert fit.fitness_mgauss < 8.0  # QGroundControl's best band
    assert fit.field_mgauss == pytest.approx(500.0, rel=0.01)
    assert progress.completion_pct == 100.0


def test_level_trim_recovers_a_tilted_mounting(six_position) -> None:
    op, accel = six_position
    op.move_to(2.0, -1.5, 10.0)  # the vehicle level, the board mounted tilted
    op.session = start_session(CalibrationKind.LEVEL, accel)
    op.hold(2.5)
    result = succeeded(op)
    assert np.degrees(result.level_trim_rad) == pytest.approx([2.0, -1.5], abs=0.05)
    assert result.accel_offset_mps2 == accel.accel_offset_mps2  # the rest stays
    assert result.accel_scale == accel.accel_scale


def test_simple_accel_gets_the_level_offsets() -> None:
    """Offsets only, level: x and y are the device's offsets; z also takes the z scale error
    (g times it), which one position cannot tell apart; |a| level is then exactly g."""
    op = Operator(seed=13)
    op.session = start_session(CalibrationKind.SIMPLE_ACCEL, CalibrationSet(accel_scale=(2, 2, 2)))
    op.hold(2.5)
    result = succeeded(op)
    assert np.abs(np.array(result.accel_offset_mps2[:2]) - TRUTH.accel_offset[:2]).max() < 0.05
    assert result.accel_scale == (1.0, 1.0, 1.0)  # reset, as ArduPilot does
    assert result.level_trim_rad == (0.0, 0.0)
    op.session = None
    level = np.mean([Calibrator(result).apply(s).accel_mps2 for s in op.still_samples(1.0)], axis=0)
    assert level == pytest.approx([0, 0, -G], abs=0.01)


def test_gyro_scale_within_0_1_percent() -> None:
    op = Operator(seed=14)
    op.session = start_session(CalibrationKind.GYRO_SCALE, CalibrationSet(), turns=2)
    run_gyro_scale(op, turns=2)
    result = succeeded(op)
    assert np.array(result.gyro_scale) == pytest.approx(TRUTH.gyro_scale, rel=1e-3)
    assert np.abs(TRUTH.gyro_scale - 1).max() > 0.01  # the z error of about 1 deg per 90 deg


def test_temperature_slope_from_a_long_warm_up() -> None:
    """A fast warm-up (8 degC, 30 s time constant) under a 60 s gyro calibration: the slope is
    the device's, and the bias it predicts when warm matches the truth better than the mean."""
    errors = dataclasses.replace(
        DEFAULT_DEVICE_ERRORS, temperature_rise_degc=8.0, temperature_time_constant_s=30.0
    )
    op = Operator(errors, seed=15, rate_hz=50.0)
    settings = dataclasses.replace(DEFAULT_SESSION_SETTINGS, gyro_still_s=60.0)
    op.session = start_session(CalibrationKind.GYRO, CalibrationSet(), settings=settings)
    op.recording = True
    op.hold(61.0)
    result = succeeded(op)
    assert "temperature slope" in op.session.progress.message
    true_coeff = op.board_matrix @ np.array(errors.gyro_bias_temp_coeff_rads_per_degc)
    got = np.array(result.gyro_temp_coeff_rads_per_degc)
    assert np.degrees(np.abs(got - true_coeff)).max() < 0.003
    t_end = op.model.temperature_degc
    predicted = np.array(result.gyro_bias_rads) + got * (t_end - result.reference_temperature_c)
    truth_end = op.true_bias[-1]
    mean = np.mean([s.gyro_rads for s in op.record[: 60 * 50]], axis=0)
    assert np.linalg.norm(predicted - truth_end) < 0.5 * np.linalg.norm(mean - truth_end)


def test_the_whole_default_device_is_recovered_by_chaining_sessions() -> None:
    """Gyro, six positions, compass and gyro scale in turn, each starting from the last result:
    the final set holds every term, and the device then reads the truth."""
    op = Operator(seed=16)
    cal = CalibrationSet()
    steps = [
        (CalibrationKind.GYRO, lambda: op.hold(4.5)),
        (CalibrationKind.ACCEL, lambda: run_six_position(op)),
        (CalibrationKind.COMPASS, lambda: op.tumble(300.0, seed=2)),
    ]
    for kind, act in steps:
        op.move_to(0.0, 0.0, 0.0)
        op.session = start_session(kind, cal)
        act()
        cal = succeeded(op)
    op.move_to(0.0, 0.0, 0.0)
    op.session = start_session(CalibrationKind.GYRO_SCALE, cal, turns=1)
    run_gyro_scale(op, turns=1)
    cal = succeeded(op)
    assert cal.gyro_bias_rads != (0.0, 0.0, 0.0)
    assert np.abs(np.array(cal.accel_offset_mps2) - TRUTH.accel_offset).max() < 0.05
    assert np.abs(np.array(cal.mag_offset_ut) - TRUTH.mag_offset).max() < 1.0
    assert np.array(cal.gyro_scale) == pytest.approx(TRUTH.gyro_scale, rel=3e-3)
    op.session = None
    calibrator = Calibrator(cal)
    samples = [calibrator.apply(s) for s in op.still_samples(2.0)]
    assert np.degrees(np.abs(np.mean([s.gyro_rads for s in samples], axis=0))).max() < 0.05
    assert np.linalg.norm(np.mean([s.accel_mps2 for s in samples], axis=0)) == pytest.approx(
        G, rel=1e-3
    )
