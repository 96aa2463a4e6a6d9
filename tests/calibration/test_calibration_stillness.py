"""Stillness blocks: still, shaken, slowly tilted, slowly turned about the vertical."""

from __future__ import annotations

import math

import numpy as np
import pytest
from calibration_sim import Operator, sample

from bridge.calibration.stillness import StillnessMonitor


def blocks_of(monitor: StillnessMonitor, samples: list) -> list:
    return [b for s in samples if (b := monitor.add(s)) is not None]


def test_blocks_follow_sample_time_not_sample_count() -> None:
    for rate in (40.0, 200.0, 1000.0):
        samples = [sample(k / rate, dt=1 / rate) for k in range(int(2 * rate))]
        blocks = blocks_of(StillnessMonitor(), samples)
        assert len(blocks) == 8
        assert all(len(b.gyro) == round(0.25 * rate) for b in blocks)
        assert all(b.still for b in blocks)


def test_a_resting_simulated_device_is_still_at_any_rate() -> None:
    for rate in (100.0, 1000.0):
        op = Operator(seed=4, rate_hz=rate)
        blocks = blocks_of(StillnessMonitor(), list(op.still_samples(5.0)))
        assert len(blocks) == 20
        assert all(b.still for b in blocks), [b.reason for b in blocks if not b.still]


def test_a_tumbling_device_is_not_still_and_says_why() -> None:
    op = Operator(seed=4)
    samples = list(op.tumble_samples(8.0))[6 * 200 :]  # past the tumble's 5 s start
    blocks = blocks_of(StillnessMonitor(), samples)
    assert blocks and not any(b.still for b in blocks)
    assert "the gyro varied by" in blocks[0].reason and "deg/s rms" in blocks[0].reason


def test_a_slow_tilt_is_caught_by_the_accelerometer_drift() -> None:
    """1 deg/s of tilt: every block looks quiet, but gravity moves 0.2 m/s^2 in about 1.2 s."""
    rate = 200.0
    samples = []
    for k in range(int(4 * rate)):
        t = k / rate
        tilt = math.radians(1.0) * t
        g = 9.80665
        samples.append(
            sample(
                t,
                gyro=(math.radians(1.0), 0, 0),
                accel=(0, g * math.sin(tilt), -g * math.cos(tilt)),
            )
        )
    blocks = blocks_of(StillnessMonitor(), samples)
    moved = [b for b in blocks if not b.still]
    assert moved, "a steady tilt must not pass as still"
    assert "the accelerometer changed by" in moved[0].reason
    assert "since it came to rest (limit 0.20)" in moved[0].reason
    first = blocks.index(moved[0])
    assert 4 <= first <= 6  # 0.2 m/s^2 at 0.171 m/s^2 per second: after 1.2 s


def test_a_slow_turn_about_the_vertical_is_caught_by_the_magnetometer() -> None:
    """Gravity does not change and the gyro reads a steady 5 deg/s (it could be its bias): only
    the field turns."""
    rate = 100.0
    samples = []
    for k in range(int(5 * rate)):
        t = k / rate
        yaw = math.radians(5.0) * t
        mag = (20 * math.cos(yaw), -20 * math.sin(yaw), 40.0)
        samples.append(sample(t, gyro=(0, 0, math.radians(5.0)), mag=mag, dt=1 / rate))
    blocks = blocks_of(StillnessMonitor(), samples)
    moved = [b for b in blocks if not b.still]
    assert moved and "the magnetometer changed by" in moved[0].reason
    assert "it is turning" in moved[0].reason


def test_a_fast_steady_turn_is_caught_by_the_gyro_rate() -> None:
    samples = [sample(k / 200, gyro=(0, 0, math.radians(15.0)), mag=None) for k in range(100)]
    blocks = blocks_of(StillnessMonitor(), samples)
    assert not blocks[0].still
    assert "the gyro reads 15.0 deg/s (limit 10.0)" in blocks[0].reason


def test_samples_are_copied_so_calibrating_them_afterwards_changes_nothing() -> None:
    monitor = StillnessMonitor()
    block = None
    for k in range(50):
        s = sample(k / 200)
        block = monitor.add(s) or block
        s.accel_mps2 = np.zeros(3)  # what Calibrator.apply does to the same object
        s.gyro_rads[:] = 99.0  # and even an in-place change
    assert block is not None
    assert block.accel_mean[2] == pytest.approx(-9.80665, abs=1e-12)
    assert np.all(block.gyro == 0.0)


def test_a_moderate_tilting_turn_within_one_block_is_caught() -> None:
    """8 deg/s about x from level: the block looks quiet (std, rate) but gravity swings by
    0.34 m/s^2 across it, more than ArduPilot's 0.2."""
    rate, g = 200.0, 9.80665
    w = math.radians(8.0)
    samples = [
        sample(
            k / rate,
            gyro=(w, 0, 0),
            accel=(0, g * math.sin(w * k / rate), -g * math.cos(w * k / rate)),
        )
        for k in range(50)
    ]
    (block,) = blocks_of(StillnessMonitor(), samples)
    assert not block.still
    assert "within 0.25 s (limit 0.20): it is tilting" in block.reason


def test_non_finite_values_make_a_block_not_still() -> None:
    samples = [sample(k / 200) for k in range(50)]
    samples[10].accel_mps2[1] = math.nan
    samples[20].mag_ut = np.array([math.nan, 0, 0])
    (block,) = blocks_of(StillnessMonitor(), samples)
    assert not block.still
    assert block.reason == "1 of 50 samples hold non-finite gyro or accelerometer values"
    assert len(block.mag) == 49


def test_a_clock_that_goes_back_starts_a_new_block() -> None:
    monitor = StillnessMonitor()
    early = [sample(100 + k / 200) for k in range(30)]
    late = [sample(k / 200) for k in range(50)]
    blocks = blocks_of(monitor, early + late)
    assert len(blocks) == 1
    assert blocks[0].start_s == 0.0 and len(blocks[0].gyro) == 50
