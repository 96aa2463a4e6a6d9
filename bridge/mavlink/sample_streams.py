"""The sample-driven streams one client gets with one sample, built once for every client.

``MavlinkEndpoint.publish`` asks each client's schedule what is due and hands it here. With
``one_datagram`` the messages of one sample leave in as few datagrams as fit
(``udp_transport.MAX_DATAGRAM_BYTES``): every MAVLink parser reads all the packets of a
datagram (QGroundControl, Mission Planner, MAVProxy and MAVSDK parse a datagram as bytes), and
each datagram saved is a system call and a wake-up of the ground station.

A row with a ``wire`` form goes to a client that does not sign as a packet framed from its
field values (``bridge.mavlink.wire``), the payload packed once for every client; a signing
client gets the pymavlink message, which signs.
"""

from __future__ import annotations

from typing import Any

from bridge.mavlink import registry, wire
from bridge.mavlink.clients import Client

SAMPLE_PLAN = tuple(
    (row.msg_id, row.mag_flagged, row.build, row.wire) for row in registry.SAMPLE_ROWS
)
"""The sample rows unpacked once: this loop runs for every message sent."""
_NOTHING = b""
"""``built``'s entry for a wire form whose fields were None (nothing to send)."""


def send_sample_streams(
    client: Client,
    due: tuple[int, ...],
    changed: tuple[int, ...],
    state: registry.Published,
    now_s: float,
    built: dict[tuple[int, ...], Any],
    one_datagram: bool,
) -> None:
    """Send ``client`` its ``due`` streams and those whose value ``changed`` (while their
    stream is on), stamped ``now_s``; ``built`` keeps each message built for the sample (and
    each payload packed, keyed with a third element)."""
    schedule = client.schedule
    framed = not wire.signs(client.mav)
    batch = one_datagram and client.begin_datagram()
    try:
        for msg_id, mag_flagged, build, form in SAMPLE_PLAN:
            if msg_id not in due and not (
                changed and msg_id in changed and schedule.interval_s(msg_id) is not None
            ):
                continue
            mag_updated = False
            if mag_flagged:
                mag_updated = client.highres_mag_seq != state.mag_seq
                client.highres_mag_seq = state.mag_seq
            if framed and form is not None:
                packed_key = (msg_id, mag_updated, True)
                packed = built.get(packed_key)
                if packed is None:
                    fields = form.fields(state, now_s, mag_updated)
                    packed = _NOTHING if fields is None else wire.payload(form.cls, fields)
                    built[packed_key] = packed
                if packed:
                    client.send_packed(form.cls, packed)
                continue
            key = (msg_id, mag_updated)
            if key in built:
                msg = built[key]
            else:
                msg = built[key] = build(state, now_s, mag_updated)
            if msg is not None:
                client.send(msg)
    finally:
        if batch:
            client.end_datagram()
