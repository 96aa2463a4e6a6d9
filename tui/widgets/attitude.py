"""The attitude readout: ATTITUDE in degrees and deg/s, the MAG_HDG heading, and sparklines of
the recent roll and pitch."""

from __future__ import annotations

import math
from collections import deque
from statistics import fmean
from typing import Any

from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.widgets import Label, Sparkline

from tui.telemetry import LinkSnapshot
from tui.widgets.format import STYLE_DIM, Line, deg
from tui.widgets.readouts import Readout, message_subtitle

MAG_HEADING_NAME = "MAG_HDG"
"""The bridge's NAMED_VALUE_FLOAT carrying the tilt-compensated magnetic heading (rad)."""
DEFAULT_HISTORY_POINTS = 120
"""Roll/pitch points kept for the sparklines (one per new ATTITUDE seen at a screen refresh)."""


def attitude_lines(snapshot: LinkSnapshot) -> list[Line]:
    """Roll, pitch, yaw (deg), body rates (deg/s) and the magnetic heading (deg, 0..360)."""
    att = snapshot.latest.get("ATTITUDE")
    lines: list[Line]
    if att is None:
        lines = [[("waiting for ATTITUDE", STYLE_DIM)]]
    else:
        lines = [
            ["roll  ", deg(att.roll, 9, 2), " deg    p ", deg(att.rollspeed, 9, 2), " deg/s"],
            ["pitch ", deg(att.pitch, 9, 2), " deg    q ", deg(att.pitchspeed, 9, 2), " deg/s"],
            ["yaw   ", deg(att.yaw, 9, 2), " deg    r ", deg(att.yawspeed, 9, 2), " deg/s"],
        ]
    heading = snapshot.named_floats.get(MAG_HEADING_NAME)
    if heading is None or not math.isfinite(heading):
        lines.append(["mag heading ", (f"no {MAG_HEADING_NAME} yet", STYLE_DIM)])
    else:
        heading_deg = math.degrees(heading) % 360.0
        lines.append(["mag heading ", f"{heading_deg:.1f} deg ({MAG_HEADING_NAME})"])
    return lines


class AttitudePanel(Vertical):
    """Attitude text above two labelled sparklines (roll, pitch) with their shown range."""

    DEFAULT_CSS = """
    AttitudePanel {
        border: round $primary;
        padding: 0 1;
        height: auto;
    }
    AttitudePanel > Readout {
        border: none;
        padding: 0;
    }
    AttitudePanel > Horizontal {
        height: 1;
    }
    AttitudePanel .spark-label {
        width: 6;
    }
    AttitudePanel Sparkline {
        width: 1fr;
    }
    AttitudePanel .spark-range {
        width: 22;
        padding-left: 1;
    }
    """

    def __init__(
        self,
        history_points: int = DEFAULT_HISTORY_POINTS,
        *,
        id: str | None = None,
        classes: str | None = None,
    ):
        super().__init__(id=id, classes=classes)
        self.border_title = "attitude"
        self._roll_deg: deque[float] = deque(maxlen=history_points)
        self._pitch_deg: deque[float] = deque(maxlen=history_points)
        self._last_attitude: Any = None

    def compose(self) -> ComposeResult:
        yield Readout("", id="attitude-text")
        with Horizontal():
            yield Label("roll", classes="spark-label")
            yield Sparkline([], summary_function=fmean, id="roll-spark")
            yield Label("", id="roll-range", classes="spark-range")
        with Horizontal():
            yield Label("pitch", classes="spark-label")
            yield Sparkline([], summary_function=fmean, id="pitch-spark")
            yield Label("", id="pitch-range", classes="spark-range")

    @property
    def text(self) -> str:
        return self.query_one("#attitude-text", Readout).text

    @property
    def roll_history_deg(self) -> list[float]:
        return list(self._roll_deg)

    @property
    def pitch_history_deg(self) -> list[float]:
        return list(self._pitch_deg)

    def show(self, snapshot: LinkSnapshot) -> None:
        self.query_one("#attitude-text", Readout).show_lines(attitude_lines(snapshot))
        self.border_subtitle = message_subtitle(snapshot, "ATTITUDE")
        att = snapshot.latest.get("ATTITUDE")
        if att is None or att is self._last_attitude:
            return  # no new ATTITUDE since the last refresh: the history does not move
        self._last_attitude = att
        self._roll_deg.append(math.degrees(att.roll))
        self._pitch_deg.append(math.degrees(att.pitch))
        for name, history in (("roll", self._roll_deg), ("pitch", self._pitch_deg)):
            self.query_one(f"#{name}-spark", Sparkline).data = list(history)
            low, high = min(history), max(history)
            self.query_one(f"#{name}-range", Label).update(f"{low:.1f} .. {high:.1f} deg")
