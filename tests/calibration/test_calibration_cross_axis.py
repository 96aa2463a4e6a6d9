"""The simulator's accelerometer cross-axis term, and the six-position fit recovering it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from calibration_sim import Operator, run_six_position, true_calibration

from bridge import mpu9250
from bridge import quaternion as qm
from bridge.calibration.model import CalibrationSet, Calibrator
from bridge.calibration.sessions import start_session
from bridge.records import STANDARD_GRAVITY_MPS2, CalibrationKind, CalibrationState
from bridge.sim import DEFAULT_DEVICE_ERRORS, PERFECT_DEVICE

CROSS = (0.015, -0.01, 0.02)


def test_the_model_reads_the_documented_chain() -> None:
    """Noiseless: a_body = R (D + C) R^T f + R o, to half a count."""
    errors = dataclasses.replace(
        PERFECT_DEVICE,
        accel_offset_mps2=(0.2, -0.1, 0.3),
        accel_scale_error=(0.01, -0.02, 0.005),
        accel_cross_axis=CROSS,
    )
    op = Operator(errors, seed=0)
    op.move_to(30.0, -20.0, 10.0)
    samples = list(op.still_samples(0.2))
    r = op.board_matrix
    xy, xz, yz = CROSS
    response = np.diag(1 + np.array(errors.accel_scale_error)) + np.array(
        [[0, xy, xz], [xy, 0, yz], [xz, yz, 0]]
    )
    f = qm.to_matrix(op.quaternion).T @ np.array([0.0, 0.0, -STANDARD_GRAVITY_MPS2])
    expected = r @ response @ r.T @ f + r @ np.array(errors.accel_offset_mps2)
    lsb = STANDARD_GRAVITY_MPS2 / mpu9250.accel_lsb_per_g(op.model.info.accel_fs_code)
    for s in samples:
        assert np.abs(s.accel_mps2 - expected).max() <= 0.5 * lsb + 1e-9


def test_zero_cross_axis_is_the_default_and_changes_nothing() -> None:
    assert DEFAULT_DEVICE_ERRORS.accel_cross_axis == (0.0, 0.0, 0.0)
    a = [s.accel_mps2 for s in Operator(seed=3).still_samples(0.5)]
    explicit = dataclasses.replace(DEFAULT_DEVICE_ERRORS, accel_cross_axis=(0.0, 0.0, 0.0))
    b = [s.accel_mps2 for s in Operator(explicit, seed=3).still_samples(0.5)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    with pytest.raises(ValueError, match="accel_cross_axis must be 3 finite numbers"):
        dataclasses.replace(DEFAULT_DEVICE_ERRORS, accel_cross_axis=(0.0, float("nan"), 0.0))


def test_six_positions_recover_the_misalignment() -> None:
    errors = dataclasses.replace(DEFAULT_DEVICE_ERRORS, accel_cross_axis=CROSS)
    truth = true_calibration(errors)
    op = Operator(errors, seed=4)
    op.session = session = start_session(CalibrationKind.ACCEL, CalibrationSet())
    run_six_position(op, yaw_deg=-50.0)
    p = session.progress
    assert p.state is CalibrationState.SUCCESS, p.message
    assert isinstance(p.result, CalibrationSet)
    a = truth.accel_matrix
    assert np.array(p.result.accel_offdiag) == pytest.approx([a[0, 1], a[0, 2], a[1, 2]], abs=1e-3)
    assert np.abs(np.array(p.result.accel_offset_mps2) - truth.accel_offset).max() < 0.01
    # Calibrated, every orientation reads g, also ones the calibration never saw.
    op.session = None
    calibrator = Calibrator(p.result)
    for pose in ((45.0, 30.0, 0.0), (-120.0, 10.0, 50.0), (10.0, -70.0, 0.0)):
        op.move_to(*pose)
        norm = np.mean(
            [np.linalg.norm(calibrator.apply(s).accel_mps2) for s in op.still_samples(0.5)]
        )
        assert norm == pytest.approx(STANDARD_GRAVITY_MPS2, rel=1e-3)
