"""Recorded data from elsewhere (BROAD .npz, sensor CSV) and from captures, as ImuSamples."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from bridge_harness import BROAD

from bench.replay_speed import write_sim_capture
from bridge.offline_data import (
    BROAD_FIELDS,
    SENSOR_CSV_HEADER,
    OfflineDataError,
    capture_samples,
    read_broad_npz,
    read_recorded,
    read_sensor_csv,
)
from bridge.sources.base import SourceError


def write_npz(path: Path, n: int = 50, rate_hz: float = 100.0, **override: object) -> None:
    """A tiny synthetic BROAD trial with the dataset's keys."""
    rng = np.random.default_rng(1)
    arrays: dict[str, object] = {
        "imu_gyr": rng.normal(0.0, 0.01, (n, 3)),
        "imu_acc": np.tile([0.0, 0.0, 9.81], (n, 1)) + rng.normal(0.0, 0.01, (n, 3)),
        "imu_mag": np.tile([20.0, 0.0, -40.0], (n, 1)),
        "opt_quat": np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
        "movement": np.arange(n) >= n // 2,
        "sampling_rate": np.array(rate_hz),
    }
    arrays["imu_mag"][3] = np.nan  # type: ignore[index]
    arrays.update(override)
    np.savez(path, **arrays)  # type: ignore[arg-type]


def test_npz_reader_gives_one_sample_per_row_with_times_and_truth(tmp_path: Path) -> None:
    path = tmp_path / "trial.npz"
    write_npz(path, n=50, rate_hz=100.0)
    data = read_broad_npz(path)
    assert data.name == "trial" and data.rate_hz == 100.0 and len(data.samples) == 50
    assert data.samples[10].time_s == pytest.approx(0.1)
    assert all(s.dt_s == pytest.approx(0.01) for s in data.samples)
    assert data.samples[3].mag_ut is None  # NaN row: no reading
    assert data.samples[4].mag_ut is not None
    np.testing.assert_allclose(data.samples[4].mag_ut, [20.0, 0.0, -40.0])
    assert data.truth_enu is not None and data.truth_enu.shape == (50, 4)
    assert data.movement is not None and int(data.movement.sum()) == 25


def test_npz_reader_names_missing_keys_and_bad_shapes(tmp_path: Path) -> None:
    path = tmp_path / "bad.npz"
    np.savez(path, imu_gyr=np.zeros((3, 3)))
    with pytest.raises(OfflineDataError, match=r"missing field.*imu_acc"):
        read_broad_npz(path)
    write_npz(path, n=10, imu_acc=np.zeros((10, 2)))
    with pytest.raises(OfflineDataError, match=r"imu_acc has shape \(10, 2\)"):
        read_broad_npz(path)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(OfflineDataError, match=r"junk\.npz"):
        read_broad_npz(tmp_path / "junk.npz")
    assert set(BROAD_FIELDS) == {
        "imu_gyr", "imu_acc", "imu_mag", "opt_quat", "movement", "sampling_rate"
    }  # fmt: skip


def test_sensor_csv_reader_takes_the_documented_header_and_empty_mag(tmp_path: Path) -> None:
    path = tmp_path / "sensors.csv"
    path.write_text(
        SENSOR_CSV_HEADER + "\n"
        "0.000,0.01,0.02,0.03,0.1,0.2,-9.8,20,1,40\n"
        "0.005,0.01,0.02,0.03,0.1,0.2,-9.8,,,\n"
        "0.010,0.01,0.02,0.03,0.1,0.2,-9.8,21,2,41\n"
    )
    data = read_sensor_csv(path)
    assert len(data.samples) == 3 and data.skipped_rows == 0
    assert data.rate_hz == pytest.approx(200.0)
    s0, s1, s2 = data.samples
    np.testing.assert_allclose(s0.gyro_rads, [0.01, 0.02, 0.03])
    np.testing.assert_allclose(s0.accel_mps2, [0.1, 0.2, -9.8])
    assert s1.mag_ut is None and s2.mag_ut is not None
    assert s1.dt_s == pytest.approx(0.005) and s0.dt_s == pytest.approx(0.005)
    assert read_recorded(path).samples[2].time_s == pytest.approx(0.01)


def test_sensor_csv_bad_rows_are_counted_and_named_not_fatal(tmp_path: Path) -> None:
    path = tmp_path / "sensors.csv"
    path.write_text(
        SENSOR_CSV_HEADER + "\n"
        "0.000,0,0,0,0,0,-9.8,,,\n"
        "0.005,0,zero,0,0,0,-9.8,,,\n"
        "0.000,0,0,0,0,0,-9.8,,,\n"
        "0.010,0,0\n"
        "0.015,0,0,0,0,0,-9.8,,,\n"
    )
    data = read_sensor_csv(path)
    assert len(data.samples) == 2 and data.skipped_rows == 3
    assert "line 3" in data.notes[0]
    bad = tmp_path / "other.csv"
    bad.write_text("t,gx\n1,2\n")
    with pytest.raises(OfflineDataError, match="not a sensor CSV"):
        read_sensor_csv(bad)
    with pytest.raises(OfflineDataError, match="unknown kind of file"):
        read_recorded(tmp_path / "data.bin")


def test_capture_samples_are_the_units_stage_samples_in_body_frame(tmp_path: Path) -> None:
    path = tmp_path / "still.cap"
    count = write_sim_capture(path, 200.0, 3.0, "still", seed=0)
    samples = list(capture_samples(path))
    assert len(samples) == count
    times = np.array([s.time_s for s in samples])
    assert np.all(np.diff(times) > 0)
    assert np.median(np.diff(times)) == pytest.approx(0.005, rel=1e-3)
    accel = np.mean([s.accel_mps2 for s in samples], axis=0)
    assert accel[2] == pytest.approx(-9.8, abs=0.8)  # FRD, lying level: z reads -g
    assert any(s.mag_ut is not None for s in samples)
    (tmp_path / "not.cap").write_bytes(b"hello")
    with pytest.raises(SourceError):
        list(capture_samples(tmp_path / "not.cap"))


@pytest.mark.skipif(not BROAD.is_dir(), reason=f"no BROAD data at {BROAD} (see bench/README.md)")
def test_a_real_broad_trial_reads() -> None:
    trial = sorted(BROAD.glob("*.npz"))[0]
    data = read_broad_npz(trial)
    assert data.rate_hz == pytest.approx(285.714, rel=1e-4)
    assert len(data.samples) > 1000
    g = np.linalg.norm(np.mean([s.accel_mps2 for s in data.samples[:50]], axis=0))
    assert g == pytest.approx(9.81, abs=0.3)
    assert math.isfinite(data.samples[0].time_s)
