"""The parameters as a table: name, value, unit and range, one row each, filtered.

Rows are keyed by parameter name, so the cursor stays on the same parameter while values
arrive or the filter changes; values are updated in place, rows rebuilt only when the set of
shown names changes.
"""

from __future__ import annotations

from collections.abc import Sequence

from textual.widgets import DataTable

from tui.param_metadata import ParamMetadata
from tui.param_state import ParamEntry
from tui.param_values import format_range, format_value

__all__ = ["ParamTable", "matches_filter"]

COLUMNS = (("name", "Name"), ("value", "Value"), ("unit", "Unit"), ("range", "Range"))


def matches_filter(entry: ParamEntry, metadata: ParamMetadata, text: str) -> bool:
    """True when ``text`` (any case) is in the name or, with metadata, a description."""
    needle = text.strip().lower()
    if not needle:
        return True
    if needle in entry.name.lower():
        return True
    meta = metadata.get(entry.name)
    return meta is not None and meta.matches(needle)


class ParamTable(DataTable[str]):
    """See the module docstring. ``show`` copies the client's entries in."""

    DEFAULT_CSS = """
    ParamTable {
        height: 1fr;
    }
    """

    def __init__(self, metadata: ParamMetadata, *, id: str | None = None) -> None:
        super().__init__(cursor_type="row", zebra_stripes=True, id=id)
        self.metadata = metadata
        self._shown: list[str] = []
        self._values: dict[str, str] = {}

    def on_mount(self) -> None:
        for key, label in COLUMNS:
            self.add_column(label, key=key)

    @property
    def shown(self) -> list[str]:
        """The names in the table, top to bottom."""
        return list(self._shown)

    @property
    def selected(self) -> str | None:
        """The name under the cursor, or None when the table is empty."""
        if not self._shown or not (0 <= self.cursor_row < len(self._shown)):
            return None
        return self._shown[self.cursor_row]

    def show(self, entries: Sequence[ParamEntry], filter_text: str) -> None:
        """Show the ``entries`` that match ``filter_text``, in their order."""
        visible = [e for e in entries if matches_filter(e, self.metadata, filter_text)]
        names = [e.name for e in visible]
        if names != self._shown:
            self._rebuild(visible)
            return
        for entry in visible:
            text = format_value(entry.value, self.metadata.get(entry.name))
            if self._values.get(entry.name) != text:
                self._values[entry.name] = text
                self.update_cell(entry.name, "value", text)

    def _rebuild(self, visible: Sequence[ParamEntry]) -> None:
        keep = self.selected
        self.clear()
        self._shown = [e.name for e in visible]
        self._values = {}
        for entry in visible:
            meta = self.metadata.get(entry.name)
            text = format_value(entry.value, meta)
            self._values[entry.name] = text
            unit = meta.units if meta is not None else ""
            self.add_row(entry.name, text, unit, format_range(meta), key=entry.name)
        if keep in self._shown:
            self.move_cursor(row=self._shown.index(keep))
