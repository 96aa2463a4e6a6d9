"""Quaternion and angle helpers in plain floats: the one quaternion module of the bridge.

The simulator, the estimators, the tests and the benchmarks all use it, so every stage agrees on
the conventions below.

Conventions (as everywhere in the bridge):

- A quaternion is ``(w, x, y, z)`` with ``w`` the scalar part. A unit quaternion ``q`` rotates a
  body FRD vector into NED: ``v_ned = q * v_body * conj(q)``; its matrix ``R`` gives
  ``v_ned = R @ v_body``.
- Euler angles are (roll, pitch, yaw) in the ZYX aerospace convention:
  ``q = q_yaw * q_pitch * q_roll`` and ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
- Body angular velocity (gyro, rad/s) multiplies on the right: ``q_dot = 0.5 * q * (0, omega)``.

Inputs may be tuples, lists or numpy arrays. Quaternion and vector results are tuples of plain
Python floats: per-sample code does a few dozen scalar operations, where ``math`` on floats is
several times faster than numpy on 4-element arrays (wrap a result with ``np.asarray`` when an
array is wanted). Matrices are returned as 3x3 numpy arrays because they are used with ``@``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]
QuatLike = Sequence[float] | np.ndarray
VecLike = Sequence[float] | np.ndarray

IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)

_TWO_PI = 2.0 * math.pi
_SMALL_ANGLE_RAD = 1e-6
"""Below this rotation angle the exp/log series replace sin(a)/a, which loses precision."""
_GIMBAL_LOCK_SIN = 1.0 - 1e-12
"""|sin(pitch)| from which ``to_euler`` treats the attitude as gimbal-locked (|pitch| within
~1.4e-6 rad of 90 deg), where roll and yaw separately are no longer defined."""


def _q(q: QuatLike) -> Quat:
    if isinstance(q, np.ndarray):
        q = q.tolist()
    w, x, y, z = q
    return float(w), float(x), float(y), float(z)


def _v(v: VecLike) -> Vec3:
    if isinstance(v, np.ndarray):
        v = v.tolist()
    x, y, z = v
    return float(x), float(y), float(z)


def wrap_angle(angle_rad: float) -> float:
    """``angle_rad`` wrapped into (-pi, pi]."""
    if -math.pi < angle_rad <= math.pi:
        return angle_rad
    return math.pi - (math.pi - angle_rad) % _TWO_PI


def multiply(p: QuatLike, q: QuatLike) -> Quat:
    """Hamilton product ``p * q`` (apply ``q`` first, then ``p``, when rotating vectors)."""
    pw, px, py, pz = _q(p)
    qw, qx, qy, qz = _q(q)
    return (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )


def conjugate(q: QuatLike) -> Quat:
    """The inverse rotation of a unit quaternion (NED -> body for an attitude)."""
    w, x, y, z = _q(q)
    return w, -x, -y, -z


def norm(q: QuatLike) -> float:
    w, x, y, z = _q(q)
    return math.sqrt(w * w + x * x + y * y + z * z)


def normalize(q: QuatLike) -> Quat:
    """``q`` scaled to unit norm; ValueError for a zero or non-finite quaternion."""
    w, x, y, z = _q(q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (n > 0.0 and math.isfinite(n)):
        raise ValueError(f"cannot normalise quaternion {(w, x, y, z)}: norm is {n}")
    return w / n, x / n, y / n, z / n


def canonical(q: QuatLike) -> Quat:
    """``q`` or ``-q`` (the same rotation), whichever has ``w >= 0``."""
    w, x, y, z = _q(q)
    if w < 0.0:
        return -w, -x, -y, -z
    return w, x, y, z


def rotate(q: QuatLike, v: VecLike) -> Vec3:
    """``v`` rotated by unit quaternion ``q`` (body -> NED for an attitude): ``q v q*``."""
    w, x, y, z = _q(q)
    vx, vy, vz = _v(v)
    # t = 2 (u x v); v' = v + w t + u x t   with u = (x, y, z)
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def rotate_inverse(q: QuatLike, v: VecLike) -> Vec3:
    """``v`` rotated by the inverse of unit ``q`` (NED -> body for an attitude)."""
    return rotate(conjugate(q), v)


def to_matrix(q: QuatLike) -> np.ndarray:
    """Rotation matrix of unit quaternion ``q``: ``R @ v == rotate(q, v)``."""
    w, x, y, z = _q(q)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return np.array(
        [
            [1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)],
            [2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)],
            [2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)],
        ]
    )


def from_matrix(r: np.ndarray | Sequence[Sequence[float]]) -> Quat:
    """Unit quaternion (``w >= 0``) of a rotation matrix, by Shepperd's method.

    Shepperd picks the largest of w, x, y, z to divide by, so the result stays accurate for every
    rotation (the naive ``w = sqrt(1 + trace) / 2`` fails near 180 degrees).
    """
    m = np.asarray(r, dtype=float)
    if m.shape != (3, 3):
        raise ValueError(f"rotation matrix must be 3x3, got shape {m.shape}")
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m.tolist()
    trace = m00 + m11 + m22
    if trace >= m00 and trace >= m11 and trace >= m22:
        s = 2.0 * math.sqrt(max(1.0 + trace, 0.0))
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 >= m11 and m00 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m11 - m00 - m22, 0.0))
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 + m22 - m00 - m11, 0.0))
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    return canonical(normalize(q))


def from_euler(roll: float, pitch: float, yaw: float) -> Quat:
    """``q_yaw * q_pitch * q_roll`` for angles in rad (ZYX, as MAVLink ATTITUDE)."""
    hr, hp, hy = 0.5 * roll, 0.5 * pitch, 0.5 * yaw
    cr, sr = math.cos(hr), math.sin(hr)
    cp, sp = math.cos(hp), math.sin(hp)
    cy, sy = math.cos(hy), math.sin(hy)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def to_euler(q: QuatLike) -> Vec3:
    """(roll, pitch, yaw) in rad of unit ``q``; roll, yaw in (-pi, pi], pitch in [-pi/2, pi/2].

    At pitch = +/-90 degrees (gimbal lock) only yaw - roll (or yaw + roll) is defined; there roll
    is returned as 0 and yaw carries the whole rotation about the vertical.
    """
    w, x, y, z = _q(q)
    sin_pitch = 2.0 * (w * y - z * x)
    if abs(sin_pitch) >= _GIMBAL_LOCK_SIN:
        # R = Rz(yaw -/+ roll) Ry(+/-90): yaw from R[0][1] = -sin(yaw), R[1][1] = cos(yaw).
        pitch = math.copysign(0.5 * math.pi, sin_pitch)
        yaw = math.atan2(-2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z))
        return 0.0, pitch, wrap_angle(yaw)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(sin_pitch)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return wrap_angle(roll), pitch, wrap_angle(yaw)


def from_axis_angle(axis: VecLike, angle_rad: float) -> Quat:
    """Rotation by ``angle_rad`` about ``axis`` (any non-zero length, right-hand rule)."""
    ax, ay, az = _v(axis)
    n = math.sqrt(ax * ax + ay * ay + az * az)
    if not (n > 0.0 and math.isfinite(n)):
        raise ValueError(f"rotation axis must be a non-zero finite vector, got {(ax, ay, az)}")
    s = math.sin(0.5 * angle_rad) / n
    return math.cos(0.5 * angle_rad), ax * s, ay * s, az * s


def exp(rotation_vector: VecLike) -> Quat:
    """Quaternion of a rotation vector (axis * angle in rad): the exponential map."""
    rx, ry, rz = _v(rotation_vector)
    angle_sq = rx * rx + ry * ry + rz * rz
    if angle_sq < _SMALL_ANGLE_RAD * _SMALL_ANGLE_RAD:
        # sin(a/2)/a = 1/2 - a^2/48 + ...; cos(a/2) = 1 - a^2/8 + ...
        s = 0.5 - angle_sq / 48.0
        return 1.0 - angle_sq / 8.0, rx * s, ry * s, rz * s
    angle = math.sqrt(angle_sq)
    s = math.sin(0.5 * angle) / angle
    return math.cos(0.5 * angle), rx * s, ry * s, rz * s


from_rotation_vector = exp


def log(q: QuatLike) -> Vec3:
    """Rotation vector (axis * angle, angle in [0, pi]) of unit ``q``: the inverse of ``exp``."""
    w, x, y, z = canonical(q)
    n = math.sqrt(x * x + y * y + z * z)
    if n < _SMALL_ANGLE_RAD:
        # 2 atan2(n, w) / n = 2/w (1 - n^2/(3 w^2) + ...)
        s = 2.0 / w * (1.0 - n * n / (3.0 * w * w)) if w > 0.0 else 0.0
    else:
        s = 2.0 * math.atan2(n, w) / n
    return x * s, y * s, z * s


to_rotation_vector = log


def integrate(q: QuatLike, omega_body_rads: VecLike, dt_s: float) -> Quat:
    """Attitude after turning at constant body rate ``omega_body_rads`` for ``dt_s`` seconds.

    Exact for a constant rate: ``q * exp(omega * dt)``. The result is re-normalised so repeated
    steps do not drift off the unit sphere.
    """
    wx, wy, wz = _v(omega_body_rads)
    return normalize(multiply(q, exp((wx * dt_s, wy * dt_s, wz * dt_s))))


def angle_between(p: QuatLike, q: QuatLike) -> float:
    """Smallest rotation angle in rad, in [0, pi], taking attitude ``p`` to ``q``.

    Uses ``2 atan2(|vec|, |w|)`` of the relative rotation, which stays accurate for tiny angles
    (``2 acos(|p . q|)`` loses half the digits there).
    """
    w, x, y, z = multiply(conjugate(p), q)
    return 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w))
