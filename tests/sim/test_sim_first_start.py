"""First-start calibration of the simulated device: the project's own routines, driven as the
simulated person would, recover the default device's errors without looking at them, and then
the ekf holds attitude, heading and position over the handheld scenario."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from bridge import quaternion as qm
from bridge import rotations
from bridge.calibration.model import IDENTITY_CALIBRATION, CalibrationSet, Calibrator
from bridge.fusion.ekf import EkfEstimator
from bridge.records import CalibrationKind, CalibrationProgress, CalibrationState
from bridge.sim import DEFAULT_DEVICE_ERRORS, DEFAULT_FIELD, Mpu9250Model, SimulatedImu
from bridge.sim.first_start import (
    FIRST_START_KINDS,
    FirstStartError,
    FirstStartSettings,
    calibrate_simulated_device,
)
from bridge.sim.poses import ControllableMotion
from bridge.sim.scenarios import create_scenario
from bridge.units import UnitConverter

RATE_HZ = 200.0
E = DEFAULT_DEVICE_ERRORS
R = rotations.rotation_matrix(rotations.DEFAULT_BOARD_ORIENTATION)
"""IMU axes -> body FRD: the test may read the simulator's errors (the routine may not)."""


@pytest.fixture(scope="module")
def first_start() -> tuple[CalibrationSet, list[CalibrationProgress]]:
    reports: list[CalibrationProgress] = []
    return calibrate_simulated_device(on_progress=reports.append), reports


def test_each_calibration_ran_in_order_and_succeeded(first_start) -> None:
    _, reports = first_start
    kinds = [r.kind for r in reports if r.state is CalibrationState.SUCCESS]
    assert kinds == list(FIRST_START_KINDS)
    assert not [r for r in reports if r.state is CalibrationState.FAILED]


def test_first_start_recovers_the_default_devices_errors(first_start) -> None:
    """Within the issue's accuracy: gyro bias 0.05 deg/s, accel offsets 0.05 m/s^2 and scales
    0.5 %, hard iron 1 uT and soft iron 1 %; gyro scale within 0.2 %."""
    cal, _ = first_start
    np.testing.assert_allclose(
        np.degrees(cal.gyro_bias_rads), np.degrees(R @ E.gyro_bias_rads), atol=0.05
    )
    perm = np.abs(R)  # a signed permutation: per-axis factors move with |R|
    np.testing.assert_allclose(
        cal.gyro_scale, 1.0 / (perm @ (1.0 + np.array(E.gyro_scale_error))), rtol=0.002
    )
    np.testing.assert_allclose(cal.accel_offset_mps2, R @ E.accel_offset_mps2, atol=0.05)
    np.testing.assert_allclose(
        cal.accel_scale, 1.0 / (perm @ (1.0 + np.array(E.accel_scale_error))), rtol=0.005
    )
    np.testing.assert_allclose(cal.mag_offset_ut, R @ E.mag_hard_iron_ut, atol=1.0)
    soft = np.linalg.inv(R @ np.array(E.mag_soft_iron).reshape(3, 3) @ R.T)
    np.testing.assert_allclose(cal.mag_matrix(), soft, atol=0.01)


def test_after_first_start_the_compass_reads_a_constant_field_over_a_tumble(first_start) -> None:
    cal, _ = first_start
    motion = ControllableMotion(create_scenario("still"))
    motion.tumble()
    imu = SimulatedImu(motion, Mpu9250Model(seed=21), RATE_HZ)
    units = UnitConverter()
    units.set_device_info(imu.info)
    calibrator = Calibrator(cal)
    norms = []
    for _ in range(round(60 * RATE_HZ)):
        raw, truth = imu.next_sample()
        s = calibrator.apply(units.convert(raw, truth.time_s, 1.0 / RATE_HZ))
        if s.mag_ut is not None:
            norms.append(np.linalg.norm(s.mag_ut))
    assert np.std(norms) / np.mean(norms) < 0.01


