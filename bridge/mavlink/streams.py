"""Stream scheduling: at which intervals, and when, the periodic messages of one connection go out.

Each connection owns one ``StreamSchedule`` so a ground station that slows a stream (MAVProxy asks
for 4 Hz of everything when it connects) does not slow it for the other outputs, just as
ArduPilot keeps its stream rates per port.

Scheduling: a stream has an interval and a due time. Sample-driven streams are checked once per
sample and sent on the first sample at or after the due time; then ``due += interval``, or, if
the stream is more than one interval late (a gap in the samples, a new interval), ``due = now +
interval``. 50 Hz from 200 Hz samples is therefore exactly every 4th sample, with no beating. A
sample that is early by less than half a sample period counts as on time, so jittery arrival
stamps still pick the nearest sample. Sample-driven intervals are clamped to the sample period:
the device cannot be sampled faster than it runs. Clock-driven intervals are clamped to
``min_clock_interval_s`` (``EndpointSettings.clock_stream_max_hz``): ``tick`` runs at about that
rate, and a request for 1 us of HEARTBEAT must not cost more than that.

Most samples send nothing (50 Hz streams from 1 kHz samples): ``due_ids`` keeps, per group
(sample-driven, clock-driven), the window of times in which no stream of the group can be due,
and answers from it without looking at any stream. The window is the intersection of each
stream's "not due" range, narrowed by ``_QUIET_MARGIN_S`` on both sides, so float round-off
never skips a due stream: near a window's edge every stream is asked exactly as ``due`` asks.

A stream can be dormant (``set_dormant``): it keeps its interval, and MESSAGE_INTERVAL still
reports it, but it is never due and does not narrow the quiet window, so a stream with nothing
to send (MAG_CAL_PROGRESS while no compass calibration runs) does not wake the read loop. Woken,
it is due at the next check.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink.registry import SAMPLE_DRIVEN

MSG_HEARTBEAT = mavlink2.MAVLINK_MSG_ID_HEARTBEAT
MSG_RAW_IMU = mavlink2.MAVLINK_MSG_ID_RAW_IMU
MSG_ATTITUDE = mavlink2.MAVLINK_MSG_ID_ATTITUDE
MSG_LOCAL_POSITION_NED = mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED
MSG_ODOMETRY = mavlink2.MAVLINK_MSG_ID_ODOMETRY
"""Ids the stream tests name; every message's row is in ``bridge.mavlink.registry``."""

_EPSILON_S = 1e-9
"""Tolerance for float round-off when the sample period is not known."""

_QUIET_MARGIN_S = 1e-6
"""How much the quiet window is narrowed on each side (s): far above the round-off of a
difference of stream times (1e-10 s after days of running), far below a sample period."""

_NEVER_QUIET = (math.inf, -math.inf)
"""An empty quiet window: every stream of the group is asked at the next check."""


@dataclass
class _StreamState:
    default_interval_s: float | None
    requested_interval_s: float | None
    sample_driven: bool
    next_due_s: float | None = None
    dormant: bool = False


def interval_from_rate(rate_hz: float) -> float | None:
    """Rate in Hz -> interval in s; 0 means the stream is off (None)."""
    if not math.isfinite(rate_hz) or rate_hz < 0:
        raise ValueError(f"a stream rate must be a finite number >= 0 Hz, got {rate_hz!r}")
    return None if rate_hz == 0 else 1.0 / rate_hz


