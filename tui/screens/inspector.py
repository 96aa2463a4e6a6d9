"""The message inspector: every field of the latest message of one type, live.

Values are shown as pymavlink decoded them (the wire units, with the unit the dialect gives
each field), so what is seen here is exactly what a ground station gets.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Static

__all__ = ["InspectorScreen", "field_lines"]

REFRESH_HZ = 5.0


def format_value(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.6g}"
    if isinstance(value, (bytes, bytearray)):
        return repr(bytes(value))
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    return str(value)


def field_lines(msg: Any) -> list[str]:
    """``name  value  unit`` for every field of ``msg``, in the message's field order."""
    names = list(getattr(msg, "fieldnames", []) or msg.get_fieldnames())
    units = getattr(msg, "fieldunits_by_name", {}) or {}
    width = max((len(n) for n in names), default=0)
    lines = []
    for name in names:
        unit = units.get(name, "")
        value = format_value(getattr(msg, name, None))
        lines.append(f"{name:<{width}}  {value}{'  ' + unit if unit else ''}")
    return lines


def header_line(msg: Any, age_s: float | None) -> str:
    age = "" if age_s is None else f", {age_s:.1f} s ago"
    return (
        f"{msg.get_type()} (id {msg.get_msgId()}) from system {msg.get_srcSystem()}, "
        f"component {msg.get_srcComponent()}, seq {msg.get_seq()}{age}"
    )


class InspectorScreen(ModalScreen[None]):
    """All fields of the latest ``kind`` message; ``latest(kind)`` gives it (the client's
    ``latest``), ``age(kind)`` its age in s. Escape closes."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("escape,q", "close", "Close inspector"),
    ]

    DEFAULT_CSS = """
    InspectorScreen {
        align: center middle;
    }
    InspectorScreen #inspector {
        width: 90%;
        max-width: 120;
        height: auto;
        max-height: 90%;
        border: thick $primary;
        background: $surface;
        padding: 0 1;
    }
    """

    def __init__(
        self,
        kind: str,
        latest: Callable[[str], Any | None],
        age: Callable[[str], float | None] = lambda kind: None,
    ) -> None:
        super().__init__()
        self.kind = kind
        self._latest = latest
        self._age = age
        self._shown: Any = None

    def compose(self) -> ComposeResult:
        with VerticalScroll(id="inspector") as scroll:
            scroll.border_title = f"{self.kind}: all fields"
            scroll.border_subtitle = "escape closes"
            yield Static("", markup=False, id="fields")

    def on_mount(self) -> None:
        self.refresh_fields()
        self.set_interval(1.0 / REFRESH_HZ, self.refresh_fields)

    @property
    def text(self) -> str:
        return str(self.query_one("#fields", Static).content)

    def refresh_fields(self) -> None:
        msg = self._latest(self.kind)
        if msg is None:
            self.query_one("#fields", Static).update(f"no {self.kind} received yet")
            return
        if msg is self._shown:
            return
        self._shown = msg
        lines = [header_line(msg, self._age(self.kind)), "", *field_lines(msg)]
        self.query_one("#fields", Static).update("\n".join(lines))

    def action_close(self) -> None:
        self.dismiss(None)
