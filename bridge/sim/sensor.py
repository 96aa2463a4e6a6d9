"""MPU-9250 + AK8963 sensor model: ground truth in, raw counts out, exactly as the device sends.

The chain is the one the units stage inverts (see bridge/mpu9250.py), step by step:

1. Body FRD -> IMU (MPU-9250 accel/gyro) axes: ``imu = R.T @ body`` with
   ``R = rotations.rotation_matrix(board_orientation)`` (``body = R @ imu``).
2. Gyro: ``(1 + scale) * omega_imu + bias(t, T) + noise`` in rad/s, then
   ``counts = round(deg/s * gyro_lsb_per_dps(fs))``. The bias is the configured bias at the start
   temperature, plus a random walk, plus the temperature coefficient times the warm-up.
3. Accel: ``(diag(1 + scale) + C) @ f_imu + offset + noise`` in m/s^2 (``C`` the symmetric
   cross-axis matrix of ``accel_cross_axis``, zero by default), then
   ``counts = round(f / 9.80665 * accel_lsb_per_g(fs))``.
4. Gyro and accel counts saturate at int16 (-32768..32767), like the real registers.
5. Mag: the field in body axes (``R_body_to_ned.T @ field_ned``), to IMU axes, soft and hard iron
   in IMU axes (``m = S @ m + h``), plus noise, then to AK8963 axes
   (``mpu9250.accel_to_mag_axes``), then ``raw = round(m_ut / (0.15 * asa_factor(asa)))``: the
   device reports counts before the sensitivity adjustment, which the bridge applies. Saturates at
   +/-32760 with ``MagStatus.OVERFLOW`` set (the values are then invalid, as on the AK8963).
6. Temperature: ``round(mpu9250.temperature_counts(T))``.

White noise per sample: sigma = noise_density * sqrt(rate_hz / 2), i.e. the density integrated
over the Nyquist band. The real DLPF narrows the band (41 Hz at DLPF_CFG 3); this is the usual
approximation and keeps the noise independent of the DLPF setting. The DLPF's delay and smoothing
of the signal itself are not modelled. All randomness comes from one numpy Generator seeded by
``seed``, so a run is exactly reproducible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from bridge import mpu9250, rotations
from bridge.records import DeviceInfo, MagStatus, RawSample
from bridge.sim.earth import DEFAULT_FIELD, GRAVITY_MPS2, MagneticField
from bridge.sim.motion import TruthState

Vector3 = tuple[float, float, float]
_DEG = math.pi / 180.0


@dataclass(frozen=True)
class SensorErrors:
    """Everything that makes a real MPU-9250 differ from an ideal one. Defaults: no errors.

    All vectors are in the MPU-9250 accel/gyro axes (not body axes, not AK8963 axes), because
    that is where the errors live physically, whatever the board orientation. A calibration done
    in body axes sees them rotated by the board orientation (hard iron in body = R @ h).
    """

    gyro_bias_rads: Vector3 = (0.0, 0.0, 0.0)
    """Gyro zero-rate offset at ``temperature_start_degc``, rad/s."""
    gyro_bias_random_walk_rads_per_sqrt_s: float = 0.0
    """Bias instability as a random walk: the bias wanders by this times sqrt(elapsed s)."""
    gyro_noise_density_rads_per_sqrt_hz: float = 0.0
    gyro_scale_error: Vector3 = (0.0, 0.0, 0.0)
    """Fractional sensitivity error per axis: reads (1 + e) times the true rate."""
    gyro_bias_temp_coeff_rads_per_degc: Vector3 = (0.0, 0.0, 0.0)
    """Bias change per degC away from ``temperature_start_degc``."""
    accel_offset_mps2: Vector3 = (0.0, 0.0, 0.0)
    accel_scale_error: Vector3 = (0.0, 0.0, 0.0)
    """Fractional sensitivity error per axis: reads (1 + e) times the true specific force."""
    accel_noise_density_mps2_per_sqrt_hz: float = 0.0
    accel_cross_axis: Vector3 = (0.0, 0.0, 0.0)
    """Cross-axis sensitivity (misalignment) as the symmetric off-diagonal terms (xy, xz, yz) of
    the accelerometer's gain matrix: axis x reads ``xy`` times the specific force along y, and y
    reads ``xy`` times the force along x (the MPU-9250 spec allows +/-2 %). Only the symmetric
    part: an antisymmetric part is a small rotation of the whole sensor, which no accelerometer
    calibration can tell from a mounting error (the level trim takes it)."""
    mag_hard_iron_ut: Vector3 = (0.0, 0.0, 0.0)
    """Field added by magnetised parts near the sensor, uT, in IMU (accel/gyro) axes."""
    mag_soft_iron: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    """3x3 row-major matrix S distorting the field (m_meas = S @ m + h), IMU axes, near identity."""
    mag_noise_ut: float = 0.0
    """White noise per magnetometer sample and axis, uT rms (the AK8963 reads at its own 100 Hz,
    so this does not scale with the sample rate)."""
    temperature_start_degc: float = 25.0
    """Die temperature at power-on."""
    temperature_rise_degc: float = 0.0
    """Self-heating: the die warms by this much in total, first-order with the time constant."""
    temperature_time_constant_s: float = 600.0

    def __post_init__(self) -> None:
        for name in (
            "gyro_bias_rads",
            "gyro_scale_error",
            "gyro_bias_temp_coeff_rads_per_degc",
            "accel_offset_mps2",
            "accel_scale_error",
            "accel_cross_axis",
            "mag_hard_iron_ut",
        ):
            value = getattr(self, name)
            if len(value) != 3 or not all(math.isfinite(v) for v in value):
                raise ValueError(f"SensorErrors.{name} must be 3 finite numbers, got {value!r}")
        if len(self.mag_soft_iron) != 9 or not all(math.isfinite(v) for v in self.mag_soft_iron):
            raise ValueError(
                f"SensorErrors.mag_soft_iron must be 9 finite numbers (3x3 row-major), "
                f"got {self.mag_soft_iron!r}"
            )
        for name in (
            "gyro_bias_random_walk_rads_per_sqrt_s",
            "gyro_noise_density_rads_per_sqrt_hz",
            "accel_noise_density_mps2_per_sqrt_hz",
            "mag_noise_ut",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"SensorErrors.{name} must be >= 0, got {value!r}")
        if not self.temperature_time_constant_s > 0:
            raise ValueError(
                f"temperature_time_constant_s must be > 0, got {self.temperature_time_constant_s}"
            )

    def temperature_degc(self, elapsed_s: float) -> float:
        """Die temperature ``elapsed_s`` after power-on."""
        warm = 1.0 - math.exp(-elapsed_s / self.temperature_time_constant_s)
        return self.temperature_start_degc + self.temperature_rise_degc * warm


def _dps(values: Vector3) -> Vector3:
    return (values[0] * _DEG, values[1] * _DEG, values[2] * _DEG)


PERFECT_DEVICE = SensorErrors()
"""No errors, no noise, constant 25 degC: counts are the truth, quantised."""

DEFAULT_DEVICE_ERRORS = SensorErrors(
    gyro_bias_rads=_dps((1.1, -0.8, 0.6)),
    gyro_bias_random_walk_rads_per_sqrt_s=0.001 * _DEG,
    gyro_noise_density_rads_per_sqrt_hz=0.01 * _DEG,
    gyro_scale_error=(0.010, -0.008, 0.012),
    gyro_bias_temp_coeff_rads_per_degc=_dps((0.010, -0.006, 0.008)),
    accel_offset_mps2=(0.25, -0.32, 0.38),
    accel_scale_error=(0.008, -0.012, 0.010),
    accel_noise_density_mps2_per_sqrt_hz=300e-6 * GRAVITY_MPS2,
    mag_hard_iron_ut=(25.0, -18.0, 32.0),
    mag_soft_iron=(1.03, 0.02, -0.015, 0.02, 0.97, 0.01, -0.015, 0.01, 1.01),
    mag_noise_ut=0.3,
    temperature_start_degc=24.0,
    temperature_rise_degc=6.0,
    temperature_time_constant_s=600.0,
)
"""A plausible uncalibrated board: errors large enough that calibration visibly matters.
Noise densities from the MPU-9250 product spec (gyro 0.01 deg/s/sqrt(Hz), accel 300 ug/sqrt(Hz));
the gyro bias drifts by about 0.06 deg/s over 10 min of warm-up (6 degC at 0.01 deg/s/degC)."""

FIRMWARE_VERSION = (1, 0, 0)
"""The version firmware/imu_bridge reports in INFO (``FW_VERSION`` in imu_bridge_app.cpp), so the
simulated board and the real firmware in the simulator introduce themselves alike;
tests/firmware/test_firmware_version.py keeps the two in step."""

DEFAULT_SIM_INFO = DeviceInfo(firmware_version=FIRMWARE_VERSION, asa=(176, 177, 165))
"""The simulated device's INFO: the firmware's version, an MPU-9250 with typical AK8963 fuse-ROM
adjustments, +/-250 deg/s, +/-2 g, DLPF 41 Hz, 200 Hz, magnetometer 16-bit continuous 100 Hz."""

_INT16_MIN, _INT16_MAX = -32768, 32767
_NOT_NEW = 0xFF & ~int(MagStatus.NEW)
_MAG_OVERRUN_GAP_S = 0.015
"""A fresh magnetometer read more than 1.5 AK8963 periods (10 ms) after the previous one means
at least one AK8963 sample was overwritten unread: ST1.DOR is set."""


def _accel_to_mag_matrix() -> np.ndarray:
    """``mpu9250.accel_to_mag_axes`` as a matrix, derived from the shared function itself."""
    columns = [mpu9250.accel_to_mag_axes(*e) for e in np.eye(3)]
    return np.array(columns, dtype=float).T


def _check_info(info: DeviceInfo) -> None:
    if not 0 <= info.gyro_fs_code <= 3 or not 0 <= info.accel_fs_code <= 3:
        raise ValueError(
            f"full-scale codes must be 0..3, got gyro {info.gyro_fs_code}, "
            f"accel {info.accel_fs_code}"
        )
    if not 0 <= info.dlpf_cfg <= 7:
        raise ValueError(f"DLPF_CFG must be 0..7, got {info.dlpf_cfg}")
    if any(not 0 <= a <= 255 for a in info.asa):
        raise ValueError(f"ASA values are fuse-ROM bytes 0..255, got {info.asa}")


class Mpu9250Model:
    """Turns ``TruthState`` into ``RawSample`` counts; owns the evolving bias and noise state."""

    _NOISE_BLOCK = 512

    def __init__(
        self,
        errors: SensorErrors = DEFAULT_DEVICE_ERRORS,
        info: DeviceInfo = DEFAULT_SIM_INFO,
        board_orientation: str | int = rotations.DEFAULT_BOARD_ORIENTATION,
        field: MagneticField = DEFAULT_FIELD,
        seed: int = 0,
    ) -> None:
        self._errors = errors
        self._field = field
        self._board_orientation = board_orientation
        self._board = rotations.rotation_matrix(board_orientation)
        self._field_ned = tuple(field.ned_ut().tolist())
        self._rng = np.random.default_rng(seed)
        self._noise: list[list[float]] = []
        self._noise_index = 0
        self._elapsed_s = 0.0
        self._bias_walk_rads = [0.0, 0.0, 0.0]
        self._bias_rads: Vector3 = errors.gyro_bias_rads
        self._temperature_degc = errors.temperature_start_degc
        self._last_mag: tuple[int, int, int] = (0, 0, 0)
        self._last_mag_status = 0
        self._last_mag_time_s: float | None = None
        self._sigma_dt_s = math.nan
        self._gyro_sigma_counts = 0.0
        self._accel_sigma_counts = 0.0
        self._walk_step_rads = 0.0
        self._info = info
        self._configure(info)

    # --- configuration ---------------------------------------------------------------------

    def _configure(self, info: DeviceInfo) -> None:
        """Precompute the per-range gain matrices so a sample is a few small products."""
        _check_info(info)
        e = self._errors
        to_imu = self._board.T
        gyro_counts_per_rads = mpu9250.gyro_lsb_per_dps(info.gyro_fs_code) / _DEG
        accel_counts_per_mps2 = mpu9250.accel_lsb_per_g(info.accel_fs_code) / GRAVITY_MPS2
        self._gyro_counts_per_rads = gyro_counts_per_rads
        self._accel_counts_per_mps2 = accel_counts_per_mps2
        self._gyro_gain = _as_matrix3(
            gyro_counts_per_rads * (np.diag(1.0 + np.array(e.gyro_scale_error)) @ to_imu)
        )
        accel_response = np.diag(1.0 + np.array(e.accel_scale_error))
        if any(e.accel_cross_axis):  # only then: the default device stays bit-identical
            xy, xz, yz = e.accel_cross_axis
            accel_response = accel_response + np.array([[0, xy, xz], [xy, 0, yz], [xz, yz, 0]])
        self._accel_gain = _as_matrix3(accel_counts_per_mps2 * (accel_response @ to_imu))
        self._accel_offset_counts = tuple(
            (accel_counts_per_mps2 * np.array(e.accel_offset_mps2)).tolist()
        )
        ut_per_count = np.array(
            [mpu9250.MAG_UT_PER_LSB_16BIT * mpu9250.asa_factor(a) for a in info.asa]
        )
        to_counts = np.diag(1.0 / ut_per_count) @ _accel_to_mag_matrix()
        soft = np.array(e.mag_soft_iron, dtype=float).reshape(3, 3)
        self._mag_gain = _as_matrix3(to_counts @ soft @ to_imu)
        self._mag_offset_counts = tuple((to_counts @ np.array(e.mag_hard_iron_ut)).tolist())
        # The axis map is a signed permutation, so per-axis iid noise stays iid in AK8963 axes.
        self._mag_sigma_counts = tuple((e.mag_noise_ut / ut_per_count).tolist())
        self._sigma_dt_s = math.nan
        self._info = info

    @property
    def info(self) -> DeviceInfo:
        return self._info

    @info.setter
    def info(self, info: DeviceInfo) -> None:
        """Change ranges, rate or ASA as the firmware would after a host command."""
        self._configure(info)

    def set_ranges(self, gyro_fs_code: int, accel_fs_code: int, dlpf_cfg: int) -> None:
        self._configure(
            replace(
                self._info,
                gyro_fs_code=gyro_fs_code,
                accel_fs_code=accel_fs_code,
                dlpf_cfg=dlpf_cfg,
            )
        )

    @property
    def errors(self) -> SensorErrors:
        return self._errors

    @property
    def field(self) -> MagneticField:
        return self._field

    @property
    def board_orientation(self) -> str | int:
        return self._board_orientation

    @property
    def temperature_degc(self) -> float:
        """Die temperature at the latest sample."""
        return self._temperature_degc

    @property
    def gyro_bias_rads(self) -> np.ndarray:
        """The true gyro bias at the latest sample, IMU axes, rad/s (what a calibration should
        find, up to the noise): configured bias + random walk + temperature term."""
        return np.array(self._bias_rads)

    # --- sampling ----------------------------------------------------------------------------

    def _noise_row(self) -> list[float]:
        if self._noise_index >= len(self._noise):
            self._noise = self._rng.standard_normal((self._NOISE_BLOCK, 12)).tolist()
            self._noise_index = 0
        row = self._noise[self._noise_index]
        self._noise_index += 1
        return row

    def _update_sigmas(self, dt_s: float) -> None:
        e = self._errors
        band = math.sqrt(0.5 / dt_s)  # sqrt(rate_hz / 2)
        self._gyro_sigma_counts = (
            e.gyro_noise_density_rads_per_sqrt_hz * band * self._gyro_counts_per_rads
        )
        self._accel_sigma_counts = (
            e.accel_noise_density_mps2_per_sqrt_hz * band * self._accel_counts_per_mps2
        )
        self._walk_step_rads = e.gyro_bias_random_walk_rads_per_sqrt_s * math.sqrt(dt_s)
        self._sigma_dt_s = dt_s

    def sample(
        self,
        truth: TruthState,
        dt_s: float,
        mag_due: bool,
        *,
        time_us: int | None = None,
        seq: int | None = None,
    ) -> RawSample:
        """One reading of ``truth``, ``dt_s`` after the previous one (drives the noise level, the
        bias random walk and the warm-up). The magnetometer is read only when ``mag_due``;
        otherwise its previous values are repeated without ``MagStatus.NEW``.

        Plain float arithmetic on precomputed tuples: on 3-vectors it is several times faster
        than numpy, and this runs at up to 1 kHz in real time."""
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be a positive number of seconds, got {dt_s!r}")
        if dt_s != self._sigma_dt_s:
            self._update_sigmas(dt_s)
        e = self._errors
        n = self._noise_row()
        self._elapsed_s += dt_s

        step = self._walk_step_rads
        walk = self._bias_walk_rads
        walk[0] += step * n[9]
        walk[1] += step * n[10]
        walk[2] += step * n[11]
        temperature = e.temperature_degc(self._elapsed_s)
        self._temperature_degc = temperature
        warm = temperature - e.temperature_start_degc
        b0, b1, b2 = e.gyro_bias_rads
        k0, k1, k2 = e.gyro_bias_temp_coeff_rads_per_degc
        bias = (b0 + walk[0] + k0 * warm, b1 + walk[1] + k1 * warm, b2 + walk[2] + k2 * warm)
        self._bias_rads = bias

        cg = self._gyro_counts_per_rads
        sg = self._gyro_sigma_counts
        gyro = _affine(
            self._gyro_gain,
            truth.angular_velocity_rads.tolist(),
            (cg * bias[0] + sg * n[0], cg * bias[1] + sg * n[1], cg * bias[2] + sg * n[2]),
        )
        o0, o1, o2 = self._accel_offset_counts
        sa = self._accel_sigma_counts
        accel = _affine(
            self._accel_gain,
            truth.specific_force_mps2.tolist(),
            (o0 + sa * n[3], o1 + sa * n[4], o2 + sa * n[5]),
        )
        if mag_due:
            self._read_mag(truth, n)
        return RawSample(
            accel=_saturate_int16(accel),
            gyro=_saturate_int16(gyro),
            mag=self._last_mag,
            temperature=round(mpu9250.temperature_counts(temperature)),
            mag_status=self._last_mag_status if mag_due else self._last_mag_status & _NOT_NEW,
            time_us=time_us,
            seq=seq,
        )

    def _read_mag(self, truth: TruthState, n: list[float]) -> None:
        w, x, y, z = truth.quaternion.tolist()
        fn, fe, fd = self._field_ned
        # R(q).T @ field_ned: the field in body axes.
        body = (
            (1 - 2 * (y * y + z * z)) * fn + 2 * (x * y + w * z) * fe + 2 * (x * z - w * y) * fd,
            2 * (x * y - w * z) * fn + (1 - 2 * (x * x + z * z)) * fe + 2 * (y * z + w * x) * fd,
            2 * (x * z + w * y) * fn + 2 * (y * z - w * x) * fe + (1 - 2 * (x * x + y * y)) * fd,
        )
        h0, h1, h2 = self._mag_offset_counts
        s0, s1, s2 = self._mag_sigma_counts
        counts = [
            round(v)
            for v in _affine(self._mag_gain, body, (h0 + s0 * n[6], h1 + s1 * n[7], h2 + s2 * n[8]))
        ]
        status = MagStatus.NEW
        limit = mpu9250.MAG_MAX_COUNTS
        if any(abs(c) > limit for c in counts):
            status |= MagStatus.OVERFLOW
            counts = [max(-limit, min(limit, c)) for c in counts]
        t = truth.time_s
        if self._last_mag_time_s is not None and t - self._last_mag_time_s > _MAG_OVERRUN_GAP_S:
            status |= MagStatus.OVERRUN
        self._last_mag_time_s = t
        self._last_mag = (counts[0], counts[1], counts[2])
        self._last_mag_status = int(status)


Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


def _as_matrix3(m: np.ndarray) -> Matrix3:
    r = m.tolist()
    return (tuple(r[0]), tuple(r[1]), tuple(r[2]))


def _affine(m: Matrix3, v: list[float] | Vector3, c: Vector3) -> Vector3:
    """m @ v + c on plain floats."""
    v0, v1, v2 = v
    r0, r1, r2 = m
    return (
        r0[0] * v0 + r0[1] * v1 + r0[2] * v2 + c[0],
        r1[0] * v0 + r1[1] * v1 + r1[2] * v2 + c[1],
        r2[0] * v0 + r2[1] * v1 + r2[2] * v2 + c[2],
    )


def _saturate_int16(v: Vector3) -> tuple[int, int, int]:
    """Round half to even (as numpy.rint) and clip to the int16 register range."""
    lo, hi = _INT16_MIN, _INT16_MAX
    return (
        max(lo, min(hi, round(v[0]))),
        max(lo, min(hi, round(v[1]))),
        max(lo, min(hi, round(v[2]))),
    )
