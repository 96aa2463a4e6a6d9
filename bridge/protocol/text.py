"""The text wire format of the 2015 report: one line of decimal raw counts per sample.

    ax ay az;gx gy gz;mx my mz\\n

Values are int16 counts with an optional leading minus, separated by spaces (or tabs) within a
sensor; the three sensors are separated by ';'. ``\\r\\n`` line ends and extra blanks around
values are accepted. There is no timestamp, sequence number or temperature: the decoder stamps
the arrival time and the magnetometer values count as a fresh reading in every line.
"""

from __future__ import annotations

import re

from bridge.records import MagStatus, RawSample

DEFAULT_BAUD_TEXT = 115_200
"""What the 2015 sketch used (2.1 % off on a 16 MHz AVR, within 8N1 tolerance)."""
MAX_LINE_LEN = 256
"""Longer lines (without the newline) are discarded as corrupt by the frame decoder."""

INT16_MIN = -32768
INT16_MAX = 32767
SENSOR_NAMES = ("accel", "gyro", "mag")
AXIS_NAMES = ("x", "y", "z")

_NUM = rb"(-?[0-9]+)"
_BLANK = rb"[ \t]"
_SENSOR = _BLANK + b"*" + _NUM + (_BLANK + b"+" + _NUM) * 2 + _BLANK + b"*"
_LINE = re.compile(_SENSOR + b";" + _SENSOR + b";" + _SENSOR + rb"\r?\n?")
_TOKEN = re.compile(_NUM)
_MAG_NEW = int(MagStatus.NEW)


class TextFrameError(ValueError):
    """A line that is not ``ax ay az;gx gy gz;mx my mz``.

    ``kind``: "fields" (not 3 sensors of 3 values), "number" (a value that is not a decimal
    integer) or "range" (a value outside int16).
    """

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def parse_line(line: bytes, arrival_s: float = 0.0) -> RawSample:
    """Parse one line (with or without its ``\\n`` / ``\\r\\n``) into a ``RawSample``.

    Raises ``TextFrameError`` saying what was wrong.
    """
    if len(line) > MAX_LINE_LEN + 2:
        raise TextFrameError(
            "fields", f"text line of {len(line)} bytes: expected at most {MAX_LINE_LEN}"
        )
    match = _LINE.fullmatch(line)
    if match is None:
        _diagnose(line)  # raises with the specific reason
        raise TextFrameError("fields", f"text line {_show(line)}: not 'ax ay az;gx gy gz;mx my mz'")
    v = [int(g) for g in match.groups()]
    for index, value in enumerate(v):
        if not INT16_MIN <= value <= INT16_MAX:
            raise TextFrameError(
                "range",
                f"text line {_show(line)}: {SENSOR_NAMES[index // 3]} {AXIS_NAMES[index % 3]} "
                f"value {value} outside int16 {INT16_MIN}..{INT16_MAX}",
            )
    return RawSample(
        (v[0], v[1], v[2]),
        (v[3], v[4], v[5]),
        (v[6], v[7], v[8]),
        None,
        _MAG_NEW,
        None,
        None,
        arrival_s,
    )


def format_sample(s: RawSample) -> bytes:
    """The line for ``s`` in the report's exact format (single spaces, ``\\n`` only).

    Only the counts are written; the format has no place for the rest of the sample.
    """
    values = (*s.accel, *s.gyro, *s.mag)
    if len(values) != 9 or not all(INT16_MIN <= int(x) <= INT16_MAX for x in values):
        raise ValueError(f"cannot format sample: expected 3x3 int16 counts, got {values}")
    return b"%d %d %d;%d %d %d;%d %d %d\n" % values


def _show(line: bytes, limit: int = 60) -> str:
    text = repr(bytes(line[:limit]))
    return text + ("..." if len(line) > limit else "")


def _diagnose(line: bytes) -> None:
    """Raise the specific error for a line the fast pattern rejected."""
    body = line[:-1] if line.endswith(b"\n") else line
    body = body[:-1] if body.endswith(b"\r") else body
    if not body.strip():
        raise TextFrameError("fields", "empty text line: expected 'ax ay az;gx gy gz;mx my mz'")
    sensors = body.split(b";")
    if len(sensors) != 3:
        raise TextFrameError(
            "fields",
            f"text line {_show(line)}: expected 3 sensors separated by ';' got {len(sensors)}",
        )
    for name, part in zip(SENSOR_NAMES, sensors, strict=True):
        tokens = part.replace(b"\t", b" ").split(b" ")
        tokens = [t for t in tokens if t]
        for token in tokens:
            if _TOKEN.fullmatch(token) is None:
                raise TextFrameError(
                    "number",
                    f"text line {_show(line)}: {name} value {_show(token, 20)} is not a decimal "
                    "integer",
                )
        if len(tokens) != 3:
            raise TextFrameError(
                "fields", f"text line {_show(line)}: {name}: expected 3 values got {len(tokens)}"
            )
