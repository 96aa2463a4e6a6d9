"""The estimator interface every attitude/position filter implements, and the factory.

An estimator is a pure, deterministic object with no I/O. It is fed one sample at a time:

    est = create_estimator("report2015", rate_hz=200.0)
    est.update(gyro_rads, accel_mps2, mag_or_none, dt_s)
    est.quaternion  # (w, x, y, z), rotates body FRD vectors into NED

gyro in rad/s (body FRD), accel specific force in m/s^2 (body FRD, (0, 0, -g) when level),
mag in any unit (body FRD) or None when the sample has no fresh magnetometer reading, dt in s.
The same object runs live, in replay, in tests and in benchmarks.

Bad input is never a crash: a sample with a non-finite gyro or accelerometer value is ignored
(state unchanged), an unusable dt is replaced by ``1 / rate_hz``, and each case is counted in
``counters``. ``get_state``/``set_state`` snapshot and restore everything the outputs depend on,
so a replay can rewind: after ``set_state(s)`` the estimator continues exactly as it did from
the moment ``s`` was taken.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from bridge.records import Estimate, EstimatorFlags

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

    @property
    def flags(self) -> EstimatorFlags:
        """What the estimator knows about its own state (bits it does not model stay 0).

        Cheap enough to read after every ``update`` (well under a microsecond for the ``ekf``),
        so a caller can watch the bits change without taking a whole ``estimate``; always equal
        to the ``flags`` of an ``estimate`` taken at the same moment."""

    @property
    def outputs_finite(self) -> bool:
        """The attitude, rates, velocity and position an ``estimate`` taken now would carry are
        all finite (what the estimate guard checks), without building it: cheap enough to ask
        after every ``update`` while ``estimate`` is taken only when a message needs it."""

    @property
    def counters(self) -> Mapping[str, int]:
        """Bad-input and event counts since construction (``reset`` keeps them), by name; a
        read-only copy, so it can be kept and compared with a later one. Every estimator counts
        ``rejected_samples`` (non-finite gyro or accelerometer: sample ignored) and ``bad_dt``
        (dt not usable: ``1 / rate_hz`` used instead); the rest are its own."""

    def estimate(self, time_s: float) -> Estimate:
        """A snapshot of the outputs above, stamped ``time_s`` (bridge clock), with ``flags``.

        The values are exactly those the properties give at that moment; the arrays are the
        snapshot's own (writing to them changes neither the estimator nor another snapshot).
        Nothing is computed ahead for it in ``update``, so a caller that publishes at a lower
        rate than it updates should call it only when a message needs it, and read ``flags``
        in between."""

    def get_state(self) -> Any:
        """A deep copy of the whole filter state (the estimator's own state dataclass, counters
        included), independent of the live object: later updates do not change it, and it can be
        restored many times."""

    def set_state(self, state: Any) -> None:
        """Restore a ``get_state`` snapshot of an estimator of the same class and settings; from
        then on the outputs are exactly those the original produced after the snapshot. The
        snapshot is copied in, so it stays usable. TypeError for another estimator's state."""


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
