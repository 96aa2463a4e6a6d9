"""The BROAD dataset's attitude error metric and the quaternion helpers it needs, vectorised.

BROAD (Berlin Robust Orientation Estimation Assessment Dataset; D. Laidig, M. Caruso, A. Cereatti,
T. Seel, Data 6(7), 2021; CC BY 4.0) scores an estimate against its optical truth so: with both
quaternions normalised, the earth-frame error ``q_err = q_est * conj(q_true)``;
``total = 2 acos(|w|)``, ``heading = 2 atan(|z / w|)``, ``inclination = 2 acos(sqrt(w^2 + z^2))``;
RMSE in degrees over the samples where ``movement`` is true, NaN samples ignored. A set's score
is the mean of its trials' RMSEs.

The truth rotates sensor-frame vectors into ENU; the bridge's estimators give body -> NED, so
they are compared as ``q_enu = Q_NED2ENU * q_ned``. The sensor frame serves as the body frame as
it is: the metric compares earth-frame attitudes of the same sensor frame, so any right-handed
body frame works. ``imu-bridge estimate TRIAL.npz --truth`` and ``bench/accuracy.py`` both score
with this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Q_NED2ENU = np.array([0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0])
"""Rotates NED vectors into ENU (swap north/east, negate down): q_enu = Q_NED2ENU * q_ned."""


# --- quaternions, vectorised over rows -----------------------------------------------------------


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product row by row; either side may be a single (4,) quaternion."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions; rows of zero length become NaN (no attitude), never a division error."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0.0, q / np.where(n > 0.0, n, 1.0), np.nan)


def ned_to_enu(q_ned: np.ndarray) -> np.ndarray:
    """Body -> NED quaternions as body -> ENU quaternions of the same attitude."""
    return quat_multiply(Q_NED2ENU, q_ned)


def yaw_quaternion(angle_rad: float) -> np.ndarray:
    """Rotation by ``angle_rad`` about the earth's z axis (counter-clockwise seen from +z)."""
    return np.array([math.cos(0.5 * angle_rad), 0.0, 0.0, math.sin(0.5 * angle_rad)])


# --- the metric ----------------------------------------------------------------------------------


def error_quaternion(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """Earth-frame error q_est * conj(q_true), both normalised first, result normalised."""
    return quat_normalize(
        quat_multiply(quat_normalize(q_est), quat_conjugate(quat_normalize(q_true)))
    )


def error_angles(
    q_est: np.ndarray, q_true: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-sample (total, heading, inclination) errors in rad; NaN where either input is NaN.

    ``heading = 2 atan(|z / w|)`` is computed as ``2 atan2(|z|, |w|)``: the same angle, and
    defined (pi) when w = 0.
    """
    e = error_quaternion(q_est, q_true)
    w = e[..., 0]
    z = e[..., 3]
    total = 2.0 * np.arccos(np.clip(np.abs(w), 0.0, 1.0))
    heading = 2.0 * np.arctan2(np.abs(z), np.abs(w))
    inclination = 2.0 * np.arccos(np.clip(np.sqrt(w * w + z * z), 0.0, 1.0))
    return total, heading, inclination


@dataclass(frozen=True)
class Rmse:
    """Root-mean-square attitude errors in degrees (NaN when no sample could be scored)."""

    total_deg: float
    heading_deg: float
    inclination_deg: float


def _rms_deg(angles_rad: np.ndarray) -> float:
    finite = angles_rad[np.isfinite(angles_rad)]
    if finite.size == 0:
        return math.nan
    return math.degrees(math.sqrt(float(np.mean(finite * finite))))


def rmse(q_est: np.ndarray, q_true: np.ndarray, mask: np.ndarray | None = None) -> Rmse:
    """RMSE in degrees of the three error angles over the rows where ``mask`` is true (all rows
    when None), ignoring rows where the truth or the estimate is NaN."""
    total, heading, inclination = error_angles(q_est, q_true)
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != total.shape:
            raise ValueError(f"mask has shape {mask.shape}, expected {total.shape}")
        total, heading, inclination = total[mask], heading[mask], inclination[mask]
    return Rmse(_rms_deg(total), _rms_deg(heading), _rms_deg(inclination))
