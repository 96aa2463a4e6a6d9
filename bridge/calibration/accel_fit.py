"""Accelerometer calibrations from still positions: six-position fit, simple offsets, level trim.

Model (``bridge.calibration.model``): ``a = A (a_raw - offset)``, A symmetric: the scales on its
diagonal, the misalignment (cross-axis) terms off it. At rest the calibrated accelerometer
reads gravity: ``|a| = g`` in every orientation.

Six-position fit (ArduPilot's AccelCalibrator, as its six-position calibration drives it, plus the
misalignment terms). The input is the mean raw reading in each position, averaged over a still
window. Two parts, alternated until they agree:

1. offsets and scales from the *magnitudes*: ``|A (a_k - offset)| = g`` for the six positions,
   solved by Levenberg-Marquardt (six equations, six unknowns: ArduPilot's "axis-aligned
   ellipsoid" fit, whose residual ``g - |A (a - offset)|`` this is). Magnitudes do not change
   when the device sits a few degrees off the position asked for, so these terms do not depend on
   how squarely a person puts it down;
2. the three misalignment terms from the *directions*: in each position, the calibrated reading's
   components across the expected direction should vanish (12 linear equations, least squares).
   This part does assume the positions are square to gravity (a box on a level table): each
   degree a position is off shows up as about 0.017 in the terms. With ``fit_misalignment``
   False the terms stay zero (ArduPilot's choice).

The two are almost independent (the misalignment changes a magnitude only to second order), so
the alternation converges in a few rounds. The fit is judged by ArduPilot's
``AccelCalibrator::accept_result`` limits (each offset at most g, each scale in 0.8..1.2) and by
its residual: the RMS of ``|a| - g`` over the still blocks of all positions.

Simple accelerometer calibration (ArduPilot's ``AP_InertialSensor::simple_accel_cal``): one still,
level position; the offsets become ``mean - (0, 0, -g)``, the scales 1 and the misalignment 0,
and the level trim 0 (ArduPilot resets the scaling and "forces trim to zero": the offsets take
any tilt of the vehicle).

Level trim (ArduPilot's AHRS_TRIM_X/Y from its level calibration): the roll and pitch of the
calibrated gravity direction while the vehicle stands level, limited to ArduPilot's 10 deg.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from bridge.calibration.least_squares import ellipsoid_terms, levenberg_marquardt
from bridge.calibration.model import symmetric
from bridge.records import STANDARD_GRAVITY_MPS2, AccelPosition

Vec3 = tuple[float, float, float]

SIX_POSITIONS = (
    AccelPosition.LEVEL,
    AccelPosition.LEFT,
    AccelPosition.RIGHT,
    AccelPosition.NOSEDOWN,
    AccelPosition.NOSEUP,
    AccelPosition.BACK,
)

POSITION_DIRECTIONS: dict[AccelPosition, np.ndarray] = {
    AccelPosition.LEVEL: np.array([0.0, 0.0, -1.0]),
    AccelPosition.LEFT: np.array([0.0, 1.0, 0.0]),
    AccelPosition.RIGHT: np.array([0.0, -1.0, 0.0]),
    AccelPosition.NOSEDOWN: np.array([-1.0, 0.0, 0.0]),
    AccelPosition.NOSEUP: np.array([1.0, 0.0, 0.0]),
    AccelPosition.BACK: np.array([0.0, 0.0, 1.0]),
}
"""The direction of the specific force (what a still accelerometer reads, up) in the body frame
FRD: level reads (0, 0, -g); on its left side (left side down) +y points up."""

POSITION_NAMES: dict[AccelPosition, str] = {
    AccelPosition.LEVEL: "level",
    AccelPosition.LEFT: "on its LEFT side",
    AccelPosition.RIGHT: "on its RIGHT side",
    AccelPosition.NOSEDOWN: "nose DOWN",
    AccelPosition.NOSEUP: "nose UP",
    AccelPosition.BACK: "on its BACK",
}
"""ArduPilot's words for the positions ("Place vehicle on its LEFT side and press any key.")."""

