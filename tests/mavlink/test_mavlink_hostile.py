"""Hostile and careless traffic on a listening endpoint: floods are rate-limited per sender,
garbage and messages for others change nothing, bad parameter writes are answered."""

from __future__ import annotations

import logging
import math
import time

import numpy as np
import pytest
from clients_testkit import Station, handled, listening, packet, poll_until, raw_socket
from mavlink_testkit import GCS_COMPONENT, GCS_SYSTEM, free_udp_port, of_type, publish_run, texts
from pymavlink.dialects.v20 import common as mavlink2
from test_mavlink_clients import join, settle
from test_mavlink_params import make_table

from bridge.mavlink import EndpointSettings, MavlinkEndpoint
from bridge.mavlink.commands import MAV_CMD_REQUEST_MESSAGE, MAV_CMD_SET_MESSAGE_INTERVAL
from bridge.mavlink.links import MAX_DATAGRAMS_PER_RECEIVE
from bridge.mavlink.requests import SetParameter
from bridge.mavlink.streams import MSG_ATTITUDE

REAL32, INT32, REAL64 = 9, 6, 10


@pytest.fixture
def stations():
    made: list[Station] = []

    def make(port: int, **kwargs) -> Station:
        station = Station(port, **kwargs)
        made.append(station)
        return station

    yield make
    for station in made:
        station.close()


def send_in_chunks(
    endpoint, sock, datagrams: list[bytes], chunk: int = 50, answers: list | None = None
) -> None:
    """Send ``datagrams``, ``chunk`` at a time, each chunk taken off the socket before the
    next (so the kernel drops none and the counts are exact); what comes back to ``sock`` is
    parsed into ``answers``."""
    parser = mavlink2.MAVLink(None)
    for start in range(0, len(datagrams), chunk):
        before = handled(endpoint)
        part = datagrams[start : start + chunk]
        for data in part:
            sock.send(data)
        wanted = before + len(part)
        poll_until(endpoint, lambda n=wanted: handled(endpoint) >= n, timeout_s=5.0)
        if answers is not None:
            answers.extend(receive_all(sock, parser))


def receive_all(sock, parser, quiet_s: float = 0.0) -> list:
    """Every message waiting on non-blocking ``sock``, reading on until it has been quiet for
    ``quiet_s``."""
    out: list = []
    last = time.monotonic()
    while True:
        try:
            out.extend(parser.parse_buffer(sock.recv(300)) or [])
            last = time.monotonic()
        except BlockingIOError:
            if time.monotonic() - last >= quiet_s:
                return out
            time.sleep(0.001)


def ping(seq: int) -> bytes:
    return packet(mavlink2.MAVLink_ping_message(seq, seq, 0, 0))


def test_a_ping_flood_is_limited_per_sender(endpoints, stations, clock):
    endpoint, port = listening(
        endpoints, clock=clock, client_messages_per_s=200.0, client_message_burst=400
    )
    flooder, other = raw_socket(port), stations(port)
    join(endpoint, other)
    try:
        flooder.setblocking(False)
        answers: list = []
        send_in_chunks(endpoint, flooder, [ping(k) for k in range(1000)], answers=answers)
        answers += receive_all(flooder, mavlink2.MAVLink(None), quiet_s=0.1)
        assert (
            len(of_type(answers, "PING")) == 400
        )  # the burst; the clock stood still, so nothing refilled
        assert endpoint.stats.connections[0].rate_limited == 600
        # The other client's share is untouched.
        other.mav.ping_send(7, 7, 0, 0)
        poll_until(endpoint, lambda: bool(of_type(other.read(), "PING")) or False)
        # A second later the flooder has 200 more.
        clock.now_s = 1.0
        send_in_chunks(endpoint, flooder, [ping(k) for k in range(300)])
        assert endpoint.stats.connections[0].rate_limited == 700
    finally:
        flooder.close()


def test_a_request_flood_does_not_change_another_clients_streams(endpoints, stations, clock):
    endpoint, port = listening(endpoints, clock=clock)
    endpoint.set_sample_rate(200.0)
    good = stations(port)
    join(endpoint, good)
    flooder = raw_socket(port)
    request = packet(
        mavlink2.MAVLink_command_long_message(
            1, 1, MAV_CMD_REQUEST_MESSAGE, 0, MSG_ATTITUDE, 0, 0, 0, 0, 0, 0
        )
    )
    try:
        for second in range(3):
            for k in range(200):
                t = second + k / 200.0
                clock.now_s = t
                for _ in range(10):
                    flooder.send(request)  # 2000 requests/s
                publish_run(endpoint, t, 1)
                endpoint.poll()
                good.read()
        settle(good)
    finally:
        flooder.close()
    attitude = [m for m in of_type(good.received, "ATTITUDE")]
    assert len(attitude) == 150
    assert endpoint.stats.connections[0].rate_limited > 0


