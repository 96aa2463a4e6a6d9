"""Motion helpers: the analytic truth against the numeric one, S-curves.

The quaternion conventions the simulator builds on are checked in tests/test_quaternion.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge import quaternion as qm
from bridge.sim.earth import GRAVITY_MPS2
from bridge.sim.motion import SCurve, truth_from_euler, truth_from_pose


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
        return np.array(qm.from_euler(*angles(t)[0])), np.array(position(t)[0])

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
