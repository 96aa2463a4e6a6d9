"""Reading what waits on the connection, with the UDP address each message came from.

MAVLink says who sent a message only by (system, component); two bridges with the same ids
sending to one port can be told apart only by where their datagrams come from, which
pymavlink's ``recv`` keeps to itself. So UDP connections are read here datagram by datagram
with ``recvfrom``; the peer bookkeeping pymavlink does in ``recv`` (which peers a listening
socket answers) is kept up the same way, so sending works as before. Every datagram is parsed
on its own, as ``bridge.mavlink.connection.read_pending`` does (a truncated datagram must not
swallow the next one); serial and TCP links are read by ``read_pending`` and have no addresses.

Cost: a datagram that is exactly one unsigned MAVLink 2 packet (what the bridge and most
senders send) goes straight to pymavlink's ``decode``, which checks the CRC and unpacks it,
skipping the byte-stream parser's bookkeeping (a third less per message); anything else goes
through ``parse_buffer``.
"""

from __future__ import annotations

import errno
import time
from collections.abc import Hashable
from dataclasses import dataclass, field
from typing import Any

from bridge.mavlink import mavutil
from bridge.mavlink.connection import read_pending

_MAVLINK1_HEADER_BYTES = 6

UDP_MAX_PACKET_BYTES = 65535
_MAVLINK2_MAGIC = 0xFD
_MAVLINK2_OVERHEAD_BYTES = 12
"""A MAVLink 2 packet without signature: 10 header bytes, the payload, 2 CRC bytes."""
_NOTHING_WAITING = (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED)
"""recvfrom errors that mean "nothing to read now" (ECONNREFUSED: an ICMP from an earlier
send to a closed port), as pymavlink treats them."""


@dataclass
class SourcedRead:
    """What one drain produced: ``messages`` with, at the same index, the address each came
    from (None on links without addresses)."""

    messages: list[Any] = field(default_factory=list)
    addresses: list[Hashable | None] = field(default_factory=list)
    bad_packets: int = 0
    errors: list[str] | None = None


def read_with_sources(conn: Any, max_messages: int = 512) -> SourcedRead:
    """Every message already waiting on ``conn``, without blocking, at most ``max_messages``
    (the rest waits for the next call). Garbage never raises: it is counted."""
    if not isinstance(conn, mavutil.mavudp):
        plain = read_pending(conn, max_messages)
        return SourcedRead(
            plain.messages, [None] * len(plain.messages), plain.bad_packets, plain.errors
        )
    result = SourcedRead()
    parser = conn.mav
    decode = parser.decode
    port = conn.port
    messages, addresses = result.messages, result.addresses
    peer: Hashable | None = None
    while len(messages) + result.bad_packets < max_messages:
        try:
            data, address = port.recvfrom(UDP_MAX_PACKET_BYTES)
        except OSError as exc:
            if exc.errno not in _NOTHING_WAITING:
                result.errors = [exc.strerror or str(exc)]
            break
        if not data:
            break
        if address != peer:
            peer = address
            _note_peer(conn, address)
        size = len(data)
        if (
            size > _MAVLINK2_OVERHEAD_BYTES
            and data[0] == _MAVLINK2_MAGIC
            and data[2] == 0  # incompat_flags: not signed
            and size == data[1] + _MAVLINK2_OVERHEAD_BYTES
        ):
            try:
                msg = decode(bytearray(data))
            except Exception:  # pymavlink's MAVError (bad CRC...) or a struct error: garbage
                result.bad_packets += 1
                continue
            messages.append(msg)
            addresses.append(address)
            continue
        for msg in parser.parse_buffer(data) or ():
            if msg.get_type() == "BAD_DATA":
                result.bad_packets += 1
            else:
                messages.append(msg)
                addresses.append(address)
        if parser.buf_len() > 0:
            result.bad_packets += 1  # a truncated packet at the end of the datagram
            _discard_partial(parser)
    return result


def _note_peer(conn: Any, address: Hashable) -> None:
    """What pymavlink's ``mavudp.recv`` records about the sender, so ``write`` still reaches it
    (a listening socket answers every peer it heard from; a broadcast one the latest). Done
    when the sender changes, not per datagram: the liveness it records is in seconds anyway,
    and the caller drains at least every ``ClientSettings.poll_interval_s``."""
    if getattr(conn, "udp_server", False):
        clients = getattr(conn, "clients", None)
        if clients is not None:
            clients.add(address)
            conn.clients_last_alive[address] = time.time()
        else:  # older pymavlink: one peer, the latest
            conn.last_address = address
    elif getattr(conn, "broadcast", False):
        conn.last_address = address


def _discard_partial(parser: Any) -> None:
    """Drop the parser's unfinished packet (pymavlink keeps it in these three attributes)."""
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = _MAVLINK1_HEADER_BYTES + 2