OFFSET_MAX_MPS2 = STANDARD_GRAVITY_MPS2
SCALE_RANGE = (0.8, 1.2)
"""ArduPilot's ``AccelCalibrator::accept_result`` limits."""
RESIDUAL_MAX_MPS2 = 0.1
"""A still device's block means agree with g to a few mm/s^2; 0.1 means a position moved or the
fit failed."""
TRIM_MAX_RAD = math.radians(10.0)
"""ArduPilot's AHRS_TRIM_X/Y range."""


def prompt(position: AccelPosition) -> str:
    return f"Place vehicle {POSITION_NAMES[position]} and press any key."


def angle_to(direction: np.ndarray, accel: np.ndarray) -> float:
    """Angle in radians between a unit direction and an accelerometer reading."""
    norm = float(np.linalg.norm(accel))
    if norm == 0.0:
        return math.pi
    return math.acos(max(-1.0, min(1.0, float(direction @ accel) / norm)))


def closest_position(accel: np.ndarray) -> tuple[AccelPosition, float]:
    """The six-position orientation an accelerometer reading is closest to, and the angle (rad)."""
    angles = {p: angle_to(POSITION_DIRECTIONS[p], accel) for p in SIX_POSITIONS}
    best = min(angles, key=lambda p: angles[p])
    return best, angles[best]


def position_problem(
    expected: AccelPosition, accel: np.ndarray, tolerance_rad: float = math.radians(20.0)
) -> str | None:
    """None when ``accel`` (a still mean) is within ``tolerance_rad`` of ``expected``; else what
    is wrong, e.g. "the vehicle is on its RIGHT side, expected on its LEFT side"."""
    off = angle_to(POSITION_DIRECTIONS[expected], accel)
    if off <= tolerance_rad:
        return None
    actual, angle = closest_position(accel)
    if actual != expected and angle <= tolerance_rad:
        return f"the vehicle is {POSITION_NAMES[actual]}, expected {POSITION_NAMES[expected]}"
    return (
        f"the vehicle is {math.degrees(off):.0f} deg away from {POSITION_NAMES[expected]} "
        f"(at most {math.degrees(tolerance_rad):.0f} deg)"
    )


@dataclass(frozen=True)
class AccelFit:
    offset_mps2: Vec3
    scale: Vec3
    offdiag: Vec3
    residual_mps2: float
    """RMS of ``|a| - g`` over the still blocks of all positions, calibrated."""
    misalignment_residual_deg: float
    """RMS angle between each position's calibrated reading and its expected direction: how
    squarely the positions were held (what the misalignment terms could not explain)."""
    rounds: int

    def problem(self) -> str | None:
        """ArduPilot's acceptance checks and the residual; None when the fit is good."""
        for axis, o in zip("xyz", self.offset_mps2, strict=True):
            if not abs(o) <= OFFSET_MAX_MPS2:
                return f"accelerometer offset {axis} {o:.2f} m/s^2 is beyond 1 g"
        for axis, d in zip("xyz", self.scale, strict=True):
            if not SCALE_RANGE[0] <= d <= SCALE_RANGE[1]:
                return f"accelerometer scale {axis} {d:.3f} is outside 0.8..1.2"
        if not self.residual_mps2 <= RESIDUAL_MAX_MPS2:
            return (
                f"the fit's residual {self.residual_mps2:.3f} m/s^2 exceeds "
                f"{RESIDUAL_MAX_MPS2} (did the vehicle move during a position?)"
            )
        return None


def _magnitude_fit(
    means: np.ndarray, offdiag: np.ndarray, x0: np.ndarray, gravity: float
) -> np.ndarray:
    def fun(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = ellipsoid_terms(means, x[:3], x[3:], offdiag)
        return t.length - gravity, np.hstack([t.d_center, t.d_diag])

    return levenberg_marquardt(fun, x0, max_iterations=100).params


def _misalignment_fit(
    means: np.ndarray, directions: np.ndarray, offset: np.ndarray, diag: np.ndarray
) -> np.ndarray:
    """Least squares for (xy, xz, yz) making each calibrated mean's cross components vanish:
    row i of ``(D + E) u`` is ``d_i u_i + sum_j E_ij u_j``, linear in E's three terms."""
    rows: list[list[float]] = []
    rhs: list[float] = []
    for u, n in zip(means - offset, directions, strict=True):
        axis = int(np.argmax(np.abs(n)))
        coefficients = (
            [u[1], u[2], 0.0],  # x row: xy * u_y + xz * u_z
            [u[0], 0.0, u[2]],  # y row: xy * u_x + yz * u_z
            [0.0, u[0], u[1]],  # z row: xz * u_x + yz * u_y
        )
        for i in range(3):
            if i != axis:
                rows.append(coefficients[i])
                rhs.append(-diag[i] * u[i])
    solution, *_ = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)
    return np.asarray(solution, dtype=float)


