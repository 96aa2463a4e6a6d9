"""A thread-safe MAVLink link to the bridge (or any MAVLink vehicle) for the terminal UI.

The TUI talks to the bridge only over MAVLink, like any ground station, so every screen also
works against a bridge on another machine, and what it shows can be checked with QGroundControl
or MAVProxy. ``MavlinkClient`` opens one pymavlink connection and reads every message in a
background thread (nothing is thrown away while waiting for something else, unlike
``recv_match(type=...)`` loops) into a ``tui.telemetry.Telemetry``, STATUSTEXT lines and
command results into a ``tui.event_log.EventLog``. Screens read them with ``snapshot()`` and
``log_since()`` from the UI thread; sending (commands, the client's own GCS heartbeat) is
serialised with reading by one lock.
"""

from __future__ import annotations

import contextlib
import select
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from bridge.mavlink.connection import open_connection, read_pending
from tui.commands import (
    MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
    REBOOT_ACTION_REBOOT,
    CommandTracker,
    PendingCommand,
    command_long_params,
    send_command_long,
)
from tui.event_log import ORIGIN_MONITOR, ORIGIN_VEHICLE, EventLog, LogEntry
from tui.heartbeat import MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE, MAV_TYPE_GCS, GcsHeartbeatTimer
from tui.mavlink_names import SEVERITY_WARNING
from tui.settings import DEFAULT_CLIENT_SETTINGS, DEFAULT_URL, ClientSettings
from tui.statustext import StatustextAssembler
from tui.telemetry import LinkSnapshot, Telemetry

__all__ = ["MavlinkClient"]


