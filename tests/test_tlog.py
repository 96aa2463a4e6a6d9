"""The tlog writer: MAVProxy's format, read back by pymavlink; rotation by size; flushing on its
clock; a truncated tail; and the endpoint's hook that logs both directions."""

from __future__ import annotations

import socket
import struct
from pathlib import Path

import numpy as np
import pytest
from bridge_harness import free_udp_port

from bridge.mavlink import mavutil
from bridge.mavlink.connection import DIALECT
from bridge.mavlink.endpoint import EndpointSettings, MavlinkEndpoint
from bridge.records import Estimate, EstimatorFlags, ImuSample, RawSample
from bridge.tlog import TlogReadStats, TlogWriter, iter_tlog, packet_length

START_S = 1_765_000_000.0
"""A UNIX time in 2025, for the stamps."""


class FakeClock:
    def __init__(self, now_s: float = START_S) -> None:
        self.now_s = now_s

    def __call__(self) -> float:
        return self.now_s


def heartbeat(seq: int, system: int = 1) -> bytes:
    mav = mavutil.mavlink.MAVLink(None, srcSystem=system, srcComponent=1)
    mav.seq = seq
    msg = mavutil.mavlink.MAVLink_heartbeat_message(18, 8, 0, seq, 4, 3)
    return bytes(msg.pack(mav))


def read_back(path: Path) -> list:
    """Every message pymavlink reads from a tlog, with its ``_timestamp``."""
    conn = mavutil.mavlink_connection(str(path), dialect=DIALECT)
    out = []
    while (msg := conn.recv_match()) is not None:
        if msg.get_type() != "BAD_DATA":
            out.append(msg)
    conn.close()
    return out


def test_packets_are_stamped_as_mavproxy_writes_them(tmp_path: Path) -> None:
    path = tmp_path / "run.tlog"
    clock = FakeClock()
    with TlogWriter(path, None, clock=clock) as tlog:
        tlog.write(heartbeat(0))
        clock.now_s += 0.25
        tlog.write(heartbeat(1))
        tlog.write(heartbeat(2), time_s=START_S + 7.5)  # a replay's own time
    data = path.read_bytes()
    packet = heartbeat(0)
    assert data[:8] == struct.pack(">Q", round(START_S * 1e6))
    assert data[8 : 8 + len(packet)] == packet
    msgs = read_back(path)
    assert [m.custom_mode for m in msgs] == [0, 1, 2]
    assert [m._timestamp - START_S for m in msgs] == pytest.approx([0.0, 0.25, 7.5], abs=1e-6)
    assert [r.time_s - START_S for r in iter_tlog(path)] == pytest.approx([0.0, 0.25, 7.5])


def test_stamps_never_go_backwards(tmp_path: Path) -> None:
    path = tmp_path / "run.tlog"
    clock = FakeClock()
    with TlogWriter(path, None, clock=clock) as tlog:
        tlog.write(heartbeat(0))
        clock.now_s -= 3.0  # the wall clock stepped back
        tlog.write(heartbeat(1))
        clock.now_s += 5.0
        tlog.write(heartbeat(2))
    stamps = [r.time_s - START_S for r in iter_tlog(path)]
    assert stamps == pytest.approx([0.0, 0.0, 2.0])


def test_rotates_by_size_without_splitting_a_packet(tmp_path: Path) -> None:
    path = tmp_path / "run.tlog"
    record = 8 + len(heartbeat(0))
    with TlogWriter(path, max_bytes=3 * record + 5, clock=FakeClock()) as tlog:
        for seq in range(10):
            tlog.write(heartbeat(seq))
        paths = tlog.paths
    assert [p.name for p in paths] == ["run.tlog", "run-1.tlog", "run-2.tlog", "run-3.tlog"]
    assert [p.stat().st_size for p in paths] == [3 * record] * 3 + [record]
    modes = [m.custom_mode for p in paths for m in read_back(p)]
    assert modes == list(range(10))


def test_a_packet_larger_than_the_limit_gets_a_file_of_its_own(tmp_path: Path) -> None:
    path = tmp_path / "run.tlog"
    with TlogWriter(path, max_bytes=20, clock=FakeClock()) as tlog:
        tlog.write(heartbeat(0))
        tlog.write(heartbeat(1))
        paths = tlog.paths
    assert len(paths) == 2
    assert [len(list(iter_tlog(p))) for p in paths] == [1, 1]


def test_data_is_on_disk_once_it_waited_the_flush_interval(tmp_path: Path) -> None:
    path = tmp_path / "run.tlog"
    clock = FakeClock()
    record = 8 + len(heartbeat(0))
    tlog = TlogWriter(path, None, flush_interval_s=1.0, clock=clock)
    try:
        tlog.write(heartbeat(0))
        clock.now_s += 0.4
        tlog.write(heartbeat(1))
        clock.now_s += 0.6  # the first packet has waited 1 s: the next call flushes
        tlog.write(heartbeat(2))
        assert path.stat().st_size == 3 * record
        assert [m.custom_mode for m in read_back(path)] == [0, 1, 2]
        tlog.write(heartbeat(3))
        clock.now_s += 1.0  # nothing else is written: the idle call flushes
        tlog.flush_if_due()
        assert path.stat().st_size == 4 * record
    finally:
        tlog.close()
    tlog.write(heartbeat(4))  # after close: ignored
    assert path.stat().st_size == 4 * record


