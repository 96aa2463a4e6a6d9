"""The CSV of estimates a replay writes: one row per estimator update.

Columns (``HEADER``): ``time_s`` on the device clock as the bridge stamps samples (seconds, the
same instant MAVLink's ``time_boot_ms`` carries); the body->NED quaternion ``qw, qx, qy, qz``;
ZYX Euler angles ``roll_deg, pitch_deg, yaw_deg`` in degrees (ATTITUDE's angles); NED position
``x_m, y_m, z_m`` (m) and velocity ``vx_mps, vy_mps, vz_mps`` (m/s); ``flags`` the estimator's
state bits (``EstimatorFlags``) as an integer.

Every number has a fixed format, so two runs with the same input write byte-identical files and
a file can be compared with ``cmp`` or ``diff``.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from typing import TextIO

from bridge.records import Estimate

HEADER = "time_s,qw,qx,qy,qz,roll_deg,pitch_deg,yaw_deg,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,flags"
"""The first line of every estimate CSV."""
COLUMNS = tuple(HEADER.split(","))


_ROW_FORMAT = ",".join(["%.6f"] + ["%.9f"] * 4 + ["%.6f"] * 9) + ",%d"
"""Decimals: time 6 (1 us), quaternion 9, angles 6 (1e-6 deg), position and velocity 6 (1 um,
1 um/s): finer than any sensor resolves, so rounding never hides a difference."""
_NEGATIVE_ZERO = re.compile(r"-(0\.0+)(?=,|$)")
"""A value that rounds to zero from below: written without its sign, so signs of zero never
differ between two estimators (or two runs) that agree."""


def format_row(estimate: Estimate) -> str:
    """One CSV line (without its newline) for ``estimate``, in ``HEADER``'s columns."""
    roll, pitch, yaw = estimate.euler_rad.tolist()[:3]
    row = _ROW_FORMAT % (
        estimate.time_s,
        *estimate.quaternion.tolist()[:4],
        math.degrees(roll),
        math.degrees(pitch),
        math.degrees(yaw),
        *estimate.position_m.tolist()[:3],
        *estimate.velocity_mps.tolist()[:3],
        int(estimate.flags),
    )
    if "-0." in row:
        row = _NEGATIVE_ZERO.sub(r"\1", row)
    return row


class EstimateCsvWriter:
    """Writes ``HEADER`` then one row per ``write(estimate)`` to an open text file.

    The caller owns ``fh``; open it with ``newline=""`` so rows end in ``\\n`` on every system.
    """

    def __init__(self, fh: TextIO) -> None:
        self._fh = fh
        self.rows = 0
        fh.write(HEADER + "\n")

    def write(self, estimate: Estimate) -> None:
        self._fh.write(format_row(estimate) + "\n")
        self.rows += 1


@dataclass(frozen=True, slots=True)
class EstimateRow:
    """One row read back, in the units of the columns (degrees for the angles)."""

    time_s: float
    quaternion: tuple[float, float, float, float]
    euler_deg: tuple[float, float, float]
    position_m: tuple[float, float, float]
    velocity_mps: tuple[float, float, float]
    flags: int


class EstimateCsvError(ValueError):
    """A file that is not an estimate CSV (wrong header, a bad row); names file and line."""


def read_estimate_csv(path: str | os.PathLike[str]) -> list[EstimateRow]:
    """All rows of an estimate CSV; ``EstimateCsvError`` naming the line of a bad one."""
    name = os.fspath(path)
    rows: list[EstimateRow] = []
    with open(name, encoding="utf-8", newline="") as fh:
        header = fh.readline().rstrip("\r\n")
        if header != HEADER:
            raise EstimateCsvError(
                f"{name} is not an estimate CSV: expected the header {HEADER!r}, found {header!r}"
            )
        for number, line in enumerate(fh, start=2):
            fields = line.rstrip("\r\n").split(",")
            if len(fields) != len(COLUMNS):
                raise EstimateCsvError(
                    f"{name} line {number}: {len(fields)} fields, expected {len(COLUMNS)}"
                )
            try:
                f = [float(x) for x in fields[:-1]]
                flags = int(fields[-1])
            except ValueError as exc:
                raise EstimateCsvError(f"{name} line {number}: {exc}") from None
            rows.append(
                EstimateRow(
                    time_s=f[0],
                    quaternion=(f[1], f[2], f[3], f[4]),
                    euler_deg=(f[5], f[6], f[7]),
                    position_m=(f[8], f[9], f[10]),
                    velocity_mps=(f[11], f[12], f[13]),
                    flags=flags,
                )
            )
    return rows
