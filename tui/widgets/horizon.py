"""An artificial horizon and a heading tape drawn with terminal characters.

The horizon uses half blocks (two square-ish pixels per cell, one above the other): sky above
the horizon line, ground below, the line turned by the roll and moved by the pitch as a pilot
sees it (roll right: the horizon turns left; nose up: it sinks). The tape shows the heading in
degrees 0..360 (0 = north, clockwise), the convention of every heading on the monitor.
Both redraw only when what they show moves by a visible amount.
"""

from __future__ import annotations

import math

from rich.segment import Segment
from rich.style import Style
from textual.strip import Strip
from textual.widget import Widget

PITCH_SPAN_DEG = 30.0
"""Pitch that moves the horizon from the centre to the top or bottom edge."""
SKY, GROUND = "#3070b0", "#7a5230"
SKY_STALE, GROUND_STALE = "#3a3a3a", "#262626"
MARKER_STYLE = Style(color="yellow", bold=True)
MARKER = "\u2500\u2500\u2500\u25c6\u2500\u2500\u2500"
"""The aircraft symbol at the centre: wings and the nose."""
UPPER_HALF = "\u2580"


def sky_mask(width: int, height: int, roll_rad: float, pitch_rad: float) -> list[list[bool]]:
    """Which of the ``width`` x ``2 * height`` half-cell pixels (rows top first) are sky."""
    rows = 2 * height
    cx, cy = (width - 1) / 2.0, (rows - 1) / 2.0
    pitch_px = math.degrees(pitch_rad) / PITCH_SPAN_DEG * (rows / 2.0)
    cos_r, sin_r = math.cos(roll_rad), math.sin(roll_rad)
    mask = []
    for j in range(rows):
        y = cy - j
        mask.append([y * cos_r - (i - cx) * sin_r + pitch_px > 0 for i in range(width)])
    return mask


class Horizon(Widget):
    """The artificial horizon; ``set_attitude`` in radians, ``stale`` greys it out."""

    DEFAULT_CSS = """
    Horizon {
        width: 1fr;
        height: 9;
        min-width: 11;
    }
    """

    def __init__(self, *, id: str | None = None, classes: str | None = None):
        super().__init__(id=id, classes=classes)
        self._attitude: tuple[float, float] | None = None
        self._stale = False
        self._key: object = None
        self._strips: list[Strip] = []

    def set_attitude(self, roll_rad: float | None, pitch_rad: float | None, stale: bool) -> None:
        known = roll_rad is not None and pitch_rad is not None
        if known and math.isfinite(roll_rad or 0.0) and math.isfinite(pitch_rad or 0.0):
            self._attitude = (float(roll_rad or 0.0), float(pitch_rad or 0.0))
        else:
            self._attitude = None
        self._stale = stale
        key = self._draw_key()
        if key != self._key:
            self._key = key
            self._strips = []
            self.refresh()

    def _draw_key(self) -> object:
        if self._attitude is None:
            return (None, self._stale, self.size)
        roll, pitch = self._attitude
        # Half a degree of roll or pitch is below a pixel at any size the panel has.
        return (
            round(math.degrees(roll) * 2),
            round(math.degrees(pitch) * 2),
            self._stale,
            self.size,
        )

    def on_resize(self) -> None:
        self._strips = []
        self._key = self._draw_key()

    def render_line(self, y: int) -> Strip:
        width, height = self.size
        if not self._strips or len(self._strips) != height:
            self._strips = self._draw(width, height)
        return self._strips[y] if 0 <= y < len(self._strips) else Strip.blank(width)

    def _draw(self, width: int, height: int) -> list[Strip]:
        if width <= 0 or height <= 0:
            return []
        sky_color, ground_color = (SKY_STALE, GROUND_STALE) if self._stale else (SKY, GROUND)
        if self._attitude is None:
            blank = Style(bgcolor=GROUND_STALE)
            strips = [Strip([Segment(" " * width, blank)], width) for _ in range(height)]
            text = " no attitude "[:width]
            mid = height // 2
            left = (width - len(text)) // 2
            strips[mid] = Strip(
                [
                    Segment(" " * left, blank),
                    Segment(text, Style(color="grey70", bgcolor=GROUND_STALE)),
                    Segment(" " * (width - left - len(text)), blank),
                ],
                width,
            )
            return strips
        mask = sky_mask(width, height, *self._attitude)
        styles = {
            (True, True): Style(bgcolor=sky_color),
            (False, False): Style(bgcolor=ground_color),
            (True, False): Style(color=sky_color, bgcolor=ground_color),
            (False, True): Style(color=ground_color, bgcolor=sky_color),
        }
        strips = []
        marker_row = (height - 1) // 2
        marker_left = (width - len(MARKER)) // 2
        for row in range(height):
            top, bottom = mask[2 * row], mask[2 * row + 1]
            cells = [
                (" " if t == b else UPPER_HALF, styles[(t, b)])
                for t, b in zip(top, bottom, strict=True)
            ]
            if row == marker_row and width >= len(MARKER):
                for k, char in enumerate(MARKER):
                    _, style = cells[marker_left + k]
                    cells[marker_left + k] = (char, style + MARKER_STYLE)
            strips.append(Strip(_merge(cells), width))
        return strips


def _merge(cells: list[tuple[str, Style]]) -> list[Segment]:
    """Runs of cells with one style as one segment each (a few segments per row)."""
    segments: list[Segment] = []
    run_text, run_style = "", None
    for char, style in cells:
        if style is run_style or style == run_style:
            run_text += char
            continue
        if run_text:
            segments.append(Segment(run_text, run_style))
        run_text, run_style = char, style
    if run_text:
        segments.append(Segment(run_text, run_style))
    return segments


CARDINALS = {0: "N", 45: "NE", 90: "E", 135: "SE", 180: "S", 225: "SW", 270: "W", 315: "NW"}
DEG_PER_CELL = 3.0


def tape_text(heading_deg: float, width: int) -> tuple[str, str]:
    """The tape's two rows: ticks every 15 deg with labels every 45 deg (cardinals) centred on
    ``heading_deg`` (0..360), and the pointer row with the heading under it."""
    centre = width // 2
    marks = [" "] * width
    for col in range(width):
        angle = heading_deg + (col - centre) * DEG_PER_CELL
        step = round(angle / 15.0) * 15.0
        if abs(angle - step) < DEG_PER_CELL / 2:
            marks[col] = "|" if int(step) % 45 else ":"
    for col in range(width):
        angle = heading_deg + (col - centre) * DEG_PER_CELL
        step = round(angle / 45.0) * 45.0
        if abs(angle - step) < DEG_PER_CELL / 2:
            label = CARDINALS[int(step) % 360]
            start = col - len(label) // 2
            for k, char in enumerate(label):
                if 0 <= start + k < width:
                    marks[start + k] = char
    pointer = f"\u25b2 {heading_deg % 360.0:05.1f}\u00b0"
    row2 = (" " * max(centre, 0) + pointer)[:width]
    return "".join(marks), row2.ljust(width)
