"""One output of the endpoint (its transport, its clients and counters) and the traffic
statistics the endpoint reports.

Serial and TCP outputs are pymavlink connections with one client, the far end. UDP outputs
are the endpoint's own sockets (``udp_transport``): a udpout output has one client, its
destination; a udpin output has the senders it heard a valid packet from lately, at most
``EndpointSettings.max_clients``, each with its own pymavlink ``MAVLink`` object and stream
schedule (``clients``). Every client's packets pass its token bucket before they are parsed,
and one ``receive`` handles a bounded number of datagrams, so a flood costs a bounded amount
of work per call and nothing of another client's share.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink.clients import Client, ClientTable
from bridge.mavlink.connection import (
    DIALECT,
    EndpointError,
    open_connection,
    parse_connection_string,
    read_pending,
)
from bridge.mavlink.endpoint_settings import EndpointSettings
from bridge.mavlink.rate_limit import TokenBucket
from bridge.mavlink.signing import SigningStats
from bridge.mavlink.streams import StreamSchedule
from bridge.mavlink.udp_transport import UdpSocket, new_mav

if TYPE_CHECKING:
    from bridge.tlog import TlogWriter

log = logging.getLogger(__name__)

OnceBuilder = Callable[[Client, int], tuple[int, Any | None]]
"""Builds a one-shot message for REQUEST_MESSAGE for a client: (MAV_RESULT, message or None)."""
Authorizer = Callable[[Client, Any], bool]
"""Decides whether a decoded message from a client may be handled (``MavlinkEndpoint.
_authorized``); a refused one is counted in ``refused``."""
MAX_DATAGRAMS_PER_RECEIVE = 256
"""Datagrams (or stream messages) one ``receive`` of one output handles at most; the rest waits
in the socket (the kernel drops what overflows it)."""
_LOGGED_AS = "_bridge_tlog_mark"
"""Attribute a sent message object carries once logged: (writer id, round)."""


class Outbox(Protocol):
    """How the protocols behind the endpoint (parameters, calibration) send: to one
    client (a ``Client``), or to every one when ``link`` is None."""

    def send(self, link: Any | None, msg: Any) -> None: ...

    def text(self, severity: int, text: str, link: Any | None = None) -> None: ...


@dataclass(frozen=True)
class ConnectionStats:
    """Traffic of one connection since it was opened.

    ``packets_sent`` counts packets handed to the connection (a udpin connection with no ground
    station yet has nobody to deliver to). ``bad_packets`` counts undecodable input (garbage, bad
    CRC, truncated packets); ``send_errors``/``receive_errors`` I/O errors. ``clients`` is the
    number of ground stations it serves now; ``rate_limited`` counts packets dropped unread
    because their sender exceeded its rate; ``refused`` packets from a sender beyond
    ``max_clients`` and messages the endpoint did not authorize.
    """

    connection: str
    packets_sent: int
    packets_received: int
    bad_packets: int
    send_errors: int
    receive_errors: int
    clients: int = 0
    rate_limited: int = 0
    refused: int = 0

    @property
    def packets_rejected(self) -> int:
        """Undecodable, rate-limited and refused packets."""
        return self.bad_packets + self.rate_limited + self.refused


@dataclass(frozen=True)
class EndpointStats:
    """Traffic of every output since the endpoint was opened (``connections``, in the order
    of ``EndpointSettings.outputs``) and its sums."""

    connections: tuple[ConnectionStats, ...]
    signing: SigningStats | None = None
    """What MAVLink 2 signing let in and refused; None while signing is off."""

    @property
    def clients(self) -> int:
        """Ground stations the endpoint serves now, over all outputs."""
        return sum(c.clients for c in self.connections)

    @property
    def packets_rejected(self) -> int:
        """Packets not handled: undecodable, rate-limited (a sender over its share) and
        refused (a sender beyond ``max_clients``, or a message not authorized)."""
        return sum(c.packets_rejected for c in self.connections)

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
        self._packets_mark: tuple[int, int] | None = None
        self._packets_logged: set[int] = set()
        """``id``s of the payloads logged in the round ``_packets_mark`` names."""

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

    def sent_packet(self, payload: bytes, packet: bytes) -> None:
        """``packet`` was sent, framed from ``payload`` (``Client.send_packed``): logged with
        the first connection that got that payload in this round, as ``sent`` logs a message
        object (the payload stays alive for the whole round, so its ``id`` is its own)."""
        writer = self.writer
        if writer is None:
            return
        mark = (id(writer), self._round)
        if self._packets_mark != mark:
            self._packets_mark = mark
            self._packets_logged = set()
        if id(payload) in self._packets_logged:
            return
        self._packets_logged.add(id(payload))
        writer.write(packet)

    def received(self, msg: Any) -> None:
        if self.writer is not None:
            self.writer.write(msg.get_msgbuf())


class Received:
    """What one ``Link.receive`` produced: messages to handle, with the client each came from,
    and the clients forgotten (timed out) in it."""

    def __init__(self) -> None:
        self.messages: list[tuple[Client, Any]] = []
        self.forgotten: list[Client] = []


class Link:
    """One output: its transport (a pymavlink connection or a ``UdpSocket``), its clients and
    its counters. Open it with ``open_link``."""

    def __init__(
        self,
        url: str,
        settings: EndpointSettings,
        new_schedule: Callable[[], StreamSchedule],
        build_once: OnceBuilder,
        traffic: TrafficLog,
        on_new_client: Callable[[Client], None] | None = None,
    ):
        self.url = url
        self._on_new_client = on_new_client
        self.kind = parse_connection_string(url).kind
        self._settings = settings
        self._new_schedule = new_schedule
        self.build_once = build_once
        self.traffic = traffic
        """Where sent and received packets are logged (``MavlinkEndpoint.attach_tlog``)."""
        self.conn: Any = None
        """The pymavlink connection of a serial or TCP output."""
        self.udp: UdpSocket | None = None
        self._single: Client | None = None
        self._table = ClientTable(settings.max_clients, settings.client_timeout_s)
        self._stranger_mav: Any = None
        self._strangers: TokenBucket | None = None
        self.packets_sent = 0
        self.packets_received = 0
        self.bad_packets = 0
        self.rate_limited = 0
        self.refused = 0
        self.send_errors = 0
        self.receive_errors = 0
        self.last_receive_error = ""
        """Logged once per distinct error, so a dead serial port does not flood the log."""
        self._full_logged = False
        self._limited_logged: set[Any] = set()

    @property
    def clients(self) -> list[Client]:
        """The ground stations this output serves now."""
        if self._single is not None:
            return [self._single]
        return list(self._table)

    def _new_client(self, address: tuple[str, int] | None, mav: Any, now_s: float) -> Client:
        s = self._settings
        limiter = TokenBucket(s.client_messages_per_s, s.client_message_burst, now_s)
        client = Client(self, address, mav, self._new_schedule(), limiter, now_s)
        if self._on_new_client is not None:
            self._on_new_client(client)  # before its first packet is parsed with client.mav
        return client

    def open(self, now_s: float) -> None:
        """Open the transport; raises ``EndpointError``."""
        s = self._settings
        if self.kind in ("udpin", "udpout"):
            from pymavlink import mavutil

            mavutil.set_dialect(DIALECT)
            if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
                raise EndpointError(
                    f"MAVLink connection {self.url!r} would speak protocol "
                    f"{mavutil.mavlink.WIRE_PROTOCOL_VERSION}, not 2.0: MAVLINK20 was removed "
                    "from the environment before pymavlink was loaded"
                )
            self.udp = UdpSocket(parse_connection_string(self.url))
            self._stranger_mav = new_mav(None, s.system_id, s.component_id)
            """Parses datagrams from senders that are not clients, only to see whether one
            holds a valid packet; the client then made parses it again with its own ``mav``."""
            self._strangers = TokenBucket(s.client_messages_per_s, s.client_message_burst, now_s)
            if self.kind == "udpout":
                mav = new_mav(self.udp.writer(None), s.system_id, s.component_id)
                self._single = self._new_client(self.udp.destination, mav, now_s)
            return
        self.conn = open_connection(self.url, s.system_id, s.component_id)
        # The bridge's own parser (signature checks included), robust as the UDP clients' are.
        self.conn.mav = new_mav(self.conn, s.system_id, s.component_id)
        self._single = self._new_client(None, self.conn.mav, now_s)

    def close(self) -> None:
        if self.udp is not None:
            self.udp.close()
        elif self.conn is not None:
            self.conn.close()

    def stats(self) -> ConnectionStats:
        return ConnectionStats(
            connection=self.url,
            packets_sent=self.packets_sent,
            packets_received=self.packets_received,
            bad_packets=self.bad_packets,
            send_errors=self.send_errors,
            receive_errors=self.receive_errors,
            clients=len(self.clients),
            rate_limited=self.rate_limited,
            refused=self.refused,
        )

    def receive(self, now_s: float, authorized: Authorizer) -> Received:
        """Read what waits (at most ``MAX_DATAGRAMS_PER_RECEIVE`` datagrams or messages) without
        blocking; forget the udpin clients that timed out."""
        received = Received()
        if self.udp is not None:
            if self._single is None:
                received.forgotten = self._table.expire(now_s)
                for client in received.forgotten:
                    self._limited_logged.discard(client)
                    log.info("MAVLink client %s timed out: forgotten", client.name)
            self._receive_datagrams(now_s, authorized, received)
        else:
            self._receive_stream(now_s, authorized, received)
        return received

    def _receive_stream(self, now_s: float, authorized: Authorizer, out: Received) -> None:
        client = self._single
        assert client is not None
        result = read_pending(self.conn, MAX_DATAGRAMS_PER_RECEIVE)
        self.bad_packets += result.bad_packets
        if result.bad_packets:
            self._warn_bad_once(result.bad_packets)
        if result.errors:
            self._receive_error(result.errors[0])
        for msg in result.messages:
            if not client.limiter.take(now_s):
                self._rate_limited(client)
                continue
            self._accept(client, msg, now_s, authorized, out)

    def _receive_datagrams(self, now_s: float, authorized: Authorizer, out: Received) -> None:
        udp = self.udp
        assert udp is not None
        for _ in range(MAX_DATAGRAMS_PER_RECEIVE):
            try:
                got = udp.receive()
            except OSError as exc:
                self._receive_error(exc.strerror or str(exc))
                return
            if got is None:
                return
            data, address = got
            client = self._single if self._single is not None else self._table.get(address)
            if client is None:
                self._from_stranger(data, address, now_s, authorized, out)
                continue
            if not client.limiter.take(now_s):
                self._rate_limited(client)
                continue
            # The datagram's token pays for its first packet; more packets in it pay their own.
            for index, msg in enumerate(self._parse(client.mav, data)):
                if index == 0 or client.limiter.take(now_s):
                    self._accept(client, msg, now_s, authorized, out)
                else:
                    self._rate_limited(client)

    def _from_stranger(
        self,
        data: bytes,
        address: tuple[str, int],
        now_s: float,
        authorized: Authorizer,
        out: Received,
    ) -> None:
        """A datagram from a sender that is not a client: it becomes one with its first valid,
        authorized packet, while there is room."""
        if self._table.full:
            self.refused += 1
            if not self._full_logged:
                self._full_logged = True
                log.warning(
                    "MAVLink output %s already serves %d clients (the most it takes): ignoring "
                    "%s:%d and any other new sender while it is full (counted in stats)",
                    self.url,
                    self._table.capacity,
                    *address,
                )
            return
        assert self._strangers is not None
        if not self._strangers.take(now_s):
            self.rate_limited += 1
            return
        if not self._parse(self._stranger_mav, data):
            return
        s = self._settings
        assert self.udp is not None
        mav = new_mav(self.udp.writer(address), s.system_id, s.component_id)
        client = self._new_client(address, mav, now_s)
        client.limiter.take(now_s)  # its first datagram counts against its own share too
        before = len(out.messages)
        for index, msg in enumerate(self._parse(mav, data)):
            if index == 0 or client.limiter.take(now_s):
                self._accept(client, msg, now_s, authorized, out)
            else:
                self._rate_limited(client)
        if len(out.messages) > before:
            self._table.add(client)
            self._full_logged = False
            log.info("MAVLink client %s connected", client.name)

    def _parse(self, mav: Any, data: bytes) -> list[Any]:
        """The messages in one datagram, parsed on their own (a truncated packet must not
        swallow the next datagram's); undecodable runs (a bad signature, once signing is set
        up on ``mav``, among them) are counted, not returned."""
        try:
            parsed = mav.parse_buffer(data) or []
        except Exception:  # hostile input must never stop the endpoint
            parsed = []
        bad = sum(1 for msg in parsed if msg.get_type() == "BAD_DATA")
        if mav.buf_len() > 0:
            bad += 1  # a truncated packet at the end of the datagram
            _discard_partial(mav)
        if not parsed and bad == 0 and data:
            bad = 1  # an exception inside pymavlink's parser
        if bad:
            self.bad_packets += bad
            self._warn_bad_once(bad)
        return [msg for msg in parsed if msg.get_type() != "BAD_DATA"]

    def _accept(
        self, client: Client, msg: Any, now_s: float, authorized: Authorizer, out: Received
    ) -> None:
        s = self._settings
        if (msg.get_srcSystem(), msg.get_srcComponent()) == (s.system_id, s.component_id):
            return  # our own packets looped back
        self.packets_received += 1
        if not authorized(client, msg):
            self.refused += 1
            return
        client.last_heard_s = now_s
        client.identity = (msg.get_srcSystem(), msg.get_srcComponent())
        self.traffic.received(msg)
        out.messages.append((client, msg))

    def _rate_limited(self, client: Client) -> None:
        self.rate_limited += 1
        if client not in self._limited_logged:
            self._limited_logged.add(client)
            log.warning(
                "MAVLink client %s sends more than %g packets/s: dropping the excess "
                "(counted in stats)",
                client.name,
                self._settings.client_messages_per_s,
            )

    def _warn_bad_once(self, count: int) -> None:
        if self.bad_packets == count:
            log.warning(
                "ignoring undecodable data on MAVLink connection %s (counted in stats)", self.url
            )

    def _receive_error(self, error: str) -> None:
        self.receive_errors += 1
        if error != self.last_receive_error:
            self.last_receive_error = error
            log.warning("reading MAVLink connection %s: %s", self.url, error)


def _discard_partial(parser: Any) -> None:
    """Drop the parser's unfinished packet (pymavlink keeps it in these three attributes)."""
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = mavlink2.HEADER_LEN_V1 + 2


def open_link(
    url: str,
    settings: EndpointSettings,
    new_schedule: Callable[[], StreamSchedule],
    build_once: OnceBuilder,
    traffic: TrafficLog,
    now_s: float,
    on_new_client: Callable[[Client], None] | None = None,
) -> Link:
    """Open one output; raises ``EndpointError``. ``on_new_client`` sees every client made
    (with its ``mav``) before anything is parsed or sent with it."""
    link = Link(url, settings, new_schedule, build_once, traffic, on_new_client)
    link.open(now_s)
    return link
