"""When the pipeline's loop reads the device and when it does its fixed work.

A wake-up costs more than a frame: after a sleep, caches are cold, and building and sending
five MAVLink messages takes several times as long as in a busy loop (on the 2-core machine of
the README's figures, about ten times after 20 ms asleep). So the loop wakes as seldom as its
promises allow:

- While no sample-driven stream is due for the samples coming in (the endpoint's
  ``quiet_until_s``), the device's bytes are left waiting, up to ``max_hold_s``, and then taken
  in one read. From ``HOLD_LEAD_S`` before a stream falls due, the read waits on the device
  again, so the sample a message carries is processed the moment it arrives. A ground station
  asking for every sample keeps the loop reading each frame as it comes.
- The fixed work (MAVLink input, clock-driven streams, health) runs every
  ``SERVICE_INTERVAL_S``, when a clock-driven stream falls due (the endpoint's
  ``quiet_until_s`` of that group) and after a read that brought nothing; when it would fall
  due inside the hold the loop is about to start, it runs before the hold instead, in the
  wake-up of the sample that just went out; when it falls due while the loop waits for the
  frame a stream is due with, it waits for that frame (at most ``HOLD_LEAD_S`` late). At
  1 kHz with the default streams: two wake-ups per 20 ms, the hold's and the due frame's.
- Where the device's bytes can be waited for by count (``MinimumReads``: a Linux tty) and the
  frames up to the one a stream is due with fit in ``MAX_READ_MINIMUM``, the loop waits for
  exactly those bytes instead of holding: one wake-up per stream period instead of two (the
  hold's and the due frame's), the frames before the due one processed in the same wake-up.
  At 200 Hz with the default streams that is four 32-byte SAMPLE frames; at 1 kHz twenty, too
  many, so there the hold stays (the frames before the due one would otherwise delay it),
  except in a turn that starts late, a few frames before the due one.
- While the pipeline is ``idle`` (no sample for its link timeout: the device silent or
  unplugged), there are no holds; a read waits up to ``idle_read_timeout_s`` instead of
  ``read_timeout_s``, and the fixed work runs that seldom: about 20 wake-ups a second instead
  of 100 at the defaults, with or without a ground station (with none, no stream is ever due,
  and a hold would end at each 20 ms service). A clock-driven stream still wakes the loop when
  it falls due.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from bridge.sources.base import MAX_READ_MINIMUM

HOLD_LEAD_S = 0.0003
"""The read waits on the device again this long (s) before a stream falls due. A sample is
stamped no later than it arrives, so this only covers a sleep's overrun; a longer lead wakes
the loop once more for the frame before the due one (at 1 kHz, 1 ms cost 1.5 % of a core)."""
DUE_FRAME_MARGIN = 0.05
"""``frames_to_due`` counts a sample stamped within this share of a period before the due time
as the due one: one frame early (one more wake-up) rather than one late (a period's delay),
should a stamp come out a little later than the last sample's time plus whole periods."""
SHARED_WAKE_S = 0.005
"""While the loop waits for the due frame's bytes, a service or clock-driven stream falling due
up to this long (s) before that frame waits for it and runs in its wake-up."""
SERVICE_INTERVAL_S = 0.02
"""Longest time (s) between the loop's services: 50 Hz, so a command is answered within 20 ms;
a clock-driven stream's due time wakes the loop itself, so its rate does not depend on this."""


class LoopTiming:
    """The loop's read waits and service times. ``max_hold_s`` (0: no holds),
    ``read_timeout_s`` and ``idle_read_timeout_s`` come from the pipeline's settings;
    ``sleep`` is the hold's (wall-clock) sleep, so the clock it is used with must be the wall
    clock's too."""

    def __init__(
        self,
        max_hold_s: float,
        read_timeout_s: float,
        idle_read_timeout_s: float = 0.0,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.max_hold_s = max_hold_s
        self.read_timeout_s = read_timeout_s
        self.idle_read_timeout_s = idle_read_timeout_s
        self._sleep = sleep
        self.next_service_s = -math.inf
        self._clock_due_s = math.inf
        self.holds = 0
        """Turns that left the bytes waiting (for the benchmarks and tests)."""
        self.read_minimum = 1
        """Bytes the read ``before_read`` prepared should wait for (1: any)."""
        self.byte_waits = 0
        """Turns that waited for the due frame's bytes instead of holding."""

    def before_read(
        self,
        now_s: float,
        quiet_until_s: float,
        clock_quiet_until_s: float = math.inf,
        idle: bool = False,
        bytes_to_due: int = 0,
    ) -> float:
        """Sleep through a hold if one is due now; how long the read may then wait (s), for
        ``read_minimum`` bytes. ``quiet_until_s``: the samples' (no sample-driven stream due
        for a sample stamped before it); ``clock_quiet_until_s``: when the next clock-driven
        stream falls due; ``idle``: no sample is coming (the longer idle wait applies);
        ``bytes_to_due``: the bytes up to the end of the frame a stream is due with, where the
        read can wait for them (0: it cannot, or they are not known)."""
        self._clock_due_s = clock_quiet_until_s
        self.read_minimum = 1
        next_service_s = min(self.next_service_s, clock_quiet_until_s)
        hold_s = 0.0
        if not idle:  # no sample is coming: nothing to gather, the idle wait is the read's
            hold_s = self._hold_s(now_s, min(quiet_until_s - HOLD_LEAD_S, next_service_s))
        if hold_s > 0.0 and 1 < bytes_to_due <= MAX_READ_MINIMUM:
            # Wait for the due frame's bytes instead. A service or clock-driven stream falling
            # due shortly before it or after shares its wake-up (no later than a read timeout
            # after its time, should the frame be late).
            self.byte_waits += 1
            self.read_minimum = bytes_to_due
            if next_service_s >= quiet_until_s - SHARED_WAKE_S:
                next_service_s = max(next_service_s, quiet_until_s + self.read_timeout_s)
            return max(0.0, next_service_s - now_s)
        if hold_s > 0.0:
            self.holds += 1
            self._sleep(hold_s)
            return 0.0
        if quiet_until_s - HOLD_LEAD_S <= now_s:
            # The frame a stream waits for is about to arrive: a service falling due first
            # waits for it (within the lead) and runs in its wake-up, not one of its own.
            next_service_s = max(next_service_s, quiet_until_s + HOLD_LEAD_S)
        longest_s = self.idle_read_timeout_s if idle else self.read_timeout_s
        return min(longest_s, max(0.0, next_service_s - now_s))

    def serve_before_hold(self, now_s: float, quiet_until_s: float, idle: bool = False) -> bool:
        """Whether the fixed work runs now, before the read: the loop is awake and about to
        leave the bytes waiting, and the service would fall due within that hold and wake it
        once more. Run now instead, the service shares the wake-up of the sample that went out
        (at 1 kHz with the default streams, two wake-ups per 20 ms instead of three). Never
        while ``idle``: there is no hold then, and the service keeps its idle interval."""
        if idle:
            return False
        hold_s = self._hold_s(now_s, quiet_until_s - HOLD_LEAD_S)
        if hold_s <= 0.0 or self.next_service_s > now_s + hold_s:
            return False
        self.next_service_s = now_s + SERVICE_INTERVAL_S
        return True

    def _hold_s(self, now_s: float, until_s: float) -> float:
        """How long (s) a hold begun at ``now_s`` lasts: to ``until_s``, at most
        ``max_hold_s``; 0 when holds are off or ``until_s`` has come."""
        if self.max_hold_s <= 0.0 or until_s <= now_s:
            return 0.0
        return min(until_s - now_s, self.max_hold_s)

    def service_due(self, now_s: float, got_data: bool, idle: bool = False) -> bool:
        """After the read: whether the fixed work runs now (it is due, or the read brought
        nothing: a silent device still gets its health checked and MAVLink served); if so, the
        next one is scheduled, ``SERVICE_INTERVAL_S`` on, or ``idle_read_timeout_s`` (if
        longer) while ``idle``."""
        due_s = min(self.next_service_s, self._clock_due_s)
        if now_s >= due_s or not got_data:
            interval_s = SERVICE_INTERVAL_S
            if idle:
                interval_s = max(interval_s, self.idle_read_timeout_s)
            self.next_service_s = now_s + interval_s
            return True
        return False


def frames_to_due(quiet_until_s: float, last_sample_s: float, period_s: float) -> int:
    """How many more samples, ``period_s`` apart after the one stamped ``last_sample_s``, until
    the first one a stream is due with (stamped at or after ``quiet_until_s``); 0 when that is
    not known (no stream due, or every sample due)."""
    if not (period_s > 0.0 and math.isfinite(quiet_until_s) and math.isfinite(last_sample_s)):
        return 0
    return max(1, math.ceil((quiet_until_s - last_sample_s) / period_s - DUE_FRAME_MARGIN))
