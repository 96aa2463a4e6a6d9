"""The ``ekf``'s gravity measurement: the earth-frame low-pass of the specific force, its memory
of the drift integrals (the lag model) and the tilt update.

The specific force is rotated into the earth frame and low-pass filtered there
(``accel_tau_s``). Linear accelerations average out in the earth frame (velocity stays bounded)
while gravity stays; after every correction the filter state is rotated with the attitude
(``rotate_memory``), so it never lags the estimate. The innovation is the horizontal part of the
filtered direction against straight up. Its noise grows with |a| departing from g and with
implausible innovations (robust down-weighting), so tapping, vibration and linear acceleration
are trusted less.

The filtered gravity still remembers the attitude *errors* of the last seconds, and those differ
from today's by the gyro drift since. The measurement model carries that memory
(``accel_lag_model``): the same low-pass run on the drift integrals (int R dt, int R diag(w) dt)
gives the bias and scale-factor columns of the Jacobian, and the drift the nominal bias and scale
already explain is taken out of the innovation. Without it the slow states learn from a
measurement that lags by ``accel_tau_s``, and scale factors come out wrong. A scale factor learns
from gravity only after rotation about a horizontal axis (``scale_min_turn_rad``): turning about
the vertical shows no scale error in tilt.
"""

from __future__ import annotations

import math

import numpy as np

from bridge import quaternion as Q
from bridge.fusion.ekf_settings import EkfSettings
from bridge.fusion.ekf_state import ERROR_STATE_SIZE, EkfCoefficients, EkfState
from bridge.fusion.field_reference import FieldReference
from bridge.records import STANDARD_GRAVITY_MPS2

_MIN_GRAVITY_NORM_MPS2 = 1e-3
"""A filtered specific force shorter than this (free fall, a degenerate start) has no direction
to correct tilt with: the gravity update is skipped."""


