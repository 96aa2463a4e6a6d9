"""Rigid-body motion for the simulator: the ground-truth state and the helpers that build it.

A scenario describes a smooth pose over time; this module turns a pose and its derivatives into a
``TruthState`` that is self-consistent (integrating the angular velocity reproduces the quaternion,
double-integrating the NED acceleration reproduces the position). Two ways in:

- ``truth_from_euler``: analytic, from ZYX Euler angles (yaw-pitch-roll) and their rates plus the
  NED position, velocity and acceleration. Cheap; what the built-in scenarios use per sample.
- ``truth_from_pose``: numeric, from any pose function ``t -> (quaternion, position)`` by central
  finite differences. Slow but generic; the tests use it as the reference for the analytic path,
  and it suits one-off scenarios where deriving the rates by hand is not worth it.

Frames: body FRD, earth NED, quaternions (w, x, y, z) rotating body vectors into NED. The IMU is
taken to sit at the body origin (no lever arm), so the specific force is the same at both.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from bridge.sim.earth import GRAVITY_MPS2


@dataclass(frozen=True, slots=True)
class TruthState:
    """What the simulated body is really doing at one instant."""

    time_s: float
    quaternion: np.ndarray
    """(w, x, y, z), body FRD -> NED. q and -q are the same attitude; the sign is continuous
    within a scenario but nothing may rely on it."""
    angular_velocity_rads: np.ndarray
    """Body frame, rad/s: what an ideal gyro reads."""
    specific_force_mps2: np.ndarray
    """Body frame, m/s^2: what an ideal accelerometer reads ((0, 0, -9.80665) level and still)."""
    position_m: np.ndarray
    """NED, m."""
    velocity_mps: np.ndarray
    """NED, m/s."""
    acceleration_mps2: np.ndarray
    """NED kinematic acceleration (gravity not included), m/s^2."""


# --- quaternion helpers (numpy, (w, x, y, z)) ------------------------------------------------


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b (apply b first, then a, when rotating vectors)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_to_rotation_matrix(q: np.ndarray) -> np.ndarray:
    """The 3x3 matrix R with v_ned = R @ v_body for a unit quaternion body -> NED."""
    w, x, y, z = (float(c) for c in q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_from_rotation_vector(rv: np.ndarray) -> np.ndarray:
    """exp(rv / 2): the rotation by |rv| rad about rv's direction."""
    angle = float(np.linalg.norm(rv))
    if angle < 1e-12:
        return np.array([1.0, 0.5 * rv[0], 0.5 * rv[1], 0.5 * rv[2]])
    s = math.sin(0.5 * angle) / angle
    return np.array([math.cos(0.5 * angle), s * rv[0], s * rv[1], s * rv[2]])


def quat_to_rotation_vector(q: np.ndarray) -> np.ndarray:
    """Inverse of ``quat_from_rotation_vector`` for the shorter of the two rotations q and -q."""
    if q[0] < 0:
        q = -q
    v = np.asarray(q[1:], dtype=float)
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        return 2.0 * v
    return v * (2.0 * math.atan2(s, float(q[0])) / s)


def quat_angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """The rotation angle (rad, 0..pi) between two attitudes, ignoring the sign ambiguity.

    Computed as 2 atan2(|vec(r)|, |w(r)|) of r = conj(a) * b, which stays accurate for tiny
    angles (2 acos(|a . b|) loses everything below ~1e-8 rad)."""
    r = quat_multiply(quat_conjugate(np.asarray(a, float)), np.asarray(b, float))
    return 2.0 * math.atan2(float(np.linalg.norm(r[1:])), abs(float(r[0])))


def euler_to_quat(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """ZYX Euler angles (yaw, then pitch, then roll) -> quaternion body -> NED."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def quat_to_euler(q: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad, ZYX convention; yaw in (-pi, pi]."""
    w, x, y, z = (float(c) for c in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - x * z))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


# --- truth construction ------------------------------------------------------------------------


def truth_from_euler(
    time_s: float,
    euler_rad: Sequence[float],
    euler_rate_rads: Sequence[float],
    position_m: Sequence[float],
    velocity_mps: Sequence[float],
    acceleration_mps2: Sequence[float],
    quaternion_sign: float = 1.0,
) -> TruthState:
    """Truth from ZYX Euler angles (roll, pitch, yaw) and their time derivatives, analytically.

    Body rates from the ZYX kinematics: p = droll - dyaw sin(pitch),
    q = dpitch cos(roll) + dyaw sin(roll) cos(pitch), r = -dpitch sin(roll) + dyaw cos(roll)
    cos(pitch). This direction has no singularity, so any angles (pitch beyond 90 deg included)
    are fine. ``quaternion_sign`` (+1/-1) lets a looping scenario keep q continuous when its yaw
    has turned a whole number of revolutions. Specific force = R^T (a - g) with g = (0, 0, g) NED.
    """
    roll, pitch, yaw = euler_rad
    droll, dpitch, dyaw = euler_rate_rads
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    chr_, shr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    chp, shp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    chy, shy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    k = quaternion_sign
    quaternion = np.array(
        [
            k * (chr_ * chp * chy + shr * shp * shy),
            k * (shr * chp * chy - chr_ * shp * shy),
            k * (chr_ * shp * chy + shr * chp * shy),
            k * (chr_ * chp * shy - shr * shp * chy),
        ]
    )
    omega = np.array(
        [
            droll - dyaw * sp,
            dpitch * cr + dyaw * sr * cp,
            -dpitch * sr + dyaw * cr * cp,
        ]
    )
    an, ae, ad = acceleration_mps2
    ad -= GRAVITY_MPS2
    # f = R^T (a - g): the columns of R (body->NED, ZYX) dotted with (a - g).
    force = np.array(
        [
            cp * cy * an + cp * sy * ae - sp * ad,
            (sr * sp * cy - cr * sy) * an + (sr * sp * sy + cr * cy) * ae + sr * cp * ad,
            (cr * sp * cy + sr * sy) * an + (cr * sp * sy - sr * cy) * ae + cr * cp * ad,
        ]
    )
    return TruthState(
        time_s=time_s,
        quaternion=quaternion,
        angular_velocity_rads=omega,
        specific_force_mps2=force,
        position_m=np.array(position_m, dtype=float),
        velocity_mps=np.array(velocity_mps, dtype=float),
        acceleration_mps2=np.array(acceleration_mps2, dtype=float),
    )


