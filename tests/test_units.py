"""Counts -> SI against values computed by hand from the datasheet sensitivities."""

import math

import numpy as np
import pytest

from bridge.records import DeviceInfo, MagStatus, RawSample
from bridge.rotations import rotation_matrix
from bridge.units import UnitConverter, UnitsSettings

G = 9.80665


def raw(accel=(0, 0, 0), gyro=(0, 0, 0), mag=(0, 0, 0), temperature=None, status=MagStatus.NEW):
    return RawSample(accel=accel, gyro=gyro, mag=mag, temperature=temperature, mag_status=status)


def test_report_mounting_level_device_reads_minus_g_on_body_z():
    # IMU z up reads +1 g (16384 counts at +/-2 g); the body frame is FRD, so z reads -g.
    conv = UnitConverter()
    s = conv.convert(raw(accel=(0, 0, 16384)), 0.0, 0.005)
    assert s.accel_mps2 == pytest.approx([0.0, 0.0, -G])


def test_report_mounting_axes_imu_y_forward():
    conv = UnitConverter()
    # IMU y is forward (body x), IMU x is right (body y).
    s = conv.convert(raw(accel=(8192, 4096, 0), gyro=(131, 262, 393)), 0.0, 0.005)
    assert s.accel_mps2 == pytest.approx([0.25 * G, 0.5 * G, 0.0])
    d = math.radians(1.0)
    assert s.gyro_rads == pytest.approx([2 * d, 1 * d, -3 * d])


def test_ranges_from_info():
    conv = UnitConverter(UnitsSettings(board_orientation="NONE"))
    conv.set_device_info(DeviceInfo(gyro_fs_code=3, accel_fs_code=3))
    s = conv.convert(raw(accel=(2048, -4096, 1024), gyro=(164, -328, 16)), 0.0, 0.005)
    assert s.accel_mps2 == pytest.approx([G, -2 * G, 0.5 * G])
    d = math.radians(1.0)
    assert s.gyro_rads == pytest.approx([10 * d, -20 * d, 16 / 16.4 * d])


def test_magnetometer_asa_and_axis_alignment():
    conv = UnitConverter(UnitsSettings(board_orientation="NONE"))
    # ASA 176 -> (176-128)/256+1 = 1.1875; 128 -> 1.0; 64 -> 0.75.
    conv.set_device_info(DeviceInfo(asa=(176, 128, 64)))
    s = conv.convert(raw(mag=(100, 200, 300)), 0.0, 0.005)
    ak = np.array([100 * 1.1875, 200 * 1.0, 300 * 0.75]) * 0.15
    # In accel axes the field is (my, mx, -mz).
    assert s.mag_ut == pytest.approx([ak[1], ak[0], -ak[2]])


def test_magnetometer_board_rotation_applies_to_all_sensors():
    settings = UnitsSettings(board_orientation="YAW_90")
    conv = UnitConverter(settings)
    s = conv.convert(raw(accel=(16384, 0, 0), gyro=(131, 0, 0), mag=(0, 100, 0)), 0.0, 0.005)
    r = rotation_matrix("YAW_90")
    assert s.accel_mps2 == pytest.approx(r @ [G, 0, 0])
    assert s.gyro_rads == pytest.approx(r @ [math.radians(1), 0, 0])
    assert s.mag_ut == pytest.approx(r @ [15.0, 0, 0])


@pytest.mark.parametrize("status", [0, MagStatus.NEW | MagStatus.OVERFLOW, MagStatus.ERROR])
def test_stale_or_invalid_magnetometer_is_none(status):
    s = UnitConverter().convert(raw(mag=(1, 2, 3), status=status), 0.0, 0.005)
    assert s.mag_ut is None


def test_temperature():
    conv = UnitConverter()
    assert math.isnan(conv.convert(raw(), 0.0, 0.005).temperature_c)
    s = conv.convert(raw(temperature=3339), 0.0, 0.005)
    assert s.temperature_c == pytest.approx(3339 / 333.87 + 21.0)


def test_rotation_names():
    assert rotation_matrix("ROTATION_ROLL_180_YAW_90") == pytest.approx(
        np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    )
    # ArduPilot notes these two pairs are the same rotation.
    assert rotation_matrix("PITCH_180_YAW_90") == pytest.approx(rotation_matrix("ROLL_180_YAW_270"))
    assert rotation_matrix(27) == pytest.approx(rotation_matrix(10))
    for n in range(44):
        if n == 38:
            continue
        m = rotation_matrix(n)
        assert m @ m.T == pytest.approx(np.eye(3))
        assert np.linalg.det(m) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="unknown board orientation"):
        rotation_matrix("SIDEWAYS")


def test_the_float_product_agrees_with_numpys_matrix_product() -> None:
    """``convert`` multiplies by the folded matrices in plain floats; the reference is numpy's
    ``m @ v`` on the same matrix, for every board orientation and random counts."""
    from bridge.float_maps import product
    from bridge.float_maps import rows as to_rows
    from bridge.rotations import ROTATION_NAMES

    rng = np.random.default_rng(7)
    for name in ROTATION_NAMES.values():
        m = rotation_matrix(name) * (np.pi / 180.0 / 131.0)
        rows = to_rows(m)
        for _ in range(50):
            v = tuple(int(x) for x in rng.integers(-32768, 32768, 3))
            expected = m @ np.asarray(v, dtype=float)
            assert np.allclose(product(rows, v), expected, rtol=0.0, atol=1e-14)
