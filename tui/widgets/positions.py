"""The steps of a stepped calibration, each shown done, current or pending: the six
accelerometer positions with a drawing of each (which face is up), or the three gyro-scale
axes with the live turn count."""

from __future__ import annotations

from rich.table import Table
from rich.text import Text
from textual.widgets import Static

from tui.calibration_kinds import AXES, POSITION_WORDS, SIX_POSITIONS
from tui.calibration_tracker import STEP_CURRENT, STEP_DONE

FACE_UP = {
    SIX_POSITIONS[0]: "TOP",
    SIX_POSITIONS[1]: "RIGHT",
    SIX_POSITIONS[2]: "LEFT",
    SIX_POSITIONS[3]: "TAIL",
    SIX_POSITIONS[4]: "NOSE",
    SIX_POSITIONS[5]: "BOTTOM",
}
"""The face of the vehicle that points up in each position."""
MARKS = {STEP_DONE: ("✓ done", "green"), STEP_CURRENT: ("▶ now", "bold yellow")}
PENDING = ("· to do", "dim")
CELL_WIDTH = 12
"""Columns per position cell, its gap included."""


def position_drawing(position: int) -> str:
    """The vehicle as a box with the face that points up named on its top."""
    face = FACE_UP[position]
    return f"   ↑ up\n┌───────┐\n│{face:^7}│\n└───────┘"


def _cell(title: str, body: str, state: str) -> Text:
    mark, style = MARKS.get(state, PENDING)
    text = Text(f"{title}\n", style="bold" if state == STEP_CURRENT else "")
    text.append(body + "\n", style=style if state != STEP_DONE else "green")
    text.append(mark, style=style)
    return text


class StepsView(Static):
    """``show_positions(states)`` or ``show_axes(states, turns_wanted, turns_now)``."""

    DEFAULT_CSS = """
    StepsView {
        height: auto;
    }
    """

    def show_positions(self, states: list[str]) -> None:
        """Six cells, as many to a row as fit the widget's width (all six from 72 columns)."""
        per_row = max(1, min(6, (self.size.width or 80) // CELL_WIDTH))
        table = Table.grid(padding=(0, 1))
        for _ in range(per_row):
            table.add_column(width=CELL_WIDTH - 1)
        cells = [
            _cell(POSITION_WORDS[position], position_drawing(position), state)
            for position, state in zip(SIX_POSITIONS, states, strict=True)
        ]
        for start in range(0, len(cells), per_row):
            row = cells[start : start + per_row]
            table.add_row(*row, *([""] * (per_row - len(row))))
        self.update(table)

    def show_axes(self, states: list[str], turns: int, turns_now: float | None) -> None:
        table = Table.grid(padding=(0, 3))
        cells = []
        for axis, state in zip(AXES, states, strict=True):
            table.add_column(width=18)
            unit = "turn" if turns == 1 else "turns"
            body = f"{turns} full {unit}\nabout {axis}"
            if state == STEP_CURRENT and turns_now is not None:
                body += f"\nturned {turns_now:.2f} of {turns}"
            cells.append(_cell(f"axis {axis}", body, state))
        table.add_row(*cells)
        self.update(table)