class _SealedModel(Mpu9250Model):
    """The default device with everything a routine could peek at sealed off: only sampling
    works, as with a real sensor."""

    def _sealed(self) -> None:
        raise AssertionError("the first-start calibration looked at the simulator's truth")

    errors = property(lambda self: self._sealed())  # type: ignore[assignment]
    gyro_bias_rads = property(lambda self: self._sealed())  # type: ignore[assignment]
    field = property(lambda self: self._sealed())  # type: ignore[assignment]
    temperature_degc = property(lambda self: self._sealed())  # type: ignore[assignment]


def test_first_start_only_samples_the_device(first_start) -> None:
    sealed = calibrate_simulated_device(device=_SealedModel(seed=0))
    assert sealed == first_start[0]  # and the same seed gives the same calibration


def test_another_seed_gives_another_but_as_good_calibration(first_start) -> None:
    other = calibrate_simulated_device(FirstStartSettings(seed=5))
    assert other != first_start[0]
    np.testing.assert_allclose(other.mag_offset_ut, first_start[0].mag_offset_ut, atol=0.5)
    np.testing.assert_allclose(other.accel_offset_mps2, first_start[0].accel_offset_mps2, atol=0.03)


def _ekf_run(calibration: CalibrationSet, seconds: float) -> np.ndarray:
    """(t, attitude error deg, heading error deg, position error m) at 20 Hz over the handheld
    scenario, on a fresh device (other noise than the calibration run's)."""
    imu = SimulatedImu(create_scenario("handheld", seed=3), Mpu9250Model(seed=11), RATE_HZ)
    units = UnitConverter()
    units.set_device_info(imu.info)
    calibrator = Calibrator(calibration)
    # The user's declination setting, as for any compass: yaw is then from true north.
    ekf = EkfEstimator(RATE_HZ, declination_rad=math.radians(DEFAULT_FIELD.declination_deg))
    rows = []
    for i in range(round(seconds * RATE_HZ)):
        raw, truth = imu.next_sample()
        s = calibrator.apply(units.convert(raw, truth.time_s, 1.0 / RATE_HZ))
        ekf.update(s.gyro_rads, s.accel_mps2, s.mag_ut, 1.0 / RATE_HZ)
        if i % 10 == 0:
            q, true_q = ekf.quaternion, truth.quaternion
            # The error rotation in the earth frame; its down component is the heading error.
            error = qm.log(qm.multiply(true_q, qm.conjugate(q)))
            rows.append(
                (
                    truth.time_s,
                    math.degrees(qm.angle_between(q, true_q)),
                    math.degrees(abs(error[2])),
                    float(np.linalg.norm(np.asarray(ekf.position) - truth.position_m)),
                )
            )
    return np.array(rows)


def test_after_first_start_the_ekf_holds_attitude_heading_and_position(first_start) -> None:
    """The first impression of ``imu-bridge run --sim``: within 2 deg of the truth, heading
    included, and a position that stays near the truth (measured: at most 2.2 m over 10 min and
    3.2-4.7 m over an hour on other seeds; the tumble scenario drifts by 235 m in 10 min)."""
    rows = _ekf_run(first_start[0], 300.0)
    settled = rows[rows[:, 0] >= 10.0]
    assert settled[:, 1].max() < 2.0
    assert settled[:, 2].max() < 2.0
    assert rows[:, 3].max() < 3.0


def test_without_calibration_the_same_run_is_far_off() -> None:
    rows = _ekf_run(IDENTITY_CALIBRATION, 60.0)
    assert rows[rows[:, 0] >= 10.0, 2].max() > 20.0
    assert rows[:, 3].max() > 100.0


def test_a_failing_step_says_which_and_why() -> None:
    magnet = dataclasses.replace(
        DEFAULT_DEVICE_ERRORS, mag_soft_iron=(3.0, 0, 0, 0, 3.0, 0, 0, 0, 3.0)
    )
    settings = FirstStartSettings(kinds=(CalibrationKind.COMPASS,))
    with pytest.raises(
        FirstStartError, match="first-start compass calibration: Calibration FAILED"
    ):
        calibrate_simulated_device(settings, device=Mpu9250Model(magnet, seed=0))