@pytest.mark.parametrize("cut", [1, 5, 9, 17])
def test_a_truncated_tail_reads_back_cleanly(tmp_path: Path, cut: int) -> None:
    path = tmp_path / "run.tlog"
    with TlogWriter(path, None, clock=FakeClock()) as tlog:
        for seq in range(5):
            tlog.write(heartbeat(seq))
    data = path.read_bytes()
    path.write_bytes(data[:-cut])  # a kill mid-write: the last record is incomplete
    stats = TlogReadStats()
    assert [r.packet for r in iter_tlog(path, stats)] == [heartbeat(s) for s in range(4)]
    assert stats.packets == 4
    assert stats.truncated_bytes == 8 + len(heartbeat(0)) - cut
    assert [m.custom_mode for m in read_back(path)] == [0, 1, 2, 3]


def test_packet_length_reads_both_mavlink_versions() -> None:
    v2 = heartbeat(0)
    assert packet_length(v2[:3]) == len(v2)
    assert packet_length(bytes([0xFE, 9])) == 17
    assert packet_length(b"\x00\x01\x02") is None
    assert packet_length(b"\xfd") is None


def test_the_endpoint_logs_what_it_sends_once_and_what_it_receives(tmp_path: Path) -> None:
    """Two connections: a HEARTBEAT goes to both but is logged once; a ground station's PING
    and the endpoint's reply are both logged."""
    gcs_port, other_port = free_udp_port(), free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255)
    other = mavutil.mavlink_connection(f"udpin:127.0.0.1:{other_port}", source_system=254)
    now = [0.0]
    settings = EndpointSettings(
        outputs=(f"udpout:127.0.0.1:{gcs_port}", f"udpout:127.0.0.1:{other_port}")
    )
    endpoint = MavlinkEndpoint(settings, clock=lambda: now[0])
    path = tmp_path / "endpoint.tlog"
    clock = FakeClock()
    tlog = TlogWriter(path, None, clock=clock)
    endpoint.attach_tlog(tlog)
    try:
        endpoint.open()
        endpoint.tick()  # HEARTBEAT and SYS_STATUS on both connections
        assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=10) is not None
        assert other.recv_match(type="HEARTBEAT", blocking=True, timeout=10) is not None
        gcs.mav.ping_send(123, 7, 0, 0)
        pong = None
        for _ in range(200):
            clock.now_s += 0.01
            endpoint.poll()
            pong = gcs.recv_match(type="PING", blocking=True, timeout=0.05)
            if pong is not None:
                break
        assert pong is not None and pong.seq == 7
        endpoint.attach_tlog(None)
        endpoint.tick()  # no longer logged
    finally:
        endpoint.close()
        tlog.close()
        gcs.close()
        other.close()
    logged = [(m.get_type(), m.get_srcSystem()) for m in read_back(path)]
    assert logged.count(("HEARTBEAT", 1)) == 1
    assert logged.count(("SYS_STATUS", 1)) == 1
    assert ("PING", 255) in logged and ("PING", 1) in logged
    assert logged.index(("PING", 255)) < logged.index(("PING", 1))
    assert len(logged) == 4


def test_the_sample_streams_are_logged_once_a_round_over_two_connections(tmp_path: Path) -> None:
    """RAW_IMU and the other sample streams are framed per connection from one packed payload
    (``bridge.mavlink.wire``): each round's message is logged once, as the first connection
    sent it, and reads back with the values sent."""
    receivers = []
    for _ in range(2):
        receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        receiver.bind(("127.0.0.1", 0))
        receivers.append(receiver)
    settings = EndpointSettings(
        outputs=tuple(f"udpout:127.0.0.1:{r.getsockname()[1]}" for r in receivers)
    )
    endpoint = MavlinkEndpoint(settings, clock=lambda: 0.0)
    path = tmp_path / "samples.tlog"
    tlog = TlogWriter(path, None, clock=FakeClock())
    endpoint.attach_tlog(tlog)
    rounds = 3
    try:
        endpoint.open()
        for i in range(rounds):
            time_s = 1.0 + 0.02 * i
            sample = ImuSample(
                time_s=time_s,
                dt_s=0.005,
                gyro_rads=np.array([0.0, 0.0, 0.1]),
                accel_mps2=np.array([0.0, 0.0, -9.80665]),
                mag_ut=None,
                temperature_c=25.0,
                raw=RawSample(accel=(1, 2, 3 + i), gyro=(4, 5, 6), mag=(7, 8, 9)),
            )
            estimate = Estimate(
                time_s=time_s,
                quaternion=np.array([1.0, 0.0, 0.0, 0.0]),
                euler_rad=np.zeros(3),
                rates_rads=np.array([0.0, 0.0, 0.1]),
                velocity_mps=np.zeros(3),
                position_m=np.zeros(3),
                mag_heading_rad=0.0,
                flags=EstimatorFlags.INITIALISED,
            )
            endpoint.publish(sample, estimate)
    finally:
        endpoint.close()
        tlog.close()
        for receiver in receivers:
            receiver.close()
    logged = read_back(path)
    raw = [m for m in logged if m.get_type() == "RAW_IMU"]
    assert [m.zacc for m in raw] == [3 + i for i in range(rounds)]
    for name in ("SCALED_IMU", "HIGHRES_IMU", "ATTITUDE", "ATTITUDE_QUATERNION"):
        assert [m.get_type() for m in logged].count(name) == rounds, name
