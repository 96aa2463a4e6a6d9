"""What the ``ekf``'s ``estimate()`` and ``flags`` need beyond reading the state: the flag bits
by table look-up, and the snapshot's covariance matrices, built once per change.

Both run every sample when the pipeline takes a snapshot per sample, so they avoid what costs
there: or-ing ``IntFlag`` members (about 0.4 us each) and building the same 3x3 matrices again
between corrections (the covariances change only at a correction, 25 Hz by default).
"""

from __future__ import annotations

import numpy as np

from bridge import quaternion as Q
from bridge.fusion.ekf_state import EkfState
from bridge.fusion.per_sample import flag_table
from bridge.records import Estimate, EstimatorFlags

_FLAG_VALUES = flag_table(
    EstimatorFlags.INITIALISED,
    EstimatorFlags.HEADING_FROM_MAG,
    EstimatorFlags.AT_REST,
    EstimatorFlags.MAG_DISTURBED,
)
"""The ``ekf``'s flags by (initialised, heading from the compass, at rest, field disturbed) as
bits 1, 2, 4, 8."""


def ekf_flags(st: EkfState) -> EstimatorFlags:
    """INITIALISED, HEADING_FROM_MAG (a compass reading anchors yaw), AT_REST and
    MAG_DISTURBED of the state ``st``."""
    bits = 0
    if st.initialised:
        bits = 1
    if st.heading_initialised and st.mag_seen:
        bits |= 2
    if st.rest.at_rest:
        bits |= 4
    if st.magnetic_field.disturbed:
        bits |= 8
    return _FLAG_VALUES[bits]


Covariances = tuple[np.ndarray, np.ndarray, np.ndarray]
"""(attitude rad^2, velocity (m/s)^2, position m^2), each 3x3."""


class CovarianceSnapshot:
    """The snapshot's covariance matrices, rebuilt only after ``invalidate``.

    The estimator invalidates whenever the state's covariances may have changed (a correction,
    initialisation, reset, ``set_state``); ``matrices`` hands out the cached ones, which the
    caller copies before giving them away (they are not to be written to).
    """

    def __init__(self) -> None:
        self._matrices: Covariances | None = None

    def invalidate(self) -> None:
        """The state's covariances changed: build the matrices afresh on the next request."""
        self._matrices = None

    def matrices(self, st: EkfState) -> Covariances:
        """(attitude, velocity, position) covariances of ``st``, as the ``ekf``'s properties
        give them: the attitude block of P and the shared per-axis variances on the diagonal."""
        if self._matrices is None:
            pv = st.position_velocity_covariance
            self._matrices = (
                st.covariance[:3, :3].copy(),
                np.eye(3) * pv[2],
                np.eye(3) * pv[0],
            )
        return self._matrices


def ekf_estimate(
    st: EkfState, time_s: float, mag_heading_rad: float, covariances: CovarianceSnapshot
) -> Estimate:
    """The ``ekf``'s snapshot of ``st`` stamped ``time_s`` (bridge clock, s), read straight from
    the state (the values its output properties give); every array is the snapshot's own."""
    q = st.quaternion
    attitude, velocity, position = covariances.matrices(st)
    return Estimate(
        time_s=time_s,
        quaternion=np.array(q),
        euler_rad=np.array(Q.to_euler(q)),
        rates_rads=np.array(st.rates_rads),
        velocity_mps=np.array(st.velocity_mps),
        position_m=np.array(st.position_m),
        mag_heading_rad=mag_heading_rad,
        attitude_covariance=attitude.copy(),
        velocity_covariance=velocity.copy(),
        position_covariance=position.copy(),
        flags=ekf_flags(st),
    )
