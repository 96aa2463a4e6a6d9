"""The 2015 report's fusion as an estimator: Kalman roll/pitch, complementary yaw, truncated
double integration for position.

Per sample (report sections 3.2 and 4.2, in the body frame FRD):

1. Roll and pitch from the accelerometer (``tilt``, report eq. 3.1b/3.2) and the Euler angle
   rates from the gyro, ``roll_dot = p + (q sin(roll) + r cos(roll)) tan(pitch)``,
   ``pitch_dot = q cos(roll) - r sin(roll)`` (with the current estimates), feed one
   (angle, rate, bias) Kalman filter per axis (``scalar_kalman``, eq. 3.6-3.16).
2. Yaw by the simplified complementary filter (fig. 3.2): a first-order low-pass with time
   constant ``tau = 1 / (2 pi cutoff_hz)`` on ``heading + tau * yaw_rate``. Discretely,
   ``yaw_pred = yaw + yaw_dot dt`` then ``yaw = yaw_pred + (1 - alpha) wrap(heading - yaw_pred)``
   with ``alpha = tau / (tau + dt)``, so the gyro sets the short term and the tilt-compensated
   magnetic heading (eq. 3.3-3.5) the long term. ``yaw_dot = (q sin(roll) + r cos(roll)) /
   cos(pitch)`` from the bias-corrected rates.
3. Position: ``a = R(q) f + (0, 0, g)`` in NED, truncated per axis below ``truncation``, integrated
   to velocity (truncated the same way, see ``Report2015Settings.truncation``) and position.

Start-up and gaps: the first sample initialises roll/pitch from the accelerometer and the first
magnetometer reading initialises yaw directly (no slow convergence from 0). Samples without a
fresh magnetometer reading (``mag is None``; the AK8963 runs at 100 Hz against 200 Hz samples)
reuse the last heading; before any heading, yaw integrates the gyro alone.

Bad input is never a crash: a sample with a non-finite gyro or accelerometer value is rejected
(state unchanged), a non-finite or degenerate magnetometer reading is not used, and a dt that is
not a positive finite number is replaced by ``1 / rate_hz``; each case is counted in ``counters``.

State: a dozen scalars and the two per-axis filters, which own theirs (``AxisKalman``).
``get_state`` gathers them into one ``Report2015State`` snapshot and ``set_state`` puts them
back; the per-sample code keeps plain attributes, as the report's method is written.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

import numpy as np

from bridge.fusion.base import assemble_estimate, floats3, nominal_dt_s, with_overrides
from bridge.fusion.per_sample import all_finite, flag_table
from bridge.fusion.scalar_kalman import AxisKalman, AxisKalmanState
from bridge.fusion.tilt import magnetic_heading
from bridge.quaternion import from_euler, wrap_angle
from bridge.records import STANDARD_GRAVITY_MPS2, Estimate, EstimatorFlags
from bridge.settings_meta import setting

Vector = Sequence[float] | np.ndarray

_PITCH_LIMIT_RAD = math.radians(89.0)
"""|pitch| is clamped to this in tan(pitch) and 1/cos(pitch) of the Euler-rate equations, which
are singular at +/-90 deg (tan(89 deg) = 57)."""

_HALF_PI = 0.5 * math.pi

YAW_REFERENCES = ("north", "initial")


def _clamp_pitch(pitch: float) -> float:
    if -_PITCH_LIMIT_RAD < pitch < _PITCH_LIMIT_RAD:
        return pitch
    return math.copysign(_PITCH_LIMIT_RAD, pitch)


_FLAGS = flag_table(
    EstimatorFlags.INITIALISED, EstimatorFlags.HEADING_FROM_MAG, EstimatorFlags.YAW_RELATIVE
)


@dataclass(frozen=True)
class Report2015Settings:
    """Tuning of the report's fusion. Units in the field docstrings.

    Kalman defaults. The accelerometer angle variance ``r_angle`` is far above the sensor's own
    noise (~0.1 deg rms at 41 Hz bandwidth) because a moving vehicle's linear accelerations
    disturb that angle by degrees; with ``q_angle`` it sets an accelerometer correction time
    constant of roughly half a second at 200 Hz. The gyro rate is trusted closely while the large
    ``q_rate`` lets the rate state follow any motion. ``q_bias`` is small (a bias random walk of
    ~0.02 deg/s per 100 s): larger values let the bias state soak up every sustained
    accelerometer disturbance (with 1e-7 the mean inclination RMSE over the 14 BROAD development
    trials rises from 10.5 to 12.1 deg), while a bias of a few deg/s is still learnt within a
    few seconds of standing still, from the initial uncertainty ``kalman_initial_bias_std_rads``.

    Expect the report's method to do well on slow motion (about 1 deg inclination RMSE on the
    BROAD slow-rotation trials) and poorly on fast or translating motion and near +/-90 deg
    pitch, where per-axis Euler-angle filters and accelerometer tilt break down.
    """

    cutoff_hz: float = setting(0.1, param="R15_CF", unit="Hz", minimum=0.001, maximum=50.0)
    """The report's ``cf``: cutoff of the complementary yaw low-pass, Hz (tau = 1/(2 pi cf)).

    0.1 Hz (tau = 1.6 s): a raw heading noise of a degree or two at 100 Hz is averaged down to
    under a tenth of a degree (noise bandwidth pi/2 * 0.1 Hz against 50 Hz), a magnetic
    disturbance lasting T seconds (a motor starting, passing a steel leg) moves yaw by only about
    T / tau of its size, and a residual gyro z bias b costs a steady yaw error of only tau * b
    (0.08 deg for 0.05 deg/s). On the BROAD development trials 0.05-0.1 Hz gave the lowest
    total error; 0.5 Hz was clearly worse."""
    truncation: float = setting(
        0.1,
        param="R15_TS",
        unit="m/s/s",
        minimum=0.0,
        maximum=10.0,
        label="Truncation threshold, ts",
    )
    """The report's ``ts``: per NED axis, an acceleration below this in m/s^2 is set to zero, and
    a velocity below the same number in m/s is set to zero on an axis whose acceleration was
    truncated in that sample.

    The report zeroed small velocities unconditionally. Taken literally that also zeroes the
    velocity gained in one sample, ``a dt``, whenever it is below ``ts`` -- at 200 Hz and
    ts = 0.1 any push below 20 m/s^2 -- so the position could never move. Applying the velocity
    threshold only while that axis is not accelerating keeps what the report wanted (a still or
    coasting device does not creep) and lets real pushes integrate."""
    mu: float = setting(0.01, param="R15_MU", minimum=0.0, maximum=1.0)
    """The report's mu (eq. 3.2), dimensionless: f_x^2 share in the roll denominator."""
    kalman_q_angle: float = setting(
        1e-4, param="R15_Q_ANGLE", unit="rad^2/s", minimum=0.0, maximum=1.0
    )
    """Angle process noise intensity, rad^2/s (Q[0,0] = q_angle * dt)."""
    kalman_q_rate: float = setting(
        10.0, param="R15_Q_RATE", unit="rad^2/s^3", minimum=0.0, maximum=1000.0
    )
    """Angle-rate process noise intensity, (rad/s)^2/s: large, the rate follows the gyro."""
    kalman_q_bias: float = setting(
        1e-9, param="R15_Q_BIAS", unit="rad^2/s^3", minimum=0.0, maximum=1.0
    )
    """Rate-bias random-walk intensity, (rad/s)^2/s."""
    kalman_r_angle: float = setting(
        1e-2, param="R15_R_ANGLE", unit="rad^2", minimum=1e-8, maximum=10.0
    )
    """Accelerometer angle measurement variance, rad^2 (1e-2: 5.7 deg rms)."""
    kalman_r_rate: float = setting(
        2.5e-5, param="R15_R_RATE", unit="rad^2/s^2", minimum=1e-10, maximum=10.0
    )
    """Gyro angle-rate measurement variance, (rad/s)^2 (2.5e-5: 0.29 deg/s rms)."""
    kalman_initial_bias_std_rads: float = setting(
        0.1, param="R15_BIAS_STD0", unit="rad/s", minimum=0.0, maximum=10.0
    )
    """Initial bias uncertainty, rad/s (0.1 rad/s = 5.7 deg/s, the MPU-9250's zero-rate spec)."""
    declination_rad: float = setting(
        0.0, param="COMPASS_DEC", unit="rad", minimum=-math.pi, maximum=math.pi, group="Compass"
    )
    """Magnetic declination, rad, east positive: added to the magnetic heading for true north."""
    yaw_reference: Literal["north", "initial"] = setting(
        "north", param="R15_YAW_REF", values={0: "north", 1: "initial"}, label="Yaw reference"
    )
    """"north": yaw (and the NED position frame) w.r.t. true north (magnetic + declination).
    "initial": the report's behaviour, yaw relative to the heading at start or reset."""

    def __post_init__(self) -> None:
        positive = ("cutoff_hz", "kalman_r_angle", "kalman_r_rate")
        non_negative = (
            "truncation",
            "mu",
            "kalman_q_angle",
            "kalman_q_rate",
            "kalman_q_bias",
            "kalman_initial_bias_std_rads",
        )
        for name in positive + non_negative:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{name} must be a number, got {value!r}")
            ok = value > 0.0 if name in positive else value >= 0.0
            if not (ok and math.isfinite(value)):
                bound = "> 0" if name in positive else ">= 0"
                raise ValueError(f"{name} must be finite and {bound}, got {value!r}")
        if not (
            isinstance(self.declination_rad, (int, float)) and math.isfinite(self.declination_rad)
        ):
            raise ValueError(
                f"declination_rad must be a finite number, got {self.declination_rad!r}"
            )
        if self.yaw_reference not in YAW_REFERENCES:
            raise ValueError(
                f"yaw_reference must be one of {YAW_REFERENCES}, got {self.yaw_reference!r}"
            )

    @property
    def tau_s(self) -> float:
        """Complementary filter time constant, s."""
        return 1.0 / (2.0 * math.pi * self.cutoff_hz)


