"""Connection strings, clear open errors, MAVLink 2 framing on the wire, serial output."""

from __future__ import annotations

import os
import select
import socket
import subprocess
import sys
import textwrap
import time

import pytest
from mavlink_testkit import ManualClock, free_tcp_port, free_udp_port, make_endpoint, of_type
from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink import EndpointError, EndpointSettings, MavlinkEndpoint
from bridge.mavlink.connection import (
    ACCEPTED_FORMS,
    open_connection,
    parse_connection_string,
    read_pending,
)


@pytest.mark.parametrize(
    ("url", "kind", "host", "port", "device", "baud"),
    [
        ("udpin:0.0.0.0:14550", "udpin", "0.0.0.0", 14550, "", 115200),
        ("udpout:127.0.0.1:14551", "udpout", "127.0.0.1", 14551, "", 115200),
        ("udp:127.0.0.1:14552", "udpin", "127.0.0.1", 14552, "", 115200),
        ("tcp:127.0.0.1:5760", "tcp", "127.0.0.1", 5760, "", 115200),
        ("tcpin:0.0.0.0:5760", "tcpin", "0.0.0.0", 5760, "", 115200),
        ("/dev/ttyUSB0", "serial", "", 0, "/dev/ttyUSB0", 115200),
        ("/dev/ttyUSB0,57600", "serial", "", 0, "/dev/ttyUSB0", 57600),
        ("COM3,921600", "serial", "", 0, "COM3", 921600),
    ],
)
def test_accepted_connection_strings(url, kind, host, port, device, baud):
    spec = parse_connection_string(url)
    assert (spec.kind, spec.host, spec.port, spec.device, spec.baud) == (
        kind,
        host,
        port,
        device,
        baud,
    )


@pytest.mark.parametrize(
    ("url", "why"),
    [
        ("", "empty"),
        ("udpin:127.0.0.1", "needs HOST:PORT"),
        ("udpout:127.0.0.1:abc", "'abc' is not a number"),
        ("udpout:127.0.0.1:70000", "out of range"),
        ("udpout:127.0.0.1:0", "out of range"),
        ("serial:/dev/ttyUSB0", "unknown connection type 'serial'"),
        ("ttyUSB0", "neither"),
        ("/dev/ttyUSB0,fast", "'fast' is not a number"),
    ],
)
def test_bad_connection_string_says_what_is_accepted(url, why):
    with pytest.raises(EndpointError) as err:
        MavlinkEndpoint(EndpointSettings(outputs=(url,))).open()
    message = str(err.value)
    assert why in message
    assert repr(url) in message
    assert ACCEPTED_FORMS in message
    for form in (
        "udpin:HOST:PORT",
        "udpout:HOST:PORT",
        "tcp:HOST:PORT",
        "tcpin:HOST:PORT",
        "serial device",
    ):
        assert form in message


def test_busy_udp_port_is_reported():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", 0))
        port = holder.getsockname()[1]
        with pytest.raises(EndpointError) as err:
            make_endpoint(f"udpin:127.0.0.1:{port}")
    message = str(err.value)
    assert f"UDP port {port}" in message
    assert "is another bridge or ground station bound to it?" in message


def test_second_bridge_on_the_same_udp_port_is_refused():
    # pymavlink binds udpin with SO_REUSEADDR, which would let a second bridge share the port
    # silently; the endpoint refuses instead.
    port = free_udp_port()
    first = make_endpoint(f"udpin:127.0.0.1:{port}")
    try:
        with pytest.raises(EndpointError, match=f"UDP port {port} on 127.0.0.1 is already in use"):
            make_endpoint(f"udpin:127.0.0.1:{port}")
    finally:
        first.close()


def test_busy_tcp_port_is_reported():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen(1)
        port = holder.getsockname()[1]
        with pytest.raises(
            EndpointError, match=f"TCP port {port} .*is another bridge or ground station"
        ):
            make_endpoint(f"tcpin:127.0.0.1:{port}")


