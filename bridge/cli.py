"""The ``imu-bridge`` command line.

imu-bridge run --sim                     a live MAVLink IMU on UDP 14550, no hardware needed
imu-bridge run --port /dev/ttyUSB0       the same from an Arduino with an MPU-9250
imu-bridge heading --deg                 ask a running bridge for the magnetic heading
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import logging
import math
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from bridge import __version__

if TYPE_CHECKING:
    from bridge.pipeline import Pipeline
    from bridge.sim.motion import TruthState
    from bridge.source_factory import SourceSettings

log = logging.getLogger("imu-bridge")

EXIT_USAGE = 2
EXIT_FAILURE = 1
DEFAULT_OUTPUTS = ("udpout:127.0.0.1:14550",)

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
state bits); rates settable with SET_MESSAGE_INTERVAL.
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN with param1=1 resets the estimator (position and heading).
"""

HEADING_EPILOG = """\
The bridge must have an output the command can listen on. With nothing else bound to UDP 14550
the defaults work. When a ground station holds 14550, give the bridge a second output, e.g.
  imu-bridge run --sim --out udpout:127.0.0.1:14550 --out udpin:127.0.0.1:14551
and ask it with
  imu-bridge heading --connect udpout:127.0.0.1:14551
"""


FIRMWARE_EPILOG = """\
The firmware used is, in this order: --repo or $IMU_BRIDGE_REPO (a checkout), the checkout this
program runs from, the current folder or one of its parents if it is a checkout, else the
sources installed with the package. Building needs (Debian/Ubuntu):
  apt-get install make gcc gcc-avr avr-libc binutils-avr arduino-core-avr simavr libsimavr-dev \\
    libelf-dev
Flash a Nano with `make -C "$(imu-bridge firmware where --source)" flash PORT=/dev/ttyUSB0`
(avrdude), or open imu_bridge/imu_bridge.ino in the Arduino IDE.
"""


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    from bridge.fusion.interface import DEFAULT_ESTIMATOR, estimator_names
    from bridge.rotations import DEFAULT_BOARD_ORIENTATION
    from bridge.sim.scenarios import SCENARIOS

    parser = argparse.ArgumentParser(
        prog="imu-bridge",
        description="Turn an MPU-9250 on an Arduino (or the built-in simulator) into a MAVLink "
        "IMU: calibrated sensor data and fused attitude, heading and position over UDP.",
    )
    parser.add_argument("--version", action="version", version=f"imu-bridge {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    run = sub.add_parser(
        "run",
        help="read the IMU and publish MAVLink",
        description="Read IMU frames from a serial port, a capture or the built-in simulator, "
        "fuse them and publish MAVLink.",
        epilog=RUN_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = run.add_argument_group("source (exactly one)")
    which = src.add_mutually_exclusive_group(required=True)
    which.add_argument(
        "--port", metavar="DEV", help="serial device of the Arduino, e.g. /dev/ttyUSB0"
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
    which.add_argument("--capture", metavar="FILE", help="replay a capture made with --record")
    src.add_argument(
        "--baud", type=int, default=None, help="serial baud rate (default 500000; 115200 for text)"
    )
    src.add_argument(
        "--format",
        choices=("auto", "binary", "text"),
        default="auto",
        help="wire format: binary (COBS packets), text (the 2015 report's lines) or auto-detect",
    )
    src.add_argument("--record", metavar="FILE", help="also record the raw device bytes to FILE")
    sim = run.add_argument_group("simulator")
    sim.add_argument(
        "--sim-scenario",
        default="tumble",
        choices=sorted(SCENARIOS),
        help="motion to simulate: " + "; ".join(f"{k}: {v}" for k, v in sorted(SCENARIOS.items())),
    )
    sim.add_argument("--sim-truth", metavar="FILE", help="write the ground truth to FILE.csv")
    sim.add_argument(
        "--sim-format", choices=("binary", "text"), default="binary", help="simulated wire format"
    )
    sim.add_argument("--sim-rate", type=float, default=200.0, help="sample rate in Hz (200)")
    sim.add_argument("--sim-seed", type=int, default=0, help="random seed of the simulated device")
    out = run.add_argument_group("MAVLink")
    out.add_argument(
        "--out",
        action="append",
        metavar="URL",
        help="pymavlink connection string, repeatable (default udpout:127.0.0.1:14550); "
        "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial device",
    )
    out.add_argument("--system-id", type=int, default=1, help="MAVLink system id (1)")
    out.add_argument(
        "--component-id",
        type=int,
        default=1,
        help="MAVLink component id (1; QGroundControl only shows component 1 as a vehicle; "
        "use 200, MAV_COMP_ID_IMU, beside an autopilot)",
    )
    est = run.add_argument_group("estimation")
    est.add_argument(
        "--estimator",
        default=DEFAULT_ESTIMATOR,
        choices=estimator_names(),
        help=f"fusion algorithm (default {DEFAULT_ESTIMATOR})",
    )
    est.add_argument(
        "--board-orientation",
        default=DEFAULT_BOARD_ORIENTATION,
        metavar="ROTATION",
        help="ArduPilot rotation from IMU axes to vehicle axes (default "
        f"{DEFAULT_BOARD_ORIENTATION}: IMU y forward, z up, as in the 2015 report)",
    )
    est.add_argument(
        "--declination",
        type=float,
        default=0.0,
        metavar="DEG",
        help="magnetic declination in degrees, east positive, so yaw is from true north",
    )
    est.add_argument("--calibration", metavar="FILE", help="calibration TOML file to apply")
    run.add_argument(
        "--duration", type=_positive_float, metavar="S", help="stop cleanly after S seconds"
    )
    run.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    run.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")

    heading = sub.add_parser(
        "heading",
        help="print the tilt-compensated magnetic heading of a running bridge",
        description="Ask a running bridge over MAVLink for the tilt-compensated magnetic "
        "heading (the 2015 report's `heading` command). Radians unless --deg.",
        epilog=HEADING_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    heading.add_argument("--deg", action="store_true", help="print degrees instead of radians")
    heading.add_argument(
        "--connect",
        default="udpin:127.0.0.1:14550",
        metavar="URL",
        help="where to reach the bridge (default udpin:127.0.0.1:14550)",
    )
    heading.add_argument("--timeout", type=_positive_float, default=5.0, help="seconds to wait")

    tui = sub.add_parser(
        "tui",
        help="live terminal monitor of a running bridge",
        description="A terminal UI that shows what a running bridge publishes (attitude, IMU, "
        "health, message rates, STATUSTEXT) and can reset its estimator. It is a MAVLink client "
        "like any ground station.",
        epilog=HEADING_EPILOG.replace("imu-bridge heading", "imu-bridge tui"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    tui.add_argument(
        "--connect",
        default="udpin:127.0.0.1:14550",
        metavar="URL",
        help="where to reach the bridge (default udpin:127.0.0.1:14550)",
    )
    firmware = sub.add_parser(
        "firmware",
        help="build the Arduino firmware and its simulation harness, or show where they are",
        description="The firmware sources ship with imu-bridge. `build` compiles the Arduino "
        "firmware and the simavr harness that `run --sim firmware` uses (inside a checkout, in "
        "its firmware/ folder; otherwise in the user cache folder). `where` prints the paths.",
        epilog=FIRMWARE_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    firmware.add_argument("action", choices=("build", "where"), help="what to do")
    firmware.add_argument(
        "--source", action="store_true", help="with where: print only the sources folder"
    )
    firmware.add_argument(
        "--repo", metavar="DIR", help="an imu-bridge checkout to use (default: see below)"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    if args.command == "run":
        return cmd_run(args)
    if args.command == "tui":
        return cmd_tui(args)
    if args.command == "firmware":
        return cmd_firmware(args)
    return cmd_heading(args)


def _setup_logging(verbose: bool, quiet: bool) -> None:
    level = logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(message)s")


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


def _source_settings(args: argparse.Namespace) -> SourceSettings:
    from bridge.source_factory import SourceSettings

    return SourceSettings(
        port=args.port,
        capture=args.capture,
        sim=args.sim,
        fmt=args.format,
        baud=args.baud,
        record=args.record,
        sim_scenario=args.sim_scenario,
        sim_seed=args.sim_seed,
        sim_format=args.sim_format,
        sim_rate_hz=args.sim_rate,
    )


def cmd_run(args: argparse.Namespace) -> int:
    from bridge.calibration.store import CalibrationFileError, load
    from bridge.clock import BridgeClock
    from bridge.fusion.ekf_settings import DEFAULT_EKF_SETTINGS
    from bridge.fusion.report2015 import DEFAULT_REPORT2015_SETTINGS
    from bridge.mavlink.endpoint import EndpointError, EndpointSettings
    from bridge.pipeline import Pipeline
    from bridge.rotations import rotation_matrix
    from bridge.settings import PipelineSettings
    from bridge.source_factory import open_source
    from bridge.sources.base import SourceError
    from bridge.units import UnitsSettings

    _setup_logging(args.verbose, args.quiet)
    try:
        rotation_matrix(args.board_orientation)
        source_settings = _source_settings(args)
    except ValueError as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if args.sim_truth and not args.sim:
        print(
            "imu-bridge: --sim-truth needs --sim (only the simulator knows the truth)",
            file=sys.stderr,
        )
        return EXIT_USAGE
    declination_rad = math.radians(args.declination)
    settings = PipelineSettings(
        fmt=args.format,
        estimator=args.estimator,
        ekf=dataclasses.replace(DEFAULT_EKF_SETTINGS, declination_rad=declination_rad),
        report2015=dataclasses.replace(
            DEFAULT_REPORT2015_SETTINGS, declination_rad=declination_rad
        ),
        units=UnitsSettings(board_orientation=args.board_orientation),
        endpoint=EndpointSettings(
            outputs=tuple(args.out) if args.out else DEFAULT_OUTPUTS,
            system_id=args.system_id,
            component_id=args.component_id,
        ),
    )
    if args.calibration:
        try:
            settings = dataclasses.replace(settings, calibration=load(args.calibration))
        except CalibrationFileError as exc:
            print(f"imu-bridge: {exc}", file=sys.stderr)
            return EXIT_FAILURE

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
            pipeline = Pipeline(opened.source, settings, clock=clock)
            log.info("MAVLink out: %s", ", ".join(settings.endpoint.outputs))
            _run_until_stopped(pipeline, args.duration)
        except (SourceError, EndpointError, OSError) as exc:
            print(f"imu-bridge: {exc}", file=sys.stderr)
            return EXIT_FAILURE
    _print_summary(pipeline)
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


def _print_summary(pipeline: Pipeline) -> None:
    s, d = pipeline.stats, pipeline.decoder.stats
    log.info(
        "done: %d samples (%d with compass), %d corrupt frames, %d lost samples, %d disconnects",
        s.samples,
        s.mag_samples,
        d.frames_corrupt,
        d.samples_lost,
        s.disconnects,
    )


def cmd_heading(args: argparse.Namespace) -> int:
    from bridge.mavlink.client import request_mag_heading
    from bridge.mavlink.endpoint import EndpointError

    try:
        heading = request_mag_heading(args.connect, timeout_s=args.timeout)
    except (TimeoutError, EndpointError) as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    if args.deg:
        print(f"{math.degrees(heading) % 360.0:.1f}")
    else:
        print(f"{heading:.4f}")
    return 0


def cmd_tui(args: argparse.Namespace) -> int:
    from bridge.mavlink.endpoint import EndpointError
    from tui.app import run_monitor

    try:
        run_monitor(args.connect)
    except EndpointError as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    return 0


def cmd_firmware(args: argparse.Namespace) -> int:
    from bridge.sim import firmware_build
    from bridge.sources.base import SourceError

    try:
        paths = firmware_build.firmware_paths(args.repo)
        if args.action == "where" and args.source:
            print(paths.source)
            return 0
        if args.action == "where":
            built = "built" if not paths.missing() else "not built"
            print(f"firmware from {paths.origin} ({built})")
            print(f"sources  {paths.source}")
            print(f"firmware {paths.firmware_elf}")
            print(f"harness  {paths.harness}")
            return 0
        print(f"building the firmware from {paths.origin} ...", file=sys.stderr)
        output = firmware_build.build(paths)
    except SourceError as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    size = [line for line in output.splitlines() if line.startswith(("Program", "Data"))]
    for line in size:
        print(line.strip())
    print(f"firmware {paths.firmware_elf}")
    print(f"harness  {paths.harness}")
    print("ready: imu-bridge run --sim firmware")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
