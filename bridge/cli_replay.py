"""``imu-bridge replay CAPTURE``: a capture through the same pipeline as a live run, offline.

The settings are the config file's (``--config``) with the same overrides as ``imu-bridge run``
(estimator, board orientation, declination, wire format, MAVLink ids) and the calibration
file's calibration (``--calibration``); nothing is written back to either. The replay writes
the CSV of estimates (``--csv``) and/or a MAVLink tlog (``--tlog``); ``--out`` also sends
MAVLink while replaying, as a live run does (with ``--realtime``, at the recorded pace).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

from bridge import cli_checks as checks
from bridge.cli_run import EXIT_FAILURE, EXIT_USAGE, _settings, _setup_logging
from bridge.estimate_plot import INSTALL_HINT

log = logging.getLogger("imu-bridge")

REPLAY_EPILOG = """\
examples:
  imu-bridge replay run.cap --csv ekf.csv                         as fast as the CPU allows
  imu-bridge replay run.cap --estimator report2015 --csv report.csv
  imu-bridge replay run.cap --calibration my-calibration.toml --tlog replay.tlog
  imu-bridge replay run.cap --realtime --out udpout:127.0.0.1:14550   watch it in a ground station
  imu-bridge replay --compare ekf.csv report.csv --plot compare.png  how two estimates differ

