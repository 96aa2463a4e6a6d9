"""The gyro bias fit: the mean, and the temperature line when the span allows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.calibration.gyro_bias import MIN_TEMPERATURE_SPAN_C, fit_gyro_bias


def test_exact_line_is_recovered() -> None:
    t = np.linspace(24.0, 32.0, 500)
    bias = np.array([0.01, -0.02, 0.005])
    coeff = np.array([1e-4, -2e-4, 3e-5])
    t_ref = float(t.mean())
    gyro = bias + np.outer(t - t_ref, coeff)
    fit = fit_gyro_bias(gyro, t)
    assert fit.bias_rads == pytest.approx(bias, abs=1e-15)
    assert fit.temp_coeff_rads_per_degc == pytest.approx(coeff, rel=1e-9)
    assert fit.reference_temperature_c == pytest.approx(t_ref)
    assert fit.temperature_span_c == pytest.approx(8.0)
    assert fit.noise_rads == pytest.approx((0, 0, 0), abs=1e-15)


def test_noisy_line_matches_numpy_polyfit_per_axis() -> None:
    """Reference: a plain degree-1 polynomial fit of each axis against temperature."""
    rng = np.random.default_rng(2)
    t = 25.0 + 6.0 * (1 - np.exp(-np.linspace(0, 3, 3000)))
    gyro = rng.normal(0, 0.002, (3000, 3)) + np.outer(t, [2e-4, -1e-4, 5e-5]) + [0.02, 0.0, -0.01]
    fit = fit_gyro_bias(gyro, t)
    assert fit.temp_coeff_rads_per_degc is not None
    t_ref = fit.reference_temperature_c
    for axis in range(3):
        slope, intercept = np.polyfit(t, gyro[:, axis], 1)
        assert fit.temp_coeff_rads_per_degc[axis] == pytest.approx(slope, rel=1e-9)
        assert fit.bias_rads[axis] == pytest.approx(intercept + slope * t_ref, abs=1e-12)
        assert fit.noise_rads[axis] == pytest.approx(0.002, rel=0.05)


def test_too_narrow_a_span_gives_the_mean_and_no_slope() -> None:
    t = np.linspace(25.0, 25.0 + MIN_TEMPERATURE_SPAN_C - 0.1, 100)
    gyro = np.outer(t, [1e-3, 0, 0])
    fit = fit_gyro_bias(gyro, t)
    assert fit.temp_coeff_rads_per_degc is None
    assert fit.bias_rads == pytest.approx(gyro.mean(axis=0))
    assert fit.reference_temperature_c == pytest.approx(t.mean())


def test_no_temperature_gives_the_mean_and_no_reference() -> None:
    gyro = np.tile([0.1, 0.2, 0.3], (10, 1))
    fit = fit_gyro_bias(gyro, np.full(10, math.nan))
    assert fit.bias_rads == pytest.approx((0.1, 0.2, 0.3))
    assert fit.temp_coeff_rads_per_degc is None
    assert math.isnan(fit.reference_temperature_c)


@pytest.mark.parametrize(
    ("gyro", "temperature", "message"),
    [
        (np.zeros((0, 3)), np.zeros(0), "n > 0"),
        (np.zeros((4, 2)), np.zeros(4), r"shape \(4, 2\)"),
        (np.zeros((4, 3)), np.zeros(3), "expected 4 temperatures"),
    ],
)
def test_bad_windows_are_explained(gyro: np.ndarray, temperature: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        fit_gyro_bias(gyro, temperature)
