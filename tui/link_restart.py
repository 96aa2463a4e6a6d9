"""Noticing a bridge restart: its clock (time_boot_ms) going back.

The bridge stamps its messages with milliseconds since it started, so a restarted bridge sends
small stamps again. The clock is followed per sender and message type, because one sender may
stamp its streams from different clocks (the bridge stamps sample-driven messages with the
sample's time, timer-driven ones with its own clock). Only messages whose ``time_boot_ms`` is
the sender's boot time are used (``BOOT_TIME_TYPES``).

A step back is not taken as a restart at once: two senders with the same ids on one link (two
bridges) make the stamps jump back and forth. So a step back opens a candidate, which becomes a
restart once the old clock has not come back for ``confirm_s``; if it does come back (the stamp
jumps forward by more than the time that passed), that is two interleaved clocks
(``interleaving``), not a restart. Steps back of at most ``tolerance_ms`` are packets reordered
on the way.
"""

from __future__ import annotations

from dataclasses import dataclass, field

BOOT_TIME_TYPES = frozenset(
    {"ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "SCALED_IMU", "SYSTEM_TIME"}
)
"""Messages whose ``time_boot_ms`` is the sender's time since it started (common.xml)."""

Source = tuple[int, int]


@dataclass(frozen=True)
class Restart:
    """A restart of ``source`` (system, component): its clock went from ``old_ms`` to ``new_ms``
    (time_boot_ms) in a message of type ``kind``."""

    source: Source
    kind: str
    old_ms: int
    new_ms: int

    def describe(self) -> str:
        return (
            f"bridge {self.source[0]}/{self.source[1]} restarted: its clock went back from "
            f"{self.old_ms / 1000:.1f} s to {self.new_ms / 1000:.1f} s ({self.kind})"
        )


@dataclass
class _Candidate:
    since_s: float
    first: Restart
    old_end_ms: dict[str, int] = field(default_factory=dict)
    """Per message type that stepped back, the stamp the old clock had reached."""


class RestartWatch:
    """Boot clocks per (sender, message type); restarts and interleaved clocks.

    Not thread-safe: the client calls it with its state lock held. Times are monotonic seconds.
    """

    def __init__(self, tolerance_ms: int, confirm_s: float, hold_s: float):
        self._tolerance_ms = tolerance_ms
        self._confirm_s = confirm_s
        self._hold_s = hold_s
        self._last: dict[tuple[Source, str], tuple[int, float]] = {}
        """Per (sender, type): the latest time_boot_ms and when it arrived."""
        self._candidates: dict[Source, _Candidate] = {}
        self._interleaved_s: dict[Source, list[float]] = {}

    def seen(self, source: Source, kind: str, boot_ms: int, now_s: float) -> None:
        """Take the ``time_boot_ms`` of a ``kind`` message from ``source`` received at ``now_s``."""
        key = (source, kind)
        previous = self._last.get(key)
        if previous is None:
            self._last[key] = (boot_ms, now_s)
            return
        last_ms, last_s = previous
        if last_ms - self._tolerance_ms <= boot_ms < last_ms:
            return  # reordered on the way: the clock has not gone back
        self._last[key] = (boot_ms, now_s)
        candidate = self._candidates.get(source)
        if boot_ms + self._tolerance_ms < last_ms:
            if candidate is None:
                restart = Restart(source, kind, last_ms, boot_ms)
                candidate = self._candidates[source] = _Candidate(now_s, restart)
            candidate.old_end_ms.setdefault(kind, last_ms)
        elif (
            candidate is not None
            and kind in candidate.old_end_ms
            and boot_ms - last_ms > (now_s - last_s) * 1000.0 + self._tolerance_ms
        ):
            # Forward faster than time passes: the old clock again, so two senders.
            del self._candidates[source]
            self._interleaved_s.setdefault(source, []).append(now_s)

    def due(self, now_s: float, suppressed: frozenset[Source] = frozenset()) -> list[Restart]:
        """Restarts confirmed by ``now_s``; candidates from ``suppressed`` senders (known to be
        two senders already) are dropped instead."""
        confirmed: list[Restart] = []
        for source, candidate in list(self._candidates.items()):
            if source in suppressed or self._recently_interleaved(source, now_s):
                del self._candidates[source]
            elif now_s - candidate.since_s >= self._confirm_s:
                del self._candidates[source]
                confirmed.append(candidate.first)
        return confirmed

    def interleaving(self, now_s: float) -> list[Source]:
        """Senders whose clocks interleaved at least twice in the last ``hold_s``."""
        found: list[Source] = []
        for source, times in list(self._interleaved_s.items()):
            times[:] = [t for t in times if now_s - t <= self._hold_s]
            if not times:
                del self._interleaved_s[source]
            elif len(times) >= 2:
                found.append(source)
        return found

    def _recently_interleaved(self, source: Source, now_s: float) -> bool:
        times = self._interleaved_s.get(source)
        return times is not None and bool(times) and now_s - times[-1] <= self._hold_s
