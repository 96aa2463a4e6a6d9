"""What the simulated operator reads in a bridge's STATUSTEXT: the calibration prompts.

The words are ArduPilot's where ground stations expect them (six-position accelerometer: "Place
vehicle on its LEFT side and press any key.") and the bridge's own elsewhere (gyro scale: "Turn
the vehicle 2 full turns about its Y axis and put it back."; compass: "Turn the vehicle slowly
through all orientations..."; gyro, level, simple accelerometer: "Hold the vehicle still...").
A prompt may follow a reason ("The vehicle did not keep still (...). Place vehicle level and
press any key."), so each is searched for anywhere in the text.

``TextAssembler`` joins STATUSTEXTs sent in chunks (MAVLink 2 ``id`` and ``chunk_seq``: a text
longer than 50 characters goes out in pieces with one non-zero id; the last piece is shorter than
50 characters).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from bridge.records import AccelPosition

_POSITIONS = {
    "level": AccelPosition.LEVEL,
    "on its LEFT side": AccelPosition.LEFT,
    "on its RIGHT side": AccelPosition.RIGHT,
    "nose DOWN": AccelPosition.NOSEDOWN,
    "nose UP": AccelPosition.NOSEUP,
    "on its BACK": AccelPosition.BACK,
}
_POSITION_RE = re.compile(
    r"Place vehicle (level|on its LEFT side|on its RIGHT side|nose DOWN|nose UP|on its BACK)"
)
_TURNS_RE = re.compile(r"Turn the vehicle (\d+) full turns? about its ([XYZ]) axis")
_TUMBLE_RE = re.compile(r"through all orientations", re.IGNORECASE)
_STILL_RE = re.compile(r"\b(hold|keep)\b.*\bstill\b", re.IGNORECASE)
_LEVEL_RE = re.compile(r"\bplace the vehicle level\b|\bon a level surface\b", re.IGNORECASE)
_END_RE = re.compile(r"Calibration (successful|FAILED|cancelled)")

STATUSTEXT_CHUNK = 50
"""Characters in one STATUSTEXT's text field."""


@dataclass(frozen=True)
class Prompt:
    """A request read from a text: ``kind`` is "position" (``position``), "turns" (``axis``,
    ``turns``), "tumble", "still" (``level``: the text asks for a level surface), or "end"
    (``outcome``: "successful", "FAILED" or "cancelled"; ``level`` as for "still")."""

    kind: str
    position: AccelPosition | None = None
    axis: str = ""
    turns: int = 0
    level: bool = False
    outcome: str = ""


def parse_prompt(text: str) -> Prompt | None:
    """The request in ``text``, or None when it asks nothing of the person."""
    end = _END_RE.search(text)
    if end:
        return Prompt("end", level=bool(_LEVEL_RE.search(text)), outcome=end.group(1))
    match = _POSITION_RE.search(text)
    if match:
        return Prompt("position", position=_POSITIONS[match.group(1)])
    match = _TURNS_RE.search(text)
    if match:
        return Prompt("turns", axis=match.group(2), turns=int(match.group(1)))
    if _TUMBLE_RE.search(text):
        return Prompt("tumble")
    if _STILL_RE.search(text):
        return Prompt("still", level=bool(_LEVEL_RE.search(text)))
    return None


class TextAssembler:
    """Joins chunked STATUSTEXTs per (system, component); ``add`` returns a complete text or
    None while a chunked one is still coming. A chunk sequence that breaks off (a new id, or a
    gap in ``chunk_seq``) is handed over as far as it got, so nothing is lost silently."""

    def __init__(self) -> None:
        self._pending: dict[tuple[int, int], tuple[int, int, list[str]]] = {}
        self.broken = 0
        """Chunk sequences that broke off."""

    def add(self, source: tuple[int, int], text: str, text_id: int, chunk_seq: int) -> list[str]:
        """Complete texts after this chunk (usually none or one)."""
        done: list[str] = []
        pending = self._pending.pop(source, None)
        if pending is not None and (text_id != pending[0] or chunk_seq != pending[1] + 1):
            self.broken += 1
            done.append("".join(pending[2]))
            pending = None
        if text_id == 0:
            done.append(text)
            return done
        parts = [] if pending is None else pending[2]
        if pending is None and chunk_seq != 0:
            self.broken += 1  # the start was lost: keep what came
        parts.append(text)
        if len(text) < STATUSTEXT_CHUNK:
            done.append("".join(parts))
        else:
            self._pending[source] = (text_id, chunk_seq, parts)
        return done
