"""The TUI's MAVLink client: rates, heartbeat, STATUSTEXT, commands, against a real endpoint."""

from __future__ import annotations

import math
import random
import socket
import time

import pytest
from tui_testkit import (
    ACCEL_MPS2,
    GYRO_DEG_S,
    HEADING_DEG,
    MAG_UT,
    TEMPERATURE_C,
    BridgeThread,
    PeerVehicle,
    free_udp_port,
    wait_for,
)

from bridge.mavlink import EndpointError, mavutil
from bridge.mavlink.connection import open_connection, read_pending
from bridge.mavlink.endpoint import ResetEstimator
from tui.client import MavlinkClient
from tui.commands import MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
from tui.event_log import LogEntry
from tui.rate_meter import RateMeter
from tui.settings import ClientSettings
from tui.statustext import StatustextAssembler


def reference_rate_hz(arrivals: list[float], now_s: float, window_s: float) -> float:
    """The RateMeter's definition, computed from scratch over the full arrival list."""
    inside = [t for t in arrivals if now_s - window_s <= t <= now_s]
    if len(inside) < 2:
        return 0.0
    seen = inside[-1] - inside[0]
    mean = seen / (len(inside) - 1)
    span = seen + max(0.0, (now_s - inside[-1]) - mean)
    return (len(inside) - 1) / span


def test_rate_meter_is_exact_for_a_periodic_stream_at_any_phase():
    meter = RateMeter(window_s=3.0)
    period_s = 0.02
    for k in range(500):  # 10 s of a 50 Hz stream
        meter.add(k * period_s)
    last = 499 * period_s
    for phase in (0.0, 0.25, 0.5, 0.99):
        assert meter.rate_hz(last + phase * period_s) == pytest.approx(50.0, rel=1e-9)


def test_rate_meter_matches_the_reference_on_a_jittered_stream_that_stops():
    rng = random.Random(7)
    meter = RateMeter(window_s=2.0)
    arrivals: list[float] = []
    t = 0.0
    for _ in range(400):
        t += rng.uniform(0.005, 0.015)  # ~100 Hz with jitter
        arrivals.append(t)
        meter.add(t)
        if rng.random() < 0.1:
            assert meter.rate_hz(t) == pytest.approx(reference_rate_hz(arrivals, t, 2.0))
    # The stream stops: the rate decays monotonically, then reads 0 once the window is empty.
    previous = math.inf
    for dt in (0.0, 0.05, 0.2, 0.5, 1.0, 1.9):
        rate = meter.rate_hz(t + dt)
        assert rate == pytest.approx(reference_rate_hz(arrivals, t + dt, 2.0))
        assert rate <= previous
        previous = rate
    assert 80.0 < meter.rate_hz(t) < 120.0
    assert meter.rate_hz(t + 2.1) == 0.0


def test_rate_meter_needs_two_arrivals_and_a_positive_window():
    meter = RateMeter(window_s=1.0)
    assert meter.rate_hz(0.0) == 0.0
    meter.add(0.0)
    assert meter.rate_hz(0.5) == 0.0
    meter.add(0.5)
    assert meter.rate_hz(0.5) == pytest.approx(2.0)
    with pytest.raises(ValueError, match="rate window"):
        RateMeter(window_s=0.0)


def test_statustext_assembler_joins_chunks_and_marks_a_lost_one():
    texts = StatustextAssembler(timeout_s=1.0)
    source = (1, 1)
    first, second = b"a" * 50, "b°c".encode()
    assert texts.add(source, 4, 9, 0, first, now_s=0.0) == []
    assert texts.add(source, 4, 9, 1, second, now_s=0.1) == [(4, "a" * 50 + "b°c")]
    # Chunk 1 of text 10 is lost: chunk 2 ends it, marked incomplete.
    texts.add(source, 5, 10, 0, b"x" * 50, now_s=1.0)
    assert texts.add(source, 5, 10, 2, b"z", now_s=1.1) == [
        (5, "x" * 50 + "z [incomplete: chunks lost]")
    ]
    # The end of text 11 never comes: it is given out after the timeout.
    texts.add(source, 6, 11, 0, b"y" * 50, now_s=2.0)
    assert texts.expire(now_s=2.5) == []
    assert texts.expire(now_s=3.0) == [(6, "y" * 50 + " [incomplete: chunks lost]")]
    assert texts.add(source, 2, 0, 0, b"single", now_s=3.0) == [(2, "single")]


def test_settings_are_checked():
    with pytest.raises(ValueError, match="system_id"):
        ClientSettings(system_id=0)
    with pytest.raises(ValueError, match="rate_window_s"):
        ClientSettings(rate_window_s=-1.0)
    with pytest.raises(ValueError, match="command_attempts"):
        ClientSettings(command_attempts=0)


def texts(client: MavlinkClient) -> list[str]:
    return [entry.text for entry in client.log_since(0)]


