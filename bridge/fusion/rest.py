"""Rest detection for the ``ekf``: when the device is still, and the gyro readings that may
teach the bias.

Rest is the low-passed gyro small, the accelerometer steady, and no linear acceleration. A
steady push looks steady to the accelerometer alone; the linear acceleration tells it apart.
Constant velocity cannot be told from rest by an IMU: it is taken as rest after ``rest_min_s``.
The thresholds, minimum duration and filter time constant default to VQF's (see the ``ekf``
module docstring).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from bridge.fusion.ekf_settings import EkfSettings

Vector3 = tuple[float, float, float]


def _zeros3() -> list[float]:
    return [0.0, 0.0, 0.0]


@dataclass(slots=True)
class RestState:
    """What the rest detector remembers; part of ``EkfState`` (``EkfState.rest``)."""

    gyro_lowpass_rads: list[float] = field(default_factory=_zeros3)
    """First-order low-pass (``rest_filter_tau_s``) of the body gyro reading, rad/s."""
    accel_lowpass_mps2: list[float] = field(default_factory=_zeros3)
    """The same low-pass of the body accelerometer reading, m/s^2 (all zero: not started)."""
    still_s: float = 0.0
    """How long the still condition has held without a break, s."""
    still_since_start: bool = True
    """No sample has broken the still condition since start or reset."""
    gyro_means_rads: deque[Vector3] = field(default_factory=deque)
    """Mean gyro readings (rad/s) of the correction intervals of the current rest, oldest first,
    waiting ``rest_lookback_s`` before they may teach the bias."""
    at_rest: bool = False
    """Still now: long enough (``rest_min_s``), or ever since the start."""


class RestDetector:
    """Per-sample rest decision (``at_rest``) and the look-back queue of rest gyro means.

    The detector holds settings-derived constants; what it learns lives in ``state``, which its
    owner may replace (the ``ekf`` binds it to its own ``EkfState.rest``).
    """

    def __init__(self, settings: EkfSettings, state: RestState | None = None) -> None:
        self._settings = settings
        self._lookback_n = round(settings.rest_lookback_s * settings.correction_rate_hz)
        th_g, th_a = settings.rest_gyro_threshold_rads, settings.rest_accel_threshold_mps2
        self._gyro_threshold_sq = th_g * th_g
        self._accel_threshold_sq = th_a * th_a
        self.state = RestState() if state is None else state

    @property
    def at_rest(self) -> bool:
        """Still now: long enough (``rest_min_s``), or ever since the start."""
        return self.state.at_rest

    def update(
        self,
        gx: float,
        gy: float,
        gz: float,
        ax: float,
        ay: float,
        az: float,
        ln: float,
        le: float,
        ld: float,
        dt: float,
    ) -> None:
        """One sample: gyro rad/s and accel m/s^2 (body), ``ln, le, ld`` the specific force in
        NED plus gravity (the linear acceleration, m/s^2), dt in s."""
        cfg = self._settings
        st = self.state
        a = dt / (cfg.rest_filter_tau_s + dt)
        g, f = st.gyro_lowpass_rads, st.accel_lowpass_mps2
        g[0] += a * (gx - g[0])
        g[1] += a * (gy - g[1])
        g[2] += a * (gz - g[2])
        if st.still_s == 0.0 and st.still_since_start and f == [0.0, 0.0, 0.0]:
            f[0], f[1], f[2] = ax, ay, az
        f[0] += a * (ax - f[0])
        f[1] += a * (ay - f[1])
        f[2] += a * (az - f[2])
        th_a2 = self._accel_threshold_sq
        ex, ey, ez = ax - f[0], ay - f[1], az - f[2]
        still = (
            g[0] * g[0] + g[1] * g[1] + g[2] * g[2] < self._gyro_threshold_sq
            and ex * ex + ey * ey + ez * ez < th_a2
            and ln * ln + le * le + ld * ld < th_a2
        )
        if still:
            st.still_s += dt
        else:
            st.still_s = 0.0
            st.still_since_start = False
        st.at_rest = still and (st.still_s >= cfg.rest_min_s or st.still_since_start)

    def bias_measurement(self, gyro_mean: Vector3 | None) -> Vector3 | None:
        """Feed one correction interval's mean gyro (rad/s) while at rest, or None when not;
        returns the mean of the interval ``rest_lookback_s`` ago once the rest has lasted that
        much longer, else None. The first moments of a slow, smooth start of motion stay below
        any threshold on the rate; only hindsight tells them from rest."""
        queue = self.state.gyro_means_rads
        if gyro_mean is None:
            queue.clear()
            return None
        queue.append(gyro_mean)
        if len(queue) > self._lookback_n:
            return queue.popleft()
        return None
