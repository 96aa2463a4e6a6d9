"""ODOMETRY (331) as a pymavlink ground station receives it: frames, body-frame twist, covariance
triangles, NaN for the unknown, its stream rate and its reset counter."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import pytest
from mavlink_testkit import WAIT_S, make_estimate, make_sample, of_type, publish_run

from bridge.fusion.interface import create_estimator
from bridge.mavlink import ResetEstimator, messages
from bridge.mavlink.commands import (
    MAV_CMD_GET_MESSAGE_INTERVAL,
    MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_TEMPORARILY_REJECTED,
)
from bridge.mavlink.streams import MSG_ODOMETRY

F32 = 1e-6  # relative tolerance of float32 fields
RATE_HZ = 200.0

# Distinct, symmetric positive-definite 3x3 covariances: every element differs, so a wrong
# triangle order (column-major, lower triangle, a block in the wrong place) cannot pass.
POSITION_COV = np.array([[4.0, 0.3, -0.2], [0.3, 5.0, 0.1], [-0.2, 0.1, 6.0]])
ATTITUDE_COV = np.array([[1e-4, 2e-5, -3e-5], [2e-5, 2e-4, 4e-5], [-3e-5, 4e-5, 9e-4]])
VELOCITY_COV = np.array([[0.04, 0.005, -0.002], [0.005, 0.09, 0.003], [-0.002, 0.003, 0.25]])


def with_covariances(estimate, attitude=None, velocity=None, position=None):
    return replace(
        estimate,
        attitude_covariance=attitude,
        velocity_covariance=velocity,
        position_covariance=position,
    )


def reference_triangle(matrix: np.ndarray) -> list[float]:
    """The obvious reference: numpy's row-major upper-triangle indices of the 6x6 matrix."""
    rows, cols = np.triu_indices(6)
    return [float(matrix[i, j]) for i, j in zip(rows, cols, strict=True)]


def assert_floats(got, expected) -> None:
    """Equal as float32 values, NaN where NaN is expected."""
    got = np.asarray(got, dtype=float)
    expected = np.asarray(expected, dtype=float)
    assert got.shape == expected.shape
    np.testing.assert_array_equal(np.isnan(got), np.isnan(expected))
    known = ~np.isnan(expected)
    np.testing.assert_allclose(got[known], expected[known], rtol=F32, atol=1e-12)


def received_after(endpoint, peer, action, marker="marker"):
    action()
    endpoint.statustext(6, marker)
    return peer.collect_until_marker(marker)


def one_odometry(endpoint, peer, sample, estimate):
    msgs = received_after(endpoint, peer, lambda: endpoint.publish(sample, estimate))
    (odometry,) = of_type(msgs, "ODOMETRY")
    return odometry


def command(endpoint, peer, cmd: int, *params: float):
    """Send a command; return its ACK and the requests the endpoint returned meanwhile."""
    requests = []
    peer.command_long(cmd, params)
    ack = peer.wait_for(
        lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd,
        pump=lambda: requests.extend(endpoint.poll()),
    )
    return ack, requests


def test_triangle_layout_against_known_positions():
    m = np.arange(36.0).reshape(6, 6)
    triangle = messages.covariance_triangle(m)
    assert triangle == reference_triangle(m)
    assert len(triangle) == messages.COVARIANCE_TRIANGLE_LENGTH == 21
    # Diagonal (x, y, z, roll, pitch, yaw) at 0, 6, 11, 15, 18, 20, the positions receivers read.
    assert [triangle[k] for k in (0, 6, 11, 15, 18, 20)] == [m[i, i] for i in range(6)]
    # Row 0 is the first six entries, row 1 the next five, ...
    assert triangle[:6] == list(m[0]) and triangle[6:11] == list(m[1, 1:])
    assert (triangle[5], triangle[12], triangle[17], triangle[19]) == (
        m[0, 5],
        m[2, 3],
        m[3, 5],
        m[4, 5],
    )
    with pytest.raises(ValueError, match="6x6"):
        messages.covariance_triangle(np.eye(3))


