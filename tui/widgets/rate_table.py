"""A table of every message type received: its id, receive rate (Hz) and count."""

from __future__ import annotations

from textual.widgets import DataTable

from tui.telemetry import LinkSnapshot

COLUMNS: tuple[str, ...] = ("message", "id", "rate Hz", "count")


def rate_rows(snapshot: LinkSnapshot) -> list[tuple[str, str, str, str]]:
    """One row per message type, sorted by name; the rate over the client's sliding window."""
    rows = []
    for kind in sorted(snapshot.counts):
        msg_id = snapshot.message_ids.get(kind)
        rows.append(
            (
                kind,
                "" if msg_id is None else str(msg_id),
                f"{snapshot.rates_hz.get(kind, 0.0):.1f}",
                str(snapshot.counts[kind]),
            )
        )
    return rows


class RateTable(DataTable[str]):
    """Message rates, redrawn on every ``show``; no cursor (nothing to select)."""

    DEFAULT_CSS = """
    RateTable {
        border: round $primary;
        height: auto;
    }
    """

    def __init__(self, *, id: str | None = None, classes: str | None = None):
        super().__init__(
            id=id, classes=classes, cursor_type="none", zebra_stripes=True, show_cursor=False
        )
        self.border_title = "message rates"

    def on_mount(self) -> None:
        for name in COLUMNS:
            self.add_column(name, key=name)

    def show(self, snapshot: LinkSnapshot) -> None:
        rows = rate_rows(snapshot)
        self.clear()
        for row in rows:
            self.add_row(*row, key=row[0])
        self.border_subtitle = f"{len(rows)} types" if rows else "nothing received yet"

    def rows_text(self) -> list[tuple[str, ...]]:
        """The table's cells as shown, row by row."""
        return [tuple(str(cell) for cell in self.get_row_at(i)) for i in range(self.row_count)]
