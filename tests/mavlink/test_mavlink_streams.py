"""Stream scheduling: exact rates from a synthetic 200 Hz clock, interval commands, data streams."""

from __future__ import annotations

import time

import numpy as np
import pytest
from mavlink_testkit import connect, make_estimate, make_sample, of_type, publish_run

from bridge.mavlink.commands import MAV_CMD_GET_MESSAGE_INTERVAL, MAV_CMD_SET_MESSAGE_INTERVAL
from bridge.mavlink.streams import (
    MSG_ATTITUDE,
    MSG_HEARTBEAT,
    MSG_LOCAL_POSITION_NED,
    MSG_RAW_IMU,
    StreamSchedule,
)

RATE_HZ = 200.0
PERIOD_S = 1.0 / RATE_HZ


def sent_indices(schedule: StreamSchedule, msg_id: int, times) -> list[int]:
    return [k for k, t in enumerate(times) if schedule.due(msg_id, t)]


def attitude_schedule(
    rate_hz: float = 50.0, sample_period_s: float | None = PERIOD_S
) -> StreamSchedule:
    return StreamSchedule({MSG_ATTITUDE: rate_hz, MSG_HEARTBEAT: 1.0}, sample_period_s)


def test_50_hz_from_200_hz_is_every_4th_sample():
    times = [k * PERIOD_S for k in range(2000)]  # 10 s; k * 0.005 is not exact in binary
    assert sent_indices(attitude_schedule(), MSG_ATTITUDE, times) == list(range(0, 2000, 4))


def test_jittery_sample_stamps_still_pick_every_4th_sample():
    rng = np.random.default_rng(7)
    times = [k * PERIOD_S + j for k, j in enumerate(rng.uniform(-0.002, 0.002, 2000))]
    assert sent_indices(attitude_schedule(), MSG_ATTITUDE, times) == list(range(0, 2000, 4))


def test_every_sample_asked_for_is_every_sample_however_its_stamps_jitter():
    """A ground station asking for the sample rate gets one message per sample, also when the
    time base stamps a sample early by most of a period (a prompt arrival lowering its offset)."""
    rng = np.random.default_rng(11)
    times = [k * PERIOD_S + j for k, j in enumerate(rng.uniform(-0.9, 0.9, 2000) * PERIOD_S)]
    times = sorted(times)  # stamps never go backwards
    schedule = attitude_schedule(RATE_HZ)
    assert sent_indices(schedule, MSG_ATTITUDE, times) == list(range(2000))
    faster = attitude_schedule(2 * RATE_HZ)  # asked above the sample rate: clamped to it
    assert sent_indices(faster, MSG_ATTITUDE, times) == list(range(2000))


def test_a_rate_that_does_not_divide_the_sample_rate_keeps_its_average():
    times = [k * PERIOD_S for k in range(2000)]
    sent = sent_indices(attitude_schedule(30.0), MSG_ATTITUDE, times)
    assert len(sent) == 300  # 10 s at 30 Hz
    # Closed form: the n-th message goes out on the sample nearest to n / 30 s.
    assert sent == [round(n * RATE_HZ / 30.0 + 1e-9) for n in range(300)]


def test_a_gap_in_the_samples_resyncs_instead_of_bursting():
    schedule = attitude_schedule()
    before = [k * PERIOD_S for k in range(200)]
    after = [2.0 + k * PERIOD_S for k in range(20)]
    sent = sent_indices(schedule, MSG_ATTITUDE, before + after)
    assert sent[-5:] == [200, 204, 208, 212, 216]  # one message at 2.0 s, then every 4th again


def test_the_clock_going_back_does_not_stall_a_stream():
    schedule = attitude_schedule()
    first = [k * PERIOD_S for k in range(100)]
    sent = sent_indices(schedule, MSG_ATTITUDE, first + first)  # a replay restarted at 0
    assert sent == [*range(0, 100, 4), *range(100, 200, 4)]


def test_intervals_are_clamped_to_the_sample_period():
    schedule = attitude_schedule(sample_period_s=None)
    schedule.set_interval(MSG_ATTITUDE, 0.001)
    assert schedule.interval_us(MSG_ATTITUDE) == 1000  # device rate not known yet
    schedule.set_sample_period(PERIOD_S)
    assert schedule.interval_us(MSG_ATTITUDE) == 5000
    times = [k * PERIOD_S for k in range(100)]
    assert sent_indices(schedule, MSG_ATTITUDE, times) == list(range(100))
    # Clock-driven streams are not clamped by the device rate.
    schedule.set_interval(MSG_HEARTBEAT, 0.001)
    assert schedule.interval_us(MSG_HEARTBEAT) == 1000


