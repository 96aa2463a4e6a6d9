"""Magnetometer calibration by minimum and maximum per axis: the 2015 report's method.

The report (section 3.1, and its ``mag_calib`` command) turns the magnetometer about all three
axes to find "the range of values earth's magnetic field has in all possible orientations". Per
axis, the hard-iron offset is the middle of the range, ``(max + min) / 2``, and the scale makes
every axis' half range equal: ``diag_i = r / r_i`` with ``r_i = (max_i - min_i) / 2`` and ``r``
their geometric mean (so the diagonal has unit determinant, as the ellipsoid fit's S). No
off-diagonal soft iron: the method cannot see it.

The extremes of an axis are only reached when the field points along it, so the collection is
complete when the centred field has pointed within ``direction_tolerance_deg`` of each of
+x, -x, +y, -y, +z and -z (checked against the final centre before finishing; a 10 deg miss
shortens that axis' range by 1.5 %), and every axis' half range is at least ``field_min_ut``
(else a still device's noise would "reach" every direction around its own centre). The
plausibility checks are the ellipsoid fit's (field strength, offset size), so a magnet nearby
fails here too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bridge.calibration import geodesic
from bridge.calibration.compass_fit import MGAUSS_PER_UT, CompassResult
from bridge.records import CalibrationFailure

_AXES = np.vstack([np.eye(3), -np.eye(3)])
"""+x, +y, +z, -x, -y, -z."""
AXIS_NAMES = ("+x", "+y", "+z", "-x", "-y", "-z")


@dataclass(frozen=True)
class MinMaxSettings:
    direction_tolerance_deg: float = 10.0
    field_min_ut: float = 15.0
    field_max_ut: float = 95.0
    offset_max_ut: float = 180.0
    """The same limits as ``CompassFitSettings`` (ArduPilot's)."""


DEFAULT_MINMAX_SETTINGS = MinMaxSettings()


class MinMaxCollector:
    """Tracks each axis' minimum and maximum and how close the field came to each axis."""

    def __init__(self, settings: MinMaxSettings = DEFAULT_MINMAX_SETTINGS) -> None:
        self.settings = settings
        self.low = np.full(3, math.inf)
        self.high = np.full(3, -math.inf)
        self._samples: list[np.ndarray] = []
        self._best_cos = np.full(6, -1.0)
        self._cos_needed = math.cos(math.radians(settings.direction_tolerance_deg))
        self.mask = bytes(geodesic.MASK_BYTES)

    @property
    def count(self) -> int:
        return len(self._samples)

    def center(self) -> np.ndarray:
        return (self.high + self.low) / 2.0 if self._samples else np.zeros(3)

    def half_ranges(self) -> np.ndarray:
        return (self.high - self.low) / 2.0 if self._samples else np.zeros(3)

    def add(self, mag_ut: np.ndarray) -> None:
        m = np.array(mag_ut, dtype=float)  # a copy: the caller may calibrate it in place
        if not (m.shape == (3,) and np.all(np.isfinite(m))):
            return
        self._samples.append(m)
        self.low = np.minimum(self.low, m)
        self.high = np.maximum(self.high, m)
        u = m - self.center()
        norm = float(np.linalg.norm(u))
        if norm > 0.0:
            self._best_cos = np.maximum(self._best_cos, _AXES @ u / norm)
            section = geodesic.sections(u[None, :])[0]
            if section >= 0:
                mask = bytearray(self.mask)
                mask[section // 8] |= 1 << (section % 8)
                self.mask = bytes(mask)

    def missing_directions(self) -> list[str]:
        """The axis directions the centred field has not yet come near (against the current
        centre: exact, over every sample so far)."""
        if not self._samples:
            return list(AXIS_NAMES)
        u = np.array(self._samples) - self.center()
        norms = np.linalg.norm(u, axis=1)
        ok = norms > 0
        cosines = (u[ok] @ _AXES.T) / norms[ok, None] if ok.any() else np.full((1, 6), -1.0)
        self._best_cos = cosines.max(axis=0)
        self.mask = geodesic.mask(u[ok])
        # A still device's noise points every way around its own centre: an axis counts only
        # once its range is that of a plausible field.
        small = np.tile(self.half_ranges() < self.settings.field_min_ut, 2)
        return [
            n
            for n, c, tiny in zip(AXIS_NAMES, self._best_cos, small, strict=True)
            if c < self._cos_needed or tiny
        ]

    @property
    def completion_pct(self) -> float:
        """Mean over the six directions of how far each has come (angle 90 deg -> 0, within
        the tolerance -> 1), capped at 99 until ``missing_directions`` is empty."""
        angles = np.degrees(np.arccos(np.clip(self._best_cos, -1.0, 1.0)))
        tol = self.settings.direction_tolerance_deg
        parts = np.clip((90.0 - angles) / (90.0 - tol), 0.0, 1.0)
        return float(min(99.0, 100.0 * parts.mean()))

    def result(self) -> CompassResult:
        """Offsets and per-axis scales from the extremes, judged for plausibility."""
        s = self.settings
        center = self.center()
        half = self.half_ranges()
        radius = float(np.prod(half) ** (1.0 / 3.0)) if np.all(half > 0) else 0.0
        diag = radius / half if radius > 0 else np.ones(3)
        corrected = (np.array(self._samples) - center) * diag
        residual = np.linalg.norm(corrected, axis=1) - radius
        fitness = MGAUSS_PER_UT * float(np.sqrt(np.mean(residual**2)))
        failure, reason = CalibrationFailure.NONE, ""
        if not s.field_min_ut < radius < s.field_max_ut:
            failure = CalibrationFailure.RADIUS
            reason = (
                f"the field strength is {radius:.0f} uT, implausible for the Earth (accepted "
                f"{s.field_min_ut:.0f}..{s.field_max_ut:.0f} uT): a magnet or steel nearby?"
            )
        elif not np.all(np.abs(center) < s.offset_max_ut):
            failure = CalibrationFailure.FIT
            reason = (
                f"the offsets {np.round(center).tolist()} uT exceed {s.offset_max_ut:.0f} uT: a "
                "magnet or magnetised part next to the sensor?"
            )
        return CompassResult(
            center_ut=(float(center[0]), float(center[1]), float(center[2])),
            diag=(float(diag[0]), float(diag[1]), float(diag[2])),
            offdiag=(0.0, 0.0, 0.0),
            radius_ut=radius,
            fitness_mgauss=fitness,
            failure=failure,
            reason=reason,
        )
