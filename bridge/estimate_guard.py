"""Keeps a non-finite estimate from ever being published.

A NaN that slips into an estimator (a corrupted state, a bias gone NaN) would otherwise freeze
or poison every message built from it. ``guarded_update`` runs one update and, when the output
is not finite or the estimator fails on its own state, resets the estimator and gives it the
sample afresh; if even a fresh estimator cannot take the sample, the reset state is returned.
The caller reports the reset (warning, AHRS unhealthy).
"""

from __future__ import annotations

import logging

import numpy as np

from bridge.fusion.interface import Estimator
from bridge.records import ImuSample

log = logging.getLogger(__name__)

_FAILURES = (ValueError, ArithmeticError, np.linalg.LinAlgError)
"""What an estimator raises on a state gone non-finite (normalising a NaN quaternion...)."""


def _update(estimator: Estimator, sample: ImuSample, dt_s: float) -> bool:
    """One update; whether the estimator's outputs are still finite (``outputs_finite``, the
    same test as ``finite`` on an estimate, without building one)."""
    try:
        estimator.update(sample.gyro_rads, sample.accel_mps2, sample.mag_ut, dt_s)
        return estimator.outputs_finite
    except _FAILURES as exc:
        log.warning("estimator failed: %s", exc)
        return False


def guarded_update(estimator: Estimator, sample: ImuSample, dt_s: float) -> bool:
    """Update with ``sample``; whether the estimator had to be reset to keep its outputs
    finite. Its ``estimate`` is finite afterwards, whenever it is taken."""
    if _update(estimator, sample, dt_s):
        return False
    estimator.reset()
    if not _update(estimator, sample, dt_s):
        estimator.reset()  # this sample breaks even a fresh estimator: the reset state stands
    return True
