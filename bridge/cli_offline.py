"""``imu-bridge estimate FILE`` and ``imu-bridge calibrate KIND --capture FILE``: offline work on
recorded data.

``estimate`` runs any estimator over a BROAD trial (``.npz``) or a sensor CSV (``.csv``, header
``bridge.offline_data.SENSOR_CSV_HEADER``), writes the estimates as a replay's CSV (``--csv``)
and, with ``--truth`` on a BROAD trial, prints the RMSE against the optical reference with the
dataset's metric, as ``bench/accuracy.py`` scores it. The estimator runs with its default
settings (declination 0 unless ``--declination``: BROAD's truth references magnetic north) and
the calibration of ``--calibration`` if given; no config file is read.

``calibrate --capture`` runs the live calibration session over a capture (``bridge.calibration
.offline``) and prints its message and the resulting calibration set; ``--save`` puts it in
force in a calibration file as a new version.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from typing import TYPE_CHECKING

from bridge import cli_checks as checks

if TYPE_CHECKING:
    from bridge.settings import PipelineSettings

EXIT_FAILURE = 1
EXIT_USAGE = 2

ESTIMATE_EPILOG = """\
examples:
  imu-bridge estimate trial.npz --truth                    a BROAD trial against its reference
  imu-bridge estimate trial.npz --estimator report2015 --csv report.csv --truth
  imu-bridge estimate sensors.csv --csv estimates.csv

A sensor CSV starts with the header line
  time_s,gx_rads,gy_rads,gz_rads,ax_mps2,ay_mps2,az_mps2,mx_ut,my_ut,mz_ut
