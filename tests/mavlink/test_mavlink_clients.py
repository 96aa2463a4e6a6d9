"""Who the endpoint talks to: udpin clients that come, time out and are capped, a udpout
output that hears only its destination, and each client's own streams."""

from __future__ import annotations

import logging
import time

from clients_testkit import (
    Station,
    heartbeat_packet,
    join,
    listening,
    packet,
    poll_until,
    raw_socket,
    wait_kinds,
)
from mavlink_testkit import Peer, connect, of_type, publish_run
from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink.commands import MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, MAV_CMD_SET_MESSAGE_INTERVAL
from bridge.mavlink.requests import ResetEstimator
from bridge.mavlink.streams import MSG_ATTITUDE, MSG_HEARTBEAT


def settle(station: Station, quiet_s: float = 0.1) -> None:
    """Read until nothing more has arrived for ``quiet_s`` (what was sent has arrived)."""
    last = time.monotonic()
    while time.monotonic() - last < quiet_s:
        if station.read():
            last = time.monotonic()
        time.sleep(0.002)


def test_a_udpin_client_is_served_until_it_falls_silent(endpoints, stations, clock):
    endpoint, port = listening(endpoints, clock=clock, client_timeout_s=5.0)
    gcs = stations(port)
    join(endpoint, gcs)
    endpoint.tick()
    assert wait_kinds(gcs, "HEARTBEAT", 1)
    clock.now_s = 4.9
    endpoint.poll()
    assert endpoint.stats.clients == 1
    clock.now_s = 5.1
    endpoint.poll()
    assert endpoint.stats.clients == 0
    sent = endpoint.stats.packets_sent
    endpoint.tick()
    assert endpoint.stats.packets_sent == sent  # nobody left to send to
    join(endpoint, gcs)  # speaking again makes it a client again
    endpoint.tick()
    settle(gcs)
    assert endpoint.stats.packets_sent > sent


def test_senders_of_garbage_never_become_clients(endpoints, stations, clock):
    endpoint, port = listening(endpoints, clock=clock)
    gcs = stations(port)
    join(endpoint, gcs)
    sockets = [raw_socket(port) for _ in range(37)]
    try:
        for s in sockets:
            s.send(b"\x00")
        poll_until(endpoint, lambda: endpoint.stats.bad_packets >= 37)
    finally:
        for s in sockets:
            s.close()
    assert endpoint.stats.clients == 1
    sent = endpoint.stats.packets_sent
    clock.now_s = 1.0
    endpoint.tick()
    assert endpoint.stats.packets_sent - sent == 2  # HEARTBEAT and SYS_STATUS, to one client


def test_clients_beyond_the_limit_are_ignored_counted_and_logged_once(
    endpoints, stations, clock, caplog
):
    endpoint, port = listening(endpoints, clock=clock, max_clients=3)
    first = [stations(port) for _ in range(3)]
    for gcs in first:
        join(endpoint, gcs)
    extra = [raw_socket(port) for _ in range(5)]
    try:
        with caplog.at_level(logging.WARNING, logger="bridge.mavlink"):
            for s in extra:
                s.send(heartbeat_packet())
                s.send(heartbeat_packet())
            poll_until(endpoint, lambda: endpoint.stats.packets_rejected >= 10)
        assert endpoint.stats.clients == 3
        full = [r for r in caplog.records if "already serves 3 clients" in r.getMessage()]
        assert len(full) == 1
        # A client that times out frees its place for a new sender.
        clock.now_s = 6.0
        for gcs in first[:2]:
            gcs.heartbeat()
        poll_until(endpoint, lambda: endpoint.stats.clients == 2)
        extra[0].send(heartbeat_packet())
        poll_until(endpoint, lambda: endpoint.stats.clients == 3)
    finally:
        for s in extra:
            s.close()


def test_each_client_gets_its_own_pymavlink_object(endpoints, stations, clock):
    endpoint, port = listening(endpoints, clock=clock)
    a = stations(port)
    join(endpoint, a)
    for _ in range(3):
        clock.now_s += 1.0
        endpoint.tick()
    b = stations(port)
    join(endpoint, b)
    clock.now_s += 1.0
    endpoint.tick()
    assert wait_kinds(b, "SYS_STATUS", 1)
    # b's first packet starts b's own sequence; a's has gone on counting.
    assert b.received[0].get_seq() == 0
    assert wait_kinds(a, "SYS_STATUS", 4)[-1].get_seq() == 7
    clients = [c for link in endpoint._links for c in link.clients]
    assert len({id(c.mav) for c in clients}) == 2


def test_a_stream_request_changes_only_its_senders_streams(endpoints, stations, clock):
    endpoint, port = listening(endpoints, clock=clock)
    endpoint.set_sample_rate(200.0)
    a, b = stations(port), stations(port)
    join(endpoint, a)
    join(endpoint, b)
    a.mav.request_data_stream_send(1, 1, 0, 0, 0)  # all streams, stop
    b.mav.command_long_send(
        1, 1, MAV_CMD_SET_MESSAGE_INTERVAL, 0, MSG_ATTITUDE, 100_000, 0, 0, 0, 0, 0
    )
    poll_until(endpoint, lambda: endpoint.stats.packets_received >= 4)
    assert wait_kinds(b, "COMMAND_ACK", 1)
    publish_run(endpoint, 0.0, 200, a, b)  # 1 s of samples
    settle(a)
    settle(b)
    assert of_type(a.received, "ATTITUDE") == []
    assert len(of_type(b.received, "ATTITUDE")) == 10
    assert len(of_type(b.received, "RAW_IMU")) == 50
    c = stations(port)  # a newcomer starts from the configured rates
    join(endpoint, c)
    publish_run(endpoint, 1.0, 200, a, b, c)
    settle(c)
    assert len(of_type(c.received, "ATTITUDE")) == 50


