"""Gyro bias from a still window, and its temperature slope when the temperature spans enough.

Still, the gyro reads only its bias and noise, so the bias is the mean (as ArduPilot's and the
2015 report's gyro calibrations take it). The MPU-9250's bias also moves with the die
temperature (by up to 0.24 deg/s/degC in the spec, typically 0.01-0.03), which matters while
the board warms up after power-on. When the window's temperatures span at least
``MIN_TEMPERATURE_SPAN_C``, the bias is fitted as a straight line in temperature, per axis:
``bias(T) = bias + coeff * (T - T_ref)`` with ``T_ref`` the window's mean temperature (where the
line is best known), least squares.

Why 3 degC: the slope's error is about the bias change *not* caused by temperature over the
window, divided by the span. Warming by a few degrees takes minutes, over which the bias
instability moves the bias by about 0.01-0.03 deg/s (the default simulated device's random walk,
0.001 deg/s/sqrt(s), gives 0.02 deg/s over 400 s). Over a narrower span that makes the slope's
error as large as a typical coefficient, and extrapolating a wrong slope to the temperatures
of a later flight does more harm than leaving it out. The white noise hardly matters in
comparison: its contribution is ``sigma / (sqrt(n) * std(T))``, 0.0003 deg/s/degC for 0.1 deg/s
per sample, 10 000 samples over 3 degC.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Vec3 = tuple[float, float, float]

MIN_TEMPERATURE_SPAN_C = 3.0


@dataclass(frozen=True)
class GyroBiasFit:
    bias_rads: Vec3
    """The bias at ``reference_temperature_c`` (body frame, rad/s)."""
    temp_coeff_rads_per_degc: Vec3 | None
    """The fitted slope, or None when the temperature did not span enough (or is unknown)."""
    reference_temperature_c: float
    """The window's mean temperature; NaN when the samples carry none."""
    temperature_span_c: float
    noise_rads: Vec3
    """Standard deviation per axis about the fit: the gyro's noise when it was really still."""
    samples: int


def _vec(v: np.ndarray) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def fit_gyro_bias(
    gyro_rads: np.ndarray,
    temperature_c: np.ndarray,
    min_span_c: float = MIN_TEMPERATURE_SPAN_C,
) -> GyroBiasFit:
    """Fit ``gyro_rads`` (n, 3) of a still device, with the die temperature of each sample
    (n,; NaN where unknown). Raises ValueError for an empty window."""
    gyro = np.asarray(gyro_rads, dtype=float)
    temperature = np.asarray(temperature_c, dtype=float)
    if gyro.ndim != 2 or gyro.shape[1] != 3 or len(gyro) == 0:
        raise ValueError(f"expected (n, 3) gyro samples with n > 0, got shape {gyro.shape}")
    if temperature.shape != (len(gyro),):
        raise ValueError(f"expected {len(gyro)} temperatures, got shape {temperature.shape}")
    mean = gyro.mean(axis=0)
    known = np.isfinite(temperature)
    if not known.all():
        residual = gyro - mean
        return GyroBiasFit(_vec(mean), None, math.nan, 0.0, _vec(residual.std(axis=0)), len(gyro))
    t_ref = float(temperature.mean())
    span = float(temperature.max() - temperature.min())
    if span < min_span_c:
        return GyroBiasFit(
            _vec(mean), None, t_ref, span, _vec((gyro - mean).std(axis=0)), len(gyro)
        )
    dt = temperature - t_ref
    coeff = (dt @ (gyro - mean)) / float(dt @ dt)
    residual = gyro - mean - np.outer(dt, coeff)
    return GyroBiasFit(_vec(mean), _vec(coeff), t_ref, span, _vec(residual.std(axis=0)), len(gyro))
