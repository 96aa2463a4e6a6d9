"""The ``ekf``'s state and the constants derived from its settings, VQF-style: settings
(``EkfSettings``, frozen) -> coefficients (``EkfCoefficients``, fixed at construction) -> state
(``EkfState``, the one mutable object the filter works on, which ``get_state``/``set_state``
copy).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from bridge import quaternion as Q
from bridge.fusion.base import nominal_dt_s
from bridge.fusion.ekf_settings import EkfSettings
from bridge.fusion.field_reference import FieldReferenceState
from bridge.fusion.rest import RestState
from bridge.records import STANDARD_GRAVITY_MPS2

ERROR_STATE_SIZE = 9
"""Error-state size: attitude (3, earth frame), gyro bias (3), gyro scale factors (3)."""


def _zeros3() -> list[float]:
    return [0.0, 0.0, 0.0]


def _zeros9() -> list[float]:
    return [0.0] * 9


def _level_gravity() -> list[float]:
    return [0.0, 0.0, -STANDARD_GRAVITY_MPS2]


@dataclass(slots=True)
class EkfState:
    """Everything the ``ekf``'s outputs depend on, and nothing derived from settings.

    Body vectors are FRD, earth vectors NED; the field is in the magnetometer's unit. The
    "interval" fields are sums over the samples since the last correction.
    """

    covariance: np.ndarray
    """9x9 covariance of the error state (earth-frame attitude rad, gyro bias rad/s, scale)."""
    rest: RestState
    """The rest detector's state."""
    magnetic_field: FieldReferenceState
    """The field reference's state (disturbance detection)."""
    counters: dict[str, int]
    """Bad input and events since construction (``reset`` keeps them)."""
    initialised: bool = False
    """A usable sample has set the attitude since start or reset."""
    heading_initialised: bool = False
    """Yaw is anchored to a compass heading (until then, the next usable reading sets it)."""
    mag_seen: bool = False
    """A usable magnetometer reading has arrived since start or reset."""
    quaternion: Q.Quat = (1.0, 0.0, 0.0, 0.0)
    """Attitude (w, x, y, z), body FRD -> NED."""
    quaternion_at_last_correction: Q.Quat = (1.0, 0.0, 0.0, 0.0)
    """Attitude right after the last correction: the net turn since drives the scale noise."""
    gyro_bias_rads: list[float] = dataclasses.field(default_factory=_zeros3)
    """Estimated gyro bias, rad/s, body."""
    gyro_scale_error: list[float] = dataclasses.field(default_factory=_zeros3)
    """Estimated gyro scale-factor errors per body axis: gyro = (1 + k) * rate + bias."""
    rates_rads: Q.Vec3 = (0.0, 0.0, 0.0)
    """Body rates of the last sample with bias and scale errors removed, rad/s."""
    velocity_mps: list[float] = dataclasses.field(default_factory=_zeros3)
    """NED velocity, m/s."""
    position_m: list[float] = dataclasses.field(default_factory=_zeros3)
    """NED position since start or reset, m."""
    position_velocity_covariance: list[float] = dataclasses.field(default_factory=_zeros3)
    """(pp m^2, pv m^2/s, vv m^2/s^2), the same for each NED axis."""
    gravity_lowpass_mps2: Q.Vec3 = (0.0, 0.0, -STANDARD_GRAVITY_MPS2)
    """Output of the earth-frame low-pass of the specific force (the filtered gravity), m/s^2."""
    gravity_lowpass_z1_mps2: list[float] | None = None
    """First delay register of that Butterworth low-pass, per NED axis (None: not started)."""
    gravity_lowpass_z2_mps2: list[float] | None = None
    """Second delay register of that low-pass, per NED axis."""
    drift_lowpass_z1: np.ndarray | None = None
    """The lag model's memory: first delay register of the same low-pass run on the drift
    integrals S = [int R dt, int R diag(w) dt, int R b dt, int R diag(w) k dt] (3 x 8, earth-frame
    rows; columns in s, rad, rad, rad), relative to the current S (None: not started)."""
    drift_lowpass_z2: np.ndarray | None = None
    """Second delay register of the lag model's low-pass (3 x 8)."""
    interval_s: float = 0.0
    """Length of the current correction interval so far, s."""
    interval_samples: int = 0
    """Samples in the current correction interval."""
    interval_rotation_integral_s: list[float] = dataclasses.field(default_factory=_zeros9)
    """int R dt over the interval (3x3 row-major), s."""
    interval_rate_rotation_integral_rad: list[float] = dataclasses.field(default_factory=_zeros9)
    """int R diag(w) dt over the interval (3x3 row-major), rad; only when learning scale."""
    interval_specific_force_sum_mps2: list[float] = dataclasses.field(default_factory=_zeros3)
    """Sum of the specific force rotated into NED, m/s^2."""
    interval_gyro_sum_rads: list[float] = dataclasses.field(default_factory=_zeros3)
    """Sum of the body gyro readings, rad/s."""
    interval_field_sum: list[float] = dataclasses.field(default_factory=_zeros3)
    """Sum of the usable magnetometer readings rotated into NED."""
    interval_field_samples: int = 0
    """Usable magnetometer readings in the interval."""
    interval_accel_norm_deviation_sum_mps2: float = 0.0
    """Sum of | |f| - g | over the interval, m/s^2."""
    accel_gated_s: float = 0.0
    """How long gravity innovations have been implausible without a break, s."""
    heading_gate: tuple[float, float] | None = None
    """While compass innovations are rejected as implausible and agree with each other: (time
    they have done so, s; the innovation they agree with, rad)."""
    last_mag: list[float] | None = None
    """The last usable magnetometer reading (body), for ``mag_heading``."""
    last_accel_mps2: list[float] = dataclasses.field(default_factory=_level_gravity)
    """The last accelerometer reading (body), for ``mag_heading``."""

    @classmethod
    def initial(cls, settings: EkfSettings, counters: dict[str, int]) -> EkfState:
        """The state at start or reset: nothing known but the priors of bias and scale."""
        covariance = np.zeros((ERROR_STATE_SIZE, ERROR_STATE_SIZE))
        covariance[3:6, 3:6] = np.eye(3) * settings.initial_bias_std_rads**2
        covariance[6:, 6:] = np.eye(3) * settings.initial_scale_std**2
        return cls(
            covariance=covariance,
            rest=RestState(),
            magnetic_field=FieldReferenceState(),
            counters=counters,
        )