def test_tcp_connection_refused_is_explained():
    port = free_tcp_port()
    with pytest.raises(EndpointError, match=f"nothing is listening on TCP 127.0.0.1:{port}"):
        make_endpoint(f"tcp:127.0.0.1:{port}")


def test_missing_serial_device_is_reported():
    with pytest.raises(
        EndpointError, match="serial device /dev/imu-bridge-no-such-tty does not exist"
    ):
        make_endpoint("/dev/imu-bridge-no-such-tty,57600")


def test_failed_open_closes_the_outputs_already_opened():
    port = free_udp_port()
    with pytest.raises(EndpointError):
        make_endpoint(f"udpin:127.0.0.1:{port}", "/dev/imu-bridge-no-such-tty")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", port))  # free again


def test_no_outputs_and_duplicate_outputs_are_refused():
    with pytest.raises(EndpointError, match="no MAVLink outputs configured"):
        MavlinkEndpoint(EndpointSettings(outputs=())).open()
    url = f"udpout:127.0.0.1:{free_udp_port()}"
    with pytest.raises(EndpointError, match="listed twice"):
        MavlinkEndpoint(EndpointSettings(outputs=(url, url))).open()


def test_packets_on_the_wire_are_mavlink2():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(2.0)
        endpoint = make_endpoint(f"udpout:127.0.0.1:{rx.getsockname()[1]}", clock=ManualClock())
        try:
            endpoint.tick()
            endpoint.statustext(6, "hello")
            datagrams = [rx.recv(300), rx.recv(300), rx.recv(300)]
        finally:
            endpoint.close()
    for data in datagrams:
        assert data[0] == 0xFD
    # The first is the HEARTBEAT: MAVLink 2 header with message id 0 from system 1 component 1.
    assert data[0] == 0xFD and datagrams[0][5:7] == b"\x01\x01"
    assert int.from_bytes(datagrams[0][7:10], "little") == 0


def test_mavlink2_even_when_pymavlink_was_imported_first_without_it(tmp_path):
    # A fresh interpreter that loads pymavlink before the bridge, with MAVLINK20 unset.
    script = textwrap.dedent(
        """
        import socket, sys
        from pymavlink import mavutil
        assert mavutil.mavlink.WIRE_PROTOCOL_VERSION == "1.0"
        from bridge.mavlink import EndpointSettings, MavlinkEndpoint
        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(2.0)
        port = rx.getsockname()[1]
        ep = MavlinkEndpoint(EndpointSettings(outputs=(f"udpout:127.0.0.1:{port}",)))
        ep.open()
        ep.tick()
        sys.stdout.write(hex(rx.recv(300)[0]))
        """
    )
    env = {k: v for k, v in os.environ.items() if k != "MAVLINK20"}
    out = subprocess.run(
        [sys.executable, "-c", script],
        env=env,
        capture_output=True,
        text=True,
        timeout=30,
        check=True,
    )
    assert out.stdout == "0xfd"


def test_serial_output_on_a_pty_carries_heartbeats():
    master, slave = os.openpty()
    try:
        endpoint = make_endpoint(f"{os.ttyname(slave)},500000", clock=ManualClock())
        try:
            endpoint.tick()
            parser = mavlink2.MAVLink(None)
            parser.robust_parsing = True
            deadline = time.monotonic() + 2.0
            heartbeat = None
            while heartbeat is None and time.monotonic() < deadline:
                if not select.select([master], [], [], 0.1)[0]:
                    continue
                for msg in parser.parse_buffer(os.read(master, 1024)) or []:
                    if msg.get_type() == "HEARTBEAT":
                        heartbeat = msg
        finally:
            endpoint.close()
    finally:
        os.close(master)
        os.close(slave)
    assert heartbeat is not None
    assert (heartbeat.get_srcSystem(), heartbeat.get_srcComponent()) == (1, 1)


