"""The attitude at a glance: an artificial horizon, a heading tape, and roll, pitch and heading
in degrees with the body rates in deg/s.

One convention throughout the monitor: roll -180..180 deg (right wing down positive), pitch
-90..90 deg (nose up positive), heading 0..360 deg clockwise from north. The estimator's yaw
(ATTITUDE.yaw, -180..180) is shown as a heading; the bridge's tilt-compensated magnetic heading
(NAMED_VALUE_FLOAT MAG_HDG) beside it on the same 0..360 scale.
"""

from __future__ import annotations

import math
from typing import Any

from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.widgets import Static

from tui.telemetry import LinkSnapshot
from tui.widgets.format import STYLE_DIM, Line, deg, line_key, num
from tui.widgets.format import stale as stale_lines
from tui.widgets.horizon import Horizon, tape_text
from tui.widgets.readouts import Readout, is_stale, message_subtitle

MAG_HEADING_NAME = "MAG_HDG"
"""The bridge's NAMED_VALUE_FLOAT carrying the tilt-compensated magnetic heading (rad)."""


def heading_deg(angle_rad: float) -> float:
    """An angle in radians as a heading in degrees, 0 <= heading < 360."""
    return math.degrees(angle_rad) % 360.0


def attitude_lines(snapshot: LinkSnapshot) -> list[Line]:
    """Roll, pitch (deg), heading (deg, 0..360), body rates (deg/s), the magnetic heading."""
    att = snapshot.latest.get("ATTITUDE")
    lines: list[Line]
    if att is None:
        lines = [[("waiting for ATTITUDE", STYLE_DIM)]]
    else:
        lines = [
            ["roll    ", deg(att.roll, 7, 1), " deg  p ", deg(att.rollspeed, 7, 1), " deg/s"],
            ["pitch   ", deg(att.pitch, 7, 1), " deg  q ", deg(att.pitchspeed, 7, 1), " deg/s"],
            [
                "heading ",
                num(heading_deg(att.yaw), 7, 1),
                " deg  r ",
                deg(att.yawspeed, 7, 1),
                " deg/s",
            ],
        ]
    heading = snapshot.named_floats.get(MAG_HEADING_NAME)
    if heading is None or not math.isfinite(heading):
        lines.append(["mag hdg ", (f"no {MAG_HEADING_NAME} yet", STYLE_DIM)])
    else:
        lines.append(["mag hdg ", num(heading_deg(heading), 7, 1), f" deg ({MAG_HEADING_NAME})"])
    return lines


class HeadingTape(Static):
    """Two rows: the tape around the heading and a pointer with the heading in degrees."""

    DEFAULT_CSS = """
    HeadingTape {
        height: 2;
        width: 1fr;
    }
    HeadingTape.-stale {
        text-style: dim strike;
    }
    """

    def __init__(self, *, id: str | None = None):
        super().__init__("", id=id, markup=False)
        self._key: object = None
        self._heading: float | None = None

    def set_heading(self, heading: float | None, stale: bool) -> None:
        self._heading = heading
        self.set_class(stale, "-stale")
        self._redraw()

    def on_resize(self) -> None:
        self._redraw()

    def _redraw(self) -> None:
        width = self.size.width or 40
        shown = None if self._heading is None else round(self._heading, 1)
        key = (shown, width)
        if key == self._key:
            return
        self._key = key
        if shown is None:
            self.update("no heading yet", layout=False)
        else:
            top, bottom = tape_text(shown, width)
            self.update(f"{top}\n{bottom}", layout=False)


class AttitudePanel(Vertical):
    """Horizon on the left; numbers and heading tape on the right. Focusable (a panel of the
    monitor one can jump to)."""

    can_focus = True

    DEFAULT_CSS = """
    AttitudePanel {
        border: round $primary;
        padding: 0 1;
        height: auto;
    }
    AttitudePanel:focus {
        border: round $accent;
    }
    AttitudePanel.-stale {
        border: round $error 60%;
    }
    AttitudePanel > Horizontal {
        height: auto;
    }
    AttitudePanel Horizon {
        width: 1fr;
        max-width: 40;
        height: 8;
    }
    AttitudePanel #attitude-side {
        width: 39;
        height: auto;
        padding-left: 1;
    }
    AttitudePanel #attitude-text {
        border: none;
        padding: 0;
    }
    """

    def __init__(self, *, id: str | None = None, classes: str | None = None):
        super().__init__(id=id, classes=classes)
        self.border_title = "attitude (1)"
        self._last_attitude: Any = None
        self._key: object = None

    def compose(self) -> ComposeResult:
        with Horizontal():
            yield Horizon(id="horizon")
            with Vertical(id="attitude-side"):
                yield Readout("", id="attitude-text")
                yield HeadingTape(id="tape")

    @property
    def text(self) -> str:
        return self.query_one("#attitude-text", Readout).text

    def show(self, snapshot: LinkSnapshot) -> None:
        stale = is_stale(snapshot)
        lines = attitude_lines(snapshot)
        subtitle = message_subtitle(snapshot, "ATTITUDE")
        key = (line_key(lines), subtitle, stale)
        if key == self._key:
            return
        self._key = key
        text = self.query_one("#attitude-text", Readout)
        text.show_lines(stale_lines(lines) if stale else lines)
        self.border_subtitle = f"STALE: {subtitle}" if stale else subtitle
        self.set_class(stale, "-stale")
        att = snapshot.latest.get("ATTITUDE")
        horizon = self.query_one(Horizon)
        tape = self.query_one(HeadingTape)
        if att is None:
            horizon.set_attitude(None, None, stale)
            tape.set_heading(None, stale)
        else:
            horizon.set_attitude(att.roll, att.pitch, stale)
            tape.set_heading(heading_deg(att.yaw), stale)