def test_odometry_level_with_every_covariance(linked):
    endpoint, peer = linked
    estimate = with_covariances(
        make_estimate(
            3.25,
            rates_rads=(0.01, -0.02, 0.03),
            velocity_mps=(1.0, -2.0, 0.5),
            position_m=(10.0, -20.0, -1.5),
        ),
        attitude=ATTITUDE_COV,
        velocity=VELOCITY_COV,
        position=POSITION_COV,
    )
    odo = one_odometry(endpoint, peer, make_sample(3.25), estimate)

    assert odo.time_usec == 3_250_000
    assert (odo.frame_id, odo.child_frame_id) == (1, 12)  # MAV_FRAME_LOCAL_NED, BODY_FRD
    assert (odo.x, odo.y, odo.z) == pytest.approx((10.0, -20.0, -1.5), rel=F32)
    assert list(odo.q) == [1.0, 0.0, 0.0, 0.0]
    # Level and facing north: body and NED axes coincide.
    assert (odo.vx, odo.vy, odo.vz) == pytest.approx((1.0, -2.0, 0.5), rel=F32)
    assert (odo.rollspeed, odo.pitchspeed, odo.yawspeed) == pytest.approx(
        (0.01, -0.02, 0.03), rel=F32
    )

    pose = np.full((6, 6), np.nan)
    pose[:3, :3] = POSITION_COV
    pose[3:, 3:] = ATTITUDE_COV
    assert_floats(odo.pose_covariance, reference_triangle(pose))
    twist = np.full((6, 6), np.nan)
    twist[:3, :3] = VELOCITY_COV
    assert_floats(odo.velocity_covariance, reference_triangle(twist))
    # The rate variances are unknown: NaN on the last three diagonal positions.
    assert all(math.isnan(odo.velocity_covariance[k]) for k in (15, 18, 20))

    assert odo.reset_counter == 0
    assert odo.estimator_type == 0  # MAV_ESTIMATOR_TYPE_UNKNOWN: it has covariances
    assert odo.quality == 0  # unknown


def test_yawed_attitude_puts_the_twist_in_the_body_frame(linked):
    endpoint, peer = linked
    psi = math.radians(30.0)
    c, s = math.cos(psi), math.sin(psi)
    q = (math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2))  # yaw psi about down
    vn, ve, vd = 1.5, -0.5, 0.25
    a, b, d = 0.04, 0.09, 0.25  # N, E, D velocity variances
    estimate = with_covariances(
        make_estimate(1.0, quaternion=q, euler_rad=(0.0, 0.0, psi), velocity_mps=(vn, ve, vd)),
        attitude=ATTITUDE_COV,
        velocity=np.diag([a, b, d]),
        position=POSITION_COV,
    )
    odo = one_odometry(endpoint, peer, make_sample(1.0), estimate)

    assert list(odo.q) == pytest.approx(q, rel=F32)
    # Closed form of R^T v for a yaw psi: forward = vn cos + ve sin, right = -vn sin + ve cos.
    assert (odo.vx, odo.vy, odo.vz) == pytest.approx((vn * c + ve * s, -vn * s + ve * c, vd))
    expected = np.full((6, 6), np.nan)
    expected[:3, :3] = [
        [a * c * c + b * s * s, (b - a) * s * c, 0.0],
        [(b - a) * s * c, a * s * s + b * c * c, 0.0],
        [0.0, 0.0, d],
    ]
    assert_floats(odo.velocity_covariance, reference_triangle(expected))
    # The pose covariance stays in the NED pose frame: not rotated by the yaw.
    assert_floats(odo.pose_covariance[15:], reference_triangle(np.pad(ATTITUDE_COV, (3, 0)))[15:])
    assert_floats(odo.pose_covariance[:3], POSITION_COV[0])


def test_unknown_covariances_are_nan_in_element_0(linked):
    endpoint, peer = linked
    plain = make_estimate(2.0)
    odo = one_odometry(endpoint, peer, make_sample(2.0), plain)
    assert all(math.isnan(v) for v in odo.pose_covariance)
    assert all(math.isnan(v) for v in odo.velocity_covariance)
    assert odo.estimator_type == 1  # MAV_ESTIMATOR_TYPE_NAIVE: no covariance at all

    attitude_only = with_covariances(make_estimate(3.0), attitude=ATTITUDE_COV)
    odo = one_odometry(endpoint, peer, make_sample(3.0), attitude_only)
    assert math.isnan(odo.pose_covariance[0])  # no position covariance: the array is unknown
    assert odo.pose_covariance[15] == pytest.approx(ATTITUDE_COV[0, 0], rel=F32)
    assert math.isnan(odo.velocity_covariance[0])
    assert odo.estimator_type == 0


def test_report2015_partial_attitude_covariance(linked):
    """The report's estimator: roll and pitch Kalman variances, NaN yaw, no velocity or
    position covariance."""
    endpoint, peer = linked
    estimator = create_estimator("report2015", rate_hz=RATE_HZ)
    for _ in range(400):
        estimator.update((0.0, 0.0, 0.0), (0.0, 0.0, -9.80665), (20.0, 0.0, 40.0), 1 / RATE_HZ)
    estimate = estimator.estimate(2.0)
    cov = estimate.attitude_covariance
    assert np.isfinite(cov[0, 0]) and np.isfinite(cov[1, 1]) and math.isnan(cov[2, 2])

    odo = one_odometry(endpoint, peer, make_sample(2.0), estimate)
    assert math.isnan(odo.pose_covariance[0])
    assert odo.pose_covariance[15] == pytest.approx(cov[0, 0], rel=F32)
    assert odo.pose_covariance[18] == pytest.approx(cov[1, 1], rel=F32)
    assert math.isnan(odo.pose_covariance[20])
    assert all(math.isnan(v) for v in odo.velocity_covariance)
    assert list(odo.q) == pytest.approx(list(estimate.quaternion), rel=F32, abs=1e-7)


