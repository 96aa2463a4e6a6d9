"""Firmware time -> bridge time.

The firmware stamps each SAMPLE with its 32-bit ``micros()`` at data-ready. That clock wraps every
71.6 minutes, starts at zero when the Arduino resets and runs at the board's crystal rate, which
differs from the host's by up to a few tenths of a percent. The bridge publishes every message on
its own clock (seconds since bridge start), so this module:

- unwraps the 32-bit counter,
- maps firmware time onto the bridge clock by a lower envelope of (arrival - firmware time): the
  smallest transport delay seen is the best estimate of the true offset. The envelope may rise
  slowly (``drift_allowance``) so a firmware clock that runs slow does not leave samples stamped
  ever further in the past,
- measures ``dt`` between samples from the firmware clock, which is what the estimator needs
  (the USB link delivers frames in bursts; arrival times are jittery by milliseconds).

For the text format, which has no timestamps, the arrival time is used and ``dt`` is a smoothed
average of arrival intervals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from bridge.settings_meta import setting

_WRAP_US = 1 << 32


@dataclass(frozen=True)
class TimebaseSettings:
    drift_allowance: float = setting(0.002, unit="s/s", minimum=0.0, maximum=0.1)
    """How fast (s per s) the firmware-to-bridge offset may grow; 0.2 % covers ceramic
    resonators."""
    max_gap_s: float = setting(0.5, unit="s", minimum=0.001, maximum=60.0)
    """A firmware-time gap longer than this (or a step backwards) is a device restart or a link
    outage: the mapping restarts and the next ``dt`` falls back to the nominal period."""
    max_dt_s: float = setting(0.1, unit="s", minimum=1e-4, maximum=10.0)
    """Upper clamp for ``dt`` handed to the estimator."""
    text_smoothing: float = setting(0.02, minimum=1e-4, maximum=1.0)
    """Weight of each new arrival interval in the text-format rate estimate."""


DEFAULT_TIMEBASE_SETTINGS = TimebaseSettings()


class Timebase:
    """Maps each sample to (time_s on the bridge clock, dt_s since the previous sample)."""

    def __init__(self, settings: TimebaseSettings = DEFAULT_TIMEBASE_SETTINGS) -> None:
        self.settings = settings
        self.nominal_dt_s = 1.0 / 200.0
        self.restarts = 0
        self._last_raw_us: int | None = None
        self._unwrapped_us = 0
        self._offset_s = math.nan
        self._last_arrival_s = math.nan
        self._last_time_s = math.nan

    def set_nominal_rate(self, rate_hz: float) -> None:
        if rate_hz > 0:
            self.nominal_dt_s = 1.0 / rate_hz

    def reset(self) -> None:
        """Forget the mapping (after a reconnect or a device restart)."""
        self._last_raw_us = None
        self._offset_s = math.nan
        self._last_arrival_s = math.nan
        self._last_time_s = math.nan

    def stamp(self, time_us: int | None, arrival_s: float) -> tuple[float, float]:
        """(time_s, dt_s) for a sample with firmware time ``time_us`` (None: text format)."""
        if time_us is None:
            return self._stamp_arrival(arrival_s)
        s = self.settings
        dt_s = self.nominal_dt_s
        if self._last_raw_us is None:
            self._unwrapped_us = time_us
        else:
            step_us = (time_us - self._last_raw_us) % _WRAP_US
            if step_us > s.max_gap_s * 1e6:
                # Backwards jump (reset) or a long outage: restart the mapping.
                self.restarts += 1
                self._offset_s = math.nan
                self._unwrapped_us = time_us
            else:
                self._unwrapped_us += step_us
                dt_s = min(step_us * 1e-6, s.max_dt_s)
        self._last_raw_us = time_us
        fw_s = self._unwrapped_us * 1e-6
        candidate = arrival_s - fw_s
        if math.isnan(self._offset_s):
            self._offset_s = candidate
        else:
            allowed = self._offset_s + s.drift_allowance * dt_s
            self._offset_s = candidate if candidate < allowed else allowed
        return fw_s + self._offset_s, dt_s

    def _stamp_arrival(self, arrival_s: float) -> tuple[float, float]:
        s = self.settings
        if not math.isnan(self._last_arrival_s):
            interval = arrival_s - self._last_arrival_s
            if 0.0 <= interval < s.max_gap_s:
                # Frames arrive in USB bursts; only the average interval is meaningful.
                self.nominal_dt_s += s.text_smoothing * (interval - self.nominal_dt_s)
                self.nominal_dt_s = min(max(self.nominal_dt_s, 1e-4), s.max_dt_s)
        self._last_arrival_s = arrival_s
        return arrival_s, self.nominal_dt_s
