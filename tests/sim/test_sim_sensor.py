"""The MPU-9250 + AK8963 model: exact inversion, the error chain, noise, saturation, flags."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from bridge import mpu9250
from bridge import quaternion as qm
from bridge.records import DeviceInfo, MagStatus, RawSample
from bridge.rotations import DEFAULT_BOARD_ORIENTATION, rotation_matrix
from bridge.sim.earth import DEFAULT_FIELD, GRAVITY_MPS2, MagneticField
from bridge.sim.motion import TruthState
from bridge.sim.scenarios import create_scenario
from bridge.sim.sensor import (
    DEFAULT_DEVICE_ERRORS,
    DEFAULT_SIM_INFO,
    PERFECT_DEVICE,
    Mpu9250Model,
    SensorErrors,
)

QUIET_DEFAULTS = replace(
    DEFAULT_DEVICE_ERRORS,
    gyro_bias_random_walk_rads_per_sqrt_s=0.0,
    gyro_noise_density_rads_per_sqrt_hz=0.0,
    accel_noise_density_mps2_per_sqrt_hz=0.0,
    mag_noise_ut=0.0,
    temperature_rise_degc=10.0,
    temperature_time_constant_s=4.0,
)
"""Every systematic error of the default board, no randomness, a fast visible warm-up."""


def _truths(
    name: str, rate_hz: float, count: int, seed: int = 0, start_s: float = 0.0
) -> list[TruthState]:
    scenario = create_scenario(name, seed)
    return [scenario.truth(start_s + i / rate_hz) for i in range(count)]


def _static_truth(
    omega_body: tuple[float, float, float] = (0.0, 0.0, 0.0),
    force_body: tuple[float, float, float] = (0.0, 0.0, -GRAVITY_MPS2),
    time_s: float = 0.0,
) -> TruthState:
    return TruthState(
        time_s=time_s,
        quaternion=np.array([1.0, 0.0, 0.0, 0.0]),
        angular_velocity_rads=np.array(omega_body),
        specific_force_mps2=np.array(force_body),
        position_m=np.zeros(3),
        velocity_mps=np.zeros(3),
        acceleration_mps2=np.zeros(3),
    )


def _to_si(raw: RawSample, info: DeviceInfo, orientation: str) -> tuple[np.ndarray, ...]:
    """Counts back to SI in body axes, written out by hand from the datasheet conventions."""
    r = rotation_matrix(orientation)
    gyro_imu = np.radians(np.array(raw.gyro) / mpu9250.GYRO_LSB_PER_DPS[info.gyro_fs_code])
    accel_imu = np.array(raw.accel) / mpu9250.ACCEL_LSB_PER_G[info.accel_fs_code] * 9.80665
    ak_ut = np.array(raw.mag) * 0.15 * np.array([(a - 128) / 256 + 1 for a in info.asa])
    mag_imu = np.array([ak_ut[1], ak_ut[0], -ak_ut[2]])  # AK8963 x = accel y, z opposite
    temperature = raw.temperature / 333.87 + 21.0  # type: ignore[operator]
    return r @ gyro_imu, r @ accel_imu, r @ mag_imu, np.array(temperature)


@pytest.mark.parametrize("scenario", ["tumble", "smr-square", "still"])
@pytest.mark.parametrize("orientation", [DEFAULT_BOARD_ORIENTATION, "NONE", "YAW_45", "PITCH_90"])
@pytest.mark.parametrize("fs", [0, 3])
def test_perfect_device_inverts_exactly(scenario: str, orientation: str, fs: int) -> None:
    info = replace(DEFAULT_SIM_INFO, gyro_fs_code=fs, accel_fs_code=fs)
    model = Mpu9250Model(PERFECT_DEVICE, info, orientation)
    gyro_lsb = math.radians(1.0 / mpu9250.GYRO_LSB_PER_DPS[fs])
    accel_lsb = 9.80665 / mpu9250.ACCEL_LSB_PER_G[fs]
    mag_lsb = 0.15 * max((a - 128) / 256 + 1 for a in info.asa)
    field = DEFAULT_FIELD.ned_ut()
    for i, truth in enumerate(_truths(scenario, 200.0, 600)):
        raw = model.sample(truth, 0.005, mag_due=True)
        assert raw.mag_status == MagStatus.NEW
        gyro, accel, mag, temperature = _to_si(raw, info, orientation)
        mag_truth = qm.to_matrix(truth.quaternion).T @ field
        assert np.abs(gyro - truth.angular_velocity_rads).max() <= gyro_lsb, i
        assert np.abs(accel - truth.specific_force_mps2).max() <= accel_lsb, i
        assert np.abs(mag - mag_truth).max() <= mag_lsb, i
        assert abs(temperature - 25.0) <= 1.0 / 333.87


def test_errors_follow_the_documented_chain() -> None:
    """Reference: the error chain written out with numpy, step by step, against the model's
    fast precomputed path. Both round the same value, so they agree to the count (a value
    landing within float noise of .5 may differ by one)."""
    errors = QUIET_DEFAULTS
    info = DEFAULT_SIM_INFO
    model = Mpu9250Model(errors, info)
    r = rotation_matrix(DEFAULT_BOARD_ORIENTATION)
    soft = np.array(errors.mag_soft_iron).reshape(3, 3)
    asa = np.array([mpu9250.asa_factor(a) for a in info.asa])
    dt = 0.005
    diffs = []
    for i, truth in enumerate(_truths("tumble", 200.0, 3000), start=1):
        raw = model.sample(truth, dt, mag_due=True)
        temperature = 24.0 + 10.0 * (1.0 - math.exp(-i * dt / 4.0))
        bias = np.array(errors.gyro_bias_rads) + np.array(
            errors.gyro_bias_temp_coeff_rads_per_degc
        ) * (temperature - 24.0)
        gyro = (1 + np.array(errors.gyro_scale_error)) * (r.T @ truth.angular_velocity_rads) + bias
        accel = (1 + np.array(errors.accel_scale_error)) * (r.T @ truth.specific_force_mps2)
        accel += np.array(errors.accel_offset_mps2)
        m_imu = r.T @ qm.to_matrix(truth.quaternion).T @ DEFAULT_FIELD.ned_ut()
        m_imu = soft @ m_imu + np.array(errors.mag_hard_iron_ut)
        m_ak = np.array(mpu9250.accel_to_mag_axes(*m_imu))
        expected = np.concatenate(
            (
                np.rint(np.degrees(gyro) * 131.0),
                np.rint(accel / 9.80665 * 16384.0),
                np.rint(m_ak / (0.15 * asa)),
                [round(mpu9250.temperature_counts(temperature))],
            )
        )
        got = np.array([*raw.gyro, *raw.accel, *raw.mag, raw.temperature])
        diffs.append(got - expected)
        np.testing.assert_allclose(model.gyro_bias_rads, bias, atol=1e-15)
    diffs = np.array(diffs)
    assert np.abs(diffs).max() <= 1
    assert np.count_nonzero(diffs) <= 3
    # The warm-up reached most of its rise and the bias followed it.
    assert model.temperature_degc > 33.0


def _noise_model(rate_hz: float, **changes: float) -> tuple[Mpu9250Model, float]:
    errors = replace(PERFECT_DEVICE, **changes)
    return Mpu9250Model(errors, DEFAULT_SIM_INFO, seed=42), 1.0 / rate_hz


@pytest.mark.parametrize("rate_hz", [200.0, 1000.0])
def test_gyro_and_accel_noise_match_the_density(rate_hz: float) -> None:
    model, dt = _noise_model(
        rate_hz,
        gyro_noise_density_rads_per_sqrt_hz=DEFAULT_DEVICE_ERRORS.gyro_noise_density_rads_per_sqrt_hz,
        accel_noise_density_mps2_per_sqrt_hz=DEFAULT_DEVICE_ERRORS.accel_noise_density_mps2_per_sqrt_hz,
    )
    truth = _static_truth()
    raws = [model.sample(replace(truth, time_s=i * dt), dt, mag_due=False) for i in range(20000)]
    gyro = np.array([r.gyro for r in raws], dtype=float)
    accel = np.array([r.accel for r in raws], dtype=float)
    band = math.sqrt(rate_hz / 2.0)
    gyro_sigma = 0.01 * band * 131.0  # 0.01 deg/s/sqrt(Hz), in counts
    accel_sigma = 300e-6 * band * 16384.0  # 300 ug/sqrt(Hz), in counts
    quantisation = 1.0 / 12.0
    np.testing.assert_allclose(gyro.std(axis=0), math.sqrt(gyro_sigma**2 + quantisation), rtol=0.04)
    np.testing.assert_allclose(
        accel.std(axis=0), math.sqrt(accel_sigma**2 + quantisation), rtol=0.04
    )
    np.testing.assert_allclose(gyro.mean(axis=0), 0.0, atol=4 * gyro_sigma / math.sqrt(20000))
    # Level and still: only the z axis sees gravity (+1 g in the IMU's z, which points up).
    np.testing.assert_allclose(accel.mean(axis=0), [0, 0, 16384], atol=4 * accel_sigma / 141)
    # Axes independent.
    assert abs(np.corrcoef(gyro.T)[0, 1]) < 0.05


def test_mag_noise_is_per_sample_rms_in_ut() -> None:
    model, dt = _noise_model(100.0, mag_noise_ut=0.3)
    truth = _static_truth()
    raws = [model.sample(replace(truth, time_s=i * dt), dt, mag_due=True) for i in range(10000)]
    mag = np.array([r.mag for r in raws], dtype=float)
    ut_per_count = 0.15 * np.array([mpu9250.asa_factor(a) for a in DEFAULT_SIM_INFO.asa])
    expected = np.sqrt((0.3 / ut_per_count) ** 2 + 1.0 / 12.0)
    np.testing.assert_allclose(mag.std(axis=0), expected, rtol=0.05)


def test_gyro_bias_random_walk_grows_with_sqrt_time() -> None:
    """Increments of the bias over 1 s have variance rw^2 * 1 s (seeded, 300 increments)."""
    rw_dps = 1.0
    model, dt = _noise_model(200.0, gyro_bias_random_walk_rads_per_sqrt_s=math.radians(rw_dps))
    truth = _static_truth()
    gyro = np.array(
        [model.sample(replace(truth, time_s=i * dt), dt, False).gyro for i in range(20001)],
        dtype=float,
    )
    increments = (gyro[200::200] - gyro[:-200:200]) / 131.0  # deg/s over 1 s
    assert increments.shape == (100, 3)
    variance = float(np.mean(increments**2))
    assert 0.75 < variance / rw_dps**2 < 1.3


def test_int16_saturation() -> None:
    model = Mpu9250Model(PERFECT_DEVICE)
    fast = math.radians(300.0)
    # Default mounting: IMU z points up, so body z (down) maps to -IMU z.
    raw = model.sample(_static_truth((0, 0, fast), (0, 0, -3 * GRAVITY_MPS2)), 0.005, False)
    assert raw.gyro[2] == -32768
    assert raw.accel[2] == 32767
    raw = model.sample(_static_truth((0, 0, -fast), (0, 0, 3 * GRAVITY_MPS2)), 0.005, False)
    assert raw.gyro[2] == 32767
    assert raw.accel[2] == -32768
    model.set_ranges(1, 2, 3)  # 500 deg/s, 8 g: no longer saturated
    raw = model.sample(_static_truth((0, 0, fast), (0, 0, -3 * GRAVITY_MPS2)), 0.005, False)
    assert raw.gyro[2] == round(-300.0 * 65.5)
    assert raw.accel[2] == round(3 * 4096.0)


def test_mag_overflow_sets_the_flag_and_clips() -> None:
    strong = MagneticField(intensity_ut=6000.0, inclination_deg=90.0, declination_deg=0.0)
    model = Mpu9250Model(PERFECT_DEVICE, field=strong)
    raw = model.sample(_static_truth(), 0.005, mag_due=True)
    assert raw.mag_status == MagStatus.NEW | MagStatus.OVERFLOW
    # Field down in body = -IMU z = +AK8963 z.
    assert raw.mag == (0, 0, 32760)
    stale = model.sample(_static_truth(time_s=0.005), 0.005, mag_due=False)
    assert stale.mag == raw.mag
    assert stale.mag_status == MagStatus.OVERFLOW
    normal = Mpu9250Model(PERFECT_DEVICE).sample(_static_truth(), 0.005, mag_due=True)
    assert normal.mag_status == MagStatus.NEW
    assert max(abs(c) for c in normal.mag) < 1000


def test_mag_is_fresh_only_when_due() -> None:
    model = Mpu9250Model(DEFAULT_DEVICE_ERRORS, seed=3)
    truths = _truths("tumble", 200.0, 40, start_s=10.0)  # tumbling, past the pick-up
    first = model.sample(truths[0], 0.005, mag_due=False)
    assert first.mag == (0, 0, 0) and first.mag_status == 0  # nothing read yet
    previous = None
    for i, truth in enumerate(truths[1:], start=1):
        due = i % 2 == 1
        raw = model.sample(truth, 0.005, mag_due=due)
        if due:
            assert raw.mag_status == MagStatus.NEW
            assert raw.mag != previous  # tumbling: a new reading differs
        else:
            assert raw.mag == previous
            assert raw.mag_status == 0
        previous = raw.mag


def test_mag_overrun_when_reads_are_too_far_apart() -> None:
    model = Mpu9250Model(PERFECT_DEVICE)
    statuses = [
        model.sample(_static_truth(time_s=i * 0.01), 0.01, True).mag_status for i in range(3)
    ]
    assert statuses == [MagStatus.NEW] * 3  # 100 Hz reads keep up with the AK8963
    slow = Mpu9250Model(PERFECT_DEVICE)
    statuses = [
        slow.sample(_static_truth(time_s=i * 0.02), 0.02, True).mag_status for i in range(3)
    ]
    assert statuses == [
        MagStatus.NEW,
        MagStatus.NEW | MagStatus.OVERRUN,
        MagStatus.NEW | MagStatus.OVERRUN,
    ]


def test_same_seed_same_samples_other_seed_other_noise() -> None:
    truths = _truths("smr-square", 200.0, 500)
    a = Mpu9250Model(seed=9)
    b = Mpu9250Model(seed=9)
    c = Mpu9250Model(seed=10)
    run_a = [a.sample(t, 0.005, i % 2 == 0) for i, t in enumerate(truths)]
    run_b = [b.sample(t, 0.005, i % 2 == 0) for i, t in enumerate(truths)]
    run_c = [c.sample(t, 0.005, i % 2 == 0) for i, t in enumerate(truths)]
    assert run_a == run_b
    assert sum(x.gyro != y.gyro for x, y in zip(run_a, run_c, strict=True)) > 400


def test_default_errors_are_visible() -> None:
    """An uncalibrated default board at rest reads the documented offsets (sanity of units)."""
    model = Mpu9250Model(QUIET_DEFAULTS)
    raw = model.sample(_static_truth(), 0.005, True)
    gyro_dps = np.array(raw.gyro) / 131.0
    np.testing.assert_allclose(gyro_dps, [1.1, -0.8, 0.6], atol=0.02)
    accel = np.array(raw.accel) / 16384.0 * 9.80665
    np.testing.assert_allclose(accel - [0, 0, 9.80665 * 1.01], [0.25, -0.32, 0.38], atol=0.002)
    assert model.temperature_degc == pytest.approx(24.0, abs=0.02)  # just powered on
    assert raw.temperature is not None
    assert abs(mpu9250.temperature_degc(raw.temperature) - model.temperature_degc) <= 1 / 333.87
    assert model.info.asa == (176, 177, 165)


@pytest.mark.parametrize(
    "changes",
    [
        {"gyro_bias_rads": (0.0, 0.0)},
        {"mag_soft_iron": (1.0, 0.0, 0.0)},
        {"mag_noise_ut": -0.1},
        {"accel_offset_mps2": (0.0, math.nan, 0.0)},
        {"temperature_time_constant_s": 0.0},
    ],
)
def test_bad_errors_are_rejected(changes: dict[str, object]) -> None:
    with pytest.raises(ValueError, match=r"SensorErrors|temperature_time_constant"):
        SensorErrors(**changes)  # type: ignore[arg-type]


def test_bad_configuration_is_rejected() -> None:
    model = Mpu9250Model()
    with pytest.raises(ValueError, match="full-scale codes"):
        model.set_ranges(4, 0, 3)
    with pytest.raises(ValueError, match="DLPF_CFG"):
        model.set_ranges(0, 0, 9)
    assert model.info == DEFAULT_SIM_INFO  # unchanged after a rejected command
    with pytest.raises(ValueError, match="dt_s"):
        model.sample(_static_truth(), 0.0, True)
