"""The ``ekf``'s rest measurements: at rest (``rest.RestDetector``) the mean gyro reading is
the gyro bias, and the velocity is zero (ZUPT), which bounds position whenever the device stops.

Each interval's mean gyro is used ``rest_lookback_s`` late, once the rest has outlasted it, so
the first moments of a slow start of motion never teach the bias.
"""

from __future__ import annotations

import numpy as np

from bridge.fusion.ekf_settings import EkfSettings
from bridge.fusion.ekf_state import EkfCoefficients, EkfState
from bridge.fusion.rest import RestDetector


class RestUpdate:
    """The rest steps of the ``ekf``'s correction; works on the ``EkfState`` it is given."""

    def __init__(
        self, settings: EkfSettings, coefficients: EkfCoefficients, detector: RestDetector
    ) -> None:
        """``detector``: the estimator's rest detector (its state is part of ``EkfState``)."""
        self._settings = settings
        self._coef = coefficients
        self._rest = detector

    def bias_update(self, st: EkfState, P: np.ndarray, dx: np.ndarray, inv_n: float) -> np.ndarray:
        """At rest, the interval's mean gyro reading (its sum in ``st`` times ``inv_n``) is the
        bias, ``rest_lookback_s`` late; adds to ``dx``, returns P (updated in place)."""
        g = st.interval_gyro_sum_rads
        rest_gyro = self._rest.bias_measurement(
            (g[0] * inv_n, g[1] * inv_n, g[2] * inv_n) if self._rest.at_rest else None
        )
        if rest_gyro is None:
            return P
        gx, gy, gz = rest_gyro
        bias = st.gyro_bias_rads
        y = np.array([gx - bias[0], gy - bias[1], gz - bias[2]]) - dx[3:6]
        sm = P[3:6, 3:6] + self._coef.rest_bias_noise_rads2
        gain = np.linalg.solve(sm, P[3:6, :]).T  # N x 3
        dx += gain @ y
        P -= gain @ P[3:6, :]
        return P

    def position_update(self, st: EkfState, t: float) -> None:
        """Position/velocity covariance over the interval of ``t`` s, and at rest the
        zero-velocity update (ZUPT), which stops position where the device stopped."""
        cfg = self._settings
        pp, pv, vv = st.position_velocity_covariance
        qa = cfg.accel_noise_mps2_per_sqrt_hz**2
        pp += 2 * t * pv + t * t * vv + qa * t**3 / 3.0
        pv += t * vv + qa * t * t / 2.0
        vv += qa * t
        if self._rest.at_rest:
            r = cfg.zupt_noise_mps**2
            sv = vv + r
            gain_p, gain_v = pv / sv, vv / sv
            v, p = st.velocity_mps, st.position_m
            for i in (0, 1, 2):
                y = -v[i]
                p[i] += gain_p * y
                v[i] += gain_v * y
            pp -= gain_p * pv
            pv_new = pv - gain_p * vv
            vv -= gain_v * vv
            pv = pv_new
        st.position_velocity_covariance = [pp, pv, vv]