@dataclass(frozen=True, slots=True)
class EkfCoefficients:
    """Constants derived from the settings and the nominal rate, once, at construction."""

    nominal_dt_s: float
    """1 / rate_hz: the dt used in place of an unusable one, s."""
    learn_scale: bool
    """The scale-factor states are learned (``initial_scale_std`` > 0)."""
    process_noise_per_s: np.ndarray
    """9x9 diagonal process noise per second of interval: (rad^2, (rad/s)^2, 1) per s."""
    rest_bias_noise_rads2: np.ndarray
    """3x3 noise of the rest gyro mean as a bias measurement, (rad/s)^2."""
    identity: np.ndarray
    """9x9 identity, for the Joseph form."""

    @classmethod
    def from_settings(cls, settings: EkfSettings, rate_hz: float) -> EkfCoefficients:
        """The constants for ``settings`` and a nominal sample rate ``rate_hz`` (Hz)."""
        tilt_q = (settings.gyro_noise_rads_per_sqrt_hz * settings.gyro_noise_tilt_factor) ** 2
        process_noise = np.diag(
            [tilt_q, tilt_q, settings.gyro_noise_rads_per_sqrt_hz**2]
            + [settings.gyro_bias_walk_rads_per_sqrt_s**2] * 3
            + [settings.gyro_scale_walk_per_sqrt_s**2] * 3
        )
        rest_noise = np.eye(3) * settings.rest_bias_noise_rads**2
        identity = np.eye(ERROR_STATE_SIZE)
        for a in (process_noise, rest_noise, identity):
            a.setflags(write=False)
        return cls(
            nominal_dt_s=nominal_dt_s(rate_hz),
            learn_scale=settings.initial_scale_std > 0.0,
            process_noise_per_s=process_noise,
            rest_bias_noise_rads2=rest_noise,
            identity=identity,
        )


COUNTER_NAMES = (
    "rejected_samples",
    "bad_dt",
    "mag_rejected",
    "accel_downweighted",
    "tilt_resets",
)
"""The ``ekf``'s counters (see ``EkfEstimator``)."""
