"""Rest detection for the ``ekf``: when the device is still, and the gyro readings that may
teach the bias.

Rest is the low-passed gyro small, the accelerometer steady, and no linear acceleration. A
steady push looks steady to the accelerometer alone; the linear acceleration tells it apart.
Constant velocity cannot be told from rest by an IMU: it is taken as rest after ``rest_min_s``.
"""

from __future__ import annotations

from collections import deque

from bridge.fusion.ekf_settings import EkfSettings

Vector3 = tuple[float, float, float]


class RestDetector:
    """Per-sample rest decision (``at_rest``) and the look-back queue of rest gyro means."""

    def __init__(self, settings: EkfSettings) -> None:
        self._settings = settings
        self._lookback_n = round(settings.rest_lookback_s * settings.correction_rate_hz)
        self._gyro_lp = [0.0, 0.0, 0.0]
        self._accel_lp = [0.0, 0.0, 0.0]
        self._rest_time = 0.0
        self._still_since_start = True
        self._queue: deque[Vector3] = deque()
        self.at_rest = False
        """Still now: long enough (``rest_min_s``), or ever since the start."""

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
        s = self._settings
        a = dt / (s.rest_filter_tau_s + dt)
        g, f = self._gyro_lp, self._accel_lp
        g[0] += a * (gx - g[0])
        g[1] += a * (gy - g[1])
        g[2] += a * (gz - g[2])
        if self._rest_time == 0.0 and self._still_since_start and f == [0.0, 0.0, 0.0]:
            f[0], f[1], f[2] = ax, ay, az
        f[0] += a * (ax - f[0])
        f[1] += a * (ay - f[1])
        f[2] += a * (az - f[2])
        th_g = s.rest_gyro_threshold_rads
        th_a = s.rest_accel_threshold_mps2
        ex, ey, ez = ax - f[0], ay - f[1], az - f[2]
        still = (
            g[0] * g[0] + g[1] * g[1] + g[2] * g[2] < th_g * th_g
            and ex * ex + ey * ey + ez * ez < th_a * th_a
            and ln * ln + le * le + ld * ld < th_a * th_a
        )
        if still:
            self._rest_time += dt
        else:
            self._rest_time = 0.0
            self._still_since_start = False
        self.at_rest = still and (self._rest_time >= s.rest_min_s or self._still_since_start)

    def bias_measurement(self, gyro_mean: Vector3 | None) -> Vector3 | None:
        """Feed one correction interval's mean gyro (rad/s) while at rest, or None when not;
        returns the mean of the interval ``rest_lookback_s`` ago once the rest has lasted that
        much longer, else None. The first moments of a slow, smooth start of motion stay below
        any threshold on the rate; only hindsight tells them from rest."""
        queue = self._queue
        if gyro_mean is None:
            queue.clear()
            return None
        queue.append(gyro_mean)
        if len(queue) > self._lookback_n:
            return queue.popleft()
        return None