PoseFunction = Callable[[float], tuple[np.ndarray, np.ndarray]]
"""t_s -> (quaternion body -> NED, NED position in m); must be smooth around t."""


def truth_from_pose(pose: PoseFunction, time_s: float, step_s: float = 1e-3) -> TruthState:
    """Truth from a pose function by central finite differences (error O(step^2)).

    omega_body = log(conj(q(t - h)) * q(t + h)) / (2 h), the rotation-vector form of
    2 conj(q) dq/dt that stays exact for large rates; velocity and acceleration are the first and
    second central differences of position. The pose must be defined on [t - h, t + h].
    """
    h = step_s
    q_minus, p_minus = pose(time_s - h)
    q0, p0 = pose(time_s)
    q_plus, p_plus = pose(time_s + h)
    q0 = np.asarray(q0, dtype=float)
    q0 = q0 / np.linalg.norm(q0)
    delta = quat_multiply(quat_conjugate(np.asarray(q_minus, float)), np.asarray(q_plus, float))
    omega = quat_to_rotation_vector(delta / np.linalg.norm(delta)) / (2.0 * h)
    p_minus, p0, p_plus = (np.asarray(p, dtype=float) for p in (p_minus, p0, p_plus))
    velocity = (p_plus - p_minus) / (2.0 * h)
    acceleration = (p_plus - 2.0 * p0 + p_minus) / (h * h)
    gravity = np.array([0.0, 0.0, GRAVITY_MPS2])
    force = quat_to_rotation_matrix(q0).T @ (acceleration - gravity)
    return TruthState(
        time_s=time_s,
        quaternion=q0,
        angular_velocity_rads=omega,
        specific_force_mps2=force,
        position_m=p0,
        velocity_mps=velocity,
        acceleration_mps2=acceleration,
    )


# --- velocity profiles ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SCurve:
    """A rest-to-rest move over ``distance`` with a smooth S-curve velocity profile.

    Velocity ramps up along a smoothstep (3 u^2 - 2 u^3) over ``ramp_s``, cruises at
    ``cruise_speed``, and ramps down mirror-wise. Velocity and acceleration are zero at both ends
    and the acceleration is continuous everywhere (peak 1.5 cruise_speed / ramp_s); the jerk
    steps. When the distance is too short to reach the cruise speed, the cruise phase is dropped
    and the peak speed lowered to distance / ramp_s. Works for any unit (m, rad).
    """

    distance: float
    cruise_speed: float
    ramp_s: float

    peak_speed: float = field(init=False)
    cruise_s: float = field(init=False)
    duration_s: float = field(init=False)

    def __post_init__(self) -> None:
        if not (self.distance > 0 and self.cruise_speed > 0 and self.ramp_s > 0):
            raise ValueError(
                f"S-curve needs positive distance, cruise speed and ramp time; got "
                f"{self.distance}, {self.cruise_speed}, {self.ramp_s}"
            )
        # Derived once: ``at`` runs per sample.
        peak = min(self.cruise_speed, self.distance / self.ramp_s)
        cruise = max(0.0, self.distance / peak - self.ramp_s)
        object.__setattr__(self, "peak_speed", peak)
        object.__setattr__(self, "cruise_s", cruise)
        object.__setattr__(self, "duration_s", 2.0 * self.ramp_s + cruise)

    def at(self, t_s: float) -> tuple[float, float, float]:
        """(travelled, speed, acceleration) at t_s after the start; clamped outside the move."""
        v = self.peak_speed
        ramp = self.ramp_s
        total = self.duration_s
        if t_s <= 0.0:
            return 0.0, 0.0, 0.0
        if t_s >= total:
            return self.distance, 0.0, 0.0
        if t_s < ramp:
            u = t_s / ramp
            return (
                v * ramp * u**3 * (1.0 - 0.5 * u),
                v * u * u * (3.0 - 2.0 * u),
                6.0 * v * u * (1.0 - u) / ramp,
            )
        if t_s <= total - ramp:
            return 0.5 * v * ramp + v * (t_s - ramp), v, 0.0
        u = (total - t_s) / ramp
        return (
            self.distance - v * ramp * u**3 * (1.0 - 0.5 * u),
            v * u * u * (3.0 - 2.0 * u),
            -6.0 * v * u * (1.0 - u) / ramp,
        )
