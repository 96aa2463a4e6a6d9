"""Accuracy of the calibration routines over seeded simulated devices, beside the 2015 report's.

Run it from the repository root (no data folder: everything is simulated)::

    python3 bench/calibration.py                 # 20 devices, a table; about a minute
    python3 bench/calibration.py --devices 5 --seed 3

Each device is an MPU-9250 model (``bridge.sim.sensor``) with random errors in the ranges below,
handled by a simulated person (``Operator``) who does what each session asks: holds the six
positions (moving between them), turns the device through all orientations, turns it about each
axis. The sessions (``bridge.calibration.sessions``) see only the uncalibrated body-frame
samples; the errors are read only here, to score the results. Beside ours, on the same samples,
the 2015 report's methods: gyro and accelerometer bias by plain averaging (the accelerometer in
the level position, no scale), and the magnetometer by min/max.

Random errors (IMU axes, uniform): gyro bias +/-5 deg/s (the MPU-9250's zero-rate tolerance),
gyro scale +/-3 % (sensitivity tolerance), gyro bias temperature slope +/-0.03 deg/s/degC (typical
parts; the spec's worst case is 0.24), warm-up 4-10 degC with a 60-120 s time constant,
accelerometer offsets +/-0.6 m/s^2 (x, y) and +/-0.8 (z) (60 and 80 mg), scale +/-3 %,
cross-axis +/-2 %, hard iron +/-60 uT, soft iron diagonal +/-5 % and off-diagonal +/-3 %; noise
as the default device; the field 30-60 uT, dipping 50-75 deg. Scores, body frame: the error norm
of offsets and biases, the largest relative scale error, the soft-iron shape error (the largest
element of S_cal S_true / k - I, with k the cube root of its determinant: a magnetometer cannot
see an overall scale), the spread of |m| over a fresh tumble (coefficient of variation) and the
worst |a| error over the six positions, after calibration.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script: make ``bridge`` importable
    sys.path.insert(0, str(ROOT))

from bench.calibration_operator import POSES_DEG, Operator, run_gyro_scale  # noqa: E402
from bridge.calibration.accel_fit import SIX_POSITIONS, simple_offsets  # noqa: E402
from bridge.calibration.compass_minmax import MinMaxCollector  # noqa: E402
from bridge.calibration.model import CalibrationSet, Calibrator  # noqa: E402
from bridge.calibration.sessions import (  # noqa: E402
    DEFAULT_SESSION_SETTINGS,
    CalibrationSession,
    start_session,
)
from bridge.records import AccelPosition, CalibrationKind  # noqa: E402
from bridge.rotations import DEFAULT_BOARD_ORIENTATION, rotation_matrix  # noqa: E402
from bridge.sim import DEFAULT_DEVICE_ERRORS, MagneticField, SensorErrors  # noqa: E402

# --- random devices and their true calibration ----------------------------------------------


def random_device(rng: np.random.Generator) -> tuple[SensorErrors, MagneticField]:
    """A device with errors drawn from the ranges in the module docstring, and a field."""

    def u(x: float, y: float, z: float, scale: float = 1.0) -> tuple[float, float, float]:
        """Uniform in +/-x, +/-y, +/-z, times ``scale``."""
        v = rng.uniform(-1.0, 1.0, 3) * np.array([x, y, z]) * scale
        return (float(v[0]), float(v[1]), float(v[2]))

    d, o = u(0.05, 0.05, 0.05), u(0.03, 0.03, 0.03)
    deg = math.radians(1.0)
    errors = dataclasses.replace(
        DEFAULT_DEVICE_ERRORS,
        gyro_bias_rads=u(5.0, 5.0, 5.0, deg),
        gyro_scale_error=u(0.03, 0.03, 0.03),
        gyro_bias_temp_coeff_rads_per_degc=u(0.03, 0.03, 0.03, deg),
        temperature_rise_degc=float(rng.uniform(4.0, 10.0)),
        temperature_time_constant_s=float(rng.uniform(60.0, 120.0)),
        accel_offset_mps2=u(0.6, 0.6, 0.8),
        accel_scale_error=u(0.03, 0.03, 0.03),
        accel_cross_axis=u(0.02, 0.02, 0.02),
        mag_hard_iron_ut=u(60.0, 60.0, 60.0),
        mag_soft_iron=(1 + d[0], o[0], o[1], o[0], 1 + d[1], o[2], o[1], o[2], 1 + d[2]),
    )
    field_ = MagneticField(
        intensity_ut=float(rng.uniform(30.0, 60.0)),
        inclination_deg=float(rng.uniform(50.0, 75.0)),
        declination_deg=float(rng.uniform(-10.0, 10.0)),
    )
    return errors, field_


@dataclass(frozen=True)
class Truth:
    """The body-frame calibration that exactly undoes a device's errors (for scoring only)."""

    accel_offset: np.ndarray
    accel_matrix: np.ndarray
    mag_offset: np.ndarray
    soft_iron_body: np.ndarray
    """R S R^T: the distortion; a perfect S_cal is its inverse."""
    gyro_scale: np.ndarray


