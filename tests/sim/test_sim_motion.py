"""Motion helpers: quaternion conventions, the analytic truth against the numeric one, S-curves."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.sim.earth import GRAVITY_MPS2
from bridge.sim.motion import (
    SCurve,
    euler_to_quat,
    quat_angle_between,
    quat_conjugate,
    quat_from_rotation_vector,
    quat_multiply,
    quat_to_euler,
    quat_to_rotation_matrix,
    quat_to_rotation_vector,
    truth_from_euler,
    truth_from_pose,
)


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_euler_quaternion_matches_the_product_of_axis_rotations() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        roll, pitch, yaw = rng.uniform(-3, 3, size=3)
        expected = _rz(yaw) @ _ry(pitch) @ _rx(roll)
        q = euler_to_quat(roll, pitch, yaw)
        assert np.linalg.norm(q) == pytest.approx(1.0)
        np.testing.assert_allclose(quat_to_rotation_matrix(q), expected, atol=1e-12)


def test_quat_to_euler_round_trips_away_from_gimbal_lock() -> None:
    rng = np.random.default_rng(4)
    for _ in range(50):
        angles = (rng.uniform(-3.1, 3.1), rng.uniform(-1.5, 1.5), rng.uniform(-3.1, 3.1))
        np.testing.assert_allclose(quat_to_euler(euler_to_quat(*angles)), angles, atol=1e-9)


def test_quaternion_product_composes_rotations() -> None:
    a = euler_to_quat(0.3, -0.2, 1.1)
    b = euler_to_quat(-1.0, 0.4, 0.2)
    np.testing.assert_allclose(
        quat_to_rotation_matrix(quat_multiply(a, b)),
        quat_to_rotation_matrix(a) @ quat_to_rotation_matrix(b),
        atol=1e-12,
    )
    np.testing.assert_allclose(quat_multiply(a, quat_conjugate(a)), [1, 0, 0, 0], atol=1e-12)


def test_rotation_vector_round_trip_and_angle() -> None:
    rv = np.array([0.4, -1.2, 0.7])
    q = quat_from_rotation_vector(rv)
    np.testing.assert_allclose(quat_to_rotation_vector(q), rv, atol=1e-12)
    np.testing.assert_allclose(quat_to_rotation_vector(-q), rv, atol=1e-12)
    assert quat_angle_between(q, np.array([1.0, 0, 0, 0])) == pytest.approx(np.linalg.norm(rv))
    assert quat_angle_between(q, -q) == pytest.approx(0.0, abs=1e-7)


def test_level_and_still_reads_minus_g_on_z() -> None:
    truth = truth_from_euler(0.0, (0, 0, 0.7), (0, 0, 0), (1, 2, 0), (0, 0, 0), (0, 0, 0))
    np.testing.assert_allclose(truth.specific_force_mps2, [0, 0, -GRAVITY_MPS2], atol=1e-12)
    # Nose up 90 deg: gravity along the body x axis, forward reads +g.
    truth = truth_from_euler(0.0, (0, math.pi / 2, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0))
    np.testing.assert_allclose(truth.specific_force_mps2, [GRAVITY_MPS2, 0, 0], atol=1e-12)


def test_analytic_truth_matches_finite_differences_of_the_pose() -> None:
    """A pose with everything moving at once: the closed-form rates and specific force must agree
    with the slow numeric derivation from the pose alone."""

    def angles(t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        return (
            (1.3 * math.sin(0.7 * t), 2.0 * math.sin(0.4 * t + 1), 0.5 * t + math.cos(t)),
            (0.91 * math.cos(0.7 * t), 0.8 * math.cos(0.4 * t + 1), 0.5 - math.sin(t)),
        )

    def position(t: float) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        return (
            (math.sin(t), t * t, 0.1 * math.cos(2 * t)),
            (math.cos(t), 2 * t, -0.2 * math.sin(2 * t)),
            (-math.sin(t), 2.0, -0.4 * math.cos(2 * t)),
        )

    def pose(t: float) -> tuple[np.ndarray, np.ndarray]:
        return euler_to_quat(*angles(t)[0]), np.array(position(t)[0])

    for t in np.linspace(0.0, 12.0, 25):
        e, de = angles(t)
        p, v, a = position(t)
        analytic = truth_from_euler(t, e, de, p, v, a)
        numeric = truth_from_pose(pose, t)
        np.testing.assert_allclose(analytic.quaternion, numeric.quaternion, atol=1e-12)
        np.testing.assert_allclose(
            analytic.angular_velocity_rads, numeric.angular_velocity_rads, atol=2e-6
        )
        np.testing.assert_allclose(analytic.velocity_mps, numeric.velocity_mps, atol=2e-6)
        np.testing.assert_allclose(analytic.acceleration_mps2, numeric.acceleration_mps2, atol=2e-6)
        np.testing.assert_allclose(
            analytic.specific_force_mps2, numeric.specific_force_mps2, atol=2e-6
        )


def test_scurve_endpoints_and_distance() -> None:
    c = SCurve(1.2, 0.3, 1.5)
    assert c.peak_speed == 0.3
    assert c.duration_s == pytest.approx(1.2 / 0.3 + 1.5)
    assert c.at(0.0) == (0.0, 0.0, 0.0)
    assert c.at(c.duration_s) == (1.2, 0.0, 0.0)
    assert c.at(-1.0) == (0.0, 0.0, 0.0)
    assert c.at(c.duration_s + 1.0) == (1.2, 0.0, 0.0)
    # Peak acceleration 1.5 v / T in the middle of the ramp.
    assert c.at(0.75)[2] == pytest.approx(1.5 * 0.3 / 1.5)


def test_scurve_too_short_for_cruise_lowers_the_peak() -> None:
    c = SCurve(0.1, 0.3, 1.5)
    assert c.peak_speed == pytest.approx(0.1 / 1.5)
    assert c.cruise_s == pytest.approx(0.0)
    assert c.at(c.duration_s / 2)[0] == pytest.approx(0.05)


@pytest.mark.parametrize("curve", [SCurve(1.2, 0.3, 1.5), SCurve(math.pi, 1.0, 0.75)])
def test_scurve_is_continuous_and_integrates_consistently(curve: SCurve) -> None:
    """Travel, speed and acceleration have no jumps (checked on a fine grid and at the phase
    boundaries), and integrating the acceleration twice gives the travel (reference: Simpson)."""
    h = 1e-4
    ts = np.arange(0.0, curve.duration_s + h, h)
    s, v, a = np.array([curve.at(t) for t in ts]).T
    jerk_max = 6.0 * curve.peak_speed / curve.ramp_s**2
    assert np.abs(np.diff(a)).max() <= jerk_max * h * 1.001
    assert np.abs(np.diff(v)).max() <= np.abs(a).max() * h * 1.001
    for boundary in (curve.ramp_s, curve.duration_s - curve.ramp_s):
        left = np.array(curve.at(boundary - 1e-9))
        right = np.array(curve.at(boundary + 1e-9))
        np.testing.assert_allclose(left, right, atol=1e-6)
    # Trapezoid-integrate v and a on the grid.
    np.testing.assert_allclose(
        np.concatenate(([0], np.cumsum((v[1:] + v[:-1]) / 2) * h)), s, atol=1e-6
    )
    np.testing.assert_allclose(
        np.concatenate(([0], np.cumsum((a[1:] + a[:-1]) / 2) * h)), v, atol=1e-6
    )


def test_scurve_rejects_nonsense() -> None:
    with pytest.raises(ValueError, match="positive distance"):
        SCurve(0.0, 0.3, 1.5)
    with pytest.raises(ValueError, match="positive distance"):
        SCurve(1.0, -0.3, 1.5)
