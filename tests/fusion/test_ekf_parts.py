"""The ``ekf``'s rest detector and magnetic field reference on their own."""

from __future__ import annotations

import math

import pytest

from bridge.fusion.ekf_settings import DEFAULT_EKF_SETTINGS, EkfSettings
from bridge.fusion.field_reference import FieldReference
from bridge.fusion.rest import RestDetector

G = 9.80665
DT = 0.005
T = 0.04  # one correction interval at 25 Hz
DIP = math.radians(60.0)


def feed_still(rest: RestDetector, seconds: float, rate_rads: float = 0.0) -> None:
    for _ in range(round(seconds / DT)):
        rest.update(0.0, 0.0, rate_rads, 0.0, 0.0, -G, 0.0, 0.0, 0.0, DT)


def test_still_from_the_start_is_rest_at_once_and_after_motion_only_after_rest_min_s() -> None:
    s = DEFAULT_EKF_SETTINGS
    rest = RestDetector(s)
    feed_still(rest, DT)
    assert rest.at_rest
    feed_still(rest, 0.5, rate_rads=1.0)  # half a second turning at 57 deg/s
    assert not rest.at_rest
    # The gyro low-pass falls below the threshold about 1 s later; rest needs rest_min_s more.
    feed_still(rest, 1.0 + 0.5 * s.rest_min_s)
    assert not rest.at_rest
    feed_still(rest, s.rest_min_s)
    assert rest.at_rest
    rest.update(0.0, 0.0, 0.0, 0.0, 0.0, -G, 1.0, 0.0, 0.0, DT)  # a push: linear acceleration
    assert not rest.at_rest


def test_rest_gyro_teaches_the_bias_only_in_hindsight() -> None:
    s = EkfSettings(rest_lookback_s=0.2, correction_rate_hz=25.0)  # 5 intervals
    rest = RestDetector(s)
    means = [(0.001 * i, 0.0, 0.0) for i in range(8)]
    out = [rest.bias_measurement(m) for m in means]
    assert out[:5] == [None] * 5
    assert out[5:] == means[:3]  # each one 5 intervals late
    assert rest.bias_measurement(None) is None  # motion: the queue is dropped
    assert [rest.bias_measurement(m) for m in means[:5]] == [None] * 5


def test_field_reference_rejects_a_disturbance_and_recovers_with_a_stronger_compass() -> None:
    s = DEFAULT_EKF_SETTINGS
    ref = FieldReference(s)
    t = 0.0
    while t < s.mag_reference_settle_s + 1.0:  # settle on a 50 uT field dipping 60 deg
        assert ref.check(50.0, DIP, T, turning=False)
        t += T
    assert ref.noise_factor(T) == 1.0
    assert not ref.check(65.0, DIP, T, turning=False)  # 30 % stronger: a magnet nearby
    assert ref.disturbed
    assert not ref.check(50.0, DIP + math.radians(15.0), T, turning=False)  # dip off
    # Back to normal: used again only after mag_min_undisturbed_s.
    n_wait = math.ceil(s.mag_min_undisturbed_s / T)
    results = [ref.check(50.0, DIP, T, turning=False) for _ in range(n_wait + 1)]
    assert not any(results[: n_wait - 1]) and results[-1]
    assert not ref.disturbed
    recovering = [ref.noise_factor(T) for _ in range(round(s.mag_recovery_s / T) + 5)]
    assert recovering[0] == s.mag_recovery_factor and recovering[-1] == 1.0


@pytest.mark.parametrize("turning", [True, False])
def test_a_new_steady_field_becomes_the_reference_only_while_turning(turning: bool) -> None:
    s = DEFAULT_EKF_SETTINGS
    ref = FieldReference(s)
    for _ in range(round((s.mag_reference_settle_s + 1.0) / T)):
        ref.check(50.0, DIP, T, turning=False)
    n = round((s.mag_new_reference_s + 1.0) / T)
    results = [ref.check(40.0, math.radians(55.0), T, turning=turning) for _ in range(n)]
    if turning:
        first = results.index(True)
        assert first * T == pytest.approx(s.mag_new_reference_s, abs=3 * T)
        assert all(results[first:]) and not ref.disturbed
    else:
        assert not any(results) and ref.disturbed
