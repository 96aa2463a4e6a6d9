"""How two estimate CSVs differ over a run: the numbers behind ``imu-bridge replay --compare``.

Estimate B is aligned onto A's times: for each row of A whose time lies inside B's time span,
B is interpolated between the two rows around it (the quaternion by slerp, the Euler angles
linearly along the shorter way round, position and velocity linearly). Rows of A outside B's
span, or inside a gap of B longer than ``max_gap_s``, are not compared. A row of B at exactly
A's time is used as it is, so two identical files differ by zero.

Every difference is B - A: the attitude difference is the geodesic angle of the rotation from
A's attitude to B's (deg, always >= 0); roll, pitch and heading differences are B's angle minus
A's in degrees, the heading one wrapped into (-180, 180]; the position and velocity differences
are the norms of B - A (m, m/s). Pure: numbers in, numbers out, no files written.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bridge.estimate_csv import EstimateRow

DEFAULT_MAX_GAP_S = 0.5
"""Longest gap between two rows of B that is interpolated across (s); A's rows inside a longer
gap (a dropout in B's run) are left out rather than compared against an invented estimate."""
_SLERP_LINEAR_BELOW = 1e-6
"""Dot-product angle (rad) below which slerp is replaced by a normalised linear blend."""


class EstimateCompareError(ValueError):
    """Two estimates that cannot be compared: empty, unordered or without a time in common."""


@dataclass(frozen=True, slots=True)
class Series:
    """One estimate's rows as arrays: ``time_s`` (n,), ``quaternion`` (n, 4) w-first,
    ``euler_deg`` (n, 3) roll/pitch/yaw, ``position_m`` and ``velocity_mps`` (n, 3), NED."""

    time_s: np.ndarray
    quaternion: np.ndarray
    euler_deg: np.ndarray
    position_m: np.ndarray
    velocity_mps: np.ndarray

    @classmethod
    def from_rows(cls, rows: Sequence[EstimateRow], name: str = "estimate") -> Series:
        """The rows as arrays; ``EstimateCompareError`` if there are none or time goes back."""
        if not rows:
            raise EstimateCompareError(f"{name} has no rows")
        series = cls(
            time_s=np.array([r.time_s for r in rows], dtype=float),
            quaternion=np.array([r.quaternion for r in rows], dtype=float),
            euler_deg=np.array([r.euler_deg for r in rows], dtype=float),
            position_m=np.array([r.position_m for r in rows], dtype=float),
            velocity_mps=np.array([r.velocity_mps for r in rows], dtype=float),
        )
        back = np.flatnonzero(np.diff(series.time_s) < 0.0)
        if back.size:
            i = int(back[0]) + 1
            raise EstimateCompareError(
                f"{name}: time goes back at row {i + 1} "
                f"({series.time_s[i - 1]:.6f} s then {series.time_s[i]:.6f} s)"
            )
        return series

    def __len__(self) -> int:
        return int(self.time_s.shape[0])


@dataclass(frozen=True, slots=True)
class Aligned:
    """A's compared rows and B interpolated onto their times (``a`` and ``b`` have the same
    ``time_s``), with the per-row differences B - A the statistics are made of."""

    a: Series
    b: Series
    attitude_deg: np.ndarray
    """Geodesic angle from A's attitude to B's, deg, (n,)."""
    euler_deg: np.ndarray
    """Roll, pitch, heading of B minus A, deg, (n, 3); roll and heading wrapped to +-180."""
    position_m: np.ndarray
    """B - A position, NED m, (n, 3)."""
    velocity_mps: np.ndarray
    """B - A velocity, NED m/s, (n, 3)."""


@dataclass(frozen=True, slots=True)
class AngleStats:
    """Statistics of one difference over the compared rows: ``mean`` (signed: a bias), ``rms``,
    ``max_abs`` and ``max_at_s`` the time of the largest magnitude."""

    mean: float
    rms: float
    max_abs: float
    max_at_s: float


@dataclass(frozen=True, slots=True)
class Comparison:
    """Summary of how estimate B differs from A over the rows they share (B - A throughout)."""

    rows_a: int
    rows_b: int
    rows_compared: int
    start_s: float
    end_s: float
    attitude_deg: AngleStats
    """Geodesic attitude difference (its mean is the mean angle, >= 0)."""
    roll_deg: AngleStats
    pitch_deg: AngleStats
    heading_deg: AngleStats
    position_rms_m: float
    position_max_m: float
    position_max_at_s: float
    position_final_m: float
    velocity_rms_mps: float
    aligned: Aligned

    @property
    def duration_s(self) -> float:
        """Time span of the compared rows, s."""
        return self.end_s - self.start_s

    def summary(self, name_a: str = "A", name_b: str = "B") -> str:
        """The comparison as the lines ``imu-bridge replay --compare`` prints."""
        lines = [
            f"A: {name_a}",
            f"B: {name_b}   (differences are B - A)",
            f"  overlap    {self.start_s:.3f} s .. {self.end_s:.3f} s ({self.duration_s:.3f} s), "
            f"{self.rows_compared} rows compared (A has {self.rows_a}, B has {self.rows_b})",
            f"  {'':10} {'mean':>9} {'rms':>9} {'max':>9}  at",
        ]
        for label, stats in (
            ("attitude", self.attitude_deg),
            ("roll", self.roll_deg),
            ("pitch", self.pitch_deg),
            ("heading", self.heading_deg),
        ):
            lines.append(
                f"  {label:10} {stats.mean:9.3f} {stats.rms:9.3f} {stats.max_abs:9.3f}  "
                f"{stats.max_at_s:.3f} s   deg"
            )
        lines.append(
            f"  position   {'':>9} {self.position_rms_m:9.3f} {self.position_max_m:9.3f}  "
            f"{self.position_max_at_s:.3f} s   m (final {self.position_final_m:.3f} m)"
        )
        lines.append(f"  velocity   {'':>9} {self.velocity_rms_mps:9.3f} {'':>9}  {'':9}     m/s")
        return "\n".join(lines)


def wrap_deg(angle_deg: np.ndarray) -> np.ndarray:
    """Angles in degrees wrapped into (-180, 180]."""
    wrapped = np.mod(angle_deg + 180.0, 360.0) - 180.0
    return np.where(wrapped == -180.0, 180.0, wrapped)


def _multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton product of (n, 4) arrays, w first."""
    pw, px, py, pz = p.T
    qw, qx, qy, qz = q.T
    return np.stack(
        (
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ),
        axis=1,
    )


def geodesic_deg(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Smallest rotation angle (deg, in [0, 180]) from each attitude of ``p`` to ``q``'s:
    ``2 atan2(|vec|, |w|)`` of ``conj(p) q``, accurate for tiny angles too."""
    conj = p * np.array([1.0, -1.0, -1.0, -1.0])
    r = _multiply(conj, q)
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(r[:, 1:], axis=1), np.abs(r[:, 0])))


