"""The 2015 report's per-axis Kalman filter (eq. 3.6-3.16), in plain Python floats.

One filter runs per tilt axis (roll, pitch). State ``x = (angle, rate, bias)`` in rad, rad/s,
rad/s, where ``rate`` is the measured (biased) angle rate and ``bias`` its offset, so the angle
integrates ``rate - bias`` (eq. 3.14-3.16):

    A = [[1, dt, -dt],      H = [[1, 0, 0],      z = (angle from the accelerometer,
         [0,  1,   0],           [0, 1, 0]]           angle rate from the gyro)
         [0,  0,   1]]

with the textbook predict (eq. 3.6-3.7, no control input) and update (eq. 3.8-3.12).

Noise model. ``Q = diag(q_angle, q_rate, q_bias) * dt``: the q's are white-noise intensities
(rad^2/s, (rad/s)^2/s, (rad/s)^2/s), so the filter behaves the same at any sample rate and with
jittery dt. ``R = diag(r_angle, r_rate)`` are per-sample measurement variances (rad^2,
(rad/s)^2). The covariance is symmetric and kept as its six distinct entries; the 3x3 algebra is
written out by hand because numpy on 3x3 matrices costs ~10x more per step here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bridge.quaternion import wrap_angle


@dataclass(frozen=True, slots=True)
class AxisKalmanState:
    """A snapshot of one ``AxisKalman``'s state: the estimate and the six distinct entries of
    its symmetric covariance (indices 0 angle rad, 1 rate rad/s, 2 bias rad/s; units the
    products, e.g. ``p01`` rad^2/s)."""

    angle_rad: float
    rate_rads: float
    bias_rads: float
    p00: float
    p01: float
    p02: float
    p11: float
    p12: float
    p22: float


class AxisKalman:
    """(angle, rate, bias) Kalman filter for one axis. Call ``initialise`` once, then ``step``.

    The noise parameters are fixed at construction; ``get_state``/``set_state`` snapshot and
    restore the rest.
    """

    __slots__ = (
        "_p00",
        "_p01",
        "_p02",
        "_p11",
        "_p12",
        "_p22",
        "angle",
        "bias",
        "p0_bias",
        "q_angle",
        "q_bias",
        "q_rate",
        "r_angle",
        "r_rate",
        "rate",
        "wrap",
    )

    def __init__(
        self,
        q_angle: float,
        q_rate: float,
        q_bias: float,
        r_angle: float,
        r_rate: float,
        p0_bias: float,
        wrap: bool = False,
    ) -> None:
        """Noise as in the module docstring; ``p0_bias`` the initial bias variance (rad/s)^2.

        ``wrap``: the angle is periodic (roll); innovations and the angle are wrapped into
        (-pi, pi] so crossing +/-180 deg does not look like a 360 deg error.
        """
        for label, value in (
            ("q_angle", q_angle),
            ("q_rate", q_rate),
            ("q_bias", q_bias),
            ("r_angle", r_angle),
            ("r_rate", r_rate),
            ("p0_bias", p0_bias),
        ):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{label} must be a finite variance >= 0, got {value!r}")
        if r_angle == 0.0 or r_rate == 0.0:
            raise ValueError("r_angle and r_rate must be > 0 (S would be singular)")
        self.q_angle = q_angle
        self.q_rate = q_rate
        self.q_bias = q_bias
        self.r_angle = r_angle
        self.r_rate = r_rate
        self.p0_bias = p0_bias
        self.wrap = wrap
        self.initialise(0.0, 0.0)

    def initialise(self, angle: float, rate: float, bias: float = 0.0) -> None:
        """Start from a measurement: P = diag(r_angle, r_rate, p0_bias)."""
        self.angle = angle
        self.rate = rate
        self.bias = bias
        self._p00 = self.r_angle
        self._p11 = self.r_rate
        self._p22 = self.p0_bias
        self._p01 = self._p02 = self._p12 = 0.0

    def get_state(self) -> AxisKalmanState:
        """The estimate and covariance now (immutable)."""
        return AxisKalmanState(
            self.angle,
            self.rate,
            self.bias,
            self._p00,
            self._p01,
            self._p02,
            self._p11,
            self._p12,
            self._p22,
        )

    def set_state(self, state: AxisKalmanState) -> None:
        """Continue from a ``get_state`` snapshot."""
        self.angle = state.angle_rad
        self.rate = state.rate_rads
        self.bias = state.bias_rads
        self._p00, self._p01, self._p02 = state.p00, state.p01, state.p02
        self._p11, self._p12, self._p22 = state.p11, state.p12, state.p22

    def step(self, z_angle: float, z_rate: float, dt: float) -> float:
        """Predict over ``dt`` s, then update with the measurements; returns the new angle."""
        # Predict (eq. 3.6-3.7): x = A x; P = A P A^T + Q dt.
        p01, p02, p11, p12, p22 = self._p01, self._p02, self._p11, self._p12, self._p22
        rate, bias = self.rate, self.bias
        angle = self.angle + dt * (rate - bias)
        m0 = self._p00 + dt * (p01 - p02)
        m1 = p01 + dt * (p11 - p12)
        m2 = p02 + dt * (p12 - p22)
        p00 = m0 + dt * (m1 - m2) + self.q_angle * dt
        p01 = m1
        p02 = m2
        p11 += self.q_rate * dt
        p22 += self.q_bias * dt
        # Update (eq. 3.8-3.12).
        y0 = z_angle - angle
        if self.wrap:
            y0 = wrap_angle(y0)
        y1 = z_rate - rate
        s00 = p00 + self.r_angle
        s11 = p11 + self.r_rate
        inv_det = 1.0 / (s00 * s11 - p01 * p01)
        # K = P H^T S^-1, S^-1 = [[s11, -p01], [-p01, s00]] / det
        k00 = (p00 * s11 - p01 * p01) * inv_det
        k01 = (p01 * s00 - p00 * p01) * inv_det
        k10 = (p01 * s11 - p11 * p01) * inv_det
        k11 = (p11 * s00 - p01 * p01) * inv_det
        k20 = (p02 * s11 - p12 * p01) * inv_det
        k21 = (p12 * s00 - p02 * p01) * inv_det
        angle += k00 * y0 + k01 * y1
        if self.wrap:
            angle = wrap_angle(angle)
        self.angle = angle
        self.rate = rate + k10 * y0 + k11 * y1
        self.bias = bias + k20 * y0 + k21 * y1
        # P = (I - K H) P
        self._p00 = p00 - k00 * p00 - k01 * p01
        self._p01 = p01 - k00 * p01 - k01 * p11
        self._p02 = p02 - k00 * p02 - k01 * p12
        self._p11 = p11 - k10 * p01 - k11 * p11
        self._p12 = p12 - k10 * p02 - k11 * p12
        self._p22 = p22 - k20 * p02 - k21 * p12
        return angle

    @property
    def state(self) -> np.ndarray:
        """(angle rad, rate rad/s, bias rad/s)."""
        return np.array([self.angle, self.rate, self.bias])

    @property
    def angle_variance(self) -> float:
        """P[0, 0] in rad^2."""
        return self._p00

    @property
    def covariance(self) -> np.ndarray:
        """The 3x3 state covariance P."""
        return np.array(
            [
                [self._p00, self._p01, self._p02],
                [self._p01, self._p11, self._p12],
                [self._p02, self._p12, self._p22],
            ]
        )
