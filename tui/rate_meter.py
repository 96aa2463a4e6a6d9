"""Receive rates of message streams, measured over a sliding window of arrival times."""

from __future__ import annotations

import math
from collections import deque


class RateMeter:
    """The receive rate of one stream over a sliding window of arrival times (seconds).

    With n >= 2 arrivals in the window the rate is (n - 1) / span, where span is the time from
    the first to the last arrival: exact for a periodic stream whatever the phase of ``now``.
    Once the stream is overdue (the time since its last arrival exceeds the mean interval) the
    overdue part is added to the span, so a stream that stops decays smoothly instead of showing
    its old rate until the window empties. Fewer than two arrivals give 0.
    """

    def __init__(self, window_s: float):
        if not (math.isfinite(window_s) and window_s > 0):
            raise ValueError(f"rate window must be a positive number of seconds, got {window_s!r}")
        self._window_s = window_s
        self._times: deque[float] = deque()

    def add(self, time_s: float) -> None:
        self._times.append(time_s)
        self._prune(time_s)

    def reset(self) -> None:
        """Forget every arrival (the stream restarted: its old arrivals say nothing now)."""
        self._times.clear()

    def rate_hz(self, now_s: float) -> float:
        self._prune(now_s)
        n = len(self._times)
        if n < 2:
            return 0.0
        first, last = self._times[0], self._times[-1]
        seen_s = last - first
        mean_interval_s = seen_s / (n - 1)
        span_s = seen_s + max(0.0, (now_s - last) - mean_interval_s)
        if span_s <= 0.0:
            return 0.0  # a burst with no measurable spread has no rate
        return (n - 1) / span_s

    def _prune(self, now_s: float) -> None:
        start = now_s - self._window_s
        while self._times and self._times[0] < start:
            self._times.popleft()
