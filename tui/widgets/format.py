"""Number and text formatting shared by the widgets: fixed-width numbers, severity styles.

Angles arrive in radians and leave in degrees here, at the UI edge, as the design asks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from textual.content import Content

Part = str | tuple[str, str]
"""A piece of a readout line: plain text or (text, Textual style)."""
Line = Sequence[Part]

MISSING = "-"
"""What a number that is not known (NaN, not received) shows as."""

SEVERITY_STYLES: dict[int, str] = {
    0: "bold white on red",
    1: "bold white on red",
    2: "bold red",
    3: "red",
    4: "yellow",
    5: "cyan",
    6: "",
    7: "dim",
}
"""Log colours by MAV_SEVERITY (0 EMERGENCY .. 7 DEBUG)."""

STYLE_GOOD = "green"
STYLE_BAD = "bold red"
STYLE_DIM = "dim"
STYLE_WARNING = "bold black on yellow"
"""A condition the user should act on, highlighted so it is seen at a glance."""
STYLE_LABEL = "bold"
STYLE_STALE = "dim strike"
"""Every value shown while the link is lost: visibly old, not to be read as live."""
STALE_MARK = "STALE"


def num(value: float | None, width: int = 8, decimals: int = 2) -> str:
    """``value`` right-aligned in ``width`` with ``decimals``; MISSING for None/NaN/inf."""
    if value is None or not math.isfinite(value):
        return MISSING.rjust(width)
    return f"{value:{width}.{decimals}f}"


def deg(value_rad: float | None, width: int = 8, decimals: int = 2) -> str:
    """Radians (or rad/s) shown in degrees (deg/s)."""
    if value_rad is None:
        return num(None, width, decimals)
    return num(math.degrees(value_rad), width, decimals)


def norm3(x: float, y: float, z: float) -> float:
    return math.sqrt(x * x + y * y + z * z)


def severity_style(severity: int) -> str:
    return SEVERITY_STYLES.get(severity, "")


def assemble(lines: Sequence[Line]) -> Content:
    """Readout lines as one Content (no markup parsing, so brackets in texts stay text)."""
    parts: list[str | tuple[str, str]] = []
    for index, line in enumerate(lines):
        if index:
            parts.append("\n")
        parts.extend(line)
    return Content.assemble(*parts)


def stale(lines: Sequence[Line]) -> list[Line]:
    """``lines`` with every part in STYLE_STALE (the link is lost: nothing is live)."""
    out: list[Line] = []
    for line in lines:
        out.append([(part if isinstance(part, str) else part[0], STYLE_STALE) for part in line])
    return out


def line_key(lines: Sequence[Line]) -> tuple[tuple[Part, ...], ...]:
    """A hashable copy of ``lines``: a widget redraws only when this changes."""
    return tuple(tuple(line) for line in lines)