def test_garbage_from_a_client_changes_nothing(endpoints, stations, clock):
    endpoint, port = listening(endpoints, clock=clock)
    endpoint.set_sample_rate(200.0)
    gcs = stations(port)
    join(endpoint, gcs)
    rng = np.random.default_rng(7)
    good = packet(mavlink2.MAVLink_command_long_message(1, 1, 511, 0, 30, -1, 0, 0, 0, 0, 0))
    datagrams = [rng.bytes(int(n)) for n in rng.integers(1, 600, 200)]
    datagrams += [good[:k] for k in range(1, len(good))]  # every truncation of a real command
    datagrams += [b"\xfd" + rng.bytes(300) for _ in range(50)]  # MAVLink 2 magic, then noise
    sock = gcs.conn.port  # the client's own socket: garbage from a known sender
    target = ("127.0.0.1", port)
    requests: list = []
    for data in datagrams:
        sock.sendto(data, target)
        requests += endpoint.poll()
    poll_until(endpoint, lambda: endpoint.stats.bad_packets >= len(datagrams) - 5)
    assert requests == []
    client = endpoint._links[0].clients[0]
    assert client.schedule.interval_us(MSG_ATTITUDE) == 20000
    assert endpoint.stats.clients == 1
    gcs.mav.ping_send(1, 1, 0, 0)
    poll_until(endpoint, lambda: bool(of_type(gcs.read(), "PING")))


def test_messages_for_other_ids_change_nothing(endpoints, stations, clock):
    endpoint, port = listening(endpoints, clock=clock)
    endpoint.set_parameters(make_table())
    gcs = stations(port)
    join(endpoint, gcs)
    before = handled(endpoint)
    for target in ((2, 1), (1, 2), (2, 0), (0, 5)):
        gcs.mav.command_long_send(*target, MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, -1, 0, 0, 0, 0, 0)
        gcs.mav.command_long_send(*target, 246, 0, 1, 0, 0, 0, 0, 0, 0)  # reboot
        gcs.mav.request_data_stream_send(*target, 0, 0, 0)
        gcs.mav.param_set_send(*target, b"CF", 0.5, REAL32)
        gcs.mav.param_request_list_send(*target)
    requests = poll_until(endpoint, lambda: handled(endpoint) >= before + 20)
    requests += endpoint.poll()
    settle(gcs)
    assert requests == []
    assert [m.get_type() for m in gcs.received] == []
    assert endpoint._links[0].clients[0].schedule.interval_us(MSG_ATTITUDE) == 20000


def send_set(gcs: Station, name: bytes, value: float, kind: int) -> None:
    gcs.mav.param_set_send(1, 1, name, value, kind)


@pytest.mark.parametrize(
    ("name", "value", "kind"),
    [
        (b"CF", 0.37, INT32),  # a float parameter written as a non-whole int: bytewise, huge
        (b"CF", 0.5, REAL64),  # a type PARAM_SET's float cannot carry
        (b"CF", math.nan, REAL32),
        (b"CF", math.inf, REAL32),
        (b"CF", 7.0, REAL32),  # out of range
        (b"AHRS_ORIENTATION", 2.5, REAL32),  # an int parameter written as a fraction
        (b"AHRS_ORIENTATION", 99.0, INT32),
        (b"SR_MODE", 1.0, INT32),  # not one of its values
    ],
)
def test_a_bad_parameter_write_is_answered_with_the_unchanged_value(
    endpoints, stations, clock, name, value, kind
):
    endpoint, port = listening(endpoints, clock=clock)
    table = make_table()
    endpoint.set_parameters(table)
    gcs = stations(port)
    join(endpoint, gcs)
    send_set(gcs, name, value, kind)
    requests = poll_until(endpoint, lambda: bool(of_type(gcs.read(), "PARAM_VALUE")))
    requests += endpoint.poll()
    settle(gcs)
    assert not [r for r in requests if isinstance(r, SetParameter)]
    (answer,) = of_type(gcs.received, "PARAM_VALUE")
    wanted = name.decode()
    assert answer.param_id == wanted
    assert answer.param_value == pytest.approx(table.value(wanted))
    assert texts(gcs.received)  # and why


def test_an_unknown_parameter_is_answered_with_a_warning(endpoints, stations, clock):
    endpoint, port = listening(endpoints, clock=clock)
    endpoint.set_parameters(make_table())
    gcs = stations(port)
    join(endpoint, gcs)
    send_set(gcs, b"NO_SUCH_PARAM", 1.0, REAL32)
    gcs.mav.param_request_read_send(1, 1, b"\xff\xfe\x00", -1)
    gcs.mav.param_request_read_send(1, 1, b"", 30000)
    requests = poll_until(endpoint, lambda: len(texts(gcs.read() and gcs.received)) >= 3)
    assert requests == []
    assert of_type(gcs.received, "PARAM_VALUE") == []


