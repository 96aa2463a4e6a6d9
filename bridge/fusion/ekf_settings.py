"""Parameters of the ``ekf`` estimator, with units and the one default set.

Kept apart from the filter so that its parts in other modules (``rest``, ``field_reference``)
take the settings without importing the filter, and so that code which only lists, documents or
overrides parameters (``create_estimator(**settings)``, the command line) does not import the
filter's numerics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class EkfSettings:
    """Parameters of the ``ekf`` estimator (all SI; angles in rad)."""

    gyro_noise_rads_per_sqrt_hz: float = 0.0008
    """Gyro white noise density driving the attitude covariance (includes unmodelled errors)."""
    gyro_noise_tilt_factor: float = 0.4
    """Factor on the gyro noise for the two tilt axes (the heading axis takes it as is)."""
    gyro_scale_noise: float = 0.003
    """Relative gyro error that grows with the rate (misalignment, what the scale-factor states do
    not catch), as noise."""
    gyro_scale_noise_heading_factor: float = 0.0
    """Share of that noise given to heading: the compass corrects heading slowly on purpose, as
    it is the less trustworthy reference during fast motion."""
    initial_scale_std: float = 0.0015
    """Uncertainty of each gyro axis' scale factor at start; 0 keeps the scale factors fixed at 1.
    The MPU-9250's tolerance is +/-3 %, yet a small prior is what works: the scale factors are
    learned from gravity over many turns (within 0.2 % in a minute of tumbling), and a wide prior
    lets a factory-calibrated IMU's scale wander on errors of other origin."""
    gyro_scale_walk_per_sqrt_s: float = 1e-6
    """Random walk of each gyro scale-factor error, fraction per sqrt(s): lets the scale-factor
    estimates follow slow change. 1e-6 is 0.006 % in an hour: the scale is all but constant."""
    scale_heading_coupling: float = 0.0
    """Share of the scale-factor uncertainty carried into heading uncertainty. 0: the compass is
    not trusted more for it (see ``gyro_scale_noise_heading_factor``); the learned scale factors
    still correct heading, through the rates."""
    scale_min_turn_rad: float = 0.2
    """Gravity corrects an axis' scale factor only while the low-pass memory holds at least this
    much rotation of that axis about a horizontal axis (rad: the gravity innovation per unit
    scale error). A scale error shows in tilt only through such rotation; a robot turning on the
    level gives none, and the innovation's other errors would be taken for scale."""
    scale_learning_max_accel_dev: float = 0.02
    """Gyro scale factors are corrected only while | |a| - g | / g stays below this."""
    max_scale_error: float = 0.03
    """Scale-factor estimates are clamped to +/- this fraction (the MPU-9250's tolerance)."""
    gyro_bias_walk_rads_per_sqrt_s: float = 2e-5
    """Gyro bias random walk, rad/s per sqrt(s): how fast the bias estimate may follow drift
    (temperature); 2e-5 is about 0.07 deg/s in an hour."""
    initial_bias_std_rads: float = 1.0 * _DEG
    """Uncertainty of the gyro bias at start (uncalibrated MEMS gyros: about 1 deg/s)."""
    initial_tilt_std_rad: float = 2.0 * _DEG
    """Uncertainty of roll and pitch from the first accelerometer sample, rad (the device may be
    moving as it starts); also what a tilt reset (``accel_reset_s``) adds to the tilt variance."""
    initial_heading_std_rad: float = 10.0 * _DEG
    """Uncertainty of a heading taken from the compass alone, rad: at start, at the first
    compass reading after a start without one, and when the heading is re-anchored
    (``mag_gate_reset_s``). The tilt compensation may use a tilt that is still settling."""
    correction_rate_hz: float = 25.0
    """How often the corrections run; prediction runs at every sample."""

    accel_tau_s: float = 2.5
    """Time constant of the earth-frame low-pass of the specific force used as gravity."""
    accel_noise_rad: float = 0.001
    """Noise of the filtered gravity direction as a measurement of tilt."""
    accel_norm_weight: float = 0.0
    """Noise inflation per relative departure of |a| from g: sigma *= 1 + w * | |a|/g - 1 |."""
    accel_lag_model: bool = True
    """Model the low-pass's memory in the gravity update: the filtered gravity shows the attitude
    error averaged over the last ``accel_tau_s`` or so, and that error differs from today's by the
    bias and scale-factor drift since. Without it, those states learn from a measurement that
    lags by seconds."""
    accel_corrects_heading: bool = False
    """Let the gravity update correct heading through the covariance correlations."""
    accel_reset_s: float = 2.0
    """Gravity innovations implausible for this long widen the tilt uncertainty instead."""
    accel_gate: float = 9.0
    """Mahalanobis distance squared above which the gravity innovation is down-weighted."""

    mag_noise_rad: float = 0.1
    """Noise of the compass heading innovation."""
    mag_norm_tolerance: float = 0.1
    """A field whose norm departs from the reference by more than this fraction is disturbed."""
    mag_dip_tolerance_rad: float = 10.0 * _DEG
    """A field whose dip angle departs from the reference by more than this is disturbed."""
    mag_reference_settle_s: float = 5.0
    """For this long after start, the field references follow the field with a 1 s time
    constant and nothing counts as disturbed (the start-up tilt may still be settling)."""
    mag_reference_tau_s: float = 30.0
    """Time constant with which the field references follow an undisturbed field."""
    mag_new_reference_s: float = 20.0
    """A disturbance that stays steady this long while the device turns is taken as the new
    normal field (a field that keeps its norm and dip while turning is not a magnet that moves
    with the device)."""
    mag_new_reference_min_rate_rads: float = 20.0 * _DEG
    """Only time spent turning faster than this counts towards a new reference."""
    mag_min_undisturbed_s: float = 0.5
    """After a disturbance, the field must look normal this long before it is used again."""
    mag_recovery_s: float = 10.0
    """After a disturbance, the compass noise is reduced for this long to pull heading back."""
    mag_recovery_factor: float = 0.3
    """Compass noise factor during recovery."""
    mag_corrects_bias: bool = False
    """Let heading innovations correct the gyro bias (its vertical part is observable only so)."""
    mag_gate: float = 16.0
    """Heading innovations beyond this Mahalanobis distance squared are rejected."""
    mag_gate_agreement_rad: float = 5.0 * _DEG
    """Rejected heading innovations (``mag_gate``) within this of the first one, rad, agree: a
    steady offset, not noise (see ``mag_gate_reset_s``)."""
    mag_gate_reset_s: float = 10.0
    """Rejected heading innovations that agree within ``mag_gate_agreement_rad`` for this long
    mean the heading is off, not the field: the heading is re-anchored to the compass."""
    declination_rad: float = 0.0
    """Magnetic declination, east positive: yaw is from true north."""

    rest_gyro_threshold_rads: float = 2.0 * _DEG
    """Rest needs the norm of the low-passed gyro reading below this, rad/s (VQF's restThGyr).
    The reading includes the bias: a gyro biased by more than this is never at rest."""
    rest_accel_threshold_mps2: float = 0.5
    """Rest needs both the accelerometer's departure from its low-pass and the linear
    acceleration (specific force in NED plus gravity) below this norm, m/s^2 (VQF's
    restThAcc)."""
    rest_min_s: float = 1.5
    """Still this long, s, before it counts as rest; a device still since start rests at once
    (VQF's restMinT)."""
    rest_filter_tau_s: float = 0.5
    """Time constant of the first-order low-passes of gyro and accelerometer in rest detection,
    s (VQF's restFilterTau, there for a second-order Butterworth)."""
    rest_bias_noise_rads: float = 0.02 * _DEG
    """Noise of the mean gyro reading at rest as a measurement of the bias."""
    rest_lookback_s: float = 0.5
    """The mean gyro of an interval at rest teaches the bias only once the rest has lasted this
    much longer: the first moments of a slow, smooth start of motion stay below any threshold on
    the rate, and would otherwise be learned as bias."""

    accel_noise_mps2_per_sqrt_hz: float = 0.05
    """Drives the velocity/position covariance (accelerometer and tilt errors)."""
    zupt_noise_mps: float = 0.005
    """Noise of the zero-velocity measurement at rest."""


DEFAULT_EKF_SETTINGS = EkfSettings()
"""The one parameter set, used everywhere (tuned once on the BROAD trials, for all of them)."""
