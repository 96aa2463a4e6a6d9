"""The position readout: ODOMETRY's position, velocity and attitude with their 1-sigma
uncertainties (the square roots of its covariance diagonals), and LOCAL_POSITION_NED's NED
velocity.

ODOMETRY carries the upper-right triangle of two 6x6 covariances, row-major: the pose's states
are (x, y, z, roll, pitch, yaw) in m^2 and rad^2, the twist's (vx, vy, vz, p, q, r) in the body
frame (FRD). A NaN element is unknown; a NaN first element marks the whole matrix unknown.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from tui.telemetry import LinkSnapshot
from tui.widgets.format import STYLE_DIM, Line, num
from tui.widgets.readouts import Readout, is_stale, message_subtitle

DIAGONAL = (0, 6, 11, 15, 18, 20)
"""Indexes of the 6x6 diagonal in the 21-element upper triangle."""


def sigmas(covariance: Sequence[float]) -> list[float | None]:
    """1-sigma of each of the six states; None where the variance is unknown (NaN, negative)."""
    values = list(covariance)
    if len(values) < 21 or not math.isfinite(values[0]):
        return [None] * 6
    out: list[float | None] = []
    for index in DIAGONAL:
        variance = values[index]
        out.append(math.sqrt(variance) if math.isfinite(variance) and variance >= 0 else None)
    return out


def _triple(label: str, values: Sequence[float], unit: str) -> Line:
    return [label, *(num(v, 9, 3) for v in values), f" {unit}"]


def _sigma_line(sigma: Sequence[float | None], unit: str) -> Line:
    if all(s is None for s in sigma):
        return ["  1-sigma     ", ("unknown (no covariance sent)", STYLE_DIM)]
    return ["  1-sigma     ", *(num(s, 9, 3) for s in sigma), f" {unit}"]


def position_lines(snapshot: LinkSnapshot) -> list[Line]:
    """ODOMETRY: NED position (m) and body velocity (m/s) with their 1-sigma, the attitude's
    1-sigma (deg); LOCAL_POSITION_NED: the NED velocity (m/s)."""
    odo = snapshot.latest.get("ODOMETRY")
    pos = snapshot.latest.get("LOCAL_POSITION_NED")
    lines: list[Line] = []
    if odo is None:
        lines.append([("waiting for ODOMETRY", STYLE_DIM)])
    else:
        pose = sigmas(odo.pose_covariance)
        twist = sigmas(odo.velocity_covariance)
        lines.append(_triple("position NED ", (odo.x, odo.y, odo.z), "m"))
        lines.append(_sigma_line(pose[:3], "m"))
        lines.append(_triple("velocity FRD ", (odo.vx, odo.vy, odo.vz), "m/s"))
        lines.append(_sigma_line(twist[:3], "m/s"))
        attitude = [None if s is None else math.degrees(s) for s in pose[3:]]
        if all(s is None for s in attitude):
            lines.append(["attitude     ", ("1-sigma unknown", STYLE_DIM)])
        else:
            lines.append(["attitude 1-sigma r p y ", *(num(s, 6, 2) for s in attitude), " deg"])
    if pos is None:
        lines.append([("waiting for LOCAL_POSITION_NED", STYLE_DIM)])
    else:
        lines.append(_triple("velocity NED ", (pos.vx, pos.vy, pos.vz), "m/s"))
    return lines


class PositionReadout(Readout):
    def __init__(self, *, id: str | None = None, classes: str | None = None):
        super().__init__("position & velocity, ODOMETRY", id=id, classes=classes)

    def show(self, snapshot: LinkSnapshot) -> None:
        subtitle = message_subtitle(snapshot, "ODOMETRY")
        self.show_lines(position_lines(snapshot), subtitle, is_stale(snapshot))
