"""`imu-bridge replay --compare A.csv B.csv [--plot FILE.png]`: how two estimates differ.

Estimate CSVs are written with the bridge's own writer (``format_row``) from trajectories whose
differences are known exactly: a copy, a fixed yaw and position offset, the same motion sampled
at other times, a heading across +-180 deg. A slow row-by-row implementation written from the
definitions checks the vectorised one on seeded random motion.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
from bisect import bisect_right
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest

from bridge import quaternion as quat
from bridge.cli_replay import add_replay_parser, cmd_replay
from bridge.estimate_compare import (
    Comparison,
    EstimateCompareError,
    Series,
    compare_rows,
    compare_series,
)
from bridge.estimate_csv import HEADER, EstimateRow, format_row, read_estimate_csv
from bridge.records import Estimate

REPO = Path(__file__).resolve().parents[1]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
State = tuple[quat.Quat, tuple[float, float, float], tuple[float, float, float]]
"""Attitude, NED position (m), NED velocity (m/s) at one time."""


def write_csv(path: Path, times: Sequence[float], state: Callable[[float], State]) -> Path:
    """An estimate CSV with one row per time, as the replay writes it."""
    lines = [HEADER]
    for t in times:
        q, pos, vel = state(t)
        q = quat.canonical(quat.normalize(q))
        lines.append(
            format_row(
                Estimate(
                    time_s=t,
                    quaternion=np.array(q),
                    euler_rad=np.array(quat.to_euler(q)),
                    rates_rads=np.zeros(3),
                    velocity_mps=np.array(vel),
                    position_m=np.array(pos),
                )
            )
        )
    path.write_text("\n".join(lines) + "\n", encoding="utf-8", newline="")
    return path


def times(start_s: float, end_s: float, rate_hz: float) -> list[float]:
    count = round((end_s - start_s) * rate_hz)
    return [start_s + k / rate_hz for k in range(count + 1)]


def handheld(t: float) -> State:
    """Smooth motion in all three angles and a curved path."""
    roll = math.radians(20.0 * math.sin(0.7 * t))
    pitch = math.radians(10.0 * math.sin(0.45 * t + 1.0))
    yaw = math.radians(40.0 * t)  # wraps several times over a run
    pos = (math.sin(0.2 * t) * 3.0, 0.5 * t, -0.01 * t * t)
    vel = (0.6 * math.cos(0.2 * t), 0.5, -0.02 * t)
    return quat.from_euler(roll, pitch, yaw), pos, vel


def yaw_ramp(start_deg: float, rate_dps: float) -> Callable[[float], State]:
    """Constant roll and pitch, heading turning at a constant rate, a straight constant-speed
    path: between any two of its samples slerp and linear interpolation are exact."""

    def state(t: float) -> State:
        q = quat.from_euler(
            math.radians(5.0), math.radians(-3.0), math.radians(start_deg + rate_dps * t)
        )
        return q, (1.5 * t, -0.25 * t, 0.0), (1.5, -0.25, 0.0)

    return state


def offset(
    state: Callable[[float], State], yaw_deg: float, position_m: tuple[float, float, float]
) -> Callable[[float], State]:
    """``state`` turned by ``yaw_deg`` about down (a heading offset) and moved by ``position_m``."""
    turn = quat.from_axis_angle((0.0, 0.0, 1.0), math.radians(yaw_deg))

    def shifted(t: float) -> State:
        q, pos, vel = state(t)
        moved = (pos[0] + position_m[0], pos[1] + position_m[1], pos[2] + position_m[2])
        return quat.multiply(turn, q), moved, vel

    return shifted


def compare_files(a: Path, b: Path) -> Comparison:
    return compare_rows(read_estimate_csv(a), read_estimate_csv(b))


def test_identical_files_differ_by_zero(tmp_path: Path) -> None:
    a = write_csv(tmp_path / "a.csv", times(0.0, 20.0, 200.0), handheld)
    result = compare_files(a, a)
    assert result.rows_compared == result.rows_a == result.rows_b == 4001
    assert result.duration_s == pytest.approx(20.0)
    for stats in (result.attitude_deg, result.roll_deg, result.pitch_deg, result.heading_deg):
        assert abs(stats.mean) < 1e-9 and stats.rms < 1e-9 and stats.max_abs < 1e-9
    assert result.position_rms_m == result.position_max_m == result.position_final_m == 0.0
    assert result.velocity_rms_mps == 0.0


def test_a_fixed_yaw_and_position_offset_gives_exactly_those_numbers(tmp_path: Path) -> None:
    grid = times(0.0, 20.0, 200.0)
    a = write_csv(tmp_path / "a.csv", grid, handheld)
    b = write_csv(tmp_path / "b.csv", grid, offset(handheld, 2.0, (0.3, -0.4, 0.0)))
    result = compare_files(a, b)
    assert result.rows_compared == 4001
    for value in (result.attitude_deg.mean, result.attitude_deg.rms, result.attitude_deg.max_abs):
        assert value == pytest.approx(2.0, abs=1e-6)
    assert result.heading_deg.mean == pytest.approx(2.0, abs=1e-5)  # across many wraps
    assert result.heading_deg.max_abs == pytest.approx(2.0, abs=1e-5)
    assert result.roll_deg.max_abs < 1e-5 and result.pitch_deg.max_abs < 1e-5
    for value in (result.position_rms_m, result.position_max_m, result.position_final_m):
        assert value == pytest.approx(0.5, abs=1e-5)
    assert result.velocity_rms_mps < 1e-5
    # and the other way round the signs turn
    back = compare_files(b, a)
    assert back.heading_deg.mean == pytest.approx(-2.0, abs=1e-5)
    assert back.attitude_deg.mean == pytest.approx(2.0, abs=1e-6)


def test_time_misalignment_and_partial_overlap(tmp_path: Path) -> None:
    motion = yaw_ramp(-60.0, 25.0)
    a = write_csv(tmp_path / "a.csv", times(0.0, 10.0, 200.0), motion)
    b_times = [4.0013 + k * 0.02 for k in range(551)]  # 50 Hz, off A's grid, 4.0 .. 15.0 s
    b = write_csv(tmp_path / "b.csv", b_times, motion)
    result = compare_files(a, b)
    expected = [t for t in times(0.0, 10.0, 200.0) if b_times[0] <= t <= b_times[-1]]
    assert result.rows_compared == len(expected) == 1200
    assert result.start_s == pytest.approx(expected[0]) and result.end_s == pytest.approx(10.0)
    assert result.attitude_deg.max_abs < 1e-5  # the same motion, only sampled elsewhere
    assert result.heading_deg.max_abs < 1e-5 and result.roll_deg.max_abs < 1e-5
    assert result.position_max_m < 1e-5 and result.velocity_rms_mps < 1e-5
    # B ahead by 2 deg of heading: still exactly 2 between its samples
    shifted = write_csv(tmp_path / "c.csv", b_times, offset(motion, 2.0, (0.0, 0.0, 0.0)))
    turned = compare_files(a, shifted)
    assert turned.attitude_deg.rms == pytest.approx(2.0, abs=1e-5)
    assert turned.heading_deg.mean == pytest.approx(2.0, abs=1e-5)


def test_no_overlap_and_gaps(tmp_path: Path) -> None:
    motion = yaw_ramp(0.0, 10.0)
    a = write_csv(tmp_path / "a.csv", times(0.0, 5.0, 100.0), motion)
    later = write_csv(tmp_path / "b.csv", times(6.0, 9.0, 100.0), motion)
    with pytest.raises(EstimateCompareError, match="no time in common"):
        compare_files(a, later)
    # B drops out for 2 s: A's rows inside the gap are not compared
    gappy = write_csv(tmp_path / "gap.csv", times(0.0, 1.0, 100.0) + times(3.0, 5.0, 100.0), motion)
    result = compare_files(a, gappy)
    assert result.rows_compared == 101 + 201
    assert result.attitude_deg.max_abs < 1e-5


def test_heading_difference_wraps_across_180(tmp_path: Path) -> None:
    motion = yaw_ramp(170.0, 4.0)  # 170 .. 210 deg: A's yaw crosses from +180 to -180
    a = write_csv(tmp_path / "a.csv", times(0.0, 10.0, 100.0), motion)
    rows = read_estimate_csv(a)
    assert max(r.euler_deg[2] for r in rows) > 179.0 and min(r.euler_deg[2] for r in rows) < -170
    b = write_csv(tmp_path / "b.csv", times(0.003, 10.0, 40.0), offset(motion, -3.0, (0, 0, 0)))
    result = compare_files(a, b)
    assert result.heading_deg.mean == pytest.approx(-3.0, abs=1e-5)
    assert result.heading_deg.max_abs == pytest.approx(3.0, abs=1e-5)
    assert result.attitude_deg.max_abs == pytest.approx(3.0, abs=1e-5)


def reference_compare(a: list[EstimateRow], b: list[EstimateRow]) -> dict[str, float]:
    """The comparison from its definitions, one row at a time with the bridge's quaternion
    helpers: slow and obvious."""
    tb = [r.time_s for r in b]
    angle, roll, pitch, heading, pos, vel, at = [], [], [], [], [], [], []
    for row in a:
        t = row.time_s
        if not tb[0] <= t <= tb[-1]:
            continue
        j = min(bisect_right(tb, t) - 1, len(b) - 2)
        lo, hi = b[j], b[j + 1]
        f = (t - lo.time_s) / (hi.time_s - lo.time_s)
        # slerp: q(f) = lo * exp(f * log(conj(lo) * hi)), the shorter way round
        rel = quat.canonical(quat.multiply(quat.conjugate(lo.quaternion), hi.quaternion))
        rv = quat.log(rel)
        qb = quat.multiply(lo.quaternion, quat.exp((f * rv[0], f * rv[1], f * rv[2])))
        eb = []
        for k in range(3):
            step = lo.euler_deg[k] + f * wrap180(hi.euler_deg[k] - lo.euler_deg[k])
            eb.append(step)
        angle.append(math.degrees(quat.angle_between(row.quaternion, qb)))
        roll.append(wrap180(eb[0] - row.euler_deg[0]))
        pitch.append(eb[1] - row.euler_deg[1])
        heading.append(wrap180(eb[2] - row.euler_deg[2]))
        pos.append(
            math.dist(
                [p + f * (q - p) for p, q in zip(lo.position_m, hi.position_m, strict=True)],
                row.position_m,
            )
        )
        vel.append(
            math.dist(
                [p + f * (q - p) for p, q in zip(lo.velocity_mps, hi.velocity_mps, strict=True)],
                row.velocity_mps,
            )
        )
        at.append(t)

    def rms(values: list[float]) -> float:
        return math.sqrt(sum(v * v for v in values) / len(values))

    worst = max(range(len(angle)), key=lambda i: angle[i])
    return {
        "rows": float(len(angle)),
        "angle_mean": sum(angle) / len(angle),
        "angle_rms": rms(angle),
        "angle_max": angle[worst],
        "angle_at": at[worst],
        "roll_rms": rms(roll),
        "pitch_mean": sum(pitch) / len(pitch),
        "heading_mean": sum(heading) / len(heading),
        "heading_max": max(abs(h) for h in heading),
        "pos_rms": rms(pos),
        "pos_max": max(pos),
        "pos_final": pos[-1],
        "vel_rms": rms(vel),
    }


def wrap180(angle_deg: float) -> float:
    return math.degrees(quat.wrap_angle(math.radians(angle_deg)))


def test_matches_a_slow_reference_on_random_motion(tmp_path: Path) -> None:
    rng = np.random.default_rng(11)

    def random_motion(seed_offset: float) -> Callable[[float], State]:
        amp = rng.uniform(5.0, 40.0, size=3)
        freq = rng.uniform(0.1, 1.5, size=3)
        phase = rng.uniform(0.0, 2 * math.pi, size=3)

        def state(t: float) -> State:
            r, p, y = (math.radians(float(v)) for v in amp * np.sin(freq * t + phase))
            y += math.radians(30.0 * t + seed_offset)
            pos = (math.sin(0.3 * t) * float(amp[0]) / 10, 0.2 * t * t, float(freq[1]) * t)
            return quat.from_euler(r, p, y), pos, (0.3 * t, -0.1 * t, 0.5)

        return state

    b_times = sorted(float(t) for t in rng.uniform(1.0, 14.0, size=1500))
    a = write_csv(tmp_path / "a.csv", times(0.0, 12.0, 200.0), random_motion(0.0))
    b = write_csv(tmp_path / "b.csv", b_times, random_motion(15.0))
    rows_a, rows_b = read_estimate_csv(a), read_estimate_csv(b)
    fast = compare_series(Series.from_rows(rows_a), Series.from_rows(rows_b), max_gap_s=1.0)
    slow = reference_compare(rows_a, rows_b)
    assert fast.rows_compared == slow["rows"]
    assert fast.attitude_deg.mean > 5.0  # the two motions really differ
    got = {
        "rows": float(fast.rows_compared),
        "angle_mean": fast.attitude_deg.mean,
        "angle_rms": fast.attitude_deg.rms,
        "angle_max": fast.attitude_deg.max_abs,
        "angle_at": fast.attitude_deg.max_at_s,
        "roll_rms": fast.roll_deg.rms,
        "pitch_mean": fast.pitch_deg.mean,
        "heading_mean": fast.heading_deg.mean,
        "heading_max": fast.heading_deg.max_abs,
        "pos_rms": fast.position_rms_m,
        "pos_max": fast.position_max_m,
        "pos_final": fast.position_final_m,
        "vel_rms": fast.velocity_rms_mps,
    }
    assert got == pytest.approx(slow, rel=1e-9, abs=1e-9)


def test_unordered_rows_are_refused(tmp_path: Path) -> None:
    a = write_csv(tmp_path / "a.csv", [0.0, 0.01, 0.005, 0.02], yaw_ramp(0.0, 1.0))
    with pytest.raises(EstimateCompareError, match="time goes back at row 3"):
        compare_files(a, a)


def replay_cli(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="imu-bridge")
    add_replay_parser(parser.add_subparsers(dest="command"))
    return cmd_replay(parser.parse_args(["replay", *argv]))


@pytest.fixture
def two_csvs(tmp_path: Path) -> tuple[Path, Path]:
    grid = times(0.0, 8.0, 200.0)
    a = write_csv(tmp_path / "ekf.csv", grid, handheld)
    b = write_csv(tmp_path / "other.csv", grid, offset(handheld, 2.0, (0.3, -0.4, 0.0)))
    return a, b


def test_cli_prints_the_summary(two_csvs: tuple[Path, Path]) -> None:
    a, b = two_csvs
    done = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "replay", "--compare", str(a), str(b)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == f"A: {a}"
    assert lines[1].startswith(f"B: {b}")
    assert "1601 rows compared" in lines[2]
    attitude = next(line for line in lines if line.split()[0] == "attitude").split()
    assert attitude[1:4] == ["2.000", "2.000", "2.000"]
    position = next(line for line in lines if line.split()[0] == "position").split()
    assert position[1:3] == ["0.500", "0.500"]
    assert "(final 0.500 m)" in lines[-2]


def test_cli_usage_and_file_errors(
    two_csvs: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a, b = two_csvs
    capture = tmp_path / "run.cap"
    capture.write_bytes(b"")  # the flags are checked before the capture is read
    cap, csv_out = str(capture), str(tmp_path / "x.csv")
    assert replay_cli() == 2
    assert "needs a CAPTURE to replay, or --compare" in capsys.readouterr().err
    assert replay_cli(cap, "--compare", str(a), str(b)) == 2
    assert "not both" in capsys.readouterr().err
    assert replay_cli("--compare", str(a), str(b), "--csv", csv_out) == 2
    assert "--csv replay a capture" in capsys.readouterr().err
    assert replay_cli(cap, "--csv", csv_out, "--plot", str(tmp_path / "x.png")) == 2
    assert "--plot draws a comparison" in capsys.readouterr().err
    with pytest.raises(SystemExit) as missing:  # a missing file is a bad flag value
        replay_cli("--compare", str(a), str(tmp_path / "missing.csv"))
    assert missing.value.code == 2
    assert "missing.csv (not found)" in capsys.readouterr().err
    junk = tmp_path / "junk.csv"
    junk.write_text("time,x\n1,2\n")
    assert replay_cli("--compare", str(a), str(junk)) == 1
    assert "is not an estimate CSV" in capsys.readouterr().err
    later = write_csv(tmp_path / "later.csv", times(100.0, 101.0, 10.0), handheld)
    assert replay_cli("--compare", str(a), str(later)) == 1
    assert "no time in common" in capsys.readouterr().err


def test_plot_writes_a_png(two_csvs: tuple[Path, Path], tmp_path: Path) -> None:
    pytest.importorskip("matplotlib", reason="--plot needs matplotlib (imu-bridge[plot])")
    a, b = two_csvs
    png = tmp_path / "compare.png"
    assert replay_cli("--compare", str(a), str(b), "--plot", str(png), "-q") == 0
    data = png.read_bytes()
    assert data.startswith(PNG_SIGNATURE)
    assert 20_000 < len(data) < 5_000_000  # 1300 x 900 px of six panels with lines


def test_plot_without_matplotlib_names_the_extra(
    two_csvs: tuple[Path, Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    for name in ("matplotlib", "matplotlib.figure", "matplotlib.backends.backend_agg"):
        monkeypatch.setitem(sys.modules, name, None)  # import raises ImportError
    a, b = two_csvs
    png = tmp_path / "compare.png"
    assert replay_cli("--compare", str(a), str(b), "--plot", str(png)) == 1
    captured = capsys.readouterr()
    assert "attitude" in captured.out  # the summary still prints
    assert "pip install 'imu-bridge[plot]'" in captured.err
    assert not png.exists()