def test_tcpin_serves_a_tcp_ground_station_and_survives_its_disconnect():
    port = free_tcp_port()
    clock = ManualClock()
    endpoint = make_endpoint(f"tcpin:127.0.0.1:{port}", clock=clock)
    try:
        gcs = open_connection(f"tcp:127.0.0.1:{port}", 255, 190)
        try:
            gcs.mav.command_long_send(1, 1, 510, 0, 30, 0, 0, 0, 0, 0, 0)  # GET_MESSAGE_INTERVAL
            got: list = []
            deadline = time.monotonic() + 2.0
            while not of_type(got, "MESSAGE_INTERVAL") and time.monotonic() < deadline:
                endpoint.poll()  # accepts the connection, then reads the byte stream
                endpoint.tick()
                got += read_pending(gcs).messages
                time.sleep(0.002)
            assert of_type(got, "COMMAND_ACK")[0].result == 0
            assert of_type(got, "MESSAGE_INTERVAL")[0].interval_us == 20000
            assert of_type(got, "HEARTBEAT")
        finally:
            gcs.close()
        for _ in range(20):  # the peer is gone: reads and writes must not raise
            clock.now_s += 1.0
            endpoint.poll()
            endpoint.tick()
        assert endpoint.stats.packets_received == 1
    finally:
        endpoint.close()


def test_split_packets_reads_the_headers_of_whole_packets() -> None:
    from bridge.mavlink import mavutil
    from bridge.mavlink.connection import split_packets

    mav2 = mavutil.mavlink.MAVLink(None, 1, 1)
    attitude = mavutil.mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    packet = attitude.pack(mav2)
    assert split_packets(packet) == [(mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE, packet)]
    signer = mavutil.mavlink.MAVLink(None, 1, 1)
    signer.signing.secret_key = bytes(32)
    signer.signing.sign_outgoing = True
    signer.signing.link_id = 1
    signed = mavutil.mavlink.MAVLink_statustext_message(4, b"hello", 0, 0).pack(signer)
    mav1 = mavutil.mavlink.MAVLink(None, 1, 1)
    heartbeat = mavutil.mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(
        mav1, force_mavlink1=True
    )
    assert split_packets(packet + signed + heartbeat) == [
        (mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE, packet),
        (mavutil.mavlink.MAVLINK_MSG_ID_STATUSTEXT, signed),
        (mavutil.mavlink.MAVLINK_MSG_ID_HEARTBEAT, heartbeat),
    ]
    # A cut packet, garbage or nothing: not whole packets, so the parser gets it all.
    assert split_packets(packet + packet[:-1]) is None
    assert split_packets(b"\x00" * 20) is None
    assert split_packets(b"") is None


def test_read_pending_skips_unwanted_datagrams_by_their_header():
    listener = open_connection("udpin:127.0.0.1:0", 255, 190)
    try:
        port = listener.port.getsockname()[1]
        sender = mavlink2.MAVLink(None, 1, 1)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
            attitude = mavlink2.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0, 0, 0)
            for _ in range(3):
                out.sendto(attitude.pack(sender), ("127.0.0.1", port))
            text = mavlink2.MAVLink_statustext_message(6, b"Place vehicle level", 0, 0)
            # One datagram of three packets: the wanted one in the middle is parsed alone.
            gathered = attitude.pack(sender) + text.pack(sender) + attitude.pack(sender)
            out.sendto(gathered, ("127.0.0.1", port))
        wanted = frozenset({mavlink2.MAVLINK_MSG_ID_STATUSTEXT})
        got: list = []
        skipped = 0
        deadline = time.monotonic() + 2.0
        while len(got) + skipped < 6 and time.monotonic() < deadline:
            result = read_pending(listener, wanted=wanted)
            got += result.messages
            skipped += result.skipped
            time.sleep(0.002)
        assert [msg.get_type() for msg in got] == ["STATUSTEXT"]
        assert skipped == 5
    finally:
        listener.close()
