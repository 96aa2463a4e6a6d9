"""An estimator over recorded samples: the calibration and estimator stages, offline.

Each sample goes through ``Calibrator.apply`` (the calibration in ``settings``; the identity
changes nothing) and then ``update(gyro, accel, mag_or_None, dt)`` and ``estimate(time_s)``,
exactly as ``bridge.pipeline`` calls them live. The estimates can be written as the same CSV a
replay writes (``bridge.estimate_csv``), and, for a BROAD trial, scored against the optical
reference with the dataset's metric (``bridge.broad_metric``, as ``bench/accuracy.py`` does).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bridge.broad_metric import Rmse, ned_to_enu, rmse
from bridge.calibration.model import Calibrator
from bridge.estimate_csv import EstimateCsvWriter
from bridge.fusion.interface import create_estimator
from bridge.records import Estimate, ImuSample
from bridge.settings import DEFAULT_PIPELINE_SETTINGS, PipelineSettings

DEFAULT_RATE_HZ = 200.0
"""The estimator's nominal rate when the data gives none (a CSV of one sample)."""


@dataclass(frozen=True)
class EstimateRun:
    """The estimates of one run, one per sample, and the body -> NED quaternions as (N, 4)."""

    estimates: list[Estimate]
    quaternions_ned: np.ndarray

    def rmse_against(self, truth_enu: np.ndarray, mask: np.ndarray | None) -> Rmse:
        """The dataset's RMSE (degrees) against a sensor -> ENU truth over ``mask``'s rows."""
        return rmse(ned_to_enu(self.quaternions_ned), truth_enu, mask)


def run_estimator(
    samples: Sequence[ImuSample],
    settings: PipelineSettings = DEFAULT_PIPELINE_SETTINGS,
    rate_hz: float = DEFAULT_RATE_HZ,
) -> EstimateRun:
    """``settings.estimator`` (with its settings, built for ``rate_hz``) over ``samples``,
    after ``settings.calibration``. The samples are not changed (each is copied first)."""
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        rate_hz = DEFAULT_RATE_HZ
    estimator = create_estimator(
        settings.estimator, rate_hz=rate_hz, settings=settings.estimator_settings
    )
    calibrator = Calibrator(settings.calibration)
    estimates: list[Estimate] = []
    quaternions = np.empty((len(samples), 4))
    for i, raw in enumerate(samples):
        sample = calibrator.apply(dataclasses.replace(raw))
        estimator.update(sample.gyro_rads, sample.accel_mps2, sample.mag_ut, sample.dt_s)
        estimate = estimator.estimate(sample.time_s)
        estimates.append(estimate)
        quaternions[i] = estimate.quaternion
    return EstimateRun(estimates, quaternions)


def write_estimates(run: EstimateRun, path: str | os.PathLike[str]) -> int:
    """The estimates as an estimate CSV (``bridge.estimate_csv``); returns the rows written."""
    with open(os.fspath(path), "w", encoding="utf-8", newline="") as fh:
        writer = EstimateCsvWriter(fh)
        for estimate in run.estimates:
            writer.write(estimate)
        return writer.rows
