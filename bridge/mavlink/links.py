"""One open MAVLink connection of the endpoint (its pymavlink file, stream schedule and
counters) and the traffic statistics the endpoint reports."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from bridge.mavlink.streams import StreamSchedule

if TYPE_CHECKING:
    from bridge.tlog import TlogWriter

log = logging.getLogger(__name__)

OnceBuilder = Callable[["Link", int], tuple[int, Any | None]]
"""Builds a one-shot message for REQUEST_MESSAGE on a link: (MAV_RESULT, message or None)."""
_LOGGED_AS = "_bridge_tlog_mark"
"""Attribute a sent message object carries once logged: (writer id, round)."""


class Outbox(Protocol):
    """How the protocols behind the endpoint (parameters, calibration) send: on one
    connection (a ``Link``), or on every one when ``link`` is None."""

    def send(self, link: Any | None, msg: Any) -> None: ...

    def text(self, severity: int, text: str, link: Any | None = None) -> None: ...


@dataclass(frozen=True)
class ConnectionStats:
    """Traffic of one connection since it was opened.

    ``packets_sent`` counts packets handed to the connection (a udpin connection with no ground
    station yet has nobody to deliver to). ``bad_packets`` counts undecodable input (garbage, bad
    CRC, truncated packets); ``send_errors``/``receive_errors`` I/O errors.
    """

    connection: str
    packets_sent: int
    packets_received: int
    bad_packets: int
    send_errors: int
    receive_errors: int


@dataclass(frozen=True)
class EndpointStats:
    connections: tuple[ConnectionStats, ...]

    @property
    def packets_sent(self) -> int:
        return sum(c.packets_sent for c in self.connections)

    @property
    def packets_received(self) -> int:
        return sum(c.packets_received for c in self.connections)

    @property
    def bad_packets(self) -> int:
        return sum(c.bad_packets for c in self.connections)


class TrafficLog:
    """The endpoint's tlog hook, shared by its links: what they send and receive goes to
    ``writer`` (None: nowhere).

    A message sent to several connections in one round (the endpoint starts one at every
    ``publish``, ``tick``, ``poll`` and broadcast) is one message object: it is logged once,
    with the first connection's packet. The same object sent again in a later round (a
    calibration result repeated every second) is logged again.
    """

    def __init__(self) -> None:
        self.writer: TlogWriter | None = None
        self._round = 0

    def new_round(self) -> None:
        self._round += 1

    def sent(self, msg: Any) -> None:
        writer = self.writer
        if writer is None:
            return
        mark = (id(writer), self._round)
        if getattr(msg, _LOGGED_AS, None) == mark:
            return
        setattr(msg, _LOGGED_AS, mark)
        writer.write(msg.get_msgbuf())

    def received(self, msg: Any) -> None:
        if self.writer is not None:
            self.writer.write(msg.get_msgbuf())


class Link:
    """One open connection: the pymavlink file, its stream schedule and its counters.

    Implements ``commands.CommandLink`` for commands that arrive on it.
    """

    def __init__(
        self,
        url: str,
        conn: Any,
        schedule: StreamSchedule,
        build_once: OnceBuilder,
        traffic: TrafficLog | None = None,
    ):
        self.url = url
        self.conn = conn
        self.schedule = schedule
        self._build_once = build_once
        self.packets_sent = 0
        self.packets_received = 0
        self.bad_packets = 0
        self.send_errors = 0
        self.receive_errors = 0
        self.last_receive_error = ""
        """Logged once per distinct error, so a dead serial port does not flood the log."""
        self.highres_mag_seq = 0
        """The endpoint's magnetometer reading count at this link's last HIGHRES_IMU."""
        self.traffic = traffic if traffic is not None else TrafficLog()
        """Where sent and received packets are logged (``MavlinkEndpoint.attach_tlog``)."""

    def send(self, msg: Any) -> None:
        """Send ``msg`` and log it (once per round, see ``TrafficLog``)."""
        try:
            self.conn.mav.send(msg)
        except OSError as exc:
            self.send_errors += 1
            if self.send_errors == 1:
                log.warning("sending on MAVLink connection %s failed: %s", self.url, exc)
            return
        self.packets_sent += 1
        self.traffic.sent(msg)

    def stats(self) -> ConnectionStats:
        return ConnectionStats(
            connection=self.url,
            packets_sent=self.packets_sent,
            packets_received=self.packets_received,
            bad_packets=self.bad_packets,
            send_errors=self.send_errors,
            receive_errors=self.receive_errors,
        )

    # commands.CommandLink
    def knows_stream(self, msg_id: int) -> bool:
        return self.schedule.knows(msg_id)

    def set_stream_interval(self, msg_id: int, interval_s: float | None) -> None:
        self.schedule.set_interval(msg_id, interval_s)

    def reset_stream_interval(self, msg_id: int) -> None:
        self.schedule.reset_to_default(msg_id)

    def stream_interval_us(self, msg_id: int) -> int:
        return self.schedule.interval_us(msg_id)

    def build_once(self, msg_id: int) -> tuple[int, Any | None]:
        return self._build_once(self, msg_id)
