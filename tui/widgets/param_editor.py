"""The dialog that edits one parameter: what it is, its range or choices, and an input that is
checked as it is typed (``tui.param_values.parse_value``), so a value the metadata does not
allow never leaves the terminal.

``ParamEditScreen(entry, meta)`` dismisses with the ``ParsedValue`` to write (Enter on a valid
value) or None (``escape``). The caller asks for confirmation and sends it.
"""

from __future__ import annotations

from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical, VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Input, Label, Static

from tui.param_metadata import ParamMeta
from tui.param_state import ParamEntry
from tui.param_values import (
    ParsedValue,
    format_number,
    format_range,
    format_value,
    parse_value,
)

__all__ = ["ParamEditScreen", "describe_parameter"]


def describe_parameter(name: str, meta: ParamMeta | None) -> str:
    """What a parameter is, from its metadata, in a few lines (plain text)."""
    if meta is None:
        return f"{name}: no description in the bridge's parameter metadata."
    lines = [f"{name}: {meta.short_desc}" if meta.short_desc else name]
    if meta.long_desc and meta.long_desc != meta.short_desc:
        lines.append(meta.long_desc)
    facts = []
    span = format_range(meta)
    if span:
        facts.append(f"range {span}{' ' + meta.units if meta.units else ''}")
    if meta.default is not None:
        facts.append(f"default {format_value(meta.default, meta)}")
    facts.append("whole numbers" if meta.is_integer else "decimal")
    if meta.group:
        facts.append(f"group {meta.group}")
    lines.append("; ".join(facts))
    return "\n".join(lines)


def choices_text(meta: ParamMeta | None) -> str:
    """The enumeration's choices, one per line ("10  ROLL_180_YAW_90"), or ""."""
    if meta is None or not meta.values:
        return ""
    return "\n".join(f"{number:>4}  {label}" for number, label in sorted(meta.values.items()))


class ParamEditScreen(ModalScreen[ParsedValue | None]):
    """See the module docstring."""

    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape", "cancel", "Cancel")]

    DEFAULT_CSS = """
    ParamEditScreen {
        align: center middle;
    }
    ParamEditScreen #edit-dialog {
        width: 76;
        max-width: 100%;
        height: auto;
        max-height: 100%;
        border: thick $accent;
        background: $surface;
        padding: 0 1;
    }
    ParamEditScreen #edit-about {
        height: auto;
        max-height: 6;
    }
    ParamEditScreen #edit-choices {
        height: auto;
        max-height: 8;
        border: round $primary;
    }
    ParamEditScreen #edit-check {
        height: auto;
    }
    ParamEditScreen #edit-check.invalid {
        color: $error;
    }
    ParamEditScreen #edit-check.valid {
        color: $success;
    }
    """

    def __init__(self, entry: ParamEntry, meta: ParamMeta | None) -> None:
        super().__init__()
        self.entry = entry
        self.meta = meta
        self.parsed: ParsedValue | str = parse_value(
            format_value(entry.value, meta), meta, entry.name
        )

    def compose(self) -> ComposeResult:
        with Vertical(id="edit-dialog"):
            yield Static(describe_parameter(self.entry.name, self.meta), id="edit-about")
            current = format_value(self.entry.value, self.meta)
            yield Label(f"Now {current}. New value (Enter to write, escape to cancel):")
            choices = choices_text(self.meta)
            if choices:
                with VerticalScroll(id="edit-choices"):
                    yield Static(choices)
            yield Input(value=format_number(self.entry.value), id="edit-value")
            yield Static("", id="edit-check")

    def on_mount(self) -> None:
        self.query_one("#edit-value", Input).focus()
        self._check(self.query_one("#edit-value", Input).value)

    def on_input_changed(self, event: Input.Changed) -> None:
        self._check(event.value)

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self._check(event.value)
        if isinstance(self.parsed, ParsedValue):
            self.dismiss(self.parsed)

    def _check(self, text: str) -> None:
        self.parsed = parse_value(text, self.meta, self.entry.name)
        check = self.query_one("#edit-check", Static)
        if isinstance(self.parsed, ParsedValue):
            check.update(f"OK: {self.parsed.text}")
            check.set_class(False, "invalid")
            check.set_class(True, "valid")
        else:
            check.update(f"Cannot send: {self.parsed}")
            check.set_class(True, "invalid")
            check.set_class(False, "valid")

    def action_cancel(self) -> None:
        self.dismiss(None)