def true_calibration(errors: SensorErrors, board: str = DEFAULT_BOARD_ORIENTATION) -> Truth:
    r = rotation_matrix(board)
    xy, xz, yz = errors.accel_cross_axis
    response = np.diag(1.0 + np.array(errors.accel_scale_error))
    response = response + np.array([[0, xy, xz], [xy, 0, yz], [xz, yz, 0]])
    soft = np.array(errors.mag_soft_iron).reshape(3, 3)
    gyro = r @ np.diag(1.0 + np.array(errors.gyro_scale_error)) @ r.T
    return Truth(
        accel_offset=r @ np.array(errors.accel_offset_mps2),
        accel_matrix=np.linalg.inv(r @ response @ r.T),
        mag_offset=r @ np.array(errors.mag_hard_iron_ut),
        soft_iron_body=r @ soft @ r.T,
        gyro_scale=1.0 / np.diag(gyro),
    )


def soft_iron_error(s_cal: np.ndarray, soft_iron_body: np.ndarray) -> float:
    """Largest element of S_cal S_true / k - I, k = det^(1/3): the shape error, scale-free."""
    m = s_cal @ soft_iron_body
    k = float(np.linalg.det(m)) ** (1.0 / 3.0)
    return float(np.max(np.abs(m / k - np.eye(3))))


def accel_magnitude_error(op: Operator, calibration: CalibrationSet, still_s: float = 1.0) -> float:
    """Worst | mean |a| - g | / g over the six positions, with ``calibration`` applied."""
    op.session = None
    calibrator = Calibrator(calibration)
    worst = 0.0
    for position in SIX_POSITIONS:
        op.move_to(*POSES_DEG[position], 10.0)
        norms = [
            float(np.linalg.norm(calibrator.apply(s).accel_mps2)) for s in op.still_samples(still_s)
        ]
        worst = max(worst, abs(float(np.mean(norms)) / 9.80665 - 1.0))
    return worst


def mag_spread(op: Operator, calibration: CalibrationSet, seconds: float = 40.0) -> float:
    """Coefficient of variation of |m| over a fresh tumble, with ``calibration`` applied."""
    op.session = None
    calibrator = Calibrator(calibration)
    norms = []
    for s in op.tumble_samples(seconds, seed=99):
        s = calibrator.apply(s)
        if s.mag_ut is not None:
            norms.append(float(np.linalg.norm(s.mag_ut)))
    return float(np.std(norms) / np.mean(norms))


# --- one device, every routine ---------------------------------------------------------------

ROWS: list[tuple[str, str, str]] = [
    ("gyro bias (4 s still)", "gyro_bias", "|error| deg/s"),
    ("gyro bias, warm-up", "gyro_warm", "|error| deg/s, warm"),
    ("six-position accel", "accel_offset", "offset |error| m/s^2"),
    ("", "accel_scale", "scale error %"),
    ("", "accel_cross", "cross-axis error %"),
    ("", "accel_norm", "max ||a| - g| / g %"),
    ("simple accel (level)", "simple_offset", "offset |error| m/s^2"),
    ("level trim", "trim", "error deg"),
    ("compass", "hard_iron", "hard iron |error| uT"),
    ("", "soft_iron", "soft iron error %"),
    ("", "mag_cv", "|m| spread (CV) %"),
    ("", "compass_s", "time to finish s"),
    ("gyro scale (2 turns)", "gyro_scale", "scale error %"),
]
"""(routine, score key, metric); the 2015 column: plain averaging for the gyro bias and the
accelerometer (level position, scales left at 1), min/max for the compass, nothing for the trim
and the gyro scale (the report had neither: the score is the error left)."""

Scores = dict[str, list[float]]


def _add(scores: Scores, key: str, ours: float, report: float | None = None) -> None:
    scores.setdefault(key, []).append(ours)
    if report is not None:
        scores.setdefault(key + "/2015", []).append(report)


def _result(session: CalibrationSession, what: str, failures: list[str]) -> CalibrationSet | None:
    p = session.progress
    if p.result is None:
        failures.append(f"{what}: {p.state.name} {p.message}")
        return None
    assert isinstance(p.result, CalibrationSet)
    return p.result