def test_stream_requests_are_logged_with_who_asked(endpoints, stations, clock, caplog):
    endpoint, port = listening(endpoints, clock=clock)
    gcs = stations(port)
    join(endpoint, gcs)
    host, sport = gcs.address
    with caplog.at_level(logging.INFO, logger="bridge.mavlink"):
        gcs.mav.request_data_stream_send(1, 1, 0, 4, 1)  # MAVProxy's request
        gcs.mav.command_long_send(
            1, 1, MAV_CMD_SET_MESSAGE_INTERVAL, 0, MSG_HEARTBEAT, 1, 0, 0, 0, 0, 0
        )
        poll_until(endpoint, lambda: endpoint.stats.packets_received >= 3)
    lines = [r.getMessage() for r in caplog.records if r.levelno == logging.INFO]
    who = f"{host}:{sport} on udpin:127.0.0.1:{port} (system 255, component 190)"
    assert f"REQUEST_DATA_STREAM from {who}: all streams to 4 Hz" in lines
    assert f"SET_MESSAGE_INTERVAL from {who}: HEARTBEAT to 1 us (capped at 20000 us)" in lines


def test_request_data_stream_can_be_ignored(endpoints, stations, clock, caplog):
    endpoint, port = listening(endpoints, clock=clock, accept_request_data_stream=False)
    endpoint.set_sample_rate(200.0)
    gcs = stations(port)
    join(endpoint, gcs)
    with caplog.at_level(logging.INFO, logger="bridge.mavlink"):
        gcs.mav.request_data_stream_send(1, 1, 0, 4, 1)
        poll_until(endpoint, lambda: endpoint.stats.packets_received >= 2)
    assert any("ignoring REQUEST_DATA_STREAM" in r.getMessage() for r in caplog.records)
    publish_run(endpoint, 0.0, 200, gcs)
    settle(gcs)
    assert len(of_type(gcs.received, "ATTITUDE")) == 50


def test_an_absurd_interval_is_capped(endpoints, stations, clock):
    endpoint, port = listening(endpoints, clock=clock)
    endpoint.set_sample_rate(200.0)
    gcs = stations(port)
    join(endpoint, gcs)
    schedule = endpoint._links[0].clients[0].schedule
    ids = (26, 27, 30, 31, 32, 105, 331, 0, 1, 251, 252)  # every stream, and HEARTBEAT
    for msg_id in ids:
        gcs.mav.command_long_send(1, 1, MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1, 0, 0, 0, 0, 0)
    poll_until(endpoint, lambda: endpoint.stats.packets_received >= 1 + len(ids))
    assert schedule.interval_us(MSG_ATTITUDE) == 5000  # the sample period
    assert schedule.interval_us(MSG_HEARTBEAT) == 20000  # clock_stream_max_hz
    publish_run(endpoint, 0.0, 200, gcs)
    for k in range(100):  # 1 s of ticks every 10 ms
        clock.now_s = k * 0.01
        endpoint.tick()
        gcs.read()
    settle(gcs)
    assert len(of_type(gcs.received, "ATTITUDE")) == 200
    assert len(of_type(gcs.received, "HEARTBEAT")) <= 51


def test_udpout_binds_to_the_interface_that_reaches_its_destination(peers, endpoints, clock):
    peer = peers()
    endpoint = endpoints(peer.bridge_output, clock=clock)
    link = endpoint._links[0]
    assert link.udp.local_address[0] == "127.0.0.1"


def test_udpout_hears_only_its_destination(peers, endpoints, clock):
    peer = peers()
    endpoint = endpoints(peer.bridge_output, clock=clock)
    connect(peer, endpoint)
    local = endpoint._links[0].udp.local_address
    intruder = raw_socket(local[1])
    try:
        reboot = mavlink2.MAVLink_command_long_message(
            1, 1, MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 1, 0, 0, 0, 0, 0, 0
        )
        intruder.send(packet(reboot))
        time.sleep(0.05)
        requests = []
        for _ in range(20):
            requests.extend(endpoint.poll())
        assert requests == []
        assert endpoint.stats.packets_received == 0
        # The destination's own reboot works.
        peer.command_long(MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (1,))
        requests = poll_until(endpoint, lambda: endpoint.stats.packets_received == 1)
        requests += endpoint.poll()
        assert [type(r) for r in requests] == [ResetEstimator]
    finally:
        intruder.close()


def test_udpout_destination_not_listening_yet_is_not_an_error(endpoints, clock):
    peer = Peer()
    port = peer.port
    peer.close()  # nobody listens there now
    endpoint = endpoints(f"udpout:127.0.0.1:{port}", clock=clock)
    for k in range(5):
        clock.now_s = float(k)
        endpoint.tick()
        endpoint.poll()
    later = Peer(port)
    try:
        clock.now_s = 10.0
        endpoint.tick()
        later.wait_type("HEARTBEAT")
        stats = endpoint.stats.connections[0]
        assert stats.send_errors == stats.receive_errors == 0
    finally:
        later.close()
