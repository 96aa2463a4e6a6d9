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

import collections
import contextlib
import math
import select
import threading
import time
from collections.abc import Callable, Hashable, Sequence
from typing import Any

from bridge.mavlink.connection import open_connection
from bridge.mavlink.signing import SigningKey, sign_connection
from tui.commands import (
    MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
    MAV_RESULT_ACCEPTED,
    REBOOT_ACTION_REBOOT,
    CommandTracker,
    PendingCommand,
    command_long_params,
    send_command_long,
)
from tui.event_log import ORIGIN_MONITOR, ORIGIN_VEHICLE, EventLog, LogEntry
from tui.heartbeat import MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE, MAV_TYPE_GCS, GcsHeartbeatTimer
from tui.link_reader import read_with_sources
from tui.mavlink_names import SEVERITY_WARNING
from tui.settings import DEFAULT_CLIENT_SETTINGS, DEFAULT_URL, ClientSettings
from tui.statustext import StatustextAssembler
from tui.stream_rates import (
    MAV_CMD_GET_MESSAGE_INTERVAL,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    describe_rate,
    interval_param_us,
    message_id,
    message_name,
)
from tui.telemetry import LinkSnapshot, Telemetry

__all__ = ["MavlinkClient", "MessageQueue"]


class MessageQueue:
    """Messages of chosen types, in arrival order, for one reader (a screen or a tracker).

    Filled by the client's reader thread and drained by the UI thread; bounded, so a screen that
    stops draining loses only the oldest (``dropped`` counts them)."""

    def __init__(self, types: frozenset[str], size: int) -> None:
        self.types = types
        self._items: collections.deque[Any] = collections.deque(maxlen=size)
        self._lock = threading.Lock()
        self.dropped = 0

    def put(self, msg: Any) -> None:
        with self._lock:
            if len(self._items) == self._items.maxlen:
                self.dropped += 1
            self._items.append(msg)

    def drain(self) -> list[Any]:
        """Every message queued since the last drain, oldest first."""
        with self._lock:
            items = list(self._items)
            self._items.clear()
            return items


