"""The monitor's top line: what it is, where it listens, the link state, and PAUSED.

Always visible (it is outside the scrolling panels), so the state of the link is seen whatever
panel one looks at: waiting for a heartbeat, connected, or lost and since when.
"""

from __future__ import annotations

from textual.content import Content
from textual.widgets import Static

from tui.telemetry import LinkSnapshot
from tui.widgets.format import STYLE_WARNING, Part
from tui.widgets.readouts import link_state_part


def bar_parts(snapshot: LinkSnapshot, paused: bool) -> list[Part]:
    parts: list[Part] = [
        ("imu-bridge monitor ", "bold"),
        f"{snapshot.url}  ",
        link_state_part(snapshot),
    ]
    if snapshot.vehicle is not None:
        parts.append(f"  system {snapshot.vehicle[0]}/{snapshot.vehicle[1]}")
    if snapshot.duplicate_vehicle:
        parts.append(("  TWO VEHICLES WITH THE SAME IDS", STYLE_WARNING))
    if paused:
        parts.append(("  PAUSED (p resumes)", "bold black on yellow"))
    return parts


class LinkBar(Static):
    DEFAULT_CSS = """
    LinkBar {
        height: 1;
        background: $panel;
        padding: 0 1;
    }
    """

    def __init__(self, *, id: str | None = None):
        super().__init__("", id=id, markup=False)
        self._key: object = None

    @property
    def text(self) -> str:
        content = self.content
        return content.plain if isinstance(content, Content) else str(content)

    def show(self, snapshot: LinkSnapshot, paused: bool) -> None:
        parts = bar_parts(snapshot, paused)
        key = tuple(parts)
        if key != self._key:
            self._key = key
            self.update(Content.assemble(*parts), layout=False)
