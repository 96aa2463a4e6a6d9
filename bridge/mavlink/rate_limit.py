"""A token bucket: how many packets one sender may have handled per second."""

from __future__ import annotations

import math


class TokenBucket:
    """``rate_per_s`` tokens per second, at most ``burst`` saved up; starts full.

    ``take(now_s)`` spends one token if there is one. The clock is the caller's (seconds, any
    origin); a clock that goes back refills nothing.
    """

    def __init__(self, rate_per_s: float, burst: float, now_s: float):
        if not (math.isfinite(rate_per_s) and rate_per_s > 0):
            raise ValueError(f"token rate must be a positive number per second, got {rate_per_s!r}")
        if not (math.isfinite(burst) and burst >= 1):
            raise ValueError(f"token burst must be at least 1, got {burst!r}")
        self._rate_per_s = rate_per_s
        self._burst = burst
        self._tokens = burst
        self._last_s = now_s

    def take(self, now_s: float) -> bool:
        """Spend one token at ``now_s``; False (nothing spent) when the bucket is empty."""
        elapsed = now_s - self._last_s
        if elapsed > 0:
            self._tokens = min(self._burst, self._tokens + elapsed * self._rate_per_s)
            self._last_s = now_s
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False
