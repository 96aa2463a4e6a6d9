"""Firmware time unwrapping and mapping onto the bridge clock."""

import math
from itertools import pairwise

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
    last = -1.0
    for _ in range(400):
        t += 0.01
        stamped, dt = tb.stamp(None, t)
        # Never ahead of the arrival, never backwards, never far behind.
        assert last < stamped <= t
        assert t - stamped <= tb.settings.text_max_lag_s + dt
        last = stamped
    assert dt == pytest.approx(0.01, rel=0.01)
    assert stamped == pytest.approx(t, abs=1e-3)  # once the rate is learnt, on the arrivals


def test_text_batches_are_spread_causally_at_the_rate():
    """Bursts of 8 lines every 40 ms (200 Hz): one stamp per 5 ms, the newest of each burst no
    later than its arrival, never backwards."""
    tb = Timebase()
    stamps = []
    for burst in range(200):
        arrival = 1.0 + burst * 0.040
        tb.begin_batch(arrival, 8)
        batch = [tb.stamp(None, arrival)[0] for _ in range(8)]
        assert batch[-1] <= arrival
        assert batch[0] >= arrival - 8 * 0.005 - tb.settings.text_max_lag_s
        stamps += batch
    steps = [b - a for a, b in pairwise(stamps)]
    assert min(steps) > 0
    assert steps[-100:] == pytest.approx([0.005] * 100, abs=2e-4)


def test_text_burst_after_a_stall_is_compressed_not_ahead():
    tb = Timebase()
    for k in range(100):
        tb.stamp(None, k * 0.005)
    last = tb.stamp(None, 0.5)[0]
    # 30 samples arrive at once only 50 ms later (a late read): squeezed, still causal.
    tb.begin_batch(0.55, 30)
    batch = [tb.stamp(None, 0.55)[0] for _ in range(30)]
    assert last < batch[0] and batch[-1] <= 0.55
    assert all(b > a for a, b in pairwise(batch))


def test_frozen_firmware_clock_falls_back_to_arrival_and_recovers():
    tb = Timebase()
    tb.set_nominal_rate(200.0)
    for k in range(50):
        tb.stamp(1_000_000 + k * 5000, 1.0 + k * 0.005)
    frozen_us = 1_000_000 + 49 * 5000
    times = []
    for k in range(50, 100):
        t, dt = tb.stamp(frozen_us, 1.0 + k * 0.005)
        assert dt == pytest.approx(0.005)  # never 0
        times.append(t)
    assert tb.clock_frozen and tb.clock_faults == 1
    assert all(b > a for a, b in pairwise(times))  # streams keep moving
    assert times[-1] == pytest.approx(1.0 + 99 * 0.005, abs=0.03)
    # The clock runs again (from wherever it is now): one restart, then normal dt.
    dts = []
    for k in range(100, 150):
        t, dt = tb.stamp(9_000_000 + k * 5000, 1.0 + k * 0.005)
        dts.append(dt)
    assert not tb.clock_frozen
    assert dts == pytest.approx([0.005] * 50)
    assert tb.clock_faults == 1


def test_unexplained_jump_gives_nominal_dt_lost_samples_do_not():
    tb = Timebase()
    tb.set_nominal_rate(200.0)
    tb.stamp(1_000_000, 1.0)
    _, dt = tb.stamp(1_300_000, 1.005)  # +300 ms, no sample lost: the clock jumped
    assert dt == pytest.approx(0.005) and tb.clock_jumps == 1
    _, dt = tb.stamp(1_320_000, 1.025, lost_before=3)  # 3 lost: a real 20 ms step
    assert dt == pytest.approx(0.020) and tb.clock_jumps == 1


def test_last_time_is_the_latest_stamp_and_forgotten_on_reset():
    tb = Timebase()
    assert math.isnan(tb.last_time_s)
    for i in range(3):
        t, _ = tb.stamp(1_000_000 + 5000 * i, 2.0 + 0.005 * i)
        assert tb.last_time_s == t
    tb.reset()
    assert math.isnan(tb.last_time_s)