def test_client_keeps_the_latest_of_every_message_and_measures_rates():
    port = free_udp_port()
    with MavlinkClient(f"udpin:127.0.0.1:{port}") as client, BridgeThread(port):
        wait_for(lambda: client.snapshot().counts.get("HEARTBEAT", 0) >= 3, timeout_s=4.0)
        snap = client.snapshot()
    assert snap.vehicle == (1, 1)
    # An age in seconds since the last heartbeat (not a timestamp); its accuracy is the
    # heartbeat-watch tests' business, and a loaded machine may delay this read.
    assert snap.heartbeat_age_s is not None and 0.0 <= snap.heartbeat_age_s < 30.0
    assert not snap.heartbeat_lost
    imu = snap.latest["HIGHRES_IMU"]
    assert (imu.xacc, imu.yacc, imu.zacc) == pytest.approx(ACCEL_MPS2, abs=1e-6)
    gyro = [math.radians(v) for v in GYRO_DEG_S]
    assert (imu.xgyro, imu.ygyro, imu.zgyro) == pytest.approx(gyro, abs=1e-6)
    assert [imu.xmag * 100, imu.ymag * 100, imu.zmag * 100] == pytest.approx(MAG_UT, abs=1e-4)
    assert imu.temperature == pytest.approx(TEMPERATURE_C)
    assert math.degrees(snap.named_floats["MAG_HDG"]) == pytest.approx(HEADING_DEG, abs=1e-4)
    # Every type the bridge streams is kept, with a rate. The bridge thread publishes on the
    # wall clock and slows down on a loaded machine, all its sample-driven streams alike: so
    # their ratios are what must hold (the rate meter itself is checked against a reference
    # above), and no rate exceeds what the bridge is configured to send.
    rates = snap.rates_hz
    assert rates["ATTITUDE"] == pytest.approx(rates["HIGHRES_IMU"], rel=0.15)
    assert rates["ATTITUDE"] == pytest.approx(5 * rates["LOCAL_POSITION_NED"], rel=0.3)
    for kind, most_hz in {"ATTITUDE": 50.0, "LOCAL_POSITION_NED": 10.0, "HEARTBEAT": 1.0}.items():
        assert 0.0 < rates[kind] <= 1.25 * most_hz, kind
    assert snap.message_ids["HIGHRES_IMU"] == 105
    assert snap.bad_packets == 0
    assert "bridge heartbeat from 1/1" in texts(client)


def test_named_ints_keep_the_latest_value_and_bridge_time_of_each_name():
    port = free_udp_port()
    with MavlinkClient(f"udpin:127.0.0.1:{port}") as client, PeerVehicle(port) as peer:
        peer.named_int("EST_FLAGS", 5, 1000)
        peer.named_int("OTHER", -3, 2000)
        peer.named_int("EST_FLAGS", 7, 3000)
        wait_for(lambda: client.snapshot().counts.get("NAMED_VALUE_INT", 0) >= 3)
        named = client.snapshot().named_ints
    assert (named["EST_FLAGS"].value, named["EST_FLAGS"].time_boot_ms) == (7, 3000)
    assert (named["OTHER"].value, named["OTHER"].time_boot_ms) == (-3, 2000)
    assert all(0.0 <= v.age_s < 30.0 for v in named.values())  # ages, not timestamps


def test_statustext_lines_reach_the_log_with_severity_and_utf8_intact():
    port = free_udp_port()
    long_text = "compass: offsets -12.5 4.0 30.1 uT, field 48 uT, tilt 3° " * 3
    with MavlinkClient(f"udpin:127.0.0.1:{port}") as client, BridgeThread(port) as bridge:
        wait_for(lambda: client.snapshot().vehicle is not None)
        bridge.call(lambda e: e.statustext(3, "device not answering"))
        bridge.call(lambda e: e.statustext(5, long_text))
        wait_for(lambda: long_text in texts(client))
        entries = [e for e in client.log_since(0) if e.origin == "vehicle"]
    assert [(e.severity, e.text) for e in entries] == [
        (3, "device not answering"),
        (5, long_text),
    ]


def test_reset_reaches_the_bridge_and_its_ack_is_logged():
    port = free_udp_port()
    with MavlinkClient(f"udpin:127.0.0.1:{port}") as client, BridgeThread(port) as bridge:
        wait_for(lambda: client.snapshot().vehicle is not None)
        assert client.request_reset()
        wait_for(lambda: "reset: COMMAND_ACK ACCEPTED" in texts(client))
        wait_for(lambda: bridge.requests != [])
        requests = bridge.requests
    assert len(requests) == 1
    assert isinstance(requests[0], ResetEstimator)
    assert (requests[0].source_system, requests[0].source_component) == (255, 190)


def test_reset_without_a_bridge_is_not_sent_and_says_why():
    port = free_udp_port()
    with MavlinkClient(f"udpin:127.0.0.1:{port}") as client:
        assert not client.request_reset()
        entries = client.log_since(0)
    assert entries[-1].severity == 4
    assert entries[-1].text.startswith("reset: not sent: no bridge heartbeat yet")