def score_gyro_warmup(errors: SensorErrors, seed: int, scores: Scores, failures: list[str]) -> None:
    """A gyro calibration over the first 150 s of warm-up (at 50 Hz), judged by the bias it
    predicts once the board is warm (400 s): ours with its temperature slope, the report's mean."""
    op = Operator(errors, seed=seed, rate_hz=50.0)
    settings = dataclasses.replace(DEFAULT_SESSION_SETTINGS, gyro_still_s=150.0)
    op.session = start_session(CalibrationKind.GYRO, CalibrationSet(), settings=settings)
    op.recording = True
    op.hold(151.0)
    cal = _result(op.session, "gyro warm-up", failures)
    window = np.array([s.gyro_rads for s in op.record[: round(150.0 * op.rate_hz)]])
    op.session, op.recording, op.rate_hz = None, False, 5.0
    op.hold(250.0)
    truth = op.board_matrix @ op.model.gyro_bias_rads
    if cal is None:
        return
    k = np.array(cal.gyro_temp_coeff_rads_per_degc)
    ours = np.array(cal.gyro_bias_rads) + k * (
        op.model.temperature_degc - cal.reference_temperature_c
    )
    mean = window.mean(axis=0)
    _add(scores, "gyro_warm", _deg(ours - truth), _deg(mean - truth))


def _rel(got: ArrayLike, true: np.ndarray) -> float:
    """Largest relative error, in %."""
    return 100.0 * float(np.max(np.abs(np.asarray(got) / true - 1.0)))


def _gyro_and_accel(
    op: Operator, truth: Truth, yaw: float, scores: Scores, fails: list[str]
) -> tuple[CalibrationSet | None, CalibrationSet | None]:
    """Gyro bias (still, level), six positions, and the report's averaging on the same data."""
    op.session = start_session(CalibrationKind.GYRO, CalibrationSet())
    op.recording = True
    op.hold(4.5)
    gyro = _result(op.session, "gyro", fails)
    n = round(DEFAULT_SESSION_SETTINGS.gyro_still_s * op.rate_hz)
    window = np.array([s.gyro_rads for s in op.record[:n]])
    bias = np.mean(op.true_bias[:n], axis=0)
    if gyro is not None:
        got = np.array(gyro.gyro_bias_rads)
        _add(scores, "gyro_bias", _deg(got - bias), _deg(window.mean(axis=0) - bias))
    op.session = start_session(CalibrationKind.ACCEL, CalibrationSet())
    level: list[np.ndarray] = []
    for position in SIX_POSITIONS:
        op.move_to(*POSES_DEG[position], yaw)
        op.confirm()
        op.record = []
        op.hold(3.0)
        if position is AccelPosition.LEVEL:
            level = [s.accel_mps2 for s in op.record]
    accel = _result(op.session, "accel", fails)
    averaged = CalibrationSet(accel_offset_mps2=simple_offsets(np.mean(level, axis=0)))
    a = truth.accel_matrix
    if accel is not None:
        cross = np.array([a[0, 1], a[0, 2], a[1, 2]])
        off = truth.accel_offset
        _add(
            scores,
            "accel_offset",
            _norm(np.array(accel.accel_offset_mps2) - off),
            _norm(np.array(averaged.accel_offset_mps2) - off),
        )
        _add(scores, "accel_scale", _rel(accel.accel_scale, np.diag(a)), _rel(1.0, np.diag(a)))
        err = 100.0 * float(np.max(np.abs(np.array(accel.accel_offdiag) - cross)))
        _add(scores, "accel_cross", err, 100.0 * float(np.max(np.abs(cross))))
        ours, report = accel_magnitude_error(op, accel), accel_magnitude_error(op, averaged)
        _add(scores, "accel_norm", 100.0 * ours, 100.0 * report)
    return gyro, accel


def _level_and_simple(
    op: Operator,
    truth: Truth,
    accel: CalibrationSet | None,
    yaw: float,
    rng: np.random.Generator,
    scores: Scores,
    fails: list[str],
) -> None:
    """Level trim on a board mounted a little tilted; simple accel (the report's arithmetic)."""
    mount = rng.uniform(-3.0, 3.0, 2)
    op.move_to(mount[0], mount[1], yaw)
    op.session = start_session(CalibrationKind.LEVEL, accel or CalibrationSet())
    op.hold(2.5)
    trim = _result(op.session, "level", fails)
    if trim is not None:
        got = np.degrees(trim.level_trim_rad)
        _add(scores, "trim", float(np.max(np.abs(got - mount))), float(np.max(np.abs(mount))))
    op.move_to(0.0, 0.0, yaw)
    op.session = start_session(CalibrationKind.SIMPLE_ACCEL, CalibrationSet())
    op.record = []
    op.hold(2.5)
    simple = _result(op.session, "simple accel", fails)
    if simple is not None:
        n = round(DEFAULT_SESSION_SETTINGS.accel_still_s * op.rate_hz)
        report = simple_offsets(np.mean([s.accel_mps2 for s in op.record[:n]], axis=0))
        off = truth.accel_offset
        ours = _norm(np.array(simple.accel_offset_mps2) - off)
        _add(scores, "simple_offset", ours, _norm(np.array(report) - off))


