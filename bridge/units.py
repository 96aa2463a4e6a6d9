"""Raw counts -> SI units in the body frame.

Steps, in order (the simulator's sensor model is the exact inverse, see ``bridge.sim.sensor``):

1. accel and gyro counts / sensitivity of the configured full-scale range (from INFO, or from the
   settings for the text format, which carries no INFO) -> m/s^2 and rad/s in MPU-9250 axes;
2. magnetometer counts * AK8963 ASA factor * 0.15 uT/LSB -> uT in AK8963 axes, then into the
   accel axes (mag x <-> y, z negated);
3. temperature counts -> degC;
4. the board orientation (an ArduPilot rotation name) takes all three from IMU axes into the body
   frame FRD.

Magnetic declination is not applied here: it is a rotation about the earth's down axis, which a
body-frame rotation cannot express once the device tilts, so the estimators apply it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bridge import mpu9250
from bridge.float_maps import product, rows
from bridge.records import (
    ACCEL_RANGES_G,
    GYRO_RANGES_DPS,
    STANDARD_GRAVITY_MPS2,
    DeviceInfo,
    ImuSample,
    MagStatus,
    RawSample,
)
from bridge.rotations import DEFAULT_BOARD_ORIENTATION, ROTATION_NAMES, rotation_matrix
from bridge.settings_meta import setting

_MAG_NEW = int(MagStatus.NEW)
_MAG_INVALID = int(MagStatus.OVERFLOW | MagStatus.ERROR)
"""As plain ints: a flag test on the enum costs a Python call per sample."""
_MAG_TO_ACCEL = np.array([mpu9250.mag_to_accel_axes(*e) for e in np.eye(3)]).T
"""``mpu9250.mag_to_accel_axes`` as a matrix (its columns are the images of the unit vectors)."""


@dataclass(frozen=True)
class UnitsSettings:
    board_orientation: str = setting(
        DEFAULT_BOARD_ORIENTATION,
        param="AHRS_ORIENTATION",
        values=ROTATION_NAMES,
        prefix="ROTATION_",
        refused={38: "ArduPilot builds ROLL_90_PITCH_68_YAW_293 from angles its name rounds"},
        label="Board orientation",
    )
    """ArduPilot rotation from IMU axes to body FRD. The default is the 2015 report's mounting:
    IMU y axis forward, z axis up."""
    text_gyro_range_dps: int = setting(250, unit="deg/s", allowed=GYRO_RANGES_DPS)
    """Gyro full-scale range the text-format firmware uses (the report's +/-250 deg/s)."""
    text_accel_range_g: int = setting(2, unit="g", allowed=ACCEL_RANGES_G)
    """Accel full-scale range the text-format firmware uses (the report's +/-2 g)."""
    text_asa: tuple[int, int, int] = setting((128, 128, 128), minimum=0, maximum=255)
    """AK8963 ASA values for the text format, which cannot report them (128 = no adjustment)."""


DEFAULT_UNITS_SETTINGS = UnitsSettings()


class UnitConverter:
    """Converts ``RawSample`` counts to an ``ImuSample`` using the current device configuration."""

    def __init__(self, settings: UnitsSettings = DEFAULT_UNITS_SETTINGS) -> None:
        self.settings = settings
        self._board = rotation_matrix(settings.board_orientation)
        self.info: DeviceInfo | None = None
        self._configure(
            gyro_fs=mpu9250.gyro_fs_code(settings.text_gyro_range_dps),
            accel_fs=mpu9250.accel_fs_code(settings.text_accel_range_g),
            asa=settings.text_asa,
        )

    def _configure(self, gyro_fs: int, accel_fs: int, asa: tuple[int, int, int]) -> None:
        board = self._board
        gyro_scale = math.radians(1.0) / mpu9250.gyro_lsb_per_dps(gyro_fs)
        accel_scale = STANDARD_GRAVITY_MPS2 / mpu9250.accel_lsb_per_g(accel_fs)
        # Fold range scale, axis alignment and board rotation into one matrix per sensor, so the
        # per-sample work is a single 3x3 product each.
        per_axis = [mpu9250.asa_factor(a) * mpu9250.MAG_UT_PER_LSB_16BIT for a in asa]
        # As nine floats, for ``bridge.float_maps.product``.
        self._gyro_rows = rows(board * gyro_scale)
        self._accel_rows = rows(board * accel_scale)
        self._mag_rows = rows(board @ _MAG_TO_ACCEL @ np.diag(per_axis))

    def set_device_info(self, info: DeviceInfo) -> None:
        """Use the ranges and ASA values the firmware reported."""
        self.info = info
        self._configure(info.gyro_fs_code, info.accel_fs_code, info.asa)

    def convert(self, raw: RawSample, time_s: float, dt_s: float) -> ImuSample:
        status = int(raw.mag_status)
        mag = None
        if status & _MAG_NEW and not status & _MAG_INVALID:
            mag = product(self._mag_rows, raw.mag)
        temperature = (
            math.nan if raw.temperature is None else mpu9250.temperature_degc(raw.temperature)
        )
        return ImuSample(
            time_s=time_s,
            dt_s=dt_s,
            gyro_rads=product(self._gyro_rows, raw.gyro),
            accel_mps2=product(self._accel_rows, raw.accel),
            mag_ut=mag,
            temperature_c=temperature,
            raw=raw,
        )
