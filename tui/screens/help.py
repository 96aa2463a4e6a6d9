"""The `?` help: every key of the screen below, grouped by where it works.

``HelpScreen.for_screen(screen)`` collects the bindings of the screen, of each of its widgets
that has keys of its own (they work while that widget has the focus) and of the app, so a
screen's help is always what its bindings say, never a hand-written copy.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import VerticalScroll
from textual.dom import DOMNode
from textual.screen import ModalScreen, Screen
from textual.widgets import Static

__all__ = ["HelpScreen", "KeySection", "binding_rows"]

KeySection = tuple[str, list[tuple[str, str]]]
"""(where the keys work, [(key, what it does)])."""


def binding_rows(node: DOMNode) -> list[tuple[str, str]]:
    """(key as shown, description) of ``node``'s own bindings that have a description."""
    rows: list[tuple[str, str]] = []
    seen: set[tuple[str, str]] = set()
    for bindings in node._bindings.key_to_bindings.values():
        for binding in bindings:
            if not binding.description:
                continue
            key = binding.key_display or _key_name(node, binding)
            row = (key, binding.description)
            if row not in seen:
                seen.add(row)
                rows.append(row)
    return rows


def _key_name(node: DOMNode, binding: Binding) -> str:
    try:
        return node.app.get_key_display(binding)
    except Exception:  # a node not mounted in an app
        return binding.key


def screen_sections(screen: Screen[Any]) -> list[KeySection]:
    """The keys of ``screen`` (anywhere), of its widgets (while focused) and of the app."""
    sections: list[KeySection] = [("anywhere on this screen", binding_rows(screen))]
    seen_classes: set[type] = set()
    for widget in screen.query("*"):
        if type(widget) in seen_classes or not type(widget).__dict__.get("BINDINGS"):
            continue
        seen_classes.add(type(widget))
        rows = binding_rows(widget)
        if rows:
            name = getattr(widget, "border_title", None) or type(widget).__name__
            sections.append((f"in {name} (when it has the focus)", rows))
    sections.append(("everywhere", binding_rows(screen.app)))
    return [(title, rows) for title, rows in sections if rows]


class HelpScreen(ModalScreen[None]):
    """The keys, one section per place they work; escape, q or ? closes it."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("escape,q,question_mark", "dismiss", "Close help"),
    ]

    DEFAULT_CSS = """
    HelpScreen {
        align: center middle;
    }
    HelpScreen #help {
        width: auto;
        max-width: 90%;
        height: auto;
        max-height: 90%;
        border: thick $primary;
        background: $surface;
        padding: 0 2;
    }
    """

    def __init__(self, sections: Sequence[KeySection], title: str = "keys") -> None:
        super().__init__()
        self.sections = list(sections)
        self.title_text = title

    @classmethod
    def for_screen(cls, screen: Screen[Any]) -> HelpScreen:
        return cls(screen_sections(screen), f"keys of {type(screen).__name__}")

    @property
    def text(self) -> str:
        lines: list[str] = []
        for title, rows in self.sections:
            lines.append(title)
            width = max(len(key) for key, _ in rows)
            lines.extend(f"  {key:<{width}}  {what}" for key, what in rows)
            lines.append("")
        lines.append("escape, q or ? closes this help; Tab moves between panels")
        return "\n".join(lines)

    def compose(self) -> ComposeResult:
        with VerticalScroll(id="help") as scroll:
            scroll.border_title = self.title_text
            yield Static(self.text, markup=False, id="help-text")

    async def action_dismiss(self, result: None = None) -> None:
        self.dismiss(result)
