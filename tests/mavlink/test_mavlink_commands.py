"""Commands from a pymavlink ground station: results, replies, requests, target filtering, PING."""

from __future__ import annotations

import math
import time

import pytest
from mavlink_testkit import GCS_COMPONENT, GCS_SYSTEM, connect, make_estimate, make_sample, of_type

from bridge.mavlink import ResetEstimator
from bridge.mavlink.commands import (
    MAV_CMD_GET_MESSAGE_INTERVAL,
    MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
    MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
)
from bridge.records import LinkHealth

MAV_CMD_COMPONENT_ARM_DISARM = 400
MSG_GPS_RAW_INT = 24
MSG_HOME_POSITION = 242


def answer(endpoint, peer, cmd: int, *params: float, via_int: bool = False, **target):
    """Send a command and return (ACK, messages after it until the next poll round, requests)."""
    requests = []
    if via_int:
        peer.command_int(cmd, params, **target)
    else:
        peer.command_long(cmd, params, **target)

    def pump():
        requests.extend(endpoint.poll())

    ack = peer.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, pump=pump)
    endpoint.statustext(6, "end")
    after = peer.collect_until_marker("end")
    return ack, after, requests


def test_ack_is_addressed_to_the_sender(linked):
    endpoint, peer = linked
    ack, _, _ = answer(endpoint, peer, MAV_CMD_GET_MESSAGE_INTERVAL, 30)
    assert (ack.target_system, ack.target_component) == (GCS_SYSTEM, GCS_COMPONENT)
    assert (ack.get_srcSystem(), ack.get_srcComponent()) == (1, 1)
    assert (ack.progress, ack.result_param2) == (0, 0)


def test_get_message_interval_acks_then_replies(linked):
    endpoint, peer = linked
    ack, after, _ = answer(endpoint, peer, MAV_CMD_GET_MESSAGE_INTERVAL, 32)
    assert ack.result == MAV_RESULT_ACCEPTED
    (reply,) = of_type(after, "MESSAGE_INTERVAL")
    assert (reply.message_id, reply.interval_us) == (32, 100000)
    ack, after, _ = answer(endpoint, peer, MAV_CMD_GET_MESSAGE_INTERVAL, MSG_GPS_RAW_INT)
    assert ack.result == MAV_RESULT_ACCEPTED
    (reply,) = of_type(after, "MESSAGE_INTERVAL")
    assert (reply.message_id, reply.interval_us) == (MSG_GPS_RAW_INT, 0)  # 0: not available


@pytest.mark.parametrize(
    "params",
    [(MSG_GPS_RAW_INT, 100000), (30, -5), (math.nan, 1000), (30.5, 1000), (30, math.inf)],
)
def test_set_message_interval_refuses_what_it_cannot_do(linked, params):
    endpoint, peer = linked
    ack, _, _ = answer(endpoint, peer, MAV_CMD_SET_MESSAGE_INTERVAL, *params)
    assert ack.result == MAV_RESULT_DENIED


def test_request_message_sends_one_now(linked, clock):
    endpoint, peer = linked
    ack, after, _ = answer(endpoint, peer, MAV_CMD_REQUEST_MESSAGE, 30)
    assert ack.result == MAV_RESULT_TEMPORARILY_REJECTED  # no sample yet
    assert of_type(after, "ATTITUDE") == []

    endpoint.publish(
        make_sample(0.25), make_estimate(0.25, euler_rad=(0.0, 0.0, 0.75), mag_heading_rad=0.5)
    )
    for msg_id, kind in [
        (0, "HEARTBEAT"),
        (1, "SYS_STATUS"),
        (27, "RAW_IMU"),
        (26, "SCALED_IMU"),
        (105, "HIGHRES_IMU"),
        (30, "ATTITUDE"),
        (31, "ATTITUDE_QUATERNION"),
        (32, "LOCAL_POSITION_NED"),
        (251, "NAMED_VALUE_FLOAT"),
        (148, "AUTOPILOT_VERSION"),
    ]:
        ack, after, _ = answer(endpoint, peer, MAV_CMD_REQUEST_MESSAGE, msg_id)
        assert ack.result == MAV_RESULT_ACCEPTED, kind
        assert len(of_type(after, kind)) == 1, kind
    _, after, _ = answer(endpoint, peer, MAV_CMD_REQUEST_MESSAGE, 30)
    (attitude,) = of_type(after, "ATTITUDE")
    assert attitude.yaw == 0.75 and attitude.time_boot_ms == 250  # the latest sample's values
    _, after, _ = answer(endpoint, peer, MAV_CMD_REQUEST_MESSAGE, 251)
    (heading,) = of_type(after, "NAMED_VALUE_FLOAT")
    assert (heading.name, heading.value) == ("MAG_HDG", 0.5)


