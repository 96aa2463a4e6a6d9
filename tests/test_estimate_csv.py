"""The CSV of estimates: its header, fixed formatting, and reading it back."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pytest

from bridge.estimate_csv import (
    HEADER,
    EstimateCsvError,
    EstimateCsvWriter,
    format_row,
    read_estimate_csv,
)
from bridge.quaternion import from_euler
from bridge.records import Estimate, EstimatorFlags


def estimate(time_s: float, roll: float, pitch: float, yaw: float, flags: int = 3) -> Estimate:
    return Estimate(
        time_s=time_s,
        quaternion=np.array(from_euler(roll, pitch, yaw)),
        euler_rad=np.array([roll, pitch, yaw]),
        rates_rads=np.zeros(3),
        velocity_mps=np.array([0.5, -0.25, 1e-9]),
        position_m=np.array([1.0, 2.0, -3.0]),
        flags=EstimatorFlags(flags),
    )


def test_header_is_exactly_the_documented_one() -> None:
    fh = io.StringIO()
    EstimateCsvWriter(fh)
    assert fh.getvalue() == (
        "time_s,qw,qx,qy,qz,roll_deg,pitch_deg,yaw_deg,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,flags\n"
    )


def test_row_has_fixed_formatting_and_degrees() -> None:
    row = format_row(estimate(1.25, math.radians(10.0), math.radians(-5.0), math.radians(90.0)))
    fields = row.split(",")
    assert len(fields) == len(HEADER.split(","))
    assert fields[0] == "1.250000"
    assert fields[5:8] == ["10.000000", "-5.000000", "90.000000"]
    assert fields[8:11] == ["1.000000", "2.000000", "-3.000000"]
    # A value that rounds to zero is written without a sign, so signs of zero never differ.
    assert fields[11:14] == ["0.500000", "-0.250000", "0.000000"]
    assert fields[-1] == "3"
    assert all(len(f.split(".")[1]) == 9 for f in fields[1:5])


def test_negative_zero_is_written_as_zero() -> None:
    e = estimate(0.0, -0.0, -1e-12, 0.0)
    assert format_row(e).split(",")[5:8] == ["0.000000", "0.000000", "0.000000"]


def test_rows_read_back(tmp_path: Path) -> None:
    path = tmp_path / "e.csv"
    with path.open("w", encoding="utf-8", newline="") as fh:
        writer = EstimateCsvWriter(fh)
        for i in range(3):
            writer.write(estimate(0.005 * i, 0.1 * i, 0.0, -0.2, flags=i))
    assert writer.rows == 3
    rows = read_estimate_csv(path)
    assert [r.time_s for r in rows] == [0.0, 0.005, 0.01]
    assert rows[2].euler_deg == pytest.approx((math.degrees(0.2), 0.0, math.degrees(-0.2)))
    assert rows[1].position_m == (1.0, 2.0, -3.0)
    assert [r.flags for r in rows] == [0, 1, 2]
    assert rows[0].quaternion[0] == pytest.approx(math.cos(0.1))


def test_a_file_that_is_not_an_estimate_csv_is_named(tmp_path: Path) -> None:
    path = tmp_path / "other.csv"
    path.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(EstimateCsvError, match=r"other\.csv is not an estimate CSV"):
        read_estimate_csv(path)
    path.write_text(HEADER + "\n1,2,3\n")
    with pytest.raises(EstimateCsvError, match="line 2: 3 fields"):
        read_estimate_csv(path)
