"""The calibration set and its application to body-frame samples.

Model (all in the body frame FRD, after the board rotation):

- gyro:   w = scale * (w_raw - (bias + temp_coeff * (T - T_ref)))    rad/s, per axis
- accel:  a = A @ (a_raw - offset)                                   m/s^2, A symmetric:
          accel_scale on the diagonal, accel_offdiag = (xy, xz, yz) off it (misalignment)
- mag:    m = S @ (m_raw - offset)                                   uT, S symmetric:
          diag on the diagonal, offdiag = (xy, xz, yz) off it (ArduPilot's COMPASS_DIA/ODI)
- level trim: then all three are turned by R = Ry(pitch) Rx(roll) of ``level_trim_rad``, the
  small rotation from the device's body frame to the vehicle's (ArduPilot's AHRS_TRIM_X/Y),
  so a level vehicle reads level.

The identity set changes nothing, so an uncalibrated device passes through unaltered.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bridge.records import ImuSample

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class CalibrationSet:
    gyro_bias_rads: Vec3 = (0.0, 0.0, 0.0)
    gyro_temp_coeff_rads_per_degc: Vec3 = (0.0, 0.0, 0.0)
    reference_temperature_c: float = math.nan
    """Temperature at which ``gyro_bias_rads`` was measured; NaN disables the temperature term."""
    gyro_scale: Vec3 = (1.0, 1.0, 1.0)
    """Per-axis gyro scale correction (true rate / measured rate)."""
    accel_offset_mps2: Vec3 = (0.0, 0.0, 0.0)
    accel_scale: Vec3 = (1.0, 1.0, 1.0)
    accel_offdiag: Vec3 = (0.0, 0.0, 0.0)
    """Accelerometer misalignment (cross-axis) terms (xy, xz, yz) of the symmetric matrix A."""
    level_trim_rad: tuple[float, float] = (0.0, 0.0)
    """(roll, pitch) trim: the device's tilt when the vehicle is level."""
    mag_offset_ut: Vec3 = (0.0, 0.0, 0.0)
    mag_diag: Vec3 = (1.0, 1.0, 1.0)
    mag_offdiag: Vec3 = (0.0, 0.0, 0.0)
    """Soft-iron off-diagonal terms (xy, xz, yz)."""

    def is_identity(self) -> bool:
        """True when applying this set changes nothing (NaN never compares equal, so the
        temperature reference is left out: without a gyro bias term it has no effect)."""
        c = IDENTITY_CALIBRATION
        return (
            self.gyro_bias_rads == c.gyro_bias_rads
            and self.gyro_temp_coeff_rads_per_degc == c.gyro_temp_coeff_rads_per_degc
            and self.gyro_scale == c.gyro_scale
            and self.accel_offset_mps2 == c.accel_offset_mps2
            and self.accel_scale == c.accel_scale
            and self.accel_offdiag == c.accel_offdiag
            and self.level_trim_rad == c.level_trim_rad
            and self.mag_offset_ut == c.mag_offset_ut
            and self.mag_diag == c.mag_diag
            and self.mag_offdiag == c.mag_offdiag
        )

    def mag_matrix(self) -> np.ndarray:
        return symmetric(self.mag_diag, self.mag_offdiag)

    def accel_matrix(self) -> np.ndarray:
        return symmetric(self.accel_scale, self.accel_offdiag)

    def trim_matrix(self) -> np.ndarray:
        """R = Ry(pitch) Rx(roll): device body frame -> vehicle body frame."""
        roll, pitch = self.level_trim_rad
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
        ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
        return ry @ rx


def symmetric(
    diag: Sequence[float] | np.ndarray, offdiag: Sequence[float] | np.ndarray
) -> np.ndarray:
    """The symmetric 3x3 matrix with ``diag`` on the diagonal and (xy, xz, yz) = ``offdiag``."""
    d, o = diag, offdiag
    return np.array([[d[0], o[0], o[1]], [o[0], d[1], o[2]], [o[1], o[2], d[2]]])


IDENTITY_CALIBRATION = CalibrationSet()


class Calibrator:
    """Applies a ``CalibrationSet`` to each sample; swap the set with ``set_calibration``."""

    def __init__(self, calibration: CalibrationSet = IDENTITY_CALIBRATION) -> None:
        self.set_calibration(calibration)

    def set_calibration(self, calibration: CalibrationSet) -> None:
        self.calibration = calibration
        c = calibration
        self._gyro_bias = np.array(c.gyro_bias_rads, dtype=float)
        self._gyro_tc = np.array(c.gyro_temp_coeff_rads_per_degc, dtype=float)
        self._t_ref = c.reference_temperature_c
        trim = c.trim_matrix()
        self._gyro_m = trim @ np.diag(c.gyro_scale)
        self._accel_offset = np.array(c.accel_offset_mps2, dtype=float)
        self._accel_m = trim @ c.accel_matrix()
        self._mag_offset = np.array(c.mag_offset_ut, dtype=float)
        self._mag_m = trim @ c.mag_matrix()
        self._identity = c.is_identity()

    def apply(self, sample: ImuSample) -> ImuSample:
        """Calibrate ``sample`` in place and return it."""
        if self._identity:
            return sample
        bias = self._gyro_bias
        if not math.isnan(self._t_ref) and not math.isnan(sample.temperature_c):
            bias = bias + self._gyro_tc * (sample.temperature_c - self._t_ref)
        sample.gyro_rads = self._gyro_m @ (sample.gyro_rads - bias)
        sample.accel_mps2 = self._accel_m @ (sample.accel_mps2 - self._accel_offset)
        if sample.mag_ut is not None:
            sample.mag_ut = self._mag_m @ (sample.mag_ut - self._mag_offset)
        return sample
