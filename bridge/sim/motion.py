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

from bridge import quaternion as qm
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
    quaternion = quaternion_sign * np.array(qm.from_euler(roll, pitch, yaw))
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
    delta = qm.normalize(qm.multiply(qm.conjugate(q_minus), q_plus))
    omega = np.array(qm.log(delta)) / (2.0 * h)
    p_minus, p0, p_plus = (np.asarray(p, dtype=float) for p in (p_minus, p0, p_plus))
    velocity = (p_plus - p_minus) / (2.0 * h)
    acceleration = (p_plus - 2.0 * p0 + p_minus) / (h * h)
    gravity = np.array([0.0, 0.0, GRAVITY_MPS2])
    force = qm.to_matrix(q0).T @ (acceleration - gravity)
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
