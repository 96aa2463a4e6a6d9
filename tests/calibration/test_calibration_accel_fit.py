"""The six-position fit against closed forms, orientation checks and their messages."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.calibration.accel_fit import (
    POSITION_DIRECTIONS,
    SIX_POSITIONS,
    closest_position,
    fit_six_position,
    level_trim,
    position_problem,
    prompt,
    simple_offsets,
)
from bridge.calibration.model import symmetric
from bridge.records import STANDARD_GRAVITY_MPS2, AccelPosition

G = STANDARD_GRAVITY_MPS2


def readings(response: np.ndarray, offset: np.ndarray, tilts_rad: dict | None = None) -> dict:
    """What a sensor a_raw = M f + o reads in the six positions; ``tilts`` turn a position's true
    gravity by a small rotation vector."""
    out = {}
    for p in SIX_POSITIONS:
        f = G * POSITION_DIRECTIONS[p]
        if tilts_rad and p in tilts_rad:
            v = np.asarray(tilts_rad[p])
            angle = float(np.linalg.norm(v))
            k = v / angle
            c, s = math.cos(angle), math.sin(angle)
            f = f * c + np.cross(k, f) * s + k * (k @ f) * (1 - c)  # Rodrigues
        out[p] = response @ f + offset
    return out


def test_axis_aligned_case_equals_the_closed_form() -> None:
    """Per axis: offset = (a+ + a-) / 2, scale = 2 g / (a+ - a-) (with no cross-axis terms)."""
    d = np.array([1.02, 0.97, 1.01])
    o = np.array([0.3, -0.2, 0.5])
    means = readings(np.diag(d), o)
    fit = fit_six_position(means, fit_misalignment=False)
    plus = {0: AccelPosition.NOSEUP, 1: AccelPosition.LEFT, 2: AccelPosition.BACK}
    minus = {0: AccelPosition.NOSEDOWN, 1: AccelPosition.RIGHT, 2: AccelPosition.LEVEL}
    for i in range(3):
        a_plus, a_minus = means[plus[i]][i], means[minus[i]][i]
        assert fit.offset_mps2[i] == pytest.approx((a_plus + a_minus) / 2, abs=1e-12)
        assert fit.scale[i] == pytest.approx(2 * G / (a_plus - a_minus), rel=1e-12)
    assert fit.offdiag == (0.0, 0.0, 0.0)
    assert fit.residual_mps2 < 1e-12


def test_symmetric_misalignment_is_recovered_exactly() -> None:
    response = symmetric((1.02, 0.97, 1.01), (0.015, -0.01, 0.02))
    o = np.array([0.3, -0.2, 0.5])
    fit = fit_six_position(readings(response, o))
    a_true = np.linalg.inv(response)
    assert fit.offset_mps2 == pytest.approx(o, abs=1e-9)
    assert fit.scale == pytest.approx(np.diag(a_true), rel=1e-9)
    assert fit.offdiag == pytest.approx([a_true[0, 1], a_true[0, 2], a_true[1, 2]], abs=1e-9)
    assert fit.misalignment_residual_deg < 1e-6
    assert fit.problem() is None


def test_offsets_and_scales_do_not_depend_on_how_squarely_the_positions_were_held() -> None:
    """Magnitudes are rotation-invariant: 3 deg tilts leave offsets and scales exact; only the
    misalignment terms (which assume square positions) and their residual see them."""
    rng = np.random.default_rng(1)
    tilts = {p: rng.normal(0, math.radians(2.0), 3) for p in SIX_POSITIONS}
    d = np.array([1.02, 0.97, 1.01])
    o = np.array([0.3, -0.2, 0.5])
    means = readings(np.diag(d), o, tilts)
    fit = fit_six_position(means, fit_misalignment=False)
    assert fit.offset_mps2 == pytest.approx(o, abs=1e-9)
    assert fit.scale == pytest.approx(1 / d, rel=1e-9)
    assert fit.misalignment_residual_deg > 1.0
    with_terms = fit_six_position(means)
    assert max(abs(v) for v in with_terms.offdiag) > 0.005  # tilt read as misalignment
    assert with_terms.offset_mps2 == pytest.approx(o, abs=0.03)


def test_fit_matches_scipy_on_noisy_readings() -> None:
    """Reference: scipy.optimize.least_squares on the same magnitude equations."""
    optimize = pytest.importorskip("scipy.optimize")
    rng = np.random.default_rng(4)
    means = {
        p: v + rng.normal(0, 0.01, 3)
        for p, v in readings(np.diag([1.03, 0.98, 1.0]), np.array([0.4, 0.1, -0.3])).items()
    }
    fit = fit_six_position(means, fit_misalignment=False)
    a = np.array([means[p] for p in SIX_POSITIONS])
    ref = optimize.least_squares(
        lambda x: np.linalg.norm((a - x[:3]) * x[3:], axis=1) - G,
        np.array([0, 0, 0, 1, 1, 1.0]),
        xtol=1e-15,
        ftol=1e-15,
    )
    assert fit.offset_mps2 == pytest.approx(ref.x[:3], abs=1e-9)
    assert fit.scale == pytest.approx(ref.x[3:], rel=1e-9)


def test_missing_positions_are_named() -> None:
    means = readings(np.eye(3), np.zeros(3))
    del means[AccelPosition.NOSEUP]
    with pytest.raises(ValueError, match="missing NOSEUP"):
        fit_six_position(means)


def test_checks_follow_ardupilots_limits() -> None:
    bad = fit_six_position(readings(np.diag([1.5, 1.0, 1.0]), np.zeros(3)))
    assert bad.problem() == "accelerometer scale x 0.667 is outside 0.8..1.2"
    far = fit_six_position(readings(np.eye(3), np.array([0.0, 11.0, 0.0])))
    assert far.problem() == "accelerometer offset y 11.00 m/s^2 is beyond 1 g"


def test_wrong_orientations_are_named() -> None:
    right = G * POSITION_DIRECTIONS[AccelPosition.RIGHT]
    assert position_problem(AccelPosition.LEFT, right) == (
        "the vehicle is on its RIGHT side, expected on its LEFT side"
    )
    assert position_problem(AccelPosition.LEVEL, G * POSITION_DIRECTIONS[AccelPosition.BACK]) == (
        "the vehicle is on its BACK, expected level"
    )
    halfway = G * (
        POSITION_DIRECTIONS[AccelPosition.LEVEL] + POSITION_DIRECTIONS[AccelPosition.LEFT]
    )
    assert position_problem(AccelPosition.LEVEL, halfway) == (
        "the vehicle is 45 deg away from level (at most 20 deg)"
    )
    tilted = np.array([0.0, G * math.sin(math.radians(19)), -G * math.cos(math.radians(19))])
    assert position_problem(AccelPosition.LEVEL, tilted) is None
    assert closest_position(right) == (AccelPosition.RIGHT, pytest.approx(0.0))


def test_prompts_are_ardupilots() -> None:
    assert [prompt(p) for p in SIX_POSITIONS] == [
        "Place vehicle level and press any key.",
        "Place vehicle on its LEFT side and press any key.",
        "Place vehicle on its RIGHT side and press any key.",
        "Place vehicle nose DOWN and press any key.",
        "Place vehicle nose UP and press any key.",
        "Place vehicle on its BACK and press any key.",
    ]


def test_level_trim_inverts_a_known_tilt() -> None:
    """A vehicle with roll r and pitch p reads f = Rx(r)^T Ry(p)^T (0, 0, -g); the trim is (r, p),
    and the model's trim matrix turns f back onto (0, 0, -g)."""
    from bridge.calibration.model import CalibrationSet

    for roll, pitch in ((0.03, -0.02), (-0.1, 0.15), (0.0, 0.0)):
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        f = G * np.array([sp, -cp * sr, -cp * cr])
        assert level_trim(f) == pytest.approx((roll, pitch), abs=1e-12)
        trim = CalibrationSet(level_trim_rad=(roll, pitch)).trim_matrix()
        assert trim @ f == pytest.approx([0, 0, -G], abs=1e-12)


def test_simple_offsets_are_the_mean_less_gravity() -> None:
    assert simple_offsets(np.array([0.1, -0.2, -9.5])) == pytest.approx((0.1, -0.2, G - 9.5))
