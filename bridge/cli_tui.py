"""``imu-bridge tui``: the terminal UI, a MAVLink client of a running bridge; with ``--sim`` it
also starts a bridge on the simulated IMU, so that one command shows everything.

The bridge runs as its own process (``imu-bridge run --sim``), exactly as a user would start
it, sending to the address the TUI listens on; its log goes to a file (a terminal UI owns the
screen), whose path is printed when the TUI ends. Closing the TUI stops the bridge.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from bridge import cli_checks as checks

EXIT_FAILURE = 1
DEFAULT_TUI_URL = "udpin:127.0.0.1:14550"
BRIDGE_STOP_TIMEOUT_S = 10.0


def add_tui_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser], epilog: str) -> None:
    tui = sub.add_parser(
        "tui",
        help="terminal UI: live monitor, calibration walkthroughs, parameters",
        description="A terminal UI for a running bridge: the live monitor, the calibration "
        "walkthroughs and the parameters. It is a MAVLink client like any ground station, so it "
        "works against a bridge on another machine too. With --sim it also starts a bridge on "
        "the simulated IMU.",
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    tui.add_argument(
        "--connect",
        type=checks.connection_string,
        default=DEFAULT_TUI_URL,
        metavar="URL",
        help=f"where to reach the bridge (default {DEFAULT_TUI_URL}: listen where a bridge "
        "sends by default)",
    )
    checks.add_signing_key(
        tui, "sign what the TUI sends (calibrations, parameters); with --sim, the bridge's key"
    )
    tui.add_argument(
        "--sim",
        action="store_true",
        help="also start `imu-bridge run --sim` sending to the --connect address (a udpin: URL)",
    )
    tui.add_argument(
        "--sim-arg",
        action="append",
        default=[],
        metavar="ARG",
        help="with --sim: one more argument for `imu-bridge run`, repeatable "
        "(e.g. --sim-arg=--sim-scenario --sim-arg=still)",
    )


def bridge_command(connect: str, extra: list[str]) -> list[str]:
    """The ``imu-bridge run --sim`` command line that sends to the TUI at ``connect``."""
    scheme, _, address = connect.partition(":")
    if scheme != "udpin" or ":" not in address:
        raise ValueError(
            f"--sim needs the TUI to listen on a udpin:HOST:PORT address, got {connect!r}"
        )
    return [
        sys.executable,
        "-m",
        "bridge.cli",
        "run",
        "--sim",
        "--out",
        f"udpout:{address}",
        *extra,
    ]


def cmd_tui(args: argparse.Namespace) -> int:
    from bridge.mavlink.endpoint import EndpointError
    from bridge.mavlink.signing import load_key
    from tui.app import run_monitor

    bridge: subprocess.Popen[bytes] | None = None
    log_path: Path | None = None
    try:
        if args.sim:
            try:
                extra = list(args.sim_arg)
                if args.signing_key:
                    extra += ["--signing-key", args.signing_key]
                command = bridge_command(args.connect, extra)
            except ValueError as exc:
                print(f"imu-bridge: {exc}", file=sys.stderr)
                return EXIT_FAILURE
            log = tempfile.NamedTemporaryFile(  # noqa: SIM115 (closed below, kept on disk)
                prefix="imu-bridge-sim-", suffix=".log", delete=False
            )
            log_path = Path(log.name)
            bridge = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)
            log.close()
        run_monitor(args.connect, load_key(args.signing_key))
    except EndpointError as exc:
        print(f"imu-bridge: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    finally:
        if bridge is not None:
            bridge.terminate()
            try:
                bridge.wait(BRIDGE_STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                bridge.kill()
                bridge.wait()
            print(f"imu-bridge: the simulated bridge's log is {log_path}", file=sys.stderr)
    if bridge is not None and bridge.returncode not in (0, -15):
        print(f"imu-bridge: the simulated bridge exited with {bridge.returncode}", file=sys.stderr)
        return EXIT_FAILURE
    return 0
