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

The metric (the dataset's definition; it lives in ``bridge/broad_metric.py``, so that
``imu-bridge estimate --truth`` scores the same way, and is re-exported here): with both
quaternions normalised, the earth-frame error ``q_err = q_est * conj(q_true)``;
``total = 2 acos(|w|)``, ``heading = 2 atan(|z / w|)``, ``inclination = 2 acos(sqrt(w^2 + z^2))``;
RMSE in degrees over the samples where ``movement`` is true, NaN samples ignored. A set's score
is the mean of its trials' RMSEs.

Estimators working in NED convert with ``q_enu = Q_NED2ENU * q_ned``. The sensor frame serves as
the body frame as it is: the metric compares earth-frame attitudes of the same sensor frame, so any
right-handed body frame works.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script: make ``bridge`` importable
    sys.path.insert(0, str(ROOT))

from bridge.broad_metric import (  # noqa: E402  (the metric lives with the bridge; re-exported)
    Q_NED2ENU,
    Rmse,
    error_angles,
    error_quaternion,
    ned_to_enu,
    quat_conjugate,
    quat_multiply,
    quat_normalize,
    rmse,
    yaw_quaternion,
)

__all__ = [
    "FIELDS",
    "Q_NED2ENU",
    "WHERE_TO_GET",
    "Rmse",
    "Trial",
    "error_angles",
    "error_quaternion",
    "load_trial",
    "load_trials",
    "ned_to_enu",
    "quat_conjugate",
    "quat_multiply",
    "quat_normalize",
    "rmse",
    "yaw_quaternion",
]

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
