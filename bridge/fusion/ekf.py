"""``ekf``: a multiplicative (error-state) extended Kalman filter for attitude, gyro bias,
velocity and position -- the estimator the 2015 report's title promised.

State (``EkfState`` in ``ekf_state``: one object, which ``get_state``/``set_state`` copy)
    nominal: attitude quaternion q (body FRD -> NED), gyro bias b (rad/s, body), gyro scale-factor
    errors k (gyro = (1 + k) * rate + b), NED velocity v and position p; error state: a small
    rotation ``dtheta`` in the *earth* frame (q_true = exp(dtheta) * q), ``db`` and ``dk``;
    covariance P (9x9) for (dtheta, db, dk), and a 2x2 position/velocity covariance shared by the
    three NED axes. Scale factors are learned unless ``initial_scale_std`` is 0. Besides these,
    the state holds the gravity low-pass and its memory, the sums of the current correction
    interval, and the rest detector's and field reference's state. Settings (``EkfSettings``,
    frozen) and the constants derived from them (``EkfCoefficients``) are fixed at construction.

Prediction, every sample (``_predict``)
    q <- q * exp((gyro - b) dt) with the sample's own dt (firmware timestamps), v and p from the
    specific force rotated into NED plus gravity. With an earth-frame attitude error the error
    dynamics are dtheta' = -R db - R diag(w) dk, so the transition over an interval is
    [[I, -int R dt, -int R diag(w) dt], [0, I, 0], [0, 0, I]]: the integrals are accumulated per
    sample (18 additions) and the covariance is propagated only at correction time
    (``_propagate_covariance``). That keeps the per-sample cost to a few microseconds in pure
    Python.

Corrections, at ``correction_rate_hz`` (25 Hz; ``_correct``)
    - gravity (``ekf_gravity``): the specific force low-pass filtered in the earth frame, with a
      measurement model that knows the low-pass's memory (``accel_lag_model``) so bias and scale
      factors learn from it correctly; robust down-weighting of implausible innovations.
    - rest (``ekf_rest``, detection in ``rest``): when gyro and accelerometer have been steady
      for ``rest_min_s``, the mean gyro reading is a direct measurement of the bias (each
      interval's mean is used ``rest_lookback_s`` late, once the rest has outlasted it), and the
      velocity is zero (ZUPT), which bounds position whenever the device stops. The bias is also
      learned without a magnetometer: from rest and from the gravity corrections through the P
      correlations.
    - compass (``ekf_compass``, ``field_reference``): heading only, with magnetic-disturbance
      detection and rejection.

Credit. Rest detection and magnetic-disturbance rejection follow VQF (D. Laidig and T. Seel,
"VQF: Highly accurate IMU orientation estimation with bias estimation and magnetic disturbance
rejection", Information Fusion 91, 2023), and where ours do the same job they take its published
defaults: rest gyro threshold 2 deg/s (restThGyr; ours is on the norm of the low-passed gyro,
VQF's on the gyro's deviation from its low-pass), rest accelerometer threshold 0.5 m/s^2
(restThAcc), minimum rest 1.5 s (restMinT), rest filter time constant 0.5 s (restFilterTau; VQF's
filter is a second-order Butterworth, ours first order), field norm tolerance 10 % (magNormTh), dip
tolerance 10 deg (magDipTh), 20 s before a steady new field is accepted (magNewTime), counted
only while turning faster than 20 deg/s (magNewMinGyr), and 0.5 s of normal field before the
compass is used again (magMinUndisturbedTime). Ours differ elsewhere: the reference follows the
field with 30 s (VQF's magRefTau is 20 s); there is no maximum rejection time (VQF's
magMaxRejectionTime, 60 s): a disturbed compass stays unused until the field is normal again or
becomes the new reference; the start-up settling (``mag_reference_settle_s``) and the recovery
boost (``mag_recovery_s``, ``mag_recovery_factor``) are our own.

All parameters live in ``EkfSettings`` (``bridge.fusion.ekf_settings``, units in the names);
``DEFAULT_EKF_SETTINGS`` is the one set used everywhere, tuned once on the BROAD trials for all
of them.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

from bridge import quaternion as Q
from bridge.fusion.base import floats3, with_overrides
from bridge.fusion.ekf_compass import CompassUpdate
from bridge.fusion.ekf_gravity import GravityUpdate
from bridge.fusion.ekf_rest import RestUpdate
from bridge.fusion.ekf_settings import DEFAULT_EKF_SETTINGS, EkfSettings
from bridge.fusion.ekf_snapshot import CovarianceSnapshot, ekf_estimate, ekf_flags
from bridge.fusion.ekf_state import COUNTER_NAMES, ERROR_STATE_SIZE, EkfCoefficients, EkfState
from bridge.fusion.field_reference import FieldReference
from bridge.fusion.per_sample import all_finite
from bridge.fusion.rest import RestDetector
from bridge.fusion.tilt import magnetic_heading
from bridge.records import STANDARD_GRAVITY_MPS2, Estimate, EstimatorFlags

__all__ = ["DEFAULT_EKF_SETTINGS", "EkfEstimator", "EkfSettings", "EkfState"]

_MAX_DT_S = 1.0
"""A sample's dt must lie in (0, this) s, else it is counted as ``bad_dt`` and 1 / rate_hz is
used. This is a sanity bound against nonsense (NaN, inf, zero, negative, a clock that jumped),
not the gap policy: that is the timebase's, which in the bridge caps dt at its ``max_dt_s``
(0.1 s) and falls back to the nominal period after a gap, so only a zero step of the firmware
clock reaches this bound there. It is wider than the timebase's so the estimator does not
second-guess it and still integrates the honest long intervals of input that bypasses the
timebase (replays, tests, slow devices at a few Hz); a dt of a second or more is an outage,
over which integrating the last rate would only invent motion."""

_SMALL_HALF_ANGLE_SQ_RAD2 = 1e-10
"""Below this squared half rotation angle of one sample (rad^2), cos and sin(x)/x take their
Taylor series to second order: the neglected x^4 terms (< 1e-21) are far below double precision,
and sin(x)/x needs no division by a vanishing x."""

_GYRO_ONLY_HEADING_STD_RAD = 1e-6
"""Initial heading uncertainty without a compass: the start heading is the reference yaw is
relative to, so it is known exactly; tiny rather than 0 so P stays positive definite."""


class EkfEstimator:
    """See the module docstring. Implements ``bridge.fusion.interface.Estimator``.

    ``counters``: ``rejected_samples`` (non-finite gyro/accel, sample ignored), ``bad_dt`` (dt
    outside (0, 1) s, 1 / rate_hz used), ``mag_rejected`` (compass reading disturbed or its
    heading innovation implausible), ``accel_downweighted`` (implausible gravity innovation),
    ``tilt_resets`` (implausible for longer than ``accel_reset_s``: tilt uncertainty widened).
    """

    name = "ekf"

    def __init__(
        self,
        rate_hz: float = 200.0,
        settings: EkfSettings = DEFAULT_EKF_SETTINGS,
        **overrides: object,
    ) -> None:
        """``rate_hz``: nominal sample rate, used only when an update's dt is unusable.
        ``overrides`` replace fields of ``settings`` by name (ValueError for unknown names)."""
        settings = with_overrides(settings, overrides, self.name)
        self.settings = settings
        self._coef = EkfCoefficients.from_settings(settings, rate_hz)
        # Workspace of the covariance propagation: the identity with the drift blocks rewritten
        # at every correction (not state: nothing in it survives from one correction to the
        # next).
        self._phi = np.eye(ERROR_STATE_SIZE)
        # The detectors keep their state in ``self._state`` (bound by ``_bind``); the correction
        # steps work on the state they are handed.
        self._rest = RestDetector(settings)
        self._field = FieldReference(settings)
        self._gravity = GravityUpdate(settings, self._coef, self._field)
        self._rest_updates = RestUpdate(settings, self._coef, self._rest)
        self._compass = CompassUpdate(settings, self._field)
        self._covariances = CovarianceSnapshot()
        self._bind(EkfState.initial(settings, dict.fromkeys(COUNTER_NAMES, 0)))

    # ------------------------------------------------------------------------------ state

    def _bind(self, state: EkfState) -> None:
        """Make ``state`` the live state, the sub-objects' included."""
        self._state = state
        self._covariances.invalidate()
        self._rest.state = state.rest
        self._field.state = state.magnetic_field

    def reset(self) -> None:
        """Forget attitude, bias, scale, covariances, position and the initial heading; the next
        sample initialises as at start. ``counters`` are kept (they count over the lifetime)."""
        self._bind(EkfState.initial(self.settings, self._state.counters))

    def get_state(self) -> EkfState:
        """A deep copy of the live state, independent of it."""
        return copy.deepcopy(self._state)

    def set_state(self, state: EkfState) -> None:
        """Continue from a ``get_state`` snapshot (copied in, so it can be restored again)."""
        if not isinstance(state, EkfState):
            raise TypeError(f"ekf state must be an EkfState, got {type(state).__name__}")
        self._bind(copy.deepcopy(state))

    # ------------------------------------------------------------------------ per sample

    def update(self, gyro: object, accel: object, mag: object | None, dt: float) -> None:
        """One sample: gyro rad/s, accel m/s^2 (specific force), mag any unit or None (all body
        FRD), dt in s since the previous sample."""
        if (
            type(gyro) is np.ndarray
            and type(accel) is np.ndarray
            and gyro.shape == (3,) == accel.shape
        ):
            gx, gy, gz = gyro.tolist()
            ax, ay, az = accel.tolist()
        else:
            gx, gy, gz = floats3(gyro, "gyro")
            ax, ay, az = floats3(accel, "accel")
        st = self._state
        if not math.isfinite(gx + gy + gz + ax + ay + az):
            st.counters["rejected_samples"] += 1
            return
        if not (0.0 < dt < _MAX_DT_S):
            st.counters["bad_dt"] += 1
            dt = self._coef.nominal_dt_s
        m = None
        if mag is not None:
            m = (
                mag.tolist()
                if type(mag) is np.ndarray and mag.shape == (3,)
                else floats3(mag, "mag")
            )
            if not math.isfinite(m[0] + m[1] + m[2]) or (m[0] == m[1] == m[2] == 0.0):
                m = None
            else:
                st.last_mag = m
                st.mag_seen = True
        st.last_accel_mps2 = [ax, ay, az]
        if not st.initialised:
            self._initialise(ax, ay, az, m)
            return
        self._predict(gx, gy, gz, ax, ay, az, m, dt)
        st.interval_s += dt
        st.interval_samples += 1
        if st.interval_s * self.settings.correction_rate_hz >= 1.0:
            self._correct()

    def _predict(
        self,
        gx: float,
        gy: float,
        gz: float,
        ax: float,
        ay: float,
        az: float,
        m: list[float] | None,
        dt: float,
    ) -> None:
        """Propagate the nominal state by one sample (gyro rad/s, accel m/s^2, mag or None, dt
        s) and add the sample to the interval's sums."""
        st = self._state
        # Attitude: q <- q * exp(w dt / 2) with the bias and scale errors removed.
        bias, scale = st.gyro_bias_rads, st.gyro_scale_error
        wx, wy, wz = (
            (gx - bias[0]) / (1.0 + scale[0]),
            (gy - bias[1]) / (1.0 + scale[1]),
            (gz - bias[2]) / (1.0 + scale[2]),
        )
        st.rates_rads = (wx, wy, wz)
        hx, hy, hz = 0.5 * wx * dt, 0.5 * wy * dt, 0.5 * wz * dt
        n2 = hx * hx + hy * hy + hz * hz
        if n2 < _SMALL_HALF_ANGLE_SQ_RAD2:
            cos_n = 1.0 - 0.5 * n2
            sinc_n = 1.0 - n2 / 6.0
        else:
            n = math.sqrt(n2)
            cos_n = math.cos(n)
            sinc_n = math.sin(n) / n
        dx, dy, dz = sinc_n * hx, sinc_n * hy, sinc_n * hz
        qw, qx, qy, qz = st.quaternion
        nw = qw * cos_n - qx * dx - qy * dy - qz * dz
        nx = qw * dx + qx * cos_n + qy * dz - qz * dy
        ny = qw * dy - qx * dz + qy * cos_n + qz * dx
        nz = qw * dz + qx * dy - qy * dx + qz * cos_n
        inv_norm = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        qw, qx, qy, qz = nw * inv_norm, nx * inv_norm, ny * inv_norm, nz * inv_norm
        st.quaternion = (qw, qx, qy, qz)
        # Rotation matrix body -> NED.
        xx, yy, zz = qx * qx, qy * qy, qz * qz
        xy, xz, yz = qx * qy, qx * qz, qy * qz
        wxq, wyq, wzq = qw * qx, qw * qy, qw * qz
        r00, r01, r02 = 1 - 2 * (yy + zz), 2 * (xy - wzq), 2 * (xz + wyq)
        r10, r11, r12 = 2 * (xy + wzq), 1 - 2 * (xx + zz), 2 * (yz - wxq)
        r20, r21, r22 = 2 * (xz - wyq), 2 * (yz + wxq), 1 - 2 * (xx + yy)
        # Drift integrals: bias errors, dtheta' = -R db, so Phi_theta_b = -int R dt; scale
        # errors, dtheta' = -R diag(w) dk, so Phi_theta_k = -int R diag(w) dt.
        c = st.interval_rotation_integral_s
        c[0] += r00 * dt
        c[1] += r01 * dt
        c[2] += r02 * dt
        c[3] += r10 * dt
        c[4] += r11 * dt
        c[5] += r12 * dt
        c[6] += r20 * dt
        c[7] += r21 * dt
        c[8] += r22 * dt
        if self._coef.learn_scale:
            d = st.interval_rate_rotation_integral_rad
            wxd, wyd, wzd = wx * dt, wy * dt, wz * dt
            d[0] += r00 * wxd
            d[1] += r01 * wyd
            d[2] += r02 * wzd
            d[3] += r10 * wxd
            d[4] += r11 * wyd
            d[5] += r12 * wzd
            d[6] += r20 * wxd
            d[7] += r21 * wyd
            d[8] += r22 * wzd

        # Specific force in NED; rest detection; velocity and position.
        fn = r00 * ax + r01 * ay + r02 * az
        fe = r10 * ax + r11 * ay + r12 * az
        fd = r20 * ax + r21 * ay + r22 * az
        self._rest.update(gx, gy, gz, ax, ay, az, fn, fe, fd + STANDARD_GRAVITY_MPS2, dt)
        f_sum = st.interval_specific_force_sum_mps2
        f_sum[0] += fn
        f_sum[1] += fe
        f_sum[2] += fd
        g_sum = st.interval_gyro_sum_rads
        g_sum[0] += gx
        g_sum[1] += gy
        g_sum[2] += gz
        st.interval_accel_norm_deviation_sum_mps2 += abs(
            math.sqrt(ax * ax + ay * ay + az * az) - STANDARD_GRAVITY_MPS2
        )
        v, p = st.velocity_mps, st.position_m
        v[0] += fn * dt
        v[1] += fe * dt
        v[2] += (fd + STANDARD_GRAVITY_MPS2) * dt
        p[0] += v[0] * dt
        p[1] += v[1] * dt
        p[2] += v[2] * dt

        if m is not None:
            mx, my, mz = m
            m_sum = st.interval_field_sum
            m_sum[0] += r00 * mx + r01 * my + r02 * mz
            m_sum[1] += r10 * mx + r11 * my + r12 * mz
            m_sum[2] += r20 * mx + r21 * my + r22 * mz
            st.interval_field_samples += 1

    def _initialise(self, ax: float, ay: float, az: float, m: list[float] | None) -> None:
        """First usable sample: tilt from the accelerometer, heading from the compass if any."""
        cfg = self.settings
        st = self._state
        roll = math.atan2(-ay, -az)
        pitch = math.atan2(ax, math.sqrt(ay * ay + az * az))
        yaw = 0.0
        heading_std = _GYRO_ONLY_HEADING_STD_RAD
        if m is not None:
            h = magnetic_heading(m, (ax, ay, az))
            if h == h:
                yaw = Q.wrap_angle(h + cfg.declination_rad)
                heading_std = cfg.initial_heading_std_rad
                st.heading_initialised = True
        st.quaternion = Q.from_euler(roll, pitch, yaw)
        st.quaternion_at_last_correction = st.quaternion
        st.covariance[:3, :3] = np.diag(
            [cfg.initial_tilt_std_rad**2, cfg.initial_tilt_std_rad**2, heading_std**2]
        )
        st.initialised = True
        self._covariances.invalidate()

    # ------------------------------------------------------------------------ corrections

    def _correct(self) -> None:
        """The corrections at the end of an interval, in order: covariance propagation,
        gravity, rest bias, compass; then the error is folded into the nominal state, position
        and velocity get their covariance step and ZUPT, and a new interval starts."""
        st = self._state
        t = st.interval_s
        inv_n = 1.0 / st.interval_samples
        cmat = np.array(st.interval_rotation_integral_s).reshape(3, 3)
        dmat = np.array(st.interval_rate_rotation_integral_rad).reshape(3, 3)
        P = self._propagate_covariance(cmat, dmat, t)
        dx = np.zeros(ERROR_STATE_SIZE)
        P = self._gravity.correct(st, P, dx, cmat, dmat, t, inv_n)
        P = self._rest_updates.bias_update(st, P, dx, inv_n)
        if st.interval_field_samples:
            m = st.interval_field_sum
            inv_nm = 1.0 / st.interval_field_samples
            P = self._compass.correct(st, m[0] * inv_nm, m[1] * inv_nm, m[2] * inv_nm, t, P, dx)
        st.covariance = 0.5 * (P + P.T)
        self._apply_correction(dx)
        st.quaternion_at_last_correction = st.quaternion
        self._rest_updates.position_update(st, t)
        self._covariances.invalidate()
        st.interval_rotation_integral_s = [0.0] * 9
        st.interval_rate_rotation_integral_rad = [0.0] * 9
        st.interval_s = 0.0
        st.interval_samples = 0
        st.interval_specific_force_sum_mps2 = [0.0, 0.0, 0.0]
        st.interval_gyro_sum_rads = [0.0, 0.0, 0.0]
        st.interval_field_sum = [0.0, 0.0, 0.0]
        st.interval_field_samples = 0
        st.interval_accel_norm_deviation_sum_mps2 = 0.0

    def _propagate_covariance(self, cmat: np.ndarray, dmat: np.ndarray, t: float) -> np.ndarray:
        """P over the interval of ``t`` s: Phi = [[I, -C, -D], [0, I, 0], [0, 0, I]] with
        C = int R dt (``cmat``), D = int R diag(w) dt (``dmat``), plus the process noise."""
        cfg = self.settings
        st = self._state
        phi = self._phi
        np.negative(cmat, out=phi[:3, 3:6])
        np.negative(dmat, out=phi[:3, 6:])
        phi[2, 6:] *= cfg.scale_heading_coupling
        P = phi @ st.covariance @ phi.T
        P += self._coef.process_noise_per_s * t
        if cfg.gyro_scale_noise:
            # Scale-factor and misalignment errors grow with the angle turned: (eps * angle)^2
            # over the interval. The net angle, not the integral of |w|: vibration turns the
            # device back and forth and its scale error cancels.
            turned = Q.angle_between(st.quaternion_at_last_correction, st.quaternion)
            q_scale = (cfg.gyro_scale_noise * turned) ** 2
            P[0, 0] += q_scale
            P[1, 1] += q_scale
            P[2, 2] += q_scale * cfg.gyro_scale_noise_heading_factor
        return P

    def _apply_correction(self, dx: np.ndarray) -> None:
        """Fold the error estimate into the nominal state (the error is then zero again)."""
        st = self._state
        ex, ey, ez, dbx, dby, dbz, dkx, dky, dkz = dx.tolist()
        scale = st.gyro_scale_error
        lim = self.settings.max_scale_error
        scale[0] = min(max(scale[0] + dkx, -lim), lim)
        scale[1] = min(max(scale[1] + dky, -lim), lim)
        scale[2] = min(max(scale[2] + dkz, -lim), lim)
        if ex or ey or ez:
            dq = Q.exp((ex, ey, ez))
            st.quaternion = Q.normalize(Q.multiply(dq, st.quaternion))
            self._gravity.rotate_memory(st, dq)  # it lives in the estimate's earth frame
        bias = st.gyro_bias_rads
        bias[0] += dbx
        bias[1] += dby
        bias[2] += dbz

    # ------------------------------------------------------------------------ outputs

    @property
    def quaternion(self) -> np.ndarray:
        return np.array(self._state.quaternion)

    @property
    def euler(self) -> np.ndarray:
        return np.array(Q.to_euler(self._state.quaternion))

    @property
    def rates(self) -> np.ndarray:
        return np.array(self._state.rates_rads)

    @property
    def gyro_bias(self) -> np.ndarray:
        """Estimated gyro bias, rad/s, body frame."""
        return np.array(self._state.gyro_bias_rads)

    @property
    def gyro_scale_error(self) -> np.ndarray:
        """Estimated gyro scale-factor errors per body axis (gyro = (1 + k) rate + bias)."""
        return np.array(self._state.gyro_scale_error)

    @property
    def velocity(self) -> np.ndarray:
        return np.array(self._state.velocity_mps)

    @property
    def position(self) -> np.ndarray:
        return np.array(self._state.position_m)

    @property
    def at_rest(self) -> bool:
        return self._rest.at_rest

    @property
    def mag_disturbed(self) -> bool:
        return self._field.disturbed

    @property
    def mag_heading(self) -> float:
        st = self._state
        if st.last_mag is None:
            return math.nan
        h = magnetic_heading(st.last_mag, st.last_accel_mps2)
        return Q.wrap_angle(h + self.settings.declination_rad) if h == h else math.nan

    @property
    def attitude_covariance(self) -> np.ndarray:
        """Covariance of the attitude error (rad^2), as small rotations about N, E and D."""
        return self._state.covariance[:3, :3].copy()

    @property
    def bias_covariance(self) -> np.ndarray:
        """Covariance of the gyro bias estimate, (rad/s)^2."""
        return self._state.covariance[3:6, 3:6].copy()

    @property
    def velocity_covariance(self) -> np.ndarray:
        return np.eye(3) * self._state.position_velocity_covariance[2]

    @property
    def position_covariance(self) -> np.ndarray:
        return np.eye(3) * self._state.position_velocity_covariance[0]

    @property
    def outputs_finite(self) -> bool:
        st = self._state  # the Euler angles of a finite quaternion are finite
        return all_finite(*st.quaternion, *st.rates_rads, *st.velocity_mps, *st.position_m)

    @property
    def counters(self) -> Mapping[str, int]:
        """See the class docstring; a read-only copy."""
        return MappingProxyType(dict(self._state.counters))

    @property
    def flags(self) -> EstimatorFlags:
        """INITIALISED, HEADING_FROM_MAG (a compass reading anchors yaw), AT_REST,
        MAG_DISTURBED. Cheap (a few attribute reads and one table look-up), so a caller may
        read it every sample to see the bits change without taking a whole ``estimate``."""
        return ekf_flags(self._state)

    def estimate(self, time_s: float) -> Estimate:
        """The properties' values as one ``Estimate`` stamped ``time_s`` (``ekf_snapshot``)."""
        return ekf_estimate(self._state, time_s, self.mag_heading, self._covariances)
