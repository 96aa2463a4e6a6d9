"""The before/after check: |a| at rest against g, and the spread of |m| while rotating against
0 %, so the person sees that a calibration worked.

"Before" is measured while the calibration runs (the bridge publishes with the calibration in
force until the new one is applied). "After" is what the same readings give with the new
calibration, read back from the bridge's parameters and applied as their metadata describes
(``bridge/parameters.json``: a = T A (a_raw - INS_ACCOFFS), m = T S (m_raw + COMPASS_OFS), T the
AHRS_TRIM rotation), and, once the device is still or turning again, what it reads live.
The accelerometer's "after" over the six positions is the fit's residual: the RMS of |a| - g.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from tui.calibration_motion import STANDARD_GRAVITY_MPS2

ACCEL_PARAMS = tuple(
    f"{p}_{a}" for p in ("INS_ACCOFFS", "INS_ACCSCAL", "INS_ACCODI") for a in "XYZ"
)
MAG_PARAMS = tuple(f"{p}_{a}" for p in ("COMPASS_OFS", "COMPASS_DIA", "COMPASS_ODI") for a in "XYZ")
TRIM_PARAMS = ("AHRS_TRIM_X", "AHRS_TRIM_Y")
CHECK_PARAMS = ACCEL_PARAMS + MAG_PARAMS + TRIM_PARAMS
MIN_SAMPLES = 20
"""Readings needed before a statistic is shown."""
ACCEL_GOOD_MPS2 = 0.05
"""|a| at rest within this of g reads as good (the bridge's fit accepts 0.1 as its residual)."""
MAG_GOOD_PCT = 2.0
"""A spread of |m| below this reads as good (a calibrated AK8963 turns within about 1 %)."""
KEEP = 3000
"""Readings kept per statistic (a minute at 50 Hz)."""


def _symmetric(d: Iterable[float], o: Iterable[float]) -> np.ndarray:
    (dx, dy, dz), (xy, xz, yz) = tuple(d), tuple(o)
    return np.array([[dx, xy, xz], [xy, dy, yz], [xz, yz, dz]], dtype=float)


def _trim(roll: float, pitch: float) -> np.ndarray:
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    return ry @ rx


@dataclass(frozen=True)
class SensorCalibration:
    """The accelerometer and compass corrections in force, from the bridge's parameters."""

    accel_offset: np.ndarray
    accel_matrix: np.ndarray
    mag_offset_ut: np.ndarray
    """The hard iron in uT, subtracted (COMPASS_OFS is its negative, in mGauss)."""
    mag_matrix: np.ndarray

    @staticmethod
    def from_params(values: Mapping[str, float]) -> SensorCalibration | None:
        """None until every parameter of ``CHECK_PARAMS`` is known."""
        if any(name not in values for name in CHECK_PARAMS):
            return None
        v = values
        trim = _trim(v["AHRS_TRIM_X"], v["AHRS_TRIM_Y"])

        def three(prefix: str) -> list[float]:
            return [v[f"{prefix}_{a}"] for a in "XYZ"]

        return SensorCalibration(
            accel_offset=np.array(three("INS_ACCOFFS")),
            accel_matrix=trim @ _symmetric(three("INS_ACCSCAL"), three("INS_ACCODI")),
            mag_offset_ut=-np.array(three("COMPASS_OFS")) / 10.0,
            mag_matrix=trim @ _symmetric(three("COMPASS_DIA"), three("COMPASS_ODI")),
        )

    def accel_raw(self, a: np.ndarray) -> np.ndarray:
        return np.linalg.solve(self.accel_matrix, np.atleast_2d(a).T).T + self.accel_offset

    def accel(self, raw: np.ndarray) -> np.ndarray:
        return (self.accel_matrix @ (np.atleast_2d(raw) - self.accel_offset).T).T

    def mag_raw(self, m: np.ndarray) -> np.ndarray:
        return np.linalg.solve(self.mag_matrix, np.atleast_2d(m).T).T + self.mag_offset_ut

    def mag(self, raw: np.ndarray) -> np.ndarray:
        return (self.mag_matrix @ (np.atleast_2d(raw) - self.mag_offset_ut).T).T


def _accel_text(accel: np.ndarray) -> str:
    """Mean |a| and, for several rests, the RMS of |a| - g."""
    norms = np.linalg.norm(np.atleast_2d(accel), axis=1)
    text = f"{float(norms.mean()):.3f} m/s²"
    error = gravity_error(accel)
    if len(norms) > 1 and error is not None:
        text += f" (RMS off g {error:.3f})"
    return text


def gravity_error(accel: np.ndarray) -> float | None:
    """RMS of |a| - g over still readings (n, 3), m/s^2; None with too few."""
    a = np.atleast_2d(accel)
    if len(a) == 0:
        return None
    return float(np.sqrt(np.mean((np.linalg.norm(a, axis=1) - STANDARD_GRAVITY_MPS2) ** 2)))


def spread_pct(mag: np.ndarray) -> float | None:
    """Spread of |m| (standard deviation over mean, %) of readings (n, 3) taken while rotating;
    a perfect compass reads the same field strength in every orientation: 0 %."""
    m = np.atleast_2d(mag)
    if len(m) < MIN_SAMPLES:
        return None
    norms = np.linalg.norm(m, axis=1)
    mean = float(norms.mean())
    return None if mean <= 0 else 100.0 * float(norms.std()) / mean


@dataclass(frozen=True)
class CheckLine:
    """One row of the check: what, the ideal, before, after (None: not measured yet)."""

    label: str
    ideal: str
    before: str | None
    after: str | None
    good: bool | None


class CalibrationCheck:
    """Collects still and rotating readings for one calibration and compares."""

    def __init__(self) -> None:
        self.rest_means: list[np.ndarray] = []
        """Mean accel (old calibration) of each still stretch measured (six positions: one per
        position)."""
        self._rest: deque[np.ndarray] = deque(maxlen=KEEP)
        self._turning: deque[np.ndarray] = deque(maxlen=KEEP)
        self._live_rest: deque[float] = deque(maxlen=200)
        self._live_turning: deque[np.ndarray] = deque(maxlen=KEEP)
        self.old: SensorCalibration | None = None
        self.new: SensorCalibration | None = None
        self.applied = False
        """The new calibration is in force: live readings are "after"."""

    def add(self, accel: np.ndarray, mag: np.ndarray | None, still: bool, rotating: bool) -> None:
        if not self.applied:
            if still:
                self._rest.append(accel)
            if rotating and mag is not None:
                self._turning.append(mag)
            return
        if still:
            self._live_rest.append(float(np.linalg.norm(accel)))
        if rotating and mag is not None:
            self._live_turning.append(mag)

    def close_rest(self) -> None:
        """The still stretch of a step is over: keep its mean (for the six positions)."""
        if len(self._rest) >= MIN_SAMPLES:
            self.rest_means.append(np.mean(list(self._rest), axis=0))
        self._rest.clear()

    def _rest_before(self) -> np.ndarray:
        if self.rest_means:
            return np.array(self.rest_means)
        if len(self._rest) >= MIN_SAMPLES:
            return np.array([np.mean(list(self._rest), axis=0)])
        return np.empty((0, 3))

    def accel_line(self) -> CheckLine:
        before = self._rest_before()
        after_set: np.ndarray | None = None
        if self.old is not None and self.new is not None and len(before):
            after_set = self.new.accel(self.old.accel_raw(before))
        live: np.ndarray | None = None
        if len(self._live_rest) >= MIN_SAMPLES:
            live = np.array([[float(np.mean(self._live_rest)), 0.0, 0.0]])
        after = after_set if after_set is not None else live
        error = None if after is None else gravity_error(after)
        rests = f"{len(before)} rest{'s' if len(before) != 1 else ''}"
        return CheckLine(
            f"|a| at rest ({rests})",
            f"g = {STANDARD_GRAVITY_MPS2:.3f} m/s²",
            _accel_text(before) if len(before) else None,
            None if after is None else _accel_text(after),
            None if error is None else error < ACCEL_GOOD_MPS2,
        )

    def residual_mps2(self) -> float | None:
        """The six-position fit's residual: RMS of |a| - g over the rests, recalibrated with
        the new calibration; None until both calibrations are known."""
        before = self._rest_before()
        if self.old is None or self.new is None or not len(before):
            return None
        return gravity_error(self.new.accel(self.old.accel_raw(before)))

    def mag_line(self) -> CheckLine:
        turning = np.array(self._turning) if self._turning else np.empty((0, 3))
        b = spread_pct(turning)
        a: float | None = None
        if self.old is not None and self.new is not None and len(turning) >= MIN_SAMPLES:
            a = spread_pct(self.new.mag(self.old.mag_raw(turning)))
        live = spread_pct(np.array(self._live_turning)) if self._live_turning else None
        after = a if a is not None else live
        text_after = None if after is None else f"{after:.1f} %"
        if text_after is not None and a is not None and live is not None:
            text_after += f" (now {live:.1f} %)"
        return CheckLine(
            f"spread of |m| while rotating ({len(turning)} readings)",
            "0 %",
            None if b is None else f"{b:.1f} %",
            text_after,
            None if after is None else after < MAG_GOOD_PCT,
        )


class ParamValues:
    """PARAM_VALUEs by name, as they come (the latest wins)."""

    def __init__(self, names: Iterable[str]) -> None:
        self.names = tuple(names)
        self.values: dict[str, float] = {}

    def feed(self, msg: Any) -> None:
        try:
            name = msg.param_id
            if isinstance(name, bytes):
                name = name.decode("ascii", "replace")
            name = str(name).rstrip("\x00")
            value = float(msg.param_value)
        except (AttributeError, TypeError, ValueError):
            return
        if math.isfinite(value):
            self.values[name] = value

    def missing(self) -> list[str]:
        return [n for n in self.names if n not in self.values]

    def snapshot(self) -> dict[str, float]:
        return dict(self.values)
