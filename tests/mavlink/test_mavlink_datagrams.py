"""The messages of one sample leave in one datagram per ground station
(``one_datagram_per_sample``), and one packet per datagram when that is turned off. A raw UDP
socket on 127.0.0.1 receives them; pymavlink on this side parses every packet of each one."""

from __future__ import annotations

import select
import socket
import time

import pytest
from mavlink_testkit import free_udp_port, make_endpoint, make_estimate, make_sample
from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink.connection import split_packets
from bridge.mavlink.udp_transport import MAX_DATAGRAM_BYTES


def datagrams_of_one_sample(one_datagram: bool) -> list[bytes]:
    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", port))
        endpoint = make_endpoint(f"udpout:127.0.0.1:{port}", one_datagram_per_sample=one_datagram)
        try:
            endpoint.set_sample_rate(200.0)
            endpoint.publish(make_sample(1.0), make_estimate(1.0))  # the first: every stream
        finally:
            endpoint.close()
        got: list[bytes] = []
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            if not select.select([sock], [], [], 0.1)[0]:
                if got:
                    break
                continue
            got.append(sock.recv(65536))
    return got


@pytest.mark.parametrize("one_datagram", [True, False])
def test_a_samples_messages_share_a_datagram_unless_told_not_to(one_datagram: bool) -> None:
    got = datagrams_of_one_sample(one_datagram)
    parser = mavlink2.MAVLink(None)
    names = []
    for datagram in got:
        assert len(datagram) <= MAX_DATAGRAM_BYTES
        packets = split_packets(datagram)
        assert packets is not None
        if not one_datagram:
            assert len(packets) == 1
        names += [msg.get_type() for msg in parser.parse_buffer(datagram) or []]
    expected = {"RAW_IMU", "SCALED_IMU", "HIGHRES_IMU", "ATTITUDE", "ATTITUDE_QUATERNION"}
    assert expected <= set(names)
    assert len(names) == len(set(names)), "each message once"
    if one_datagram:
        total = sum(len(datagram) for datagram in got)
        assert total <= MAX_DATAGRAM_BYTES  # the first sample's messages fit in one
        assert len(got) == 1
    else:
        assert len(got) == len(names)


def test_gathered_packets_are_split_below_the_datagram_limit_in_order() -> None:
    from bridge.mavlink.udp_transport import DatagramWriter

    with (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx,
    ):
        rx.bind(("127.0.0.1", 0))
        writer = DatagramWriter(tx, rx.getsockname())
        packets = [bytes([k]) * 300 for k in range(10)]
        writer.begin()
        for packet in packets:
            writer.write(packet)
        writer.end()
        writer.write(b"after")  # not gathering any more: a datagram of its own
        got = []
        while select.select([rx], [], [], 1.0)[0]:
            got.append(rx.recv(65536))
            if got[-1] == b"after":
                break
    assert got[-1] == b"after"
    assert all(len(datagram) <= MAX_DATAGRAM_BYTES for datagram in got)
    assert b"".join(got[:-1]) == b"".join(packets)
    assert len(got) - 1 == 3  # 4 packets of 300 bytes fit under 1400, then 4, then 2
