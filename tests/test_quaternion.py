"""Quaternion helpers against closed forms and independent numpy constructions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge import quaternion as qm
from bridge.rotations import rotation_matrix

HALF = math.sqrt(0.5)


def rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def random_quaternions(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@pytest.mark.parametrize(
    ("axis", "v", "expected"),
    [
        ((1, 0, 0), (0, 1, 0), (0, 0, 1)),  # roll +90: right wing -> down
        ((1, 0, 0), (0, 0, 1), (0, -1, 0)),
        ((0, 1, 0), (1, 0, 0), (0, 0, -1)),  # pitch +90: nose -> up (NED z negative)
        ((0, 1, 0), (0, 0, 1), (1, 0, 0)),
        ((0, 0, 1), (1, 0, 0), (0, 1, 0)),  # yaw +90: north -> east
        ((0, 0, 1), (0, 1, 0), (-1, 0, 0)),
    ],
)
def test_90_degree_rotations(axis, v, expected) -> None:
    q = qm.from_axis_angle(axis, math.pi / 2)
    assert q == pytest.approx((HALF, *(HALF * a for a in axis)), abs=1e-15)
    assert qm.rotate(q, v) == pytest.approx(expected, abs=1e-15)
    assert qm.to_matrix(q) @ np.array(v, float) == pytest.approx(expected, abs=1e-15)
    assert qm.rotate_inverse(q, expected) == pytest.approx(v, abs=1e-15)


def test_single_axis_euler_matches_axis_angle() -> None:
    a = 0.7
    assert qm.from_euler(a, 0, 0) == pytest.approx(qm.from_axis_angle((1, 0, 0), a), abs=1e-15)
    assert qm.from_euler(0, a, 0) == pytest.approx(qm.from_axis_angle((0, 1, 0), a), abs=1e-15)
    assert qm.from_euler(0, 0, a) == pytest.approx(qm.from_axis_angle((0, 0, 1), a), abs=1e-15)


def test_from_euler_is_zyx() -> None:
    rng = np.random.default_rng(1)
    for roll, pitch, yaw in rng.uniform(-3, 3, size=(50, 3)):
        expected = rz(yaw) @ ry(pitch) @ rx(roll)
        q = qm.from_euler(roll, pitch, yaw)
        np.testing.assert_allclose(qm.to_matrix(q), expected, atol=1e-14)
        q_prod = qm.multiply(
            qm.from_axis_angle((0, 0, 1), yaw),
            qm.multiply(qm.from_axis_angle((0, 1, 0), pitch), qm.from_axis_angle((1, 0, 0), roll)),
        )
        assert q == pytest.approx(q_prod, abs=1e-14)


def test_composition_and_inverse() -> None:
    qs = random_quaternions(40, seed=2)
    v = (0.3, -1.2, 2.5)
    for p, q in zip(qs[:20], qs[20:], strict=True):
        pq = qm.multiply(p, q)
        assert qm.rotate(pq, v) == pytest.approx(qm.rotate(p, qm.rotate(q, v)), abs=1e-13)
        np.testing.assert_allclose(qm.to_matrix(pq), qm.to_matrix(p) @ qm.to_matrix(q), atol=1e-14)
        assert qm.multiply(p, qm.conjugate(p)) == pytest.approx(qm.IDENTITY, abs=1e-15)
        assert qm.norm(pq) == pytest.approx(1.0, abs=1e-15)


def test_rotation_matrix_orthonormal_and_matches_rotate() -> None:
    for q in random_quaternions(100, seed=3):
        r = qm.to_matrix(q)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-14)
        v = np.array([1.0, -2.0, 0.5])
        np.testing.assert_allclose(r @ v, qm.rotate(q, v), atol=1e-14)


def test_matrix_round_trip_including_half_turns() -> None:
    cases = [*random_quaternions(100, seed=4)]
    # 180 deg about axes and near-180 rotations, where the naive trace formula fails.
    for axis in ((1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (1, -2, 3)):
        cases.append(np.array(qm.from_axis_angle(axis, math.pi)))
        cases.append(np.array(qm.from_axis_angle(axis, math.pi - 1e-7)))
    for q in cases:
        back = qm.from_matrix(qm.to_matrix(q))
        assert back[0] >= 0.0
        assert qm.angle_between(back, q) < 1e-7
        np.testing.assert_allclose(qm.to_matrix(back), qm.to_matrix(q), atol=1e-14)


def test_from_matrix_of_board_rotation() -> None:
    # ROLL_180_YAW_90: body = (imu_y, imu_x, -imu_z).
    q = qm.from_matrix(rotation_matrix("ROLL_180_YAW_90"))
    assert qm.rotate(q, (1, 0, 0)) == pytest.approx((0, 1, 0), abs=1e-15)
    assert qm.rotate(q, (0, 1, 0)) == pytest.approx((1, 0, 0), abs=1e-15)
    assert qm.rotate(q, (0, 0, 1)) == pytest.approx((0, 0, -1), abs=1e-15)
    with pytest.raises(ValueError, match="3x3"):
        qm.from_matrix(np.eye(4))


def test_euler_round_trip_away_from_gimbal_lock() -> None:
    rng = np.random.default_rng(5)
    for _ in range(200):
        roll = rng.uniform(-math.pi, math.pi)
        pitch = rng.uniform(-1.5, 1.5)
        yaw = rng.uniform(-math.pi, math.pi)
        assert qm.to_euler(qm.from_euler(roll, pitch, yaw)) == pytest.approx(
            (roll, pitch, yaw), abs=1e-12
        )
    # -q is the same attitude
    q = qm.from_euler(0.1, 0.2, 0.3)
    assert qm.to_euler(tuple(-c for c in q)) == pytest.approx((0.1, 0.2, 0.3), abs=1e-14)


@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2])
def test_euler_at_gimbal_lock_keeps_the_rotation(pitch: float) -> None:
    q = qm.from_euler(0.4, pitch, 0.1)
    roll_out, pitch_out, yaw_out = qm.to_euler(q)
    assert (roll_out, pitch_out) == (0.0, pitch)
    # Only yaw - roll (nose up) or yaw + roll (nose down) is defined: 0.1 -/+ 0.4.
    assert yaw_out == pytest.approx(0.1 - 0.4 if pitch > 0 else 0.1 + 0.4, abs=1e-12)
    assert qm.angle_between(qm.from_euler(roll_out, pitch_out, yaw_out), q) < 1e-12


def test_exp_log_round_trip_and_closed_forms() -> None:
    assert qm.exp((0.0, 0.0, 0.0)) == qm.IDENTITY
    assert qm.log(qm.IDENTITY) == (0.0, 0.0, 0.0)
    assert qm.exp((0, 0, math.pi)) == pytest.approx((0, 0, 0, 1), abs=1e-15)
    assert qm.log(qm.from_axis_angle((0, 1, 0), 1.0)) == pytest.approx((0, 1.0, 0), abs=1e-15)
    rng = np.random.default_rng(6)
    for scale in (1e-12, 1e-7, 1e-3, 1.0, 3.0):
        for rv in rng.normal(size=(20, 3)):
            rv = rv / np.linalg.norm(rv) * scale * rng.uniform(0.5, 1.0)
            q = qm.exp(rv)
            assert qm.norm(q) == pytest.approx(1.0, abs=1e-15)
            np.testing.assert_allclose(qm.log(q), rv, rtol=1e-9, atol=1e-20)
            # exp agrees with the axis-angle form
            angle = float(np.linalg.norm(rv))
            assert qm.angle_between(q, qm.from_axis_angle(rv, angle)) < 1e-12
    # log picks the shortest rotation: -q gives the same vector
    q = qm.from_axis_angle((1, 2, 3), 2.0)
    np.testing.assert_allclose(qm.log(tuple(-c for c in q)), qm.log(q), atol=1e-15)


def test_integrate_constant_rate_is_exact() -> None:
    q0 = qm.from_euler(0.3, -0.2, 1.0)
    omega = np.array([0.4, -0.7, 1.1])  # rad/s, body
    dt, n = 0.005, 1000
    q = q0
    for _ in range(n):
        q = qm.integrate(q, omega, dt)
    t = dt * n
    expected = qm.multiply(q0, qm.from_axis_angle(omega, float(np.linalg.norm(omega)) * t))
    assert qm.angle_between(q, expected) < 1e-12
    # A yaw rate in level flight turns the nose east.
    q = qm.integrate(qm.IDENTITY, (0, 0, math.pi / 2), 1.0)
    assert qm.rotate(q, (1, 0, 0)) == pytest.approx((0, 1, 0), abs=1e-15)


def test_angle_between() -> None:
    p = qm.from_euler(0.1, 0.2, 0.3)
    for angle in (0.0, 1e-9, 1e-4, 0.5, 3.0, math.pi):
        q = qm.multiply(p, qm.from_axis_angle((1, -1, 2), angle))
        assert qm.angle_between(p, q) == pytest.approx(angle, rel=1e-9, abs=1e-15)
    assert qm.angle_between(p, tuple(-c for c in p)) == pytest.approx(0.0, abs=1e-15)


def test_wrap_angle() -> None:
    assert qm.wrap_angle(math.pi) == math.pi
    assert qm.wrap_angle(-math.pi) == math.pi
    assert qm.wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert qm.wrap_angle(0.5 + 4 * math.pi) == pytest.approx(0.5)
    assert qm.wrap_angle(-0.5 - 2 * math.pi) == pytest.approx(-0.5)
    assert qm.wrap_angle(math.radians(190)) == pytest.approx(math.radians(-170))
    for a in np.linspace(-20, 20, 401):
        w = qm.wrap_angle(float(a))
        assert -math.pi < w <= math.pi
        assert math.sin(w) == pytest.approx(math.sin(a), abs=1e-12)
        assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-12)


def test_normalize_and_bad_input() -> None:
    assert qm.normalize((2.0, 0.0, 0.0, 0.0)) == (1.0, 0.0, 0.0, 0.0)
    assert qm.normalize(np.array([1.0, 1.0, 1.0, 1.0])) == (0.5, 0.5, 0.5, 0.5)
    with pytest.raises(ValueError, match="normalise"):
        qm.normalize((0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="normalise"):
        qm.normalize((math.nan, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="axis"):
        qm.from_axis_angle((0, 0, 0), 1.0)
    assert qm.canonical((-1.0, 0.0, 0.0, 0.0)) == (1.0, -0.0, -0.0, -0.0)
