"""What the client has received: the latest message of each type, named values, counts and
receive rates, and the snapshot of it all that the screens read.

Not thread-safe: the client updates ``Telemetry`` from its reader thread and takes snapshots for
the UI thread, both with its state lock held. A snapshot is a copy, so a screen can read it at
leisure while the reader thread goes on.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from tui.event_log import EventLog
from tui.heartbeat import HeartbeatWatch
from tui.link_watch import LinkWatch
from tui.rate_meter import RateMeter
from tui.settings import ClientSettings
from tui.stream_rates import interval_reply


@dataclass(frozen=True)
class NamedInt:
    """The latest NAMED_VALUE_INT of one name: ``value`` (int32), ``time_boot_ms`` the
    sender's timestamp (the bridge's clock, ms since it started) and ``age_s`` the seconds
    since it arrived."""

    value: int
    time_boot_ms: int
    age_s: float


@dataclass(frozen=True)
class LinkSnapshot:
    """What the client knows at one instant, copied so the UI thread can read it at leisure.

    ``latest`` maps a message type (``msg.get_type()``) to its latest pymavlink message,
    ``named_floats`` a NAMED_VALUE_FLOAT name to its latest value, ``named_ints`` a
    NAMED_VALUE_INT name to its latest ``NamedInt``, ``message_age_s`` a type to the seconds
    since it last arrived. ``vehicle`` is (system, component) of the latest non-GCS HEARTBEAT's
    sender, or None before the first. ``heartbeat_age_s`` is None until then.
    ``rates_hz``/``counts`` are per message type. ``packets_received`` counts decoded messages,
    ``bad_packets`` undecodable input, ``receive_errors`` I/O errors while reading.

    Staleness: every value in ``latest``/``named_floats`` is as old as ``message_age_s`` of its
    type says (the client's clock, so it keeps growing while the link is lost and is not
    reset by a bridge restart); ``link_state`` says whether anything is live at all, and
    ``is_fresh`` combines the two.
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
    named_ints: Mapping[str, NamedInt] = field(default_factory=dict)
    link_state: str = "waiting"
    """"waiting" (no bridge heartbeat yet), "connected", or "lost" (heartbeats stopped)."""
    link_state_age_s: float = 0.0
    """Seconds since the link entered ``link_state`` (for "lost 12 s ago")."""
    restarts: int = 0
    """Bridge restarts noticed (its time_boot_ms went back)."""
    restart_age_s: float | None = None
    """Seconds since the latest restart was noticed; None if none was."""
    duplicate_vehicle: str | None = None
    """Why the client thinks two senders share the bridge's ids (None: it does not)."""
    packet_loss_pct: float | None = None
    """MAVLink packets lost from the bridge, % over ``ClientSettings.packet_loss_window_s``,
    from its sequence numbers; None before there are enough packets to tell."""
    message_intervals_us: Mapping[str, int] = field(default_factory=dict)
    """Per message type, the interval the bridge last reported in a MESSAGE_INTERVAL (answer
    to GET_MESSAGE_INTERVAL): -1 stopped, 0 not available, else microseconds."""

    def is_fresh(self, kind: str, max_age_s: float) -> bool:
        """True when the link is connected and a ``kind`` message arrived within
        ``max_age_s`` seconds: its values in ``latest`` are live, not the last known ones."""
        age = self.message_age_s.get(kind)
        return self.link_state == "connected" and age is not None and age <= max_age_s


@dataclass
class _NamedIntRecord:
    value: int
    time_boot_ms: int
    received_s: float


