"""Every message the endpoint sends, received by a pymavlink peer, against hand-computed values."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from mavlink_testkit import connect, make_estimate, make_sample, of_type

from bridge.mavlink import messages, status_messages
from bridge.records import EstimatorFlags, LinkHealth, RawSample

F32 = 1e-6  # relative tolerance of float32 fields

RAW = RawSample(
    accel=(1638, -3277, -16384), gyro=(750, -1876, 94), mag=(123, -456, 789), temperature=1500
)
SAMPLE = make_sample(
    12.3456,
    accel_mps2=(0.980665, -1.96133, -9.80665),
    gyro_rads=(0.1, -0.25, 0.0123),
    mag_ut=(20.0, -5.5, 43.21),
    temperature_c=25.37,
    raw=RAW,
)
ESTIMATE = make_estimate(
    12.3456,
    quaternion=(0.5, 0.5, -0.5, 0.5),
    euler_rad=(0.1, -0.2, 1.5),
    rates_rads=(0.01, -0.02, 0.03),
    velocity_mps=(1.0, -2.0, 0.5),
    position_m=(10.0, -20.0, -1.5),
)


def received_after(endpoint, peer, action, marker="marker"):
    action()
    endpoint.statustext(6, marker)
    return peer.collect_until_marker(marker)


def one(msgs, kind):
    found = of_type(msgs, kind)
    assert len(found) == 1, f"expected one {kind}, got {len(found)}"
    return found[0]


def test_sample_messages_carry_the_converted_values(linked):
    endpoint, peer = linked
    msgs = received_after(endpoint, peer, lambda: endpoint.publish(SAMPLE, ESTIMATE))

    raw = one(msgs, "RAW_IMU")
    assert (raw.time_usec, raw.id, raw.temperature) == (12_345_600, 0, 2537)
    assert (raw.xacc, raw.yacc, raw.zacc) == (1638, -3277, -16384)
    assert (raw.xgyro, raw.ygyro, raw.zgyro) == (750, -1876, 94)
    assert (raw.xmag, raw.ymag, raw.zmag) == (123, -456, 789)

    scaled = one(msgs, "SCALED_IMU")
    assert scaled.time_boot_ms == 12346  # 12345.6 ms rounded
    assert (scaled.xacc, scaled.yacc, scaled.zacc) == (100, -200, -1000)  # mG
    assert (scaled.xgyro, scaled.ygyro, scaled.zgyro) == (100, -250, 12)  # mrad/s
    assert (scaled.xmag, scaled.ymag, scaled.zmag) == (200, -55, 432)  # mgauss = uT * 10
    assert scaled.temperature == 2537

    hi = one(msgs, "HIGHRES_IMU")
    assert hi.time_usec == 12_345_600 and hi.id == 0
    assert (hi.xacc, hi.yacc, hi.zacc) == pytest.approx((0.980665, -1.96133, -9.80665), rel=F32)
    assert (hi.xgyro, hi.ygyro, hi.zgyro) == pytest.approx((0.1, -0.25, 0.0123), rel=F32)
    assert (hi.xmag, hi.ymag, hi.zmag) == pytest.approx((0.2, -0.055, 0.4321), rel=F32)  # gauss
    assert (hi.abs_pressure, hi.diff_pressure, hi.pressure_alt) == (0.0, 0.0, 0.0)
    assert hi.temperature == pytest.approx(25.37, rel=F32)
    assert hi.fields_updated == 0x1FF | 0x1000  # acc, gyro, mag, temperature

    att = one(msgs, "ATTITUDE")
    assert att.time_boot_ms == 12346
    assert (att.roll, att.pitch, att.yaw) == pytest.approx((0.1, -0.2, 1.5), rel=F32)
    assert (att.rollspeed, att.pitchspeed, att.yawspeed) == pytest.approx(
        (0.01, -0.02, 0.03), rel=F32
    )

    quat = one(msgs, "ATTITUDE_QUATERNION")
    assert quat.time_boot_ms == 12346
    assert (quat.q1, quat.q2, quat.q3, quat.q4) == (0.5, 0.5, -0.5, 0.5)
    assert (quat.rollspeed, quat.pitchspeed, quat.yawspeed) == pytest.approx(
        (0.01, -0.02, 0.03), rel=F32
    )
    assert list(quat.repr_offset_q) == [0.0, 0.0, 0.0, 0.0]

    pos = one(msgs, "LOCAL_POSITION_NED")
    assert pos.time_boot_ms == 12346
    assert (pos.x, pos.y, pos.z, pos.vx, pos.vy, pos.vz) == (10.0, -20.0, -1.5, 1.0, -2.0, 0.5)


def test_integers_saturate_and_temperature_zero_means_not_provided(linked):
    endpoint, peer = linked
    sample = make_sample(
        1.0,
        accel_mps2=(40 * 9.80665, -40 * 9.80665, 0.0),
        gyro_rads=(-40.0, 40.0, 0.0),
        temperature_c=0.0,
    )
    msgs = received_after(endpoint, peer, lambda: endpoint.publish(sample, make_estimate(1.0)))
    scaled = one(msgs, "SCALED_IMU")
    assert (scaled.xacc, scaled.yacc, scaled.zacc) == (32767, -32768, 0)
    assert (scaled.xgyro, scaled.ygyro) == (-32768, 32767)
    assert scaled.temperature == 1  # a real 0 degC is sent as 0.01 degC
    assert one(msgs, "RAW_IMU").temperature == 1
    hi = one(msgs, "HIGHRES_IMU")
    assert hi.temperature == 0.0 and hi.fields_updated & 0x1000


def test_no_temperature_and_no_magnetometer(linked):
    endpoint, peer = linked
    sample = make_sample(2.0, mag_ut=None, temperature_c=math.nan)
    msgs = received_after(endpoint, peer, lambda: endpoint.publish(sample, make_estimate(2.0)))
    assert one(msgs, "RAW_IMU").temperature == 0
    assert one(msgs, "SCALED_IMU").temperature == 0
    hi = one(msgs, "HIGHRES_IMU")
    assert hi.fields_updated == 1 | 2 | 4 | 8 | 16 | 32
    assert (hi.xmag, hi.ymag, hi.zmag) == (0.0, 0.0, 0.0)


def test_magnetometer_is_held_and_flagged_only_when_new(peers, endpoints, clock):
    peer = peers()
    endpoint = endpoints(peer.bridge_output, clock=clock, imu_rate_hz=200.0)
    endpoint.set_sample_rate(200.0)

    def run():
        endpoint.publish(make_sample(0.000, mag_ut=(30.0, 0.0, 0.0)), make_estimate(0.000))
        endpoint.publish(make_sample(0.005, mag_ut=None), make_estimate(0.005))
        endpoint.publish(make_sample(0.010, mag_ut=(31.0, 0.0, 0.0)), make_estimate(0.010))

    msgs = received_after(endpoint, peer, run)
    scaled = of_type(msgs, "SCALED_IMU")
    assert [m.xmag for m in scaled] == [300, 300, 310]  # held between fresh readings
    hi = of_type(msgs, "HIGHRES_IMU")
    assert [m.fields_updated & 0x1C0 for m in hi] == [0x1C0, 0, 0x1C0]
    assert [m.xmag for m in hi] == pytest.approx([0.30, 0.30, 0.31], rel=F32)


def test_mag_flag_covers_readings_between_highres_messages(linked):
    # Magnetometer at 100 Hz on odd samples, HIGHRES_IMU at 50 Hz on every 4th (even) sample:
    # each message after the first still reports the reading that arrived since the last one.
    endpoint, peer = linked

    def run():
        for k in range(40):
            t = k / 200.0
            mag = (float(k), 0.0, 0.0) if k % 2 else None
            endpoint.publish(make_sample(t, mag_ut=mag), make_estimate(t))

    hi = of_type(received_after(endpoint, peer, run), "HIGHRES_IMU")
    assert len(hi) == 10
    assert hi[0].fields_updated & 0x1C0 == 0  # nothing seen before the first sample
    assert all(m.fields_updated & 0x1C0 == 0x1C0 for m in hi[1:])
    assert [round(m.xmag * 100) for m in hi[1:]] == [4 * n - 1 for n in range(1, 10)]


def test_heartbeat_reports_boot_active_and_critical(linked, clock):
    endpoint, peer = linked  # the fixture's connect() already took the first heartbeat
    first = of_type(peer.received, "HEARTBEAT")[0]
    assert (first.get_srcSystem(), first.get_srcComponent()) == (1, 1)
    assert (first.type, first.autopilot, first.base_mode, first.custom_mode) == (0, 0, 0, 0)
    assert first.mavlink_version == 3
    assert first.system_status == 1  # MAV_STATE_BOOT before any health report

    endpoint.set_health(LinkHealth(device_connected=True, gyro_healthy=True, accel_healthy=True))
    clock.now_s = 1.0
    endpoint.tick()
    assert peer.wait_type("HEARTBEAT").system_status == 4  # MAV_STATE_ACTIVE
    endpoint.set_health(LinkHealth(device_connected=False))
    clock.now_s = 2.0
    endpoint.tick()
    assert peer.wait_type("HEARTBEAT").system_status == 5  # MAV_STATE_CRITICAL


HEALTHY = LinkHealth(
    device_connected=True,
    gyro_healthy=True,
    accel_healthy=True,
    mag_present=True,
    mag_healthy=True,
    ahrs_healthy=True,
    errors_comm=70000,
    drop_rate_comm=250,
)


@pytest.mark.parametrize(
    ("health", "present", "healthy"),
    [
        (None, 0x200007, 0x000000),  # before the first report: nothing healthy yet
        (HEALTHY, 0x200007, 0x200007),
        (replace(HEALTHY, mag_present=False), 0x200003, 0x200003),
        (replace(HEALTHY, device_connected=False), 0x200007, 0x000000),
        (replace(HEALTHY, mag_healthy=False, ahrs_healthy=False), 0x200007, 0x000003),
    ],
)
def test_sensor_bits_table(health, present, healthy):
    assert status_messages.sensor_bits(health) == (present, present, healthy)


def test_sys_status_bits_and_counters(linked, clock):
    endpoint, peer = linked
    (first,) = of_type(peer.received, "SYS_STATUS")  # from connect(), before any health report
    assert first.onboard_control_sensors_present == 0x200007
    assert first.onboard_control_sensors_health == 0

    cases = [
        (HEALTHY, 0x200007, 0x200007),
        (
            LinkHealth(
                device_connected=True,
                gyro_healthy=True,
                accel_healthy=True,
                mag_present=False,
                ahrs_healthy=True,
            ),
            0x200003,
            0x200003,
        ),
        # Device link lost: nothing can be healthy, whatever the flags still say.
        (
            LinkHealth(
                device_connected=False,
                gyro_healthy=True,
                accel_healthy=True,
                mag_healthy=True,
                ahrs_healthy=True,
            ),
            0x200007,
            0x000000,
        ),
        (
            LinkHealth(
                device_connected=True,
                gyro_healthy=True,
                accel_healthy=False,
                mag_healthy=False,
                ahrs_healthy=False,
            ),
            0x200007,
            0x000001,
        ),
    ]
    for n, (health, present, healthy) in enumerate(cases, start=1):
        endpoint.set_health(health)
        clock.now_s = float(n)
        endpoint.tick()
        status = peer.wait_type("SYS_STATUS")
        assert status.onboard_control_sensors_present == present
        assert status.onboard_control_sensors_enabled == present
        assert status.onboard_control_sensors_health == healthy
        assert (
            status.load,
            status.voltage_battery,
            status.current_battery,
            status.battery_remaining,
        ) == (
            0,
            65535,
            -1,
            -1,
        )
    endpoint.set_health(HEALTHY)
    clock.now_s = 10.0
    endpoint.tick()
    status = peer.wait_type("SYS_STATUS")
    assert status.errors_comm == 65535  # saturated from 70000
    assert status.drop_rate_comm == 250


def test_clock_driven_streams_run_at_their_rates(linked, clock):
    endpoint, peer = linked
    endpoint.publish(make_sample(0.0), make_estimate(0.0, mag_heading_rad=0.5))

    def run():
        for k in range(1, 501):  # 10 s of ticks at 50 Hz
            clock.now_s = k / 50.0
            endpoint.tick()

    msgs = received_after(endpoint, peer, run)
    assert len(of_type(msgs, "HEARTBEAT")) == 10  # t = 1..10 s (t = 0 went out in connect())
    assert len(of_type(msgs, "SYS_STATUS")) == 10
    headings = of_type(msgs, "NAMED_VALUE_FLOAT")
    assert len(headings) == 10
    assert [h.time_boot_ms for h in headings] == [1000 * n for n in range(1, 11)]


def test_mag_heading_named_value_and_skipped_while_nan(linked, clock):
    endpoint, peer = linked
    endpoint.publish(make_sample(0.0), make_estimate(0.0, mag_heading_rad=-2.75))
    clock.now_s = 3.5
    msgs = received_after(endpoint, peer, endpoint.tick)
    value = one(msgs, "NAMED_VALUE_FLOAT")
    assert value.name == "MAG_HDG"
    assert value.value == -2.75
    assert value.time_boot_ms == 3500

    endpoint.publish(make_sample(0.005), make_estimate(0.005, mag_heading_rad=math.nan))

    def run():
        for k in range(1, 6):
            clock.now_s = 3.5 + k
            endpoint.tick()

    msgs = received_after(endpoint, peer, run)
    assert len(of_type(msgs, "HEARTBEAT")) == 5
    assert of_type(msgs, "NAMED_VALUE_FLOAT") == []


def test_estimator_flags_at_1_hz_and_at_once_when_they_change(linked):
    endpoint, peer = linked
    still = EstimatorFlags.INITIALISED | EstimatorFlags.AT_REST
    moving = EstimatorFlags.INITIALISED | EstimatorFlags.MAG_DISTURBED

    def run():
        for k in range(600):  # 3 s at 200 Hz; the flags change at 1.5 s
            t = 20.0 + k / 200.0
            endpoint.publish(make_sample(t), make_estimate(t, flags=still if k < 300 else moving))
            if k % 8 == 7:
                peer.read()

    flags = of_type(received_after(endpoint, peer, run), "NAMED_VALUE_INT")
    assert {m.name for m in flags} == {status_messages.ESTIMATOR_FLAGS_NAME}
    got = [(m.time_boot_ms, m.value) for m in flags]
    # 1 Hz from the first sample, plus the change at 21.5 s at once.
    assert got == [(20000, int(still)), (21000, int(still)), (21500, int(moving)), (22000, 9)]
    assert EstimatorFlags(got[-1][1]) == moving


def test_estimator_flags_stream_off_stays_off_on_change(peers, endpoints, clock):
    peer = peers()
    endpoint = endpoints(peer.bridge_output, clock=clock, estimator_flags_rate_hz=0.0)
    endpoint.set_sample_rate(200.0)
    connect(peer, endpoint)

    def run():
        for k, flags in enumerate((EstimatorFlags.NONE, EstimatorFlags.INITIALISED)):
            endpoint.publish(make_sample(k / 200.0), make_estimate(k / 200.0, flags=flags))

    assert of_type(received_after(endpoint, peer, run), "NAMED_VALUE_INT") == []


def test_short_statustext_is_one_message(linked):
    endpoint, peer = linked
    endpoint.statustext(4, "gyro bias high")
    text = peer.wait_type("STATUSTEXT")
    assert (text.severity, text.text, text.id, text.chunk_seq) == (4, "gyro bias high", 0, 0)


def test_long_statustext_is_chunked_with_one_id(linked):
    endpoint, peer = linked
    long_text = "".join(chr(ord("a") + (i % 26)) for i in range(120))
    endpoint.statustext(2, long_text)
    endpoint.statustext(2, "x" * 100)
    chunks = []
    while len(chunks) < 6:
        chunks.append(peer.wait_type("STATUSTEXT"))
    first, second = chunks[:3], chunks[3:]
    assert [c.chunk_seq for c in first] == [0, 1, 2]
    assert len({c.id for c in first}) == 1 and first[0].id != 0
    assert "".join(c.text for c in first) == long_text
    assert [len(c.text) for c in first] == [50, 50, 20]
    # 100 characters fill two chunks exactly; an empty third chunk marks the end.
    assert [c.chunk_seq for c in second] == [0, 1, 2]
    assert [c.text for c in second] == ["x" * 50, "x" * 50, ""]
    assert second[0].id == first[0].id + 1
    assert all(c.severity == 2 for c in chunks)


def test_statustext_chunks_split_on_character_boundaries():
    text = "é" * 30  # 60 UTF-8 bytes
    chunks = status_messages.split_statustext(text)
    assert [len(c) for c in chunks] == [50, 10]
    assert b"".join(chunks).decode("utf-8") == text
    assert all(c.decode("utf-8") for c in chunks)
    odd = "a" + "é" * 30  # a two-byte character would straddle byte 50
    chunks = status_messages.split_statustext(odd)
    assert [len(c) for c in chunks] == [49, 12]
    assert "".join(c.decode("utf-8") for c in chunks) == odd


def test_statustext_severity_is_clamped_at_the_endpoint_and_checked_below(linked):
    endpoint, peer = linked
    endpoint.statustext(9, "from a confused device")
    assert peer.wait_type("STATUSTEXT").severity == 7
    with pytest.raises(ValueError, match=r"MAV_SEVERITY 0\.\.7"):
        status_messages.statustext(9, "x", 0)


def test_conversion_helpers():
    assert messages.saturate_int16(12.4) == 12 and messages.saturate_int16(-12.6) == -13
    assert messages.saturate_int16(1e9) == 32767 and messages.saturate_int16(-1e9) == -32768
    assert messages.saturate_int16(math.nan) == 0
    assert messages.time_boot_ms(1.2344) == 1234 and messages.time_boot_ms(-1.0) == 0
    assert messages.time_boot_ms(2**32 / 1000.0 + 0.005) == 5  # uint32 wrap after 49.7 days
    assert messages.time_usec(0.000_001_4) == 1
    assert messages.time_usec(math.nan) == 0 and messages.time_boot_ms(math.inf) == 0
    assert messages.temperature_cdegc(-0.004) == 1 and messages.temperature_cdegc(-12.345) == -1234
    assert status_messages.software_version_word("1.2.3") == 0x010203FF
    assert status_messages.software_version_word("0.4.0.dev1") == 0x00040000
    assert pytest.approx(1000.0) == messages.MG_PER_MPS2 * 9.80665
    np.testing.assert_allclose(messages.GAUSS_PER_UT * np.array([100.0]), [1.0])
