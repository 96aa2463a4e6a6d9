"""Roll, pitch and tilt-compensated heading from one accelerometer (+ magnetometer) reading.

These are the 2015 report's equations 3.1-3.5, rewritten for the body frame FRD (x forward,
y right, z down) with ``f`` the specific force (reads (0, 0, -g) when level and still).

Axis mapping. The report wrote its equations in its IMU's axes, mounted with IMU y forward and
IMU z up, so IMU x points right: ``A = (A_x, A_y, A_z)_IMU = (f_y, f_x, -f_z)``. Substituting:

- report eq. 3.2 ("phi_pitch", the rotation about its forward y axis) is the FRD **roll**:
  ``atan2(-A_x, sign(A_z) sqrt(A_z^2 + mu A_y^2)) = atan2(-f_y, sign(-f_z) sqrt(f_z^2 + mu f_x^2))``
- report eq. 3.1b ("theta_roll", the rotation about its right x axis) is the FRD **pitch**:
  ``atan2(A_y, sqrt(A_x^2 + A_z^2)) = atan2(f_x, sqrt(f_y^2 + f_z^2))``

So the report's names for the two angles are swapped with respect to aerospace roll/pitch about
FRD x/y; the functions here are named for the FRD angles. The report's singular case
"accelerometer along its y axis" is the nose pointing straight up or down, f = (+/-g, 0, 0).

The heading equations 3.3-3.5 use cross products only, which do not depend on the frame they are
written in, so they carry over unchanged with the report's orientation vector ``[1, 0, 0]``
replaced by the FRD forward axis.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from bridge.quaternion import wrap_angle

DEFAULT_MU = 0.01
"""The report's mu (eq. 3.2): share of f_x^2 mixed into the roll denominator."""

_MIN_HORIZONTAL_FORWARD = 1e-9
"""Below this horizontal length of the unit forward axis (nose within ~0.2 mdeg of vertical)
the heading is undefined and ``magnetic_heading`` returns NaN."""

VecLike = Sequence[float] | np.ndarray


def _v(v: VecLike) -> tuple[float, float, float]:
    if isinstance(v, np.ndarray):
        v = v.tolist()
    x, y, z = v
    return x, y, z


def roll_from_accel(accel: VecLike, mu: float = DEFAULT_MU) -> float:
    """Roll in rad, (-pi, pi], from specific force ``accel`` (FRD, any unit): report eq. 3.2.

    ``roll = atan2(-f_y, sign(-f_z) * sqrt(f_z^2 + mu * f_x^2))`` with sign(0) taken as +1.
    Right wing down by phi gives f = (0, -g sin phi, -g cos phi) and roll = +phi.

    Why mu: the plain form ``atan2(-f_y, -f_z)`` is 0/0 when the nose points straight up or down
    (f along x), so any noise gives a random roll. Mixing in ``mu f_x^2`` keeps the denominator
    near ``sqrt(mu) |f_x|`` there, which pins roll near 0 (or near 180 deg when f_z is positive,
    i.e. upside down); the cost is a roll error that grows as pitch approaches +/-90 deg.
    The sign keeps the upside-down quadrant, so f_z changing sign at the singularity still flips
    roll between about 0 and 180 deg: the report's fix has this limit. ``mu = 0`` gives the plain
    atan2.
    """
    fx, fy, fz = _v(accel)
    s = 1.0 if fz <= 0.0 else -1.0
    return wrap_angle(math.atan2(-fy, s * math.sqrt(fz * fz + mu * fx * fx)))


def pitch_from_accel(accel: VecLike) -> float:
    """Pitch in rad, [-pi/2, pi/2], from specific force ``accel`` (FRD, any unit): report eq. 3.1b.

    ``pitch = atan2(f_x, sqrt(f_y^2 + f_z^2))``. Nose up by theta gives
    f = (g sin theta, 0, -g cos theta) and pitch = +theta.
    """
    fx, fy, fz = _v(accel)
    return math.atan2(fx, math.sqrt(fy * fy + fz * fz))


def tilt_from_accel(accel: VecLike, mu: float = DEFAULT_MU) -> tuple[float, float]:
    """(roll, pitch) in rad from one specific-force reading; see the two functions above.

    Only valid while the device is not accelerating: any linear acceleration adds to gravity.
    """
    fx, fy, fz = _v(accel)
    s = 1.0 if fz <= 0.0 else -1.0
    roll = math.atan2(-fy, s * math.sqrt(fz * fz + mu * fx * fx))
    if roll == -math.pi:
        roll = math.pi
    return roll, math.atan2(fx, math.sqrt(fy * fy + fz * fz))


def magnetic_heading(mag: VecLike, accel: VecLike) -> float:
    """Tilt-compensated magnetic heading in rad, (-pi, pi]: report eq. 3.3-3.5 in FRD.

    0 is magnetic north and positive is east (clockwise seen from above), i.e. the yaw of the
    body forward axis about NED down. ``mag`` in any unit and ``accel`` (specific force, pointing
    up) in any unit, both FRD:

    - ``East = m x f`` (eq. 3.3): perpendicular to up and to the field, so horizontal and east;
    - ``North = f x East`` (eq. 3.4): horizontal and north;
    - ``heading = atan2(East_hat . x_body, North_hat . x_body)`` (eq. 3.5) with x_body = (1, 0, 0).

    Both vectors are normalised before the dot products. The report did not normalise, but
    ``|North| = |f| |East|``, so without it the two atan2 arguments carry different scales (a
    factor g = 9.8 in m/s^2) and the heading is distorted everywhere except at the cardinal
    directions. Normalised, the result is independent of the units and magnitudes of both inputs.

    Returns NaN when the heading is undefined: the field parallel to the specific force (at a
    magnetic pole, or a zero vector) or the nose pointing straight up or down.
    """
    mx, my, mz = _v(mag)
    fx, fy, fz = _v(accel)
    # East = m x f
    ex = my * fz - mz * fy
    ey = mz * fx - mx * fz
    ez = mx * fy - my * fx
    # North = f x East; only its x component is needed, and |North| = |f| |East|.
    nx = fy * ez - fz * ey
    e_norm = math.sqrt(ex * ex + ey * ey + ez * ez)
    f_norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    n_norm = f_norm * e_norm
    if not n_norm > 0.0:  # also catches NaN
        return math.nan
    east_x = ex / e_norm
    north_x = nx / n_norm
    if east_x * east_x + north_x * north_x < _MIN_HORIZONTAL_FORWARD * _MIN_HORIZONTAL_FORWARD:
        return math.nan
    heading = math.atan2(east_x, north_x)
    return math.pi if heading == -math.pi else heading
