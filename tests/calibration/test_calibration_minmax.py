"""The 2015 report's min/max method on synthetic fields with known extremes."""

from __future__ import annotations

import numpy as np
import pytest

from bridge.calibration.compass_minmax import MinMaxCollector, MinMaxSettings
from bridge.records import CalibrationFailure


def axis_aligned(center: np.ndarray, half: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    u = np.random.default_rng(seed).standard_normal((n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    extremes = np.vstack([np.eye(3), -np.eye(3)])  # the field along each axis, both ways
    return center + np.vstack([u, extremes]) * half


def test_extremes_give_the_middle_and_equal_half_ranges() -> None:
    center = np.array([25.0, -18.0, 32.0])
    half = np.array([52.0, 48.0, 50.0])
    c = MinMaxCollector()
    for m in axis_aligned(center, half, 3000):
        c.add(m)
    assert c.missing_directions() == []
    r = c.result()
    assert r.center_ut == pytest.approx(center, abs=1e-12)
    k = float(np.prod(half)) ** (1 / 3)
    assert r.diag == pytest.approx(k / half, rel=1e-12)
    assert r.radius_ut == pytest.approx(k, rel=1e-12)
    assert r.offdiag == (0.0, 0.0, 0.0)
    assert r.failure is CalibrationFailure.NONE and r.reason == ""
    # The corrected points of an axis-aligned ellipsoid lie on the sphere exactly.
    assert r.fitness_mgauss < 1e-9


def test_directions_never_reached_are_named() -> None:
    c = MinMaxCollector()
    u = np.random.default_rng(1).standard_normal((2000, 3))
    u[:, 2] = np.abs(u[:, 2]) + 0.5  # never pointing down
    for m in 40.0 * u / np.linalg.norm(u, axis=1, keepdims=True):
        c.add(m)
    missing = c.missing_directions()
    assert "-z" in missing and "+z" not in missing
    assert c.completion_pct < 99.0


def test_completion_is_capped_until_every_direction_is_reached() -> None:
    c = MinMaxCollector(MinMaxSettings(direction_tolerance_deg=10.0))
    for m in axis_aligned(np.zeros(3), np.full(3, 50.0), 500):
        c.add(m)
    assert c.missing_directions() == []
    assert c.completion_pct == 99.0


def test_a_magnet_nearby_is_rejected() -> None:
    big = MinMaxCollector()
    for m in axis_aligned(np.zeros(3), np.full(3, 200.0), 500):
        big.add(m)
    assert big.result().failure is CalibrationFailure.RADIUS
    assert "the field strength is 200 uT, implausible for the Earth" in big.result().reason
    stuck = MinMaxCollector()
    for m in axis_aligned(np.array([0.0, 250.0, 0.0]), np.full(3, 50.0), 500):
        stuck.add(m)
    assert stuck.result().failure is CalibrationFailure.FIT
    assert "exceed 180 uT" in stuck.result().reason
