"""`imu-bridge estimate`: any estimator over a BROAD trial or a sensor CSV, the replay's CSV out,
and with --truth the dataset's RMSE, scored as bench/accuracy.py scores it."""

from __future__ import annotations

import argparse
import math
import re
from pathlib import Path

import numpy as np
import pytest
from bridge_harness import BROAD

from bench.peers import OurEstimator
from bridge import broad_metric
from bridge.cli_offline import add_offline_parsers, cmd_estimate
from bridge.estimate_csv import HEADER, read_estimate_csv
from bridge.offline_data import SENSOR_CSV_HEADER, read_broad_npz
from bridge.offline_estimate import run_estimator

RATE_HZ = 100.0


def estimate_cli(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="imu-bridge")
    add_offline_parsers(parser.add_subparsers(dest="command"))
    return cmd_estimate(parser.parse_args(["estimate", *argv]))


def write_still_trial(path: Path, truth_yaw_deg: float, n: int = 1000) -> None:
    """A level, still sensor in ENU (z up, so the specific force reads +g on z; north is +y),
    with the optical truth turned ``truth_yaw_deg`` about the vertical."""
    rng = np.random.default_rng(3)
    half = math.radians(truth_yaw_deg) / 2.0
    np.savez(
        path,
        imu_gyr=rng.normal(0.0, 0.002, (n, 3)),
        imu_acc=np.tile([0.0, 0.0, 9.81], (n, 1)) + rng.normal(0.0, 0.02, (n, 3)),
        imu_mag=np.tile([0.0, 20.0, -40.0], (n, 1)) + rng.normal(0.0, 0.2, (n, 3)),
        opt_quat=np.tile([math.cos(half), 0.0, 0.0, math.sin(half)], (n, 1)),
        movement=np.arange(n) >= n // 2,
        sampling_rate=np.array(RATE_HZ),
    )


def rmse_line(output: str) -> tuple[float, float, float]:
    m = re.search(r"total ([\d.]+), heading ([\d.]+), inclination ([\d.]+)", output)
    assert m, output
    return float(m.group(1)), float(m.group(2)), float(m.group(3))


def test_truth_rmse_sees_a_heading_offset_and_no_tilt(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    aligned, turned = tmp_path / "aligned.npz", tmp_path / "turned.npz"
    write_still_trial(aligned, 0.0)
    write_still_trial(turned, 10.0)
    assert estimate_cli(str(aligned), "--truth") == 0
    total0, heading0, incl0 = rmse_line(capsys.readouterr().out)
    assert estimate_cli(str(turned), "--truth") == 0
    total, heading, incl = rmse_line(capsys.readouterr().out)
    assert total0 < 1.0 and heading0 < 1.0 and incl0 < 0.5
    assert heading == pytest.approx(10.0, abs=1.0) and total == pytest.approx(10.0, abs=1.0)
    assert incl < 0.5


def test_truth_rmse_is_the_benchmarks_for_the_same_run(tmp_path: Path) -> None:
    path = tmp_path / "turned.npz"
    write_still_trial(path, 25.0)
    data = read_broad_npz(path)
    assert data.truth_enu is not None
    ours = run_estimator(data.samples, rate_hz=data.rate_hz).rmse_against(
        data.truth_enu, data.movement
    )
    with np.load(path) as z:
        bench = OurEstimator("ekf", RATE_HZ, True).run(z["imu_gyr"], z["imu_acc"], z["imu_mag"])
        expected = broad_metric.rmse(bench.quat_enu, z["opt_quat"], z["movement"])
    assert ours == expected


def test_csv_out_is_the_replay_format_one_row_per_sample_and_repeatable(tmp_path: Path) -> None:
    sensors = tmp_path / "sensors.csv"
    rows = [SENSOR_CSV_HEADER]
    for i in range(400):
        mag = "22.0,1.0,41.0" if i % 2 == 0 else ",,"
        rows.append(f"{i * 0.005:.3f},0.0,0.0,0.0,0.0,0.0,-9.81,{mag}")
    sensors.write_text("\n".join(rows) + "\n")
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert estimate_cli(str(sensors), "--csv", str(a), "--estimator", "report2015") == 0
    assert estimate_cli(str(sensors), "--csv", str(b), "--estimator", "report2015") == 0
    assert a.read_bytes() == b.read_bytes()
    assert a.read_text().splitlines()[0] == HEADER
    estimates = read_estimate_csv(a)
    assert len(estimates) == 400
    assert estimates[-1].time_s == pytest.approx(1.995)
    roll, pitch, _ = estimates[-1].euler_deg
    assert abs(roll) < 1.0 and abs(pitch) < 1.0  # level in FRD


def test_truth_needs_a_reference_and_bad_files_are_reported(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sensors = tmp_path / "sensors.csv"
    sensors.write_text(SENSOR_CSV_HEADER + "\n0,0,0,0,0,0,-9.81,,,\n0.01,0,0,0,0,0,-9.81,,,\n")
    assert estimate_cli(str(sensors), "--truth") == 2
    assert "--truth needs a BROAD trial" in capsys.readouterr().err
    (tmp_path / "x.npz").write_bytes(b"junk")
    assert estimate_cli(str(tmp_path / "x.npz")) == 1
    assert "x.npz" in capsys.readouterr().err


@pytest.mark.skipif(not BROAD.is_dir(), reason=f"no BROAD data at {BROAD} (see bench/README.md)")
def test_a_broad_trial_scores_as_in_the_benchmark(capsys: pytest.CaptureFixture[str]) -> None:
    trial = BROAD / "01_undisturbed_slow_rotation_A.npz"
    if not trial.exists():
        pytest.skip(f"{trial.name} is not in {BROAD}")
    assert estimate_cli(str(trial), "--truth") == 0
    total, heading, incl = rmse_line(capsys.readouterr().out)
    with np.load(trial) as z:
        run = OurEstimator("ekf", float(z["sampling_rate"]), True).run(
            z["imu_gyr"], z["imu_acc"], z["imu_mag"]
        )
        expected = broad_metric.rmse(run.quat_enu, z["opt_quat"], z["movement"])
    assert (total, heading, incl) == (
        round(expected.total_deg, 2),
        round(expected.heading_deg, 2),
        round(expected.inclination_deg, 2),
    )