def test_stopped_default_and_unknown_intervals():
    schedule = attitude_schedule()
    schedule.set_interval(MSG_ATTITUDE, None)
    assert schedule.interval_us(MSG_ATTITUDE) == -1
    assert not any(schedule.due(MSG_ATTITUDE, k * PERIOD_S) for k in range(10))
    schedule.reset_to_default(MSG_ATTITUDE)
    assert schedule.interval_us(MSG_ATTITUDE) == 20000
    assert schedule.interval_us(MSG_RAW_IMU) == 0  # not in this table: "not available"
    assert StreamSchedule({MSG_ATTITUDE: 0.0}).interval_us(MSG_ATTITUDE) == -1  # off by default
    with pytest.raises(ValueError):
        StreamSchedule({MSG_ATTITUDE: -1.0})


# End to end: publish() at 200 Hz on a synthetic clock, counted by a pymavlink peer.


def run_phase(endpoint, peer, start_s: float, seconds: float = 1.0, marker: str = "phase"):
    publish_run(endpoint, start_s, round(seconds * RATE_HZ), peer)
    endpoint.statustext(6, marker)
    return peer.collect_until_marker(marker)


def command(endpoint, peer, cmd: int, *params: float):
    peer.command_long(cmd, params)
    return peer.wait_for(
        lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, pump=endpoint.poll
    )


def test_default_rates_at_200_hz(linked):
    endpoint, peer = linked
    msgs = run_phase(endpoint, peer, 0.0)
    attitude = of_type(msgs, "ATTITUDE")
    assert len(attitude) == 50
    assert set(np.diff([m.time_boot_ms for m in attitude])) == {20}
    for kind in ("RAW_IMU", "SCALED_IMU", "HIGHRES_IMU", "ATTITUDE_QUATERNION"):
        assert len(of_type(msgs, kind)) == 50, kind
    position = of_type(msgs, "LOCAL_POSITION_NED")
    assert len(position) == 10
    assert set(np.diff([m.time_boot_ms for m in position])) == {100}


@pytest.mark.parametrize(
    ("interval_us", "expected_count", "reported_us"),
    [
        (20000, 50, 20000),
        (100000, 10, 100000),
        (1000, 200, 5000),  # faster than the device: clamped to every sample
        (-1, 0, -1),  # stopped
        (0, 50, 20000),  # back to the default
    ],
)
def test_set_message_interval_changes_the_rate(linked, interval_us, expected_count, reported_us):
    endpoint, peer = linked
    if interval_us == 0:
        assert (
            command(endpoint, peer, MAV_CMD_SET_MESSAGE_INTERVAL, MSG_ATTITUDE, 250000).result == 0
        )
    ack = command(endpoint, peer, MAV_CMD_SET_MESSAGE_INTERVAL, MSG_ATTITUDE, interval_us)
    assert ack.result == 0  # ACCEPTED
    msgs = run_phase(endpoint, peer, 5.0)
    assert len(of_type(msgs, "ATTITUDE")) == expected_count
    assert len(of_type(msgs, "ATTITUDE_QUATERNION")) == 50  # untouched
    ack = command(endpoint, peer, MAV_CMD_GET_MESSAGE_INTERVAL, MSG_ATTITUDE)
    assert ack.result == 0
    reply = peer.wait_type("MESSAGE_INTERVAL")
    assert (reply.message_id, reply.interval_us) == (MSG_ATTITUDE, reported_us)


def test_intervals_follow_a_later_device_rate(linked):
    endpoint, peer = linked
    command(endpoint, peer, MAV_CMD_SET_MESSAGE_INTERVAL, MSG_LOCAL_POSITION_NED, 1000)
    endpoint.set_sample_rate(100.0)
    command(endpoint, peer, MAV_CMD_GET_MESSAGE_INTERVAL, MSG_LOCAL_POSITION_NED)
    assert peer.wait_type("MESSAGE_INTERVAL").interval_us == 10000


def wait_until_received(endpoint, count: int) -> None:
    for _ in range(2000):
        endpoint.poll()
        if endpoint.stats.packets_received >= count:
            return
        time.sleep(0.001)
    raise AssertionError(f"the endpoint did not receive {count} packets")