DEFAULT_REPORT2015_SETTINGS = Report2015Settings()


@dataclass(slots=True)
class Report2015State:
    """A snapshot of everything the report's fusion outputs depend on (``get_state``)."""

    roll_filter: AxisKalmanState
    """The roll Kalman filter (angle, Euler roll rate, its bias)."""
    pitch_filter: AxisKalmanState
    """The pitch Kalman filter."""
    counters: dict[str, int]
    """Bad input since construction (``reset`` keeps them)."""
    initialised: bool
    """A sample has set the attitude since start or reset."""
    roll_rad: float
    """Kalman roll, wrapped to (-pi, pi]."""
    pitch_rad: float
    """Kalman pitch (may pass +/-90 deg; the outputs map it back)."""
    yaw_rad: float
    """Complementary-filter yaw: w.r.t. true north once a heading arrived, else gyro-only from
    the start."""
    yaw_from_mag: bool
    """A magnetometer heading has anchored yaw."""
    initial_heading_rad: float
    """Heading at start (or at the first heading after a gyro-only start), for "initial"."""
    heading_rad: float
    """Latest tilt-compensated heading w.r.t. true north (NaN: none yet)."""
    rates_rads: tuple[float, float, float]
    """Body rates of the last sample with the Kalman biases removed."""
    velocity_mps: list[float]
    """NED velocity."""
    position_m: list[float]
    """NED position since start or reset."""


