"""The ``imu-bridge`` command line.

imu-bridge run --sim                     a live MAVLink IMU on UDP 14550, no hardware needed
imu-bridge run --port /dev/ttyUSB0       the same from an Arduino with an MPU-9250
imu-bridge heading --deg                 ask a running bridge for the magnetic heading
imu-bridge calibrate accel               run a calibration on a running bridge, as a GCS does
imu-bridge param set NAME VALUE          read and write a running bridge's parameters
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from bridge import __version__
from bridge import cli_checks as checks
from bridge.cli_offline import add_offline_parsers, cmd_estimate
from bridge.cli_remote import add_remote_parsers, cmd_remote
from bridge.cli_replay import add_replay_parser, cmd_replay
from bridge.cli_run import EXIT_FAILURE, EXIT_USAGE, add_run_parser, cmd_run
from bridge.cli_tui import add_tui_parser, cmd_tui

if TYPE_CHECKING:
    pass

log = logging.getLogger("imu-bridge")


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


def build_parser() -> argparse.ArgumentParser:

    parser: argparse.ArgumentParser = checks.OneLineParser(
        prog="imu-bridge",
        description="Turn an MPU-9250 on an Arduino (or the built-in simulator) into a MAVLink "
        "IMU: calibrated sensor data and fused attitude, heading and position over UDP.",
    )
    parser.add_argument("--version", action="version", version=f"imu-bridge {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    add_run_parser(sub)
    add_replay_parser(sub)
    add_remote_parsers(sub)
    add_offline_parsers(sub)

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
        type=checks.connection_string,
        default="udpin:127.0.0.1:14550",
        metavar="URL",
        help="where to reach the bridge (default udpin:127.0.0.1:14550)",
    )
    heading.add_argument(
        "--timeout", type=checks.positive_seconds, default=5.0, help="seconds to wait"
    )
    checks.add_signing_key(heading, "sign what is sent to a bridge that has signing on")

    add_tui_parser(sub, HEADING_EPILOG.replace("imu-bridge heading", "imu-bridge tui"))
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
        "--repo",
        type=checks.existing_folder,
        metavar="DIR",
        help="an imu-bridge checkout to use (default: see below)",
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
    if args.command == "replay":
        return cmd_replay(args)
    if args.command == "estimate":
        return cmd_estimate(args)
    if args.command in ("calibrate", "param"):
        return cmd_remote(args)
    if args.command == "tui":
        if args.sim:
            problem = _check_sim_bridge(parser, args)
            if problem is not None:
                return problem
        return cmd_tui(args)
    if args.command == "firmware":
        return cmd_firmware(args)
    return cmd_heading(args)


def _check_sim_bridge(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int | None:
    """``tui --sim``: the bridge's command line is checked like any other before the TUI
    starts it (a bad ``--sim-arg`` exits here, naming the ``run`` flag); the exit status on a
    problem, else None."""
    from bridge.cli_tui import bridge_command

    try:
        command = bridge_command(args.connect, list(args.sim_arg))
    except ValueError as exc:
        return checks.usage_error("imu-bridge tui", str(exc))
    parser.parse_args(command[3:])  # exits with status 2 and one line on a bad flag
    return None


def cmd_heading(args: argparse.Namespace) -> int:
    from bridge.mavlink.client import request_mag_heading
    from bridge.mavlink.endpoint import EndpointError
    from bridge.mavlink.signing import load_key

    try:
        heading = request_mag_heading(
            args.connect, timeout_s=args.timeout, signing_key=load_key(args.signing_key)
        )
    except (TimeoutError, EndpointError) as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    if args.deg:
        print(f"{math.degrees(heading) % 360.0:.1f}")
    else:
        print(f"{heading:.4f}")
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
