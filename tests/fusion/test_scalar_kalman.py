"""The per-axis Kalman filter (report eq. 3.6-3.16) against a slow numpy-matrix reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.fusion.scalar_kalman import AxisKalman

NOISE = {
    "q_angle": 1e-5,
    "q_rate": 10.0,
    "q_bias": 1e-7,
    "r_angle": 1e-3,
    "r_rate": 2.5e-5,
    "p0_bias": 0.01,
}


class ReferenceKalman:
    """Eq. 3.6-3.12 written literally with numpy matrices."""

    def __init__(self, angle: float, rate: float) -> None:
        self.x = np.array([angle, rate, 0.0])
        self.p = np.diag([NOISE["r_angle"], NOISE["r_rate"], NOISE["p0_bias"]])
        self.h = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        self.r = np.diag([NOISE["r_angle"], NOISE["r_rate"]])

    def step(self, z_angle: float, z_rate: float, dt: float) -> None:
        a = np.array([[1.0, dt, -dt], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
        q = np.diag([NOISE["q_angle"], NOISE["q_rate"], NOISE["q_bias"]]) * dt
        x_hat = a @ self.x  # (3.6), no control input
        p_hat = a @ self.p @ a.T + q  # (3.7)
        y = np.array([z_angle, z_rate]) - self.h @ x_hat  # (3.8)
        s = self.h @ p_hat @ self.h.T + self.r  # (3.9)
        k = p_hat @ self.h.T @ np.linalg.inv(s)  # (3.10)
        self.x = x_hat + k @ y  # (3.11)
        self.p = (np.eye(3) - k @ self.h) @ p_hat  # (3.12)


def test_matches_matrix_reference() -> None:
    rng = np.random.default_rng(20)
    kf = AxisKalman(**NOISE)
    kf.initialise(0.2, -0.1)
    ref = ReferenceKalman(0.2, -0.1)
    for k in range(3000):
        t = k * 0.005
        z_angle = 0.5 * math.sin(0.7 * t) + rng.normal(0, 0.03)
        z_rate = 0.35 * math.cos(0.7 * t) + 0.02 + rng.normal(0, 0.005)
        dt = 0.005 * rng.uniform(0.5, 1.5)  # jittery dt
        angle = kf.step(z_angle, z_rate, dt)
        ref.step(z_angle, z_rate, dt)
        assert angle == kf.angle
        np.testing.assert_allclose(kf.state, ref.x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(kf.covariance, ref.p, rtol=0, atol=1e-12)
    assert kf.angle_variance == kf.covariance[0, 0]


def test_first_steps_match_reference_with_large_dt() -> None:
    # Far from steady state the off-diagonal terms are large: a stricter check of the algebra.
    kf = AxisKalman(**NOISE)
    kf.initialise(1.0, 0.5)
    ref = ReferenceKalman(1.0, 0.5)
    for dt, za, zr in ((0.5, 1.3, 0.4), (0.1, 1.1, 0.6), (1.0, -0.2, 0.0), (0.01, 0.0, 0.1)):
        kf.step(za, zr, dt)
        ref.step(za, zr, dt)
        np.testing.assert_allclose(kf.state, ref.x, rtol=1e-12, atol=1e-14)
        # P[1,1] ends near r_rate after cancelling q_rate*dt (~5): ~1e-15 absolute is rounding.
        np.testing.assert_allclose(kf.covariance, ref.p, rtol=1e-12, atol=1e-14)


def test_bias_converges_on_constant_rate_offset() -> None:
    rng = np.random.default_rng(21)
    kf = AxisKalman(**NOISE)
    kf.initialise(0.0, 0.0)
    bias = 0.05  # rad/s, angle constant at 0.3 rad
    for _ in range(200 * 30):
        kf.step(0.3 + rng.normal(0, 0.01), bias + rng.normal(0, 0.002), 0.005)
    assert kf.bias == pytest.approx(bias, abs=2e-3)
    assert kf.angle == pytest.approx(0.3, abs=5e-3)


def test_wrapped_angle_crosses_180_without_jump() -> None:
    kf = AxisKalman(**NOISE, wrap=True)
    kf.initialise(math.radians(179.0), 0.0)
    # Accelerometer roll alternates just either side of 180 deg.
    for k in range(2000):
        z = math.radians(179.5 if k % 2 else -179.5)
        angle = kf.step(z, 0.0, 0.005)
        assert abs(abs(angle) - math.pi) < math.radians(1.5)
        assert -math.pi < angle <= math.pi
    # Without wrapping the same data drags the angle through 0: the reason for the option.
    plain = AxisKalman(**NOISE, wrap=False)
    plain.initialise(math.radians(179.0), 0.0)
    for k in range(2000):
        plain.step(math.radians(179.5 if k % 2 else -179.5), 0.0, 0.005)
    assert abs(plain.angle) < math.radians(10.0)


def test_rejects_bad_noise() -> None:
    with pytest.raises(ValueError, match="q_bias"):
        AxisKalman(**{**NOISE, "q_bias": -1.0})
    with pytest.raises(ValueError, match="r_angle"):
        AxisKalman(**{**NOISE, "r_angle": math.nan})
    with pytest.raises(ValueError, match="singular"):
        AxisKalman(**{**NOISE, "r_rate": 0.0})
