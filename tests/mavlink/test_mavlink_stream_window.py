"""``StreamSchedule.due_ids`` (the quiet window that skips samples on which nothing is due)
against the obvious reference: asking ``due`` of every stream at every check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.mavlink.registry import CLOCK_ROWS, SAMPLE_DRIVEN, SAMPLE_ROWS
from bridge.mavlink.streams import StreamSchedule

RATES_HZ = {row.msg_id: 50.0 for row in SAMPLE_ROWS} | {row.msg_id: 1.0 for row in CLOCK_ROWS}
SAMPLE_IDS = tuple(row.msg_id for row in SAMPLE_ROWS)
CLOCK_IDS = tuple(row.msg_id for row in CLOCK_ROWS)


def mixed_rates() -> dict[int, float]:
    """Every-sample, fast, slow and stopped streams side by side."""
    rates = dict(RATES_HZ)
    chosen = (1000.0, 200.0, 50.0, 33.0, 10.0, 0.0, 1.0, 7.0)
    for msg_id, rate_hz in zip(SAMPLE_IDS, chosen, strict=True):
        rates[msg_id] = rate_hz
    return rates


def sample_times(rng: np.random.Generator, rate_hz: float, count: int) -> list[float]:
    """Sample stamps at ``rate_hz`` with jitter, gaps and the clock going back twice."""
    period_s = 1.0 / rate_hz
    times, t = [], 0.0
    for k in range(count):
        t += period_s * (1.0 + rng.uniform(-0.45, 0.45))
        if k % 997 == 500:
            t += rng.uniform(0.05, 2.0)  # a gap in the samples
        if k % 1499 == 1000:
            t -= rng.uniform(0.5, 3.0)  # a restarted replay
        times.append(t)
    return times


def changes(rng: np.random.Generator, count: int) -> dict[int, tuple[int, float | None]]:
    """At some checks, a ground station's new interval for one stream (None: stopped)."""
    out: dict[int, tuple[int, float | None]] = {}
    ids = SAMPLE_IDS + CLOCK_IDS
    for k in rng.choice(count, size=20, replace=False):
        interval = None if rng.random() < 0.2 else float(rng.choice([0.001, 0.004, 0.02, 0.3]))
        out[int(k)] = (int(rng.choice(ids)), interval)
    return out


