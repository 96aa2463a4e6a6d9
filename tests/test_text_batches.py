"""Text-format samples that arrive together (one read, one arrival time) are stamped apart at the
device's rate, so a ground station asking RAW_IMU at the sample rate gets one per sample."""

from __future__ import annotations

from itertools import pairwise

import pytest
from device_testkit import HandFed

from bridge.protocol.text import format_sample
from bridge.records import RawSample

MAV_CMD_SET_MESSAGE_INTERVAL = 511
MSG_RAW_IMU = 27


def _line(k: int) -> bytes:
    return format_sample(RawSample(accel=(k % 100, 0, 16384), gyro=(3, -2, 1), mag=(120, -40, 300)))


@pytest.mark.parametrize(("rate_hz", "burst"), [(200, 10), (100, 4), (200, 1)])
def test_raw_imu_at_the_sample_rate_gets_every_text_sample(tmp_path, rate_hz, burst) -> None:
    bridge = HandFed(tmp_path, fmt="text")
    p = bridge.pipeline
    period_s = 1.0 / rate_hz
    k = 0
    t = 0.0

    def bursts(count: int) -> None:
        nonlocal k, t
        for _ in range(count):
            t += burst * period_s
            bridge.feed(b"".join(_line(k + i) for i in range(burst)), t)
            k += burst

    try:
        bursts(600 // burst)  # the rate is learnt from the arrivals
        assert p.estimator_rate_hz == rate_hz
        bridge.listener.conn.mav.command_long_send(
            1, 1, MAV_CMD_SET_MESSAGE_INTERVAL, 0, MSG_RAW_IMU, round(1e6 / rate_hz), 0, 0, 0, 0, 0
        )
        bridge.wait_for("the COMMAND_ACK", lambda got: (bridge.idle(t), got.of("COMMAND_ACK"))[1])
        before = p.stats.samples

        def raw_now() -> list:
            return bridge.got.after(lambda m: m.get_type() == "COMMAND_ACK").of("RAW_IMU")

        for _ in range(10):  # paced: the listener's socket buffer holds about 200 datagrams
            bursts(100 // burst)
            sent = p.stats.samples - before
            bridge.wait_for(f"{sent} RAW_IMU", lambda got, sent=sent: len(raw_now()) >= sent)
        fed = p.stats.samples - before
        bridge.settle()
        raw = raw_now()
        assert fed == 1000
        assert len(raw) == fed  # one per sample, none lost to equal stamps
        stamps = [m.time_usec for m in raw]
        assert all(b > a for a, b in pairwise(stamps))  # never backwards
        assert stamps[-1] <= round(t * 1e6)  # never ahead of the newest arrival
        steps = sorted(b - a for a, b in pairwise(stamps))
        assert steps[len(steps) // 2] == pytest.approx(1e6 / rate_hz, rel=0.02)
    finally:
        bridge.close()
