"""The closed-form pieces ``bridge.sim.poses`` builds controllable motion from.

Each rotation piece gives, at local time u (s), a quaternion and its exact body rate; each
translation piece a displacement, velocity and acceleration (NED). ``compose`` stacks the settling
of the previous motion and a commanded ``Move`` on a starting state:

    q = q0 * D * M,   omega = conj(M) omega_D M + omega_M,   p = p0 + dp_D + dp_M

which is exact because the body rate of a product ``A * B`` is ``conj(B) omega_A B + omega_B``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

from bridge import quaternion as qm
from bridge.sim.motion import SCurve

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]
RotationPart = Callable[[float], tuple[Quat, Vec3]]
"""u (s) -> (quaternion, body rate rad/s)."""
TranslationPart = Callable[[float], tuple[Vec3, Vec3, Vec3]]
"""u (s) -> (displacement m, velocity m/s, acceleration m/s^2), NED."""

_ZERO: Vec3 = (0.0, 0.0, 0.0)
_TWO_PI = 2.0 * math.pi


class Kinematics(NamedTuple):
    """Attitude (w, x, y, z) body FRD -> NED, body rate (rad/s), NED position, velocity and
    kinematic acceleration (m, m/s, m/s^2)."""

    q: Quat
    w: Vec3
    p: Vec3
    v: Vec3
    a: Vec3


@dataclass(frozen=True)
class Move:
    """A commanded motion relative to the settled state: a rotation composed on the right (body
    frame) and a displacement; None is no motion."""

    rotation: RotationPart | None = None
    translation: TranslationPart | None = None


def _scale(a: float, x: Vec3) -> Vec3:
    return (a * x[0], a * x[1], a * x[2])


def _add(x: Vec3, y: Vec3) -> Vec3:
    return (x[0] + y[0], x[1] + y[1], x[2] + y[2])


class Settle:
    """Brings a motion to rest over ``duration_s`` with cubic Hermite rate profiles that start at
    the present rate and its derivative and end at zero with zero derivative:

        rate(u) = rate0 h00(s) + T rate0' h10(s),   s = u / T,
        h00 = 2 s^3 - 3 s^2 + 1,   h10 = s^3 - 2 s^2 + s.

    Translation follows this per axis (velocity v0, acceleration a0). Rotation is two fixed-axis
    rotations, ``exp(w0 T H00(s)) * exp(alpha0 T^2 H10(s))`` (H the integrals of h): its body rate
    at u = 0 is w0 and its derivative there alpha0, so attitude, rate and angular acceleration
    stay continuous across the change; both rates end at 0 with zero derivative.
    """

    def __init__(self, w0: Vec3, alpha0: Vec3, v0: Vec3, a0: Vec3, duration_s: float) -> None:
        self.w0, self.alpha0, self.v0, self.a0 = w0, alpha0, v0, a0
        self.duration_s = duration_s
        self.still = all(c == 0.0 for c in (*w0, *alpha0))
        self.parked = all(c == 0.0 for c in (*v0, *a0))

    def _s(self, u_s: float) -> float:
        return min(1.0, max(0.0, u_s / self.duration_s))

    def rotation(self, u_s: float) -> tuple[Quat, Vec3]:
        if self.still:
            return qm.IDENTITY, _ZERO
        t, s = self.duration_s, self._s(u_s)
        s2, s3 = s * s, s * s * s
        h00, h10 = 2 * s3 - 3 * s2 + 1.0, s3 - 2 * s2 + s
        big_h00, big_h10 = 0.5 * s3 * s - s3 + s, 0.25 * s3 * s - 2.0 * s3 / 3.0 + 0.5 * s2
        first = qm.exp(_scale(t * big_h00, self.w0))
        second = qm.exp(_scale(t * t * big_h10, self.alpha0))
        rate = _add(qm.rotate_inverse(second, _scale(h00, self.w0)), _scale(t * h10, self.alpha0))
        return qm.multiply(first, second), rate

    def translation(self, u_s: float) -> tuple[Vec3, Vec3, Vec3]:
        if self.parked:
            return _ZERO, _ZERO, _ZERO
        t, s = self.duration_s, self._s(u_s)
        s2, s3 = s * s, s * s * s
        h00, h10 = 2 * s3 - 3 * s2 + 1.0, s3 - 2 * s2 + s
        d00, d10 = 6 * s2 - 6 * s, 3 * s2 - 4 * s + 1.0
        if s >= 1.0:
            d00 = d10 = 0.0
        big_h00, big_h10 = 0.5 * s3 * s - s3 + s, 0.25 * s3 * s - 2.0 * s3 / 3.0 + 0.5 * s2
        v0, a0 = self.v0, self.a0
        dp = _add(_scale(t * big_h00, v0), _scale(t * t * big_h10, a0))
        v = _add(_scale(h00, v0), _scale(t * h10, a0))
        a = _add(_scale(d00 / t, v0), _scale(d10, a0))
        return dp, v, a


def axis_turn(axis: Vec3, profile: SCurve, delay_s: float) -> RotationPart:
    """A rest-to-rest turn by ``profile.distance`` rad about the unit body ``axis``."""

    def rotation(u_s: float) -> tuple[Quat, Vec3]:
        angle, rate, _ = profile.at(u_s - delay_s)
        return qm.exp(_scale(angle, axis)), _scale(rate, axis)

    return rotation


def carry(offset_m: Vec3, profile: SCurve, delay_s: float) -> TranslationPart:
    """A rest-to-rest straight move by ``offset_m`` (its length is ``profile.distance``)."""
    n = profile.distance
    direction = _scale(1.0 / n, offset_m)

    def translation(u_s: float) -> tuple[Vec3, Vec3, Vec3]:
        d, v, a = profile.at(u_s - delay_s)
        return _scale(d, direction), _scale(v, direction), _scale(a, direction)

    return translation


TUMBLE_SWING_HZ: Vec3 = (0.21, 0.17, 0.13)
"""Frequencies of the swing on the roll, pitch and yaw rates of a tumble (incommensurate, so the
pattern does not repeat soon)."""


def tumble_rotation(
    rates_rads: tuple[float, ...],
    wiggle_rads: float,
    phases_rad: Vec3,
    ramp_s: float,
    delay_s: float,
) -> RotationPart:
    """An endless tumble as ZYX Euler angles relative to the start: each angle turns at its
    steady rate plus a swing ``wiggle * cos(2 pi f tau + phase)``, on a warped time tau that
    speeds up from rest over ``ramp_s`` (tau' goes 0 -> 1 along a smoothstep, so rate and
    angular acceleration are continuous). Body rates from the ZYX kinematics, as in
    ``bridge.sim.motion.truth_from_euler``."""
    omegas = tuple(_TWO_PI * f for f in TUMBLE_SWING_HZ)

    def warp(u_s: float) -> tuple[float, float]:
        x = (u_s - delay_s) / ramp_s
        if x <= 0.0:
            return 0.0, 0.0
        if x < 1.0:
            return ramp_s * (x**3 - 0.5 * x**4), 3.0 * x * x - 2.0 * x**3
        return u_s - delay_s - 0.5 * ramp_s, 1.0

    def rotation(u_s: float) -> tuple[Quat, Vec3]:
        tau, speed = warp(u_s)
        angles = []
        rates = []
        for rate, omega, phase in zip(rates_rads, omegas, phases_rad, strict=True):
            arg = omega * tau + phase
            angles.append(rate * tau + wiggle_rads / omega * (math.sin(arg) - math.sin(phase)))
            rates.append((rate + wiggle_rads * math.cos(arg)) * speed)
        roll, pitch, yaw = angles
        droll, dpitch, dyaw = rates
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp = math.cos(pitch), math.sin(pitch)
        body = (
            droll - dyaw * sp,
            dpitch * cr + dyaw * sr * cp,
            -dpitch * sr + dyaw * cr * cp,
        )
        return qm.from_euler(roll, pitch, yaw), body

    return rotation


def compose(start: Kinematics, settle: Settle, move: Move, u_s: float) -> Kinematics:
    """The state at local time ``u_s``: ``start``, the settling, then ``move`` on top."""
    q_d, w_d = settle.rotation(u_s)
    dp, v, a = settle.translation(u_s)
    if move.rotation is not None:
        q_m, w_m = move.rotation(u_s)
        w = _add(qm.rotate_inverse(q_m, w_d), w_m)
        q = qm.multiply(qm.multiply(start.q, q_d), q_m)
    else:
        w = w_d
        q = qm.multiply(start.q, q_d)
    if move.translation is not None:
        dp_m, v_m, a_m = move.translation(u_s)
        dp, v, a = _add(dp, dp_m), _add(v, v_m), _add(a, a_m)
    return Kinematics(qm.normalize(q), w, _add(start.p, dp), v, a)


__all__ = [
    "Kinematics",
    "Move",
    "RotationPart",
    "Settle",
    "TranslationPart",
    "axis_turn",
    "carry",
    "compose",
    "tumble_rotation",
]
