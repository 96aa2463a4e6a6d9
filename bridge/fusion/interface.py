"""The estimator interface every attitude/position filter implements, and the factory.

An estimator is a pure, deterministic object with no I/O. It is fed one sample at a time:

    est = create_estimator("report2015", rate_hz=200.0)
    est.update(gyro_rads, accel_mps2, mag_or_none, dt_s)
    est.quaternion  # (w, x, y, z), rotates body FRD vectors into NED

gyro in rad/s (body FRD), accel specific force in m/s^2 (body FRD, (0, 0, -g) when level),
mag in any unit (body FRD) or None when the sample has no fresh magnetometer reading, dt in s.
The same object runs live, in replay, in tests and in benchmarks.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from bridge.records import Estimate

Vector = Sequence[float] | np.ndarray


@runtime_checkable
class Estimator(Protocol):
    """What the pipeline, tests and benchmarks rely on."""

    name: str

    def update(self, gyro: Vector, accel: Vector, mag: Vector | None, dt: float) -> None:
        """Advance by one sample of ``dt`` seconds."""

    def reset(self) -> None:
        """Forget everything: attitude, covariances, position, initial heading."""

    @property
    def quaternion(self) -> np.ndarray:
        """(w, x, y, z), body FRD -> NED, unit norm."""

    @property
    def euler(self) -> np.ndarray:
        """(roll, pitch, yaw) in rad, ZYX (yaw-pitch-roll) convention."""

    @property
    def rates(self) -> np.ndarray:
        """Body angular rates in rad/s with the estimated gyro bias removed."""

    @property
    def velocity(self) -> np.ndarray:
        """NED velocity in m/s."""

    @property
    def position(self) -> np.ndarray:
        """NED position in m relative to where the estimator started (or was reset)."""

    @property
    def mag_heading(self) -> float:
        """Latest tilt-compensated magnetic heading in rad (NaN without a magnetometer)."""

    def estimate(self, time_s: float) -> Estimate:
        """A snapshot of the outputs above, stamped ``time_s`` (bridge clock)."""


ESTIMATORS: dict[str, str] = {
    "report2015": "bridge.fusion.report2015:Report2015Estimator",
    "ekf": "bridge.fusion.ekf:EkfEstimator",
}
"""Estimator name -> "module:class". Each class takes ``rate_hz`` and keyword settings."""

DEFAULT_ESTIMATOR = "ekf"


def estimator_names() -> list[str]:
    return sorted(ESTIMATORS)


def create_estimator(name: str, rate_hz: float = 200.0, **settings: object) -> Estimator:
    """Build the estimator called ``name`` for a nominal sample rate of ``rate_hz``.

    Keyword ``settings`` override fields of that estimator's settings dataclass.
    """
    try:
        target = ESTIMATORS[name]
    except KeyError:
        raise ValueError(
            f"unknown estimator {name!r}; expected one of: {', '.join(estimator_names())}"
        ) from None
    module_name, class_name = target.split(":")
    cls: Callable[..., Estimator] = getattr(importlib.import_module(module_name), class_name)
    return cls(rate_hz=rate_hz, **settings)
