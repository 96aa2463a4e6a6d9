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
average of arrival intervals. Samples that arrive together (one read, one arrival time: the
pipeline announces them with ``begin_batch``) are spread at that interval, causally: the newest
of a batch is stamped no later than its arrival, each sample after the previous one, so a stream
scheduled on ``time_s`` at the sample rate sends one message per sample. The stamps follow a
chain at the nominal interval that closes in on the arrivals by ``text_smoothing`` of its lag per
sample; a chain that runs ahead of them is compressed into the time that passed, one that falls
more than ``text_max_lag_s`` behind is re-anchored on the arrival.

A firmware clock that stops (``time_us`` not advancing while samples arrive) gives no usable
time: such samples are stamped from their arrival like text samples, with the nominal ``dt``;
after ``frozen_samples`` of them in a row ``clock_frozen`` is set (the pipeline warns and marks
the sensors unhealthy) until the clock has advanced ``frozen_samples`` times in a row. A jump
that the sequence numbers do not explain (a step over ``max_dt_s`` with no sample lost) and the
first step after a frozen spell restart the mapping: ``dt`` is never a jump.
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
    text_max_lag_s: float = setting(0.02, unit="s", minimum=0.001, maximum=1.0)
    """Arrival-stamped samples: how far the stamps may trail the arrivals before they are
    re-anchored on them."""
    frozen_samples: int = setting(20, minimum=2, maximum=10000)
    """Samples in a row whose firmware time does not advance before the clock counts as frozen
    (and advancing ones in a row before it counts as running again)."""


DEFAULT_TIMEBASE_SETTINGS = TimebaseSettings()


class Timebase:
    """Maps each sample to (time_s on the bridge clock, dt_s since the previous sample)."""

    def __init__(self, settings: TimebaseSettings = DEFAULT_TIMEBASE_SETTINGS) -> None:
        self.settings = settings
        self.nominal_dt_s = 1.0 / 200.0
        self.restarts = 0
        """Mapping restarts: the firmware clock stepped back or jumped."""
        self.clock_jumps = 0
        """Forward jumps of the firmware clock that no lost sample explains."""
        self.clock_faults = 0
        """Times the firmware clock was found frozen."""
        self.clock_frozen = False
        self._last_raw_us: int | None = None
        self._unwrapped_us = 0
        self._offset_s = math.nan
        self._last_arrival_s = math.nan
        self._last_time_s = math.nan
        self._stuck = 0
        self._running = 0
        self._batch_arrival_s = math.nan
        self._batch_n = 1
        self._batch_k = 0

    @property
    def last_time_s(self) -> float:
        """The latest sample's time on the bridge clock (s); NaN before one, or after a reset."""
        return self._last_time_s

    def set_nominal_rate(self, rate_hz: float) -> None:
        if rate_hz > 0:
            self.nominal_dt_s = 1.0 / rate_hz

    def reset(self) -> None:
        """Forget the mapping (after a reconnect or a device restart)."""
        self._last_raw_us = None
        self._offset_s = math.nan
        self._last_arrival_s = math.nan
        self._last_time_s = math.nan
        self._stuck = self._running = 0
        self._batch_arrival_s = math.nan
        self.clock_frozen = False

    def begin_batch(self, arrival_s: float, samples: int) -> None:
        """The next ``samples`` samples arrived together at ``arrival_s`` (one read)."""
        self._start_batch(arrival_s, max(1, samples))

    def stamp(
        self, time_us: int | None, arrival_s: float, lost_before: int = 0
    ) -> tuple[float, float]:
        """(time_s, dt_s) for a sample with firmware time ``time_us`` (None: text format) that
        follows ``lost_before`` lost samples."""
        if time_us is None:
            return self._stamp_arrival(arrival_s)
        s = self.settings
        dt_s = self.nominal_dt_s
        if self._last_raw_us is None:
            self._unwrapped_us = time_us
        else:
            step_us = (time_us - self._last_raw_us) % _WRAP_US
            if step_us == 0:
                return self._stuck_sample(arrival_s)
            was_stuck = self._stuck > 0
            self._advancing()
            jump = step_us > s.max_dt_s * 1e6 and lost_before == 0
            if step_us > s.max_gap_s * 1e6 or was_stuck or jump:
                # Backwards (reset), a long outage, a jump or a clock that ran again after
                # stopping: restart the mapping.
                self.restarts += 1
                self.clock_jumps += jump and step_us <= s.max_gap_s * 1e6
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
        self._last_time_s = fw_s + self._offset_s
        self._last_arrival_s = arrival_s
        return self._last_time_s, dt_s

    def _stuck_sample(self, arrival_s: float) -> tuple[float, float]:
        """A sample whose firmware time did not advance: stamped from its arrival."""
        self._running = 0
        self._stuck += 1
        if not self.clock_frozen and self._stuck >= self.settings.frozen_samples:
            self.clock_frozen = True
            self.clock_faults += 1
        return self._stamp_arrival(arrival_s, measure=False)

    def _advancing(self) -> None:
        self._stuck = 0
        if self.clock_frozen:
            self._running += 1
            if self._running >= self.settings.frozen_samples:
                self.clock_frozen = False
                self._running = 0

    def _start_batch(self, arrival_s: float, samples: int) -> None:
        self._batch_arrival_s = arrival_s
        self._batch_n = samples
        self._batch_k = 0

    def _stamp_arrival(self, arrival_s: float, measure: bool = True) -> tuple[float, float]:
        s = self.settings
        if arrival_s != self._batch_arrival_s:
            self._start_batch(arrival_s, 1)
        k = self._batch_k
        self._batch_k += 1
        n = max(self._batch_n, k + 1)
        if k == 0 and measure and not math.isnan(self._last_arrival_s):
            interval = (arrival_s - self._last_arrival_s) / n
            if 0.0 <= interval * n < s.max_gap_s:
                # Frames arrive in USB bursts; only the average interval is meaningful.
                weight = 1.0 - (1.0 - s.text_smoothing) ** n
                self.nominal_dt_s += weight * (interval - self.nominal_dt_s)
                self.nominal_dt_s = min(max(self.nominal_dt_s, 1e-4), s.max_dt_s)
        if k == 0:
            self._last_arrival_s = arrival_s
        dt_s = self.nominal_dt_s
        after = n - 1 - k  # samples of this batch after this one
        prev = self._last_time_s
        if math.isnan(prev) or prev > arrival_s:
            time_s = arrival_s - after * dt_s
        else:
            chain_last = prev + (after + 1) * dt_s
            if chain_last > arrival_s:
                time_s = prev + (arrival_s - prev) / (after + 1)
            elif chain_last < arrival_s - s.text_max_lag_s:
                time_s = max(prev, arrival_s - after * dt_s)
            else:
                # Behind the arrivals by less than the lag limit: close in gently, so a rate
                # estimate a little low does not leave the stamps trailing for good.
                time_s = prev + dt_s + s.text_smoothing * (arrival_s - chain_last)
        self._last_time_s = time_s
        return time_s, dt_s