def test_request_message_interval_uses_param2(linked):
    endpoint, peer = linked
    ack, after, _ = answer(endpoint, peer, MAV_CMD_REQUEST_MESSAGE, 244, 31)
    assert ack.result == MAV_RESULT_ACCEPTED
    (reply,) = of_type(after, "MESSAGE_INTERVAL")
    assert (reply.message_id, reply.interval_us) == (31, 20000)


def test_request_message_for_something_we_do_not_send_is_denied(linked):
    endpoint, peer = linked
    ack, after, _ = answer(endpoint, peer, MAV_CMD_REQUEST_MESSAGE, MSG_HOME_POSITION)
    assert ack.result == MAV_RESULT_DENIED
    assert of_type(after, "HOME_POSITION") == []


def test_autopilot_version(linked):
    endpoint, peer = linked
    for cmd, params in [
        (MAV_CMD_REQUEST_MESSAGE, (148,)),
        (MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,)),
    ]:
        ack, after, _ = answer(endpoint, peer, cmd, *params)
        assert ack.result == MAV_RESULT_ACCEPTED
        (version,) = of_type(after, "AUTOPILOT_VERSION")
        # MAVLINK2 | COMMAND_INT | PARAM_ENCODE_C_CAST (every parameter goes out as REAL32)
        assert version.capabilities == 8192 | 8 | 131072
        assert version.flight_sw_version == (0 << 24) | (1 << 16) | (0 << 8) | 255  # 0.1.0 release


def test_heading_request_without_a_heading(linked):
    endpoint, peer = linked
    endpoint.set_health(LinkHealth(device_connected=True, mag_present=True))
    ack, after, _ = answer(endpoint, peer, MAV_CMD_REQUEST_MESSAGE, 251)
    assert ack.result == MAV_RESULT_TEMPORARILY_REJECTED  # magnetometer there, no heading yet
    endpoint.set_health(LinkHealth(device_connected=True, mag_present=False))
    ack, after, _ = answer(endpoint, peer, MAV_CMD_REQUEST_MESSAGE, 251)
    assert ack.result == MAV_RESULT_FAILED  # no magnetometer: waiting will not help
    assert of_type(after, "NAMED_VALUE_FLOAT") == []


@pytest.mark.parametrize(
    ("params", "result", "resets"),
    [
        ((1,), MAV_RESULT_ACCEPTED, 1),  # reboot the autopilot: reset the estimator
        ((0,), MAV_RESULT_ACCEPTED, 0),  # nothing for us
        ((0, 1), MAV_RESULT_ACCEPTED, 0),  # companion computer reboot: not us
        ((0, 0, 1, 1), MAV_RESULT_ACCEPTED, 1),  # component action aimed at component 1
        ((0, 0, 1, 0), MAV_RESULT_ACCEPTED, 1),  # ... or at all components
        ((0, 0, 1, 42), MAV_RESULT_ACCEPTED, 0),  # ... at another component
        ((4,), MAV_RESULT_ACCEPTED, 0),  # power on: already on
        ((2,), MAV_RESULT_DENIED, 0),  # shutdown
        ((3,), MAV_RESULT_DENIED, 0),  # reboot into the bootloader
        ((7,), MAV_RESULT_DENIED, 0),  # not a REBOOT_SHUTDOWN_ACTION
    ],
)
def test_reboot_resets_the_estimator(linked, params, result, resets):
    endpoint, peer = linked
    ack, _, requests = answer(endpoint, peer, MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, *params)
    assert ack.result == result
    assert requests == [ResetEstimator(GCS_SYSTEM, GCS_COMPONENT, peer.bridge_output)] * resets


