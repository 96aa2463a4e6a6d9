"""Who the TUI's MAVLink client is, where it listens by default, and its timing settings."""

from __future__ import annotations

import math
from dataclasses import dataclass

DEFAULT_URL = "udpin:127.0.0.1:14550"
"""Listen where the bridge sends by default (its default output is udpout:127.0.0.1:14550)."""


@dataclass(frozen=True)
class ClientSettings:
    """Who the client is and how it measures.

    ``system_id``/``component_id`` are the client's own identity (255/190: a ground station, as
    MAVProxy and QGroundControl use). ``rate_window_s`` is the sliding window of the receive rates
    (seconds; a stream needs at least two messages in it to have a rate, so keep it above two
    periods of the slowest stream: HEARTBEAT is 1 Hz). ``heartbeat_rate_hz`` is the client's own
    GCS HEARTBEAT (0 = none). ``heartbeat_timeout_s``: the vehicle counts as lost when its last
    HEARTBEAT is older. ``command_timeout_s``/``command_attempts``: a command without a
    COMMAND_ACK is resent (confirmation + 1) after the timeout, at most ``command_attempts`` times
    in all; once the vehicle answers IN_PROGRESS it is not resent, and its final answer is awaited
    for ``command_in_progress_timeout_s`` after the last IN_PROGRESS (a calibration can take a
    minute). ``statustext_timeout_s``: an unfinished chunked STATUSTEXT is logged as it is after
    this long. ``log_size`` bounds the log (entries). ``poll_interval_s`` is the longest the
    reader thread sleeps waiting for input (it bounds how late timers fire).
    ``min_read_interval_s`` is the shortest time between two drains of the connection: messages
    that arrive in between wait (at most this long) and are read in one go, so fast streams
    cost one wake-up per interval instead of one per burst.

    The link checks: ``packet_loss_window_s`` is the window of the packet loss (seconds).
    ``restart_tolerance_ms``: a sender's time_boot_ms going back by more than this (ms) is a
    restart (less is taken for packets reordered on the way). ``restart_confirm_s``: the restart
    counts once the old clock has not come back for this long (seconds); two senders with the
    same ids interleave their clocks within milliseconds instead. ``duplicate_hold_s``: a second
    sender with the vehicle's ids stays flagged until it has given no sign for this long.
    """

    system_id: int = 255
    component_id: int = 190
    rate_window_s: float = 3.0
    heartbeat_rate_hz: float = 1.0
    heartbeat_timeout_s: float = 3.0
    command_timeout_s: float = 1.0
    command_attempts: int = 3
    command_in_progress_timeout_s: float = 120.0
    statustext_timeout_s: float = 2.0
    log_size: int = 500
    poll_interval_s: float = 0.05
    min_read_interval_s: float = 0.05
    packet_loss_window_s: float = 5.0
    restart_tolerance_ms: int = 250
    restart_confirm_s: float = 1.0
    duplicate_hold_s: float = 5.0

    def __post_init__(self) -> None:
        for name in ("system_id", "component_id"):
            value = getattr(self, name)
            if not (1 <= value <= 255):
                raise ValueError(f"{name} must be 1..255, got {value}")
        for name in (
            "rate_window_s",
            "heartbeat_timeout_s",
            "command_timeout_s",
            "command_in_progress_timeout_s",
            "statustext_timeout_s",
            "poll_interval_s",
            "packet_loss_window_s",
            "restart_confirm_s",
            "duplicate_hold_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")
        if not (math.isfinite(self.heartbeat_rate_hz) and self.heartbeat_rate_hz >= 0):
            raise ValueError(
                f"heartbeat_rate_hz must be a finite rate >= 0 Hz (0 = off), "
                f"got {self.heartbeat_rate_hz!r}"
            )
        if not (math.isfinite(self.min_read_interval_s) and self.min_read_interval_s >= 0):
            raise ValueError(
                f"min_read_interval_s must be a finite number of seconds >= 0, "
                f"got {self.min_read_interval_s!r}"
            )
        if self.restart_tolerance_ms < 0:
            raise ValueError(
                f"restart_tolerance_ms must be >= 0 ms, got {self.restart_tolerance_ms}"
            )
        if self.command_attempts < 1:
            raise ValueError(f"command_attempts must be >= 1, got {self.command_attempts}")
        if self.log_size < 1:
            raise ValueError(f"log_size must be >= 1 entry, got {self.log_size}")

    @property
    def identity(self) -> tuple[int, int]:
        """(system, component) the client sends as; its own packets looped back carry it."""
        return self.system_id, self.component_id


DEFAULT_CLIENT_SETTINGS = ClientSettings()
