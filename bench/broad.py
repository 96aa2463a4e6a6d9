"""BROAD trials and the dataset's own error metric, vectorised with numpy.

BROAD (Berlin Robust Orientation Estimation Assessment Dataset; D. Laidig, M. Caruso, A. Cereatti,
T. Seel, Data 6(7), 2021; CC BY 4.0) pairs IMU recordings with optical ground truth. Each trial is
one ``.npz`` file (see bench/README.md for converting the dataset's ``.mat`` files) with:

- ``imu_gyr`` (N, 3) rad/s, ``imu_acc`` (N, 3) m/s^2 (specific force), ``imu_mag`` (N, 3) uT, all
  in the IMU's own sensor frame;
- ``opt_quat`` (N, 4) w, x, y, z: the optical truth, rotating sensor-frame vectors into an ENU
  earth frame aligned with the IMU's magnetic ENU frame; NaN where the markers were lost;
- ``movement`` (N,) bool: the motion phases the errors are scored over;
- ``sampling_rate``: Hz (285.714 for the published trials).

The metric (the dataset's definition): with both quaternions normalised, the earth-frame error
``q_err = q_est * conj(q_true)``; ``total = 2 acos(|w|)``, ``heading = 2 atan(|z / w|)``,
``inclination = 2 acos(sqrt(w^2 + z^2))``; RMSE in degrees over the samples where ``movement`` is
true, NaN samples ignored. A set's score is the mean of its trials' RMSEs.

Estimators working in NED convert with ``q_enu = Q_NED2ENU * q_ned``. The sensor frame serves as
the body frame as it is: the metric compares earth-frame attitudes of the same sensor frame, so any
right-handed body frame works.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

Q_NED2ENU = np.array([0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0])
"""Rotates NED vectors into ENU (swap north/east, negate down): q_enu = Q_NED2ENU * q_ned."""

FIELDS = ("imu_gyr", "imu_acc", "imu_mag", "opt_quat", "movement", "sampling_rate")
"""The arrays every trial file holds."""

WHERE_TO_GET = (
    "the BROAD dataset (Laidig et al. 2021, CC BY 4.0), converted to .npz as described in "
    "bench/README"
)


@dataclass(frozen=True)
class Trial:
    """One BROAD trial. Arrays are float64 (movement bool), C-contiguous, N rows each."""

    name: str
    gyr: np.ndarray
    """(N, 3) rad/s, sensor frame."""
    acc: np.ndarray
    """(N, 3) m/s^2 specific force, sensor frame."""
    mag: np.ndarray
    """(N, 3) uT, sensor frame."""
    opt_quat: np.ndarray
    """(N, 4) w, x, y, z, sensor -> ENU; NaN rows where the optical truth is missing."""
    movement: np.ndarray
    """(N,) bool: samples the errors are scored over."""
    rate_hz: float

    def __len__(self) -> int:
        return len(self.gyr)

    def head(self, fraction: float) -> Trial:
        """The first ``fraction`` (0 < fraction <= 1) of the trial, for quick runs."""
        if not 0.0 < fraction <= 1.0:
            raise ValueError(f"fraction must be in (0, 1], got {fraction!r}")
        n = max(1, round(len(self) * fraction))
        return Trial(
            self.name,
            self.gyr[:n],
            self.acc[:n],
            self.mag[:n],
            self.opt_quat[:n],
            self.movement[:n],
            self.rate_hz,
        )


def load_trial(path: str | Path) -> Trial:
    """Read one trial ``.npz``; ValueError naming the file and the problem when it is malformed."""
    path = Path(path)
    with np.load(path) as data:
        missing = [k for k in FIELDS if k not in data.files]
        if missing:
            raise ValueError(
                f"{path}: missing field(s) {', '.join(missing)}; a BROAD trial file holds "
                f"{', '.join(FIELDS)}"
            )
        arrays = {k: np.asarray(data[k]) for k in FIELDS}
    n = len(arrays["imu_gyr"])
    for key, width in (("imu_gyr", 3), ("imu_acc", 3), ("imu_mag", 3), ("opt_quat", 4)):
        shape = arrays[key].shape
        if shape != (n, width):
            raise ValueError(f"{path}: {key} has shape {shape}, expected ({n}, {width})")
    movement = arrays["movement"].reshape(-1)
    if movement.shape != (n,):
        raise ValueError(f"{path}: movement has {movement.size} values, expected {n}")
    if movement.dtype != bool and not np.isin(movement, (0, 1)).all():
        raise ValueError(f"{path}: movement must be boolean (0/1), got dtype {movement.dtype}")
    rate = arrays["sampling_rate"]
    if rate.size != 1 or not (math.isfinite(float(rate.reshape(-1)[0])) and rate > 0):
        raise ValueError(f"{path}: sampling_rate must be one positive number, got {rate!r}")
    return Trial(
        name=path.stem,
        gyr=np.ascontiguousarray(arrays["imu_gyr"], dtype=float),
        acc=np.ascontiguousarray(arrays["imu_acc"], dtype=float),
        mag=np.ascontiguousarray(arrays["imu_mag"], dtype=float),
        opt_quat=np.ascontiguousarray(arrays["opt_quat"], dtype=float),
        movement=movement.astype(bool),
        rate_hz=float(rate.reshape(-1)[0]),
    )


def load_trials(folder: str | Path) -> list[Trial]:
    """Every ``*.npz`` trial in ``folder``, sorted by file name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"no BROAD folder at {folder}; it should hold {WHERE_TO_GET}")
    files = sorted(folder.glob("*.npz"))
    if not files:
        raise FileNotFoundError(f"no .npz trials in {folder}; it should hold {WHERE_TO_GET}")
    return [load_trial(f) for f in files]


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