def fit_six_position(
    means: Mapping[AccelPosition, np.ndarray],
    blocks: Mapping[AccelPosition, np.ndarray] | None = None,
    *,
    fit_misalignment: bool = True,
    gravity_mps2: float = STANDARD_GRAVITY_MPS2,
) -> AccelFit:
    """Fit offsets, scales and (optionally) misalignment from the mean raw reading of each of the
    six positions; ``blocks`` (per position, (m, 3) block means) only feed the residual."""
    missing = [p.name for p in SIX_POSITIONS if p not in means]
    if missing:
        raise ValueError(f"six-position fit needs all six positions; missing {', '.join(missing)}")
    a = np.array([means[p] for p in SIX_POSITIONS], dtype=float)
    directions = np.array([POSITION_DIRECTIONS[p] for p in SIX_POSITIONS])
    # Start from the closed form for square positions without misalignment: per axis, the
    # offset is the middle of the two readings along it and the scale 2 g over their difference.
    plus = a[[4, 1, 5]]  # nose up (+x up), left (+y up), back (+z up)
    minus = a[[3, 2, 0]]
    offset = np.array([(plus[i, i] + minus[i, i]) / 2.0 for i in range(3)])
    diag = np.array([2.0 * gravity_mps2 / (plus[i, i] - minus[i, i]) for i in range(3)])
    offdiag = np.zeros(3)
    rounds = 0
    for rounds in range(1, 21):  # noqa: B007 - the count is reported
        x = _magnitude_fit(a, offdiag, np.concatenate([offset, diag]), gravity_mps2)
        offset, diag = x[:3], x[3:]
        if not fit_misalignment:
            break
        new = _misalignment_fit(a, directions, offset, diag)
        change = float(np.max(np.abs(new - offdiag)))
        offdiag = new
        if change < 1e-12:
            break
    matrix = symmetric(diag, offdiag)
    samples = a if blocks is None else np.vstack([np.asarray(blocks[p]) for p in SIX_POSITIONS])
    calibrated = (samples - offset) @ matrix
    residual = float(np.sqrt(np.mean((np.linalg.norm(calibrated, axis=1) - gravity_mps2) ** 2)))
    position_means = (a - offset) @ matrix
    angles = [angle_to(n, m) for n, m in zip(directions, position_means, strict=True)]
    return AccelFit(
        offset_mps2=_vec(offset),
        scale=_vec(diag),
        offdiag=_vec(offdiag),
        residual_mps2=residual,
        misalignment_residual_deg=math.degrees(math.sqrt(float(np.mean(np.square(angles))))),
        rounds=rounds,
    )


def simple_offsets(level_mean: np.ndarray, gravity_mps2: float = STANDARD_GRAVITY_MPS2) -> Vec3:
    """ArduPilot's simple accelerometer calibration: the offsets that make a level, still,
    unscaled reading exactly (0, 0, -g)."""
    return _vec(np.asarray(level_mean, dtype=float) - np.array([0.0, 0.0, -gravity_mps2]))


def level_trim(calibrated_mean: np.ndarray) -> tuple[float, float]:
    """(roll, pitch) in radians of a calibrated still reading: the ``level_trim_rad`` that turns
    it onto (0, 0, -g). With f = Rx(roll)^T Ry(pitch)^T (0, 0, -g), as a vehicle with that roll
    and pitch reads: pitch = atan2(f_x, hypot(f_y, f_z)), roll = atan2(-f_y, -f_z)."""
    f = np.asarray(calibrated_mean, dtype=float)
    pitch = math.atan2(float(f[0]), math.hypot(float(f[1]), float(f[2])))
    roll = math.atan2(-float(f[1]), -float(f[2]))
    return roll, pitch


def _vec(v: np.ndarray) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))