class Report2015Estimator:
    """The report's fusion behind ``bridge.fusion.interface.Estimator``.

    ``rates`` are the gyro rates with the two Kalman biases removed. The Kalman filters estimate
    the biases of the Euler roll and pitch rates; assuming no yaw-rate bias, they map back to a
    body-rate bias ``(b_roll, b_pitch cos(roll), -b_pitch sin(roll))`` (the inverse Euler-rate
    relation with yaw_dot bias 0), which is what is subtracted. Level, that is simply p and q.

    ``estimate().attitude_covariance`` is the 3x3 diagonal of the Kalman angle variances of
    (roll, pitch, yaw) in rad^2 with NaN for yaw: the complementary filter has no variance.
    Velocity and position have no covariance (None).
    """

    name = "report2015"

    def __init__(
        self,
        rate_hz: float = 200.0,
        settings: Report2015Settings = DEFAULT_REPORT2015_SETTINGS,
        **overrides: object,
    ) -> None:
        """``rate_hz``: nominal sample rate, used only when an update's dt is unusable.

        ``overrides`` replace fields of ``settings`` by name (ValueError for unknown names).
        """
        self._nominal_dt = nominal_dt_s(rate_hz)
        settings = with_overrides(settings, overrides, self.name)
        self.settings = settings
        self.rate_hz = float(rate_hz)
        self._tau = settings.tau_s
        self._mu = settings.mu
        self._ts = settings.truncation
        self._declination = settings.declination_rad
        self._relative_yaw = settings.yaw_reference == "initial"
        self._counters = {"rejected_samples": 0, "rejected_mag": 0, "bad_dt": 0}
        kalman = (
            settings.kalman_q_angle,
            settings.kalman_q_rate,
            settings.kalman_q_bias,
            settings.kalman_r_angle,
            settings.kalman_r_rate,
            settings.kalman_initial_bias_std_rads**2,
        )
        self._roll_kf = AxisKalman(*kalman, wrap=True)
        self._pitch_kf = AxisKalman(*kalman, wrap=False)
        self.reset()

    def reset(self) -> None:
        """Forget attitude, covariances, heading, position and the initial heading.

        The next sample initialises everything as at start. ``counters`` are kept: they count
        bad input over the estimator's lifetime.
        """
        self._initialised = False
        self._roll_kf.initialise(0.0, 0.0)
        self._pitch_kf.initialise(0.0, 0.0)
        self._roll = 0.0
        self._pitch = 0.0
        self._yaw = 0.0  # w.r.t. true north once a heading arrived, else gyro-only from start
        self._yaw_from_mag = False
        self._initial_heading = 0.0
        self._heading = math.nan
        self._rates = (0.0, 0.0, 0.0)
        self._vel = [0.0, 0.0, 0.0]
        self._pos = [0.0, 0.0, 0.0]

    def update(self, gyro: Vector, accel: Vector, mag: Vector | None, dt: float) -> None:
        """Advance by one sample: gyro rad/s, accel m/s^2 specific force, mag any unit or None
        (all body FRD), dt in s since the previous sample."""
        gx, gy, gz = floats3(gyro, "gyro")
        ax, ay, az = floats3(accel, "accel")
        if not math.isfinite(gx + gy + gz + ax + ay + az):
            self._counters["rejected_samples"] += 1
            return
        if not (dt > 0.0 and dt < math.inf):  # also rejects NaN
            self._counters["bad_dt"] += 1
            dt = self._nominal_dt

        if mag is not None:
            heading = magnetic_heading(floats3(mag, "mag"), (ax, ay, az))
            if heading == heading:  # not NaN
                self._heading = wrap_angle(heading + self._declination)
            else:
                self._counters["rejected_mag"] += 1

        # Accelerometer tilt, report eq. 3.1b/3.2 (inlined tilt.tilt_from_accel for speed).
        s = 1.0 if az <= 0.0 else -1.0
        roll_acc = math.atan2(-ay, s * math.sqrt(az * az + self._mu * ax * ax))
        pitch_acc = math.atan2(ax, math.sqrt(ay * ay + az * az))
        if not self._initialised:
            self._start(gx, gy, gz, roll_acc, pitch_acc)
            return

        # Roll and pitch: Euler rates from the current estimates, then one Kalman step per axis.
        roll, pitch = self._roll, self._pitch
        sr, cr = math.sin(roll), math.cos(roll)
        pc = _clamp_pitch(pitch)
        roll_kf, pitch_kf = self._roll_kf, self._pitch_kf
        roll = roll_kf.step(roll_acc, gx + (gy * sr + gz * cr) * math.tan(pc), dt)
        pitch = pitch_kf.step(pitch_acc, gy * cr - gz * sr, dt)
        self._roll, self._pitch = roll, pitch
        sr, cr = math.sin(roll), math.cos(roll)

        # Bias-corrected body rates (see the class docstring for the mapping).
        b_pitch = pitch_kf.bias
        q = gy - b_pitch * cr
        r = gz + b_pitch * sr
        self._rates = (gx - roll_kf.bias, q, r)

        # Yaw: simplified complementary filter (report fig. 3.2).
        yaw = self._yaw + (q * sr + r * cr) / math.cos(_clamp_pitch(pitch)) * dt
        heading = self._heading
        if heading == heading:  # a heading exists (this sample's or the last one)
            if self._yaw_from_mag:
                # yaw_pred + (1 - alpha) wrap(heading - yaw_pred), 1 - alpha = dt / (tau + dt)
                yaw += dt / (self._tau + dt) * wrap_angle(heading - yaw)
            else:
                # First heading after a gyro-only start: jump to it, and keep the relative yaw
                # continuous by referring it to the heading the device had at start.
                self._initial_heading = wrap_angle(heading - yaw)
                yaw = heading
                self._yaw_from_mag = True
        yaw = wrap_angle(yaw)
        self._yaw = yaw

        # Position: NED acceleration from the output attitude, truncated double integration.
        if self._relative_yaw:
            yaw = wrap_angle(yaw - self._initial_heading)
        sp, cp = math.sin(pitch), math.cos(pitch)
        sy, cy = math.sin(yaw), math.cos(yaw)
        an = (
            cy * cp * ax + (cy * sp * sr - sy * cr) * ay + (cy * sp * cr + sy * sr) * az,
            sy * cp * ax + (sy * sp * sr + cy * cr) * ay + (sy * sp * cr - cy * sr) * az,
            -sp * ax + cp * sr * ay + cp * cr * az + STANDARD_GRAVITY_MPS2,
        )
        ts = self._ts
        vel, pos = self._vel, self._pos
        for i in (0, 1, 2):
            a = an[i]
            v = vel[i]
            if -ts < a < ts:
                if -ts < v < ts:
                    v = 0.0
            else:
                v += a * dt
            vel[i] = v
            pos[i] += v * dt

    def _start(self, gx: float, gy: float, gz: float, roll: float, pitch: float) -> None:
        """First sample after construction or reset: take the attitude from this sample."""
        sr, cr = math.sin(roll), math.cos(roll)
        self._roll_kf.initialise(roll, gx + (gy * sr + gz * cr) * math.tan(_clamp_pitch(pitch)))
        self._pitch_kf.initialise(pitch, gy * cr - gz * sr)
        self._roll, self._pitch = wrap_angle(roll), pitch
        self._rates = (gx, gy, gz)
        heading = self._heading
        self._yaw_from_mag = heading == heading
        self._yaw = self._initial_heading = heading if self._yaw_from_mag else 0.0
        self._initialised = True

    # ----------------------------------------------------------------------------- outputs

    def _output_euler(self) -> tuple[float, float, float]:
        """Output (roll, pitch, yaw): yaw made relative for "initial", and the rare Kalman pitch
        beyond +/-90 deg mapped to the equivalent ZYX triple with |pitch| <= 90 deg."""
        roll, pitch, yaw = self._roll, self._pitch, self._yaw
        if self._relative_yaw:
            yaw -= self._initial_heading
        if not -_HALF_PI <= pitch <= _HALF_PI:
            pitch = math.copysign(math.pi, pitch) - pitch
            roll += math.pi
            yaw += math.pi
        return wrap_angle(roll), pitch, wrap_angle(yaw)

    @property
    def quaternion(self) -> np.ndarray:
        """(w, x, y, z), body FRD -> NED, from the output roll, pitch and yaw."""
        return np.array(from_euler(*self._output_euler()))

    @property
    def euler(self) -> np.ndarray:
        """(roll, pitch, yaw) in rad, roll and yaw in (-pi, pi], pitch in [-pi/2, pi/2]; yaw
        relative to the start heading with yaw_reference "initial"."""
        return np.array(self._output_euler())

    @property
    def rates(self) -> np.ndarray:
        """Body rates in rad/s, gyro minus the Kalman biases mapped to the body axes."""
        return np.array(self._rates)

    @property
    def velocity(self) -> np.ndarray:
        """NED velocity in m/s (in the output yaw frame)."""
        return np.array(self._vel)

    @property
    def position(self) -> np.ndarray:
        """NED position in m since start or reset (in the output yaw frame)."""
        return np.array(self._pos)

    @property
    def mag_heading(self) -> float:
        """Latest tilt-compensated heading w.r.t. true north (magnetic + declination), rad, in
        (-pi, pi]; NaN before the first usable magnetometer reading. Not made relative by
        yaw_reference "initial"."""
        return self._heading

    @property
    def gyro_bias(self) -> np.ndarray:
        """Kalman bias estimates of the (roll_dot, pitch_dot) Euler rates, rad/s."""
        return np.array([self._roll_kf.bias, self._pitch_kf.bias])

    @property
    def counters(self) -> Mapping[str, int]:
        """Bad input seen since construction: ``rejected_samples`` (non-finite gyro/accel,
        sample ignored), ``rejected_mag`` (magnetometer reading non-finite, zero or parallel to
        gravity, not used), ``bad_dt`` (dt not > 0 and finite, 1/rate_hz used instead); a
        read-only copy."""
        return MappingProxyType(dict(self._counters))

    @property
    def outputs_finite(self) -> bool:  # the quaternion of finite Euler angles is finite
        return all_finite(*self._output_euler(), *self._rates, *self._vel, *self._pos)

    @property
    def flags(self) -> EstimatorFlags:
        """INITIALISED (a sample was processed), HEADING_FROM_MAG (yaw is anchored to a
        magnetometer heading, not gyro-only), YAW_RELATIVE (yaw_reference "initial")."""
        return _FLAGS[self._initialised + 2 * self._yaw_from_mag + 4 * self._relative_yaw]

    def estimate(self, time_s: float) -> Estimate:
        """Snapshot stamped ``time_s``, with ``flags``."""
        cov = np.diag([self._roll_kf.angle_variance, self._pitch_kf.angle_variance, math.nan])
        return assemble_estimate(self, time_s, attitude_covariance=cov)

    # ----------------------------------------------------------------------------- state

    def get_state(self) -> Report2015State:
        """Everything the outputs depend on, copied: independent of the live estimator."""
        return Report2015State(
            roll_filter=self._roll_kf.get_state(),
            pitch_filter=self._pitch_kf.get_state(),
            counters=dict(self._counters),
            initialised=self._initialised,
            roll_rad=self._roll,
            pitch_rad=self._pitch,
            yaw_rad=self._yaw,
            yaw_from_mag=self._yaw_from_mag,
            initial_heading_rad=self._initial_heading,
            heading_rad=self._heading,
            rates_rads=self._rates,
            velocity_mps=list(self._vel),
            position_m=list(self._pos),
        )

    def set_state(self, state: Report2015State) -> None:
        """Continue from a ``get_state`` snapshot (copied in, so it can be restored again)."""
        if not isinstance(state, Report2015State):
            raise TypeError(
                f"report2015 state must be a Report2015State, got {type(state).__name__}"
            )
        self._roll_kf.set_state(state.roll_filter)
        self._pitch_kf.set_state(state.pitch_filter)
        self._counters = dict(state.counters)
        self._initialised = state.initialised
        self._roll = state.roll_rad
        self._pitch = state.pitch_rad
        self._yaw = state.yaw_rad
        self._yaw_from_mag = state.yaw_from_mag
        self._initial_heading = state.initial_heading_rad
        self._heading = state.heading_rad
        self._rates = state.rates_rads
        self._vel = list(state.velocity_mps)
        self._pos = list(state.position_m)
