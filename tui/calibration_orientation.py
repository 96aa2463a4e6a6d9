"""The board orientation (AHRS_ORIENTATION) in words: where each IMU axis points on the vehicle.

A rotation maps the IMU's axes to the vehicle body frame FRD (``bridge.rotations``: body =
R @ sensor, ArduPilot's rotation names), so IMU axis i points along column i of R. Calibrating
with the wrong orientation calibrates the wrong axes, so the walkthrough shows this first and
asks the person to check it against the board.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bridge.rotations import ROTATION_NAMES, rotation_matrix

PARAM = "AHRS_ORIENTATION"

ARROWS = {
    (1, 0): "↑",
    (1, 1): "↗",
    (0, 1): "→",
    (-1, 1): "↘",
    (-1, 0): "↓",
    (-1, -1): "↙",
    (0, -1): "←",
    (1, -1): "↖",
}
"""Seen from above with the front up: (forward, right) signs to an arrow."""


@dataclass(frozen=True)
class AxisDirection:
    """Where one IMU axis points: ``words`` ("forward", "up", "forward-right"...), the top
    view ``arrow`` (↑ → ...; ⊙ up towards the viewer, ⊗ down), ``body`` the unit vector."""

    imu_axis: str
    words: str
    arrow: str
    body: tuple[float, float, float]


@dataclass(frozen=True)
class Orientation:
    number: int
    name: str
    axes: tuple[AxisDirection, AxisDirection, AxisDirection]

    def summary(self) -> str:
        return ", ".join(f"IMU {a.imu_axis} {a.words}" for a in self.axes)


def _sign(v: float) -> int:
    return 0 if abs(v) < 0.38 else (1 if v > 0 else -1)  # within 22.5 deg of an arrow


def axis_direction(imu_axis: str, body: np.ndarray) -> AxisDirection:
    """Words and arrow for a body-frame FRD unit vector."""
    fwd, right, down = (float(v) for v in body)
    horizontal = math.hypot(fwd, right)
    vertical = "down" if down > 0 else "up"
    if horizontal < 0.38:
        return AxisDirection(imu_axis, vertical, "⊗" if down > 0 else "⊙", (fwd, right, down))
    f, r = _sign(fwd), _sign(right)
    parts = [w for w, s in (("forward", f), ("back", -f)) if s > 0]
    parts += [w for w, s in (("right", r), ("left", -r)) if s > 0]
    words = "-".join(parts)
    if abs(down) >= 0.38:
        words += f" and {vertical}"
    return AxisDirection(imu_axis, words, ARROWS.get((f, r), "?"), (fwd, right, down))


def describe(number: int) -> Orientation | None:
    """The orientation ``number`` (an AHRS_ORIENTATION value), None if unknown."""
    if number not in ROTATION_NAMES:
        return None
    r = rotation_matrix(number)
    axes = tuple(axis_direction(name, r[:, i]) for i, name in enumerate("xyz"))
    return Orientation(number, ROTATION_NAMES[number], (axes[0], axes[1], axes[2]))


def drawing(orientation: Orientation) -> list[str]:
    """The board seen from above, front up, with its x and y axes drawn (and z marked)."""
    x, y, z = orientation.axes
    width, height = 17, 7
    grid = [[" "] * width for _ in range(height)]
    for col in range(width):
        grid[0][col] = grid[height - 1][col] = "─"
    for row in range(height):
        grid[row][0] = grid[row][width - 1] = "│"
    grid[0][0], grid[0][-1], grid[-1][0], grid[-1][-1] = "┌", "┐", "└", "┘"
    centre_r, centre_c = height // 2, width // 2
    grid[centre_r][centre_c] = z.arrow if z.arrow in "⊙⊗" else "·"
    for axis in (x, y):
        fwd, right, _ = axis.body
        dr, dc = -_sign(fwd), _sign(right)
        if dr == dc == 0:
            continue
        r, c = centre_r + 2 * dr, centre_c + 4 * dc
        grid[r][c] = axis.arrow
        label_c = c + 1 if dc >= 0 else c - 1
        grid[r][label_c] = axis.imu_axis
    lines = ["front".center(width)] + ["".join(row) for row in grid] + ["rear".center(width)]
    return lines
