"""Firmware time unwrapping and mapping onto the bridge clock."""

import pytest

from bridge.timebase import Timebase


def test_dt_from_firmware_clock_and_offset_from_smallest_delay():
    tb = Timebase()
    delays = [0.004, 0.001, 0.006, 0.002, 0.001]
    out = []
    for i, d in enumerate(delays):
        fw_us = 1_000_000 + i * 5000
        out.append(tb.stamp(fw_us, 10.0 + i * 0.005 + d))
    assert [dt for _, dt in out[1:]] == pytest.approx([0.005] * 4)
    # After the 1 ms delay has been seen, samples are stamped 1 ms after their true instant
    # (plus at most the drift allowance), regardless of later jitter.
    for i in (2, 3, 4):
        assert out[i][0] == pytest.approx(10.0 + i * 0.005 + 0.001, abs=3e-5)


def test_unwraps_32_bit_micros():
    tb = Timebase()
    start = (1 << 32) - 10_000
    t0, _ = tb.stamp(start, 5.0)
    _, dt1 = tb.stamp((start + 5000) % (1 << 32), 5.005)
    _, dt2 = tb.stamp((start + 10_000) % (1 << 32), 5.010)
    t3, dt3 = tb.stamp((start + 15_000) % (1 << 32), 5.015)
    assert (dt1, dt2, dt3) == pytest.approx((0.005, 0.005, 0.005))
    assert t3 - t0 == pytest.approx(0.015)
    assert tb.restarts == 0


def test_device_restart_restarts_mapping():
    tb = Timebase()
    tb.set_nominal_rate(100.0)
    tb.stamp(50_000_000, 50.0)
    t, dt = tb.stamp(10_000, 60.0)  # firmware rebooted: its clock went back
    assert tb.restarts == 1
    assert dt == pytest.approx(0.01)
    assert t == pytest.approx(60.0)


def test_slow_firmware_clock_is_followed():
    tb = Timebase()
    # Firmware clock runs 0.1 % slow: arrival - fw grows by 1 ms per second.
    last = None
    for i in range(2001):
        fw_s = i * 0.005
        arrival = fw_s * 1.001 + 0.0005
        last = tb.stamp(round(fw_s * 1e6), arrival)
    assert last[0] == pytest.approx(2000 * 0.005 * 1.001 + 0.0005, abs=1e-4)


def test_text_format_uses_arrival_and_average_interval():
    tb = Timebase()
    t = 0.0
    for _ in range(400):
        t += 0.01
        stamped, dt = tb.stamp(None, t)
        assert stamped == t
    assert dt == pytest.approx(0.01, rel=0.01)