class MavlinkClient:
    """One MAVLink connection read in a background thread. See the module docstring.

    ``url`` is a pymavlink connection string (``udpin:HOST:PORT`` listens where a bridge sends;
    ``udpout:``, ``tcp:`` and serial devices work too). ``clock`` returns monotonic seconds;
    inject one only for tests of the bookkeeping. Use as a context manager or call ``start``
    and ``close``.
    """

    def __init__(
        self,
        url: str = DEFAULT_URL,
        settings: ClientSettings = DEFAULT_CLIENT_SETTINGS,
        clock: Callable[[], float] = time.monotonic,
    ):
        self._url = url
        self._settings = settings
        self._clock = clock
        self._conn: Any = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._io_lock = threading.Lock()
        """Held while the connection is read or written (pymavlink is not thread-safe)."""
        self._lock = threading.Lock()
        """Held while the state below is read or changed."""
        self._log = EventLog(settings.log_size)
        self._telemetry = Telemetry(settings, self._log)
        self._texts = StatustextAssembler(settings.statustext_timeout_s)
        self._commands = CommandTracker(settings, self._log)
        self._gcs_heartbeat = GcsHeartbeatTimer(settings.heartbeat_rate_hz)

    @property
    def url(self) -> str:
        return self._url

    @property
    def settings(self) -> ClientSettings:
        return self._settings

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        """Open the connection and start the reader thread; raises ``EndpointError`` (bad
        connection string, busy port, missing device) with a message saying what to fix.
        Starting a running client does nothing."""
        if self.running:
            return
        self._conn = open_connection(
            self._url, self._settings.system_id, self._settings.component_id
        )
        self._stop.clear()
        self._thread = threading.Thread(
            target=self._run, name=f"mavlink-client {self._url}", daemon=True
        )
        self._thread.start()

    def close(self) -> None:
        """Stop the reader thread and close the connection. Safe to call twice."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._conn is not None:
            with self._io_lock:
                with contextlib.suppress(OSError):
                    self._conn.close()
                self._conn = None

    def __enter__(self) -> MavlinkClient:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # reading the state (any thread)

    def snapshot(self) -> LinkSnapshot:
        now = self._clock()
        with self._lock:
            return self._telemetry.snapshot(self._url, self.running, now)

    def latest(self, kind: str) -> Any | None:
        """The latest message of type ``kind`` (e.g. "ATTITUDE"), or None."""
        with self._lock:
            return self._telemetry.latest(kind)

    def log_since(self, index: int = 0) -> list[LogEntry]:
        """Log entries with ``entry.index >= index`` still in the (bounded) log, oldest first."""
        with self._lock:
            return self._log.since(index)

    def note(self, severity: int, text: str) -> None:
        """Add a line of the monitor's own to the log (e.g. a screen's explanation)."""
        with self._lock:
            self._log.append(severity, text, ORIGIN_MONITOR)

    # commands (any thread)

    def send_command(self, label: str, command: int, params: Sequence[float] = ()) -> bool:
        """Send COMMAND_LONG ``command`` to the vehicle; its COMMAND_ACK (or the lack of one
        after the retries) is logged as "``label``: RESULT". Returns False, and logs why, when
        there is no vehicle to send to yet or the link is closed."""
        values = command_long_params(params)
        with self._lock:
            target = self._telemetry.heartbeat.vehicle
            if target is None or self._conn is None:
                why = (
                    "the link is closed"
                    if self._conn is None
                    else "no bridge heartbeat yet, so there is nobody to send it to"
                )
                self._log.append(SEVERITY_WARNING, f"{label}: not sent: {why}", ORIGIN_MONITOR)
                return False
            pending = self._commands.start(label, command, values, target, self._clock())
        self._send_command_long(pending, confirmation=0)
        return True

    def request_reset(self) -> bool:
        """The 2015 report's ``reset``: MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN with param1 = 1, which
        makes the bridge restart its estimator and zero the position."""
        return self.send_command(
            "reset", MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (float(REBOOT_ACTION_REBOOT),)
        )

    # the reader thread

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._wait_readable(self._settings.poll_interval_s)
                with self._io_lock:
                    if self._conn is None:
                        return
                    result = read_pending(self._conn)
                now = self._clock()
                with self._lock:
                    self._telemetry.bad_packets += result.bad_packets
                    if result.errors:
                        self._telemetry.receive_errors += len(result.errors)
                        self._log.error(f"reading {self._url}: {result.errors[0]}")
                    for msg in result.messages:
                        self._dispatch(msg, now)
                    for severity, text in self._texts.expire(now):
                        self._log.append(severity, text, ORIGIN_VEHICLE)
                    resend = self._commands.due(now)
                    self._telemetry.heartbeat.check(now)
                for pending, confirmation in resend:
                    self._send_command_long(pending, confirmation)
                if self._gcs_heartbeat.due(now):
                    self._send(
                        lambda mav: mav.heartbeat_send(
                            MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE
                        )
                    )
            except Exception as exc:  # keep reading: the screens show the error instead
                with self._lock:
                    self._log.error(f"MAVLink client on {self._url}: {exc!r}")
                self._stop.wait(self._settings.poll_interval_s)

    def _wait_readable(self, timeout_s: float) -> None:
        fd = getattr(self._conn, "fd", None)
        if fd is None:
            self._stop.wait(timeout_s)
            return
        try:
            select.select([fd], [], [], timeout_s)
        except (OSError, ValueError):
            self._stop.wait(timeout_s)

    def _dispatch(self, msg: Any, now: float) -> None:
        """Route one message (state lock held)."""
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if source == self._settings.identity:
            return  # our own packets looped back
        self._telemetry.record(msg, source, now)
        kind = msg.get_type()
        if kind == "STATUSTEXT":
            for severity, text in self._texts.add_message(msg, source, now):
                self._log.append(severity, text, ORIGIN_VEHICLE)
        elif kind == "COMMAND_ACK":
            self._commands.acknowledged(msg, source, now)

    def _send_command_long(self, pending: PendingCommand, confirmation: int) -> None:
        self._send(lambda mav: send_command_long(mav, pending, confirmation))

    def _send(self, write: Callable[[Any], None]) -> None:
        with self._io_lock:
            if self._conn is None:
                return
            try:
                write(self._conn.mav)
            except OSError as exc:
                with self._lock:
                    self._log.error(f"sending on {self._url}: {exc.strerror or exc}")