def slerp(q0: np.ndarray, q1: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Row-wise spherical interpolation from ``q0`` (f = 0) to ``q1`` (f = 1), the shorter way
    round; (n, 4) quaternions, (n,) fractions. ``f == 0`` gives ``q0`` exactly."""
    dot = np.sum(q0 * q1, axis=1)
    q1 = np.where((dot < 0.0)[:, None], -q1, q1)
    dot = np.clip(np.abs(dot), -1.0, 1.0)
    theta = np.arccos(dot)
    small = theta < _SLERP_LINEAR_BELOW
    sin_theta = np.where(small, 1.0, np.sin(theta))
    w0 = np.where(small, 1.0 - f, np.sin((1.0 - f) * theta) / sin_theta)
    w1 = np.where(small, f, np.sin(f * theta) / sin_theta)
    out = w0[:, None] * q0 + w1[:, None] * q1
    out /= np.linalg.norm(out, axis=1)[:, None]
    return np.where((f == 0.0)[:, None], q0, out)


def align(a: Series, b: Series, max_gap_s: float = DEFAULT_MAX_GAP_S) -> Aligned:
    """B interpolated onto A's times inside B's span (see the module docstring);
    ``EstimateCompareError`` if no row of A falls there."""
    tb = b.time_s
    ta = a.time_s
    inside = (ta >= tb[0]) & (ta <= tb[-1])
    if len(b) == 1:
        i0 = np.zeros(len(a), dtype=int)
        i1 = i0
        f = np.zeros(len(a))
    else:
        i0 = np.clip(np.searchsorted(tb, ta, side="right") - 1, 0, len(b) - 2)
        i1 = i0 + 1
        span = tb[i1] - tb[i0]
        f = np.where(span > 0.0, (ta - tb[i0]) / np.where(span > 0.0, span, 1.0), 0.0)
        exact = ta == tb[i1]  # the last row of B, or a row at exactly A's time
        i0 = np.where(exact, i1, i0)
        f = np.where(exact, 0.0, f)
        inside &= (span <= max_gap_s) | (f == 0.0)
    keep = np.flatnonzero(inside)
    if keep.size == 0:
        raise EstimateCompareError(
            f"no time in common: A spans {ta[0]:.3f} .. {ta[-1]:.3f} s, "
            f"B spans {tb[0]:.3f} .. {tb[-1]:.3f} s"
        )
    i0, i1, f = i0[keep], i1[keep], f[keep]
    fc = f[:, None]
    e0, e1 = b.euler_deg[i0], b.euler_deg[i1]
    step = e1 - e0
    step[:, 0] = wrap_deg(step[:, 0])  # roll and yaw are circular; pitch is not
    step[:, 2] = wrap_deg(step[:, 2])
    euler = e0 + fc * step
    euler[:, 0] = wrap_deg(euler[:, 0])
    euler[:, 2] = wrap_deg(euler[:, 2])
    b_on_a = Series(
        time_s=ta[keep],
        quaternion=slerp(b.quaternion[i0], b.quaternion[i1], f),
        euler_deg=np.where(fc == 0.0, e0, euler),
        position_m=b.position_m[i0] + fc * (b.position_m[i1] - b.position_m[i0]),
        velocity_mps=b.velocity_mps[i0] + fc * (b.velocity_mps[i1] - b.velocity_mps[i0]),
    )
    a_kept = Series(
        time_s=ta[keep],
        quaternion=a.quaternion[keep],
        euler_deg=a.euler_deg[keep],
        position_m=a.position_m[keep],
        velocity_mps=a.velocity_mps[keep],
    )
    d_euler = b_on_a.euler_deg - a_kept.euler_deg
    d_euler[:, 0] = wrap_deg(d_euler[:, 0])
    d_euler[:, 2] = wrap_deg(d_euler[:, 2])
    return Aligned(
        a=a_kept,
        b=b_on_a,
        attitude_deg=geodesic_deg(a_kept.quaternion, b_on_a.quaternion),
        euler_deg=d_euler,
        position_m=b_on_a.position_m - a_kept.position_m,
        velocity_mps=b_on_a.velocity_mps - a_kept.velocity_mps,
    )


def _stats(values: np.ndarray, time_s: np.ndarray) -> AngleStats:
    i = int(np.argmax(np.abs(values)))
    return AngleStats(
        mean=float(np.mean(values)),
        rms=float(math.sqrt(float(np.mean(values * values)))),
        max_abs=float(abs(values[i])),
        max_at_s=float(time_s[i]),
    )


def compare_series(a: Series, b: Series, max_gap_s: float = DEFAULT_MAX_GAP_S) -> Comparison:
    """How B differs from A over the rows they share (B - A; see the module docstring)."""
    aligned = align(a, b, max_gap_s)
    t = aligned.a.time_s
    position = np.linalg.norm(aligned.position_m, axis=1)
    velocity = np.linalg.norm(aligned.velocity_mps, axis=1)
    pos_max = int(np.argmax(position))
    return Comparison(
        rows_a=len(a),
        rows_b=len(b),
        rows_compared=len(aligned.a),
        start_s=float(t[0]),
        end_s=float(t[-1]),
        attitude_deg=_stats(aligned.attitude_deg, t),
        roll_deg=_stats(aligned.euler_deg[:, 0], t),
        pitch_deg=_stats(aligned.euler_deg[:, 1], t),
        heading_deg=_stats(aligned.euler_deg[:, 2], t),
        position_rms_m=float(math.sqrt(float(np.mean(position * position)))),
        position_max_m=float(position[pos_max]),
        position_max_at_s=float(t[pos_max]),
        position_final_m=float(position[-1]),
        velocity_rms_mps=float(math.sqrt(float(np.mean(velocity * velocity)))),
        aligned=aligned,
    )


def compare_rows(
    a: Sequence[EstimateRow], b: Sequence[EstimateRow], max_gap_s: float = DEFAULT_MAX_GAP_S
) -> Comparison:
    """``compare_series`` of two lists of rows as ``read_estimate_csv`` returns them."""
    return compare_series(Series.from_rows(a, "A"), Series.from_rows(b, "B"), max_gap_s)
