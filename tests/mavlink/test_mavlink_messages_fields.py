"""The builders' fields against the obvious element-by-element conversion (``f32`` of each
NumPy element), on random values with NaN, infinities and values beyond float32's range."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mavlink_testkit import make_estimate

from bridge.mavlink import messages

SPECIALS = (math.nan, math.inf, -math.inf, 1e39, -1e39, 3.4e38, -0.0, 1e-45)


def values(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=n) * 10.0 ** rng.integers(-3, 5)
    v[rng.integers(n)] = rng.choice(SPECIALS)
    return v


def same(a: float, b: float) -> bool:
    """Equal as float fields: the same bits, NaN equal to NaN."""
    return (math.isnan(a) and math.isnan(b)) or (
        a == b and math.copysign(1, a) == math.copysign(1, b)
    )


@pytest.mark.parametrize("seed", range(20))
def test_attitude_fields_are_each_element_as_float32_carries_it(seed: int) -> None:
    rng = np.random.default_rng(seed)
    euler, rates, quaternion = values(rng, 3), values(rng, 3), values(rng, 4)
    estimate = make_estimate(1.0, quaternion=quaternion, euler_rad=euler, rates_rads=rates)
    att = messages.attitude(1.0, estimate)
    got = (att.roll, att.pitch, att.yaw, att.rollspeed, att.pitchspeed, att.yawspeed)
    expected = [messages.f32(float(euler[i])) for i in range(3)]
    expected += [messages.f32(float(rates[i])) for i in range(3)]
    assert all(same(g, e) for g, e in zip(got, expected, strict=True))
    q = messages.attitude_quaternion(1.0, estimate)
    expected_q = [messages.f32(float(quaternion[i])) for i in range(4)]
    assert all(same(g, e) for g, e in zip((q.q1, q.q2, q.q3, q.q4), expected_q, strict=True))


@pytest.mark.parametrize("seed", range(20))
def test_covariance_triangle_is_each_element_as_float32_carries_it(seed: int) -> None:
    rng = np.random.default_rng(seed)
    matrix = values(rng, 36).reshape(6, 6)
    expected = [messages.f32(float(matrix[i, j])) for i in range(6) for j in range(i, 6)]
    got = messages.covariance_triangle(matrix)
    assert len(got) == messages.COVARIANCE_TRIANGLE_LENGTH
    assert all(same(g, e) for g, e in zip(got, expected, strict=True))
