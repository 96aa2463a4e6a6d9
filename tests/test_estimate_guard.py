"""A NaN inside an estimator never reaches the output: the guard resets it and the sample goes
to the fresh estimator; a healthy estimator is left alone."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from bridge_harness import estimate_is_finite as finite

from bridge.estimate_guard import guarded_update
from bridge.fusion.interface import create_estimator
from bridge.records import ImuSample

POISON = {"ekf": {"gyro_bias_rads": [math.nan] * 3}, "report2015": {"yaw_rad": math.nan}}


def _level(k: int) -> ImuSample:
    return ImuSample(
        time_s=k * 0.005,
        dt_s=0.005,
        gyro_rads=np.array([0.001, -0.002, 0.0005]),
        accel_mps2=np.array([0.0, 0.0, -9.80665]),
        mag_ut=np.array([20.0, 0.0, 40.0]),
    )


@pytest.mark.parametrize("name", sorted(POISON))
def test_a_poisoned_estimator_is_reset_and_a_healthy_one_untouched(name: str) -> None:
    estimator = create_estimator(name, rate_hz=200.0)
    for k in range(200):
        assert not guarded_update(estimator, _level(k), 0.005)
        assert finite(estimator.estimate(k * 0.005))
    state = dataclasses.replace(estimator.get_state(), **POISON[name])
    estimator.set_state(state)
    assert guarded_update(estimator, _level(200), 0.005)  # reset
    assert finite(estimator.estimate(1.0))
    assert not guarded_update(estimator, _level(201), 0.005)
    assert finite(estimator.estimate(1.005))
