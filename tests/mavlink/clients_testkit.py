"""Helpers for the udpin client tests: ground stations that send to a listening endpoint."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from typing import Any

from mavlink_testkit import (
    GCS_COMPONENT,
    GCS_SYSTEM,
    WAIT_S,
    free_udp_port,
    make_endpoint,
    of_type,
)
from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink import MavlinkEndpoint
from bridge.mavlink.connection import open_connection, read_pending


class Station:
    """A pymavlink ground station that sends to the endpoint's udpin port (udpout), as
    QGroundControl or MAVProxy pointed at a listening bridge do."""

    def __init__(self, port: int, system: int = GCS_SYSTEM, component: int = GCS_COMPONENT):
        self.conn = open_connection(f"udpout:127.0.0.1:{port}", system, component)
        self.mav = self.conn.mav
        self.received: list[Any] = []

    @property
    def address(self) -> tuple[str, int]:
        host, port = self.conn.port.getsockname()[:2]
        return ("127.0.0.1" if host == "0.0.0.0" else host, port)

    def heartbeat(self) -> None:
        self.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID

    def read(self) -> list[Any]:
        msgs = read_pending(self.conn, max_messages=100000).messages
        self.received.extend(msgs)
        return msgs

    def close(self) -> None:
        self.conn.close()


def listening(endpoints: Callable[..., MavlinkEndpoint], **settings: Any) -> tuple[Any, int]:
    port = free_udp_port()
    return endpoints(f"udpin:127.0.0.1:{port}", **settings), port


def poll_until(
    endpoint: MavlinkEndpoint, condition: Callable[[], bool], timeout_s: float = WAIT_S
) -> list[Any]:
    """Poll until ``condition`` holds (AssertionError after ``timeout_s``); the requests."""
    requests: list[Any] = []
    deadline = time.monotonic() + timeout_s
    while not condition():
        requests.extend(endpoint.poll())
        assert time.monotonic() < deadline, f"condition not met; stats {endpoint.stats}"
        time.sleep(0.001)
    return requests


def handled(endpoint: MavlinkEndpoint) -> int:
    """Packets the endpoint has taken off its sockets: decoded, undecodable or rejected."""
    stats = endpoint.stats
    return stats.packets_received + stats.packets_rejected


def raw_socket(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.connect(("127.0.0.1", port))
    return s


def packet(msg: Any, system: int = GCS_SYSTEM, component: int = GCS_COMPONENT) -> bytes:
    return bytes(msg.pack(mavlink2.MAVLink(None, srcSystem=system, srcComponent=component)))


def heartbeat_packet(system: int = GCS_SYSTEM, component: int = GCS_COMPONENT) -> bytes:
    return packet(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), system, component)


def endpoint_with(port: int, **settings: Any) -> MavlinkEndpoint:
    return make_endpoint(f"udpin:127.0.0.1:{port}", **settings)


def join(endpoint, station: Station) -> None:
    """``station`` says HEARTBEAT and the endpoint takes it on as a client."""
    before = endpoint.stats.clients
    station.heartbeat()
    poll_until(endpoint, lambda: endpoint.stats.clients == before + 1)


def wait_kinds(station: Station, kind: str, count: int, timeout_s: float = WAIT_S) -> list:
    deadline = time.monotonic() + timeout_s
    while len(of_type(station.received, kind)) < count and time.monotonic() < deadline:
        station.read()
        time.sleep(0.001)
    return of_type(station.received, kind)
