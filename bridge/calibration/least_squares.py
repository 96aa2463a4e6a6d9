"""Nonlinear least squares for the calibration fits: Levenberg-Marquardt and the ellipsoid residual.

``levenberg_marquardt`` is the textbook method (K. Levenberg 1944, D. Marquardt 1963, with
Marquardt's scaling of the damping by diag(J^T J)): solve ``(J^T J + lambda diag(J^T J)) step =
-J^T r``, keep the step and divide lambda by 10 when the cost falls, else multiply it by 10 and
try again. ArduPilot's CompassCalibrator and AccelCalibrator run the same iteration, one step per
scheduler call; here the fits are small (at most 9 parameters, 300 points), so they run to the end
at once. No scipy: numpy only.

``ellipsoid_terms`` is the residual ArduPilot's fits share, ``|S (p - c)| - radius`` for points
``p``, centre ``c`` and a symmetric matrix ``S`` (diag, offdiag = xy, xz, yz), with its partial
derivatives; the compass fits (sphere, ellipsoid) and the accelerometer fit take the columns they
need.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bridge.calibration.model import symmetric

ResidualFunction = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
"""params -> (residuals (n,), Jacobian (n, k)) of the residuals with respect to the params."""


@dataclass(frozen=True)
class LmResult:
    params: np.ndarray
    cost: float
    """Mean of the squared residuals at ``params`` (ArduPilot's ``_fitness`` before the sqrt)."""
    initial_cost: float
    iterations: int
    converged: bool
    """The relative cost change fell below the tolerance (or the residuals reached zero)."""


def levenberg_marquardt(
    fun: ResidualFunction,
    x0: np.ndarray,
    *,
    max_iterations: int = 50,
    initial_lambda: float = 1e-3,
    tolerance: float = 1e-12,
) -> LmResult:
    """Minimise ``mean(r(x)^2)`` from ``x0``; at most ``max_iterations`` Jacobian evaluations.

    Never raises on a bad problem: a singular or non-finite step counts as a failed step (more
    damping), and a non-finite start returns at once with ``converged`` False.
    """
    x = np.array(x0, dtype=float)
    r, jac = fun(x)
    cost = float(np.mean(r * r))
    initial = cost
    lam = initial_lambda
    if not np.isfinite(cost):
        return LmResult(x, cost, initial, 0, False)
    iterations = 0
    converged = cost == 0.0
    while iterations < max_iterations and not converged:
        iterations += 1
        jtj = jac.T @ jac
        jtr = jac.T @ r
        scale = np.diag(jtj).copy()
        scale[scale <= 0.0] = 1.0
        improved = False
        for _ in range(12):  # raise the damping until a step helps (lambda up to 1e9 x)
            try:
                step = np.linalg.solve(jtj + lam * np.diag(scale), -jtr)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            candidate = x + step
            r_new, jac_new = fun(candidate)
            new_cost = float(np.mean(r_new * r_new))
            if np.isfinite(new_cost) and new_cost < cost:
                converged = (cost - new_cost) <= tolerance * max(cost, 1e-300)
                x, r, jac, cost = candidate, r_new, jac_new, new_cost
                lam = max(lam / 10.0, 1e-12)
                improved = True
                break
            lam *= 10.0
        if not improved:
            converged = True  # no step lowers the cost: a minimum, to working precision
    return LmResult(x, cost, initial, iterations, converged)


@dataclass(frozen=True)
class EllipsoidTerms:
    """``length = |S (p - c)|`` per point and its derivatives (each (n, 3))."""

    length: np.ndarray
    d_center: np.ndarray
    d_diag: np.ndarray
    d_offdiag: np.ndarray


def ellipsoid_terms(
    points: np.ndarray, center: np.ndarray, diag: np.ndarray, offdiag: np.ndarray
) -> EllipsoidTerms:
    """|S u| with u = p - c, and its derivatives: d/dc = -S (S u) / |S u| (S symmetric),
    d/d diag_i = (S u)_i u_i / |S u|, d/d offdiag_ij = ((S u)_i u_j + (S u)_j u_i) / |S u|:
    ArduPilot's ``calc_ellipsoid_jacob`` with the sign of our ``- c`` (theirs is ``+ offset``)."""
    s = symmetric(diag, offdiag)
    u = points - center
    su = u @ s  # rows: (S u_k)^T, S symmetric
    length = np.sqrt(np.sum(su * su, axis=1))
    safe = np.where(length > 0.0, length, 1.0)[:, None]
    d_center = -(su @ s) / safe
    d_diag = su * u / safe
    d_offdiag = (
        np.stack(
            [
                su[:, 0] * u[:, 1] + su[:, 1] * u[:, 0],
                su[:, 0] * u[:, 2] + su[:, 2] * u[:, 0],
                su[:, 1] * u[:, 2] + su[:, 2] * u[:, 1],
            ],
            axis=1,
        )
        / safe
    )
    return EllipsoidTerms(length, d_center, d_diag, d_offdiag)