def test_a_command_without_ack_is_resent_with_confirmation_then_reported():
    """A silent vehicle (a plain pymavlink peer that sends heartbeats and never answers)."""
    port = free_udp_port()
    settings = ClientSettings(command_timeout_s=0.2, command_attempts=3, heartbeat_rate_hz=20.0)
    vehicle = open_connection(f"udpout:127.0.0.1:{port}", 7, 1)
    received = []
    try:
        with MavlinkClient(f"udpin:127.0.0.1:{port}", settings) as client:
            deadline = time.monotonic() + 3.0
            while client.snapshot().vehicle is None and time.monotonic() < deadline:
                vehicle.mav.heartbeat_send(0, 0, 0, 0, 4)
                time.sleep(0.05)
            assert client.snapshot().vehicle == (7, 1)
            assert client.request_reset()
            deadline = time.monotonic() + 3.0
            while time.monotonic() < deadline:
                received.extend(read_pending(vehicle).messages)
                if any("after 3 tries" in t for t in texts(client)):
                    break
                time.sleep(0.02)
            log = texts(client)
    finally:
        vehicle.close()
    commands = [m for m in received if m.get_type() == "COMMAND_LONG"]
    assert [m.confirmation for m in commands] == [0, 1, 2]
    assert all(m.command == MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and m.param1 == 1 for m in commands)
    assert all((m.target_system, m.target_component) == (7, 1) for m in commands)
    assert "reset: no COMMAND_ACK from 7/1 after 3 tries" in log
    # The client announces itself as a ground station.
    heartbeats = [m for m in received if m.get_type() == "HEARTBEAT"]
    assert heartbeats and all(m.type == mavutil.mavlink.MAV_TYPE_GCS for m in heartbeats)


def test_garbage_is_counted_and_does_not_stop_the_reading():
    port = free_udp_port()
    with MavlinkClient(f"udpin:127.0.0.1:{port}") as client:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(b"\xfd\x09garbage that is not MAVLink", ("127.0.0.1", port))
        wait_for(lambda: client.snapshot().bad_packets >= 1)
        with BridgeThread(port):
            wait_for(lambda: client.snapshot().vehicle is not None)
        assert client.running


def test_a_lost_bridge_is_reported():
    port = free_udp_port()
    settings = ClientSettings(heartbeat_timeout_s=0.5)
    with MavlinkClient(f"udpin:127.0.0.1:{port}", settings) as client:
        with BridgeThread(port):
            wait_for(lambda: client.snapshot().vehicle is not None)
        wait_for(lambda: client.snapshot().heartbeat_lost)
        wait_for(lambda: any(t.startswith("bridge heartbeat lost") for t in texts(client)))


def test_a_busy_port_is_a_clear_error():
    port = free_udp_port()
    with MavlinkClient(f"udpin:127.0.0.1:{port}"):
        second = MavlinkClient(f"udpin:127.0.0.1:{port}")
        with pytest.raises(EndpointError, match="already in use"):
            second.start()
        second.close()


def test_log_since_pages_on_the_index_and_is_bounded():
    client = MavlinkClient("udpin:127.0.0.1:1", ClientSettings(log_size=3))
    for k in range(5):
        client.note(6, f"note {k}")
    entries = client.log_since(0)
    assert [e.text for e in entries] == ["note 2", "note 3", "note 4"]
    assert [e.index for e in entries] == [2, 3, 4]
    assert [e.text for e in client.log_since(4)] == ["note 4"]
    assert all(isinstance(e, LogEntry) and e.origin == "monitor" for e in entries)


def test_in_progress_stops_the_resends_and_waits_for_the_final_answer():
    """A gyro calibration: IN_PROGRESS at once, the final ACK seconds later."""
    from tui.commands import CommandTracker
    from tui.event_log import EventLog

    dialect = mavutil.mavlink
    settings = ClientSettings(command_timeout_s=1.0, command_in_progress_timeout_s=30.0)
    log = EventLog(50)
    tracker = CommandTracker(settings, log)
    command = dialect.MAV_CMD_PREFLIGHT_CALIBRATION
    tracker.start("gyro", command, (1, 0, 0, 0, 0, 0, 0), (1, 1), now_s=0.0)

    def ack(result: int):
        msg = dialect.MAVLink_command_ack_message(command, result, 0, 0, 255, 190)
        return tracker.acknowledged(msg, (1, 1), now_s)

    now_s = 0.1
    assert ack(dialect.MAV_RESULT_IN_PROGRESS) is None
    assert ack(dialect.MAV_RESULT_IN_PROGRESS) is None  # repeated: said once
    assert tracker.due(20.0) == []  # never resent while the vehicle works on it
    now_s = 20.0
    finished = ack(dialect.MAV_RESULT_ACCEPTED)
    assert finished is not None and finished[1] == dialect.MAV_RESULT_ACCEPTED
    lines = [e.text for e in log.since(0)]
    assert lines.count("gyro: in progress") == 1
    assert not any("no COMMAND_ACK" in line or "no final" in line for line in lines)

    tracker.start("gyro", command, (1, 0, 0, 0, 0, 0, 0), (1, 1), now_s=100.0)
    now_s = 100.1
    ack(dialect.MAV_RESULT_IN_PROGRESS)
    assert tracker.due(129.0) == []
    assert tracker.due(130.2) == []
    assert "gyro: in progress, but no final COMMAND_ACK within 30 s" in log.since(0)[-1].text
