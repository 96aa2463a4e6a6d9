"""Every flag of every command refuses a bad value before anything starts: one line on stderr
naming the command, the flag, the value and what is allowed, exit status 2, no traceback."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pytest

from bridge.cli import build_parser, main

REPO = Path(__file__).resolve().parents[1]

NO_VALUE = {"help", "version"}
"""Actions that take no value a user could get wrong."""

# (command, argv after the command, the flag named in the message, text the message must hold)
BAD_VALUES: list[tuple[str, list[str], str, str]] = [
    ("imu-bridge", ["bogus"], "COMMAND", "invalid choice"),
    # run
    ("run", ["--port", ""], "--port", "serial device"),
    ("run", ["--sim", "hardware"], "--sim", "invalid choice"),
    ("run", ["--capture", "{tmp}/missing.capture"], "--capture", "not found"),
    ("run", ["--capture", "{tmp}"], "--capture", "not a file"),
    ("run", ["--sim", "--baud", "0"], "--baud", "standard baud rate"),
    ("run", ["--sim", "--baud", "115201"], "--baud", "got 115201"),
    ("run", ["--sim", "--baud", "fast"], "--baud", "got fast"),
    ("run", ["--sim", "--format", "morse"], "--format", "invalid choice"),
    ("run", ["--sim", "--record", "{tmp}/file.txt"], "--record", "takes a folder"),
    ("run", ["--sim", "--record-max-mb", "-1"], "--record-max-mb", "0.01..1000000 MB"),
    ("run", ["--sim", "--record-max-mb", "0.0001"], "--record-max-mb", "got 0.0001"),
    ("run", ["--sim", "--record-max-mb", "inf"], "--record-max-mb", "got inf"),
    ("run", ["--sim", "--sim-scenario", "moonwalk"], "--sim-scenario", "invalid choice"),
    ("run", ["--sim", "--sim-truth", "{tmp}/no/such/folder/t.csv"], "--sim-truth", "not found"),
    ("run", ["--sim", "--sim-truth", "{tmp}"], "--sim-truth", "a folder"),
    ("run", ["--sim", "--sim-format", "xml"], "--sim-format", "invalid choice"),
    ("run", ["--sim", "--sim-rate", "0"], "--sim-rate", "10..1000 Hz, got 0"),
    ("run", ["--sim", "--sim-rate", "5000"], "--sim-rate", "10..1000 Hz, got 5000"),
    ("run", ["--sim", "--sim-rate", "nan"], "--sim-rate", "got nan"),
    ("run", ["--sim", "--sim-rate", "fast"], "--sim-rate", "got fast"),
    ("run", ["--sim", "--sim-seed", "-5"], "--sim-seed", "0..4294967295, got -5"),
    ("run", ["--sim", "--sim-seed", str(2**32)], "--sim-seed", "0..4294967295"),
    ("run", ["--sim", "--sim-seed", "1.5"], "--sim-seed", "an integer"),
    ("run", ["--sim", "--sim-confirm", "enter"], "--sim-confirm", "invalid choice"),
    ("run", ["--sim", "--out", "carrier-pigeon:14550"], "--out", "carrier-pigeon:14550"),
    ("run", ["--sim", "--out", "udpout:127.0.0.1:0"], "--out", "out of range"),
    ("run", ["--sim", "--out", "udpout:127.0.0.1:70000"], "--out", "out of range"),
    ("run", ["--sim", "--system-id", "0"], "--system-id", "1..255, got 0"),
    ("run", ["--sim", "--system-id", "300"], "--system-id", "1..255, got 300"),
    ("run", ["--sim", "--component-id", "256"], "--component-id", "1..255, got 256"),
    ("run", ["--sim", "--component-id", "0"], "--component-id", "1..255, got 0"),
    ("run", ["--sim", "--estimator", "kalman9000"], "--estimator", "invalid choice"),
    ("run", ["--sim", "--board-orientation", "SIDEWAYS"], "--board-orientation", "SIDEWAYS"),
    ("run", ["--sim", "--board-orientation", "38"], "--board-orientation", "got 38"),
    ("run", ["--sim", "--board-orientation", "999"], "--board-orientation", "got 999"),
    ("run", ["--sim", "--declination", "400"], "--declination", "-180..180 deg, got 400"),
    ("run", ["--sim", "--declination", "nan"], "--declination", "got nan"),
    ("run", ["--sim", "--config", "{tmp}/missing.toml"], "--config", "not found"),
    ("run", ["--sim", "--calibration", "{tmp}/no/such/folder/c.toml"], "--calibration", "folder"),
    ("run", ["--sim", "--duration", "-3"], "--duration", "seconds > 0, got -3"),
    ("run", ["--sim", "--signing-key", "{tmp}/none.key"], "--signing-key", "does not exist"),
    ("run", ["--sim", "--signing-key", "{tmp}/open.key"], "--signing-key", "chmod 600"),
    ("run", ["--sim", "--signing-key", "{tmp}"], "--signing-key", "not a regular file"),
    ("run", ["--sim", "--duration", "inf"], "--duration", "got inf"),
    # replay
    ("replay", ["{tmp}/missing.capture", "--csv", "{tmp}/x.csv"], "CAPTURE", "not found"),
    ("replay", ["--compare", "{tmp}/a.csv", "{tmp}/b.csv"], "--compare", "not found"),
    ("replay", ["--compare", "{file}", "{file}", "--plot", "{tmp}"], "--plot", "a folder"),
    ("replay", ["{file}", "--csv", "{tmp}/no/such/x.csv"], "--csv", "not found"),
    ("replay", ["{file}", "--tlog", "{tmp}"], "--tlog", "a folder"),
    ("replay", ["{file}", "--out", "bad:x"], "--out", "bad:x"),
    ("replay", ["{file}", "--estimator", "kalman9000"], "--estimator", "invalid choice"),
    ("replay", ["{file}", "--format", "morse"], "--format", "invalid choice"),
    ("replay", ["{file}", "--board-orientation", "UP"], "--board-orientation", "'UP'"),
    ("replay", ["{file}", "--declination", "-181"], "--declination", "got -181"),
    ("replay", ["{file}", "--system-id", "256"], "--system-id", "1..255"),
    ("replay", ["{file}", "--component-id", "-1"], "--component-id", "1..255"),
    ("replay", ["{file}", "--config", "{tmp}/missing.toml"], "--config", "not found"),
    ("replay", ["{file}", "--calibration", "{tmp}/none.toml"], "--calibration", "not found"),
    # estimate
    ("estimate", ["{tmp}/missing.npz"], "FILE", "not found"),
    ("estimate", ["{file}"], "FILE", ".npz"),
    ("estimate", ["{tmp}/t.npz", "--estimator", "kalman9000"], "--estimator", "invalid choice"),
    ("estimate", ["{tmp}/t.npz", "--csv", "{tmp}"], "--csv", "a folder"),
    ("estimate", ["{tmp}/t.npz", "--declination", "200"], "--declination", "-180..180 deg"),
    ("estimate", ["{tmp}/t.npz", "--calibration", "{tmp}/none.toml"], "--calibration", "found"),
    # calibrate
    ("calibrate", ["gyroscope"], "kind", "invalid choice"),
    ("calibrate", ["gyro", "--connect", "udpin:14550"], "--connect", "HOST:PORT"),
    ("calibrate", ["gyro-scale", "--turns", "0"], "--turns", "1..10, got 0"),
    ("calibrate", ["gyro-scale", "--turns", "11"], "--turns", "1..10, got 11"),
    ("calibrate", ["gyro", "--hold", "-1"], "--hold", "seconds >= 0, got -1"),
    ("calibrate", ["gyro", "--timeout", "0"], "--timeout", "seconds > 0, got 0"),
    ("calibrate", ["gyro", "--signing-key", "{tmp}/none.key"], "--signing-key", "not exist"),
    ("calibrate", ["gyro", "--capture", "{tmp}/missing.cap"], "--capture", "not found"),
    ("calibrate", ["gyro", "--capture", "{file}", "--save", "{tmp}"], "--save", "a folder"),
    ("calibrate", ["gyro", "--capture", "{file}", "--start", "nan"], "--start", "got nan"),
    # param
    ("param", ["erase"], "action", "invalid choice"),
    ("param", ["get", "A_NAME_FAR_TOO_LONG"], "name", "1..16 ASCII"),
    ("param", ["get", "TWO WORDS"], "name", "'TWO WORDS'"),
    ("param", ["set", "AHRS_ORIENTATION", "nan"], "value", "finite number, got nan"),
    ("param", ["set", "AHRS_ORIENTATION", "six"], "value", "got six"),
    ("param", ["list", "--connect", "tcp:localhost"], "--connect", "HOST:PORT"),
    ("param", ["list", "--timeout", "-1"], "--timeout", "seconds > 0"),
    ("param", ["list", "--signing-key", "{tmp}/open.key"], "--signing-key", "chmod 600"),
    # heading
    ("heading", ["--connect", "udpin:127.0.0.1:port"], "--connect", "not a number"),
    ("heading", ["--timeout", "0"], "--timeout", "seconds > 0, got 0"),
    ("heading", ["--signing-key", "{tmp}/open.key"], "--signing-key", "chmod 600"),
    # tui
    ("tui", ["--connect", "14550"], "--connect", "'14550'"),
    ("tui", ["--signing-key", "{tmp}/none.key"], "--signing-key", "does not exist"),
    ("tui", ["--sim", "--connect", "udpout:127.0.0.1:14550"], "--sim", "udpin:HOST:PORT"),
    ("tui", ["--sim", "--sim-arg=--sim-rate", "--sim-arg=0"], "--sim-rate", "got 0"),
    # firmware
    ("firmware", ["flash"], "action", "invalid choice"),
    ("firmware", ["where", "--repo", "{tmp}/missing"], "--repo", "not found"),
]


def _argv(command: str, rest: list[str], tmp: Path) -> list[str]:
    file = tmp / "some.file"
    file.write_text("not a capture, not a CSV")
    (tmp / "file.txt").write_text("x")
    (tmp / "t.npz").write_bytes(b"")
    (tmp / "open.key").write_text("a-long-enough-passphrase\n")
    (tmp / "open.key").chmod(0o644)  # readable by others: refused
    filled = [a.replace("{tmp}", str(tmp)).replace("{file}", str(file)) for a in rest]
    return filled if command == "imu-bridge" else [command, *filled]


def _one_usage_line(err: str, command: str, flag: str, expected: str) -> None:
    lines = err.splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    prog = command if command == "imu-bridge" else f"imu-bridge {command}"
    if flag.startswith("--sim-") and command == "tui":
        prog = "imu-bridge run"  # the bridge's own flag, checked as `imu-bridge run` checks it
    assert line.startswith(f"{prog}: "), line
    assert flag in line and expected in line, line
    assert "Traceback" not in err and "usage:" not in err


@pytest.mark.parametrize(("command", "rest", "flag", "expected"), BAD_VALUES)
def test_a_bad_value_is_one_line_and_exit_2(
    command: str,
    rest: list[str],
    flag: str,
    expected: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = _argv(command, rest, tmp_path)
    try:
        status = main(argv)
    except SystemExit as exit_:
        status = exit_.code  # type: ignore[assignment]
    assert status == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    _one_usage_line(captured.err, command, flag, expected)


def _flags(parser: argparse.ArgumentParser) -> dict[str, set[str]]:
    """Every value-taking argument of every command: {command: {flag or positional name}}."""
    found: dict[str, set[str]] = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            found["imu-bridge"] = {"COMMAND"}
            for name, sub in action.choices.items():
                found[name] = {
                    max(a.option_strings, key=len) if a.option_strings else str(a.metavar or a.dest)
                    for a in sub._actions
                    if a.nargs != 0 and a.dest not in NO_VALUE
                }
    return found


def test_every_flag_that_takes_a_value_has_a_bad_value_case() -> None:
    tested: dict[str, set[str]] = {}
    for command, _rest, flag, _ in BAD_VALUES:
        named = "run" if command == "tui" and flag.startswith("--sim-") else command
        tested.setdefault(named, set()).add(flag)
    tested.setdefault("tui", set()).add("--sim-arg")  # its values are run's flags, tested above
    for command, flags in _flags(build_parser()).items():
        missing = flags - tested.get(command, set())
        assert not missing, f"imu-bridge {command}: no bad-value case for {sorted(missing)}"


def test_a_good_value_still_passes_every_check() -> None:
    args = build_parser().parse_args(
        [
            "run",
            "--sim",
            "--sim-rate",
            "1000",
            "--sim-seed",
            str(2**32 - 1),
            "--system-id",
            "255",
            "--component-id",
            "200",
            "--declination",
            "-180",
            "--baud",
            "115200",
            "--board-orientation",
            "24",
            "--out",
            "udpin:0.0.0.0:14551",
            "--out",
            "/dev/ttyUSB0,57600",
            "--record-max-mb",
            "0",
        ]
    )
    assert (args.sim_rate, args.sim_seed, args.system_id, args.component_id) == (
        1000.0,
        2**32 - 1,
        255,
        200,
    )
    assert args.board_orientation == "PITCH_90" and args.baud == 115200
    assert args.out == ["udpin:0.0.0.0:14551", "/dev/ttyUSB0,57600"]


@pytest.mark.parametrize(
    ("argv", "flag", "expected"),
    [
        (["run", "--sim", "--sim-rate", "5000"], "--sim-rate", "must be in 10..1000 Hz, got 5000"),
        (["run", "--sim", "--system-id", "300"], "--system-id", "must be in 1..255, got 300"),
        (["param", "set", "X", "inf"], "value", "must be a finite number, got inf"),
    ],
)
def test_the_installed_command_line_says_it_in_one_line(
    argv: list[str], flag: str, expected: str
) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run(
        [sys.executable, "-m", "bridge.cli", *argv],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
        cwd=REPO,
    )
    assert done.returncode == 2
    assert done.stdout == ""
    _one_usage_line(done.stderr, argv[0], flag, expected)
    assert f"(see imu-bridge {argv[0]} --help)" in done.stderr
