"""HEARTBEAT both ways: which vehicle the client follows and whether it is lost, and when the
client's own ground-station HEARTBEAT is due.

The vehicle is the sender of the latest non-GCS HEARTBEAT (a second ground station on the same
link is not a vehicle); commands go to it. Changes (first heartbeat, another sender, lost, back)
are logged once each, not on every message.
"""

from __future__ import annotations

import math
from typing import Any

from tui.event_log import EventLog
from tui.mavlink_names import SEVERITY_INFO, SEVERITY_WARNING

MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4


class HeartbeatWatch:
    """The followed vehicle and the time (monotonic seconds) of its latest HEARTBEAT.

    Not thread-safe: the client calls it with its state lock held.
    """

    def __init__(self, timeout_s: float, log: EventLog, start_s: float = 0.0):
        self._timeout_s = timeout_s
        self._log = log
        self.vehicle: tuple[int, int] | None = None
        """(system, component) of the latest non-GCS HEARTBEAT's sender; None before one."""
        self._heartbeat_s: float | None = None
        self._lost_logged = False
        self._start_s = start_s
        self._connected_s = start_s
        """When heartbeats started (again): the first one, or the first after a loss."""

    def seen(self, msg: Any, source: tuple[int, int], now_s: float) -> None:
        """Take a HEARTBEAT from ``source`` received at ``now_s``."""
        if msg.type == MAV_TYPE_GCS:
            return
        self.check(now_s)  # a loss not logged yet (the timed check runs later) comes first
        if self.vehicle is not None and self.vehicle != source:
            self._log.append(
                SEVERITY_WARNING,
                f"heartbeat now from {source[0]}/{source[1]} "
                f"(was {self.vehicle[0]}/{self.vehicle[1]})",
            )
        if self.vehicle is None or self._lost_logged:
            self._log.append(SEVERITY_INFO, f"bridge heartbeat from {source[0]}/{source[1]}")
        if self.vehicle is None or self.lost(now_s):
            self._connected_s = now_s
        self.vehicle = source
        self._heartbeat_s = now_s
        self._lost_logged = False

    def age_s(self, now_s: float) -> float | None:
        """Seconds since the vehicle's latest HEARTBEAT; None before the first."""
        return None if self._heartbeat_s is None else now_s - self._heartbeat_s

    def lost(self, now_s: float) -> bool:
        age = self.age_s(now_s)
        return age is not None and age > self._timeout_s

    def started(self, now_s: float) -> None:
        """The client started listening at ``now_s``: "waiting" counts from here."""
        self._start_s = now_s
        if self._heartbeat_s is None:
            self._connected_s = now_s

    def state(self, now_s: float) -> tuple[str, float]:
        """(link state, seconds in it): "waiting" since the client started until the first
        HEARTBEAT, "connected" since the first one (or the first after a loss), "lost" since
        the moment the latest became overdue (its arrival + the timeout)."""
        if self._heartbeat_s is None:
            return "waiting", max(0.0, now_s - self._start_s)
        if self.lost(now_s):
            return "lost", max(0.0, now_s - (self._heartbeat_s + self._timeout_s))
        return "connected", max(0.0, now_s - self._connected_s)

    def check(self, now_s: float) -> None:
        """Log the loss of the vehicle's HEARTBEAT once, when it becomes overdue."""
        age = self.age_s(now_s)
        if age is None or self._lost_logged:
            return
        if age > self._timeout_s:
            self._lost_logged = True
            self._log.append(SEVERITY_WARNING, f"bridge heartbeat lost ({age:.1f} s without one)")


class GcsHeartbeatTimer:
    """When the client's own GCS HEARTBEAT is due, at ``rate_hz`` (0 = never).

    A peer that listens (a bridge output ``udpin:HOST:PORT``) learns where the client is only
    from a packet the client sends, and vehicles judge a ground station present by its HEARTBEAT.
    """

    def __init__(self, rate_hz: float):
        self._rate_hz = rate_hz
        self._next_s = -math.inf

    def due(self, now_s: float) -> bool:
        """True (and the next one scheduled) when a HEARTBEAT should be sent at ``now_s``."""
        if self._rate_hz <= 0 or now_s < self._next_s:
            return False
        self._next_s = now_s + 1.0 / self._rate_hz
        return True
