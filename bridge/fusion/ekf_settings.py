"""Parameters of the ``ekf`` estimator, with units and the one default set.

Kept apart from the filter so that its parts in other modules (``rest``, ``field_reference``)
take the settings without importing the filter, and so that code which only lists, documents or
overrides parameters (``create_estimator(**settings)``, the command line) does not import the
filter's numerics.

Each field carries its MAVLink parameter name (``EKF_*``; the declination is ArduPilot's
``COMPASS_DEC``), unit and valid range (``bridge.settings_meta.setting``): the config file checks
values against them and ``bridge.parameters`` serves them; the ranges are what the filter copes
with, wider than what makes sense.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from bridge.settings_meta import setting

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class EkfSettings:
    """Parameters of the ``ekf`` estimator (all SI; angles in rad)."""

    gyro_noise_rads_per_sqrt_hz: float = setting(
        0.0008, param="EKF_GYR_NOISE", unit="rad/s/sqrt(Hz)", minimum=1e-06, maximum=0.1
    )
    """Gyro white noise density driving the attitude covariance (includes unmodelled errors)."""
    gyro_noise_tilt_factor: float = setting(0.4, param="EKF_GYR_TILT_F", minimum=0.0, maximum=10.0)
    """Factor on the gyro noise for the two tilt axes (the heading axis takes it as is)."""
    gyro_scale_noise: float = setting(
        0.003,
        param="EKF_GSCL_NOISE",
        minimum=0.0,
        maximum=0.1,
        label="Gyro rate-proportional error as noise",
    )
    """Relative gyro error that grows with the rate (misalignment, what the scale-factor states do
    not catch), as noise."""
    gyro_scale_noise_heading_factor: float = setting(
        0.0,
        param="EKF_GSCL_HDG_F",
        minimum=0.0,
        maximum=10.0,
        label="Share of the rate-proportional noise given to heading",
    )
    """Share of that noise given to heading: the compass corrects heading slowly on purpose, as
    it is the less trustworthy reference during fast motion."""
    initial_scale_std: float = setting(
        0.0015,
        param="EKF_GSCL_STD0",
        minimum=0.0,
        maximum=0.1,
        label="Gyro scale-factor uncertainty at start",
    )
    """Uncertainty of each gyro axis' scale factor at start; 0 keeps the scale factors fixed at 1.
    The MPU-9250's tolerance is +/-3 %, yet a small prior is what works: the scale factors are
    learned from gravity over many turns (within 0.2 % in a minute of tumbling), and a wide prior
    lets a factory-calibrated IMU's scale wander on errors of other origin."""
    gyro_scale_walk_per_sqrt_s: float = setting(
        1e-6,
        param="EKF_GSCL_WALK",
        unit="1/sqrt(s)",
        minimum=0.0,
        maximum=0.01,
        label="Gyro scale-factor random walk",
    )
    """Random walk of each gyro scale-factor error, fraction per sqrt(s): lets the scale-factor
    estimates follow slow change. 1e-6 is 0.006 % in an hour: the scale is all but constant."""
    scale_heading_coupling: float = setting(
        0.0,
        param="EKF_GSCL_HDG_C",
        minimum=0.0,
        maximum=1.0,
        label="Scale-factor uncertainty carried into heading",
    )
    """Share of the scale-factor uncertainty carried into heading uncertainty. 0: the compass is
    not trusted more for it (see ``gyro_scale_noise_heading_factor``); the learned scale factors
    still correct heading, through the rates."""
    scale_min_turn_rad: float = setting(
        0.2,
        param="EKF_GSCL_TURN",
        unit="rad",
        minimum=0.0,
        maximum=10.0,
        label="Rotation needed before gravity corrects a scale factor",
    )
    """Gravity corrects an axis' scale factor only while the low-pass memory holds at least this
    much rotation of that axis about a horizontal axis (rad: the gravity innovation per unit
    scale error). A scale error shows in tilt only through such rotation; a robot turning on the
    level gives none, and the innovation's other errors would be taken for scale."""
    scale_learning_max_accel_dev: float = setting(
        0.02, param="EKF_GSCL_ACC_DV", minimum=0.0, maximum=1.0
    )
    """Gyro scale factors are corrected only while | |a| - g | / g stays below this."""
    max_scale_error: float = setting(0.03, param="EKF_GSCL_MAX", minimum=0.0, maximum=0.5)
    """Scale-factor estimates are clamped to +/- this fraction (the MPU-9250's tolerance)."""
    gyro_bias_walk_rads_per_sqrt_s: float = setting(
        2e-5,
        param="EKF_GBIAS_WALK",
        unit="rad/s/sqrt(s)",
        minimum=0.0,
        maximum=0.01,
        label="Gyro bias random walk",
    )
    """Gyro bias random walk, rad/s per sqrt(s): how fast the bias estimate may follow drift
    (temperature); 2e-5 is about 0.07 deg/s in an hour."""
    initial_bias_std_rads: float = setting(
        1.0 * _DEG, param="EKF_GBIAS_STD0", unit="rad/s", minimum=0.0, maximum=1.0
    )
    """Uncertainty of the gyro bias at start (uncalibrated MEMS gyros: about 1 deg/s)."""
    initial_tilt_std_rad: float = setting(
        2.0 * _DEG,
        param="EKF_TILT_STD0",
        unit="rad",
        minimum=0.0001,
        maximum=1.6,
        label="Roll and pitch uncertainty at start",
    )
    """Uncertainty of roll and pitch from the first accelerometer sample, rad (the device may be
    moving as it starts); also what a tilt reset (``accel_reset_s``) adds to the tilt variance."""
    initial_heading_std_rad: float = setting(
        10.0 * _DEG,
        param="EKF_HDG_STD0",
        unit="rad",
        minimum=0.0001,
        maximum=math.pi,
        label="Uncertainty of a heading from the compass alone",
    )
    """Uncertainty of a heading taken from the compass alone, rad: at start, at the first
    compass reading after a start without one, and when the heading is re-anchored
    (``mag_gate_reset_s``). The tilt compensation may use a tilt that is still settling."""
    correction_rate_hz: float = setting(
        25.0, param="EKF_CORR_HZ", unit="Hz", minimum=0.1, maximum=1000.0
    )
    """How often the corrections run; prediction runs at every sample."""

    accel_tau_s: float = setting(2.5, param="EKF_ACC_TAU", unit="s", minimum=0.01, maximum=100.0)
    """Time constant of the earth-frame low-pass of the specific force used as gravity."""
    accel_noise_rad: float = setting(
        0.001, param="EKF_ACC_NOISE", unit="rad", minimum=1e-06, maximum=1.0
    )
    """Noise of the filtered gravity direction as a measurement of tilt."""
    accel_norm_weight: float = setting(0.0, param="EKF_ACC_NORM_W", minimum=0.0, maximum=1000.0)
    """Noise inflation per relative departure of |a| from g: sigma *= 1 + w * | |a|/g - 1 |."""
    accel_lag_model: bool = setting(
        True, param="EKF_ACC_LAG", label="Model the gravity low-pass's memory"
    )
    """Model the low-pass's memory in the gravity update: the filtered gravity shows the attitude
    error averaged over the last ``accel_tau_s`` or so, and that error differs from today's by the
    bias and scale-factor drift since. Without it, those states learn from a measurement that
    lags by seconds."""
    accel_corrects_heading: bool = setting(False, param="EKF_ACC_HDG")
    """Let the gravity update correct heading through the covariance correlations."""
    accel_reset_s: float = setting(2.0, param="EKF_ACC_RESET", unit="s", minimum=0.0, maximum=600.0)
    """Gravity innovations implausible for this long widen the tilt uncertainty instead."""
    accel_gate: float = setting(9.0, param="EKF_ACC_GATE", minimum=0.1, maximum=1000.0)
    """Mahalanobis distance squared above which the gravity innovation is down-weighted."""

    mag_noise_rad: float = setting(
        0.1, param="EKF_MAG_NOISE", unit="rad", minimum=0.0001, maximum=math.pi
    )
    """Noise of the compass heading innovation."""
    mag_norm_tolerance: float = setting(0.1, param="EKF_MAG_NORM_TOL", minimum=0.0, maximum=10.0)
    """A field whose norm departs from the reference by more than this fraction is disturbed."""
    mag_dip_tolerance_rad: float = setting(
        10.0 * _DEG, param="EKF_MAG_DIP_TOL", unit="rad", minimum=0.0, maximum=0.5 * math.pi
    )
    """A field whose dip angle departs from the reference by more than this is disturbed."""
    mag_reference_settle_s: float = setting(
        5.0,
        param="EKF_MAG_SETTLE",
        unit="s",
        minimum=0.0,
        maximum=600.0,
        label="Time the field references settle after start",
    )
    """For this long after start, the field references follow the field with a 1 s time
    constant and nothing counts as disturbed (the start-up tilt may still be settling)."""
    mag_reference_tau_s: float = setting(
        30.0, param="EKF_MAG_REF_TAU", unit="s", minimum=0.1, maximum=3600.0
    )
    """Time constant with which the field references follow an undisturbed field."""
    mag_new_reference_s: float = setting(
        20.0,
        param="EKF_MAG_NEWREF",
        unit="s",
        minimum=0.0,
        maximum=3600.0,
        label="Steady disturbance taken as the new normal field after",
    )
    """A disturbance that stays steady this long while the device turns is taken as the new
    normal field (a field that keeps its norm and dip while turning is not a magnet that moves
    with the device)."""
    mag_new_reference_min_rate_rads: float = setting(
        20.0 * _DEG, param="EKF_MAG_NEWR_RT", unit="rad/s", minimum=0.0, maximum=40.0
    )
    """Only time spent turning faster than this counts towards a new reference."""
    mag_min_undisturbed_s: float = setting(
        0.5, param="EKF_MAG_UNDIST", unit="s", minimum=0.0, maximum=600.0
    )
    """After a disturbance, the field must look normal this long before it is used again."""
    mag_recovery_s: float = setting(
        10.0, param="EKF_MAG_RECOV", unit="s", minimum=0.0, maximum=600.0
    )
    """After a disturbance, the compass noise is reduced for this long to pull heading back."""
    mag_recovery_factor: float = setting(0.3, param="EKF_MAG_RECOV_F", minimum=0.01, maximum=10.0)
    """Compass noise factor during recovery."""
    mag_corrects_bias: bool = setting(False, param="EKF_MAG_BIAS")
    """Let heading innovations correct the gyro bias (its vertical part is observable only so)."""
    mag_gate: float = setting(16.0, param="EKF_MAG_GATE", minimum=0.1, maximum=1000.0)
    """Heading innovations beyond this Mahalanobis distance squared are rejected."""
    mag_gate_agreement_rad: float = setting(
        5.0 * _DEG,
        param="EKF_MAG_GATE_AG",
        unit="rad",
        minimum=0.0,
        maximum=math.pi,
        label="Agreement of rejected heading innovations",
    )
    """Rejected heading innovations (``mag_gate``) within this of the first one, rad, agree: a
    steady offset, not noise (see ``mag_gate_reset_s``)."""
    mag_gate_reset_s: float = setting(
        10.0,
        param="EKF_MAG_GATE_RS",
        unit="s",
        minimum=0.0,
        maximum=3600.0,
        label="Agreeing rejections re-anchor the heading after",
    )
    """Rejected heading innovations that agree within ``mag_gate_agreement_rad`` for this long
    mean the heading is off, not the field: the heading is re-anchored to the compass."""
    declination_rad: float = setting(
        0.0, param="COMPASS_DEC", unit="rad", minimum=-math.pi, maximum=math.pi, group="Compass"
    )
    """Magnetic declination, east positive: yaw is from true north."""

    rest_gyro_threshold_rads: float = setting(
        2.0 * _DEG,
        param="EKF_REST_GYR",
        unit="rad/s",
        minimum=0.0,
        maximum=1.0,
        label="Rest detection gyro threshold",
    )
    """Rest needs the norm of the low-passed gyro reading below this, rad/s (VQF's restThGyr).
    The reading includes the bias: a gyro biased by more than this is never at rest."""
    rest_accel_threshold_mps2: float = setting(
        0.5,
        param="EKF_REST_ACC",
        unit="m/s/s",
        minimum=0.0,
        maximum=10.0,
        label="Rest detection accelerometer threshold",
    )
    """Rest needs both the accelerometer's departure from its low-pass and the linear
    acceleration (specific force in NED plus gravity) below this norm, m/s^2 (VQF's
    restThAcc)."""
    rest_min_s: float = setting(
        1.5,
        param="EKF_REST_MIN_T",
        unit="s",
        minimum=0.0,
        maximum=60.0,
        label="Still this long before it counts as rest",
    )
    """Still this long, s, before it counts as rest; a device still since start rests at once
    (VQF's restMinT)."""
    rest_filter_tau_s: float = setting(
        0.5,
        param="EKF_REST_TAU",
        unit="s",
        minimum=0.01,
        maximum=60.0,
        label="Rest detection low-pass time constant",
    )
    """Time constant of the first-order low-passes of gyro and accelerometer in rest detection,
    s (VQF's restFilterTau, there for a second-order Butterworth)."""
    rest_bias_noise_rads: float = setting(
        0.02 * _DEG, param="EKF_REST_BNOISE", unit="rad/s", minimum=1e-06, maximum=0.1
    )
    """Noise of the mean gyro reading at rest as a measurement of the bias."""
    rest_lookback_s: float = setting(
        0.5,
        param="EKF_REST_LOOKBK",
        unit="s",
        minimum=0.0,
        maximum=60.0,
        label="Rest must last this much longer before the bias learns",
    )
    """The mean gyro of an interval at rest teaches the bias only once the rest has lasted this
    much longer: the first moments of a slow, smooth start of motion stay below any threshold on
    the rate, and would otherwise be learned as bias."""

    accel_noise_mps2_per_sqrt_hz: float = setting(
        0.05, param="EKF_ACC_VNOISE", unit="m/s/s/sqrt(Hz)", minimum=1e-05, maximum=10.0
    )
    """Drives the velocity/position covariance (accelerometer and tilt errors)."""
    zupt_noise_mps: float = setting(
        0.005, param="EKF_ZUPT_NOISE", unit="m/s", minimum=1e-05, maximum=10.0
    )
    """Noise of the zero-velocity measurement at rest."""


DEFAULT_EKF_SETTINGS = EkfSettings()
"""The one parameter set, used everywhere (tuned once on the BROAD trials, for all of them)."""
