"""``imu-bridge run``: the settings from the config file and the command line, the source, the
simulated operator, and the pipeline until stopped.

Settings come from the config file (``--config``, else the platformdirs user config folder) and
every flag the user gave overrides its value for this run without being written back. The
calibration is the calibration file's (``--calibration``, else the config's or the default
location); a simulated device keeps its own file beside it, and at its first start it is
calibrated once by the simulated operator with the project's own routines, so the first run
shows a calibrated device, as a user's device is after its first calibration.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import logging
import math
import signal
import socket
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from bridge import cli_checks as checks

if TYPE_CHECKING:
    from bridge.pipeline import Pipeline
    from bridge.recording import RunRecording
    from bridge.settings import PipelineSettings
    from bridge.settings_store import SettingsStore
    from bridge.sim.motion import TruthState
    from bridge.source_factory import SourceSettings

log = logging.getLogger("imu-bridge")

EXIT_USAGE = 2
EXIT_FAILURE = 1
DEFAULT_OUTPUTS = ("udpout:127.0.0.1:14550",)
DEFAULT_SCENARIO = "handheld"
SIM_CALIBRATION_NAME = "calibration-simulator.toml"
"""The simulated device's calibration file, beside the user's (a real device's) one."""

RUN_EPILOG = """\
examples:
  imu-bridge run --sim                              simulated IMU, MAVLink to 127.0.0.1:14550
  imu-bridge run --sim --sim-scenario smr-square --sim-truth truth.csv --duration 60
  imu-bridge run --sim firmware                     the real firmware in simavr (imu-bridge
                                                    firmware build, once)
  imu-bridge run --port /dev/ttyUSB0                an Arduino Nano running firmware/imu_bridge
  imu-bridge run --port /dev/ttyUSB0 --format text --baud 115200     the 2015 report's firmware
  imu-bridge run --sim --out udpout:127.0.0.1:14550 --out udpin:127.0.0.1:14551

Point QGroundControl, Mission Planner or MAVProxy (mavproxy.py --master=udpin:127.0.0.1:14550)
at UDP port 14550. Messages: HEARTBEAT, SYS_STATUS, RAW_IMU, SCALED_IMU, HIGHRES_IMU, ATTITUDE,
ATTITUDE_QUATERNION, LOCAL_POSITION_NED, ODOMETRY, and NAMED_VALUE_INT EST_FLAGS (the estimator's
state bits); rates settable with SET_MESSAGE_INTERVAL and as parameters. Parameters, including
the calibration under ArduPilot's names, are served by the parameter protocol and saved in the
config and calibration files; calibrations run as ArduPilot's do (imu-bridge calibrate --help).
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN with param1=1 resets the estimator (position and heading).
"""


def add_run_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from bridge.fusion.interface import estimator_names
    from bridge.recording import DEFAULT_MAX_FILE_BYTES
    from bridge.sim.device import MAX_SET_RATE_HZ, MIN_SET_RATE_HZ
    from bridge.sim.scenarios import SCENARIOS

    run = sub.add_parser(
        "run",
        help="read the IMU and publish MAVLink",
        description="Read IMU frames from a serial port, a capture or the built-in simulator, "
        "fuse them and publish MAVLink. Settings come from the config file; flags override "
        "them for this run.",
        epilog=RUN_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = run.add_argument_group("source (exactly one)")
    which = src.add_mutually_exclusive_group(required=True)
    which.add_argument(
        "--port",
        type=checks.serial_device,
        metavar="DEV",
        help="serial device of the Arduino, e.g. /dev/ttyUSB0",
    )
    which.add_argument(
        "--sim",
        nargs="?",
        const="python",
        choices=("python", "firmware"),
        metavar="KIND",
        help="simulated IMU on a pty: python (the default) is the built-in simulated Arduino; "
        "firmware runs the real firmware in simavr on a virtual MPU-9250 (build it first with "
        "`imu-bridge firmware build`)",
    )
    which.add_argument(
        "--capture",
        type=checks.existing_file,
        metavar="FILE",
        help="replay a .capture file made with --record, at real time",
    )
    src.add_argument(
        "--baud",
        type=checks.baud_rate,
        default=None,
        help="serial baud rate (default 500000; 115200 for text; "
        f"{checks.STANDARD_BAUDS[0]}..{checks.STANDARD_BAUDS[-1]})",
    )
    src.add_argument(
        "--format",
        choices=("auto", "binary", "text"),
        default=None,
        help="wire format: binary (COBS packets), text (the 2015 report's lines) or auto-detect "
        "(the default)",
    )
    rec = run.add_argument_group("recording")
    rec.add_argument(
        "--record",
        type=checks.record_folder,
        metavar="DIR",
        help="record the run in the folder DIR (created if missing): the raw device bytes "
        "(imu-bridge-YYYYmmdd-HHMMSS.capture, replayed with --capture FILE) and every MAVLink "
        "packet sent and received (the same name .tlog, for mavlogdump.py and ground "
        "stations' log viewers); flushed every second",
    )
    rec.add_argument(
        "--record-max-mb",
        type=checks.record_megabytes,
        default=DEFAULT_MAX_FILE_BYTES / 1e6,
        metavar="MB",
        help="continue each recorded file in a numbered one (NAME-1.tlog, ...) past MB "
        f"megabytes (default {DEFAULT_MAX_FILE_BYTES / 1e6:g}; 0: never)",
    )
    sim = run.add_argument_group("simulator")
    sim.add_argument(
        "--sim-scenario",
        default=DEFAULT_SCENARIO,
        choices=sorted(SCENARIOS),
        help=f"motion to simulate (default {DEFAULT_SCENARIO}): "
        + "; ".join(f"{k}: {v}" for k, v in sorted(SCENARIOS.items())),
    )
    sim.add_argument(
        "--sim-truth",
        type=checks.output_file,
        metavar="FILE",
        help="write the ground truth to FILE.csv",
    )
    sim.add_argument(
        "--sim-format", choices=("binary", "text"), default="binary", help="simulated wire format"
    )
    sim.add_argument(
        "--sim-rate",
        type=checks.float_in(MIN_SET_RATE_HZ, MAX_SET_RATE_HZ, "Hz"),
        default=200.0,
        help=f"sample rate in Hz (200; {MIN_SET_RATE_HZ}..{MAX_SET_RATE_HZ}, as the firmware)",
    )
    sim.add_argument(
        "--sim-seed",
        type=checks.seed,
        default=0,
        help=f"random seed of the simulated device (0; 0..{checks.SEED_MAX})",
    )
    sim.add_argument(
        "--sim-confirm",
        choices=("qgc", "mavproxy", "missionplanner"),
        default=None,
        help="the simulated person also confirms each calibration step, as that ground station "
        "does (default: it only moves the device; a ground station or `imu-bridge calibrate` "
        "confirms)",
    )
    sim.add_argument(
        "--no-sim-operator",
        action="store_true",
        help="no simulated person: the simulated device follows its scenario only",
    )
    sim.add_argument(
        "--no-first-calibration",
        action="store_true",
        help="do not calibrate a never-calibrated simulated device at start",
    )
    out = run.add_argument_group("MAVLink")
    out.add_argument(
        "--out",
        action="append",
        type=checks.connection_string,
        metavar="URL",
        help="pymavlink connection string, repeatable (default udpout:127.0.0.1:14550); "
        "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial device",
    )
    out.add_argument(
        "--system-id", type=checks.int_in(1, 255), default=None, help="MAVLink system id (1)"
    )
    out.add_argument(
        "--component-id",
        type=checks.int_in(1, 255),
        default=None,
        help="MAVLink component id (1; QGroundControl only shows component 1 as a vehicle; "
        "use 200, MAV_COMP_ID_IMU, beside an autopilot)",
    )
    checks.add_signing_key(
        out,
        "every packet sent is signed, and commands, parameter writes and calibrations are "
        "taken only when signed with it (default: the config's [endpoint] signing_key_file)",
    )
    est = run.add_argument_group("estimation and files")
    est.add_argument(
        "--estimator", default=None, choices=estimator_names(), help="fusion algorithm (ekf)"
    )
    est.add_argument(
        "--board-orientation",
        type=checks.board_orientation,
        default=None,
        metavar="ROTATION",
        help="ArduPilot rotation from IMU axes to vehicle axes, a name or AHRS_ORIENTATION "
        "number (default ROLL_180_YAW_90: IMU y forward, z up, as in the 2015 report)",
    )
    est.add_argument(
        "--declination",
        type=checks.float_in(-180.0, 180.0, "deg"),
        default=None,
        metavar="DEG",
        help="magnetic declination in degrees, east positive, so yaw is from true north "
        "(default: the config's, else 0; under --sim the simulated field's 4)",
    )
    est.add_argument(
        "--config",
        type=checks.existing_file,
        metavar="FILE",
        help="config file (default: the user config folder's)",
    )
    est.add_argument(
        "--calibration",
        type=checks.output_file,
        metavar="FILE",
        help="calibration file, read at start and written by calibrations (default: the "
        "config's, else the user config folder's; a simulated device has its own)",
    )
    run.add_argument(
        "--duration", type=checks.positive_seconds, metavar="S", help="stop cleanly after S seconds"
    )
    run.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    run.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")


class TruthWriter:
    """Writes simulator ground truth rows, stamped on the bridge clock like the MAVLink output."""

    COLUMNS = ("time_boot_ms", "qw", "qx", "qy", "qz", "x", "y", "z")

    def __init__(self, fh: TextIO) -> None:
        self._fh = fh
        self._writer = csv.writer(fh)
        self._writer.writerow(self.COLUMNS)
        self._lock = threading.Lock()

    def __call__(self, t_s: float, truth: TruthState) -> None:
        q = truth.quaternion
        p = truth.position_m
        row = [f"{t_s * 1000.0:.3f}", *(f"{v:.7f}" for v in q), *(f"{v:.5f}" for v in p)]
        with self._lock:
            self._writer.writerow(row)


def _setup_logging(verbose: bool, quiet: bool) -> None:
    level = logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(message)s")


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _source_settings(args: argparse.Namespace, operator_port: int | None) -> SourceSettings:
    from bridge.source_factory import SourceSettings

    return SourceSettings(
        port=args.port,
        capture=args.capture,
        sim=args.sim,
        fmt=args.format or "auto",
        baud=args.baud,
        sim_scenario=args.sim_scenario,
        sim_seed=args.sim_seed,
        sim_format=args.sim_format,
        sim_rate_hz=args.sim_rate,
        sim_operator_port=operator_port,
        sim_confirm=args.sim_confirm,
    )


def _recording(args: argparse.Namespace) -> RunRecording | None:
    """The run's recording under ``--record DIR`` (its folder created now), else None."""
    from bridge.recording import RecordingSettings, RunRecording

    if args.record is None:
        return None
    max_bytes = round(args.record_max_mb * 1e6) or None
    return RunRecording(RecordingSettings(Path(args.record), max_file_bytes=max_bytes))


def _open_store(args: argparse.Namespace) -> SettingsStore:
    from bridge.config import load_config
    from bridge.settings_store import SettingsStore

    calibration = args.calibration
    if calibration is None and args.sim:
        # Beside the calibration file a real device would use, never in it.
        calibration = load_config(args.config).calibration_path.with_name(SIM_CALIBRATION_NAME)
    store = SettingsStore.open(args.config, calibration)
    for problem in store.problems():
        log.warning("%s", problem)
    return store


def _settings(
    args: argparse.Namespace, store: SettingsStore, outputs: tuple[str, ...]
) -> PipelineSettings:
    from bridge.config import apply_overrides
    from bridge.sim.earth import DEFAULT_FIELD

    declination = args.declination
    if declination is None and args.sim and store.file_settings.ekf.declination_rad == 0.0:
        declination = DEFAULT_FIELD.declination_deg  # the simulated Earth's own field
    orientation = args.board_orientation  # a rotation name (checked while parsing)
    radians = None if declination is None else math.radians(declination)
    return apply_overrides(
        store.settings(),
        {
            "fmt": args.format,
            "estimator": args.estimator,
            "units.board_orientation": orientation,
            "ekf.declination_rad": radians,
            "report2015.declination_rad": radians,
            "endpoint.outputs": outputs or None,
            "endpoint.system_id": args.system_id,
            "endpoint.component_id": args.component_id,
            "endpoint.signing_key_file": getattr(args, "signing_key", None),
        },
    )


def _first_calibration(
    args: argparse.Namespace, store: SettingsStore, settings: PipelineSettings
) -> PipelineSettings:
    """A simulated device never calibrated is calibrated once, in simulated time, by the
    simulated person with the project's own routines; the result is saved like a user's."""
    from bridge.settings_store import SettingsWriteError
    from bridge.sim.first_start import (
        FirstStartError,
        FirstStartSettings,
        calibrate_simulated_device,
    )

    if not args.sim or args.no_first_calibration or store.history.current_version != 0:
        return settings
    log.info("calibrating the simulated device (first start: gyro, six positions, compass)")
    try:
        calibration = calibrate_simulated_device(
            FirstStartSettings(units=settings.units, seed=args.sim_seed)
        )
    except FirstStartError as exc:
        log.warning("first-start calibration of the simulated device failed: %s", exc)
        return settings
    try:
        history = store.apply_calibration(calibration, "first start")
        log.info("simulated device calibrated; saved to %s", store.calibration_path)
        calibration = history.calibration
    except (SettingsWriteError, ValueError) as exc:
        log.warning("simulated device calibrated, but not saved: %s", exc)
    return dataclasses.replace(settings, calibration=calibration)


def cmd_run(args: argparse.Namespace) -> int:
    from bridge.calibration.store import CalibrationFileError
    from bridge.clock import BridgeClock
    from bridge.config import ConfigError
    from bridge.mavlink.endpoint import EndpointError
    from bridge.pipeline import Pipeline
    from bridge.recording import RecordingError
    from bridge.run_report import print_summary, watch_recording
    from bridge.source_factory import open_source
    from bridge.sources.base import SourceError
    from bridge.status_line import StatusReporter

    _setup_logging(args.verbose, args.quiet)
    if args.sim_truth and not args.sim:
        print(
            "imu-bridge: --sim-truth needs --sim (only the simulator knows the truth)",
            file=sys.stderr,
        )
        return EXIT_USAGE
    operator_port = _free_udp_port() if args.sim and not args.no_sim_operator else None
    try:
        store = _open_store(args)
    except (ConfigError, CalibrationFileError) as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    try:
        source_settings = _source_settings(args, operator_port)
        outputs = tuple(args.out) if args.out else ()
        settings = _settings(args, store, outputs)
    except ValueError as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        recording = _recording(args)
    except ValueError as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except RecordingError as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    if recording is not None:
        source_settings = recording.source_settings(source_settings)
    if operator_port is not None:
        # The simulated person watches the bridge like a ground station would.
        endpoint = settings.endpoint
        outputs = (*endpoint.outputs, f"udpout:127.0.0.1:{operator_port}")
        settings = dataclasses.replace(
            settings, endpoint=dataclasses.replace(endpoint, outputs=outputs)
        )
    settings = _first_calibration(args, store, settings)

    clock = BridgeClock()
    with contextlib.ExitStack() as stack:
        try:
            sink = None
            if args.sim_truth:
                truth_fh = stack.enter_context(
                    Path(args.sim_truth).open("w", newline="", encoding="utf-8")
                )
                sink = TruthWriter(truth_fh)
            opened = stack.enter_context(open_source(source_settings, clock, sink))
            log.info("source: %s", opened.description)
            pipeline = Pipeline(opened.source, settings, clock=clock, store=store)
            if recording is not None:
                watch_recording(recording, opened.source, pipeline)
                tlog = stack.enter_context(recording.open_tlog())
                pipeline.endpoint.attach_tlog(tlog)
                log.info("%s", recording.describe())
            log.info("MAVLink out: %s", ", ".join(settings.endpoint.outputs))
            operator = () if operator_port is None else (f"udpout:127.0.0.1:{operator_port}",)
            with StatusReporter(
                pipeline, sys.stdout, enabled=not args.quiet, internal_outputs=operator
            ):
                _run_until_stopped(pipeline, args.duration)
        except (SourceError, EndpointError, OSError) as exc:
            print(f"imu-bridge: {exc}", file=sys.stderr)
            return EXIT_FAILURE
    print_summary(pipeline)
    return 0


def _run_until_stopped(pipeline: Pipeline, duration_s: float | None) -> None:
    """Run until ``duration_s`` has passed, the source ends, or SIGINT/SIGTERM."""
    stop = threading.Event()

    def _stop(signum: int, frame: object) -> None:
        stop.set()

    previous_int = signal.signal(signal.SIGINT, _stop)
    previous_term = signal.signal(signal.SIGTERM, _stop)
    try:
        pipeline.run(duration_s, stop)
    finally:
        signal.signal(signal.SIGINT, previous_int)
        signal.signal(signal.SIGTERM, previous_term)