def test_odometry_streams_at_the_position_rate(linked):
    endpoint, peer = linked
    publish_run(endpoint, 0.0, 200, peer, rate_hz=RATE_HZ)  # 1 s of 200 Hz samples
    endpoint.statustext(6, "end")
    odometry = of_type(peer.collect_until_marker("end"), "ODOMETRY")
    assert len(odometry) == 10
    assert set(np.diff([m.time_usec for m in odometry])) == {100_000}


def run_second(endpoint, peer, start_s: float) -> list:
    publish_run(endpoint, start_s, 200, peer, rate_hz=RATE_HZ)
    endpoint.statustext(6, "end")
    return peer.collect_until_marker("end")


def wait_until_received(endpoint, count: int) -> None:
    deadline = time.monotonic() + WAIT_S
    while endpoint.stats.packets_received < count:
        if time.monotonic() > deadline:
            raise AssertionError(f"the endpoint did not receive {count} packets")
        endpoint.poll()
        time.sleep(0.001)


def test_odometry_rate_commands(linked):
    endpoint, peer = linked
    ack, _ = command(endpoint, peer, MAV_CMD_SET_MESSAGE_INTERVAL, MSG_ODOMETRY, 20000)
    assert ack.result == MAV_RESULT_ACCEPTED
    msgs = run_second(endpoint, peer, 0.0)
    assert len(of_type(msgs, "ODOMETRY")) == 50
    assert len(of_type(msgs, "LOCAL_POSITION_NED")) == 10  # untouched
    ack, _ = command(endpoint, peer, MAV_CMD_GET_MESSAGE_INTERVAL, MSG_ODOMETRY)
    reply = peer.wait_type("MESSAGE_INTERVAL")
    assert (reply.message_id, reply.interval_us) == (MSG_ODOMETRY, 20000)

    received = endpoint.stats.packets_received
    peer.conn.mav.request_data_stream_send(1, 1, 6, 2, 1)  # MAV_DATA_STREAM_POSITION at 2 Hz
    wait_until_received(endpoint, received + 1)  # REQUEST_DATA_STREAM has no reply
    msgs = run_second(endpoint, peer, 1.0)
    assert len(of_type(msgs, "ODOMETRY")) == 2
    assert len(of_type(msgs, "LOCAL_POSITION_NED")) == 2


def test_request_message_sends_one_odometry(linked):
    endpoint, peer = linked
    ack, _ = command(endpoint, peer, MAV_CMD_REQUEST_MESSAGE, MSG_ODOMETRY)
    assert ack.result == MAV_RESULT_TEMPORARILY_REJECTED  # nothing estimated yet

    ack, _ = command(endpoint, peer, MAV_CMD_SET_MESSAGE_INTERVAL, MSG_ODOMETRY, -1)
    estimate = with_covariances(make_estimate(0.5, position_m=(1.0, 2.0, 3.0)), position=np.eye(3))
    msgs = received_after(endpoint, peer, lambda: endpoint.publish(make_sample(0.5), estimate))
    assert of_type(msgs, "ODOMETRY") == []  # stopped

    ack, _ = command(endpoint, peer, MAV_CMD_REQUEST_MESSAGE, MSG_ODOMETRY)
    assert ack.result == MAV_RESULT_ACCEPTED
    odo = peer.wait_type("ODOMETRY")
    assert (odo.time_usec, odo.x, odo.y, odo.z) == (500_000, 1.0, 2.0, 3.0)
    assert [odo.pose_covariance[k] for k in (0, 6, 11)] == [1.0, 1.0, 1.0]


def test_reset_counter_counts_estimator_resets(linked):
    endpoint, peer = linked
    t = 0.0

    def next_odometry():
        nonlocal t
        t += 1.0  # a new phase each time, so ODOMETRY is due at once
        return one_odometry(endpoint, peer, make_sample(t), make_estimate(t))

    assert next_odometry().reset_counter == 0
    for expected in (1, 2):
        ack, requests = command(endpoint, peer, MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
        assert ack.result == MAV_RESULT_ACCEPTED
        assert [type(r) for r in requests] == [ResetEstimator]
        assert next_odometry().reset_counter == expected
        assert endpoint.estimator_resets == expected
    # param1 = 0 (no action) resets nothing.
    ack, requests = command(endpoint, peer, MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0)
    assert ack.result == MAV_RESULT_ACCEPTED and requests == []
    assert next_odometry().reset_counter == 2


def test_reset_counter_wraps_as_uint8():
    estimate = make_estimate(0.0)
    assert [messages.odometry(0.0, estimate, n).reset_counter for n in (255, 256, 257)] == [
        255,
        0,
        1,
    ]
