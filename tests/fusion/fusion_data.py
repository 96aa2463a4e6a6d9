"""Seeded estimator input from the simulator, shared by the estimator contract and pin tests.

The board is the simulator's default MPU-9250 with its accelerometer and compass calibrated and
its gyro not (bias, scale errors, noise, bias drift left in), as in the README's simulator table,
so rest detection, bias and scale-factor learning and the compass all take part.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Sequence

import numpy as np

from bridge.sim import DEFAULT_DEVICE_ERRORS, Mpu9250Model, SimulatedImu, create_scenario
from bridge.units import UnitConverter

RATE_HZ = 200.0
DT_S = 1.0 / RATE_HZ

CALIBRATED_BOARD = dataclasses.replace(
    DEFAULT_DEVICE_ERRORS,
    accel_offset_mps2=(0.0, 0.0, 0.0),
    accel_scale_error=(0.0, 0.0, 0.0),
    mag_hard_iron_ut=(0.0, 0.0, 0.0),
    mag_soft_iron=(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
)
"""The default simulated errors with the accelerometer and magnetometer calibrated away."""

Sample = tuple[np.ndarray, np.ndarray, "np.ndarray | None"]
"""(gyro rad/s, accel m/s^2, mag uT or None when the AK8963 had no fresh reading), body FRD."""


def simulated_samples(scenario: str, seconds: float, seed: int = 0) -> list[Sample]:
    """``seconds`` of ``scenario`` at 200 Hz through the sensor model and the units stage."""
    model = Mpu9250Model(CALIBRATED_BOARD, seed=seed)
    imu = SimulatedImu(create_scenario(scenario, seed), model, RATE_HZ)
    units = UnitConverter()
    units.set_device_info(imu.info)
    out: list[Sample] = []
    for _ in range(round(seconds * RATE_HZ)):
        raw, truth = imu.next_sample()
        s = units.convert(raw, truth.time_s, DT_S)
        out.append((s.gyro_rads, s.accel_mps2, s.mag_ut))
    return out


def digest(samples: Sequence[Sample]) -> str:
    """SHA-256 of the samples' exact bits: tells a changed input from a changed estimator."""
    h = hashlib.sha256()
    for gyro, accel, mag in samples:
        h.update(np.asarray(gyro, dtype=float).tobytes())
        h.update(np.asarray(accel, dtype=float).tobytes())
        h.update(b"-" if mag is None else np.asarray(mag, dtype=float).tobytes())
    return h.hexdigest()