def _compass(op: Operator, truth: Truth, seed: int, scores: Scores, fails: list[str]) -> None:
    """The ellipsoid session, and min/max over the same samples."""
    op.rate_hz = 100.0  # the magnetometer's own rate: every sample carries a reading
    op.session = start_session(CalibrationKind.COMPASS, CalibrationSet())
    op.record = []
    start_s = op.time_s
    op.tumble(300.0, seed=seed)
    compass = _result(op.session, "compass", fails)
    if compass is None:
        op.rate_hz = 200.0
        return
    minmax = MinMaxCollector()
    for s in op.record:
        if s.mag_ut is not None:
            minmax.add(s.mag_ut)
    mm = minmax.result()
    mm_set = CalibrationSet(mag_offset_ut=mm.center_ut, mag_diag=mm.diag)
    _add(scores, "compass_s", op.time_s - start_s)
    hard = truth.mag_offset
    ours = _norm(np.array(compass.mag_offset_ut) - hard)
    _add(scores, "hard_iron", ours, _norm(np.array(mm.center_ut) - hard))
    soft = truth.soft_iron_body
    ours = 100.0 * soft_iron_error(compass.mag_matrix(), soft)
    _add(scores, "soft_iron", ours, 100.0 * soft_iron_error(mm_set.mag_matrix(), soft))
    _add(scores, "mag_cv", 100.0 * mag_spread(op, compass), 100.0 * mag_spread(op, mm_set))
    op.rate_hz = 200.0


def score_device(
    errors: SensorErrors, field_: MagneticField, seed: int, scores: Scores
) -> list[str]:
    """Run every routine on one device; add its scores; return the failures."""
    rng = np.random.default_rng(seed)
    truth = true_calibration(errors)
    fails: list[str] = []
    op = Operator(errors, seed=seed, field_=field_)
    yaw = float(rng.uniform(0.0, 360.0))
    gyro, accel = _gyro_and_accel(op, truth, yaw, scores, fails)
    _level_and_simple(op, truth, accel, yaw, rng, scores, fails)
    _compass(op, truth, seed, scores, fails)
    op.move_to(0.0, 0.0, yaw)
    op.session = start_session(CalibrationKind.GYRO_SCALE, gyro or CalibrationSet(), turns=2)
    run_gyro_scale(op, turns=2)
    scale = _result(op.session, "gyro scale", fails)
    if scale is not None:
        ours = _rel(scale.gyro_scale, truth.gyro_scale)
        _add(scores, "gyro_scale", ours, _rel(1.0, truth.gyro_scale))
    score_gyro_warmup(errors, seed, scores, fails)
    return fails


def _deg(v: np.ndarray) -> float:
    return math.degrees(float(np.linalg.norm(v)))


def _norm(v: np.ndarray) -> float:
    return float(np.linalg.norm(v))


# --- the table ---------------------------------------------------------------------------------


def table(scores: Scores, devices: int) -> str:
    head = ("routine", "metric", "ours mean", "ours max", "2015 mean", "2015 max", "n")
    rows: list[tuple[str, ...]] = [head]
    for routine, key, metric in ROWS:
        ours = scores.get(key, [])
        report = scores.get(key + "/2015", [])

        def cell(values: list[float], f: Callable[[list[float]], float]) -> str:
            return f"{f(values):.4f}" if values else "-"

        values = [cell(ours, np.mean), cell(ours, np.max), cell(report, np.mean)]
        rows.append((routine, metric, *values, cell(report, np.max), f"{len(ours)}/{devices}"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = []
    for i, r in enumerate(rows):
        cells = [
            c.ljust(w) if j < 2 else c.rjust(w)
            for j, (c, w) in enumerate(zip(r, widths, strict=True))
        ]
        lines.append("  ".join(cells).rstrip())
        if i == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--devices", type=int, default=20, help="simulated devices (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first device")
    args = parser.parse_args(argv)
    if args.devices < 1:
        parser.error("--devices must be at least 1")
    scores: Scores = {}
    failures: list[str] = []
    for k in range(args.devices):
        seed = args.seed + k
        errors, field_ = random_device(np.random.default_rng(10_000 + seed))
        failures += [f"device {seed}: {f}" for f in score_device(errors, field_, seed, scores)]
    print(f"Calibration accuracy over {args.devices} simulated devices (seeds {args.seed}..)")
    print(table(scores, args.devices))
    for line in failures:
        print(f"FAILED {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
