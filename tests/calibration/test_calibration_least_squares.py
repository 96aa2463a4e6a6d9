"""Levenberg-Marquardt and the ellipsoid residual, against closed forms and finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.calibration.least_squares import ellipsoid_terms, levenberg_marquardt


def test_rosenbrock_reaches_its_known_minimum() -> None:
    """r = (10 (y - x^2), 1 - x): the minimum is (1, 1) with zero cost, from a far start."""

    def fun(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, y = p
        return np.array([10 * (y - x * x), 1 - x]), np.array([[-20 * x, 10.0], [-1.0, 0.0]])

    fit = levenberg_marquardt(fun, np.array([-1.2, 1.0]), max_iterations=200)
    assert fit.params == pytest.approx([1.0, 1.0], abs=1e-8)
    assert fit.cost < 1e-16
    assert fit.converged
    assert fit.initial_cost > 1.0


def test_linear_problem_is_solved_like_the_normal_equations() -> None:
    rng = np.random.default_rng(3)
    a = rng.standard_normal((40, 4))
    b = rng.standard_normal(40)

    def fun(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return a @ x - b, a

    fit = levenberg_marquardt(fun, np.zeros(4))
    expected, *_ = np.linalg.lstsq(a, b, rcond=None)
    assert fit.params == pytest.approx(expected, abs=1e-9)


def test_non_finite_start_returns_without_raising() -> None:
    def fun(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.array([math.nan]), np.array([[1.0]])

    fit = levenberg_marquardt(fun, np.array([0.0]))
    assert not fit.converged
    assert fit.iterations == 0


def slow_length(p: np.ndarray, c: np.ndarray, d: np.ndarray, o: np.ndarray) -> float:
    s = np.array([[d[0], o[0], o[1]], [o[0], d[1], o[2]], [o[1], o[2], d[2]]])
    return float(np.linalg.norm(s @ (p - c)))


def test_ellipsoid_derivatives_match_finite_differences() -> None:
    rng = np.random.default_rng(5)
    points = rng.normal(0, 30, (7, 3))
    c = np.array([3.0, -4.0, 5.0])
    d = np.array([1.05, 0.97, 1.01])
    o = np.array([0.02, -0.03, 0.01])
    t = ellipsoid_terms(points, c, d, o)
    h = 1e-6
    for k, p in enumerate(points):
        assert t.length[k] == pytest.approx(slow_length(p, c, d, o), rel=1e-12)
        for name, base, got in (("c", c, t.d_center), ("d", d, t.d_diag), ("o", o, t.d_offdiag)):
            for i in range(3):
                plus, minus = base.copy(), base.copy()
                plus[i] += h
                minus[i] -= h
                args_p = {"c": c, "d": d, "o": o} | {name: plus}
                args_m = {"c": c, "d": d, "o": o} | {name: minus}
                numeric = (slow_length(p, **args_p) - slow_length(p, **args_m)) / (2 * h)
                assert got[k, i] == pytest.approx(numeric, rel=1e-6, abs=1e-8), (name, i)


def algebraic_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Closed form: |p|^2 = 2 c . p + (r^2 - |c|^2) is linear in (c, r^2 - |c|^2)."""
    a = np.hstack([2 * points, np.ones((len(points), 1))])
    sol, *_ = np.linalg.lstsq(a, np.sum(points**2, axis=1), rcond=None)
    c = sol[:3]
    return c, math.sqrt(sol[3] + c @ c)


def test_sphere_fit_by_lm_matches_the_closed_form_on_exact_data() -> None:
    rng = np.random.default_rng(8)
    u = rng.standard_normal((200, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    points = np.array([12.0, -30.0, 7.0]) + 48.0 * u
    c_ref, r_ref = algebraic_sphere(points)
    assert c_ref == pytest.approx([12.0, -30.0, 7.0], abs=1e-9)

    def fun(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = ellipsoid_terms(points, x[1:], np.ones(3), np.zeros(3))
        return t.length - x[0], np.hstack([-np.ones((len(points), 1)), t.d_center])

    fit = levenberg_marquardt(fun, np.concatenate([[20.0], points.mean(axis=0)]))
    assert fit.params[0] == pytest.approx(r_ref, rel=1e-9)
    assert fit.params[1:] == pytest.approx(c_ref, abs=1e-7)