The CSV has one row per estimator update: time_s (device clock, as time_boot_ms), the body->NED
quaternion qw..qz, roll/pitch/yaw in degrees, NED position x_m..z_m and velocity vx..vz_mps, and
the estimator's flags. Two replays with the same settings write byte-identical files.
"""


def add_replay_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from bridge.fusion.interface import estimator_names

    replay = sub.add_parser(
        "replay",
        help="run a capture through the bridge offline, far faster than real time",
        description="Run a capture made with `imu-bridge run --record` through the same "
        "pipeline as a live run: as fast as the CPU allows, or at real time with --realtime. "
        "Writes the estimates as CSV and/or a MAVLink tlog.",
        epilog=REPLAY_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    replay.set_defaults(sim=None)  # what the run command's settings helper asks
    replay.add_argument(
        "capture",
        type=checks.existing_file,
        metavar="CAPTURE",
        nargs="?",
        help="capture file to replay (not with --compare)",
    )
    cmp = replay.add_argument_group("comparing two replays")
    cmp.add_argument(
        "--compare",
        nargs=2,
        type=checks.existing_file,
        metavar=("A.csv", "B.csv"),
        help="print how the estimates of B.csv differ from A.csv's (both written by --csv) "
        "instead of replaying a capture",
    )
    cmp.add_argument(
        "--plot",
        type=checks.output_file,
        metavar="FILE.png",
        help=f"with --compare, also draw both estimates and their difference ({INSTALL_HINT})",
    )
    out = replay.add_argument_group("outputs")
    out.add_argument(
        "--csv", type=checks.output_file, metavar="FILE", help="write the estimates to FILE (CSV)"
    )
    out.add_argument(
        "--tlog",
        type=checks.output_file,
        metavar="FILE",
        help="write the MAVLink sent and received to FILE",
    )
    out.add_argument(
        "--out",
        action="append",
        type=checks.connection_string,
        metavar="URL",
        help="also send MAVLink to this pymavlink connection string, repeatable (default: none)",
    )
    out.add_argument(
        "--realtime",
        action="store_true",
        help="pace the replay to the recorded times, like a live run (default: as fast as "
        "possible)",
    )
    out.add_argument(
        "--no-progress", action="store_true", help="no progress line, even on a terminal"
    )
    est = replay.add_argument_group("settings (as for imu-bridge run)")
    est.add_argument(
        "--estimator", default=None, choices=estimator_names(), help="fusion algorithm (ekf)"
    )
    est.add_argument(
        "--format",
        choices=("auto", "binary", "text"),
        default=None,
        help="wire format of the capture (default: auto-detect)",
    )
    est.add_argument(
        "--board-orientation",
        type=checks.board_orientation,
        default=None,
        metavar="ROTATION",
        help="ArduPilot rotation from IMU axes to vehicle axes, a name or AHRS_ORIENTATION "
        "number (default: the config's)",
    )
    est.add_argument(
        "--declination",
        type=checks.float_in(-180.0, 180.0, "deg"),
        default=None,
        metavar="DEG",
        help="magnetic declination in degrees, east positive (default: the config's)",
    )
    est.add_argument(
        "--system-id", type=checks.int_in(1, 255), default=None, help="MAVLink system id (1)"
    )
    est.add_argument(
        "--component-id",
        type=checks.int_in(1, 255),
        default=None,
        help="MAVLink component id (1)",
    )
    est.add_argument(
        "--config",
        type=checks.existing_file,
        metavar="FILE",
        help="config file (default: the user config folder's)",
    )
    est.add_argument(
        "--calibration",
        type=checks.existing_file,
        metavar="FILE",
        help="calibration file to apply (default: the config's, else the user config "
        "folder's); only read",
    )
    replay.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    replay.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")


def cmd_replay(args: argparse.Namespace) -> int:
    from bridge.calibration.store import CalibrationFileError
    from bridge.config import ConfigError
    from bridge.mavlink.endpoint import EndpointError
    from bridge.replay import ReplaySettings, run_replay
    from bridge.settings_store import SettingsStore
    from bridge.sources.base import SourceError

    _setup_logging(args.verbose, args.quiet)
    if args.compare is not None or args.capture is None:
        return _cmd_compare(args)
    if args.plot is not None:
        print(
            "imu-bridge: --plot draws a comparison: give it with --compare A.csv B.csv",
            file=sys.stderr,
        )
        return EXIT_USAGE
    if args.csv is None and args.tlog is None and not args.out:
        print(
            "imu-bridge: replay writes nothing: give --csv FILE, --tlog FILE and/or --out URL",
            file=sys.stderr,
        )
        return EXIT_USAGE
    try:
        store = SettingsStore.open(args.config, args.calibration)
    except (ConfigError, CalibrationFileError) as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    outputs = tuple(args.out) if args.out else ()
    if outputs and not args.realtime:
        log.warning(
            "replaying as fast as possible to %s: a ground station will drop most messages; "
            "add --realtime to watch the replay",
            ", ".join(outputs),
        )
    try:
        settings = _settings(args, store, outputs)
    except ValueError as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_USAGE
    replay = ReplaySettings(
        capture=args.capture,
        realtime=args.realtime,
        csv_path=args.csv,
        tlog_path=args.tlog,
        outputs=outputs,
        progress=False if args.no_progress else None,
    )
    try:
        with _stop_on_signals() as stop:
            result = run_replay(replay, settings, stop=stop)
    except (SourceError, EndpointError, OSError) as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    print(result.summary(), file=sys.stderr)
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    """``--compare A B [--plot FILE]``: the summary on stdout, the plot if asked."""
    from bridge.estimate_compare import EstimateCompareError, compare_rows
    from bridge.estimate_csv import EstimateCsvError, read_estimate_csv
    from bridge.estimate_plot import PlotUnavailableError, plot_comparison

    if args.compare is None:
        print(
            "imu-bridge: replay needs a CAPTURE to replay, or --compare A.csv B.csv",
            file=sys.stderr,
        )
        return EXIT_USAGE
    if args.capture is not None:
        print(
            f"imu-bridge: give either a CAPTURE ({args.capture}) or --compare A.csv B.csv, "
            "not both",
            file=sys.stderr,
        )
        return EXIT_USAGE
    replay_only = [
        flag
        for flag, value in (
            ("--csv", args.csv),
            ("--tlog", args.tlog),
            ("--out", args.out),
            ("--realtime", args.realtime or None),
        )
        if value is not None
    ]
    if replay_only:
        print(
            f"imu-bridge: {', '.join(replay_only)} replay a capture; --compare only reads "
            "two CSVs (and draws them with --plot)",
            file=sys.stderr,
        )
        return EXIT_USAGE
    path_a, path_b = args.compare
    try:
        rows_a = read_estimate_csv(path_a)
        rows_b = read_estimate_csv(path_b)
        comparison = compare_rows(rows_a, rows_b)
    except FileNotFoundError as exc:
        print(f"imu-bridge: estimate CSV {exc.filename} not found", file=sys.stderr)
        return EXIT_FAILURE
    except (EstimateCsvError, EstimateCompareError, OSError) as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    print(comparison.summary(path_a, path_b))
    if args.plot is not None:
        try:
            plot_comparison(comparison, args.plot, Path(path_a).name, Path(path_b).name)
        except (PlotUnavailableError, OSError) as exc:
            print(f"imu-bridge: {exc}", file=sys.stderr)
            return EXIT_FAILURE
        print(f"plot written to {args.plot}")
    return 0


@contextlib.contextmanager
def _stop_on_signals() -> Iterator[threading.Event]:
    """An event SIGINT/SIGTERM set while the block runs, so Ctrl-C ends a replay cleanly with
    its files closed; the previous handlers come back afterwards."""
    stop = threading.Event()

    def _stop(signum: int, frame: object) -> None:
        stop.set()

    previous_int = signal.signal(signal.SIGINT, _stop)
    previous_term = signal.signal(signal.SIGTERM, _stop)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, previous_int)
        signal.signal(signal.SIGTERM, previous_term)
