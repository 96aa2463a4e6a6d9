"""MPU-9250 / AK8963 constants and the conversions between counts and physical units.

Shared by the units stage (counts -> SI) and the simulator's sensor model (SI -> counts), so the
two can never disagree. Sources: InvenSense PS-MPU-9250A-01 r1.0 (product specification: sensitivity
per range, temperature 333.87 LSB/degC with 21 degC at 0 LSB), RM-MPU-9250A-00 r1.4 (register map:
WHO_AM_I 0x75 reads 0x71, 0x73 on the MPU-9255), and the AKM AK8963 datasheet (WIA reads 0x48;
0.15 uT/LSB in 16-bit mode, +/-32760 counts; fuse-ROM sensitivity adjustment ASA; its X axis is
the accelerometer's Y and its Z points the other way). docs/HARDWARE.md collects these facts.
"""

from __future__ import annotations

from bridge.records import ACCEL_RANGES_G, GYRO_RANGES_DPS

GYRO_LSB_PER_DPS: tuple[float, ...] = (131.0, 65.5, 32.8, 16.4)
"""Gyro sensitivity for FS_SEL 0..3 (LSB per deg/s)."""
ACCEL_LSB_PER_G: tuple[float, ...] = (16384.0, 8192.0, 4096.0, 2048.0)
"""Accel sensitivity for AFS_SEL 0..3 (LSB per g)."""
MAG_UT_PER_LSB_16BIT = 0.15
"""AK8963 sensitivity in 16-bit output mode (uT per LSB)."""
MAG_MAX_COUNTS = 32760
"""AK8963 16-bit range (+/- counts)."""
TEMP_LSB_PER_DEGC = 333.87
TEMP_OFFSET_DEGC = 21.0
"""degC = TEMP_OUT / 333.87 + 21 (product spec 3.4.2, room-temperature offset 0 LSB)."""

WHO_AM_I_MPU9250 = 0x71
WHO_AM_I_MPU9255 = 0x73
AK8963_WIA = 0x48


def gyro_lsb_per_dps(fs_code: int) -> float:
    return GYRO_LSB_PER_DPS[fs_code & 3]


def accel_lsb_per_g(fs_code: int) -> float:
    return ACCEL_LSB_PER_G[fs_code & 3]


def gyro_fs_code(range_dps: int) -> int:
    """FS_SEL code for a gyro range in deg/s (250, 500, 1000, 2000)."""
    if range_dps not in GYRO_RANGES_DPS:
        raise ValueError(
            f"gyro range {range_dps} deg/s not supported; expected one of {GYRO_RANGES_DPS}"
        )
    return GYRO_RANGES_DPS.index(range_dps)


def accel_fs_code(range_g: int) -> int:
    """AFS_SEL code for an accel range in g (2, 4, 8, 16)."""
    if range_g not in ACCEL_RANGES_G:
        raise ValueError(f"accel range {range_g} g not supported; expected one of {ACCEL_RANGES_G}")
    return ACCEL_RANGES_G.index(range_g)


def asa_factor(asa: int) -> float:
    """AK8963 sensitivity adjustment: adjusted = raw * ((ASA - 128) / 256 + 1)."""
    return (asa - 128) / 256.0 + 1.0


def temperature_degc(counts: int) -> float:
    return counts / TEMP_LSB_PER_DEGC + TEMP_OFFSET_DEGC


def temperature_counts(degc: float) -> float:
    return (degc - TEMP_OFFSET_DEGC) * TEMP_LSB_PER_DEGC


def mag_to_accel_axes(x: float, y: float, z: float) -> tuple[float, float, float]:
    """AK8963 axes -> MPU-9250 accel/gyro axes: the magnetometer's X is the accel's Y and its Z
    points the other way, so in accel axes the field is (my, mx, -mz)."""
    return (y, x, -z)


def accel_to_mag_axes(x: float, y: float, z: float) -> tuple[float, float, float]:
    """Inverse of ``mag_to_accel_axes`` (the mapping is its own inverse)."""
    return (y, x, -z)