@pytest.mark.parametrize("sample_rate_hz", [200.0, 1000.0])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_due_ids_send_what_asking_every_stream_sends(sample_rate_hz: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    count = 6000
    times = sample_times(rng, sample_rate_hz, count)
    changed = changes(rng, count)
    period_s = 1.0 / sample_rate_hz
    fast = StreamSchedule(mixed_rates(), period_s, min_clock_interval_s=0.02)
    slow = StreamSchedule(mixed_rates(), period_s, min_clock_interval_s=0.02)
    sent = 0
    for k, now_s in enumerate(times):
        if k in changed:
            msg_id, interval = changed[k]
            fast.set_interval(msg_id, interval)
            slow.set_interval(msg_id, interval)
        if k == count // 2:
            fast.set_sample_period(0.5 * period_s)
            slow.set_sample_period(0.5 * period_s)
        for group, ids in ((True, SAMPLE_IDS), (False, CLOCK_IDS)):
            expected = tuple(i for i in ids if slow.due(i, now_s))
            assert fast.due_ids(now_s, sample_driven=group) == expected, (k, now_s)
            sent += len(expected)
    assert sent > count  # the streams did go out


def test_a_new_interval_is_due_at_the_next_check() -> None:
    schedule = StreamSchedule(RATES_HZ, 0.005)
    attitude = SAMPLE_IDS[3]
    assert set(schedule.due_ids(0.0, sample_driven=True)) == SAMPLE_DRIVEN
    assert schedule.due_ids(0.005, sample_driven=True) == ()
    schedule.set_interval(attitude, 0.005)
    assert schedule.due_ids(0.005, sample_driven=True) == (attitude,)
    assert schedule.due_ids(0.010, sample_driven=True) == (attitude,)


@pytest.mark.parametrize("sample_rate_hz", [200.0, 1000.0])
@pytest.mark.parametrize("seed", [4, 5])
def test_quiet_until_is_exactly_when_the_next_stream_falls_due(
    sample_rate_hz: float, seed: int
) -> None:
    """The read loop leaves bytes waiting until ``quiet_until_s``: no stream may be due for a
    sample stamped before it, and one is due just after it (the window is tight)."""
    import copy

    rng = np.random.default_rng(seed)
    period_s = 1.0 / sample_rate_hz
    rates = dict(RATES_HZ)
    for msg_id, rate_hz in zip(
        SAMPLE_IDS, (50.0, 50.0, 10.0, 33.0, 0.0, 1.0, 7.0, 50.0), strict=True
    ):
        rates[msg_id] = rate_hz
    schedule = StreamSchedule(rates, period_s, min_clock_interval_s=0.02)
    t, checked = 0.0, 0
    for _ in range(3000):
        t += period_s * (1.0 + rng.uniform(-0.3, 0.3))
        schedule.due_ids(t, sample_driven=True)
        until_s = schedule.quiet_until_s()
        if not math.isfinite(until_s):
            continue
        checked += 1
        for probe_s in (t, (t + until_s) / 2, until_s - 1e-5):
            if probe_s < t:
                continue
            reference = copy.deepcopy(schedule)
            assert not [i for i in SAMPLE_IDS if reference.due(i, probe_s)], (t, probe_s)
        reference = copy.deepcopy(schedule)
        assert [i for i in SAMPLE_IDS if reference.due(i, until_s + 1e-5)], (t, until_s)
    assert checked > 1000


def test_quiet_until_is_unknown_with_a_stream_on_every_sample() -> None:
    rates = {msg_id: 50.0 for msg_id in SAMPLE_IDS}
    rates[SAMPLE_IDS[0]] = 1000.0
    schedule = StreamSchedule(rates, 0.001)
    for k in range(10):
        schedule.due_ids(k * 0.001, sample_driven=True)
        assert schedule.quiet_until_s() == -math.inf


def test_a_dormant_stream_is_never_due_and_keeps_its_interval() -> None:
    """MAG_CAL_PROGRESS without a compass calibration: its interval stays (MESSAGE_INTERVAL
    reports it), but it is never due and does not shorten the quiet window the loop sleeps
    through; woken, it is due at the next check."""
    rates = {msg_id: 1.0 for msg_id in CLOCK_IDS}
    fast_id = CLOCK_IDS[-1]
    rates[fast_id] = 10.0
    schedule = StreamSchedule(rates, None, min_clock_interval_s=0.02)
    assert set(schedule.due_ids(0.0, sample_driven=False)) == set(CLOCK_IDS)
    schedule.due_ids(0.001, sample_driven=False)
    assert schedule.quiet_until_s(sample_driven=False) == pytest.approx(0.1, abs=1e-5)
    schedule.set_dormant(fast_id, True)
    assert schedule.dormant(fast_id)
    assert schedule.interval_us(fast_id) == 100_000
    sent = [schedule.due_ids(k * 0.01, sample_driven=False) for k in range(1, 99)]
    assert not any(sent)  # the 1 Hz streams are not due before 1 s, the 10 Hz one never
    schedule.set_dormant(fast_id, True)  # no change: still asleep, the window kept
    assert schedule.quiet_until_s(sample_driven=False) == pytest.approx(1.0, abs=1e-5)
    assert not schedule.due(fast_id, 0.995)
    schedule.set_dormant(fast_id, False)
    assert schedule.due_ids(0.996, sample_driven=False) == (fast_id,)
    assert schedule.due_ids(1.05, sample_driven=False) == tuple(
        i for i in CLOCK_IDS if i != fast_id
    )
    assert schedule.due_ids(1.096, sample_driven=False) == (fast_id,)


def test_a_group_of_dormant_or_stopped_streams_is_quiet_for_ever() -> None:
    schedule = StreamSchedule({CLOCK_IDS[0]: 10.0, CLOCK_IDS[1]: 0.0}, None)
    schedule.set_dormant(CLOCK_IDS[0], True)
    assert schedule.due_ids(0.0, sample_driven=False) == ()
    assert schedule.quiet_until_s(sample_driven=False) == math.inf
