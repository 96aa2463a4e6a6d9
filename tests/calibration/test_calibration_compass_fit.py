"""The CompassCalibrator steps on synthetic ellipsoids with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.calibration import geodesic
from bridge.calibration.compass_fit import (
    CompassCollector,
    CompassFitSettings,
    acceptance_angle_rad,
)
from bridge.calibration.model import symmetric
from bridge.records import CalibrationFailure

CENTER = np.array([25.0, -18.0, 32.0])
DISTORTION = symmetric((1.04, 0.96, 1.01), (0.02, -0.015, 0.01))


def directions(n: int, seed: int = 0) -> np.ndarray:
    v = np.random.default_rng(seed).standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def feed(collector: CompassCollector, points: np.ndarray) -> None:
    for p in points:
        collector.add(p)
        if collector.result is not None:
            return


def test_acceptance_angle_is_ardupilots_geodesic_spacing() -> None:
    """theta = acos(cos A / (1 - cos A)) / 2 with A = (4 pi / F + pi) / 3, F = 2 * 300 - 4."""
    a = (4 * math.pi / 596 + math.pi) / 3
    assert acceptance_angle_rad(300) == pytest.approx(
        0.5 * math.acos(math.cos(a) / (1 - math.cos(a)))
    )
    assert math.degrees(acceptance_angle_rad(300)) == pytest.approx(6.3, abs=0.05)


def test_exact_ellipsoid_is_recovered() -> None:
    """Points m = D u r + c: the fit finds c and S proportional to D^-1; scaled to unit
    determinant, S D = det(D)^(1/3) I and the radius is r det(D)^(1/3)."""
    points = CENTER + 50.0 * directions(20000) @ DISTORTION
    c = CompassCollector()
    feed(c, points)
    assert c.result is not None and c.result.failure is CalibrationFailure.NONE, c.result
    r = c.result
    k = np.linalg.det(DISTORTION) ** (1 / 3)
    assert r.center_ut == pytest.approx(CENTER, abs=1e-4)
    s = symmetric(r.diag, r.offdiag)
    assert s @ DISTORTION == pytest.approx(k * np.eye(3), abs=1e-5)
    assert np.linalg.det(s) == pytest.approx(1.0, abs=1e-12)
    assert r.radius_ut == pytest.approx(50.0 * k, rel=1e-6)
    assert r.fitness_mgauss < 1e-3
    report = r.report()
    assert report.offsets_mgauss == pytest.approx(-10 * CENTER, abs=1e-3)
    assert report.field_mgauss == pytest.approx(500.0 * k, rel=1e-6)
    assert c.completion_pct == 100.0
    assert geodesic.count(c.mask) == 80


def test_matches_scipy_on_noisy_samples() -> None:
    """Reference: scipy.optimize.least_squares on the same 300 buffered samples, same model."""
    optimize = pytest.importorskip("scipy.optimize")
    rng = np.random.default_rng(6)
    points = CENTER + 50.0 * directions(20000, 1) @ DISTORTION + rng.normal(0, 0.3, (20000, 3))
    c = CompassCollector()
    feed(c, points)
    assert c.result is not None and not c.result.reason
    buffered = c.samples

    def residual(x: np.ndarray) -> np.ndarray:
        """|S (m - c)| - 1: the radius fixed (S carries the scale), as ArduPilot's last fit."""
        s = symmetric(x[3:6], x[6:9])
        return np.linalg.norm((buffered - x[:3]) @ s, axis=1) - 1.0

    x0 = np.concatenate([buffered.mean(axis=0), [0.02, 0.02, 0.02, 0, 0, 0]])
    ref = optimize.least_squares(residual, x0, xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    k = np.linalg.det(symmetric(ref[3:6], ref[6:9])) ** (1 / 3)
    assert c.result.center_ut == pytest.approx(ref[:3], abs=1e-4)
    assert c.result.diag == pytest.approx(ref[3:6] / k, abs=1e-6)
    assert c.result.offdiag == pytest.approx(ref[6:9] / k, abs=1e-6)
    assert c.result.radius_ut == pytest.approx(1 / k, rel=1e-6)


def test_progress_follows_ardupilots_two_steps() -> None:
    c = CompassCollector()
    points = CENTER + 50.0 * directions(20000, 2) @ DISTORTION
    seen = []
    for p in points:
        if c.add(p):
            seen.append((c.step, c.completion_pct))
        if c.result is not None:
            break
    step_one = [pct for step, pct in seen if step == 1]
    assert step_one[0] == pytest.approx(33.3 / 300)
    assert max(step_one) < 33.3
    step_two = [pct for step, pct in seen[:-1] if step == 2]
    assert step_two[0] == pytest.approx(33.3)  # the add that filled the first buffer
    assert 33.3 < step_two[1] < 35.0
    assert min(step_two) >= 33.3 and max(step_two) < 99.0
    assert seen[-1][1] == 100.0
    assert all(b >= a for a, b in zip([p for _, p in seen], [p for _, p in seen][1:], strict=False))


def test_samples_too_close_together_are_not_kept() -> None:
    """A still device fills nothing: every reading lies within the acceptance distance."""
    c = CompassCollector()
    rng = np.random.default_rng(0)
    still = CENTER + np.array([20.0, 0.0, 40.0])
    kept = sum(c.add(still + rng.normal(0, 0.3, 3)) for _ in range(5000))
    assert kept == 1
    assert c.completion_pct == pytest.approx(33.3 / 300)
    assert not c.add(np.array([math.nan, 0, 0]))


@pytest.mark.parametrize(
    ("radius", "center", "failure", "text"),
    [
        (200.0, CENTER, CalibrationFailure.RADIUS, "the field strength is 2"),
        (14.0, CENTER, CalibrationFailure.RADIUS, "implausible for the Earth (accepted 15..95 uT)"),
        (50.0, np.array([0.0, 300.0, 0.0]), CalibrationFailure.FIT, "the offset y is 300 uT"),
    ],
)
def test_implausible_fits_are_rejected(
    radius: float, center: np.ndarray, failure: CalibrationFailure, text: str
) -> None:
    c = CompassCollector()
    feed(c, center + radius * directions(40000, 3))
    assert c.result is not None
    assert c.result.failure is failure
    assert text in c.result.reason
    assert c.completion_pct == 0.0


def test_a_field_that_changes_while_turning_fails_the_fitness() -> None:
    rng = np.random.default_rng(9)
    u = directions(20000, 4)
    radius = 50.0 + rng.uniform(-4, 4, (20000, 1))  # steel nearby: the strength wanders
    c = CompassCollector(CompassFitSettings(seed=1))
    feed(c, CENTER + radius * u)
    assert c.result is not None
    assert c.result.failure is CalibrationFailure.FIT
    assert "the fitness is" in c.result.reason and "(at most 16)" in c.result.reason
