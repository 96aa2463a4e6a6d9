"""Is the device still? Decided per short block of samples, from sample time only.

A block is ``block_s`` of samples (0.25 s: the 50-sample averages of ArduPilot's gyro and simple
accelerometer calibrations at 200 Hz). A block is *still* when

- within the block, no gyro axis varies by more than ``gyro_std_max_rads`` and no accelerometer
  axis by more than ``accel_std_max_mps2`` (standard deviations: shaking, tapping, a hand);
- the gyro's block mean stays under ``gyro_rate_max_rads`` (a steady turn; the raw gyro carries
  its zero-rate offset, up to +/-5 deg/s for the MPU-9250, so the limit is twice that);
- the accelerometer changes by at most ``accel_change_max_mps2`` across the block (the means of
  its first and last quarters): 0.2 m/s^2 is ArduPilot's gyro calibration's limit for the change
  over one average, "around 5 degrees/second of rotation";
- since the first still block of the current hold, the accelerometer's block mean has moved by at
  most the same 0.2 m/s^2 (about 1.2 deg of tilt: a slower drift) and the magnetometer's by at
  most ``mag_change_max_ut`` (a slow turn about the vertical, which neither gravity nor a
  steady gyro shows: 3 uT is about 9 deg of heading in a 20 uT horizontal field).

Thresholds sit several times above the MPU-9250's noise at any rate up to 1 kHz (gyro 0.01
deg/s/sqrt(Hz), accel 300 ug/sqrt(Hz)), so a device on a table is always still, and a device held
in the hand usually is not: calibrations want it resting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bridge.records import ImuSample


@dataclass(frozen=True)
class StillnessSettings:
    block_s: float = 0.25
    gyro_std_max_rads: float = math.radians(1.0)
    accel_std_max_mps2: float = 0.3
    gyro_rate_max_rads: float = math.radians(10.0)
    accel_change_max_mps2: float = 0.2
    mag_change_max_ut: float = 3.0


DEFAULT_STILLNESS_SETTINGS = StillnessSettings()


@dataclass(frozen=True, slots=True)
class _Row:
    time_s: float
    dt_s: float
    gyro: np.ndarray
    accel: np.ndarray
    mag: np.ndarray | None
    temperature_c: float


@dataclass(frozen=True)
class Block:
    """One block of samples and the verdict on it. Arrays are (n, 3); ``mag`` only the samples
    with a fresh magnetometer reading; ``temperature`` NaN where the format has none."""

    start_s: float
    end_s: float
    gyro: np.ndarray
    accel: np.ndarray
    mag: np.ndarray
    temperature: np.ndarray
    dt: np.ndarray
    still: bool
    reason: str = ""
    """Why the block is not still, for a person: what moved, by how much, and the limit."""
    gyro_mean: np.ndarray = field(init=False)
    accel_mean: np.ndarray = field(init=False)
    mag_mean: np.ndarray | None = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "gyro_mean", self.gyro.mean(axis=0))
        object.__setattr__(self, "accel_mean", self.accel.mean(axis=0))
        object.__setattr__(self, "mag_mean", self.mag.mean(axis=0) if len(self.mag) else None)


class StillnessMonitor:
    """Groups samples into blocks and judges each; ``add`` returns the block it completes."""

    def __init__(self, settings: StillnessSettings = DEFAULT_STILLNESS_SETTINGS) -> None:
        self.settings = settings
        self._rows: list[_Row] = []
        self._reference_accel: np.ndarray | None = None
        self._reference_mag: np.ndarray | None = None

    def restart_hold(self) -> None:
        """Forget the hold's reference: the next still block starts a new hold (after the person
        moved the device on purpose)."""
        self._reference_accel = None
        self._reference_mag = None

    def add(self, sample: ImuSample) -> Block | None:
        """Take one sample (its values are copied: the caller may calibrate it in place next)."""
        mag = None if sample.mag_ut is None else np.array(sample.mag_ut, dtype=float)
        self._rows.append(
            _Row(
                sample.time_s,
                sample.dt_s,
                np.array(sample.gyro_rads, dtype=float),
                np.array(sample.accel_mps2, dtype=float),
                mag,
                sample.temperature_c,
            )
        )
        first = self._rows[0]
        if not sample.time_s >= first.time_s:  # the clock went back (or NaN): start afresh
            self._rows = self._rows[-1:]
            return None
        dt = sample.dt_s if math.isfinite(sample.dt_s) and sample.dt_s > 0 else 0.0
        if sample.time_s - first.time_s + dt < self.settings.block_s - 1e-9:
            return None
        rows, self._rows = self._rows, []
        return self._judge(rows)

    def _judge(self, rows: list[_Row]) -> Block:
        s = self.settings
        gyro = np.array([r.gyro for r in rows])
        accel = np.array([r.accel for r in rows])
        mags = [r.mag for r in rows if r.mag is not None and np.all(np.isfinite(r.mag))]
        mag = np.array(mags) if mags else np.zeros((0, 3))
        temperature = np.array([r.temperature_c for r in rows], dtype=float)
        dt = np.array([r.dt_s for r in rows], dtype=float)
        reason = ""
        if not (np.all(np.isfinite(gyro)) and np.all(np.isfinite(accel))):
            bad = int(np.sum(~np.isfinite(gyro).all(axis=1) | ~np.isfinite(accel).all(axis=1)))
            reason = f"{bad} of {len(rows)} samples hold non-finite gyro or accelerometer values"
            self.restart_hold()
            start, end = rows[0].time_s, rows[-1].time_s
            return Block(start, end, gyro, accel, mag, temperature, dt, still=False, reason=reason)
        gyro_std = float(np.max(gyro.std(axis=0)))
        accel_std = float(np.max(accel.std(axis=0)))
        gyro_rate = float(np.linalg.norm(gyro.mean(axis=0)))
        if gyro_std > s.gyro_std_max_rads:
            reason = (
                f"the gyro varied by {math.degrees(gyro_std):.2f} deg/s rms within "
                f"{s.block_s:g} s (limit {math.degrees(s.gyro_std_max_rads):.2f})"
            )
        elif accel_std > s.accel_std_max_mps2:
            reason = (
                f"the accelerometer varied by {accel_std:.2f} m/s^2 rms within {s.block_s:g} s "
                f"(limit {s.accel_std_max_mps2:.2f})"
            )
        elif gyro_rate > s.gyro_rate_max_rads:
            reason = (
                f"the gyro reads {math.degrees(gyro_rate):.1f} deg/s (limit "
                f"{math.degrees(s.gyro_rate_max_rads):.1f}): it is turning"
            )
        accel_mean = accel.mean(axis=0)
        mag_mean = mag.mean(axis=0) if len(mag) else None
        quarter = max(1, len(accel) // 4)
        ramp = float(np.linalg.norm(accel[-quarter:].mean(axis=0) - accel[:quarter].mean(axis=0)))
        if not reason and ramp > s.accel_change_max_mps2:
            reason = (
                f"the accelerometer changed by {ramp:.2f} m/s^2 within {s.block_s:g} s "
                f"(limit {s.accel_change_max_mps2:.2f}): it is tilting"
            )
        if not reason and self._reference_accel is not None:
            change = float(np.linalg.norm(accel_mean - self._reference_accel))
            if change > s.accel_change_max_mps2:
                tilt = math.degrees(change / max(float(np.linalg.norm(accel_mean)), 1e-9))
                reason = (
                    f"the accelerometer changed by {change:.2f} m/s^2 (about {tilt:.1f} deg of "
                    f"tilt) since it came to rest (limit {s.accel_change_max_mps2:.2f})"
                )
        if not reason and self._reference_mag is not None and mag_mean is not None:
            change = float(np.linalg.norm(mag_mean - self._reference_mag))
            if change > s.mag_change_max_ut:
                reason = (
                    f"the magnetometer changed by {change:.1f} uT since it came to rest (limit "
                    f"{s.mag_change_max_ut:.1f}): it is turning"
                )
        still = not reason
        if still:
            if self._reference_accel is None:
                self._reference_accel = accel_mean
            if self._reference_mag is None and mag_mean is not None:
                self._reference_mag = mag_mean
        else:
            self.restart_hold()
        return Block(
            start_s=rows[0].time_s,
            end_s=rows[-1].time_s,
            gyro=gyro,
            accel=accel,
            mag=mag,
            temperature=temperature,
            dt=dt,
            still=still,
            reason=reason,
        )
