"""``ekf``: a multiplicative (error-state) extended Kalman filter for attitude, gyro bias,
velocity and position -- the estimator the 2015 report's title promised.

State
    nominal: attitude quaternion q (body FRD -> NED), gyro bias b (rad/s, body), gyro scale-factor
    errors k (gyro = (1 + k) * rate + b), NED velocity v and position p; error state: a small
    rotation ``dtheta`` in the *earth* frame (q_true = exp(dtheta) * q), ``db`` and ``dk``;
    covariance P (9x9) for (dtheta, db, dk), and a 2x2 position/velocity covariance shared by the
    three NED axes. Scale factors are learned unless ``initial_scale_std`` is 0.

Prediction, every sample
    q <- q * exp((gyro - b) dt) with the sample's own dt (firmware timestamps), v and p from the
    specific force rotated into NED plus gravity. With an earth-frame attitude error the error
    dynamics are dtheta' = -R db - R diag(w) dk, so the transition over an interval is
    [[I, -int R dt, -int R diag(w) dt], [0, I, 0], [0, 0, I]]: the integrals are accumulated per
    sample (18 additions) and the covariance is propagated only at correction time. That keeps
    the per-sample cost to a few microseconds in pure Python.

Corrections, at ``correction_rate_hz`` (25 Hz)
    - gravity: the specific force rotated into the earth frame and low-pass filtered there
      (``accel_tau_s``). Linear accelerations average out in the earth frame (velocity stays
      bounded) while gravity stays; after every correction the filter state is rotated with the
      attitude, so it never lags the estimate. The innovation is the horizontal part of the
      filtered direction against straight up. Its noise grows with |a| departing from g and with
      implausible innovations (robust down-weighting), so tapping, vibration and linear
      acceleration are trusted less.
      The filtered gravity still remembers the attitude *errors* of the last seconds, and those
      differ from today's by the gyro drift since. The measurement model carries that memory
      (``accel_lag_model``): the same low-pass run on the drift integrals (int R dt,
      int R diag(w) dt) gives the bias and scale-factor columns of the Jacobian, and the drift the
      nominal bias and scale already explain is taken out of the innovation. Without it the slow
      states learn from a measurement that lags by ``accel_tau_s``, and scale factors come out
      wrong. A scale factor learns from gravity only after rotation about a horizontal axis
      (``scale_min_turn_rad``): turning about the vertical shows no scale error in tilt.
    - magnetometer: the field rotated into the earth frame gives a heading innovation only; the
      gain rows of the tilt errors are zeroed, so the compass never tilts the estimate. The field's
      norm and dip angle are checked against references learned online; a disturbed field is
      rejected, a disturbance that stays steady for ``mag_new_reference_s`` becomes the new
      reference, and after a disturbance the heading is pulled back at a faster rate for a while
      (``bridge.fusion.field_reference``).
    - rest (``bridge.fusion.rest``): when gyro and accelerometer have been steady for
      ``rest_min_s``, the mean gyro reading is a direct measurement of the bias (sharpening it
      fast; each interval's mean is used ``rest_lookback_s`` late, once the rest has outlasted
      it), and the velocity is zero (ZUPT), which bounds position whenever the device stops.
      The bias is also learned without a magnetometer: from rest and from the gravity
      corrections through the P correlations.

All parameters live in ``EkfSettings`` (``bridge.fusion.ekf_settings``, units in the names);
``DEFAULT_EKF_SETTINGS`` is the one set used everywhere, tuned once on the BROAD trials for all
of them.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from bridge import quaternion as Q
from bridge.fusion.ekf_settings import DEFAULT_EKF_SETTINGS, EkfSettings
from bridge.fusion.field_reference import FieldReference
from bridge.fusion.rest import RestDetector
from bridge.fusion.tilt import magnetic_heading
from bridge.records import STANDARD_GRAVITY_MPS2, Estimate, EstimatorFlags

__all__ = ["DEFAULT_EKF_SETTINGS", "EkfEstimator", "EkfSettings"]

_N = 9
"""Error-state size: attitude (3, earth frame), gyro bias (3), gyro scale factors (3)."""


def _floats3(v: object, label: str) -> list[float]:
    out = v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]  # type: ignore[union-attr]
    if len(out) != 3:
        raise ValueError(f"{label} must have 3 components (x, y, z), got {len(out)}")
    return out


class EkfEstimator:
    """See the module docstring. Implements ``bridge.fusion.interface.Estimator``."""

    name = "ekf"

    def __init__(
        self, rate_hz: float = 200.0, settings: EkfSettings = DEFAULT_EKF_SETTINGS, **overrides
    ) -> None:
        if overrides:
            known = {f.name for f in dataclasses.fields(EkfSettings)}
            unknown = sorted(set(overrides) - known)
            if unknown:
                raise ValueError(
                    f"unknown ekf settings {unknown}; expected some of: {', '.join(sorted(known))}"
                )
            settings = dataclasses.replace(settings, **overrides)
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.settings = settings
        self._nominal_dt = 1.0 / rate_hz
        self.counters = {
            "rejected_samples": 0,
            "bad_dt": 0,
            "mag_rejected": 0,
            "accel_downweighted": 0,
            "tilt_resets": 0,
        }
        # Constants of the correction step, built once.
        self._eye = np.eye(_N)
        self._phi = np.eye(_N)
        tilt_q = (settings.gyro_noise_rads_per_sqrt_hz * settings.gyro_noise_tilt_factor) ** 2
        self._q_rate = np.diag(
            [tilt_q, tilt_q, settings.gyro_noise_rads_per_sqrt_hz**2]
            + [settings.gyro_bias_walk_rads_per_sqrt_s**2] * 3
            + [settings.gyro_scale_walk_per_sqrt_s**2] * 3
        )
        self._rest_r = np.eye(3) * settings.rest_bias_noise_rads**2
        self._learn_scale = settings.initial_scale_std > 0.0
        self.reset()

    # ------------------------------------------------------------------------------ state

    def reset(self) -> None:
        s = self.settings
        self._initialised = False
        self._heading_initialised = False
        self._q = (1.0, 0.0, 0.0, 0.0)
        self._r = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        self._b = [0.0, 0.0, 0.0]
        self._rates = (0.0, 0.0, 0.0)
        self._v = [0.0, 0.0, 0.0]
        self._p = [0.0, 0.0, 0.0]
        self._P = np.zeros((_N, _N))
        self._P[3:6, 3:6] = np.eye(3) * s.initial_bias_std_rads**2
        self._P[6:, 6:] = np.eye(3) * s.initial_scale_std**2
        self._k = [0.0, 0.0, 0.0]  # gyro scale-factor errors: gyro = (1 + k) * rate + b
        # Position/velocity covariance, the same for each NED axis: (pp, pv, vv).
        self._pv_cov = [0.0, 0.0, 0.0]
        self._a_lpf: tuple[float, float, float] = (0.0, 0.0, -STANDARD_GRAVITY_MPS2)
        self._lp_s1: list[float] | None = None
        self._lp_s2: list[float] | None = None
        self._lp_t = math.nan
        self._lp_coef = (1.0, 0.0, 0.0, 0.0, 0.0)
        # Memory of the gravity low-pass (``accel_lag_model``): the same Butterworth's state on
        # the drift integrals S = [int R dt, int R diag(w) dt, int R b dt, int R diag(w) k dt]
        # (3 x 8, rows in the earth frame); X = S - lowpass(S) is the drift the filtered gravity
        # has not seen yet.
        self._lag_s1: np.ndarray | None = None
        self._lag_s2: np.ndarray | None = None
        # Accumulators between corrections.
        self._acc_c = [0.0] * 9  # integral of R dt
        self._acc_d = [0.0] * 9  # integral of R diag(w) dt
        self._acc_t = 0.0
        self._acc_n = 0
        self._acc_a = [0.0, 0.0, 0.0]  # sum of R f
        self._acc_g = [0.0, 0.0, 0.0]  # sum of body gyro
        self._acc_m = [0.0, 0.0, 0.0]  # sum of R m
        self._acc_nm = 0
        self._acc_norm_dev = 0.0  # sum of | |f| - g |
        self._q_last_correction = self._q
        self._rest = RestDetector(s)
        # Magnetometer references and disturbance state.
        self._field = FieldReference(s)
        self._accel_gated_s = 0.0
        self._mag_gated_since: tuple[float, float] | None = None
        self._last_mag: list[float] | None = None
        self._last_accel = [0.0, 0.0, -STANDARD_GRAVITY_MPS2]
        self._use_mag_seen = False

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
            gx, gy, gz = _floats3(gyro, "gyro")
            ax, ay, az = _floats3(accel, "accel")
        if not math.isfinite(gx + gy + gz + ax + ay + az):
            self.counters["rejected_samples"] += 1
            return
        if not (0.0 < dt < 1.0):
            self.counters["bad_dt"] += 1
            dt = self._nominal_dt
        m = None
        if mag is not None:
            m = (
                mag.tolist()
                if type(mag) is np.ndarray and mag.shape == (3,)
                else _floats3(mag, "mag")
            )
            if not math.isfinite(m[0] + m[1] + m[2]) or (m[0] == m[1] == m[2] == 0.0):
                m = None
            else:
                self._last_mag = m
                self._use_mag_seen = True
        self._last_accel = [ax, ay, az]
        if not self._initialised:
            self._initialise(ax, ay, az, m)
            return

        # Attitude: q <- q * exp(w dt / 2) with the bias removed.
        b, k = self._b, self._k
        wx, wy, wz = (
            (gx - b[0]) / (1.0 + k[0]),
            (gy - b[1]) / (1.0 + k[1]),
            (gz - b[2]) / (1.0 + k[2]),
        )
        self._rates = (wx, wy, wz)
        hx, hy, hz = 0.5 * wx * dt, 0.5 * wy * dt, 0.5 * wz * dt
        n2 = hx * hx + hy * hy + hz * hz
        if n2 < 1e-10:
            c = 1.0 - 0.5 * n2
            s = 1.0 - n2 / 6.0
        else:
            n = math.sqrt(n2)
            c = math.cos(n)
            s = math.sin(n) / n
        dx, dy, dz = s * hx, s * hy, s * hz
        qw, qx, qy, qz = self._q
        nw = qw * c - qx * dx - qy * dy - qz * dz
        nx = qw * dx + qx * c + qy * dz - qz * dy
        ny = qw * dy - qx * dz + qy * c + qz * dx
        nz = qw * dz + qx * dy - qy * dx + qz * c
        k = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        qw, qx, qy, qz = nw * k, nx * k, ny * k, nz * k
        self._q = (qw, qx, qy, qz)
        # Rotation matrix body -> NED.
        xx, yy, zz = qx * qx, qy * qy, qz * qz
        xy, xz, yz = qx * qy, qx * qz, qy * qz
        wx_, wy_, wz_ = qw * qx, qw * qy, qw * qz
        r00, r01, r02 = 1 - 2 * (yy + zz), 2 * (xy - wz_), 2 * (xz + wy_)
        r10, r11, r12 = 2 * (xy + wz_), 1 - 2 * (xx + zz), 2 * (yz - wx_)
        r20, r21, r22 = 2 * (xz - wy_), 2 * (yz + wx_), 1 - 2 * (xx + yy)
        self._r = (r00, r01, r02, r10, r11, r12, r20, r21, r22)
        cacc = self._acc_c
        cacc[0] += r00 * dt
        cacc[1] += r01 * dt
        cacc[2] += r02 * dt
        cacc[3] += r10 * dt
        cacc[4] += r11 * dt
        cacc[5] += r12 * dt
        cacc[6] += r20 * dt
        cacc[7] += r21 * dt
        cacc[8] += r22 * dt
        if self._learn_scale:
            self._accumulate_scale(r00, r01, r02, r10, r11, r12, r20, r21, r22, wx, wy, wz, dt)

        # Specific force in NED; velocity and position.
        fn = r00 * ax + r01 * ay + r02 * az
        fe = r10 * ax + r11 * ay + r12 * az
        fd = r20 * ax + r21 * ay + r22 * az
        self._rest.update(gx, gy, gz, ax, ay, az, fn, fe, fd + STANDARD_GRAVITY_MPS2, dt)
        acc_a = self._acc_a
        acc_a[0] += fn
        acc_a[1] += fe
        acc_a[2] += fd
        acc_g = self._acc_g
        acc_g[0] += gx
        acc_g[1] += gy
        acc_g[2] += gz
        self._acc_norm_dev += abs(math.sqrt(ax * ax + ay * ay + az * az) - STANDARD_GRAVITY_MPS2)
        v, p = self._v, self._p
        v[0] += fn * dt
        v[1] += fe * dt
        v[2] += (fd + STANDARD_GRAVITY_MPS2) * dt
        p[0] += v[0] * dt
        p[1] += v[1] * dt
        p[2] += v[2] * dt

        if m is not None:
            mx, my, mz = m
            acc_m = self._acc_m
            acc_m[0] += r00 * mx + r01 * my + r02 * mz
            acc_m[1] += r10 * mx + r11 * my + r12 * mz
            acc_m[2] += r20 * mx + r21 * my + r22 * mz
            self._acc_nm += 1

        self._acc_t += dt
        self._acc_n += 1
        if self._acc_t * self.settings.correction_rate_hz >= 1.0:
            self._correct()

    def _accumulate_scale(
        self,
        r00: float,
        r01: float,
        r02: float,
        r10: float,
        r11: float,
        r12: float,
        r20: float,
        r21: float,
        r22: float,
        wx: float,
        wy: float,
        wz: float,
        dt: float,
    ) -> None:
        """Scale-factor errors: dtheta' = -R diag(w) dk, so Phi_theta_k = -int R diag(w) dt."""
        d = self._acc_d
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

    def _initialise(self, ax: float, ay: float, az: float, m: list[float] | None) -> None:
        s = self.settings
        roll = math.atan2(-ay, -az)
        pitch = math.atan2(ax, math.sqrt(ay * ay + az * az))
        yaw = 0.0
        heading_std = 1e-6  # without a compass the start heading is the reference
        if m is not None:
            h = magnetic_heading(m, (ax, ay, az))
            if h == h:
                yaw = Q.wrap_angle(h + s.declination_rad)
                heading_std = s.initial_heading_std_rad
                self._heading_initialised = True
        self._q = Q.from_euler(roll, pitch, yaw)
        self._q_last_correction = self._q
        r = Q.to_matrix(self._q)
        self._r = tuple(r.ravel().tolist())
        self._P[:3, :3] = np.diag(
            [s.initial_tilt_std_rad**2, s.initial_tilt_std_rad**2, heading_std**2]
        )
        self._initialised = True

    # ------------------------------------------------------------------------ corrections

    def _correct(self) -> None:
        s = self.settings
        t = self._acc_t
        n = self._acc_n
        inv_n = 1.0 / n
        # Propagate P over the interval: Phi = [[I, -C, -D], [0, I, 0], [0, 0, I]],
        # C = int R dt, D = int R diag(w) dt.
        cmat = np.array(self._acc_c).reshape(3, 3)
        dmat = np.array(self._acc_d).reshape(3, 3)
        phi = self._phi
        np.negative(cmat, out=phi[:3, 3:6])
        np.negative(dmat, out=phi[:3, 6:])
        phi[2, 6:] *= s.scale_heading_coupling
        P = phi @ self._P @ phi.T
        P += self._q_rate * t
        if s.gyro_scale_noise:
            # Scale-factor and misalignment errors grow with the angle turned: (eps * angle)^2
            # over the interval. The net angle, not the integral of |w|: vibration turns the
            # device back and forth and its scale error cancels.
            turned = Q.angle_between(self._q_last_correction, self._q)
            q_scale = (s.gyro_scale_noise * turned) ** 2
            P[0, 0] += q_scale
            P[1, 1] += q_scale
            P[2, 2] += q_scale * s.gyro_scale_noise_heading_factor
        dx = np.zeros(_N)

        # Gravity: horizontal part of the filtered specific-force direction against "up".
        a = self._acc_a
        fx, fy, fz = self._lowpass(a[0] * inv_n, a[1] * inv_n, a[2] * inv_n, t)
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        if norm > 1e-3:
            ux, uy, uz = fx / norm, fy / norm, fz / norm
            h = np.zeros((2, _N))
            h[0, 1], h[0, 2], h[1, 0], h[1, 2] = uz, -uy, -uz, ux
            yx, yy = -ux, -uy
            if s.accel_lag_model:
                # The filtered gravity sees the error of the past: e_seen = e + X_C (b + db)
                # - X_N (+ the same for the scale factors). The known part is removed from the
                # innovation, the unknown part enters the bias and scale columns.
                b_now, k_now = np.array(self._b), np.array(self._k)
                x = self._lag_step(cmat, dmat, b_now, k_now)
                ht = h[:, :3]
                xc = x[:, 0:3]
                h[:, 3:6] = ht @ xc
                known = xc @ b_now - x[:, 6]
                if self._learn_scale:
                    xd = x[:, 3:6]
                    h[:, 6:] = ht @ xd
                    known += xd @ k_now - x[:, 7]
                zx, zy = (ht @ known).tolist()
                yx -= zx
                yy -= zy
            ph = P @ h.T
            (s00, s01), (_, s11) = (h @ ph).tolist()
            dev = self._acc_norm_dev * inv_n / STANDARD_GRAVITY_MPS2
            sigma = s.accel_noise_rad * (1.0 + s.accel_norm_weight * dev)
            r = sigma * sigma
            a00, a11 = s00 + r, s11 + r
            det = a00 * a11 - s01 * s01
            d2 = (a11 * yx * yx - 2.0 * s01 * yx * yy + a00 * yy * yy) / det
            if d2 > s.accel_gate:
                # Implausible: a knock or a sustained acceleration. Trust it less, smoothly --
                # unless it persists longer than any acceleration can (velocity stays bounded):
                # then the estimate is what is wrong, and its tilt uncertainty is widened.
                self.counters["accel_downweighted"] += 1
                self._accel_gated_s += t
                gated = True
                if self._accel_gated_s > s.accel_reset_s:
                    self.counters["tilt_resets"] += 1
                    self._accel_gated_s = 0.0
                    # The tilt is what is wrong: widen it, and cut its ties to the other states
                    # so the large correction to come does not leak into them.
                    P[:2, 2:] = 0.0
                    P[2:, :2] = 0.0
                    P[0, 0] += s.initial_tilt_std_rad**2
                    P[1, 1] += s.initial_tilt_std_rad**2
                    ph = P @ h.T
                    (s00, s01), (_, s11) = (h @ ph).tolist()
                    self._field.restart_settling()  # the dip seen so far came with the wrong tilt
                else:
                    r *= d2 / s.accel_gate
                a00, a11 = s00 + r, s11 + r
                det = a00 * a11 - s01 * s01
            else:
                gated = False
                self._accel_gated_s = 0.0
            sinv = np.array([[a11, -s01], [-s01, a00]]) / det
            k = ph @ sinv
            if gated:
                k[3:] = 0.0  # an implausible innovation teaches the slow states nothing
            if self._learn_scale:
                # Gravity sees a scale error only through rotation about a horizontal axis
                # (``scale_min_turn_rad``).
                hk = h[:, 6:]
                weak = hk[0] * hk[0] + hk[1] * hk[1] < s.scale_min_turn_rad**2
                k[6:][weak] = 0.0
            if dev > s.scale_learning_max_accel_dev:
                # The specific force departs from g: linear or centripetal acceleration, which
                # looks like a rate error; the scale factors learn only from clean gravity.
                k[6:] = 0.0
            if not s.accel_corrects_heading:
                # Gravity carries no heading information: a heading correction through the
                # correlations only amplifies model errors, so that gain row is zeroed.
                k[2] = 0.0
            dx += k @ np.array([yx, yy])
            ikh = self._eye - k @ h
            P = ikh @ P @ ikh.T + (k @ k.T) * r  # Joseph form: valid for the constrained gain

        # Rest: the mean gyro reading is the bias (``rest_lookback_s`` late); velocity is zero.
        g = self._acc_g
        rest_gyro = self._rest.bias_measurement(
            (g[0] * inv_n, g[1] * inv_n, g[2] * inv_n) if self._rest.at_rest else None
        )
        if rest_gyro is not None:
            gx, gy, gz = rest_gyro
            b = self._b
            y = np.array([gx - b[0], gy - b[1], gz - b[2]]) - dx[3:6]
            sm = P[3:6, 3:6] + self._rest_r
            k = np.linalg.solve(sm, P[3:6, :]).T  # N x 3
            dx += k @ y
            P -= k @ P[3:6, :]

        # Compass: heading only.
        if self._acc_nm:
            m = self._acc_m
            inv = 1.0 / self._acc_nm
            P = self._compass(m[0] * inv, m[1] * inv, m[2] * inv, t, P, dx)

        self._P = 0.5 * (P + P.T)
        self._apply(dx)
        self._q_last_correction = self._q
        self._position_step(t)
        self._acc_c = [0.0] * 9
        self._acc_d = [0.0] * 9
        self._acc_t = 0.0
        self._acc_n = 0
        self._acc_a = [0.0, 0.0, 0.0]
        self._acc_g = [0.0, 0.0, 0.0]
        self._acc_m = [0.0, 0.0, 0.0]
        self._acc_nm = 0
        self._acc_norm_dev = 0.0

    def _lowpass(self, x: float, y: float, z: float, t: float) -> tuple[float, float, float]:
        """Second-order Butterworth low-pass of the earth-frame specific force (direct form II
        transposed), cutoff sqrt(2) / (2 pi tau); coefficients follow the interval length."""
        if self._lp_t != t:
            fc = math.sqrt(2.0) / (2.0 * math.pi * self.settings.accel_tau_s)
            c = math.tan(math.pi * min(fc * t, 0.49))
            d = c * c + math.sqrt(2.0) * c + 1.0
            b0 = c * c / d
            a1 = 2.0 * (c * c - 1.0) / d
            a2 = (1.0 - math.sqrt(2.0) * c + c * c) / d
            self._lp_coef = (b0, 2.0 * b0, b0, a1, a2)
            self._lp_t = t
        b0, b1, b2, a1, a2 = self._lp_coef
        s1, s2 = self._lp_s1, self._lp_s2
        if s1 is None or s2 is None:
            # Start in steady state at the first value.
            self._lp_s1 = [(1.0 - b0) * x, (1.0 - b0) * y, (1.0 - b0) * z]
            self._lp_s2 = [(b2 - a2) * x, (b2 - a2) * y, (b2 - a2) * z]
            self._a_lpf = (x, y, z)
            return self._a_lpf
        out = []
        for i, v in enumerate((x, y, z)):
            o = b0 * v + s1[i]
            s1[i] = b1 * v - a1 * o + s2[i]
            s2[i] = b2 * v - a2 * o
            out.append(o)
        self._a_lpf = (out[0], out[1], out[2])
        return self._a_lpf

    def _lag_step(
        self, cmat: np.ndarray, dmat: np.ndarray, b: np.ndarray, k: np.ndarray
    ) -> np.ndarray:
        """Advance the low-pass on the drift integrals S by this interval (``cmat`` = int R dt,
        ``dmat`` = int R diag(w) dt, with the nominal bias ``b`` and scale errors ``k`` in force
        over it), with the gravity filter's coefficients, set by ``_lowpass`` for the interval;
        returns X = S - lowpass(S), 3 x 8 as S.

        The filter state is kept relative to the current S (S is re-based to 0 after every step,
        which unit DC gain makes exact), so nothing grows with the run's length.
        """
        inc = np.empty((3, 8))
        inc[:, 0:3] = cmat
        inc[:, 3:6] = dmat
        inc[:, 6] = cmat @ b
        inc[:, 7] = dmat @ k
        s1, s2 = self._lag_s1, self._lag_s2
        if s1 is None or s2 is None:
            # Start in steady state at the first interval, as the gravity filter does.
            self._lag_s1 = np.zeros((3, 8))
            self._lag_s2 = np.zeros((3, 8))
            return self._lag_s1.copy()
        b0, b1, b2, a1, a2 = self._lp_coef
        out = b0 * inc + s1
        self._lag_s1 = b1 * inc - a1 * out + s2 - (1.0 - b0) * inc
        self._lag_s2 = b2 * inc - a2 * out - (b2 - a2) * inc
        return inc - out

    def _compass(
        self, mx: float, my: float, mz: float, t: float, P: np.ndarray, dx: np.ndarray
    ) -> np.ndarray:
        """Heading update from the mean earth-frame field; returns the updated covariance."""
        s = self.settings
        norm = math.sqrt(mx * mx + my * my + mz * mz)
        horiz = math.hypot(mx, my)
        if norm <= 0.0 or horiz < 1e-9 * norm:
            return P
        dip = math.atan2(mz, horiz)
        wx, wy, wz = self._rates
        turning = wx * wx + wy * wy + wz * wz > s.mag_new_reference_min_rate_rads**2
        if not self._field.check(norm, dip, t, turning):
            self.counters["mag_rejected"] += 1
            return P
        # Innovation after the corrections so far (the heading part of them turns the field).
        heading = math.atan2(my, mx) + float(dx[2])
        y = Q.wrap_angle(s.declination_rad - heading)
        if not self._heading_initialised:
            dx[2] += y
            P[2, :] = 0.0
            P[:, 2] = 0.0
            P[2, 2] = s.initial_heading_std_rad**2
            self._heading_initialised = True
            return P
        sigma = s.mag_noise_rad * self._field.noise_factor(t)
        r = sigma * sigma
        pzz = float(P[2, 2])
        # A heading innovation far beyond what the covariance allows is a field that looks normal
        # but is not (a magnet whose field happens to have the right norm and dip). If such
        # innovations persist and agree with each other, the heading itself is off: re-anchor it.
        if y * y > s.mag_gate * (pzz + r):
            self.counters["mag_rejected"] += 1
            held = self._mag_gated_since
            if held is None or abs(Q.wrap_angle(y - held[1])) > s.mag_gate_agreement_rad:
                self._mag_gated_since = (0.0, y)
            else:
                self._mag_gated_since = (held[0] + t, held[1])
                if held[0] + t >= s.mag_gate_reset_s:
                    self._mag_gated_since = None
                    self._heading_initialised = False
            return P
        self._mag_gated_since = None
        k = P[:, 2] / (pzz + r)
        k[0] = 0.0
        k[1] = 0.0  # the compass never tilts the estimate
        if not s.mag_corrects_bias:
            k[3:] = 0.0
        dx += k * y
        # Joseph form, valid for the constrained gain: (I - k e3^T) P (I - k e3^T)^T + r k k^T.
        pk = P[:, 2].copy()
        P = P - np.outer(k, pk) - np.outer(pk, k) + np.outer(k, k) * (pzz + r)
        return P

    def _apply(self, dx: np.ndarray) -> None:
        """Fold the error estimate into the nominal state and reset it."""
        ex, ey, ez, bx, by, bz, kx, ky, kz = dx.tolist()
        k = self._k
        lim = self.settings.max_scale_error
        k[0] = min(max(k[0] + kx, -lim), lim)
        k[1] = min(max(k[1] + ky, -lim), lim)
        k[2] = min(max(k[2] + kz, -lim), lim)
        if ex or ey or ez:
            dq = Q.exp((ex, ey, ez))
            self._q = Q.normalize(Q.multiply(dq, self._q))
            # The filtered gravity lives in the earth frame of the estimate: rotate it along.
            if self._lp_s1 is not None and self._lp_s2 is not None:
                self._lp_s1 = list(Q.rotate(dq, self._lp_s1))
                self._lp_s2 = list(Q.rotate(dq, self._lp_s2))
                self._a_lpf = Q.rotate(dq, self._a_lpf)
            # So does the memory of the drift integrals (earth-frame rows).
            if self._lag_s1 is not None and self._lag_s2 is not None:
                rot = Q.to_matrix(dq)
                self._lag_s1 = rot @ self._lag_s1
                self._lag_s2 = rot @ self._lag_s2
            self._r = tuple(Q.to_matrix(self._q).ravel().tolist())
        b = self._b
        b[0] += bx
        b[1] += by
        b[2] += bz

    def _position_step(self, t: float) -> None:
        s = self.settings
        pp, pv, vv = self._pv_cov
        qa = s.accel_noise_mps2_per_sqrt_hz**2
        pp += 2 * t * pv + t * t * vv + qa * t**3 / 3.0
        pv += t * vv + qa * t * t / 2.0
        vv += qa * t
        if self._rest.at_rest:
            r = s.zupt_noise_mps**2
            sv = vv + r
            kp, kv = pv / sv, vv / sv
            v, p = self._v, self._p
            for i in (0, 1, 2):
                y = -v[i]
                p[i] += kp * y
                v[i] += kv * y
            pp -= kp * pv
            pv_new = pv - kp * vv
            vv -= kv * vv
            pv = pv_new
        self._pv_cov = [pp, pv, vv]

    # ------------------------------------------------------------------------ outputs

    @property
    def quaternion(self) -> np.ndarray:
        return np.array(self._q)

    @property
    def euler(self) -> np.ndarray:
        return np.array(Q.to_euler(self._q))

    @property
    def rates(self) -> np.ndarray:
        return np.array(self._rates)

    @property
    def gyro_bias(self) -> np.ndarray:
        """Estimated gyro bias, rad/s, body frame."""
        return np.array(self._b)

    @property
    def gyro_scale_error(self) -> np.ndarray:
        """Estimated gyro scale-factor errors per body axis (gyro = (1 + k) rate + bias)."""
        return np.array(self._k)

    @property
    def velocity(self) -> np.ndarray:
        return np.array(self._v)

    @property
    def position(self) -> np.ndarray:
        return np.array(self._p)

    @property
    def at_rest(self) -> bool:
        return self._rest.at_rest

    @property
    def mag_disturbed(self) -> bool:
        return self._field.disturbed

    @property
    def mag_heading(self) -> float:
        if self._last_mag is None:
            return math.nan
        h = magnetic_heading(self._last_mag, self._last_accel)
        return Q.wrap_angle(h + self.settings.declination_rad) if h == h else math.nan

    @property
    def attitude_covariance(self) -> np.ndarray:
        """Covariance of the attitude error (rad^2), as small rotations about N, E and D."""
        return self._P[:3, :3].copy()

    @property
    def bias_covariance(self) -> np.ndarray:
        return self._P[3:6, 3:6].copy()

    @property
    def velocity_covariance(self) -> np.ndarray:
        return np.eye(3) * self._pv_cov[2]

    @property
    def position_covariance(self) -> np.ndarray:
        return np.eye(3) * self._pv_cov[0]

    @property
    def flags(self) -> EstimatorFlags:
        f = EstimatorFlags.NONE
        if self._initialised:
            f |= EstimatorFlags.INITIALISED
        if self._heading_initialised and self._use_mag_seen:
            f |= EstimatorFlags.HEADING_FROM_MAG
        if self._rest.at_rest:
            f |= EstimatorFlags.AT_REST
        if self._field.disturbed:
            f |= EstimatorFlags.MAG_DISTURBED
        return f

    def estimate(self, time_s: float) -> Estimate:
        return Estimate(
            time_s=time_s,
            quaternion=self.quaternion,
            euler_rad=self.euler,
            rates_rads=self.rates,
            velocity_mps=self.velocity,
            position_m=self.position,
            mag_heading_rad=self.mag_heading,
            attitude_covariance=self.attitude_covariance,
            velocity_covariance=self.velocity_covariance,
            position_covariance=self.position_covariance,
            flags=self.flags,
        )