def test_request_data_stream_groups(linked):
    endpoint, peer = linked
    mav = peer.conn.mav

    mav.request_data_stream_send(1, 1, 10, 10, 1)  # EXTRA1 (attitude) at 10 Hz
    wait_until_received(endpoint, 1)
    msgs = run_phase(endpoint, peer, 0.0)
    assert len(of_type(msgs, "ATTITUDE")) == 10
    assert len(of_type(msgs, "ATTITUDE_QUATERNION")) == 10
    assert len(of_type(msgs, "RAW_IMU")) == 50

    mav.request_data_stream_send(1, 1, 1, 0, 0)  # RAW_SENSORS stop
    wait_until_received(endpoint, 2)
    msgs = run_phase(endpoint, peer, 1.0)
    for kind in ("RAW_IMU", "SCALED_IMU", "HIGHRES_IMU"):
        assert of_type(msgs, kind) == []
    assert len(of_type(msgs, "ATTITUDE")) == 10

    mav.request_data_stream_send(1, 1, 0, 4, 1)  # ALL at 4 Hz, as MAVProxy asks on connect
    wait_until_received(endpoint, 3)
    msgs = run_phase(endpoint, peer, 2.0)
    for kind in (
        "RAW_IMU",
        "SCALED_IMU",
        "HIGHRES_IMU",
        "ATTITUDE",
        "ATTITUDE_QUATERNION",
        "LOCAL_POSITION_NED",
    ):
        assert len(of_type(msgs, kind)) == 4, kind

    mav.request_data_stream_send(1, 1, 6, 1000, 1)  # POSITION faster than the device: capped
    mav.request_data_stream_send(1, 1, 10, 0, 1)  # start without a rate: the defaults
    mav.request_data_stream_send(1, 1, 3, 5, 1)  # RC_CHANNELS: not ours, ignored
    mav.request_data_stream_send(7, 1, 1, 50, 1)  # another system: ignored
    wait_until_received(endpoint, 7)
    msgs = run_phase(endpoint, peer, 3.0)
    assert len(of_type(msgs, "LOCAL_POSITION_NED")) == 200
    assert len(of_type(msgs, "ATTITUDE")) == 50
    assert len(of_type(msgs, "RAW_IMU")) == 4


def test_rates_are_per_connection(peers, endpoints, clock):
    a, b = peers(), peers()
    endpoint = endpoints(a.bridge_output, b.bridge_output, clock=clock)
    endpoint.set_sample_rate(RATE_HZ)
    connect(a, endpoint)
    b.wait_type("HEARTBEAT")
    assert command(endpoint, a, MAV_CMD_SET_MESSAGE_INTERVAL, MSG_ATTITUDE, -1).result == 0
    assert of_type(b.drain(), "COMMAND_ACK") == []  # the reply went only to the requester
    publish_run(endpoint, 0.0, 200, a, b)
    endpoint.statustext(6, "end")
    assert of_type(a.collect_until_marker("end"), "ATTITUDE") == []
    assert len(of_type(b.collect_until_marker("end"), "ATTITUDE")) == 50


def test_default_rates_come_from_the_settings(peers, endpoints, clock):
    peer = peers()
    endpoint = endpoints(
        peer.bridge_output,
        clock=clock,
        imu_rate_hz=0.0,
        attitude_rate_hz=25.0,
        position_rate_hz=1.0,
    )
    endpoint.set_sample_rate(RATE_HZ)
    connect(peer, endpoint)
    msgs = run_phase(endpoint, peer, 0.0, seconds=2.0)
    assert of_type(msgs, "RAW_IMU") == [] and of_type(msgs, "HIGHRES_IMU") == []
    assert len(of_type(msgs, "ATTITUDE")) == 50
    assert len(of_type(msgs, "LOCAL_POSITION_NED")) == 2


def test_streams_stop_while_no_samples_arrive_but_heartbeats_go_on(linked, clock):
    endpoint, peer = linked
    endpoint.publish(make_sample(0.0), make_estimate(0.0))
    endpoint.statustext(6, "published")
    assert len(of_type(peer.collect_until_marker("published"), "ATTITUDE")) == 1

    def ticks():
        for k in range(1, 151):
            clock.now_s = k / 50.0
            endpoint.tick()

    ticks()
    endpoint.statustext(6, "end")
    msgs = peer.collect_until_marker("end")
    assert len(of_type(msgs, "HEARTBEAT")) == 3
    assert of_type(msgs, "ATTITUDE") == []
