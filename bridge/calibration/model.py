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

Every term has a sane range (``CALIBRATION_LIMITS``): a value outside it is not a calibration
but a mistake (a hand-edited file, a hostile or garbled PARAM_SET), and a NaN or an infinity
would turn every sample into NaN, so the estimator would stop while the link looks healthy.
``CalibrationSet.problems()`` lists what is wrong; the calibration file, the parameters and an
applied set are all checked with it before a set is put in force. The ranges are wide enough
for any MPU-9250 (they contain ArduPilot's parameter ranges, which the MAVLink parameters keep)
and tight enough that the corrected reading stays meaningful.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from bridge.float_maps import affine, rows, vec3
from bridge.records import STANDARD_GRAVITY_MPS2, ImuSample

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class TermLimits:
    """The inclusive range of each element of a calibration term, in the term's unit;
    ``nan_ok``: NaN is allowed and means "not set"."""

    minimum: float
    maximum: float
    unit: str = ""
    nan_ok: bool = False

    def problem(self, value: object) -> str | None:
        """Why ``value`` cannot be an element of the term (wrong type, non-finite, out of
        range), or None. A boolean is not a number here, though Python counts it as one."""
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
            return f"must be a number, got {type(value).__name__}"
        x = float(value)
        if math.isnan(x):
            return None if self.nan_ok else "must be a finite number, got nan"
        if not math.isfinite(x):
            return f"must be a finite number, got {x}"
        if not self.minimum <= x <= self.maximum:
            unit = f" {self.unit}" if self.unit else ""
            return f"must be in {self.minimum:g}..{self.maximum:g}{unit}, got {x:.6g}"
        return None


AK8963_RANGE_UT = 4912.0
"""The AK8963's full scale, +/-4912 uT: no hard-iron offset can be larger."""

CALIBRATION_LIMITS: Mapping[str, TermLimits] = {
    # The MPU-9250's zero-rate offset is +/-5 deg/s (0.087 rad/s); 1 rad/s is 57 deg/s.
    "gyro_bias_rads": TermLimits(-1.0, 1.0, "rad/s"),
    "gyro_temp_coeff_rads_per_degc": TermLimits(-0.1, 0.1, "rad/s/degC"),
    "reference_temperature_c": TermLimits(-273.15, 150.0, "degC", nan_ok=True),
    "gyro_scale": TermLimits(0.5, 2.0),
    # An offset beyond the smallest full scale (2 g) leaves no reading to correct.
    "accel_offset_mps2": TermLimits(
        -2.0 * STANDARD_GRAVITY_MPS2, 2.0 * STANDARD_GRAVITY_MPS2, "m/s^2"
    ),
    "accel_scale": TermLimits(0.5, 2.0),
    "accel_offdiag": TermLimits(-0.5, 0.5),
    "level_trim_rad": TermLimits(-math.radians(30.0), math.radians(30.0), "rad"),
    "mag_offset_ut": TermLimits(-AK8963_RANGE_UT, AK8963_RANGE_UT, "uT"),
    # ArduPilot's CompassCalibrator accepts a soft-iron diagonal of 0.2..5, off-diagonal +/-1.
    "mag_diag": TermLimits(0.2, 5.0),
    "mag_offdiag": TermLimits(-1.0, 1.0),
}
"""Each ``CalibrationSet`` field's sane range, per element."""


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

    def problems(self) -> list[str]:
        """What is wrong with this set, one line per bad element ("accel_scale[1] must be in
        0.5..2, got 7"); empty for a set that can be put in force."""
        found = []
        for f in dataclasses.fields(self):
            limits = CALIBRATION_LIMITS[f.name]
            value = getattr(self, f.name)
            default = getattr(IDENTITY_CALIBRATION, f.name)
            length = len(default) if isinstance(default, tuple) else 0
            if isinstance(value, tuple):
                if len(value) != length:
                    found.append(f"{f.name} must have {length} elements, got {len(value)}")
                    continue
                for i, element in enumerate(value):
                    why = limits.problem(element)
                    if why:
                        found.append(f"{f.name}[{i}] {why}")
            elif length:
                found.append(f"{f.name} must be a list of {length} numbers")
            else:
                why = limits.problem(value)
                if why:
                    found.append(f"{f.name} {why}")
        return found

    def check(self) -> CalibrationSet:
        """This set, or ValueError naming its first bad element (``problems``)."""
        found = self.problems()
        if found:
            more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
            raise ValueError(f"calibration refused: {found[0]}{more}")
        return self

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
    """Applies a ``CalibrationSet`` to each sample; swap the set with ``set_calibration``.

    The per-sample work is three affine maps of a 3-vector, in Python floats
    (``bridge.float_maps``)."""

    def __init__(self, calibration: CalibrationSet = IDENTITY_CALIBRATION) -> None:
        self.set_calibration(calibration)

    def set_calibration(self, calibration: CalibrationSet) -> None:
        self.calibration = calibration
        c = calibration
        trim = c.trim_matrix()
        self._gyro_bias = vec3(c.gyro_bias_rads)
        self._gyro_tc = vec3(c.gyro_temp_coeff_rads_per_degc)
        self._t_ref = float(c.reference_temperature_c)
        self._temperature_term = not math.isnan(self._t_ref)
        self._gyro_m = rows(trim @ np.diag(c.gyro_scale))
        self._accel_offset = vec3(c.accel_offset_mps2)
        self._accel_m = rows(trim @ c.accel_matrix())
        self._mag_offset = vec3(c.mag_offset_ut)
        self._mag_m = rows(trim @ c.mag_matrix())
        self._identity = c.is_identity()

    def apply(self, sample: ImuSample) -> ImuSample:
        """Calibrate ``sample`` in place and return it."""
        if self._identity:
            return sample
        bias = self._gyro_bias
        if self._temperature_term and not math.isnan(sample.temperature_c):
            dt = sample.temperature_c - self._t_ref
            tc = self._gyro_tc
            bias = (bias[0] + tc[0] * dt, bias[1] + tc[1] * dt, bias[2] + tc[2] * dt)
        sample.gyro_rads = affine(self._gyro_m, sample.gyro_rads, bias)
        sample.accel_mps2 = affine(self._accel_m, sample.accel_mps2, self._accel_offset)
        if sample.mag_ut is not None:
            sample.mag_ut = affine(self._mag_m, sample.mag_ut, self._mag_offset)
        return sample