then one row per sample: time in seconds, gyro rad/s, specific force m/s^2 (0, 0, -9.81 when
level and still), magnetometer uT, body frame FRD (x forward, y right, z down). Leave mx..mz
empty where a sample has no magnetometer reading. The output CSV is a replay's (see `imu-bridge
replay --help`). A BROAD trial's sensor frame is used as the body frame as it is.
"""


def add_offline_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from bridge.fusion.interface import DEFAULT_ESTIMATOR, estimator_names

    est = sub.add_parser(
        "estimate",
        help="run an estimator over recorded data (a BROAD .npz trial or a sensor CSV)",
        description="Run an estimator over recorded sensor data from elsewhere: a BROAD trial "
        "(.npz) or a CSV of sensor values (.csv). Writes the estimates as CSV; with --truth on "
        "a BROAD trial prints the attitude RMSE against the optical reference.",
        epilog=ESTIMATE_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    est.add_argument(
        "file",
        type=checks.recorded_data_file,
        metavar="FILE",
        help="a BROAD trial (.npz) or a sensor CSV (.csv)",
    )
    est.add_argument(
        "--estimator",
        default=DEFAULT_ESTIMATOR,
        choices=estimator_names(),
        help=f"fusion algorithm ({DEFAULT_ESTIMATOR})",
    )
    est.add_argument(
        "--csv", type=checks.output_file, metavar="OUT", help="write the estimates to OUT (CSV)"
    )
    est.add_argument(
        "--truth",
        action="store_true",
        help="BROAD: print the RMSE (total, heading, inclination) against the optical truth",
    )
    est.add_argument(
        "--declination",
        type=checks.float_in(-180.0, 180.0, "deg"),
        default=0.0,
        metavar="DEG",
        help="magnetic declination in degrees, east positive (default 0: magnetic north)",
    )
    est.add_argument(
        "--calibration",
        type=checks.existing_file,
        metavar="FILE",
        help="calibration file to apply first",
    )


def add_capture_arguments(cal: argparse.ArgumentParser) -> None:
    """``calibrate``'s offline options (the parser is ``bridge.cli_remote``'s)."""
    group = cal.add_argument_group("offline, from a recording")
    group.add_argument(
        "--capture",
        type=checks.existing_file,
        metavar="FILE",
        help="calibrate from a capture (imu-bridge run --record) instead of a running bridge: "
        "the same session, steps confirmed once the device rests in a new orientation",
    )
    group.add_argument(
        "--save",
        type=checks.output_file,
        metavar="CALIBRATION.toml",
        help="with --capture: put the result in force in this calibration file (a new version)",
    )
    group.add_argument(
        "--start",
        type=checks.non_negative_seconds,
        default=0.0,
        metavar="S",
        help="with --capture: start the calibration S seconds into the recording (0)",
    )


def cmd_estimate(args: argparse.Namespace) -> int:
    from bridge.calibration import store
    from bridge.offline_data import OfflineDataError, read_recorded
    from bridge.offline_estimate import run_estimator, write_estimates
    from bridge.settings import DEFAULT_PIPELINE_SETTINGS

    try:
        data = read_recorded(args.file)
        settings = dataclasses.replace(DEFAULT_PIPELINE_SETTINGS, estimator=args.estimator)
        settings = _with_declination(settings, math.radians(args.declination))
        if args.calibration:
            settings = dataclasses.replace(settings, calibration=store.load(args.calibration))
    except (OfflineDataError, store.CalibrationFileError, OSError) as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    if args.truth and data.truth_enu is None:
        print(f"imu-bridge: --truth needs a BROAD trial; {args.file} has no reference",
              file=sys.stderr)  # fmt: skip
        return EXIT_USAGE
    for note in data.notes:
        print(f"imu-bridge: {args.file}: {note}", file=sys.stderr)
    run = run_estimator(data.samples, settings, data.rate_hz)
    print(
        f"{data.name}: {len(data.samples)} samples at {data.rate_hz:.6g} Hz through "
        f"{args.estimator}"
    )
    if args.csv:
        try:
            rows = write_estimates(run, args.csv)
        except OSError as exc:
            print(f"imu-bridge: cannot write {args.csv}: {exc}", file=sys.stderr)
            return EXIT_FAILURE
        print(f"wrote {rows} estimates to {args.csv}")
    if args.truth:
        assert data.truth_enu is not None
        r = run.rmse_against(data.truth_enu, data.movement)
        print(
            f"RMSE vs optical truth over the movement phases (deg): total {_fmt(r.total_deg)}, "
            f"heading {_fmt(r.heading_deg)}, inclination {_fmt(r.inclination_deg)}"
        )
    return 0


def _fmt(value: float) -> str:
    return "nan (no scored sample)" if not math.isfinite(value) else f"{value:.2f}"


def _with_declination(settings: PipelineSettings, declination_rad: float) -> PipelineSettings:
    """``settings`` with the running estimator's declination set (when it has one)."""
    name = settings.estimator
    inner = getattr(settings, name)
    if not hasattr(inner, "declination_rad"):
        return settings
    return dataclasses.replace(
        settings, **{name: dataclasses.replace(inner, declination_rad=declination_rad)}
    )


def cmd_calibrate_capture(args: argparse.Namespace) -> int:
    """``imu-bridge calibrate KIND --capture FILE [--save FILE]``."""
    from pathlib import Path

    from bridge.calibration import store
    from bridge.calibration.model import IDENTITY_CALIBRATION
    from bridge.calibration.offline import calibrate_offline, describe
    from bridge.mavlink.ground_calibration import KINDS
    from bridge.offline_data import capture_samples
    from bridge.records import CalibrationKind
    from bridge.sources.base import SourceError

    if args.kind not in KINDS:
        print(f"imu-bridge: {args.kind} cannot run from a capture", file=sys.stderr)
        return EXIT_USAGE
    kind = CalibrationKind(args.kind)
    try:
        current = IDENTITY_CALIBRATION
        if args.save and Path(args.save).exists():
            current = store.load(args.save)
        outcome = calibrate_offline(
            capture_samples(args.capture), kind, current, turns=args.turns, start_s=args.start
        )
    except (SourceError, store.CalibrationFileError, OSError) as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    for t in outcome.confirmations:
        print(f"confirmed a step at {t:.2f} s")
    print(outcome.summary)
    result = outcome.result
    if not outcome.ok or result is None:
        return EXIT_FAILURE
    for line in describe(result):
        print(line)
    if args.save:
        try:
            history = store.save(result, args.save, kind)
        except (store.CalibrationFileError, OSError) as exc:
            print(f"imu-bridge: calibration not saved: {exc}", file=sys.stderr)
            return EXIT_FAILURE
        print(f"saved to {args.save} as version {history.current_version}")
    return 0
