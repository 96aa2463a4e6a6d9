"""Attitude accuracy of our estimators beside the peers a user would pick instead, on the same data.

Run it from the repository root, with the package and the peers installed
(``pip install -e '.[bench]'``)::

    python3 bench/accuracy.py --broad ../shared/data/broad     # BROAD + simulator, a few minutes
    python3 bench/accuracy.py --quick                         # first 20 % of each BROAD trial
    python3 bench/accuracy.py --peers vqf,fusion --estimators report2015 --sim tumble
    python3 bench/accuracy.py --markdown                      # the tables as Markdown

Two parts:

1. **BROAD** (Laidig et al. 2021, CC BY 4.0; see bench/README.md for getting and converting it).
   Without ``--broad``, ``../shared/data/broad`` beside the repository is used if it exists,
   otherwise this part is skipped. For every trial and estimator: with the magnetometer (9D) the
   total, heading and inclination RMSE, and without it (6D) the inclination RMSE, in degrees over
   the trial's movement phases (the dataset's own metric, ``bench/broad.py``). The "mean" rows
   are the mean of the per-trial RMSEs: the dataset's score. The streaming cost is the
   per-sample loop (update, then reading the quaternion) timed with ``perf_counter`` over every
   sample of every trial, in microseconds per sample; our estimators are called exactly as the
   bridge calls them: ``update(gyro, accel, mag, dt)``, then ``.quaternion``. The sensor frame is
   the body frame as it is; our NED output is compared as ``q_enu = q_ned2enu * q_ned``; BROAD's
   truth references magnetic north, so our estimators run with declination 0.

2. **Simulator**: each scenario of ``bridge.sim`` (``--sim``, default all) for ``--sim-duration``
   seconds (default 60) at 200 Hz, through the MPU-9250 model with its default errors (seed 0),
   the units stage, and the calibration a user's one-time calibration gives (accelerometer
   offsets and scales, magnetometer hard and soft iron, derived exactly from the model's errors in
   the body frame by ``sim_calibration``; the gyro bias is left for the estimators to learn). The
   magnetometer is fresh every second sample (AK8963 at 100 Hz): our estimators get None between
   readings as in the bridge, the peers the last reading again. Attitude RMSE over the whole run
   after 5 s of settling; for estimators with a position, the final position drift and the RMS
   position error against the truth over the whole run, in metres.

   Declination: the simulated field's declination is 4 deg east. Our estimators take it as a
   setting (``declination_rad``) and report true north. The peers reference magnetic north, so
   their ENU output is rotated onto true north before the comparison:
   ``q = Rz(-declination) * q_peer`` (magnetic north lies ``declination`` clockwise of true north
   seen from above). An estimator of ours that does not take ``declination_rad`` is treated the
   same way and noted.

3. **Targets** for ``ekf``, each judged against its limit from the same run: BROAD mean 9D
   total and 9D/6D inclination at most VQF full's, streaming cost at most a third of ahrs
   Madgwick's, simulator ``tumble`` attitude RMSE under 1 deg and ``still`` position drift under
   5 cm. A target whose inputs the run did not produce (no BROAD, a peer not installed, a
   scenario not run) says so instead of a verdict.

Peers whose package is missing are listed as "(not installed: pip install '.[bench]')".
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script: make ``bench`` importable
    sys.path.insert(0, str(ROOT))

from bench import broad, peers  # noqa: E402
from bridge.calibration.model import CalibrationSet, Calibrator  # noqa: E402
from bridge.fusion import estimator_names  # noqa: E402
from bridge.rotations import DEFAULT_BOARD_ORIENTATION, rotation_matrix  # noqa: E402
from bridge.sim import (  # noqa: E402
    DEFAULT_DEVICE_ERRORS,
    DEFAULT_FIELD,
    DEFAULT_SIM_INFO,
    SCENARIOS,
    MagneticField,
    Mpu9250Model,
    SensorErrors,
    SimulatedImu,
    create_scenario,
)
from bridge.units import UnitConverter  # noqa: E402

DEFAULT_BROAD = ROOT.parent / "shared" / "data" / "broad"
SIM_RATE_HZ = 200.0
DEFAULT_SIM_DURATION_S = 60.0
SETTLE_S = 5.0
"""Simulator runs score attitude from this time on: every estimator gets the same start-up."""
QUICK_FRACTION = 0.2
NONE = "none"


# --- tables --------------------------------------------------------------------------------------


@dataclass
class Table:
    title: str
    headers: list[str]
    rows: list[list[str]]
    notes: list[str]
    left_columns: int = 2
    """Leading text columns, left-aligned; the rest are numbers, right-aligned."""


def _fmt(value: float, digits: int = 2) -> str:
    return "nan" if not math.isfinite(value) else f"{value:.{digits}f}"


def render(table: Table, markdown: bool) -> str:
    """Plain aligned text (first column left, numbers right) or a Markdown pipe table."""
    lines = [f"### {table.title}" if markdown else table.title, ""]
    if markdown:
        lines.append("| " + " | ".join(table.headers) + " |")
        left = table.left_columns
        lines.append("|" + "|".join([":---"] * left + ["---:"] * (len(table.headers) - left)) + "|")
        lines += ["| " + " | ".join(row) + " |" for row in table.rows]
    else:
        widths = [
            max(len(h), *(len(r[i]) for r in table.rows)) if table.rows else len(h)
            for i, h in enumerate(table.headers)
        ]

        def line(cells: Sequence[str]) -> str:
            parts = []
            for i, c in enumerate(cells):
                parts.append(c.ljust(widths[i]) if i < table.left_columns else c.rjust(widths[i]))
            return "  ".join(parts).rstrip()

        lines.append(line(table.headers))
        lines.append("  ".join("-" * w for w in widths))
        lines += [line(r) for r in table.rows]
    if table.notes:
        lines.append("")
        lines += table.notes
    return "\n".join(lines) + "\n"


# --- contenders ----------------------------------------------------------------------------------


def _parse_list(text: str | None, known: Sequence[str], what: str) -> list[str]:
    if text is None:
        return list(known)
    if text.strip().lower() == NONE:
        return []
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(
            f"unknown {what} {', '.join(unknown)}; expected some of: {', '.join(known)} "
            f"(comma-separated) or {NONE}"
        )
    return names


def _available_peers(names: Sequence[str]) -> tuple[list[str], list[str]]:
    """(runnable peers, notes for the missing ones)."""
    ok, notes = [], []
    for name in names:
        hint = peers.missing(name)
        if hint is None:
            ok.append(name)
        else:
            notes.append(f"{name}: {hint}")
    return ok, notes


# --- BROAD ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrialResult:
    trial: str
    estimator: str
    rmse_9d: broad.Rmse
    inclination_6d_deg: float
    seconds_9d: float
    seconds_6d: float
    samples: int


def _make(name: str, ours: bool, rate_hz: float, use_mag: bool) -> peers.Streaming:
    if ours:
        return peers.OurEstimator(name, rate_hz, use_mag)
    return peers.make(name, rate_hz, use_mag)


def run_broad(
    trials: Sequence[broad.Trial],
    estimators: Sequence[str],
    peer_names: Sequence[str],
    progress: bool = True,
) -> list[TrialResult]:
    """Every contender on every trial, 9D and 6D, with the dataset's metric."""
    contenders = [(n, True) for n in estimators] + [(n, False) for n in peer_names]
    results = []
    for i, trial in enumerate(trials, start=1):
        if progress:
            print(f"  BROAD {i}/{len(trials)} {trial.name} ({len(trial)} samples)", file=sys.stderr)
        for name, ours in contenders:
            run9 = _make(name, ours, trial.rate_hz, True).run(trial.gyr, trial.acc, trial.mag)
            run6 = _make(name, ours, trial.rate_hz, False).run(trial.gyr, trial.acc, None)
            r9 = broad.rmse(run9.quat_enu, trial.opt_quat, trial.movement)
            r6 = broad.rmse(run6.quat_enu, trial.opt_quat, trial.movement)
            results.append(
                TrialResult(
                    trial.name,
                    name,
                    r9,
                    r6.inclination_deg,
                    run9.elapsed_s,
                    run6.elapsed_s,
                    len(trial),
                )
            )
    return results