class Telemetry:
    """The received state; ``record`` takes each decoded message, ``snapshot`` copies it all.

    Times are the client's monotonic clock in seconds.
    """

    def __init__(self, settings: ClientSettings, log: EventLog, start_s: float = 0.0):
        self._rate_window_s = settings.rate_window_s
        self._log = log
        self.heartbeat = HeartbeatWatch(settings.heartbeat_timeout_s, log, start_s)
        self.link = LinkWatch(settings, log)
        self._intervals_us: dict[str, int] = {}
        self._latest: dict[str, Any] = {}
        self._received_s: dict[str, float] = {}
        self._message_ids: dict[str, int] = {}
        self._named_floats: dict[str, float] = {}
        self._named_ints: dict[str, _NamedIntRecord] = {}
        self._rates: dict[str, RateMeter] = {}
        self._counts: dict[str, int] = {}
        self.packets_received = 0
        self.bad_packets = 0
        self.receive_errors = 0

    def latest(self, kind: str) -> Any | None:
        return self._latest.get(kind)

    def record(
        self,
        msg: Any,
        source: tuple[int, int],
        now_s: float,
        address: Hashable | None = None,
    ) -> None:
        """Take one decoded message from ``source`` (system, component) received at ``now_s``
        from ``address`` (the UDP peer; None when the link has no addresses)."""
        kind = msg.get_type()
        self.packets_received += 1
        self.link.seen(msg, kind, source, address, now_s)
        self._latest[kind] = msg
        self._received_s[kind] = now_s
        self._message_ids.setdefault(kind, msg.get_msgId())
        self._counts[kind] = self._counts.get(kind, 0) + 1
        meter = self._rates.get(kind)
        if meter is None:
            meter = self._rates[kind] = RateMeter(self._rate_window_s)
        meter.add(now_s)
        if kind == "HEARTBEAT":
            self.heartbeat.seen(msg, source, now_s)
        elif kind == "NAMED_VALUE_FLOAT":
            self._named_floats[str(msg.name)] = float(msg.value)
        elif kind == "NAMED_VALUE_INT":
            record = _NamedIntRecord(int(msg.value), int(msg.time_boot_ms), now_s)
            self._named_ints[str(msg.name)] = record
        elif kind == "MESSAGE_INTERVAL":
            name, interval_us = interval_reply(msg)
            self._intervals_us[name] = interval_us

    def check(self, now_s: float) -> None:
        """The timed checks (the reader thread calls this after every read): a lost heartbeat,
        duplicate senders, restarts; a restart resets the rates (their windows mix two runs)."""
        self.heartbeat.check(now_s)
        if self.link.check(now_s):
            for meter in self._rates.values():
                meter.reset()

    def snapshot(self, url: str, running: bool, now_s: float) -> LinkSnapshot:
        age = self.heartbeat.age_s(now_s)
        vehicle = self.heartbeat.vehicle
        link_state, link_state_age_s = self.heartbeat.state(now_s)
        restart_s = self.link.restart_s
        return LinkSnapshot(
            url=url,
            running=running,
            vehicle=vehicle,
            heartbeat_age_s=age,
            heartbeat_lost=self.heartbeat.lost(now_s),
            latest=MappingProxyType(dict(self._latest)),
            named_floats=MappingProxyType(dict(self._named_floats)),
            message_age_s=MappingProxyType(
                {kind: now_s - t for kind, t in self._received_s.items()}
            ),
            rates_hz=MappingProxyType(
                {kind: meter.rate_hz(now_s) for kind, meter in self._rates.items()}
            ),
            counts=MappingProxyType(dict(self._counts)),
            packets_received=self.packets_received,
            bad_packets=self.bad_packets,
            receive_errors=self.receive_errors,
            last_error=self._log.last_error,
            message_ids=MappingProxyType(dict(self._message_ids)),
            named_ints=MappingProxyType(
                {
                    name: NamedInt(r.value, r.time_boot_ms, now_s - r.received_s)
                    for name, r in self._named_ints.items()
                }
            ),
            link_state=link_state,
            link_state_age_s=link_state_age_s,
            restarts=self.link.restart_count,
            restart_age_s=None if restart_s is None else now_s - restart_s,
            duplicate_vehicle=self.link.duplicate_vehicle(vehicle),
            packet_loss_pct=self.link.packet_loss_pct(vehicle, now_s),
            message_intervals_us=MappingProxyType(dict(self._intervals_us)),
        )
