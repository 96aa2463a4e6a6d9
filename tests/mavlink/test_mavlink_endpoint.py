"""Endpoint robustness and bookkeeping: garbage input, stats, lifecycle, settings."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from mavlink_testkit import (
    GCS_COMPONENT,
    GCS_SYSTEM,
    ManualClock,
    Peer,
    free_udp_port,
    make_estimate,
    make_sample,
    of_type,
)
from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink import DEFAULT_ENDPOINT_SETTINGS, EndpointSettings, MavlinkEndpoint
from bridge.mavlink.commands import MAV_CMD_GET_MESSAGE_INTERVAL


def listening_endpoint(endpoints, clock):
    port = free_udp_port()
    return endpoints(f"udpin:127.0.0.1:{port}", clock=clock), port


def poll_until(endpoint, condition, timeout_s: float = 2.0) -> list:
    requests = []
    deadline = time.monotonic() + timeout_s
    while not condition():
        requests.extend(endpoint.poll())
        assert time.monotonic() < deadline, f"condition not met; stats {endpoint.stats}"
        time.sleep(0.001)
    return requests


def test_garbage_is_counted_and_does_not_stop_the_endpoint(endpoints, clock):
    endpoint, port = listening_endpoint(endpoints, clock)
    rng = np.random.default_rng(1234)
    gcs = mavlink2.MAVLink(None, srcSystem=GCS_SYSTEM, srcComponent=GCS_COMPONENT)

    def request(seq: int) -> bytes:  # GET_MESSAGE_INTERVAL with the sequence in param2
        msg = mavlink2.MAVLink_command_long_message(
            1, 1, MAV_CMD_GET_MESSAGE_INTERVAL, 0, 30, seq, 0, 0, 0, 0, 0
        )
        return msg.pack(gcs)

    corrupted = bytearray(request(0))
    corrupted[-1] ^= 0xFF  # bad CRC
    garbage = [rng.bytes(int(n)) for n in rng.integers(1, 300, 40)]
    garbage += [
        b"\xfd" * 20,
        request(0)[:7],
        request(0)[:-1],
        bytes(corrupted),
        b"\xfe\x05\x00",
        b"hello\n",
        b"",
    ]
    acks = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.connect(("127.0.0.1", port))
        s.setblocking(False)
        # Each bad datagram is followed by a good one: truncated packets must not swallow it.
        for chunk in garbage:
            s.send(chunk)
            s.send(request(1))
        deadline = time.monotonic() + 2.0
        while acks < len(garbage) and time.monotonic() < deadline:
            endpoint.poll()
            try:
                data = s.recv(300)
            except BlockingIOError:
                continue
            for msg in gcs.parse_buffer(data) or []:
                acks += msg.get_type() == "COMMAND_ACK"
    stats = endpoint.stats
    assert acks == len(garbage)
    # Random bytes can form a packet with an unknown id (those carry no checkable CRC).
    assert stats.packets_received >= len(garbage)
    assert stats.bad_packets >= len(garbage) - 1  # every non-empty bad datagram, at least once
    assert stats.connections[0].receive_errors == 0


def test_stats_count_traffic_per_connection(peers, endpoints, clock):
    a, b = peers(), peers()
    endpoint = endpoints(a.bridge_output, b.bridge_output, clock=clock)
    endpoint.tick()  # HEARTBEAT + SYS_STATUS to both
    a.wait_type("SYS_STATUS")
    b.wait_type("SYS_STATUS")
    a.command_long(MAV_CMD_GET_MESSAGE_INTERVAL, (30,))
    a.wait_type("MESSAGE_INTERVAL", pump=endpoint.poll)
    stats = endpoint.stats
    sa, sb = stats.connections
    assert (sa.connection, sb.connection) == (a.bridge_output, b.bridge_output)
    assert (sa.packets_sent, sa.packets_received) == (4, 1)  # 2 tick + ACK + MESSAGE_INTERVAL
    assert (sb.packets_sent, sb.packets_received) == (2, 0)
    assert (stats.packets_sent, stats.packets_received, stats.bad_packets) == (6, 1, 0)
    assert sa.send_errors == sa.receive_errors == 0


def test_closed_endpoint_sends_nothing_and_keeps_its_stats(peers, clock):
    peer = peers()
    endpoint = MavlinkEndpoint(EndpointSettings(outputs=(peer.bridge_output,)), clock=clock)
    endpoint.publish(make_sample(0.0), make_estimate(0.0))  # before open: nothing, no error
    endpoint.tick()
    assert endpoint.poll() == []
    with endpoint:
        assert endpoint.is_open
        endpoint.tick()
        peer.wait_type("HEARTBEAT")
    assert not endpoint.is_open
    endpoint.tick()
    endpoint.publish(make_sample(0.1), make_estimate(0.1))
    endpoint.statustext(4, "after close")
    endpoint.close()
    assert endpoint.stats.packets_sent == 2
    time.sleep(0.05)
    assert of_type(peer.drain(), "STATUSTEXT") == []


def test_reopen_after_close(peers, clock):
    peer = peers()
    endpoint = MavlinkEndpoint(EndpointSettings(outputs=(peer.bridge_output,)), clock=clock)
    endpoint.open()
    endpoint.open()  # already open: nothing happens
    endpoint.close()
    endpoint.open()
    try:
        endpoint.tick()
        assert peer.wait_type("HEARTBEAT").system_status == 1
    finally:
        endpoint.close()


def test_default_clock_counts_from_construction():
    peer = Peer()
    try:
        before = time.monotonic()
        endpoint = MavlinkEndpoint(
            EndpointSettings(outputs=(peer.bridge_output,), heartbeat_rate_hz=0)
        )
        endpoint.open()
        endpoint.publish(make_sample(0.0), make_estimate(0.0, mag_heading_rad=1.0))
        time.sleep(0.2)
        endpoint.tick()
        most_ms = (time.monotonic() - before) * 1000.0
        heading = peer.wait_type("NAMED_VALUE_FLOAT")
        assert 200 <= heading.time_boot_ms <= most_ms + 1
    finally:
        endpoint.close()
        peer.close()


def test_settings_defaults_and_validation():
    s = DEFAULT_ENDPOINT_SETTINGS
    assert s.outputs == ("udpout:127.0.0.1:14550",)
    assert (s.system_id, s.component_id) == (1, 1)
    assert (s.imu_rate_hz, s.attitude_rate_hz, s.position_rate_hz) == (50.0, 50.0, 10.0)
    assert (s.heartbeat_rate_hz, s.sys_status_rate_hz, s.mag_heading_rate_hz) == (1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="system_id"):
        EndpointSettings(system_id=0)
    with pytest.raises(ValueError, match="component_id"):
        EndpointSettings(component_id=256)
    with pytest.raises(ValueError, match="imu_rate_hz must be a finite rate >= 0 Hz"):
        EndpointSettings(imu_rate_hz=-1.0)
    with pytest.raises(ValueError, match="attitude_rate_hz"):
        EndpointSettings(attitude_rate_hz=float("nan"))
    with pytest.raises(ValueError, match="tuple of connection strings"):
        EndpointSettings(outputs="udpout:127.0.0.1:14550")  # type: ignore[arg-type]


def test_set_sample_rate_rejects_nonsense():
    endpoint = MavlinkEndpoint(clock=ManualClock())
    for bad in (0.0, -5.0, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="sample rate"):
            endpoint.set_sample_rate(bad)