def _scores(r: TrialResult) -> tuple[float, float, float, float]:
    e = r.rmse_9d
    return (e.total_deg, e.heading_deg, e.inclination_deg, r.inclination_6d_deg)


def _finite_mean(values: Sequence[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


@dataclass(frozen=True)
class BroadSummary:
    """One estimator over all trials: the dataset's score (mean of the per-trial RMSEs, deg)
    and the streaming cost (us per sample)."""

    total_deg: float
    heading_deg: float
    inclination_deg: float
    inclination_6d_deg: float
    us_per_sample_9d: float
    us_per_sample_6d: float
    samples: int


def broad_summary(results: Sequence[TrialResult]) -> dict[str, BroadSummary]:
    out = {}
    for name in dict.fromkeys(r.estimator for r in results):
        mine = [r for r in results if r.estimator == name]
        samples = sum(r.samples for r in mine)
        out[name] = BroadSummary(
            _finite_mean([r.rmse_9d.total_deg for r in mine]),
            _finite_mean([r.rmse_9d.heading_deg for r in mine]),
            _finite_mean([r.rmse_9d.inclination_deg for r in mine]),
            _finite_mean([r.inclination_6d_deg for r in mine]),
            1e6 * sum(r.seconds_9d for r in mine) / samples,
            1e6 * sum(r.seconds_6d for r in mine) / samples,
            samples,
        )
    return out


def broad_tables(
    results: Sequence[TrialResult], summary: dict[str, BroadSummary], notes: Sequence[str]
) -> list[Table]:
    """Per-trial and mean accuracy, and streaming cost (``summary``: ``broad_summary(results)``)."""
    headers = ["trial", "estimator", "9D total", "9D heading", "9D incl", "6D incl"]
    rows = []
    for r in results:
        rows.append(
            [
                r.trial,
                r.estimator,
                _fmt(r.rmse_9d.total_deg),
                _fmt(r.rmse_9d.heading_deg),
                _fmt(r.rmse_9d.inclination_deg),
                _fmt(r.inclination_6d_deg),
            ]
        )
    speed_rows = []
    mean_notes = []
    for name, m in summary.items():
        means = (m.total_deg, m.heading_deg, m.inclination_deg, m.inclination_6d_deg)
        rows.append(["mean", name] + [_fmt(v, 3) for v in means])
        mine = [r for r in results if r.estimator == name]
        unscored = sorted({r.trial for r in mine for v in _scores(r) if not math.isfinite(v)})
        if unscored:
            mean_notes.append(
                f"{name}: the mean leaves out trials without a score (no movement samples with "
                f"truth and estimate): {', '.join(unscored)}"
            )
        speed_rows.append(
            [
                name,
                _fmt(m.us_per_sample_9d, 1),
                _fmt(m.us_per_sample_6d, 1),
                str(m.samples),
            ]
        )
    n_trials = len({r.trial for r in results})
    accuracy = Table(
        f"BROAD: attitude RMSE in deg over the movement phases ({n_trials} trials; "
        "mean = mean of the per-trial RMSEs, the dataset's score)",
        headers,
        rows,
        list(notes) + mean_notes,
    )
    speed = Table(
        "BROAD: streaming cost, us per sample (update + reading the quaternion)",
        ["estimator", "9D us/sample", "6D us/sample", "samples"],
        speed_rows,
        [],
        left_columns=1,
    )
    return [accuracy, speed]


# --- simulator -----------------------------------------------------------------------------------


def sim_calibration(
    errors: SensorErrors = DEFAULT_DEVICE_ERRORS,
    board_orientation: str | int = DEFAULT_BOARD_ORIENTATION,
) -> CalibrationSet:
    """The body-frame calibration that exactly undoes the sensor model's accelerometer and
    magnetometer errors (what a good one-time calibration finds); gyro terms stay identity.

    The model applies its errors in the IMU axes, ``imu = R.T @ body``:
    ``a_imu = D (R.T f) + o`` with ``D = diag(1 + scale_error)`` and ``m_imu = S (R.T m) + h``.
    After the board rotation (``body = R @ imu``): ``a = R D R.T f + R o`` and
    ``m = R S R.T m_true + R h``. The calibration model is ``a = scale * (a_raw - offset)`` and
    ``m = S_cal @ (m_raw - offset)``, so ``offset = R o``, ``scale = 1 / diag(R D R.T)`` (diagonal
    because R is a right-angle rotation) and ``mag_offset = R h``, ``S_cal = (R S R.T)^-1``
    (symmetric because S is).
    """
    r = rotation_matrix(board_orientation)
    d = r @ np.diag(1.0 + np.array(errors.accel_scale_error)) @ r.T
    if np.max(np.abs(d - np.diag(np.diag(d)))) > 1e-12:
        raise ValueError(
            f"board orientation {board_orientation!r} mixes axes with different accelerometer "
            "scale errors; a per-axis scale calibration cannot express that"
        )
    soft = np.array(errors.mag_soft_iron, dtype=float).reshape(3, 3)
    s_cal = np.linalg.inv(r @ soft @ r.T)
    if np.max(np.abs(s_cal - s_cal.T)) > 1e-12:
        raise ValueError("the soft-iron matrix is not symmetric; the calibration set needs S = S.T")
    accel_offset = r @ np.array(errors.accel_offset_mps2)
    mag_offset = r @ np.array(errors.mag_hard_iron_ut)

    def vec(v: np.ndarray) -> tuple[float, float, float]:
        return (float(v[0]), float(v[1]), float(v[2]))

    return CalibrationSet(
        accel_offset_mps2=vec(accel_offset),
        accel_scale=vec(1.0 / np.diag(d)),
        mag_offset_ut=vec(mag_offset),
        mag_diag=vec(np.diag(s_cal)),
        mag_offdiag=(float(s_cal[0, 1]), float(s_cal[0, 2]), float(s_cal[1, 2])),
    )


@dataclass(frozen=True)
class SimRun:
    """Calibrated body-frame samples of one scenario and the truth behind them."""

    scenario: str
    rate_hz: float
    time_s: np.ndarray
    gyr: np.ndarray
    """(N, 3) rad/s, body FRD (gyro bias, scale errors and noise left in)."""
    acc: np.ndarray
    """(N, 3) m/s^2, body FRD, calibrated."""
    mag: np.ndarray
    """(N, 3) uT, body FRD, calibrated; NaN rows where the magnetometer had no fresh reading."""
    quat_ned: np.ndarray
    """(N, 4) truth, body FRD -> NED (true north)."""
    position_ned_m: np.ndarray
    field: MagneticField


def simulate(
    scenario: str,
    duration_s: float,
    rate_hz: float = SIM_RATE_HZ,
    errors: SensorErrors = DEFAULT_DEVICE_ERRORS,
    field: MagneticField = DEFAULT_FIELD,
    seed: int = 0,
) -> SimRun:
    """Samples as the bridge would see them after units and calibration, with the truth."""
    model = Mpu9250Model(errors, DEFAULT_SIM_INFO, field=field, seed=seed)
    imu = SimulatedImu(create_scenario(scenario, seed=seed), model, rate_hz=rate_hz)
    units = UnitConverter()
    units.set_device_info(imu.info)
    calibrator = Calibrator(sim_calibration(errors, model.board_orientation))
    n = max(1, round(duration_s * rate_hz))
    dt = 1.0 / rate_hz
    t = np.empty(n)
    gyr, acc = np.empty((n, 3)), np.empty((n, 3))
    mag = np.full((n, 3), np.nan)
    quat = np.empty((n, 4))
    pos = np.empty((n, 3))
    for i in range(n):
        raw, truth = imu.next_sample()
        sample = calibrator.apply(units.convert(raw, truth.time_s, dt))
        t[i] = truth.time_s
        gyr[i] = sample.gyro_rads
        acc[i] = sample.accel_mps2
        if sample.mag_ut is not None:
            mag[i] = sample.mag_ut
        quat[i] = truth.quaternion
        pos[i] = truth.position_m
    return SimRun(scenario, rate_hz, t, gyr, acc, mag, quat, pos, field)


@dataclass(frozen=True)
class SimResult:
    scenario: str
    estimator: str
    rmse: broad.Rmse
    final_drift_m: float
    rms_position_m: float
    has_position: bool = False
    note: str = ""


def _ours_for_sim(name: str, run: SimRun) -> tuple[peers.OurEstimator, bool]:
    """Our estimator with the field's declination; (adapter, reports true north)."""
    declination = math.radians(run.field.declination_deg)
    try:
        return peers.OurEstimator(
            name, run.rate_hz, True, record_position=True, declination_rad=declination
        ), True
    except (TypeError, ValueError):
        return peers.OurEstimator(name, run.rate_hz, True, record_position=True), False


def run_sim(run: SimRun, estimators: Sequence[str], peer_names: Sequence[str]) -> list[SimResult]:
    truth_enu = broad.ned_to_enu(run.quat_ned)
    settled = run.time_s >= run.time_s[0] + SETTLE_S
    to_true_north = broad.yaw_quaternion(-math.radians(run.field.declination_deg))
    results = []
    for name in estimators:
        adapter, true_north = _ours_for_sim(name, run)
        out = adapter.run(run.gyr, run.acc, run.mag)
        q = out.quat_enu if true_north else broad.quat_multiply(to_true_north, out.quat_enu)
        drift = rms = math.nan
        # Every estimator of ours reports a NED position (the Estimator interface); peers do not.
        with_position = out.position_ned_m is not None
        if with_position:
            err = out.position_ned_m - run.position_ned_m
            drift = float(np.linalg.norm(err[-1]))
            rms = float(np.sqrt(np.mean(np.sum(err * err, axis=1))))
        note = "" if true_north else "no declination setting: rotated like a peer"
        results.append(
            SimResult(
                run.scenario,
                name,
                broad.rmse(q, truth_enu, settled),
                drift,
                rms,
                with_position,
                note,
            )
        )
    for name in peer_names:
        out = peers.make(name, run.rate_hz, True).run(run.gyr, run.acc, run.mag)
        q = broad.quat_multiply(to_true_north, out.quat_enu)
        results.append(
            SimResult(run.scenario, name, broad.rmse(q, truth_enu, settled), math.nan, math.nan)
        )
    return results


def sim_table(results: Sequence[SimResult], duration_s: float, notes: Sequence[str]) -> Table:
    rows = []
    extra = list(notes)
    for r in results:
        pos = r.has_position
        rows.append(
            [
                r.scenario,
                r.estimator,
                _fmt(r.rmse.total_deg),
                _fmt(r.rmse.heading_deg),
                _fmt(r.rmse.inclination_deg),
                _fmt(r.final_drift_m) if pos else "-",
                _fmt(r.rms_position_m) if pos else "-",
            ]
        )
        if r.note:
            extra.append(f"{r.scenario} {r.estimator}: {r.note}")
    return Table(
        f"Simulator: {duration_s:g} s per scenario at {SIM_RATE_HZ:g} Hz, default MPU-9250 errors "
        f"(seed 0), accel/mag calibrated, gyro bias not; attitude RMSE in deg after {SETTLE_S:g} s",
        ["scenario", "estimator", "total", "heading", "incl", "drift m", "RMS pos m"],
        rows,
        extra,
    )


# --- targets -------------------------------------------------------------------------------------

TARGET_ESTIMATOR = "ekf"
"""The estimator the targets are about (the bridge's default)."""
REFERENCE_PEER = "vqf"
SPEED_PEER = "madgwick"
SPEED_FACTOR = 3.0
"""Streaming cost target: at most 1/SPEED_FACTOR of the SPEED_PEER's, same run."""
TUMBLE_MAX_DEG = 1.0
STILL_MAX_DRIFT_M = 0.05
STILL_DRIFT_SECONDS = 60.0


def _verdict(value: float, limit: float, strict: bool = False) -> str:
    if not (math.isfinite(value) and math.isfinite(limit)):
        return "not measured"
    ok = value < limit if strict else value <= limit
    return "met" if ok else "MISSED"


def targets_table(
    summary: dict[str, BroadSummary] | None,
    sim_results: Sequence[SimResult] | None,
    sim_duration_s: float,
    broad_skipped: str,
) -> Table:
    """The issue's targets for ``TARGET_ESTIMATOR``, each against its limit from the same run;
    a target whose inputs this run did not produce says why instead of a verdict."""
    rows: list[list[str]] = []
    me = TARGET_ESTIMATOR

    def missing(what: str) -> list[str]:
        return ["-", "-", f"not measured: {what}"]

    broad_targets = (
        (f"BROAD mean 9D total <= {REFERENCE_PEER}'s", "total_deg", REFERENCE_PEER, 1.0, 3),
        (
            f"BROAD mean 9D inclination <= {REFERENCE_PEER}'s",
            "inclination_deg",
            REFERENCE_PEER,
            1.0,
            3,
        ),
        (
            f"BROAD mean 6D inclination <= {REFERENCE_PEER}'s",
            "inclination_6d_deg",
            REFERENCE_PEER,
            1.0,
            3,
        ),
        (
            f"streaming cost 9D <= 1/{SPEED_FACTOR:g} of {SPEED_PEER}'s (us/sample)",
            "us_per_sample_9d",
            SPEED_PEER,
            1.0 / SPEED_FACTOR,
            1,
        ),
    )
    for label, field, peer, factor, digits in broad_targets:
        if summary is None:
            rows.append([label, *missing(broad_skipped)])
        elif me not in summary or peer not in summary:
            absent = me if me not in summary else peer
            rows.append([label, *missing(f"{absent} was not run")])
        else:
            value = getattr(summary[me], field)
            limit = factor * getattr(summary[peer], field)
            rows.append([label, _fmt(value, digits), _fmt(limit, digits), _verdict(value, limit)])

    def sim_row(
        label: str, scenario: str, limit: float, digits: int, pick: Callable[[SimResult], float]
    ) -> None:
        found = [r for r in sim_results or () if r.scenario == scenario and r.estimator == me]
        if not found:
            rows.append([label, *missing(f"scenario {scenario} with {me} was not run")])
            return
        value = float(pick(found[0]))
        rows.append([label, _fmt(value, digits), _fmt(limit, digits), _verdict(value, limit, True)])

    sim_row(
        f"simulator tumble attitude RMSE < {TUMBLE_MAX_DEG:g} deg",
        "tumble",
        TUMBLE_MAX_DEG,
        2,
        lambda r: r.rmse.total_deg,
    )
    sim_row(
        f"simulator still position drift < {STILL_MAX_DRIFT_M:g} m over {sim_duration_s:g} s",
        "still",
        STILL_MAX_DRIFT_M,
        3,
        lambda r: r.final_drift_m,
    )
    notes = []
    if sim_results and sim_duration_s != STILL_DRIFT_SECONDS:
        notes.append(
            f"The drift target is for {STILL_DRIFT_SECONDS:g} s; this run lasted "
            f"{sim_duration_s:g} s per scenario."
        )
    return Table(
        f"Targets for {me} (limits from this same run)",
        ["target", "measured", "limit", "verdict"],
        rows,
        notes,
        left_columns=1,
    )


# --- command line --------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description="Attitude accuracy on BROAD and on the simulator, ours beside the peers.",
    )
    parser.add_argument(
        "--broad",
        type=Path,
        help=f"folder of BROAD .npz trials (default {DEFAULT_BROAD} if it exists, else skipped)",
    )
    parser.add_argument("--no-broad", action="store_true", help="skip the BROAD part")
    parser.add_argument(
        "--quick", action="store_true", help="BROAD: only the first 20 %% of each trial"
    )
    parser.add_argument(
        "--sim",
        help=f"simulator scenarios, comma-separated, or {NONE} (default: {', '.join(SCENARIOS)})",
    )
    parser.add_argument(
        "--sim-duration",
        type=float,
        default=DEFAULT_SIM_DURATION_S,
        metavar="S",
        help="seconds per scenario (default %(default)g)",
    )
    parser.add_argument(
        "--estimators",
        help=f"our estimators, comma-separated, or {NONE} (default: all registered)",
    )
    parser.add_argument(
        "--peers",
        help=f"peers, comma-separated, or {NONE} (default: {', '.join(peers.PEER_NAMES)})",
    )
    parser.add_argument("--markdown", action="store_true", help="print the tables as Markdown")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        estimators = _parse_list(args.estimators, estimator_names(), "estimator(s)")
        wanted_peers = _parse_list(args.peers, peers.PEER_NAMES, "peer(s)")
        scenarios = _parse_list(args.sim, list(SCENARIOS), "scenario(s)")
    except ValueError as exc:
        parser.error(str(exc))
    if not (math.isfinite(args.sim_duration) and args.sim_duration > 0):
        parser.error(
            f"--sim-duration must be a positive number of seconds, got {args.sim_duration}"
        )
    peer_names, peer_notes = _available_peers(wanted_peers)

    if args.no_broad and args.broad is not None:
        parser.error("--broad and --no-broad exclude each other")
    folder = args.broad
    if folder is None and not args.no_broad and DEFAULT_BROAD.is_dir():
        folder = DEFAULT_BROAD
    tables: list[Table] = []
    summary: dict[str, BroadSummary] | None = None
    broad_skipped = "BROAD was skipped (--no-broad)"
    sim_results: list[SimResult] | None = None
    if folder is not None:
        try:
            trials = broad.load_trials(folder)
        except (FileNotFoundError, ValueError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        if args.quick:
            trials = [t.head(QUICK_FRACTION) for t in trials]
        print(
            f"BROAD: {len(trials)} trials from {folder}"
            + (f" (quick: first {QUICK_FRACTION:.0%} of each)" if args.quick else ""),
            file=sys.stderr,
        )
        results = run_broad(trials, estimators, peer_names)
        summary = broad_summary(results)
        tables += broad_tables(results, summary, peer_notes)
    elif not args.no_broad:
        broad_skipped = f"no BROAD data (give --broad; get {broad.WHERE_TO_GET})"
        print(
            f"BROAD: no data at {DEFAULT_BROAD} and no --broad given; simulator only "
            f"(get {broad.WHERE_TO_GET})",
            file=sys.stderr,
        )
    if scenarios:
        sim_results = []
        for name in scenarios:
            print(f"  simulator {name} ({args.sim_duration:g} s)", file=sys.stderr)
            run = simulate(name, args.sim_duration)
            sim_results += run_sim(run, estimators, peer_names)
        tables.append(sim_table(sim_results, args.sim_duration, peer_notes))
    targets = targets_table(summary, sim_results, args.sim_duration, broad_skipped)
    if args.quick and summary is not None:
        targets.notes.append("--quick: the BROAD targets are for whole trials; these are not.")
    tables.append(targets)
    for i, table in enumerate(tables):
        if i:
            print()
        print(render(table, args.markdown), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
