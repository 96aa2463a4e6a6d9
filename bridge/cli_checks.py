"""Checks of the command line's values, made while the arguments are parsed, before anything
starts.

Each check is an argparse ``type=`` callable: it returns the value converted (a number, a
canonical rotation name, a connection string that parses) or raises ``ArgumentTypeError`` with
what was expected and what was given. ``OneLineParser`` turns argparse's usage-plus-error
output into one line on stderr naming the command, the flag, the value and the allowed range,
and exits with status 2:

    imu-bridge run: --sim-rate must be in 10..1000 Hz, got 5000 (see imu-bridge run --help)
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

EXIT_USAGE = 2

STANDARD_BAUDS = (
    1200,
    2400,
    4800,
    9600,
    19200,
    38400,
    57600,
    115200,
    230400,
    250000,
    460800,
    500000,
    921600,
    1000000,
    2000000,
)
"""Baud rates a USB serial converter (CH340, FT232, the Nano's ATmega16U2) and pyserial open;
2 Mbit/s is the fastest a 16 MHz AVR's USART runs (U2X, divisor 1)."""

SEED_MAX = 2**32 - 1
"""numpy's ``default_rng``/``RandomState`` seeds are 0..2**32-1 here (one 32-bit word)."""

PARAM_ID_MAX_CHARS = 16
"""PARAM_SET's param_id is a 16-byte char array (common.xml)."""

_ARGUMENT_PREFIX = re.compile(r"^argument (?P<names>[^:]+): (?P<rest>.*)$", re.DOTALL)


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr, then exit status 2.

    Subcommand parsers made with ``add_subparsers`` are of the same class, so every subcommand
    reports the same way, with its own name (``imu-bridge run: ...``)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: {one_line(message)} (see {self.prog} --help)\n")


def usage_error(prog: str, message: str) -> int:
    """Print a usage problem found after parsing (flags that do not go together) the way
    ``OneLineParser`` does, and return the exit status for it."""
    print(f"{prog}: {one_line(message)} (see {prog} --help)", file=sys.stderr)
    return EXIT_USAGE


def one_line(message: str) -> str:
    """argparse's ``argument -v/--verbose: why`` as ``--verbose why`` (our checks say "must
    ..."), or ``--verbose: why`` for argparse's own wording; any newline folded."""
    text = " ".join(message.split())
    match = _ARGUMENT_PREFIX.match(text)
    if match is None:
        return text
    names = match["names"].split("/")
    flag = max(names, key=len)
    rest = match["rest"]
    if rest.startswith(("must ", "takes ")):
        return f"{flag} {rest}"
    return f"{flag}: {rest}"


def shown(text: str) -> str:
    """How a value the user typed is quoted back: as typed, or repr'd when blank or spaced."""
    return text if text and text.strip() == text and " " not in text else repr(text)


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {shown(text)}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be {what}, got {shown(text)}")
    return value


def _integer(text: str, what: str) -> int:
    try:
        return int(text.strip(), 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {shown(text)}") from None


def _unit(unit: str) -> str:
    return f" {unit}" if unit else ""


def int_in(low: int, high: int, unit: str = "") -> Callable[[str], int]:
    """An integer in ``low..high`` (both included)."""
    what = f"an integer in {low}..{high}{_unit(unit)}"

    def check(text: str) -> int:
        value = _integer(text, what)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be in {low}..{high}{_unit(unit)}, got {value}")
        return value

    return check


def float_in(low: float, high: float, unit: str = "") -> Callable[[str], float]:
    """A finite number in ``low..high`` (both included)."""
    span = f"{low:g}..{high:g}{_unit(unit)}"

    def check(text: str) -> float:
        value = _number(text, f"a number in {span}")
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be in {span}, got {shown(text)}")
        return value

    return check


def positive_seconds(text: str) -> float:
    """A finite number of seconds > 0 (a duration or a timeout)."""
    value = _number(text, "a number of seconds > 0")
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be a number of seconds > 0, got {shown(text)}")
    return value


def non_negative_seconds(text: str) -> float:
    """A finite number of seconds >= 0 (a start offset, a hold time)."""
    value = _number(text, "a number of seconds >= 0")
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be a number of seconds >= 0, got {shown(text)}")
    return value


def record_megabytes(text: str) -> float:
    """``--record-max-mb``: 0 (one file, never continued) or 0.01..1000000 MB (the recording
    refuses limits under 1024 bytes)."""
    what = "0 (never) or a size in 0.01..1000000 MB"
    value = _number(text, what)
    if value != 0 and not 0.01 <= value <= 1e6:
        raise argparse.ArgumentTypeError(f"must be {what}, got {shown(text)}")
    return value


def baud_rate(text: str) -> int:
    """One of ``STANDARD_BAUDS``."""
    listed = ", ".join(str(b) for b in STANDARD_BAUDS)
    what = f"a standard baud rate ({listed})"
    value = _integer(text, what)
    if value not in STANDARD_BAUDS:
        raise argparse.ArgumentTypeError(f"must be {what}, got {value}")
    return value


def seed(text: str) -> int:
    """A random seed, 0..2**32-1."""
    return int_in(0, SEED_MAX)(text)


def finite_number(text: str) -> float:
    """Any finite number (a parameter value; the bridge checks its range)."""
    return _number(text, "a finite number")


def connection_string(text: str) -> str:
    """A pymavlink connection string that ``parse_connection_string`` accepts, as given."""
    from bridge.mavlink.connection import EndpointError, parse_connection_string

    try:
        parse_connection_string(text)
    except EndpointError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def board_orientation(text: str) -> str:
    """An ArduPilot rotation, a name (any case, ``ROTATION_`` prefix optional) or an
    AHRS_ORIENTATION number; returned as the name."""
    from bridge.rotations import ROTATION_NAMES, rotation_matrix

    key = text.strip()
    if key.isdigit():
        number = int(key)
        if number not in ROTATION_NAMES:
            raise argparse.ArgumentTypeError(
                f"must be an ArduPilot rotation name or AHRS_ORIENTATION number "
                f"({', '.join(str(n) for n in sorted(ROTATION_NAMES))}), got {number}"
            )
        return ROTATION_NAMES[number]
    try:
        rotation_matrix(key)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return key


def param_name(text: str) -> str:
    """A MAVLink parameter name: 1..16 printable ASCII characters without spaces."""
    if not (
        1 <= len(text) <= PARAM_ID_MAX_CHARS
        and text.isascii()
        and text.isprintable()
        and " " not in text
    ):
        raise argparse.ArgumentTypeError(
            f"must be a parameter name of 1..{PARAM_ID_MAX_CHARS} ASCII characters without "
            f"spaces, got {shown(text)}"
        )
    return text


def existing_file(text: str) -> str:
    """A file that exists (not a folder)."""
    path = Path(text).expanduser()
    if not path.exists():
        raise argparse.ArgumentTypeError(f"must be an existing file, got {shown(text)} (not found)")
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"must be a file, got {shown(text)} (not a file)")
    return text


def existing_folder(text: str) -> str:
    """A folder that exists."""
    path = Path(text).expanduser()
    if not path.is_dir():
        why = "not a folder" if path.exists() else "not found"
        raise argparse.ArgumentTypeError(f"must be an existing folder, got {shown(text)} ({why})")
    return text


def output_file(text: str) -> str:
    """A file to write: not a folder, in a folder that exists."""
    path = Path(text).expanduser()
    if not text or path.is_dir():
        raise argparse.ArgumentTypeError(f"must be a file to write, got {shown(text)} (a folder)")
    parent = path.parent
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(
            f"must be a file in an existing folder, got {shown(text)} ({parent} not found)"
        )
    return text


def record_folder(text: str) -> str:
    """``--record DIR``: a folder, or a path where one can be made (nothing there yet)."""
    path = Path(text).expanduser()
    if not text:
        raise argparse.ArgumentTypeError("takes a folder (created if missing), got ''")
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(
            f"takes a folder (created if missing), got {shown(text)}, a file"
        )
    return text


def serial_device(text: str) -> str:
    """``--port DEV``: a device name (whether it is there is found when it is opened, since a
    device may be plugged in later)."""
    if not text.strip() or "\0" in text:
        raise argparse.ArgumentTypeError(
            f"must be a serial device such as /dev/ttyUSB0 or COM3, got {shown(text)}"
        )
    return text


def recorded_data_file(text: str) -> str:
    """``estimate FILE``: an existing BROAD trial (.npz) or sensor CSV (.csv)."""
    existing_file(text)
    if Path(text).suffix.lower() not in (".npz", ".csv"):
        raise argparse.ArgumentTypeError(
            f"must be a BROAD trial (.npz) or a sensor CSV (.csv), got {shown(text)}"
        )
    return text


def signing_key_file(text: str) -> str:
    """A MAVLink signing key file the bridge can use (``bridge.mavlink.signing``): checked
    now, so a key others can read or an unusable passphrase stops the command at once."""
    from bridge.mavlink.signing import SigningKeyError, load_signing_key

    try:
        load_signing_key(Path(text).expanduser())
    except SigningKeyError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return str(Path(text).expanduser())


SIGNING_KEY_HELP = (
    "MAVLink 2 signing: a private file (chmod 600) holding a passphrase; the key is its "
    "SHA-256, as MAVProxy's 'signing key PASSPHRASE' derives it"
)


def add_signing_key(parser: argparse.ArgumentParser | argparse._ArgumentGroup, what: str) -> None:
    """The ``--signing-key FILE`` flag, ``what`` saying what signing does for this command."""
    parser.add_argument(
        "--signing-key",
        type=signing_key_file,
        default=None,
        metavar="FILE",
        help=f"{SIGNING_KEY_HELP}; {what}",
    )
