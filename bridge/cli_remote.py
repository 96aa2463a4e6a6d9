"""``imu-bridge calibrate`` and ``imu-bridge param``: a thin ground station for scripts.

Both talk MAVLink to a running bridge, exactly as QGroundControl and MAVProxy do, so anything
they do a ground station can do too, and they work against a bridge on another machine.
"""

from __future__ import annotations

import argparse
import sys

from bridge import cli_checks as checks

EXIT_FAILURE = 1
DEFAULT_CONNECT = "udpin:127.0.0.1:14550"

REMOTE_EPILOG = """\
The bridge must send to an address this command listens on: with nothing else on UDP 14550
the defaults work; beside a ground station give the bridge a second output, e.g.
  imu-bridge run --sim --out udpout:127.0.0.1:14550 --out udpout:127.0.0.1:14551
and connect with --connect udpin:127.0.0.1:14551.
"""

CALIBRATE_HELP = """\
calibrations:
  gyro            keep the device still (a few seconds)
  accel           six positions: level, on its left side, right side, nose down, nose up, back
  level           the vehicle level and still: the trim that makes it read level
  simple-accel    accelerometer offsets from one level, still position
  compass         turn the device slowly through all orientations (about two minutes)
  compass-minmax  the 2015 report's min/max method (turn it about every axis)
  gyro-scale      turn it --turns full turns about each axis in turn, back to where it started
  rollback        put the calibration before the current one back in force

from a recording instead of a running bridge (the same session; steps confirmed once the device
rests in a new orientation):
  imu-bridge calibrate gyro --capture run.cap --save my-calibration.toml
"""


def add_remote_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from bridge.calibration.session_base import DEFAULT_SESSION_SETTINGS
    from bridge.mavlink.ground_calibration import KINDS

    max_turns = DEFAULT_SESSION_SETTINGS.max_turns

    cal = sub.add_parser(
        "calibrate",
        help="run a calibration on a running bridge, as a ground station does",
        description="Run a calibration on a running bridge over MAVLink. Prompts are printed; "
        "press Enter when the device is where a prompt asks (or give --hold S to confirm after "
        "S seconds, for scripts). The result is applied and saved by the bridge.",
        epilog=CALIBRATE_HELP + "\n" + REMOTE_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    cal.add_argument("kind", choices=(*KINDS, "rollback"), help="which calibration")
    _add_connection(cal)
    cal.add_argument(
        "--turns",
        type=checks.int_in(1, max_turns),
        default=1,
        help=f"gyro-scale: full turns per axis (1; 1..{max_turns})",
    )
    cal.add_argument(
        "--no-autosave", action="store_true", help="compass: ask before applying the result"
    )
    cal.add_argument(
        "--hold",
        type=checks.non_negative_seconds,
        default=None,
        metavar="S",
        help="confirm each step after S seconds instead of waiting for Enter",
    )
    cal.add_argument(
        "--timeout",
        type=checks.positive_seconds,
        default=600.0,
        help="give up after S seconds without progress",
    )
    from bridge.cli_offline import add_capture_arguments

    add_capture_arguments(cal)
    par = sub.add_parser(
        "param",
        help="list, read or write a running bridge's parameters",
        description="The bridge's parameters over the MAVLink parameter protocol (names as "
        "ArduPilot's where it has one: INS_GYROFFS_X, COMPASS_OFS_X, AHRS_ORIENTATION ...). A "
        "write is saved by the bridge; a refused one says why.",
        epilog=REMOTE_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    par.add_argument("action", choices=("list", "get", "set"))
    par.add_argument("name", nargs="?", type=checks.param_name, help="parameter name (get, set)")
    par.add_argument("value", nargs="?", type=checks.finite_number, help="new value (set)")
    _add_connection(par)
    par.add_argument(
        "--timeout", type=checks.positive_seconds, default=10.0, help="seconds to wait (10)"
    )


def _add_connection(parser: argparse.ArgumentParser) -> None:
    """Where the bridge is, and the key to sign with when it has signing on."""
    parser.add_argument(
        "--connect",
        type=checks.connection_string,
        default=DEFAULT_CONNECT,
        metavar="URL",
        help="the bridge",
    )
    checks.add_signing_key(parser, "sign what is sent to a bridge that has signing on")


def cmd_remote(args: argparse.Namespace) -> int:
    from bridge.mavlink.connection import EndpointError
    from bridge.mavlink.ground_station import open_station
    from bridge.mavlink.signing import load_key

    if args.command == "calibrate" and getattr(args, "capture", None):
        from bridge.cli_offline import cmd_calibrate_capture

        return cmd_calibrate_capture(args)
    if args.command == "calibrate" and getattr(args, "save", None):
        print("imu-bridge: calibrate --save needs --capture FILE (a running bridge saves its "
              "own calibration)", file=sys.stderr)  # fmt: skip
        return 2
    if args.command == "param" and args.action != "list" and not args.name:
        print(f"imu-bridge: param {args.action} needs a parameter name", file=sys.stderr)
        return 2
    if args.command == "param" and args.action == "set" and args.value is None:
        print("imu-bridge: param set needs a value", file=sys.stderr)
        return 2
    try:
        timeout = min(args.timeout, 30.0) if args.command == "calibrate" else args.timeout
        key = load_key(args.signing_key)
        with open_station(args.connect, timeout, _print_text, key) as station:
            if args.command == "param":
                return _param(station, args)
            return _calibrate(station, args)
    except (TimeoutError, EndpointError) as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print("imu-bridge: interrupted", file=sys.stderr)
        return EXIT_FAILURE


def _print_text(severity: int, text: str) -> None:
    print(f"bridge: {text}", file=sys.stderr)


def _param(station: object, args: argparse.Namespace) -> int:
    from bridge.mavlink.ground_station import GroundStation

    assert isinstance(station, GroundStation)
    if args.action == "list":
        for name, value in station.param_list().items():
            print(f"{name:16s} {value:.9g}")
        return 0
    if args.action == "get":
        print(f"{args.name} {station.param_get(args.name):.9g}")
        return 0
    echoed, why = station.param_set(args.name, args.value)
    if why or echoed is None:
        print(f"imu-bridge: {args.name} not set: {why}", file=sys.stderr)
        return EXIT_FAILURE
    print(f"{args.name} {echoed:.9g}")
    return 0


def _calibrate(station: object, args: argparse.Namespace) -> int:
    import time

    from bridge.mavlink.ground_calibration import calibrate, roll_back
    from bridge.mavlink.ground_station import GroundStation

    assert isinstance(station, GroundStation)
    if args.kind == "rollback":
        outcome = roll_back(station)
    else:

        def confirm(prompt: str) -> None:
            if args.hold is not None:
                print(f"{prompt} (confirming in {args.hold:g} s)")
                station.pump(args.hold)
            else:
                input(f"{prompt} [Enter] ")

        last = [time.monotonic()]

        def progress(pct: float) -> None:
            if time.monotonic() - last[0] >= 1.0 or pct >= 100.0:
                last[0] = time.monotonic()
                print(f"compass coverage {pct:.0f} %")

        outcome = calibrate(
            station,
            args.kind,
            confirm,
            turns=args.turns,
            autosave=not args.no_autosave,
            timeout_s=args.timeout,
            on_progress=progress,
        )
    print(outcome.summary)
    return 0 if outcome.ok else EXIT_FAILURE
