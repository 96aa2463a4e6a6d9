"""The log of STATUSTEXT lines and the monitor's own notes, coloured by MAV_SEVERITY."""

from __future__ import annotations

import time
from collections import deque

from rich.text import Text
from textual import events
from textual.widgets import RichLog

from tui.event_log import LogEntry
from tui.mavlink_names import severity_name
from tui.widgets.format import severity_style

ORIGIN_MARKS = {"vehicle": "bridge ", "monitor": "monitor"}
MAX_LINES = 1000
"""Lines kept on screen (older ones scroll away for good)."""
MIN_WIDTH = 20
"""RichLog renders at least this wide; its default (78) is wider than the panel and crops."""


def log_line(entry: LogEntry) -> Text:
    """One log line: local time, severity, origin, then the text in the severity's colour."""
    clock = time.strftime("%H:%M:%S", time.localtime(entry.wall_time))
    origin = ORIGIN_MARKS.get(entry.origin, entry.origin)
    line = Text()
    line.append(f"{clock} {severity_name(entry.severity):<9} {origin} ", style="dim")
    line.append(entry.text, style=severity_style(entry.severity))
    return line


class StatusLog(RichLog):
    """Appends ``LogEntry``s as they come; ``add`` skips entries it has shown already."""

    DEFAULT_CSS = """
    StatusLog {
        border: round $primary;
        height: 1fr;
    }
    """

    def __init__(self, *, id: str | None = None, classes: str | None = None):
        super().__init__(
            id=id,
            classes=classes,
            max_lines=MAX_LINES,
            min_width=MIN_WIDTH,
            wrap=True,
            markup=False,
            highlight=False,
        )
        self.border_title = "log: STATUSTEXT and monitor notes (7)"
        self.next_index = 0
        """Index of the next entry to show (``MavlinkClient.log_since`` pages on it)."""
        self.entries: deque[LogEntry] = deque(maxlen=MAX_LINES)
        self._wrapped_width = 0

    def add(self, entries: list[LogEntry]) -> None:
        for entry in entries:
            if entry.index < self.next_index:
                continue
            self.write(log_line(entry))
            self.entries.append(entry)
            self.next_index = entry.index + 1

    def on_resize(self, event: events.Resize) -> None:
        """Wrap every kept line again at the new width (RichLog keeps lines as wrapped when
        written, so without this the log keeps the width it had)."""
        width = self.scrollable_content_region.width
        if width == self._wrapped_width or not self.entries:
            self._wrapped_width = width
            return
        self._wrapped_width = width
        self.clear()
        for entry in self.entries:
            self.write(log_line(entry))

    @property
    def text(self) -> str:
        """The rendered lines as plain text (wrapped as on screen)."""
        return "\n".join(strip.text for strip in self.lines)
