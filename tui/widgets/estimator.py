"""The estimator readout: the bridge's EST_FLAGS as words, the compass warning highlighted.

Until the first EST_FLAGS arrives the rows say "unknown": a bridge that has not said is not a
bridge whose estimator is uninitialised, moving and undisturbed.
"""

from __future__ import annotations

from tui.estimator_state import EST_FLAGS_NAME, EstimatorState, estimator_state
from tui.telemetry import LinkSnapshot
from tui.widgets.format import STYLE_DIM, STYLE_WARNING, Line
from tui.widgets.readouts import STALE_AFTER_S, Readout, is_stale

UNKNOWN = "unknown"
LABELS = ("estimator ", "motion    ", "compass   ", "heading   ", "flags     ")
"""Row labels, padded so the values line up."""
DISTURBED_TEXT = "DISTURBED: ignored, heading on gyro"
"""MAG_DISTURBED: the estimator holds the heading on the gyro until the field is normal again;
the heading row still names the reference (north or the start) the gyro carries on from."""


def estimator_lines(snapshot: LinkSnapshot) -> list[Line]:
    """Initialised, at rest, compass disturbed, heading source, and the raw bits with their
    bridge time (s); each "unknown" before any EST_FLAGS."""
    state = estimator_state(snapshot)
    if state is None:
        values: list[Line] = [[(UNKNOWN, STYLE_DIM)] for _ in LABELS[:-1]]
        values.append([(f"no {EST_FLAGS_NAME} received yet", STYLE_DIM)])
    else:
        values = _known_values(state)
    return [[label, *value] for label, value in zip(LABELS, values, strict=True)]


def _known_values(state: EstimatorState) -> list[Line]:
    initialised: Line = ["initialised"] if state.initialised else [("NOT INITIALISED", "yellow")]
    motion: Line = ["at rest (still)"] if state.at_rest else ["not at rest"]
    compass: Line = (
        [(DISTURBED_TEXT, STYLE_WARNING)] if state.mag_disturbed else ["no disturbance detected"]
    )
    raw: Line = [f"0x{state.bits:02x} at bridge time {state.bridge_time_s:.2f} s"]
    return [initialised, motion, compass, [state.heading_source.value], raw]


def estimator_subtitle(snapshot: LinkSnapshot) -> str:
    """How old the shown flags are (they come at 1 Hz and on every change, so no rate)."""
    state = estimator_state(snapshot)
    if state is None:
        return f"no {EST_FLAGS_NAME} yet"
    if state.age_s > STALE_AFTER_S:
        return f"{EST_FLAGS_NAME} stale {state.age_s:.1f} s"
    return f"{EST_FLAGS_NAME} {state.age_s:.1f} s ago"


class EstimatorReadout(Readout):
    def __init__(self, *, id: str | None = None, classes: str | None = None):
        super().__init__("estimator state", id=id, classes=classes)

    def show(self, snapshot: LinkSnapshot) -> None:
        self.show_lines(estimator_lines(snapshot), estimator_subtitle(snapshot), is_stale(snapshot))
