"""The ``ekf`` estimator: convergence, bias learning, disturbance rejection, rest, position."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from bridge import quaternion as Q
from bridge.fusion import create_estimator
from bridge.fusion.ekf import EkfEstimator
from bridge.fusion.interface import Estimator
from bridge.records import STANDARD_GRAVITY_MPS2, EstimatorFlags
from bridge.sim.device import SimulatedImu
from bridge.sim.earth import DEFAULT_FIELD
from bridge.sim.scenarios import create_scenario
from bridge.sim.sensor import PERFECT_DEVICE, Mpu9250Model, SensorErrors
from bridge.units import UnitConverter

G = STANDARD_GRAVITY_MPS2
RATE = 200.0
DT = 1.0 / RATE
DEG = math.pi / 180.0


def simulate(scenario: str, seconds: float, errors: SensorErrors = PERFECT_DEVICE, seed: int = 0):
    """Body-frame SI samples and truth from the simulator (its sensor model and units stage)."""
    model = Mpu9250Model(errors, seed=seed)
    imu = SimulatedImu(create_scenario(scenario, seed), model, RATE)
    units = UnitConverter()
    units.set_device_info(imu.info)
    out = []
    for _ in range(int(seconds * RATE)):
        raw, truth = imu.next_sample()
        s = units.convert(raw, truth.time_s, DT)
        out.append((s.gyro_rads, s.accel_mps2, s.mag_ut, truth))
    return out


def tilt_error_deg(q_est, q_true) -> float:
    """Angle between the estimated and true down directions in the body frame."""
    d_est = np.array(Q.rotate_inverse(q_est, (0.0, 0.0, 1.0)))
    d_true = np.array(Q.rotate_inverse(q_true, (0.0, 0.0, 1.0)))
    return math.degrees(math.acos(min(1.0, float(d_est @ d_true))))


def heading_error_deg(q_est, q_true) -> float:
    e = Q.multiply(q_est, Q.conjugate(q_true))
    return math.degrees(2.0 * math.atan(abs(e[3] / e[0])))


def still_samples(seconds: float, q_true, bias=(0.0, 0.0, 0.0), noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    f = np.array(Q.rotate_inverse(q_true, (0.0, 0.0, -G)))
    m = np.array(Q.rotate_inverse(q_true, DEFAULT_FIELD.ned_ut()))
    for _ in range(int(seconds * RATE)):
        yield (
            np.array(bias) + noise * rng.standard_normal(3),
            f + 10 * noise * rng.standard_normal(3),
            m,
        )


def test_is_an_estimator_and_rejects_unknown_settings():
    est = create_estimator("ekf", rate_hz=RATE)
    assert isinstance(est, Estimator)
    with pytest.raises(ValueError, match=r"unknown ekf setting.*not_a_setting"):
        EkfEstimator(rate_hz=RATE, not_a_setting=1)


def test_converges_from_a_bad_initial_attitude():
    # The device is knocked as it starts: its first accelerometer sample is 30 deg off.
    q_true = Q.from_euler(0.1, -0.2, 1.0)
    est = EkfEstimator(rate_hz=RATE, declination_rad=math.radians(DEFAULT_FIELD.declination_deg))
    knocked = Q.multiply(q_true, Q.from_euler(30 * DEG, 0, 0))
    f_knock = Q.rotate_inverse(knocked, (0.0, 0.0, -G))
    est.update((0.0, 0.0, 0.0), f_knock, None, DT)
    assert tilt_error_deg(est.quaternion, q_true) > 25
    for gyro, accel, mag in still_samples(60.0, q_true):
        est.update(gyro, accel, mag, DT)
    # The first heading was taken with the wrong tilt; the compass pulls it back slowly.
    assert tilt_error_deg(est.quaternion, q_true) < 0.1
    assert heading_error_deg(est.quaternion, q_true) < 1.0


def test_gyro_bias_converges_at_rest_and_heading_holds_without_compass():
    bias = (0.02, -0.012, 0.017)  # about 1 deg/s per axis
    q_true = Q.from_euler(0.05, 0.03, 0.5)
    est = EkfEstimator(rate_hz=RATE)
    for gyro, accel, _ in still_samples(10.0, q_true, bias=bias, noise=0.002):
        est.update(gyro, accel, None, DT)
    assert est.at_rest
    assert est.gyro_bias == pytest.approx(bias, abs=2e-4)
    # 6D: the heading drifts only by what is left of the bias.
    yaw0 = Q.to_euler(est.quaternion)[2]
    for gyro, accel, _ in still_samples(60.0, q_true, bias=bias, noise=0.002, seed=1):
        est.update(gyro, accel, None, DT)
    drift = abs(Q.wrap_angle(Q.to_euler(est.quaternion)[2] - yaw0))
    residual = abs(est.gyro_bias[2] - bias[2])
    assert drift < 60.0 * (residual + 1e-4) + 0.1 * DEG


def test_bias_learned_while_moving_without_magnetometer():
    errors = dataclasses.replace(PERFECT_DEVICE, gyro_bias_rads=(0.015, -0.01, 0.012))
    est = EkfEstimator(rate_hz=RATE, rest_min_s=1e9)  # no rest updates: motion only
    data = simulate("tumble", 120.0, errors)
    for gyro, accel, _, _ in data:
        est.update(gyro, accel, None, DT)
    # The board's IMU axes differ from body axes; the bias the filter sees is in body axes.
    from bridge.rotations import DEFAULT_BOARD_ORIENTATION, rotation_matrix

    body_bias = rotation_matrix(DEFAULT_BOARD_ORIENTATION) @ np.array(errors.gyro_bias_rads)
    assert np.abs(est.gyro_bias - body_bias).max() < 0.1 * DEG


def test_tumble_attitude_tracks_truth():
    errors = dataclasses.replace(PERFECT_DEVICE, gyro_bias_rads=(0.01, -0.01, 0.005))
    est = EkfEstimator(rate_hz=RATE, declination_rad=math.radians(DEFAULT_FIELD.declination_deg))
    errs = []
    for gyro, accel, mag, truth in simulate("tumble", 60.0, errors):
        est.update(gyro, accel, mag, DT)
        if truth.time_s > 5.0:
            errs.append(math.degrees(Q.angle_between(est.quaternion, truth.quaternion)))
    assert math.sqrt(np.mean(np.square(errs))) < 0.5


def test_magnetic_disturbance_is_rejected_and_never_tilts():
    q_true = Q.from_euler(0.1, 0.05, 0.8)
    est = EkfEstimator(rate_hz=RATE, declination_rad=math.radians(DEFAULT_FIELD.declination_deg))
    for gyro, accel, mag in still_samples(10.0, q_true, noise=0.001):
        est.update(gyro, accel, mag, DT)
    tilt_before = tilt_error_deg(est.quaternion, q_true)
    # A magnet comes close for 10 s: the field grows and turns.
    offset = np.array([30.0, -20.0, 10.0])
    for gyro, accel, mag in still_samples(10.0, q_true, noise=0.001, seed=2):
        est.update(gyro, accel, mag + offset, DT)
    assert est.mag_disturbed
    assert est.counters["mag_rejected"] > 100
    assert heading_error_deg(est.quaternion, q_true) < 0.5
    assert tilt_error_deg(est.quaternion, q_true) < tilt_before + 0.05
    # It goes away again: the compass is used again and heading stays right.
    for gyro, accel, mag in still_samples(5.0, q_true, noise=0.001, seed=3):
        est.update(gyro, accel, mag, DT)
    assert not est.mag_disturbed
    assert heading_error_deg(est.quaternion, q_true) < 0.5


def test_compass_corrects_heading_only():
    q_true = Q.from_euler(0.2, -0.1, 0.3)
    est = EkfEstimator(
        rate_hz=RATE, mag_gate=1e9, declination_rad=math.radians(DEFAULT_FIELD.declination_deg)
    )
    for gyro, accel, mag in still_samples(5.0, q_true):
        est.update(gyro, accel, mag, DT)
    # A compass that says north is 40 deg elsewhere (same norm and dip: not "disturbed").
    turned = np.array(Q.rotate(Q.from_euler(0, 0, 40 * DEG), DEFAULT_FIELD.ned_ut()))
    m_body = np.array(Q.rotate_inverse(q_true, turned))
    f = np.array(Q.rotate_inverse(q_true, (0.0, 0.0, -G)))
    for _ in range(int(30 * RATE)):
        est.update((0.0, 0.0, 0.0), f, m_body, DT)
        assert tilt_error_deg(est.quaternion, q_true) < 0.01
    assert heading_error_deg(est.quaternion, q_true) > 30  # it did follow the compass


def test_still_position_is_bounded_by_zero_velocity_updates():
    errors = dataclasses.replace(
        PERFECT_DEVICE,
        gyro_noise_density_rads_per_sqrt_hz=0.01 * DEG,
        accel_noise_density_mps2_per_sqrt_hz=300e-6 * G,
        gyro_bias_rads=(0.01, 0.005, -0.008),
    )
    est = EkfEstimator(rate_hz=RATE)
    for gyro, accel, mag, _ in simulate("still", 60.0, errors):
        est.update(gyro, accel, mag, DT)
    assert np.linalg.norm(est.position) < 0.05
    assert np.linalg.norm(est.velocity) < 0.01
    assert est.position_covariance[0, 0] > 0


def test_position_follows_a_push_between_rests():
    # Level device, still 3 s, pushed north at 1 m/s^2 for 1 s, coasting 1 s, braked 1 s.
    est = EkfEstimator(rate_hz=RATE)
    f_level = np.array([0.0, 0.0, -G])
    profile = [(3.0, 0.0), (1.0, 1.0), (1.0, 0.0), (1.0, -1.0)]
    for seconds, a in profile:
        for _ in range(int(seconds * RATE)):
            est.update((0.0, 0.0, 0.0), f_level + np.array([a, 0.0, 0.0]), None, DT)
    # Closed form: 0.5 + 1.0 + 0.5 = 2 m travelled. An IMU alone cannot tell a sustained push
    # from a tilt: the gravity update tilts the estimate a little towards the push, which
    # costs a few percent of the distance.
    assert 1.7 < est.position[0] < 2.05
    assert abs(est.position[1]) < 0.05
    # Still again for 3 s: zero-velocity updates stop it where it is.
    for _ in range(int(3 * RATE)):
        est.update((0.0, 0.0, 0.0), f_level, None, DT)
    assert abs(est.velocity[0]) < 0.01
    stopped = est.position[0]
    for _ in range(int(5 * RATE)):
        est.update((0.0, 0.0, 0.0), f_level, None, DT)
    assert abs(est.position[0] - stopped) < 0.02


def test_bad_input_is_counted_not_fatal():
    est = EkfEstimator(rate_hz=RATE)
    est.update((0.0, 0.0, 0.0), (0.0, 0.0, -G), None, DT)
    est.update((math.nan, 0.0, 0.0), (0.0, 0.0, -G), None, DT)
    est.update((0.0, 0.0, 0.0), (0.0, 0.0, -G), None, -1.0)
    est.update((0.0, 0.0, 0.0), (0.0, 0.0, -G), (math.inf, 0.0, 0.0), DT)
    assert est.counters["rejected_samples"] == 1
    assert est.counters["bad_dt"] == 1
    assert np.isfinite(est.quaternion).all()
    with pytest.raises(ValueError, match="3 components"):
        est.update((0.0, 0.0), (0.0, 0.0, -G), None, DT)


def test_reset_and_estimate_snapshot():
    q_true = Q.from_euler(0.1, 0.0, 0.0)
    est = EkfEstimator(rate_hz=RATE)
    for gyro, accel, mag in still_samples(3.0, q_true):
        est.update(gyro, accel, mag, DT)
    snap = est.estimate(12.5)
    assert snap.time_s == 12.5
    assert snap.attitude_covariance.shape == (3, 3)
    assert snap.velocity_covariance.shape == (3, 3)
    assert snap.flags & EstimatorFlags.AT_REST
    assert math.isfinite(snap.mag_heading_rad)
    est.reset()
    assert est.quaternion == pytest.approx([1.0, 0.0, 0.0, 0.0])
    assert np.all(est.position == 0)


def test_learns_gyro_scale_factors_through_the_lagged_gravity():
    """An uncalibrated MPU-9250 gyro is off by up to 3 % in scale. The default filter finds the
    errors while tumbling; it needs the low-pass memory in the gravity model to get them right,
    and without scale states it cannot follow the attitude as closely."""
    errors = dataclasses.replace(
        PERFECT_DEVICE, gyro_scale_error=(0.02, -0.015, 0.01), gyro_bias_rads=(0.01, 0.0, -0.005)
    )
    data = simulate("tumble", 90.0, errors)
    from bridge.rotations import DEFAULT_BOARD_ORIENTATION, rotation_matrix

    body_scale = np.abs(rotation_matrix(DEFAULT_BOARD_ORIENTATION)) @ np.array(
        errors.gyro_scale_error
    )
    results = {}
    for label, overrides in (
        ("default", {}),
        ("no lag model", {"accel_lag_model": False}),
        ("no scale states", {"initial_scale_std": 0.0}),
    ):
        est = EkfEstimator(
            rate_hz=RATE, declination_rad=math.radians(DEFAULT_FIELD.declination_deg), **overrides
        )
        errs = []
        for gyro, accel, mag, truth in data:
            est.update(gyro, accel, mag, DT)
            if truth.time_s > 60.0:
                errs.append(math.degrees(Q.angle_between(est.quaternion, truth.quaternion)))
        scale_error = np.abs(est.gyro_scale_error - body_scale).max()
        results[label] = (math.sqrt(np.mean(np.square(errs))), scale_error)
    assert results["default"][1] < 0.002
    assert results["no lag model"][1] > 2 * results["default"][1]
    assert results["no scale states"][1] == pytest.approx(0.02)  # stays at 1: the full error
    assert results["default"][0] < 0.5
    assert results["default"][0] < 0.5 * results["no scale states"][0]


def test_slow_start_of_motion_is_not_learned_as_bias():
    """The tumble starts lying still, then picks up smoothly: the first seconds of turning stay
    below any rest threshold on the rate. They must end the rest, not teach the bias."""
    est = EkfEstimator(rate_hz=RATE)
    for gyro, accel, _, _ in simulate("tumble", 8.0, PERFECT_DEVICE):
        est.update(gyro, accel, None, DT)
    assert np.abs(est.gyro_bias).max() < 0.05 * DEG
    assert not est.at_rest


def test_turning_on_the_level_teaches_no_scale_factor():
    """A robot that only turns about the vertical gives gravity nothing to see a scale error by;
    the filter must not take the motion's other errors for one (it did: -0.25 % in 4 minutes,
    growing without bound, with the heading error after it)."""
    data = simulate("smr-square", 240.0, PERFECT_DEVICE)
    results = {}
    for label, overrides in (("default", {}), ("no observability gate", {"scale_min_turn_rad": 0})):
        est = EkfEstimator(
            rate_hz=RATE, declination_rad=math.radians(DEFAULT_FIELD.declination_deg), **overrides
        )
        for gyro, accel, mag, _ in data:
            est.update(gyro, accel, mag, DT)
        results[label] = np.abs(est.gyro_scale_error).max()
    assert results["default"] < 0.0003
    assert results["no observability gate"] > 0.001
