"""The simulated device: firmware clock, sequence numbers, 100 Hz magnetometer, host commands."""

from __future__ import annotations

import itertools
import threading

import numpy as np
import pytest

from bridge.records import MagStatus
from bridge.sim.device import SimulatedImu
from bridge.sim.scenarios import create_scenario
from bridge.sim.sensor import PERFECT_DEVICE, Mpu9250Model


def _imu(
    rate_hz: float = 200.0, start_time_s: float = 0.0, scenario: str = "tumble"
) -> SimulatedImu:
    return SimulatedImu(create_scenario(scenario, 1), Mpu9250Model(seed=1), rate_hz, start_time_s)


def test_samples_follow_the_scenario_clock() -> None:
    imu = _imu(200.0)
    scenario = create_scenario("tumble", 1)
    for i in range(50):
        raw, truth = imu.next_sample()
        assert truth.time_s == pytest.approx(i / 200.0, abs=1e-12)
        assert raw.time_us == round(i * 5000)
        assert raw.seq == i
        np.testing.assert_array_equal(truth.quaternion, scenario.truth(truth.time_s).quaternion)
    assert imu.time_s == pytest.approx(50 / 200.0)


def test_time_us_wraps_at_2_to_the_32() -> None:
    wrap_s = 2**32 / 1e6
    imu = _imu(200.0, start_time_s=wrap_s - 0.1)
    stamps = [imu.next_sample()[0].time_us for _ in range(60)]
    assert all(0 <= s <= 0xFFFFFFFF for s in stamps)  # type: ignore[operator]
    steps = [(b - a) & 0xFFFFFFFF for a, b in itertools.pairwise(stamps)]  # type: ignore[operator]
    assert steps == [5000] * 59
    assert sum(b < a for a, b in itertools.pairwise(stamps)) == 1  # type: ignore[operator]
    assert stamps[-1] < 500_000


def test_seq_is_shared_with_next_seq_and_wraps() -> None:
    imu = _imu()
    assert imu.next_sample()[0].seq == 0
    assert imu.next_seq() == 1  # e.g. an INFO packet
    assert imu.next_sample()[0].seq == 2
    for _ in range(65532):  # 3..65534
        imu.next_seq()
    assert imu.next_sample()[0].seq == 65535
    assert imu.next_sample()[0].seq == 0


@pytest.mark.parametrize(
    ("rate_hz", "every"), [(200.0, 2), (1000.0, 10), (100.0, 1), (50.0, 1), (250.0, 2)]
)
def test_mag_is_fresh_at_100_hz(rate_hz: float, every: int) -> None:
    imu = _imu(rate_hz)
    samples = [imu.next_sample()[0] for _ in range(40)]
    fresh = [bool(s.mag_status & MagStatus.NEW) for s in samples]
    assert fresh == [i % every == 0 for i in range(40)]
    for i, s in enumerate(samples):
        if not fresh[i]:
            assert s.mag == samples[i - 1].mag
    overrun = [bool(s.mag_status & MagStatus.OVERRUN) for s in samples]
    assert any(overrun[1:]) == (rate_hz < 100.0)  # at 50 Hz every other AK8963 sample is lost


def test_set_rate_changes_the_period_from_the_next_sample() -> None:
    imu = _imu(200.0)
    for _ in range(3):
        last, _ = imu.next_sample()
    imu.set_rate(1000.0)
    assert imu.info.rate_hz == 1000
    assert imu.rate_hz == 1000.0
    samples = [imu.next_sample()[0] for _ in range(25)]
    times = [last.time_us] + [s.time_us for s in samples]
    assert np.diff(times).tolist() == [1000] * 25  # type: ignore[arg-type]
    assert [bool(s.mag_status & MagStatus.NEW) for s in samples] == [i % 10 == 0 for i in range(25)]
    imu.set_rate(333.0)
    assert imu.info.rate_hz == 333


def test_set_ranges_changes_quantisation_and_info() -> None:
    imu = SimulatedImu(create_scenario("still"), Mpu9250Model(PERFECT_DEVICE), 200.0)
    before, _ = imu.next_sample()
    imu.set_ranges(2, 1, 4)
    after, _ = imu.next_sample()
    info = imu.info
    assert (info.gyro_fs_code, info.accel_fs_code, info.dlpf_cfg) == (2, 1, 4)
    assert info.gyro_range_dps == 1000 and info.accel_range_g == 4
    # Same still attitude: accel counts halve at +/-4 g.
    np.testing.assert_allclose(np.array(after.accel) * 2, before.accel, atol=2)


def test_bad_commands_are_rejected_and_change_nothing() -> None:
    imu = _imu()
    with pytest.raises(ValueError, match="sample rate"):
        imu.set_rate(0.0)
    with pytest.raises(ValueError, match="sample rate"):
        imu.set_rate(5000.0)
    with pytest.raises(ValueError, match="full-scale"):
        imu.set_ranges(0, 7, 3)
    assert imu.info.rate_hz == 200 and imu.info.accel_fs_code == 0
    with pytest.raises(ValueError, match="start_time_s"):
        _imu(start_time_s=-1.0)


def test_runs_are_reproducible() -> None:
    imu_a, imu_b = _imu(), _imu()
    run_a = [imu_a.next_sample() for _ in range(300)]
    run_b = [imu_b.next_sample() for _ in range(300)]
    assert [raw for raw, _ in run_a] == [raw for raw, _ in run_b]
    for (_, ta), (_, tb) in zip(run_a, run_b, strict=True):
        np.testing.assert_array_equal(ta.quaternion, tb.quaternion)


def test_seq_numbers_stay_unique_across_threads() -> None:
    imu = _imu()
    seqs: list[list[int]] = [[], []]

    def sampler() -> None:
        seqs[0].extend(imu.next_sample()[0].seq for _ in range(3000))  # type: ignore[misc]

    def info_sender() -> None:
        seqs[1].extend(imu.next_seq() for _ in range(3000))

    threads = [threading.Thread(target=sampler), threading.Thread(target=info_sender)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(seqs[0] + seqs[1]) == list(range(6000))
    assert seqs[0] == sorted(seqs[0])
