"""The ``ekf``'s compass measurement: heading only, from the field rotated into the earth frame.

The gain rows of the tilt errors are zeroed, so the compass never tilts the estimate. The field's
norm and dip angle are checked against references learned online (``field_reference``): a
disturbed field is rejected, a disturbance that stays steady for ``mag_new_reference_s`` becomes
the new reference, and after a disturbance the heading is pulled back at a faster rate for a
while. A field that looks normal but gives heading innovations far beyond the covariance is
rejected too; if those agree with each other for ``mag_gate_reset_s``, the heading is what is off
and is re-anchored to the compass.
"""

from __future__ import annotations

import math

import numpy as np

from bridge import quaternion as Q
from bridge.fusion.ekf_settings import EkfSettings
from bridge.fusion.ekf_state import EkfState
from bridge.fusion.field_reference import FieldReference

_MIN_HORIZONTAL_FIELD_RATIO = 1e-9
"""A mean field whose horizontal part is below this fraction of its norm (pointing straight up
or down) has no heading: the compass update is skipped."""


class CompassUpdate:
    """The compass step of the ``ekf``'s correction; works on the ``EkfState`` it is given."""

    def __init__(self, settings: EkfSettings, field: FieldReference) -> None:
        """``field``: the estimator's field reference (its state is part of ``EkfState``)."""
        self._settings = settings
        self._field = field

    def correct(
        self,
        st: EkfState,
        mx: float,
        my: float,
        mz: float,
        t: float,
        P: np.ndarray,
        dx: np.ndarray,
    ) -> np.ndarray:
        """Heading update from the mean earth-frame field (``mx, my, mz``, the magnetometer's
        unit) of an interval of ``t`` s; adds to ``dx``, returns the new P."""
        cfg = self._settings
        norm = math.sqrt(mx * mx + my * my + mz * mz)
        horiz = math.hypot(mx, my)
        if norm <= 0.0 or horiz < _MIN_HORIZONTAL_FIELD_RATIO * norm:
            return P
        dip = math.atan2(mz, horiz)
        wx, wy, wz = st.rates_rads
        turning = wx * wx + wy * wy + wz * wz > cfg.mag_new_reference_min_rate_rads**2
        if not self._field.check(norm, dip, t, turning):
            st.counters["mag_rejected"] += 1
            return P
        # Innovation after the corrections so far (the heading part of them turns the field).
        heading = math.atan2(my, mx) + float(dx[2])
        y = Q.wrap_angle(cfg.declination_rad - heading)
        if not st.heading_initialised:
            dx[2] += y
            P[2, :] = 0.0
            P[:, 2] = 0.0
            P[2, 2] = cfg.initial_heading_std_rad**2
            st.heading_initialised = True
            return P
        sigma = cfg.mag_noise_rad * self._field.noise_factor(t)
        r = sigma * sigma
        pzz = float(P[2, 2])
        # A heading innovation far beyond what the covariance allows is a field that looks normal
        # but is not (a magnet whose field happens to have the right norm and dip). If such
        # innovations persist and agree with each other, the heading itself is off: re-anchor it.
        if y * y > cfg.mag_gate * (pzz + r):
            st.counters["mag_rejected"] += 1
            held = st.heading_gate
            if held is None or abs(Q.wrap_angle(y - held[1])) > cfg.mag_gate_agreement_rad:
                st.heading_gate = (0.0, y)
            else:
                st.heading_gate = (held[0] + t, held[1])
                if held[0] + t >= cfg.mag_gate_reset_s:
                    st.heading_gate = None
                    st.heading_initialised = False
            return P
        st.heading_gate = None
        gain = P[:, 2] / (pzz + r)
        gain[0] = 0.0
        gain[1] = 0.0  # the compass never tilts the estimate
        if not cfg.mag_corrects_bias:
            gain[3:] = 0.0
        dx += gain * y
        # Joseph form, valid for the constrained gain: (I - k e3^T) P (I - k e3^T)^T + r k k^T.
        pk = P[:, 2].copy()
        kp = np.outer(gain, pk)  # its transpose is outer(pk, gain), element for element
        return P - kp - kp.T + np.outer(gain, gain) * (pzz + r)