class GravityUpdate:
    """The gravity step of the ``ekf``'s correction. Works on the ``EkfState`` it is given; of
    its own it keeps only the low-pass coefficients for the last interval length (a pure
    function of that length, so a cache, not state)."""

    def __init__(
        self, settings: EkfSettings, coefficients: EkfCoefficients, field: FieldReference
    ) -> None:
        """``field``: the estimator's field reference, told to settle again on a tilt reset."""
        self._settings = settings
        self._coef = coefficients
        self._field = field
        self._interval_s = math.nan
        self.coefficients = (1.0, 0.0, 0.0, 0.0, 0.0)
        """(b0, b1, b2, a1, a2) of the Butterworth low-pass for intervals of the last length."""

    def correct(
        self,
        st: EkfState,
        P: np.ndarray,
        dx: np.ndarray,
        cmat: np.ndarray,
        dmat: np.ndarray,
        t: float,
        inv_n: float,
    ) -> np.ndarray:
        """Horizontal part of the filtered specific-force direction against "up", over the
        interval of ``t`` s and ``1 / inv_n`` samples, from the interval's sums in ``st``;
        adds to ``dx``, returns the new P."""
        cfg = self._settings
        f_sum = st.interval_specific_force_sum_mps2
        fx, fy, fz = self.lowpass(st, f_sum[0] * inv_n, f_sum[1] * inv_n, f_sum[2] * inv_n, t)
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        if not norm > _MIN_GRAVITY_NORM_MPS2:
            return P
        ux, uy, uz = fx / norm, fy / norm, fz / norm
        h = np.zeros((2, ERROR_STATE_SIZE))
        h[0, 1], h[0, 2], h[1, 0], h[1, 2] = uz, -uy, -uz, ux
        yx, yy = -ux, -uy
        if cfg.accel_lag_model:
            zx, zy = self._lag_model(st, h, cmat, dmat)
            yx -= zx
            yy -= zy
        ph = P @ h.T
        (hph00, hph01), (_, hph11) = (h @ ph).tolist()
        dev = st.interval_accel_norm_deviation_sum_mps2 * inv_n / STANDARD_GRAVITY_MPS2
        sigma = cfg.accel_noise_rad * (1.0 + cfg.accel_norm_weight * dev)
        r = sigma * sigma
        a00, a11 = hph00 + r, hph11 + r
        det = a00 * a11 - hph01 * hph01
        d2 = (a11 * yx * yx - 2.0 * hph01 * yx * yy + a00 * yy * yy) / det
        if d2 > cfg.accel_gate:
            # Implausible: a knock or a sustained acceleration. Trust it less, smoothly --
            # unless it persists longer than any acceleration can (velocity stays bounded):
            # then the estimate is what is wrong, and its tilt uncertainty is widened.
            st.counters["accel_downweighted"] += 1
            st.accel_gated_s += t
            gated = True
            if st.accel_gated_s > cfg.accel_reset_s:
                st.counters["tilt_resets"] += 1
                st.accel_gated_s = 0.0
                # The tilt is what is wrong: widen it, and cut its ties to the other states
                # so the large correction to come does not leak into them.
                P[:2, 2:] = 0.0
                P[2:, :2] = 0.0
                P[0, 0] += cfg.initial_tilt_std_rad**2
                P[1, 1] += cfg.initial_tilt_std_rad**2
                ph = P @ h.T
                (hph00, hph01), (_, hph11) = (h @ ph).tolist()
                self._field.restart_settling()  # the dip seen so far came with the wrong tilt
            else:
                r *= d2 / cfg.accel_gate
            a00, a11 = hph00 + r, hph11 + r
            det = a00 * a11 - hph01 * hph01
        else:
            gated = False
            st.accel_gated_s = 0.0
        sinv = np.array([[a11, -hph01], [-hph01, a00]]) / det
        gain = ph @ sinv
        self._constrain_gain(gain, h, gated, dev)
        dx += gain @ np.array([yx, yy])
        ikh = self._coef.identity - gain @ h
        return ikh @ P @ ikh.T + (gain @ gain.T) * r  # Joseph form: valid for the constrained gain

    def _constrain_gain(
        self, gain: np.ndarray, h: np.ndarray, gated: bool, accel_dev: float
    ) -> None:
        """Zero the rows (in place) of the states this gravity innovation must not teach.
        ``accel_dev`` is the interval's mean | |f| - g | / g."""
        cfg = self._settings
        if gated:
            gain[3:] = 0.0  # an implausible innovation teaches the slow states nothing
        if accel_dev > cfg.scale_learning_max_accel_dev:
            # The specific force departs from g: linear or centripetal acceleration, which
            # looks like a rate error; the scale factors learn only from clean gravity.
            gain[6:] = 0.0
        elif self._coef.learn_scale:
            # Gravity sees a scale error only through rotation about a horizontal axis
            # (``scale_min_turn_rad``). On plain floats: three numpy calls on 3-vectors cost
            # more than the whole test.
            least = cfg.scale_min_turn_rad**2
            row0, row1 = h[:, 6:].tolist()
            for i in range(3):
                if row0[i] * row0[i] + row1[i] * row1[i] < least:
                    gain[6 + i] = 0.0
        if not cfg.accel_corrects_heading:
            # Gravity carries no heading information: a heading correction through the
            # correlations only amplifies model errors, so that gain row is zeroed.
            gain[2] = 0.0

    def lowpass(self, st: EkfState, x: float, y: float, z: float, t: float) -> Q.Vec3:
        """Second-order Butterworth low-pass of the earth-frame specific force (direct form II
        transposed), cutoff sqrt(2) / (2 pi tau); coefficients follow the interval length ``t``
        s. Its state is ``st.gravity_lowpass_*``; returns the filtered value, m/s^2."""
        if self._interval_s != t:
            fc = math.sqrt(2.0) / (2.0 * math.pi * self._settings.accel_tau_s)
            c = math.tan(math.pi * min(fc * t, 0.49))
            d = c * c + math.sqrt(2.0) * c + 1.0
            b0 = c * c / d
            a1 = 2.0 * (c * c - 1.0) / d
            a2 = (1.0 - math.sqrt(2.0) * c + c * c) / d
            self.coefficients = (b0, 2.0 * b0, b0, a1, a2)
            self._interval_s = t
        b0, b1, b2, a1, a2 = self.coefficients
        z1, z2 = st.gravity_lowpass_z1_mps2, st.gravity_lowpass_z2_mps2
        if z1 is None or z2 is None:
            # Start in steady state at the first value.
            st.gravity_lowpass_z1_mps2 = [(1.0 - b0) * x, (1.0 - b0) * y, (1.0 - b0) * z]
            st.gravity_lowpass_z2_mps2 = [(b2 - a2) * x, (b2 - a2) * y, (b2 - a2) * z]
            st.gravity_lowpass_mps2 = (x, y, z)
            return st.gravity_lowpass_mps2
        out = []
        for i, v in enumerate((x, y, z)):
            o = b0 * v + z1[i]
            z1[i] = b1 * v - a1 * o + z2[i]
            z2[i] = b2 * v - a2 * o
            out.append(o)
        st.gravity_lowpass_mps2 = (out[0], out[1], out[2])
        return st.gravity_lowpass_mps2

    def _lag_model(
        self, st: EkfState, h: np.ndarray, cmat: np.ndarray, dmat: np.ndarray
    ) -> tuple[float, float]:
        """The gravity low-pass's memory in the measurement model (``accel_lag_model``).

        The filtered gravity sees the error of the past: e_seen = e + X_C (b + db) - X_N (+ the
        same for the scale factors). The unknown part enters the bias (and scale) columns of
        ``h``, set here in place; the known part, the drift the nominal bias and scale already
        explain, is returned as the innovation offset (x, y), rad.
        """
        bias_now, scale_now = np.array(st.gyro_bias_rads), np.array(st.gyro_scale_error)
        x = self.lag_step(st, cmat, dmat, bias_now, scale_now)
        ht = h[:, :3]
        xc = x[:, 0:3]
        h[:, 3:6] = ht @ xc
        known = xc @ bias_now - x[:, 6]
        if self._coef.learn_scale:
            xd = x[:, 3:6]
            h[:, 6:] = ht @ xd
            known += xd @ scale_now - x[:, 7]
        zx, zy = (ht @ known).tolist()
        return zx, zy

    def lag_step(
        self,
        st: EkfState,
        cmat: np.ndarray,
        dmat: np.ndarray,
        bias: np.ndarray,
        scale: np.ndarray,
    ) -> np.ndarray:
        """Advance the low-pass on the drift integrals S by this interval (``cmat`` = int R dt,
        ``dmat`` = int R diag(w) dt, with the nominal ``bias`` and ``scale`` errors in force
        over it), with the gravity filter's coefficients, set by ``lowpass`` for the interval;
        returns X = S - lowpass(S), 3 x 8 as S.

        The filter state is kept relative to the current S (S is re-based to 0 after every step,
        which unit DC gain makes exact), so nothing grows with the run's length. Its state is
        ``st.drift_lowpass_*``.
        """
        inc = np.empty((3, 8))
        inc[:, 0:3] = cmat
        inc[:, 3:6] = dmat
        inc[:, 6] = cmat @ bias
        inc[:, 7] = dmat @ scale
        z1, z2 = st.drift_lowpass_z1, st.drift_lowpass_z2
        if z1 is None or z2 is None:
            # Start in steady state at the first interval, as the gravity filter does.
            st.drift_lowpass_z1 = np.zeros((3, 8))
            st.drift_lowpass_z2 = np.zeros((3, 8))
            return st.drift_lowpass_z1.copy()
        b0, b1, b2, a1, a2 = self.coefficients
        out = b0 * inc + z1
        st.drift_lowpass_z1 = b1 * inc - a1 * out + z2 - (1.0 - b0) * inc
        st.drift_lowpass_z2 = b2 * inc - a2 * out - (b2 - a2) * inc
        return inc - out

    def rotate_memory(self, st: EkfState, dq: Q.Quat) -> None:
        """An attitude correction ``dq`` (earth frame) turns the earth frame of the estimate:
        the filtered gravity and the memory of the drift integrals (earth-frame rows) turn
        along with it."""
        z1, z2 = st.gravity_lowpass_z1_mps2, st.gravity_lowpass_z2_mps2
        if z1 is not None and z2 is not None:
            st.gravity_lowpass_z1_mps2 = list(Q.rotate(dq, z1))
            st.gravity_lowpass_z2_mps2 = list(Q.rotate(dq, z2))
            st.gravity_lowpass_mps2 = Q.rotate(dq, st.gravity_lowpass_mps2)
        if st.drift_lowpass_z1 is not None and st.drift_lowpass_z2 is not None:
            rot = Q.to_matrix(dq)
            st.drift_lowpass_z1 = rot @ st.drift_lowpass_z1
            st.drift_lowpass_z2 = rot @ st.drift_lowpass_z2
