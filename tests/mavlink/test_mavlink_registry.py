"""The message registry: the table is consistent with pymavlink and the settings, and the
endpoint built on it sends what the per-message branches it replaced sent, in the same order."""

from __future__ import annotations

from dataclasses import fields

import pytest
from calibration_testkit import HEALTHY, progress
from mavlink_testkit import connect, make_estimate, make_sample, of_type
from pymavlink.dialects.v20 import all as dialect

from bridge.mavlink import EndpointSettings, registry, status_messages
from bridge.records import CalibrationKind, CalibrationState, LinkHealth

OLD_SAMPLE_ORDER = [
    "RAW_IMU",
    "SCALED_IMU",
    "HIGHRES_IMU",
    "ATTITUDE",
    "ATTITUDE_QUATERNION",
    "LOCAL_POSITION_NED",
    "ODOMETRY",
    "NAMED_VALUE_INT",
]
"""The sending order of the ``if``/``elif`` ladder the registry replaced."""
OLD_GROUPS = {1: (27, 26, 105), 2: (1, 252), 6: (32, 331), 10: (30, 31)}
"""streams.DATA_STREAM_GROUPS before the registry."""


def test_every_row_is_the_message_pymavlink_knows():
    names = [row.name for row in registry.ROWS]
    assert len(set(names)) == len(names)
    for row in registry.ROWS:
        assert getattr(dialect, f"MAVLINK_MSG_ID_{row.name}") == row.msg_id


def test_every_rate_setting_drives_a_row_and_every_stream_has_one():
    rate_fields = {f.name for f in fields(EndpointSettings) if f.name.endswith("_rate_hz")}
    periodic = {row.rate_field for row in registry.PERIODIC}
    assert periodic == rate_fields
    assert all(row.rate_field is None for row in registry.ROWS if row.driver is registry.ONCE)
    settings = EndpointSettings(imu_rate_hz=7.0, mag_cal_progress_rate_hz=3.0)
    rates = settings.default_rates_hz()
    assert set(rates) == {row.msg_id for row in registry.PERIODIC}
    assert rates[27] == rates[26] == rates[105] == 7.0 and rates[191] == 3.0


def test_the_stream_groups_are_the_old_ones():
    got = {group: set(ids) for group, ids in registry.DATA_STREAM_GROUPS.items()}
    assert got == {group: set(ids) for group, ids in OLD_GROUPS.items()}


def test_sample_and_clock_messages_go_out_in_the_old_order(linked, clock):
    endpoint, peer = linked
    endpoint.set_health(HEALTHY)
    endpoint.publish(make_sample(0.0), make_estimate(0.0, mag_heading_rad=1.0))
    clock.now_s = 1.0
    endpoint.tick()
    endpoint.statustext(6, "end")
    kinds = [m.get_type() for m in peer.collect_until_marker("end")]
    assert kinds == [*OLD_SAMPLE_ORDER, "HEARTBEAT", "SYS_STATUS", "NAMED_VALUE_FLOAT"]


def test_mag_cal_progress_is_a_stream_of_its_own(linked, clock):
    endpoint, peer = linked
    peer.conn.mav.request_data_stream_send(1, 1, 0, 4, 1)  # MAVProxy: all streams at 4 Hz
    peer.conn.mav.command_long_send(1, 1, 510, 0, 191, 0, 0, 0, 0, 0, 0)  # GET_MESSAGE_INTERVAL
    reply = peer.wait_type("MESSAGE_INTERVAL", pump=endpoint.poll)
    assert (reply.message_id, reply.interval_us) == (191, 100_000)
    endpoint.calibration_update(progress(CalibrationKind.COMPASS, CalibrationState.COLLECTING))

    def one_second(start_s: float) -> list:
        for k in range(1, 51):
            clock.now_s = start_s + k / 50
            endpoint.tick()
        endpoint.statustext(6, f"at {start_s}")
        return of_type(peer.collect_until_marker(f"at {start_s}"), "MAG_CAL_PROGRESS")

    assert len(one_second(10.0)) == 10  # untouched by the 4 Hz of REQUEST_DATA_STREAM
    peer.conn.mav.command_long_send(1, 1, 511, 0, 191, 250_000, 0, 0, 0, 0, 0)  # 4 Hz
    peer.wait_type("COMMAND_ACK", pump=endpoint.poll)
    assert len(one_second(20.0)) == 4


@pytest.mark.parametrize(
    ("health", "calibrating", "state"),
    [
        (None, False, 1),  # BOOT
        (None, True, 2),  # CALIBRATING
        (HEALTHY, False, 4),  # ACTIVE
        (HEALTHY, True, 2),
        (LinkHealth(device_connected=False), True, 5),  # CRITICAL wins: the link is down
    ],
)
def test_heartbeat_state(health, calibrating, state):
    assert status_messages.system_state(health, calibrating) == state
    assert status_messages.heartbeat(health, calibrating).system_status == state


def test_heartbeat_says_calibrating_on_every_connection(peers, endpoints, clock):
    a, b = peers(), peers()
    endpoint = endpoints(a.bridge_output, b.bridge_output, clock=clock)
    endpoint.set_health(HEALTHY)
    connect(a, endpoint)
    endpoint.calibration_update(
        progress(CalibrationKind.GYRO, CalibrationState.COLLECTING, "Hold the vehicle still")
    )
    clock.now_s = 1.0
    endpoint.tick()
    for peer in (a, b):
        assert peer.wait_type("STATUSTEXT").text == "Hold the vehicle still"
        assert peer.wait_type("HEARTBEAT").system_status == 2