class StreamSchedule:
    """Intervals and due times of the periodic streams of one connection.

    ``default_rates_hz`` maps message id -> default rate (0 = off by default); it also defines
    which ids this schedule knows. ``sample_period_s`` (None while unknown) clamps the intervals
    of the ``sample_driven`` ids (by default the registry's sample-driven rows),
    ``min_clock_interval_s`` (s) those of the others.
    """

    def __init__(
        self,
        default_rates_hz: dict[int, float],
        sample_period_s: float | None = None,
        sample_driven: frozenset[int] = SAMPLE_DRIVEN,
        min_clock_interval_s: float = 0.0,
    ):
        self._streams: dict[int, _StreamState] = {}
        for msg_id, rate_hz in default_rates_hz.items():
            interval = interval_from_rate(rate_hz)
            self._streams[msg_id] = _StreamState(
                default_interval_s=interval,
                requested_interval_s=interval,
                sample_driven=msg_id in sample_driven,
            )
        self._sample_period_s = sample_period_s
        self._min_clock_interval_s = min_clock_interval_s
        self._group_ids: dict[bool, tuple[int, ...]] = {
            group: tuple(i for i, st in self._streams.items() if st.sample_driven is group)
            for group in (True, False)
        }
        """Ids of the sample-driven (True) and clock-driven (False) streams, in the order of
        ``default_rates_hz``."""
        self._quiet: dict[bool, tuple[float, float]] = {True: _NEVER_QUIET, False: _NEVER_QUIET}
        """Per group, [start, end) in s of the times at which none of its streams is due."""

    def knows(self, msg_id: int) -> bool:
        return msg_id in self._streams

    @property
    def sample_period_s(self) -> float | None:
        return self._sample_period_s

    def set_sample_period(self, period_s: float | None) -> None:
        """The device's sample period (s); sample-driven intervals are clamped to it."""
        if period_s is not None and not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(
                f"sample period must be a positive number of seconds, got {period_s!r}"
            )
        self._sample_period_s = period_s
        self._invalidate()

    def interval_s(self, msg_id: int) -> float | None:
        """The interval actually used (after clamping), or None when the stream is stopped."""
        state = self._streams[msg_id]
        interval = state.requested_interval_s
        if interval is None:
            return None
        if state.sample_driven:
            if self._sample_period_s is not None:
                interval = max(interval, self._sample_period_s)
        else:
            interval = max(interval, self._min_clock_interval_s)
        return interval

    def interval_us(self, msg_id: int) -> int:
        """As MESSAGE_INTERVAL reports it: -1 stopped, 0 not available, else microseconds."""
        if msg_id not in self._streams:
            return 0
        interval = self.interval_s(msg_id)
        if interval is None:
            return -1
        return max(1, min(2**31 - 1, round(interval * 1e6)))

    def set_interval(self, msg_id: int, interval_s: float | None) -> None:
        """Request an interval (s), None to stop; the next check sends at once."""
        if interval_s is not None and not (math.isfinite(interval_s) and interval_s > 0):
            raise ValueError(
                f"a stream interval must be a positive number of seconds, got {interval_s!r}"
            )
        state = self._streams[msg_id]
        state.requested_interval_s = interval_s
        state.next_due_s = None
        self._invalidate()

    def set_dormant(self, msg_id: int, dormant: bool) -> None:
        """Put the stream to sleep (never due, its interval kept) or wake it (due at the next
        check). Setting the state it already has changes nothing."""
        state = self._streams[msg_id]
        if state.dormant is dormant:
            return
        state.dormant = dormant
        state.next_due_s = None
        self._invalidate()

    def dormant(self, msg_id: int) -> bool:
        return self._streams[msg_id].dormant

    def reset_to_default(self, msg_id: int) -> None:
        self.set_interval(msg_id, self._streams[msg_id].default_interval_s)

    def set_default_rates(self, default_rates_hz: dict[int, float]) -> None:
        """New default rates (Hz, 0 = off) for the ids this schedule knows. A stream still at
        its old default moves to the new one at once; one a ground station set keeps its
        interval (and gets the new default when it asks for the default again)."""
        for msg_id, rate_hz in default_rates_hz.items():
            state = self._streams.get(msg_id)
            if state is None:
                continue
            interval = interval_from_rate(rate_hz)
            at_default = state.requested_interval_s == state.default_interval_s
            state.default_interval_s = interval
            if at_default and state.requested_interval_s != interval:
                state.requested_interval_s = interval
                state.next_due_s = None
                self._invalidate()

    def set_group_rate(self, msg_ids: Iterable[int], rate_hz: float | None) -> None:
        """REQUEST_DATA_STREAM semantics: a rate in Hz, 0 to stop, None for the defaults."""
        for msg_id in msg_ids:
            if msg_id not in self._streams:
                continue
            if rate_hz is None:
                self.reset_to_default(msg_id)
            else:
                self.set_interval(msg_id, interval_from_rate(rate_hz))

    def due_ids(self, now_s: float, sample_driven: bool) -> tuple[int, ...]:
        """The sample-driven (or clock-driven) ids due at ``now_s``, in the order of
        ``default_rates_hz``; advances their due times. The same answer as asking ``due`` of
        each, without asking any while ``now_s`` is inside the group's quiet window."""
        start_s, end_s = self._quiet[sample_driven]
        if start_s <= now_s < end_s:
            return ()
        due = tuple(i for i in self._group_ids[sample_driven] if self._due(i, now_s))
        self._quiet[sample_driven] = self._quiet_window(sample_driven)
        return due

    def quiet_until_s(self, sample_driven: bool = True) -> float:
        """Until when (a sample stamp, or the clock for the clock-driven group, s) none of
        the group's streams is due, as the last check left it; -inf when that is not known
        (a stream never checked, one with every sample, a change since) or the window has
        not begun. The read loop may sleep until shortly before it."""
        start_s, end_s = self._quiet[sample_driven]
        return end_s if start_s < end_s else -math.inf

    def _quiet_window(self, sample_driven: bool) -> tuple[float, float]:
        """[start, end) in s in which no stream of the group is due, given the due times now.

        A stream is not due while ``tolerance < next_due - now <= interval + tolerance`` (see
        ``_due``), i.e. for ``now`` in [next_due - interval - tolerance, next_due - tolerance);
        one never checked, or sent with every sample, is due at any time."""
        start_s, end_s = -math.inf, math.inf
        for msg_id in self._group_ids[sample_driven]:
            interval = self.interval_s(msg_id)
            if interval is None or self._streams[msg_id].dormant:
                continue  # stopped or dormant: never due
            next_due_s = self._streams[msg_id].next_due_s
            if next_due_s is None:
                return _NEVER_QUIET
            tolerance = _EPSILON_S
            if sample_driven and self._sample_period_s is not None:
                tolerance = 0.5 * self._sample_period_s
                if interval <= self._sample_period_s + _EPSILON_S:
                    return _NEVER_QUIET
            start_s = max(start_s, next_due_s - interval - tolerance)
            end_s = min(end_s, next_due_s - tolerance)
        return start_s + _QUIET_MARGIN_S, end_s - _QUIET_MARGIN_S

    def _invalidate(self) -> None:
        """An interval, due time or the sample period changed: ask every stream next time."""
        self._quiet[True] = _NEVER_QUIET
        self._quiet[False] = _NEVER_QUIET

    def due(self, msg_id: int, now_s: float) -> bool:
        """True when ``msg_id`` should be sent at ``now_s``; advances its due time if so."""
        self._quiet[self._streams[msg_id].sample_driven] = _NEVER_QUIET
        return self._due(msg_id, now_s)

    def _due(self, msg_id: int, now_s: float) -> bool:
        state = self._streams[msg_id]
        interval = self.interval_s(msg_id)
        if interval is None or state.dormant:
            return False
        if state.next_due_s is None:
            state.next_due_s = now_s + interval
            return True
        tolerance = _EPSILON_S
        if state.sample_driven and self._sample_period_s is not None:
            tolerance = 0.5 * self._sample_period_s
            if interval <= self._sample_period_s + _EPSILON_S:
                # Every sample: sent with each one, however its stamp jitters (the time base
                # may stamp a sample a little early when a prompt arrival lowers its offset).
                state.next_due_s = now_s + interval
                return True
        early_s = state.next_due_s - now_s
        if tolerance < early_s <= interval + tolerance:
            return False
        if early_s > interval + tolerance or -early_s > interval:
            # The clock went back (a restarted replay) or the stream is more than one interval
            # late (a gap in the samples): start a new phase here.
            state.next_due_s = now_s + interval
        else:
            state.next_due_s += interval
        return True