def test_command_int_is_handled_like_command_long(linked):
    endpoint, peer = linked
    ack, _, requests = answer(endpoint, peer, MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1, via_int=True)
    assert ack.result == MAV_RESULT_ACCEPTED
    assert len(requests) == 1 and isinstance(requests[0], ResetEstimator)
    ack, after, _ = answer(endpoint, peer, MAV_CMD_GET_MESSAGE_INTERVAL, 30, via_int=True)
    assert (
        ack.result == MAV_RESULT_ACCEPTED
        and of_type(after, "MESSAGE_INTERVAL")[0].interval_us == 20000
    )
    ack, _, _ = answer(endpoint, peer, MAV_CMD_COMPONENT_ARM_DISARM, 1, via_int=True)
    assert ack.result == MAV_RESULT_UNSUPPORTED


@pytest.mark.parametrize("cmd", [MAV_CMD_COMPONENT_ARM_DISARM, 42428, 176, 0])
def test_unknown_commands_are_unsupported(linked, cmd):
    endpoint, peer = linked
    ack, _, requests = answer(endpoint, peer, cmd, 1)
    assert ack.result == MAV_RESULT_UNSUPPORTED
    assert requests == []


def nothing_arrives(endpoint, peer, seconds: float = 0.3) -> list:
    deadline = time.monotonic() + seconds
    requests = []
    while time.monotonic() < deadline:
        requests.extend(endpoint.poll())
        time.sleep(0.005)
    endpoint.statustext(6, "quiet")
    return [of_type(peer.collect_until_marker("quiet"), "COMMAND_ACK"), requests]


@pytest.mark.parametrize(("target_system", "target_component"), [(7, 1), (1, 200), (2, 0)])
def test_commands_for_others_are_ignored(linked, target_system, target_component):
    endpoint, peer = linked
    peer.command_long(MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (1,), target_system, target_component)
    assert nothing_arrives(endpoint, peer) == [[], []]


@pytest.mark.parametrize(("target_system", "target_component"), [(0, 0), (1, 0), (0, 1), (1, 1)])
def test_broadcast_and_own_targets_are_accepted(linked, target_system, target_component):
    endpoint, peer = linked
    ack, _, requests = answer(
        endpoint,
        peer,
        MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
        1,
        target_system=target_system,
        target_component=target_component,
    )
    assert ack.result == MAV_RESULT_ACCEPTED and len(requests) == 1


def test_identity_comes_from_the_settings(peers, endpoints, clock):
    peer = peers()
    endpoint = endpoints(peer.bridge_output, clock=clock, system_id=42, component_id=200)
    connect(peer, endpoint)
    heartbeat = of_type(peer.received, "HEARTBEAT")[0]
    assert (heartbeat.get_srcSystem(), heartbeat.get_srcComponent()) == (42, 200)
    peer.command_long(MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (1,), 42, 1)
    assert nothing_arrives(endpoint, peer) == [[], []]
    ack, _, requests = answer(
        endpoint, peer, MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1, target_system=42, target_component=200
    )
    assert ack.result == MAV_RESULT_ACCEPTED and len(requests) == 1


def test_ping_is_answered_to_the_pinger(linked):
    endpoint, peer = linked
    peer.conn.mav.ping_send(123_456_789, 42, 0, 0)
    reply = peer.wait_for(lambda m: m.get_type() == "PING", pump=endpoint.poll)
    assert (reply.time_usec, reply.seq) == (123_456_789, 42)
    assert (reply.target_system, reply.target_component) == (GCS_SYSTEM, GCS_COMPONENT)
    # A PING with a target is a response to someone else's ping: not answered.
    peer.conn.mav.ping_send(1, 43, 9, 9)
    deadline = time.monotonic() + 0.3
    while time.monotonic() < deadline:
        endpoint.poll()
        time.sleep(0.005)
    endpoint.statustext(6, "quiet")
    assert of_type(peer.collect_until_marker("quiet"), "PING") == []


def test_replies_go_only_to_the_requesting_connection(peers, endpoints, clock):
    a, b = peers(), peers()
    endpoint = endpoints(a.bridge_output, b.bridge_output, clock=clock)
    connect(a, endpoint)
    b.wait_type("SYS_STATUS")
    ack, _, _ = answer(endpoint, a, MAV_CMD_REQUEST_MESSAGE, 0)
    assert ack.result == MAV_RESULT_ACCEPTED
    endpoint.statustext(6, "end")
    on_b = b.collect_until_marker("end")
    assert of_type(on_b, "COMMAND_ACK") == [] and of_type(on_b, "HEARTBEAT") == []
