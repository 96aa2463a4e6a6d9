"""One ground station the endpoint talks to: its pymavlink ``MAVLink`` object, its own stream
schedule and its rate limit.

A serial, TCP or udpout output has one client, its far end. A udpin output has one per
sender it has heard a valid packet from lately (``ClientTable``), so a ground station's
REQUEST_DATA_STREAM or SET_MESSAGE_INTERVAL changes only what that ground station receives,
and a new one starts from the configured rates.

``mav`` is the client's own pymavlink ``MAVLink`` object (its sequence numbers, its parser and,
once set up, its MAVLink 2 signing): every packet to and from this client goes through it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

from bridge.mavlink import wire
from bridge.mavlink.rate_limit import TokenBucket
from bridge.mavlink.streams import StreamSchedule
from bridge.mavlink.udp_transport import DatagramWriter

if TYPE_CHECKING:
    from bridge.mavlink.links import Link

log = logging.getLogger(__name__)

Address = tuple[str, int]
OnceBuilder = Callable[["Client", int], tuple[int, Any | None]]
"""Builds a one-shot message for REQUEST_MESSAGE on a client: (MAV_RESULT, message or None)."""


class Client:
    """One ground station on one output. Implements ``commands.CommandLink`` for the commands
    it sends, on its own stream schedule."""

    def __init__(
        self,
        link: Link,
        address: Address | None,
        mav: Any,
        schedule: StreamSchedule,
        limiter: TokenBucket,
        now_s: float,
    ):
        self.link = link
        """The output this client is reached through (its counters, its tlog hook)."""
        self.address = address
        """(host, port) of a UDP client; None for a serial or TCP output's far end."""
        self.mav = mav
        self.schedule = schedule
        self.limiter = limiter
        """Packets of this client handled per second (the rest is dropped and counted)."""
        self.last_heard_s = now_s
        """Endpoint clock time of the last valid packet from this client."""
        self.highres_mag_seq = 0
        """The endpoint's magnetometer reading count at this client's last HIGHRES_IMU."""
        self.identity: tuple[int, int] | None = None
        """(system id, component id) of the last packet it sent, once it sent one."""

    @property
    def url(self) -> str:
        """The connection string of the output (requests carry it to the pipeline)."""
        return self.link.url

    @property
    def name(self) -> str:
        """How the log names this client: its address and output, and its MAVLink ids."""
        where = self.link.url if self.address is None else f"{self.address[0]}:{self.address[1]}"
        if self.address is not None:
            where += f" on {self.link.url}"
        if self.identity is not None:
            where += f" (system {self.identity[0]}, component {self.identity[1]})"
        return where

    def send(self, msg: Any) -> None:
        """Send ``msg`` to this client and log it (once per round, see ``TrafficLog``)."""
        link = self.link
        try:
            self.mav.send(msg)
        except OSError as exc:
            self._send_failed(exc)
            return
        link.packets_sent += 1
        link.traffic.sent(msg)

    def send_packed(self, cls: Any, payload: bytes) -> None:
        """Send a message of pymavlink class ``cls`` as its packed ``payload``
        (``bridge.mavlink.wire``), with this client's sequence number, as ``send`` would an
        unsigned message; the caller checked that this client does not sign."""
        mav = self.mav
        packet = wire.frame(mav, cls, payload)
        link = self.link
        try:
            mav.file.write(packet)
        except OSError as exc:
            self._send_failed(exc)
            return
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(packet)
        link.packets_sent += 1
        link.traffic.sent_packet(payload, packet)

    def begin_datagram(self) -> bool:
        """Gather what is sent until ``end_datagram`` into as few datagrams as hold it; False
        (nothing to end) for a byte stream's far end, where writes go on as they come."""
        writer = self.mav.file
        if not isinstance(writer, DatagramWriter):
            return False
        writer.begin()
        return True

    def end_datagram(self) -> None:
        """Send what ``begin_datagram`` gathered; a failure counts as the send's would."""
        try:
            self.mav.file.end()
        except OSError as exc:
            self._send_failed(exc)

    def _send_failed(self, exc: OSError) -> None:
        """A send failed: counted on the output, logged the first time."""
        self.link.send_errors += 1
        if self.link.send_errors == 1:
            log.warning("sending on MAVLink connection %s failed: %s", self.name, exc)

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
        return self.link.build_once(self, msg_id)


class ClientTable:
    """The clients of one udpin output: at most ``capacity``, each forgotten ``timeout_s``
    after its last valid packet."""

    def __init__(self, capacity: int, timeout_s: float):
        self.capacity = capacity
        self.timeout_s = timeout_s
        self._clients: dict[Address, Client] = {}

    def __len__(self) -> int:
        return len(self._clients)

    def __iter__(self) -> Iterator[Client]:
        return iter(tuple(self._clients.values()))

    def get(self, address: Address) -> Client | None:
        return self._clients.get(address)

    @property
    def full(self) -> bool:
        return len(self._clients) >= self.capacity

    def add(self, client: Client) -> None:
        if client.address is None:
            raise ValueError("a udpin client needs an address")
        if self.full:
            raise ValueError(f"client table is full ({self.capacity} clients)")
        self._clients[client.address] = client

    def expire(self, now_s: float) -> list[Client]:
        """Forget and return the clients not heard from for more than ``timeout_s``."""
        gone = [c for c in self._clients.values() if now_s - c.last_heard_s > self.timeout_s]
        for client in gone:
            del self._clients[client.address]  # type: ignore[arg-type]
        return gone
