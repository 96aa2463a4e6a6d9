"""The compass coverage map: MAG_CAL_PROGRESS.completion_mask's 80 sphere sections (10 bytes,
one bit each, ArduPilot's AP_GeodesicGrid numbering) drawn as a map of the directions the field
has been seen from, filling in while the person rotates the device.

Each character cell is a direction (rows: from the device's up, -z, at the top to its down at
the bottom; columns: all the way round, starting at its front); it is filled when the section
that direction belongs to is covered.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import all as dialect
from rich.text import Text
from textual.widgets import Static

from bridge.calibration import geodesic

COLUMNS, ROWS = 40, 8
STEPS = {
    dialect.MAG_CAL_RUNNING_STEP_ONE: "pass 1 of 2",
    dialect.MAG_CAL_RUNNING_STEP_TWO: "pass 2 of 2 (the map fills again)",
}


def _cell_sections(columns: int = COLUMNS, rows: int = ROWS) -> np.ndarray:
    """(rows, columns) section number of each cell's centre direction."""
    lat = math.pi / 2 - (np.arange(rows) + 0.5) * math.pi / rows
    lon = -math.pi + (np.arange(columns) + 0.5) * 2 * math.pi / columns
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    # up is -z in FRD; longitude 0 is the front (+x), 90 deg the right (+y)
    vectors = np.stack([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), -np.sin(la)], axis=-1)
    return geodesic.sections(vectors.reshape(-1, 3)).reshape(rows, columns)


CELLS = _cell_sections()


def covered(mask: bytes) -> set[int]:
    """Section numbers whose bit is set."""
    return {
        i for i in range(geodesic.SECTIONS) if i // 8 < len(mask) and mask[i // 8] >> (i % 8) & 1
    }


def render(mask: bytes) -> Text:
    done = covered(mask)
    text = Text()
    labels = {0: " up", ROWS - 1: " down"}
    for r in range(ROWS):
        for c in range(COLUMNS):
            if int(CELLS[r, c]) in done:
                text.append("█", style="green")
            else:
                text.append("░", style="grey42")
        text.append(labels.get(r, "") + "\n")
    text.append(
        "back".ljust(COLUMNS // 4)
        + "left".ljust(COLUMNS // 4)
        + "front".ljust(COLUMNS // 4)
        + "right"
    )
    return text


class CoverageMap(Static):
    """``show(mask, attempt)``."""

    DEFAULT_CSS = """
    CoverageMap {
        height: auto;
        width: auto;
    }
    """

    def show(self, mask: bytes, attempt: int, status: int = 0) -> None:
        """``status`` is MAG_CAL_PROGRESS.cal_status: the fit's second step collects afresh,
        so the map starts filling again then (and says so)."""
        text = render(mask)
        count = len(covered(mask))
        text.append(f"\n{count} of {geodesic.SECTIONS} sections covered")
        step = STEPS.get(status)
        if step:
            text.append(f" · {step}")
        if attempt:
            text.append(f" · attempt {attempt}")
        self.update(text)
