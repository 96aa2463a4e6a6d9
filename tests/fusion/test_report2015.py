"""The report2015 estimator: each stage against a closed form, and a synthetic trajectory."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from bridge.fusion import create_estimator
from bridge.fusion.interface import Estimator
from bridge.fusion.report2015 import (
    DEFAULT_REPORT2015_SETTINGS,
    Report2015Estimator,
    Report2015Settings,
)
from bridge.quaternion import angle_between, from_euler, to_euler, wrap_angle
from bridge.records import Estimate, EstimatorFlags

G = 9.80665
DT = 0.005
FIELD_NED = np.array([20.0, 1.5, 45.0])
"""uT, w.r.t. true north: a dipping field whose horizontal part points DECLINATION east."""
DECLINATION = math.atan2(1.5, 20.0)
"""4.3 deg east: magnetic heading = true yaw - DECLINATION."""


def body_from_ned(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R^T for R = Rz(yaw) Ry(pitch) Rx(roll), independent of the code under test."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return (rz @ ry @ rx).T


def still(roll: float, pitch: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """(accel, mag) of a still device at these Euler angles (yaw w.r.t. true north)."""
    r = body_from_ned(roll, pitch, yaw)
    return r @ np.array([0.0, 0.0, -G]), r @ FIELD_NED


def angle_error(a: float, b: float) -> float:
    return abs(wrap_angle(a - b))


# --------------------------------------------------------------------------- interface, settings


def test_factory_and_protocol() -> None:
    est = create_estimator("report2015", rate_hz=100.0, cutoff_hz=0.2)
    assert isinstance(est, Report2015Estimator)
    assert isinstance(est, Estimator)
    assert est.name == "report2015"
    assert est.settings.cutoff_hz == 0.2
    assert est.rate_hz == 100.0


def test_overrides_and_validation() -> None:
    est = Report2015Estimator(truncation=0.2, yaw_reference="initial")
    assert est.settings == dataclasses.replace(
        DEFAULT_REPORT2015_SETTINGS, truncation=0.2, yaw_reference="initial"
    )
    with pytest.raises(ValueError, match=r"unknown report2015 setting.*cutof_hz"):
        Report2015Estimator(cutof_hz=0.1)
    with pytest.raises(ValueError, match="cutoff_hz must be finite and > 0"):
        Report2015Settings(cutoff_hz=0.0)
    with pytest.raises(ValueError, match="truncation must be finite and >= 0"):
        Report2015Settings(truncation=-1.0)
    with pytest.raises(ValueError, match="yaw_reference"):
        Report2015Settings(yaw_reference="south")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="mu must be a number"):
        Report2015Settings(mu="0.01")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rate_hz"):
        Report2015Estimator(rate_hz=0.0)
    assert DEFAULT_REPORT2015_SETTINGS.tau_s == pytest.approx(1 / (2 * math.pi * 0.1))


def test_first_sample_initialises_directly() -> None:
    est = Report2015Estimator()
    accel, mag = still(0.3, -0.2, 2.5)
    est.update((0.0, 0.0, 0.0), accel, mag, DT)
    roll, pitch, yaw = est.euler
    # Roll carries the mu = 0.01 error of eq. 3.2 (pitch != 0), pitch is exact.
    assert roll == pytest.approx(0.3, abs=2e-3)
    assert pitch == pytest.approx(-0.2, abs=1e-12)
    assert yaw == pytest.approx(2.5 - DECLINATION, abs=1e-12)  # magnetic, declination 0
    assert est.mag_heading == pytest.approx(yaw, abs=1e-15)
    assert np.all(est.position == 0.0) and np.all(est.velocity == 0.0)


def test_declination_and_mag_heading() -> None:
    est = Report2015Estimator(declination_rad=DECLINATION)
    accel, mag = still(0.0, 0.0, 1.0)
    est.update((0.0, 0.0, 0.0), accel, mag, DT)
    assert est.mag_heading == pytest.approx(1.0, abs=1e-12)
    assert est.euler[2] == pytest.approx(1.0, abs=1e-12)
    assert math.isnan(Report2015Estimator().mag_heading)


def test_estimate_snapshot() -> None:
    est = Report2015Estimator()
    accel, mag = still(0.1, 0.2, -0.5)
    for _ in range(50):
        est.update(np.zeros(3), accel, mag, DT)
    snap = est.estimate(12.5)
    assert isinstance(snap, Estimate)
    assert snap.time_s == 12.5
    assert to_euler(snap.quaternion) == pytest.approx(tuple(snap.euler_rad), abs=1e-12)
    assert np.linalg.norm(snap.quaternion) == pytest.approx(1.0)
    np.testing.assert_array_equal(snap.euler_rad, est.euler)
    cov = snap.attitude_covariance
    assert cov is not None and cov.shape == (3, 3)
    assert 0 < cov[0, 0] < DEFAULT_REPORT2015_SETTINGS.kalman_r_angle
    assert 0 < cov[1, 1] < DEFAULT_REPORT2015_SETTINGS.kalman_r_angle
    assert math.isnan(cov[2, 2]) and cov[0, 1] == 0.0
    assert snap.velocity_covariance is None and snap.position_covariance is None
    assert snap.flags == EstimatorFlags.INITIALISED | EstimatorFlags.HEADING_FROM_MAG
    assert snap.mag_heading_rad == est.mag_heading


# --------------------------------------------------------------------------- roll/pitch Kalman


def test_kalman_learns_constant_gyro_bias_while_still() -> None:
    rng = np.random.default_rng(30)
    est = Report2015Estimator()
    accel, mag = still(0.0, 0.0, 0.7)
    bias = np.array([0.03, -0.02, 0.0])  # rad/s (1.7 and 1.1 deg/s)
    for _ in range(200 * 20):
        est.update(bias + rng.normal(0, 0.001, 3), accel + rng.normal(0, 0.02, 3), mag, DT)
    np.testing.assert_allclose(est.gyro_bias, bias[:2], atol=5e-4)
    np.testing.assert_allclose(est.rates, [0.0, 0.0, 0.0], atol=3e-3)
    assert abs(est.euler[0]) < math.radians(0.2)
    assert abs(est.euler[1]) < math.radians(0.2)
    # Without the bias states the angle would settle at bias * (accelerometer time constant).
    assert est.euler[2] == pytest.approx(0.7 - DECLINATION, abs=math.radians(0.5))


def test_roll_through_180_stays_continuous() -> None:
    """Upside down, rolling through 180 deg: the Kalman roll must not jump through 0."""
    est = Report2015Estimator()
    rate = 0.5  # rad/s about x
    roll0 = math.radians(170.0)
    previous = None
    for k in range(int(1.0 / DT)):
        roll = wrap_angle(roll0 + rate * k * DT)
        accel, mag = still(roll, 0.0, 0.0)
        est.update((rate, 0.0, 0.0), accel, mag, DT)
        if previous is not None:
            assert angle_error(est.euler[0], previous) < 0.01
        assert angle_error(est.euler[0], roll) < math.radians(1.0)
        previous = est.euler[0]
    assert est.euler[0] < 0  # crossed over to -170 deg


def test_outputs_stay_canonical_when_pitching_over_the_top() -> None:
    """Nose up through 90 deg: the per-axis Euler filters cannot follow (the report's method has
    no answer there), but the outputs stay a valid ZYX triple that matches the quaternion."""
    est = Report2015Estimator()
    rate = 1.0
    saw_internal_overshoot = False
    for k in range(int(0.4 / DT)):
        r_bn = body_from_ned(0.0, math.radians(75.0) + rate * k * DT, 0.0)
        est.update((0.0, rate, 0.0), r_bn @ np.array([0.0, 0.0, -G]), r_bn @ FIELD_NED, DT)
        roll, pitch, yaw = est.euler
        assert -math.pi / 2 <= pitch <= math.pi / 2
        assert -math.pi < roll <= math.pi and -math.pi < yaw <= math.pi
        assert angle_between(from_euler(roll, pitch, yaw), est.quaternion) < 1e-12
        # to_euler of the quaternion gives the same triple (away from exact gimbal lock).
        if abs(pitch) < math.radians(89.9):
            assert to_euler(est.quaternion) == pytest.approx((roll, pitch, yaw), abs=1e-9)
        saw_internal_overshoot |= est.estimate(0.0).euler_rad[1] < est._pitch_kf.angle
    assert saw_internal_overshoot  # the Kalman pitch did pass 90 deg, so the mapping was used


# --------------------------------------------------------------------------- complementary yaw


@pytest.mark.parametrize("mag_every", [1, 2])
def test_heading_step_converges_with_tau(mag_every: int) -> None:
    """A heading step through the low-pass: after tau seconds ~63 % of the step.

    With mag only on every second sample the last heading is reused, so the response is the same.
    """
    est = Report2015Estimator(cutoff_hz=0.1, declination_rad=DECLINATION)
    tau = est.settings.tau_s
    accel, mag0 = still(0.0, 0.0, 0.0)
    est.update(np.zeros(3), accel, mag0, DT)
    assert est.euler[2] == pytest.approx(0.0, abs=1e-12)
    step = math.radians(40.0)
    _, mag1 = still(0.0, 0.0, step)
    n = round(tau / DT)
    for k in range(n):
        est.update(np.zeros(3), accel, mag1 if k % mag_every == 0 else None, DT)
    fraction = est.euler[2] / step
    alpha = tau / (tau + DT)
    assert fraction == pytest.approx(1.0 - alpha**n, abs=1e-12)  # discrete closed form
    assert fraction == pytest.approx(1.0 - math.exp(-1.0), abs=2e-3)  # continuous: 63.2 %


def test_heading_step_across_180_goes_the_short_way() -> None:
    est = Report2015Estimator(declination_rad=DECLINATION)
    accel, mag = still(0.0, 0.0, math.radians(178.0))
    est.update(np.zeros(3), accel, mag, DT)
    _, mag = still(0.0, 0.0, math.radians(-176.0))  # +6 deg across 180
    yaws = []
    for _ in range(int(20 * est.settings.tau_s / DT)):
        est.update(np.zeros(3), accel, mag, DT)
        yaws.append(est.euler[2])
    assert all(abs(y) > math.radians(175.0) for y in yaws)  # never swung through 0
    assert yaws[-1] == pytest.approx(math.radians(-176.0), abs=1e-6)
    steps = np.abs(np.diff(np.unwrap(yaws)))
    assert steps.max() < math.radians(0.05)


def test_yaw_turning_through_180_with_gyro_and_mag() -> None:
    est = Report2015Estimator(declination_rad=DECLINATION)
    rate = 0.8  # rad/s about z
    psi0 = math.radians(150.0)
    for k in range(int(1.5 / DT)):
        psi = wrap_angle(psi0 + rate * k * DT)
        accel, mag = still(0.0, 0.0, psi)
        est.update((0.0, 0.0, rate), accel, mag if k % 2 == 0 else None, DT)
        assert angle_error(est.euler[2], psi) < math.radians(0.5)
        assert -math.pi < est.euler[2] <= math.pi


def test_without_magnetometer_yaw_integrates_gyro() -> None:
    est = Report2015Estimator()
    accel, _ = still(0.0, 0.0, 0.0)
    n = 400
    for _ in range(n):
        est.update((0.0, 0.0, 0.1), accel, None, DT)
    # The first sample only initialises; each later sample adds r dt.
    assert est.euler[2] == pytest.approx(0.1 * DT * (n - 1), abs=1e-12)
    assert math.isnan(est.mag_heading)
    assert not est.estimate(0.0).flags & EstimatorFlags.HEADING_FROM_MAG


def test_first_heading_after_gyro_only_start_initialises_yaw() -> None:
    for reference in ("north", "initial"):
        est = Report2015Estimator(yaw_reference=reference, declination_rad=DECLINATION)
        accel, mag = still(0.0, 0.0, 1.2)
        for _ in range(100):
            est.update((0.0, 0.0, 0.2), accel, None, DT)
        gyro_yaw = 0.2 * DT * 99
        assert est.euler[2] == pytest.approx(gyro_yaw, abs=1e-12)
        est.update((0.0, 0.0, 0.0), accel, mag, DT)
        if reference == "north":
            assert est.euler[2] == pytest.approx(1.2, abs=1e-12)  # jumps to the heading
        else:
            assert est.euler[2] == pytest.approx(gyro_yaw, abs=1e-12)  # stays continuous


def test_yaw_reference_initial_vs_north() -> None:
    ests = {
        ref: Report2015Estimator(yaw_reference=ref, declination_rad=DECLINATION)
        for ref in ("north", "initial")
    }
    psi0, rate = math.radians(60.0), math.radians(30.0)
    n = int(1.0 / DT)
    for k in range(n + 1):
        psi = psi0 + rate * k * DT
        accel, mag = still(0.0, 0.0, psi)
        for est in ests.values():
            est.update((0.0, 0.0, rate), accel, mag, DT)
    assert ests["north"].euler[2] == pytest.approx(math.radians(90.0), abs=math.radians(0.1))
    assert ests["initial"].euler[2] == pytest.approx(math.radians(30.0), abs=math.radians(0.1))
    # mag_heading stays w.r.t. north in both.
    assert ests["initial"].mag_heading == pytest.approx(math.radians(90.0), abs=1e-9)
    assert ests["initial"].estimate(0.0).flags & EstimatorFlags.YAW_RELATIVE


def test_yaw_reference_sets_position_frame() -> None:
    """A forward push at yaw 60 deg moves the position 60 deg east of north with "north" and
    straight ahead ("north" of the start frame) with "initial".

    The push also tilts the accelerometer reading, so the Kalman pitch creeps towards it and the
    speed comes out below 1 m/s * t: the report's known weakness. The direction is exact because
    roll stays 0 and the heading (magnetometer on the first sample only) stays put.
    """
    yaw = math.radians(60.0)
    results = {}
    for ref in ("north", "initial"):
        est = Report2015Estimator(yaw_reference=ref, declination_rad=DECLINATION)
        accel, mag = still(0.0, 0.0, yaw)
        for _ in range(600):  # 3 s still: the Kalman gains settle
            est.update(np.zeros(3), accel, mag, DT)
        for _ in range(100):  # 0.5 s push
            est.update(np.zeros(3), accel + np.array([1.0, 0.0, 0.0]), None, DT)
        results[ref] = est.velocity
    for ref, direction in (("north", yaw), ("initial", 0.0)):
        v = results[ref]
        assert math.atan2(v[1], v[0]) == pytest.approx(direction, abs=1e-9)
        assert 0.2 < math.hypot(v[0], v[1]) < 0.5
        assert v[2] == 0.0


# --------------------------------------------------------------------------- position


def test_still_device_with_noise_below_truncation_does_not_move() -> None:
    rng = np.random.default_rng(31)
    est = Report2015Estimator(truncation=0.1)
    accel, mag = still(0.0, 0.0, 0.3)
    for _ in range(200 * 10):
        noisy = accel + rng.uniform(-0.04, 0.04, 3)  # below ts even after rotation to NED
        est.update(rng.normal(0, 0.002, 3), noisy, mag, DT)
    np.testing.assert_array_equal(est.position, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(est.velocity, [0.0, 0.0, 0.0])
    # The same data without truncation drifts.
    rng = np.random.default_rng(31)
    drift = Report2015Estimator(truncation=0.0)
    for _ in range(200 * 10):
        noisy = accel + rng.uniform(-0.04, 0.04, 3)
        drift.update(rng.normal(0, 0.002, 3), noisy, mag, DT)
    assert np.linalg.norm(drift.position) > 1e-3


def test_vertical_push_integrates_to_half_a_t_squared() -> None:
    """1 m/s^2 upwards (a level lift): tilt stays exact, so NED a = (0, 0, -1) in closed form."""
    est = Report2015Estimator(truncation=0.1)
    level, mag = still(0.0, 0.0, 0.0)
    est.update(np.zeros(3), level, mag, DT)
    a = 1.0
    n = 400  # 2 s
    for _ in range(n):
        est.update(np.zeros(3), (0.0, 0.0, -G - a), mag, DT)
    t = n * DT
    assert est.euler[:2] == pytest.approx([0.0, 0.0], abs=1e-12)
    assert est.velocity[2] == pytest.approx(-a * t, abs=1e-9)
    # Semi-implicit Euler: p = a dt^2 n (n + 1) / 2 = 0.5 a t^2 + 0.5 a dt t.
    assert est.position[2] == pytest.approx(-(0.5 * a * t**2 + 0.5 * a * DT * t), abs=1e-9)
    assert est.position[2] == pytest.approx(-0.5 * a * t**2, rel=DT / t * 1.01)
    assert est.position[:2] == pytest.approx([0.0, 0.0], abs=1e-12)
    # Push ends: acceleration truncated to 0, velocity above ts is kept (coasting).
    p_end = est.position[2]
    for _ in range(200):
        est.update(np.zeros(3), level, mag, DT)
    assert est.velocity[2] == pytest.approx(-a * t, abs=1e-9)
    assert est.position[2] == pytest.approx(p_end - a * t * 1.0, abs=1e-9)


def test_truncation_threshold_per_axis() -> None:
    level, mag = still(0.0, 0.0, 0.0)
    for push, moves in ((0.09, False), (0.11, True)):
        est = Report2015Estimator(truncation=0.1)
        est.update(np.zeros(3), level, mag, DT)
        for _ in range(100):
            est.update(np.zeros(3), (0.0, 0.0, -G - push), mag, DT)
        assert bool(est.velocity[2] != 0.0) is moves
        # A small residual velocity is zeroed once the acceleration stops.
    est = Report2015Estimator(truncation=0.1)
    est.update(np.zeros(3), level, mag, DT)
    for _ in range(10):  # 0.5 m/s^2 for 50 ms -> 0.025 m/s, below ts
        est.update(np.zeros(3), (0.0, 0.0, -G - 0.5), mag, DT)
    assert est.velocity[2] == pytest.approx(-0.025)
    est.update(np.zeros(3), level, mag, DT)
    assert est.velocity[2] == 0.0


# --------------------------------------------------------------------------- reset, bad input


def test_reset_restarts_everything() -> None:
    est = Report2015Estimator(yaw_reference="initial", declination_rad=DECLINATION)
    accel, mag = still(0.2, 0.1, 1.0)
    est.update(np.zeros(3), accel, mag, DT)
    for _ in range(300):
        est.update((0.1, 0.2, 0.3), accel + np.array([0.0, 0.0, -1.0]), mag, DT)
    assert np.linalg.norm(est.position) > 0.01
    est.reset()
    np.testing.assert_array_equal(est.euler, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(est.position, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(est.velocity, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(est.gyro_bias, [0.0, 0.0])
    assert math.isnan(est.mag_heading)
    assert not est.estimate(0.0).flags & EstimatorFlags.INITIALISED
    # Next sample re-initialises as at start: attitude from this sample, new initial heading.
    accel, mag = still(-0.4, 0.3, -2.0)
    est.update(np.zeros(3), accel, mag, DT)
    fresh = Report2015Estimator(yaw_reference="initial", declination_rad=DECLINATION)
    fresh.update(np.zeros(3), accel, mag, DT)
    np.testing.assert_array_equal(est.euler, fresh.euler)
    assert est.euler[2] == 0.0
    assert est.mag_heading == pytest.approx(-2.0, abs=1e-12)
    np.testing.assert_array_equal(
        est.estimate(1.0).attitude_covariance, fresh.estimate(1.0).attitude_covariance
    )


def test_bad_input_is_counted_not_fatal() -> None:
    est = Report2015Estimator(rate_hz=200.0)
    accel, mag = still(0.0, 0.0, 0.0)
    est.update(np.zeros(3), accel, mag, DT)
    before = est.estimate(0.0)
    est.update((math.nan, 0.0, 0.0), accel, mag, DT)
    est.update(np.zeros(3), (0.0, math.inf, 0.0), mag, DT)
    np.testing.assert_array_equal(est.euler, before.euler_rad)
    est.update((0.0, 0.0, 0.1), accel, (math.nan, 1.0, 1.0), DT)
    est.update((0.0, 0.0, 0.1), accel, (0.0, 0.0, 0.0), DT)
    est.update((0.0, 0.0, 0.1), accel, None, math.nan)
    est.update((0.0, 0.0, 0.1), accel, None, 0.0)
    assert est.counters == {"rejected_samples": 2, "rejected_mag": 2, "bad_dt": 2}
    assert all(np.isfinite(est.euler))
    with pytest.raises(ValueError, match="gyro must have 3 components"):
        est.update((0.0, 0.0), accel, None, DT)
    est.reset()
    assert est.counters["rejected_samples"] == 2  # lifetime counts survive reset


# --------------------------------------------------------------------------- synthetic trajectory


def truth_euler(t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Smooth roll/pitch/yaw and their rates; yaw sweeps back and forth across 180 deg."""
    w1, w2, w3 = 2 * math.pi * 0.2, 2 * math.pi * 0.13, 2 * math.pi * 0.05
    roll = 0.35 * math.sin(w1 * t)
    pitch = 0.25 * math.sin(w2 * t + 1.0)
    yaw = math.pi - 0.3 + 1.2 * math.sin(w3 * t)
    rates = (
        0.35 * w1 * math.cos(w1 * t),
        0.25 * w2 * math.cos(w2 * t + 1.0),
        1.2 * w3 * math.cos(w3 * t),
    )
    return (roll, pitch, yaw), rates


