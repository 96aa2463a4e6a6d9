"""A thread-safe MAVLink link to the bridge (or any MAVLink vehicle) for the terminal UI.

The TUI talks to the bridge only over MAVLink, like any ground station, so every screen also
works against a bridge on another machine and every walkthrough it offers also works from
QGroundControl or MAVProxy. ``MavlinkClient`` opens one pymavlink connection, reads every message
in a background thread (nothing is thrown away while waiting for something else, unlike
``recv_match(type=...)`` loops) and keeps what the screens show: the latest message of each type,
the latest NAMED_VALUE_FLOAT of each name, receive rates over a sliding window, the time since
the vehicle's last HEARTBEAT, and a log of STATUSTEXT lines and command results. Screens read it
with ``snapshot()`` and ``log_since()`` from the UI thread; sending (commands, the client's own
GCS heartbeat) is serialised with reading by one lock.
"""

from __future__ import annotations

import contextlib
import math
import select
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from bridge.mavlink import mavutil
from bridge.mavlink.connection import EndpointError, open_connection, read_pending

__all__ = [
    "DEFAULT_CLIENT_SETTINGS",
    "DEFAULT_URL",
    "MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN",
    "SEVERITY_ERROR",
    "SEVERITY_INFO",
    "SEVERITY_WARNING",
    "ClientSettings",
    "EndpointError",
    "LinkSnapshot",
    "LogEntry",
    "MavlinkClient",
    "RateMeter",
    "StatustextAssembler",
    "command_name",
    "mav_state_name",
    "result_name",
    "severity_name",
    "statustext_bytes",
]

DEFAULT_URL = "udpin:127.0.0.1:14550"
"""Listen where the bridge sends by default (its default output is udpout:127.0.0.1:14550)."""

MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN = 246
REBOOT_ACTION_REBOOT = 1
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5

SEVERITY_ERROR = 3
SEVERITY_WARNING = 4
SEVERITY_INFO = 6

STATUSTEXT_TEXT_BYTES = 50
"""STATUSTEXT.text is char[50]; a chunk shorter than that is the last of its text."""

