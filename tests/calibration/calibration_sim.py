"""Shared pieces of the calibration tests: the simulated person (``bench/calibration_operator``),
the true body-frame calibration of a simulated device (``bench/calibration``, read only in
assertions), and synthetic samples."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.calibration import Truth, soft_iron_error, true_calibration  # noqa: E402
from bench.calibration_operator import (  # noqa: E402
    POSES_DEG,
    Operator,
    run_gyro_scale,
    run_six_position,
)
from bridge.records import ImuSample  # noqa: E402

__all__ = [
    "POSES_DEG",
    "Operator",
    "Truth",
    "run_gyro_scale",
    "run_six_position",
    "sample",
    "soft_iron_error",
    "true_calibration",
]


def sample(
    t: float,
    gyro: tuple[float, float, float] = (0.0, 0.0, 0.0),
    accel: tuple[float, float, float] = (0.0, 0.0, -9.80665),
    mag: tuple[float, float, float] | None = (20.0, 0.0, 40.0),
    dt: float = 0.005,
    temperature: float = math.nan,
) -> ImuSample:
    """A hand-made body-frame sample."""
    return ImuSample(
        time_s=t,
        dt_s=dt,
        gyro_rads=np.array(gyro, dtype=float),
        accel_mps2=np.array(accel, dtype=float),
        mag_ut=None if mag is None else np.array(mag, dtype=float),
        temperature_c=temperature,
    )