class MavlinkClient:
    """One MAVLink connection read in a background thread. See the module docstring.

    ``url`` is a pymavlink connection string (``udpin:HOST:PORT`` listens where a bridge sends;
    ``udpout:``, ``tcp:`` and serial devices work too). ``clock`` returns monotonic seconds and
    ``wall_clock`` UNIX seconds (the log's time of day); inject them only for tests and replays
    (with ``receive``). Use as a context manager or call ``start``
    and ``close``.
    """

    def __init__(
        self,
        url: str = DEFAULT_URL,
        settings: ClientSettings = DEFAULT_CLIENT_SETTINGS,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        signing_key: SigningKey | None = None,
    ):
        self._signing_key = signing_key
        """Signs what the TUI sends, for a bridge with MAVLink 2 signing on."""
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
        self._log = EventLog(settings.log_size, wall_clock)
        self._telemetry = Telemetry(settings, self._log, clock())
        self._texts = StatustextAssembler(settings.statustext_timeout_s)
        self._commands = CommandTracker(settings, self._log)
        self._gcs_heartbeat = GcsHeartbeatTimer(settings.heartbeat_rate_hz)
        self._queues: list[MessageQueue] = []

    @property
    def url(self) -> str:
        return self._url

    @property
    def settings(self) -> ClientSettings:
        return self._settings

    def now(self) -> float:
        """The client's clock (monotonic seconds): screens time their own waits on it, so a
        screen fed recorded or seeded data sees one consistent time."""
        return self._clock()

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
        if self._signing_key is not None:
            sign_connection(self._conn, self._signing_key)
        self._stop.clear()
        with self._lock:
            self._telemetry.heartbeat.started(self._clock())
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

    def subscribe(self, types: Sequence[str], size: int = 1000) -> MessageQueue:
        """A queue that gets every message of ``types`` (pymavlink type names, e.g.
        "MAG_CAL_PROGRESS") from the bridge from now on; ``unsubscribe`` it when done."""
        queue = MessageQueue(frozenset(types), size)
        with self._lock:
            self._queues.append(queue)
        return queue

    def unsubscribe(self, queue: MessageQueue) -> None:
        with self._lock:
            if queue in self._queues:
                self._queues.remove(queue)

    @property
    def vehicle(self) -> tuple[int, int] | None:
        """(system, component) of the bridge, from its HEARTBEAT; None before the first."""
        with self._lock:
            return self._telemetry.heartbeat.vehicle

    # commands (any thread)

    def send_message(self, write: Callable[[Any], None]) -> bool:
        """Send what ``write(mav)`` sends (e.g. ``lambda mav: mav.param_set_send(...)``), with
        nothing tracked: for messages that are not commands (PARAM_*, COMMAND_ACK
        confirmations). False when the link is closed."""
        if self._conn is None:
            return False
        self._send(write)
        return True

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

    def set_message_rate(self, message: str | int, rate_hz: float | None) -> bool:
        """Ask the bridge to send ``message`` (a type name such as "ATTITUDE", or its id) at
        ``rate_hz``: > 0 that rate, 0 not at all, None its default rate again
        (MAV_CMD_SET_MESSAGE_INTERVAL). The COMMAND_ACK is logged as "rate NAME X Hz: RESULT";
        once ACCEPTED the client asks for the interval back (``request_message_interval``), so
        ``snapshot().message_intervals_us`` shows what the bridge really does. Raises
        ValueError for an unknown message or a negative rate; returns as ``send_command``.
        One rate change is followed at a time: a second before the first's answer replaces it."""
        msg_id = message_id(message)
        interval_us = interval_param_us(rate_hz)
        label = f"rate {message_name(msg_id)} {describe_rate(rate_hz)}"
        return self.send_command(label, MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, interval_us))

    def request_message_interval(self, message: str | int) -> bool:
        """Ask the bridge how often it sends ``message`` (MAV_CMD_GET_MESSAGE_INTERVAL, not
        tracked or logged); its MESSAGE_INTERVAL answer lands in
        ``snapshot().message_intervals_us``. False when there is no vehicle yet or the link is
        closed. Raises ValueError for an unknown message."""
        msg_id = message_id(message)
        target = self.vehicle
        if target is None or self._conn is None:
            return False
        system, component = target
        return self.send_message(
            lambda mav: mav.command_long_send(
                system, component, MAV_CMD_GET_MESSAGE_INTERVAL, 0, msg_id, 0, 0, 0, 0, 0, 0
            )
        )

    def request_reset(self) -> bool:
        """The 2015 report's ``reset``: MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN with param1 = 1, which
        makes the bridge restart its estimator and zero the position."""
        return self.send_command(
            "reset", MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (float(REBOOT_ACTION_REBOOT),)
        )

    # the reader thread

    def receive(self, messages: Sequence[Any], address: Hashable | None = None) -> None:
        """Take decoded messages as if they had just arrived from ``address`` (now on the
        client's clock), without a connection: to show a recording in the UI, and for seeded
        screens in tests (with an injected clock, the screen is then the same every run)."""
        now = self._clock()
        with self._lock:
            for msg in messages:
                self._dispatch(msg, address, now, [])
            self._telemetry.check(now)

    def _run(self) -> None:
        min_interval_s = self._settings.min_read_interval_s
        last_read_s = -math.inf
        while not self._stop.is_set():
            try:
                # Batch: what arrives within min_interval_s of the last drain waits for the
                # next one, so a fast stream costs one wake-up per interval, not per burst.
                idle_s = min_interval_s - (time.monotonic() - last_read_s)
                if idle_s > 0 and self._stop.wait(idle_s):
                    return
                self._wait_readable(self._settings.poll_interval_s)
                read_s = time.monotonic()
                with self._io_lock:
                    if self._conn is None:
                        return
                    result = read_with_sources(self._conn)
                last_read_s = read_s if result.messages else -math.inf  # idle: no batching
                now = self._clock()
                follow_ups: list[Callable[[Any], None]] = []
                with self._lock:
                    self._telemetry.bad_packets += result.bad_packets
                    if result.errors:
                        self._telemetry.receive_errors += len(result.errors)
                        self._log.error(f"reading {self._url}: {result.errors[0]}")
                    for msg, address in zip(result.messages, result.addresses, strict=True):
                        self._dispatch(msg, address, now, follow_ups)
                    for severity, text in self._texts.expire(now):
                        self._log.append(severity, text, ORIGIN_VEHICLE)
                    resend = self._commands.due(now)
                    self._telemetry.check(now)
                for write in follow_ups:
                    self._send(write)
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

    def _dispatch(
        self,
        msg: Any,
        address: Hashable | None,
        now: float,
        follow_ups: list[Callable[[Any], None]],
    ) -> None:
        """Route one message (state lock held); what must be sent in answer goes to
        ``follow_ups``, sent once the lock is released."""
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if source == self._settings.identity:
            return  # our own packets looped back
        self._telemetry.record(msg, source, now, address)
        kind = msg.get_type()
        for queue in self._queues:
            if kind in queue.types:
                queue.put(msg)
        if kind == "STATUSTEXT":
            for severity, text in self._texts.add_message(msg, source, now):
                self._log.append(severity, text, ORIGIN_VEHICLE)
        elif kind == "COMMAND_ACK":
            finished = self._commands.acknowledged(msg, source, now)
            if finished is not None:
                pending, result = finished
                if (
                    pending.command == MAV_CMD_SET_MESSAGE_INTERVAL
                    and result == MAV_RESULT_ACCEPTED
                ):
                    follow_ups.append(_get_interval_writer(pending.target, pending.params[0]))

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


def _get_interval_writer(target: tuple[int, int], msg_id: float) -> Callable[[Any], None]:
    """A writer of GET_MESSAGE_INTERVAL for ``msg_id`` to ``target`` (system, component)."""
    system, component = target

    def write(mav: Any) -> None:
        mav.command_long_send(
            system, component, MAV_CMD_GET_MESSAGE_INTERVAL, 0, msg_id, 0, 0, 0, 0, 0, 0
        )

    return write