def test_tracks_a_smooth_noise_free_rotation() -> None:
    est = Report2015Estimator(declination_rad=DECLINATION)
    roll_err, pitch_err, yaw_err, att_err = [], [], [], []
    for k in range(int(40.0 / DT)):
        t = k * DT
        (roll, pitch, yaw), (droll, dpitch, dyaw) = truth_euler(t)
        # Body rates from Euler rates (inverse of the Euler kinematics).
        p = droll - dyaw * math.sin(pitch)
        q = dpitch * math.cos(roll) + dyaw * math.sin(roll) * math.cos(pitch)
        r = -dpitch * math.sin(roll) + dyaw * math.cos(roll) * math.cos(pitch)
        accel, mag = still(roll, pitch, yaw)
        est.update((p, q, r), accel, mag if k % 2 == 0 else None, DT)
        e_roll, e_pitch, e_yaw = est.euler
        roll_err.append(angle_error(e_roll, roll))
        pitch_err.append(angle_error(e_pitch, pitch))
        yaw_err.append(angle_error(e_yaw, yaw))
        att_err.append(angle_between(est.quaternion, from_euler(roll, pitch, yaw)))
    # Required: roll/pitch within 1 deg, yaw within 2 deg; measured ~0.05 deg, so check 0.5.
    assert max(roll_err) < math.radians(0.5)
    assert max(pitch_err) < math.radians(0.5)
    assert max(yaw_err) < math.radians(0.5)
    assert max(att_err) < math.radians(0.5)
