"""The endpoint's own UDP sockets: one per udpin/udpout output, read a datagram at a time.

pymavlink's ``mavudp`` keeps every address that ever sent a udpin socket a byte as a client
for good, and binds a udpout socket on every interface, where anyone who finds the port can
send it commands. Here a udpin socket only receives; which senders are clients is decided
by the output (``bridge.mavlink.links``). A udpout socket is bound to the address of the
interface that reaches its destination and connected to that destination, so the kernel
delivers it nothing from anyone else (and ``receive`` checks the sender again).
"""

from __future__ import annotations

import errno
import socket
from typing import Any

from bridge.mavlink.connection import ConnectionSpec, EndpointError

MAX_DATAGRAM_BYTES = 2048
"""Bytes read of one datagram (the rest is discarded by the kernel): a MAVLink 2 packet is at
most 280 bytes, so this holds several, and bounds the work one datagram can cause."""

RECEIVE_BUFFER_BYTES = 1 << 20
"""Receive buffer asked of a udpin socket (the kernel caps it at net.core.rmem_max): room for
the datagrams of a burst while the bridge is busy with a sample, so a flood from one sender
crowds out fewer of another's."""

Address = tuple[str, int]


MAX_DATAGRAM_BYTES = 1400
"""Packets gathered into one datagram stay under this many bytes: below an Ethernet MTU with IP and
UDP headers, so a datagram is never fragmented on the way."""


class DatagramWriter:
    """The ``file`` a client's pymavlink ``MAVLink`` object writes to, to ``address``: one
    datagram per packet, or, between ``begin`` and ``end``, as few as hold the packets."""

    def __init__(self, sock: socket.socket, address: Address):
        self._sock = sock
        self._address = address
        self._gathered: bytearray | None = None

    def write(self, data: bytes) -> None:
        gathered = self._gathered
        if gathered is None:
            self._sock.sendto(data, self._address)
            return
        if gathered and len(gathered) + len(data) > MAX_DATAGRAM_BYTES:
            self._sock.sendto(gathered, self._address)
            gathered.clear()
        gathered += data

    def begin(self) -> None:
        """Gather the packets written from now on."""
        self._gathered = bytearray()

    def end(self) -> None:
        """Send what was gathered (``OSError`` as ``sendto`` raises it) and stop gathering."""
        gathered, self._gathered = self._gathered, None
        if gathered:
            self._sock.sendto(gathered, self._address)


class UdpSocket:
    """One output's socket. ``destination`` is set for udpout (the only address it accepts)."""

    def __init__(self, spec: ConnectionSpec):
        self.spec = spec
        self.destination: Address | None = None
        try:
            addresses = socket.getaddrinfo(spec.host, spec.port, socket.AF_INET, socket.SOCK_DGRAM)
        except socket.gaierror as exc:
            raise EndpointError(
                f"cannot resolve host {spec.host!r} in MAVLink connection {spec.url!r}: "
                f"{exc.strerror}"
            ) from None
        sockaddr = addresses[0][4]
        address: Address = (str(sockaddr[0]), int(sockaddr[1]))
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if spec.kind == "udpin":
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
                sock.bind(address)  # no SO_REUSEADDR: a busy port is an error, not shared
            else:
                # Bound to the interface that reaches the destination, and not connected: a
                # connected socket would report every "port unreachable" of a destination that
                # is not listening (yet) as an error on the next send. Datagrams from anyone
                # but the destination are dropped in ``receive``.
                sock.bind((_source_address(address), 0))
                self.destination = address
            sock.setblocking(False)
        except OSError as exc:
            sock.close()
            raise _open_failure(spec, exc) from None
        self.sock = sock

    @property
    def local_address(self) -> Address:
        host, port = self.sock.getsockname()[:2]
        return (str(host), int(port))

    def writer(self, address: Address | None) -> DatagramWriter:
        """Writes to ``address`` (None: the udpout destination)."""
        target = address if address is not None else self.destination
        if target is None:
            raise ValueError(f"{self.spec.url}: a udpin output writes to a client's address")
        return DatagramWriter(self.sock, target)

    def receive(self) -> tuple[bytes, Address] | None:
        """The next datagram and its sender, or None when nothing waits; raises ``OSError``
        for a receive error other than "nobody listens at the destination yet"."""
        while True:
            try:
                data, sender = self.sock.recvfrom(MAX_DATAGRAM_BYTES)
            except (BlockingIOError, InterruptedError):
                return None
            except ConnectionRefusedError:
                continue  # a udpout destination that is not listening (yet): not an error
            address: Address = (str(sender[0]), int(sender[1]))
            if self.destination is not None and address != self.destination:
                continue  # a udpout output takes packets from its destination only
            return data, address

    def close(self) -> None:
        self.sock.close()


def _source_address(destination: Address) -> str:
    """The local address the kernel sends from to reach ``destination`` (a connected UDP
    socket sends nothing, it only asks the routing table)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.connect(destination)
        return str(probe.getsockname()[0])


def _open_failure(spec: ConnectionSpec, exc: OSError) -> EndpointError:
    if exc.errno == errno.EADDRINUSE:
        return EndpointError(
            f"UDP port {spec.port} on {spec.host} is already in use (MAVLink connection "
            f"{spec.url!r}): is another bridge or ground station bound to it?"
        )
    if spec.kind == "udpin":
        return EndpointError(
            f"cannot listen on UDP {spec.host}:{spec.port} for MAVLink connection {spec.url!r}: "
            f"{exc.strerror or exc}"
        )
    return EndpointError(
        f"cannot send to UDP {spec.host}:{spec.port} (MAVLink connection {spec.url!r}): "
        f"{exc.strerror or exc}"
    )


def new_mav(writer: Any, system_id: int, component_id: int) -> Any:
    """A pymavlink ``MAVLink`` object in the bridge's dialect (``signing.SignedMavlink``, ready
    for signing), writing to ``writer``, that turns undecodable input into BAD_DATA instead of
    raising."""
    from bridge.mavlink.signing import SignedMavlink

    mav = SignedMavlink(writer, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav
