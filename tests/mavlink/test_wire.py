"""The sample streams framed from field values (``bridge.mavlink.wire``) are pymavlink's own
packets, byte for byte: for seeded random and extreme samples and estimates, every registry row
with a wire form gives what pymavlink packs from the row's message object, at any sequence number
and ids; over a real UDP socket the packets parse with valid CRCs and consecutive sequence
numbers, mixed with pymavlink-sent messages; a signing endpoint still sends them signed."""

from __future__ import annotations

import io
import itertools
import math
import socket
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mavlink_testkit import make_endpoint, make_sample
from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink import registry, wire
from bridge.mavlink.signing import key_from_passphrase
from bridge.records import Estimate, EstimatorFlags, ImuSample, RawSample

WIRE_ROWS = [row for row in registry.SAMPLE_ROWS if row.wire is not None]
SPECIALS = [0.0, -0.0, math.nan, math.inf, -math.inf, 1e308, -3.5e38, 1e-45, 65.536, -2e9]


def test_the_default_sample_streams_all_have_a_wire_form() -> None:
    names = {row.name for row in WIRE_ROWS}
    assert {"RAW_IMU", "SCALED_IMU", "HIGHRES_IMU", "ATTITUDE", "ATTITUDE_QUATERNION"} <= names
    assert "LOCAL_POSITION_NED" in names
    for row in WIRE_ROWS:
        assert row.wire is not None and row.wire.cls.id == row.msg_id


def _values(rng: np.random.Generator, n: int) -> np.ndarray:
    """Ordinary values mostly, with a special one now and then."""
    values = rng.normal(0.0, rng.choice([1.0, 100.0, 1e5]), n)
    for i in range(n):
        if rng.random() < 0.15:
            values[i] = SPECIALS[rng.integers(len(SPECIALS))]
    return values


def _state(rng: np.random.Generator) -> registry.Published:
    v = _values(rng, 30)
    raw = None
    if rng.random() < 0.9:
        counts = rng.integers(-40000, 40000, 9).tolist()
        raw = RawSample(accel=tuple(counts[:3]), gyro=tuple(counts[3:6]), mag=tuple(counts[6:]))
    time_s = float(abs(v[0])) if rng.random() < 0.9 else float(v[0])
    sample = ImuSample(
        time_s=time_s,
        dt_s=0.005,
        gyro_rads=v[1:4].copy(),
        accel_mps2=v[4:7].copy(),
        mag_ut=None if rng.random() < 0.2 else v[7:10].copy(),
        temperature_c=float(v[10]),
        raw=raw,
    )
    estimate = Estimate(
        time_s=time_s,
        quaternion=v[11:15].copy(),
        euler_rad=v[15:18].copy(),
        rates_rads=v[18:21].copy(),
        velocity_mps=v[21:24].copy(),
        position_m=v[24:27].copy(),
        mag_heading_rad=float(v[27]),
        flags=EstimatorFlags.INITIALISED,
    )
    state = registry.Published()
    state.sample = sample
    state.set_estimate(estimate, None)
    state.mag_ut = sample.mag_ut
    return state


def _pymavlink(seq: int, system: int, component: int) -> Any:
    mav = mavlink2.MAVLink(io.BytesIO(), srcSystem=system, srcComponent=component)
    mav.seq = seq
    return mav


@pytest.mark.parametrize("row", WIRE_ROWS, ids=lambda row: row.name)
def test_each_wire_form_frames_what_pymavlink_packs(row: registry.MessageRow) -> None:
    rng = np.random.default_rng(row.msg_id)
    assert row.wire is not None
    compared = 0
    for i in range(300):
        state = _state(rng)
        mag_updated = bool(i % 2)
        time_s = state.sample.time_s if state.sample is not None else 0.0
        msg = row.build(state, time_s, mag_updated)
        fields = row.wire.fields(state, time_s, mag_updated)
        assert (msg is None) == (fields is None)
        if msg is None:
            continue
        seq, system, component = (int(x) for x in rng.integers(0, 256, 3))
        system, component = max(1, system), max(1, component)
        expected = msg.pack(_pymavlink(seq, system, component))
        packet = wire.frame(
            _pymavlink(seq, system, component), row.wire.cls, wire.payload(row.wire.cls, fields)
        )
        assert packet == expected, f"{row.name} #{i}: {fields}"
        compared += 1
    assert compared > 200


def test_an_all_zero_payload_keeps_one_byte_as_pymavlink_does() -> None:
    cls = mavlink2.MAVLink_attitude_message
    fields = (0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    packet = wire.frame(_pymavlink(7, 1, 1), cls, wire.payload(cls, fields))
    assert packet == cls(*fields).pack(_pymavlink(7, 1, 1))
    assert packet[1] == 1  # payload length


def _estimate_at(time_s: float) -> Estimate:
    return Estimate(
        time_s=time_s,
        quaternion=np.array([0.9, 0.1, -0.2, 0.3]),
        euler_rad=np.array([0.1, -0.2, 0.3]),
        rates_rads=np.array([0.01, 0.02, -0.03]),
        velocity_mps=np.array([0.5, 0.0, -0.1]),
        position_m=np.array([1.0, 2.0, -3.0]),
        mag_heading_rad=0.3,
        flags=EstimatorFlags.INITIALISED,
    )


def _publish_and_receive(
    rounds: int, parser: Any, tick_every: int = 0, **settings: Any
) -> list[Any]:
    """``rounds`` samples published 20 ms apart by an endpoint with a udpout output to a real
    socket here (and a ``tick`` every ``tick_every`` rounds), and what ``parser`` reads."""
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    endpoint = make_endpoint(f"udpout:127.0.0.1:{receiver.getsockname()[1]}", **settings)
    received: list[Any] = []
    try:
        for i in range(rounds):
            time_s = 1.0 + 0.02 * i
            endpoint.publish(make_sample(time_s), _estimate_at(time_s))
            if tick_every and i % tick_every == 0:
                endpoint.tick()  # HEARTBEAT and SYS_STATUS: pymavlink objects, same sequence
        receiver.setblocking(False)  # loopback: every datagram sent is already queued here
        while True:
            try:
                data = receiver.recv(65536)
            except BlockingIOError:
                break
            received += parser.parse_buffer(data) or []
    finally:
        endpoint.close()
        receiver.close()
    return received


def test_streams_over_udp_parse_with_consecutive_sequence_numbers() -> None:
    received = _publish_and_receive(40, mavlink2.MAVLink(None), tick_every=10)
    names = [m.get_type() for m in received]
    assert "BAD_DATA" not in names
    assert names.count("RAW_IMU") >= 30 and names.count("ATTITUDE_QUATERNION") >= 30
    assert "HEARTBEAT" in names
    seqs = [m.get_seq() for m in received]
    assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seqs))
    raw = next(m for m in received if m.get_type() == "RAW_IMU")
    assert (raw.xacc, raw.yacc, raw.zacc) == (0, 0, -16384)
    quaternion = next(m for m in received if m.get_type() == "ATTITUDE_QUATERNION")
    assert quaternion.q1 == pytest.approx(0.9) and quaternion.q4 == pytest.approx(0.3)


def test_a_signing_endpoint_sends_the_sample_streams_signed(tmp_path: Path) -> None:
    passphrase = "wire-signing-test"
    key_file = tmp_path / "signing.key"
    key_file.write_text(passphrase + "\n")
    key_file.chmod(0o600)
    parser = mavlink2.MAVLink(None)
    parser.signing.secret_key = key_from_passphrase(passphrase)  # checks every signature
    received = _publish_and_receive(5, parser, signing_key_file=str(key_file))
    samples = [m for m in received if m.get_type() in {"RAW_IMU", "ATTITUDE"}]
    assert len(samples) >= 8
    assert all(m.get_signed() for m in samples)
    assert "BAD_DATA" not in [m.get_type() for m in received]


def test_without_fastcrc_the_crc_is_pymavlinks_own(monkeypatch: pytest.MonkeyPatch) -> None:
    from pymavlink.generator import mavcrc

    cls = mavlink2.MAVLink_raw_imu_message
    fields = (123456789, 1, -2, 3, -4, 5, -6, 7, -8, 9, 0, 2500)
    expected = wire.frame(_pymavlink(3, 1, 1), cls, wire.payload(cls, fields))
    monkeypatch.setattr(mavcrc, "mcrf4xx", None)  # as pymavlink is without fastcrc
    monkeypatch.setattr(mavcrc, "x25crc", mavcrc.x25crc_slow)
    assert wire.frame(_pymavlink(3, 1, 1), cls, wire.payload(cls, fields)) == expected


def test_message_regroups_arrays_and_wire_order_as_pymavlink_packs_them() -> None:
    # ODOMETRY: two arrays of 21, one of 4, and frame ids that move to the end on the wire;
    # NAMED_VALUE_INT: a char array, one value.
    odometry = mavlink2.MAVLink_odometry_message
    covariances = [float(i) for i in range(42)]
    fields = (7, 1.0, 2.0, 3.0, 0.5, 0.5, 0.5, 0.5, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03)
    fields = (*fields, *covariances, 1, 12, 3, 0, 0)
    msg = wire.message(odometry, fields)
    assert (msg.frame_id, msg.child_frame_id, msg.q) == (1, 12, [0.5, 0.5, 0.5, 0.5])
    assert msg.velocity_covariance[0] == 21.0
    assert msg.pack(_pymavlink(9, 1, 1)) == wire.frame(
        _pymavlink(9, 1, 1), odometry, wire.payload(odometry, fields)
    )
    named = mavlink2.MAVLink_named_value_int_message
    msg = wire.message(named, (1234, -5, b"EST_FLAGS"))
    assert msg.pack(_pymavlink(1, 1, 1)) == wire.frame(
        _pymavlink(1, 1, 1), named, wire.payload(named, (1234, -5, b"EST_FLAGS"))
    )
    with pytest.raises(ValueError, match="takes 3 values"):
        wire.message(named, (1234, -5))
