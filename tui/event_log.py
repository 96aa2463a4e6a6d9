"""The client's bounded log: STATUSTEXT lines from the vehicle and the monitor's own notes."""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from tui.mavlink_names import SEVERITY_ERROR

ORIGIN_VEHICLE = "vehicle"
ORIGIN_MONITOR = "monitor"


@dataclass(frozen=True)
class LogEntry:
    """One line of the client's log.

    ``index`` increases by one per entry (``log_since`` pages on it); ``wall_time`` is UNIX
    seconds; ``severity`` a MAV_SEVERITY (0 EMERGENCY .. 7 DEBUG); ``origin`` "vehicle" for a
    STATUSTEXT, "monitor" for what the client itself reports (command results, link problems).
    """

    index: int
    wall_time: float
    severity: int
    text: str
    origin: str


class EventLog:
    """The newest ``size`` entries, numbered from 0 so a reader can page with ``since``.

    Not thread-safe: the client calls it with its state lock held. ``last_error`` is the latest
    error reported with ``error``; a repeat of the same error is not logged again, so a link
    that keeps failing the same way does not flood the log.
    """

    def __init__(self, size: int, wall_clock: Callable[[], float] = time.time):
        """``wall_clock``: UNIX seconds for the entries' time of day (injected by tests)."""
        self._wall_clock = wall_clock
        self._entries: deque[LogEntry] = deque(maxlen=size)
        self._next_index = 0
        self.last_error: str | None = None

    def append(self, severity: int, text: str, origin: str = ORIGIN_MONITOR) -> None:
        self._entries.append(LogEntry(self._next_index, self._wall_clock(), severity, text, origin))
        self._next_index += 1

    def error(self, text: str) -> None:
        """Log an error of the monitor's own unless it repeats the last one."""
        if text != self.last_error:
            self.append(SEVERITY_ERROR, text, ORIGIN_MONITOR)
        self.last_error = text

    def since(self, index: int) -> list[LogEntry]:
        """Entries with ``entry.index >= index`` still kept, oldest first."""
        return [entry for entry in self._entries if entry.index >= index]
