"""The ``ekf``'s parts on their own: rest detector, magnetic field reference, gravity low-pass."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from bridge import quaternion as Q
from bridge.fusion.ekf_gravity import GravityUpdate
from bridge.fusion.ekf_settings import DEFAULT_EKF_SETTINGS, EkfSettings
from bridge.fusion.ekf_state import EkfCoefficients, EkfState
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


def gravity_part(**overrides: float) -> tuple[GravityUpdate, EkfState]:
    """The ekf's gravity step with these settings, and a fresh state for it to work on."""
    settings = EkfSettings(**overrides)
    coefficients = EkfCoefficients.from_settings(settings, 200.0)
    gravity = GravityUpdate(settings, coefficients, FieldReference(settings))
    return gravity, EkfState.initial(settings, {})


def test_gravity_lowpass_is_a_second_order_butterworth() -> None:
    t = 0.04
    fc = math.sqrt(2.0) / (2.0 * math.pi * 1.0)
    grav, st = gravity_part(accel_tau_s=1.0)
    assert grav.lowpass(st, 1.0, 1.0, 1.0, t) == pytest.approx((1.0, 1.0, 1.0))  # steady start
    for _ in range(200):
        y = grav.lowpass(st, 1.0, 1.0, 1.0, t)
    assert y == pytest.approx((1.0, 1.0, 1.0))  # unity DC gain
    # Closed form of a Butterworth filter: -3 dB at the cutoff, -12 dB per octave beyond.
    for f, gain in ((fc, 1 / math.sqrt(2)), (4 * fc, 1 / math.sqrt(1 + 4**4))):
        grav, st = gravity_part(accel_tau_s=1.0)
        grav.lowpass(st, 0.0, 0.0, 0.0, t)
        peak = 0.0
        for k in range(4000):
            y = grav.lowpass(st, math.sin(2 * math.pi * f * k * t), 0.0, 0.0, t)
            if k > 2000:
                peak = max(peak, y[0])
        assert peak == pytest.approx(gain, rel=0.05)


def test_lag_model_is_the_lowpass_memory_of_the_drift_integrals() -> None:
    """Reference check: X = S - lowpass(S) for the cumulative drift integrals S, against the
    Butterworth difference equation written out (direct form I, steady start)."""
    rng = np.random.default_rng(3)
    grav, st = gravity_part(accel_tau_s=0.7)
    t = 0.04
    grav.lowpass(st, 0.0, 0.0, -G, t)  # sets the coefficients for intervals of t
    b0, b1, b2, a1, a2 = grav.coefficients
    total = np.zeros((3, 8))
    xs, got = [], []
    for _ in range(300):
        c = rng.standard_normal((3, 3)) * t
        d = rng.standard_normal((3, 3)) * t
        bias = rng.standard_normal(3) * 0.01
        scale = rng.standard_normal(3) * 0.01
        total = total + np.column_stack([c, d, c @ bias, d @ scale])
        xs.append(total)
        got.append(grav.lag_step(st, c, d, bias, scale))
    x = np.array(xs)
    y = np.empty_like(x)
    for n in range(len(x)):
        xm1, xm2 = x[max(n - 1, 0)], x[max(n - 2, 0)]
        ym1 = y[n - 1] if n >= 1 else x[0]
        ym2 = y[n - 2] if n >= 2 else x[0]
        y[n] = b0 * x[n] + b1 * xm1 + b2 * xm2 - a1 * ym1 - a2 * ym2
    np.testing.assert_allclose(np.array(got), x - y, atol=1e-9)
    # Its rows live in the estimate's earth frame: an attitude correction turns them along, as
    # it turns the filtered gravity.
    before = copy.deepcopy(st)
    dq = Q.exp((0.01, -0.02, 0.03))
    grav.rotate_memory(st, dq)
    rot = Q.to_matrix(dq)
    np.testing.assert_allclose(st.drift_lowpass_z1, rot @ before.drift_lowpass_z1, atol=1e-12)
    np.testing.assert_allclose(st.drift_lowpass_z2, rot @ before.drift_lowpass_z2, atol=1e-12)
    np.testing.assert_allclose(st.gravity_lowpass_mps2, rot @ before.gravity_lowpass_mps2)
    np.testing.assert_allclose(st.gravity_lowpass_z1_mps2, rot @ before.gravity_lowpass_z1_mps2)