_MAVLINK2_MAGIC = 0xFD
_MAVLINK1_MAGIC = 0xFE
_MAVLINK2_HEADER_BYTES = 10
_MAVLINK1_HEADER_BYTES = 6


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
    in all. ``statustext_timeout_s``: an unfinished chunked STATUSTEXT is logged as it is after
    this long. ``log_size`` bounds the log (entries). ``poll_interval_s`` is the longest the
    reader thread sleeps waiting for input (it bounds how late timers fire).
    """

    system_id: int = 255
    component_id: int = 190
    rate_window_s: float = 3.0
    heartbeat_rate_hz: float = 1.0
    heartbeat_timeout_s: float = 3.0
    command_timeout_s: float = 1.0
    command_attempts: int = 3
    statustext_timeout_s: float = 2.0
    log_size: int = 500
    poll_interval_s: float = 0.05

    def __post_init__(self) -> None:
        for name in ("system_id", "component_id"):
            value = getattr(self, name)
            if not (1 <= value <= 255):
                raise ValueError(f"{name} must be 1..255, got {value}")
        for name in (
            "rate_window_s",
            "heartbeat_timeout_s",
            "command_timeout_s",
            "statustext_timeout_s",
            "poll_interval_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")
        if not (math.isfinite(self.heartbeat_rate_hz) and self.heartbeat_rate_hz >= 0):
            raise ValueError(
                f"heartbeat_rate_hz must be a finite rate >= 0 Hz (0 = off), "
                f"got {self.heartbeat_rate_hz!r}"
            )
        if self.command_attempts < 1:
            raise ValueError(f"command_attempts must be >= 1, got {self.command_attempts}")
        if self.log_size < 1:
            raise ValueError(f"log_size must be >= 1 entry, got {self.log_size}")


DEFAULT_CLIENT_SETTINGS = ClientSettings()


def _enum_name(enum: str, value: int, prefix: str) -> str:
    entry = mavutil.mavlink.enums.get(enum, {}).get(int(value))
    if entry is None or entry.name.endswith("_ENUM_END"):
        return f"{enum} {int(value)}"
    return entry.name.removeprefix(prefix)


def severity_name(severity: int) -> str:
    """MAV_SEVERITY 0..7 as a word (EMERGENCY .. DEBUG)."""
    return _enum_name("MAV_SEVERITY", severity, "MAV_SEVERITY_")


def result_name(result: int) -> str:
    """MAV_RESULT as a word (ACCEPTED, DENIED, ...)."""
    return _enum_name("MAV_RESULT", result, "MAV_RESULT_")


def mav_state_name(state: int) -> str:
    """MAV_STATE (HEARTBEAT.system_status) as a word (BOOT, ACTIVE, CRITICAL, ...)."""
    return _enum_name("MAV_STATE", state, "MAV_STATE_")


def command_name(command: int) -> str:
    """MAV_CMD as its common.xml name without the prefix (PREFLIGHT_REBOOT_SHUTDOWN)."""
    return _enum_name("MAV_CMD", command, "MAV_CMD_")


class RateMeter:
    """The receive rate of one stream over a sliding window of arrival times (seconds).

    With n >= 2 arrivals in the window the rate is (n - 1) / span, where span is the time from
    the first to the last arrival: exact for a periodic stream whatever the phase of ``now``.
    Once the stream is overdue (the time since its last arrival exceeds the mean interval) the
    overdue part is added to the span, so a stream that stops decays smoothly instead of showing
    its old rate until the window empties. Fewer than two arrivals give 0.
    """

    def __init__(self, window_s: float):
        if not (math.isfinite(window_s) and window_s > 0):
            raise ValueError(f"rate window must be a positive number of seconds, got {window_s!r}")
        self._window_s = window_s
        self._times: deque[float] = deque()

    def add(self, time_s: float) -> None:
        self._times.append(time_s)
        self._prune(time_s)

    def rate_hz(self, now_s: float) -> float:
        self._prune(now_s)
        n = len(self._times)
        if n < 2:
            return 0.0
        first, last = self._times[0], self._times[-1]
        seen_s = last - first
        mean_interval_s = seen_s / (n - 1)
        span_s = seen_s + max(0.0, (now_s - last) - mean_interval_s)
        if span_s <= 0.0:
            return 0.0  # a burst with no measurable spread has no rate
        return (n - 1) / span_s

    def _prune(self, now_s: float) -> None:
        start = now_s - self._window_s
        while self._times and self._times[0] < start:
            self._times.popleft()


def statustext_bytes(msg: Any) -> bytes:
    """The raw text bytes of a received STATUSTEXT (up to the first NUL).

    pymavlink decodes ``text`` as ASCII, which mangles the UTF-8 the bridge may send, so the
    bytes are taken from the packet itself when it is available (payload: severity u8, then
    text char[50]; MAVLink 2 may have cut trailing zeros).
    """
    buf = bytes(msg.get_msgbuf() or b"")
    payload = b""
    if len(buf) >= _MAVLINK2_HEADER_BYTES and buf[0] == _MAVLINK2_MAGIC:
        payload = buf[_MAVLINK2_HEADER_BYTES : _MAVLINK2_HEADER_BYTES + buf[1]]
    elif len(buf) >= _MAVLINK1_HEADER_BYTES and buf[0] == _MAVLINK1_MAGIC:
        payload = buf[_MAVLINK1_HEADER_BYTES : _MAVLINK1_HEADER_BYTES + buf[1]]
    if payload:
        return payload[1 : 1 + STATUSTEXT_TEXT_BYTES].split(b"\x00", 1)[0]
    return str(msg.text).encode("utf-8", errors="replace")


@dataclass
class _PendingText:
    severity: int
    chunks: dict[int, bytes]
    started_s: float


class StatustextAssembler:
    """Joins MAVLink 2 STATUSTEXT chunks (same non-zero ``id``, ``chunk_seq`` 0, 1, ...) into
    texts. A chunk shorter than 50 bytes ends its text; a text whose end never comes (a lost
    chunk) is given out as far as it got, marked, after ``timeout_s`` or when a text with
    another id starts from the same sender."""

    def __init__(self, timeout_s: float):
        self._timeout_s = timeout_s
        self._pending: dict[tuple[int, int, int], _PendingText] = {}

    def add(
        self,
        source: tuple[int, int],
        severity: int,
        text_id: int,
        chunk_seq: int,
        data: bytes,
        now_s: float,
    ) -> list[tuple[int, str]]:
        """Feed one STATUSTEXT received at ``now_s`` (seconds, any monotonic clock); returns
        the (severity, text) pairs that are now complete."""
        done: list[tuple[int, str]] = []
        if text_id == 0:
            done.append((severity, _decode(data)))
            return done
        key = (source[0], source[1], text_id)
        for other in [k for k in self._pending if k[:2] == source and k != key]:
            done.append(self._flush(other))
        pending = self._pending.setdefault(key, _PendingText(severity, {}, now_s))
        pending.chunks[chunk_seq] = data
        if len(data) < STATUSTEXT_TEXT_BYTES:
            complete = all(seq in pending.chunks for seq in range(chunk_seq + 1))
            done.append(self._flush(key, complete))
        return done

    def expire(self, now_s: float) -> list[tuple[int, str]]:
        """Give out texts whose last chunk is overdue at ``now_s`` (the clock of ``add``)."""
        overdue = [k for k, p in self._pending.items() if now_s - p.started_s >= self._timeout_s]
        return [self._flush(k) for k in overdue]

    def _flush(self, key: tuple[int, int, int], complete: bool = False) -> tuple[int, str]:
        pending = self._pending.pop(key)
        data = b"".join(pending.chunks[seq] for seq in sorted(pending.chunks))
        text = _decode(data)
        if not complete:
            text += " [incomplete: chunks lost]"
        return pending.severity, text


def _decode(data: bytes) -> str:
    return data.decode("utf-8", errors="replace")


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


@dataclass(frozen=True)
class LinkSnapshot:
    """What the client knows at one instant, copied so the UI thread can read it at leisure.

    ``latest`` maps a message type (``msg.get_type()``) to its latest pymavlink message,
    ``named_floats`` a NAMED_VALUE_FLOAT name to its latest value, ``message_age_s`` a type to
    the seconds since it last arrived. ``vehicle`` is (system, component) of the latest
    non-GCS HEARTBEAT's sender, or None before the first. ``heartbeat_age_s`` is None until then.
    ``rates_hz``/``counts`` are per message type. ``packets_received`` counts decoded messages,
    ``bad_packets`` undecodable input, ``receive_errors`` I/O errors while reading.
    """

    url: str
    running: bool
    vehicle: tuple[int, int] | None
    heartbeat_age_s: float | None
    heartbeat_lost: bool
    latest: Mapping[str, Any]
    named_floats: Mapping[str, float]
    message_age_s: Mapping[str, float]
    rates_hz: Mapping[str, float]
    counts: Mapping[str, int]
    packets_received: int = 0
    bad_packets: int = 0
    receive_errors: int = 0
    last_error: str | None = None
    message_ids: Mapping[str, int] = field(default_factory=dict)


@dataclass
class _PendingCommand:
    label: str
    command: int
    params: tuple[float, ...]
    target: tuple[int, int]
    sent_s: float
    attempts: int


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
        self._latest: dict[str, Any] = {}
        self._received_s: dict[str, float] = {}
        self._message_ids: dict[str, int] = {}
        self._named: dict[str, float] = {}
        self._rates: dict[str, RateMeter] = {}
        self._counts: dict[str, int] = {}
        self._vehicle: tuple[int, int] | None = None
        self._heartbeat_s: float | None = None
        self._heartbeat_lost_logged = False
        self._packets_received = 0
        self._bad_packets = 0
        self._receive_errors = 0
        self._last_error: str | None = None
        self._log: deque[LogEntry] = deque(maxlen=settings.log_size)
        self._next_index = 0
        self._texts = StatustextAssembler(settings.statustext_timeout_s)
        self._pending: dict[int, _PendingCommand] = {}
        self._next_heartbeat_s = -math.inf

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
            age = None if self._heartbeat_s is None else now - self._heartbeat_s
            return LinkSnapshot(
                url=self._url,
                running=self.running,
                vehicle=self._vehicle,
                heartbeat_age_s=age,
                heartbeat_lost=age is not None and age > self._settings.heartbeat_timeout_s,
                latest=MappingProxyType(dict(self._latest)),
                named_floats=MappingProxyType(dict(self._named)),
                message_age_s=MappingProxyType(
                    {kind: now - t for kind, t in self._received_s.items()}
                ),
                rates_hz=MappingProxyType(
                    {kind: meter.rate_hz(now) for kind, meter in self._rates.items()}
                ),
                counts=MappingProxyType(dict(self._counts)),
                packets_received=self._packets_received,
                bad_packets=self._bad_packets,
                receive_errors=self._receive_errors,
                last_error=self._last_error,
                message_ids=MappingProxyType(dict(self._message_ids)),
            )

    def latest(self, kind: str) -> Any | None:
        """The latest message of type ``kind`` (e.g. "ATTITUDE"), or None."""
        with self._lock:
            return self._latest.get(kind)

    def log_since(self, index: int = 0) -> list[LogEntry]:
        """Log entries with ``entry.index >= index`` still in the (bounded) log, oldest first."""
        with self._lock:
            return [entry for entry in self._log if entry.index >= index]

    def note(self, severity: int, text: str) -> None:
        """Add a line of the monitor's own to the log (e.g. a screen's explanation)."""
        with self._lock:
            self._append_log(severity, text, "monitor")

    # commands (any thread)

    def send_command(self, label: str, command: int, params: Sequence[float] = ()) -> bool:
        """Send COMMAND_LONG ``command`` to the vehicle; its COMMAND_ACK (or the lack of one
        after the retries) is logged as "``label``: RESULT". Returns False, and logs why, when
        there is no vehicle to send to yet or the link is closed."""
        values = tuple(float(p) for p in params)
        if len(values) > 7:
            raise ValueError(f"COMMAND_LONG has 7 parameters, got {len(values)}")
        values = values + (0.0,) * (7 - len(values))
        with self._lock:
            target = self._vehicle
            if target is None or self._conn is None:
                why = (
                    "the link is closed"
                    if self._conn is None
                    else "no bridge heartbeat yet, so there is nobody to send it to"
                )
                self._append_log(SEVERITY_WARNING, f"{label}: not sent: {why}", "monitor")
                return False
            pending = _PendingCommand(label, command, values, target, self._clock(), 1)
            self._pending[command] = pending
            self._append_log(
                SEVERITY_INFO,
                f"{label}: sent {command_name(command)} to {target[0]}/{target[1]}",
                "monitor",
            )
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
                    self._bad_packets += result.bad_packets
                    if result.errors:
                        self._receive_errors += len(result.errors)
                        self._record_error(f"reading {self._url}: {result.errors[0]}")
                    for msg in result.messages:
                        self._dispatch(msg, now)
                    for severity, text in self._texts.expire(now):
                        self._append_log(severity, text, "vehicle")
                    resend = self._due_commands(now)
                    self._check_heartbeat(now)
                for pending, confirmation in resend:
                    self._send_command_long(pending, confirmation)
                self._send_heartbeat(now)
            except Exception as exc:  # keep reading: the screens show the error instead
                with self._lock:
                    self._record_error(f"MAVLink client on {self._url}: {exc!r}")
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
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if source == (self._settings.system_id, self._settings.component_id):
            return  # our own packets looped back
        kind = msg.get_type()
        self._packets_received += 1
        self._latest[kind] = msg
        self._received_s[kind] = now
        self._message_ids.setdefault(kind, msg.get_msgId())
        self._counts[kind] = self._counts.get(kind, 0) + 1
        meter = self._rates.get(kind)
        if meter is None:
            meter = self._rates[kind] = RateMeter(self._settings.rate_window_s)
        meter.add(now)
        if kind == "HEARTBEAT":
            if msg.type != MAV_TYPE_GCS:
                if self._vehicle is not None and self._vehicle != source:
                    self._append_log(
                        SEVERITY_WARNING,
                        f"heartbeat now from {source[0]}/{source[1]} "
                        f"(was {self._vehicle[0]}/{self._vehicle[1]})",
                        "monitor",
                    )
                if self._vehicle is None or self._heartbeat_lost_logged:
                    self._append_log(
                        SEVERITY_INFO, f"bridge heartbeat from {source[0]}/{source[1]}", "monitor"
                    )
                self._vehicle = source
                self._heartbeat_s = now
                self._heartbeat_lost_logged = False
        elif kind == "NAMED_VALUE_FLOAT":
            self._named[str(msg.name)] = float(msg.value)
        elif kind == "STATUSTEXT":
            data = statustext_bytes(msg)
            text_id = int(getattr(msg, "id", 0) or 0)
            chunk_seq = int(getattr(msg, "chunk_seq", 0) or 0)
            for severity, text in self._texts.add(
                source, int(msg.severity), text_id, chunk_seq, data, now
            ):
                self._append_log(severity, text, "vehicle")
        elif kind == "COMMAND_ACK":
            self._handle_ack(msg, source)

    def _handle_ack(self, msg: Any, source: tuple[int, int]) -> None:
        target = (getattr(msg, "target_system", 0), getattr(msg, "target_component", 0))
        ours = (self._settings.system_id, self._settings.component_id)
        if target[0] not in (0, ours[0]) or target[1] not in (0, ours[1]):
            return  # an answer to another ground station
        pending = self._pending.get(int(msg.command))
        if pending is None or pending.target != source:
            return
        result = int(msg.result)
        if result == MAV_RESULT_IN_PROGRESS:
            pending.sent_s = self._clock()  # still working: keep waiting, do not resend
            self._append_log(
                SEVERITY_INFO, f"{pending.label}: in progress ({msg.progress} %)", "monitor"
            )
            return
        del self._pending[pending.command]
        severity = SEVERITY_INFO if result == MAV_RESULT_ACCEPTED else SEVERITY_WARNING
        self._append_log(severity, f"{pending.label}: COMMAND_ACK {result_name(result)}", "monitor")

    def _due_commands(self, now: float) -> list[tuple[_PendingCommand, int]]:
        resend: list[tuple[_PendingCommand, int]] = []
        for command, pending in list(self._pending.items()):
            if now - pending.sent_s < self._settings.command_timeout_s:
                continue
            if pending.attempts >= self._settings.command_attempts:
                del self._pending[command]
                self._append_log(
                    SEVERITY_WARNING,
                    f"{pending.label}: no COMMAND_ACK from {pending.target[0]}/"
                    f"{pending.target[1]} after {pending.attempts} tries",
                    "monitor",
                )
                continue
            pending.attempts += 1
            pending.sent_s = now
            resend.append((pending, pending.attempts - 1))
        return resend

    def _check_heartbeat(self, now: float) -> None:
        if self._heartbeat_s is None or self._heartbeat_lost_logged:
            return
        age = now - self._heartbeat_s
        if age > self._settings.heartbeat_timeout_s:
            self._heartbeat_lost_logged = True
            self._append_log(
                SEVERITY_WARNING, f"bridge heartbeat lost ({age:.1f} s without one)", "monitor"
            )

    def _send_command_long(self, pending: _PendingCommand, confirmation: int) -> None:
        system, component = pending.target
        p = pending.params
        self._send(
            lambda mav: mav.command_long_send(
                system,
                component,
                pending.command,
                confirmation,
                p[0],
                p[1],
                p[2],
                p[3],
                p[4],
                p[5],
                p[6],
            )
        )

    def _send_heartbeat(self, now: float) -> None:
        rate_hz = self._settings.heartbeat_rate_hz
        if rate_hz <= 0 or now < self._next_heartbeat_s:
            return
        self._next_heartbeat_s = now + 1.0 / rate_hz
        self._send(
            lambda mav: mav.heartbeat_send(
                MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE
            )
        )

    def _send(self, write: Callable[[Any], None]) -> None:
        with self._io_lock:
            if self._conn is None:
                return
            try:
                write(self._conn.mav)
            except OSError as exc:
                with self._lock:
                    self._record_error(f"sending on {self._url}: {exc.strerror or exc}")

    # helpers, called with self._lock held

    def _append_log(self, severity: int, text: str, origin: str) -> None:
        self._log.append(LogEntry(self._next_index, time.time(), severity, text, origin))
        self._next_index += 1

    def _record_error(self, text: str) -> None:
        if text != self._last_error:
            self._append_log(SEVERITY_ERROR, text, "monitor")
        self._last_error = text
