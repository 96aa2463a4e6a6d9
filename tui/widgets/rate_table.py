"""The table of every message type received (id, receive rate in Hz, count), where a row is
chosen to change that stream's rate (+ / -, or a typed rate) or to inspect its fields.

Rows are added when a type first arrives and their cells updated in place when they change; the
table is never rebuilt, so the cursor stays on the chosen row.
"""

from __future__ import annotations

from typing import ClassVar

from textual import events
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.message import Message
from textual.widgets import DataTable, Input

from tui.telemetry import LinkSnapshot
from tui.widgets.stream_control import parse_rate

COLUMNS: tuple[tuple[str, int], ...] = (("message", 19), ("id", 4), ("rate Hz", 7), ("count", 8))
"""Column names and widths (the longest name, ATTITUDE_QUATERNION, is 19 characters)."""


def rate_rows(snapshot: LinkSnapshot) -> list[tuple[str, str, str, str]]:
    """One row per message type, sorted by name; the rate over the client's sliding window."""
    rows = []
    for kind in sorted(snapshot.counts):
        msg_id = snapshot.message_ids.get(kind)
        rows.append(
            (
                kind,
                "" if msg_id is None else str(msg_id),
                f"{snapshot.rates_hz.get(kind, 0.0):7.1f}",
                f"{snapshot.counts[kind]:8d}",
            )
        )
    return rows


class RateTable(DataTable[str]):
    """Message rates; the cursor picks a row for the keys below."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("plus,equals_sign", "faster", "Rate +"),
        Binding("minus", "slower", "Rate -"),
        Binding("e", "edit_rate", "Type rate"),
        Binding("i", "inspect", "Inspect"),
    ]

    class RateRequest(Message):
        """The user asked for ``kind`` at ``rate_hz`` (None: default; "step": +/-)."""

        def __init__(self, kind: str, up: bool | None) -> None:
            super().__init__()
            self.kind = kind
            self.up = up

    class Inspect(Message):
        def __init__(self, kind: str) -> None:
            super().__init__()
            self.kind = kind

    DEFAULT_CSS = """
    RateTable {
        height: auto;
        max-height: 24;
    }
    """

    def __init__(self, *, id: str | None = None, classes: str | None = None):
        super().__init__(id=id, classes=classes, cursor_type="row", zebra_stripes=True)
        self._cells: dict[str, tuple[str, ...]] = {}

    def on_mount(self) -> None:
        for name, width in COLUMNS:
            self.add_column(name, key=name, width=width)

    def show(self, snapshot: LinkSnapshot) -> None:
        added = False
        for row in rate_rows(snapshot):
            kind = row[0]
            old = self._cells.get(kind)
            if old is None:
                self.add_row(*row, key=kind)
                added = True
            elif old != row:
                for (name, _), new, was in zip(COLUMNS, row, old, strict=True):
                    if new != was:
                        self.update_cell(kind, name, new)
            self._cells[kind] = row
        if added:
            chosen = self.chosen_kind
            self.sort("message")
            if chosen is not None:
                self.move_cursor(row=self.get_row_index(chosen))

    @property
    def chosen_kind(self) -> str | None:
        """The message type under the cursor, None in an empty table."""
        if not self.row_count:
            return None
        row_key, _ = self.coordinate_to_cell_key(self.cursor_coordinate)
        return None if row_key.value is None else str(row_key.value)

    def rows_text(self) -> list[tuple[str, ...]]:
        """The table's cells as shown, row by row (padding stripped)."""
        return [
            tuple(str(cell).strip() for cell in self.get_row_at(i)) for i in range(self.row_count)
        ]

    def _ask(self, up: bool | None) -> None:
        kind = self.chosen_kind
        if kind is not None:
            self.post_message(self.RateRequest(kind, up))

    def action_faster(self) -> None:
        self._ask(True)

    def action_slower(self) -> None:
        self._ask(False)

    def action_edit_rate(self) -> None:
        kind = self.chosen_kind
        if kind is not None and isinstance(self.parent, MessagesPanel):
            self.parent.edit_rate(kind)

    def action_inspect(self) -> None:
        kind = self.chosen_kind
        if kind is not None:
            self.post_message(self.Inspect(kind))

    def on_data_table_row_selected(self, event: DataTable.RowSelected) -> None:
        event.stop()
        self.action_inspect()


class MessagesPanel(Vertical):
    """The rate table above a rate entry that appears on ``e``."""

    class RateTyped(Message):
        def __init__(self, kind: str, rate_hz: float | None) -> None:
            super().__init__()
            self.kind = kind
            self.rate_hz = rate_hz

    DEFAULT_CSS = """
    MessagesPanel {
        border: round $primary;
        height: auto;
    }
    MessagesPanel:focus-within {
        border: round $accent;
    }
    MessagesPanel Input {
        display: none;
    }
    MessagesPanel Input.-editing {
        display: block;
    }
    """

    def __init__(self, *, id: str | None = None):
        super().__init__(id=id)
        self.border_title = "messages (6)"
        self.border_subtitle = "+/- rate  e type rate  i/enter inspect"
        self._editing: str | None = None

    def compose(self) -> ComposeResult:
        yield RateTable(id="rates")
        yield Input(id="rate-input")

    def show(self, snapshot: LinkSnapshot) -> None:
        self.query_one(RateTable).show(snapshot)

    def edit_rate(self, kind: str) -> None:
        self._editing = kind
        entry = self.query_one(Input)
        entry.placeholder = f"{kind}: rate in Hz (0 stops, 'default'), Enter sends, Esc cancels"
        entry.value = ""
        entry.add_class("-editing")
        entry.focus()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        kind = self._editing
        try:
            rate = parse_rate(event.value)
        except ValueError as exc:
            self.notify(str(exc), severity="error")
            return
        self._close_entry()
        if kind is not None:
            self.post_message(self.RateTyped(kind, rate))

    def on_key(self, event: events.Key) -> None:
        if event.key == "escape" and self._editing is not None:
            event.stop()
            self._close_entry()

    def _close_entry(self) -> None:
        self._editing = None
        self.query_one(Input).remove_class("-editing")
        self.query_one(RateTable).focus()
