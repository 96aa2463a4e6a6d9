"""The ``imu-bridge`` command line.

imu-bridge run --sim                     a live MAVLink IMU on UDP 14550, no hardware needed
imu-bridge run --port /dev/ttyUSB0       the same from an Arduino with an MPU-9250
imu-bridge heading --deg                 ask a running bridge for the magnetic heading
"""

from __future__ import annotations

import argparse
import csv
import logging
import math
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

from bridge import __version__

log = logging.getLogger("imu-bridge")

EXIT_USAGE = 2
EXIT_FAILURE = 1

RUN_EPILOG = """\
examples:
  imu-bridge run --sim                              simulated IMU, MAVLink to 127.0.0.1:14550
  imu-bridge run --sim --sim-scenario smr-square --sim-truth truth.csv --duration 60
  imu-bridge run --sim firmware                     the real firmware in simavr (build it first)
  imu-bridge run --port /dev/ttyUSB0                an Arduino Nano running firmware/imu_bridge
  imu-bridge run --port /dev/ttyUSB0 --format text --baud 115200     the 2015 report's firmware
  imu-bridge run --sim --out udpout:127.0.0.1:14550 --out udpin:127.0.0.1:14551

Point QGroundControl, Mission Planner or MAVProxy (mavproxy.py --master=udpin:127.0.0.1:14550)
at UDP port 14550. Messages: HEARTBEAT, SYS_STATUS, RAW_IMU, SCALED_IMU, HIGHRES_IMU, ATTITUDE,
ATTITUDE_QUATERNION, LOCAL_POSITION_NED (rates settable with SET_MESSAGE_INTERVAL).
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN with param1=1 resets the estimator (position and heading).
"""

HEADING_EPILOG = """\
The bridge must have an output the command can listen on. With nothing else bound to UDP 14550
the defaults work. When a ground station holds 14550, give the bridge a second output, e.g.
  imu-bridge run --sim --out udpout:127.0.0.1:14550 --out udpin:127.0.0.1:14551
and ask it with
  imu-bridge heading --connect udpout:127.0.0.1:14551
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
        "firmware runs the real firmware in simavr on a virtual MPU-9250 (build it first: "
        "make -C firmware && make -C firmware/sim)",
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

    def __call__(self, t_s: float, truth: object) -> None:
        q = truth.quaternion  # type: ignore[attr-defined]
        p = truth.position_m  # type: ignore[attr-defined]
        row = [f"{t_s * 1000.0:.3f}", *(f"{v:.7f}" for v in q), *(f"{v:.5f}" for v in p)]
        with self._lock:
            self._writer.writerow(row)


def cmd_run(args: argparse.Namespace) -> int:
    from bridge.calibration.store import CalibrationFileError, load
    from bridge.clock import BridgeClock
    from bridge.mavlink.endpoint import EndpointError, EndpointSettings
    from bridge.pipeline import Pipeline, PipelineSettings
    from bridge.rotations import rotation_matrix
    from bridge.sources.base import SourceError
    from bridge.units import UnitsSettings

    _setup_logging(args.verbose, args.quiet)
    try:
        rotation_matrix(args.board_orientation)
    except ValueError as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if args.sim_truth and not args.sim:
        print(
            "imu-bridge: --sim-truth needs --sim (only the simulator knows the truth)",
            file=sys.stderr,
        )
        return EXIT_USAGE
    calibration = None
    if args.calibration:
        try:
            calibration = load(args.calibration)
        except CalibrationFileError as exc:
            print(f"imu-bridge: {exc}", file=sys.stderr)
            return EXIT_FAILURE

    clock = BridgeClock()
    outputs = tuple(args.out) if args.out else ("udpout:127.0.0.1:14550",)
    endpoint_settings = EndpointSettings(
        outputs=outputs, system_id=args.system_id, component_id=args.component_id
    )
    fmt = args.format
    estimator_settings: tuple[tuple[str, object], ...] = ()
    if args.declination:
        estimator_settings = (("declination_rad", math.radians(args.declination)),)
    settings = PipelineSettings(
        fmt=fmt,
        estimator=args.estimator,
        estimator_settings=estimator_settings,
        units=UnitsSettings(board_orientation=args.board_orientation),
        endpoint=endpoint_settings,
        **({"calibration": calibration} if calibration is not None else {}),
    )

    truth_fh: TextIO | None = None
    sim = None
    try:
        if args.sim == "firmware":
            from bridge.sim.firmware import FirmwareSim, FirmwareSimSettings
            from bridge.sources.serial_port import SerialSettings, SerialSource

            if args.sim_format != "binary" or args.sim_rate != 200.0:
                print(
                    "imu-bridge: --sim-format and --sim-rate apply to --sim python; the firmware "
                    "boots at 200 Hz in the binary format",
                    file=sys.stderr,
                )
                return EXIT_USAGE
            sink = None
            if args.sim_truth:
                truth_fh = Path(args.sim_truth).open("w", newline="", encoding="utf-8")  # noqa: SIM115 - closed in finally
                sink = TruthWriter(truth_fh)
            sim = FirmwareSim(
                FirmwareSimSettings(scenario=args.sim_scenario, seed=args.sim_seed),
                truth_sink=sink,
                clock=clock,
            )
            sim.start()
            source = SerialSource(SerialSettings(port=sim.port, baud=args.baud or 500000))
            log.info("firmware in simavr (%s) on %s", args.sim_scenario, sim.port)
        elif args.sim:
            from bridge.sim.arduino import SimArduinoSettings, SimulatedArduino
            from bridge.sources.serial_port import SerialSettings, SerialSource

            sink = None
            if args.sim_truth:
                truth_fh = Path(args.sim_truth).open("w", newline="", encoding="utf-8")  # noqa: SIM115 - closed in finally
                sink = TruthWriter(truth_fh)
            sim = SimulatedArduino(
                SimArduinoSettings(
                    scenario=args.sim_scenario,
                    fmt=args.sim_format,
                    rate_hz=args.sim_rate,
                    seed=args.sim_seed,
                ),
                truth_sink=sink,
                clock=clock,
            )
            sim.start()
            source = SerialSource(SerialSettings(port=sim.port, baud=args.baud or 500000))
            log.info("simulated IMU (%s, %s) on %s", args.sim_scenario, args.sim_format, sim.port)
        elif args.capture:
            from bridge.sources.capture import CaptureSource

            source = CaptureSource(args.capture)
        else:
            from bridge.sources.serial_port import SerialSettings, SerialSource

            baud = args.baud or (115200 if fmt == "text" else 500000)
            source = SerialSource(SerialSettings(port=args.port, baud=baud))
        if args.record:
            from bridge.sources.capture import CaptureWriter

            source = CaptureWriter(source, args.record)

        pipeline = Pipeline(source, settings, clock=clock)
        stop = threading.Event()

        def _stop(signum: int, frame: object) -> None:
            stop.set()

        previous = signal.signal(signal.SIGINT, _stop)
        signal.signal(signal.SIGTERM, _stop)
        try:
            log.info("MAVLink out: %s", ", ".join(outputs))
            pipeline.run(args.duration, stop)
        finally:
            signal.signal(signal.SIGINT, previous)
        _print_summary(pipeline)
        return 0
    except (SourceError, EndpointError) as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except OSError as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    finally:
        if sim is not None:
            sim.stop()
        if truth_fh is not None:
            truth_fh.close()


def _print_summary(pipeline: object) -> None:
    from bridge.pipeline import Pipeline

    assert isinstance(pipeline, Pipeline)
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