def random_message(rng: np.random.Generator, cls: type) -> object:
    """An instance of pymavlink message class ``cls`` with random field values, odd floats
    (NaN, infinities, huge, whole) included."""
    values = []
    for index, field in enumerate(cls.fieldnames):
        kind = cls.fieldtypes[index]
        length = cls.array_lengths[cls.ordered_fieldnames.index(field)]
        if kind == "char":
            values.append(bytes(rng.integers(0, 256, int(rng.integers(0, max(length, 1) + 1)))))
            continue

        def one(kind: str = kind) -> float | int:
            if kind in ("float", "double"):
                pick = int(rng.integers(0, 6))
                return [
                    math.nan,
                    math.inf,
                    -math.inf,
                    1e38,
                    float(rng.integers(-5, 300)),
                    float(rng.normal() * 1e5),
                ][pick]
            bits = int("".join(c for c in kind if c.isdigit()))
            if kind.startswith("u"):
                return int(rng.integers(0, 2**bits, dtype=np.uint64))
            return int(rng.integers(-(2 ** (bits - 1)), 2 ** (bits - 1)))

        values.append([one() for _ in range(length)] if length else one())
    return cls(*values)


HANDLED = (
    mavlink2.MAVLink_command_long_message,
    mavlink2.MAVLink_command_int_message,
    mavlink2.MAVLink_command_ack_message,
    mavlink2.MAVLink_request_data_stream_message,
    mavlink2.MAVLink_ping_message,
    mavlink2.MAVLink_param_request_list_message,
    mavlink2.MAVLink_param_request_read_message,
    mavlink2.MAVLink_param_set_message,
    mavlink2.MAVLink_file_transfer_protocol_message,
    mavlink2.MAVLink_heartbeat_message,
    mavlink2.MAVLink_statustext_message,
)


def test_random_messages_never_stop_the_endpoint(endpoints, stations, clock, caplog):
    endpoint, port = listening(
        endpoints, clock=clock, client_messages_per_s=1e6, client_message_burst=100_000
    )
    endpoint.set_sample_rate(200.0)
    endpoint.set_parameters(make_table())
    gcs = stations(port)
    join(endpoint, gcs)
    rng = np.random.default_rng(2026)
    datagrams = []
    for _ in range(1500):
        cls = HANDLED[int(rng.integers(0, len(HANDLED)))]
        msg = random_message(rng, cls)
        if rng.random() < 0.7:  # mostly addressed to us, so the handlers see them
            for attr in ("target_system", "target_component"):
                if hasattr(msg, attr):
                    setattr(msg, attr, int(rng.integers(0, 2)))
        datagrams.append(packet(msg, GCS_SYSTEM, GCS_COMPONENT))
    sock = raw_socket(port)
    try:
        with caplog.at_level(logging.WARNING):
            send_in_chunks(endpoint, sock, datagrams)
            for k in range(20):
                clock.now_s = 0.05 * k
                endpoint.tick()
                publish_run(endpoint, clock.now_s, 1)
    finally:
        sock.close()
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert endpoint.stats.connections[0].refused == 0
    gcs.mav.ping_send(5, 5, 0, 0)
    poll_until(endpoint, lambda: bool(of_type(gcs.read(), "PING")))


class Refusing(MavlinkEndpoint):
    """An endpoint that authorizes nothing but HEARTBEAT (as a signing check would refuse
    unsigned packets)."""

    def _authorized(self, client, msg) -> bool:
        return msg.get_type() == "HEARTBEAT"


def test_unauthorized_messages_reach_no_handler(clock, stations):
    port = free_udp_port()
    endpoint = Refusing(EndpointSettings(outputs=(f"udpin:127.0.0.1:{port}",)), clock=clock)
    endpoint.open()
    try:
        endpoint.set_parameters(make_table())
        stranger = raw_socket(port)
        stranger.send(ping(1))  # refused: does not make it a client
        poll_until(endpoint, lambda: endpoint.stats.packets_rejected == 1)
        stranger.close()
        assert endpoint.stats.clients == 0
        gcs = stations(port)
        join(endpoint, gcs)
        gcs.mav.param_set_send(1, 1, b"CF", 0.5, REAL32)
        gcs.mav.command_long_send(1, 1, 246, 0, 1, 0, 0, 0, 0, 0, 0)
        gcs.mav.request_data_stream_send(1, 1, 0, 0, 0)
        requests = poll_until(endpoint, lambda: endpoint.stats.packets_rejected == 4)
        requests += endpoint.poll()
        settle(gcs)
        assert requests == []
        assert [m.get_type() for m in gcs.received] == []
    finally:
        endpoint.close()


def test_one_poll_takes_a_bounded_number_of_datagrams(endpoints, stations, clock):
    endpoint, port = listening(
        endpoints, clock=clock, client_messages_per_s=1e6, client_message_burst=100_000
    )
    gcs = stations(port)
    join(endpoint, gcs)
    sock = raw_socket(port)
    try:
        count = 2 * MAX_DATAGRAMS_PER_RECEIVE + 50
        for k in range(count):
            sock.send(ping(k))
        time.sleep(0.05)
        before = handled(endpoint)
        endpoint.poll()
        assert 0 < handled(endpoint) - before <= MAX_DATAGRAMS_PER_RECEIVE
        poll_until(endpoint, lambda: handled(endpoint) >= before + count)
    finally:
        sock.close()
