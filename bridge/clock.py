"""The bridge clock: seconds since the bridge started, on the monotonic clock.

Every timestamp the bridge publishes (``time_boot_ms``, ``time_usec``) and the simulator's ground
truth are on this one clock, so they can be compared sample by sample.
"""

from __future__ import annotations

import time


class BridgeClock:
    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def __call__(self) -> float:
        return time.monotonic() - self._t0
