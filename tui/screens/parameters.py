"""The bridge's parameters: list, filter, read and write them, as a ground station does.

On opening, the whole list is fetched (``tui.param_client.ParamClient``: the progress shows as
"received 37 of 95" and missing ones are asked for again by index). The table shows name,
value (as float32 carries it, enumerations by name), unit and range from the bridge's metadata
(``bridge/parameters.json``); below it, what the selected parameter is. The filter keeps the
rows whose name or description contains the text.

Editing (Enter or ``e``) opens a dialog that checks the value before anything is sent; a write
asks first, then shows the bridge's answer: accepted (the PARAM_VALUE echo has the new value),
refused (the unchanged value and the bridge's STATUSTEXT saying why), or no answer after the
retries (``w`` writes it again). ``r`` reads the selected parameter again, ``R`` the whole list.
"""

from __future__ import annotations

from typing import ClassVar

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.screen import Screen
from textual.widgets import DataTable, Footer, Header, Input, Static

from tui.client import MavlinkClient
from tui.param_client import ParamClient
from tui.param_metadata import ParamMetadata, load_metadata
from tui.param_state import FetchState, ParamSettings, WriteState
from tui.param_values import ParsedValue, format_value
from tui.screens.confirm import ConfirmScreen
from tui.widgets.param_editor import ParamEditScreen, describe_parameter
from tui.widgets.param_table import ParamTable

__all__ = ["ParametersScreen"]

POLL_HZ = 10.0
"""How often the screen takes in PARAM_VALUEs and does the client's retries."""

WRITE_STYLES = {
    WriteState.SENDING: "yellow",
    WriteState.ACCEPTED: "green",
    WriteState.REFUSED: "bold red",
    WriteState.NO_ANSWER: "bold yellow",
}


class ParametersScreen(Screen[None]):
    """See the module docstring. ``escape`` goes back to the screen below."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("escape", "back", "Back"),
        Binding("slash", "filter", "Filter"),
        Binding("e", "edit", "Edit"),
        Binding("r", "refresh", "Read again"),
        Binding("R", "refresh_all", "Read all"),
        Binding("w", "retry_write", "Retry write"),
    ]

    DEFAULT_CSS = """
    ParametersScreen #param-status {
        height: 1;
        padding: 0 1;
    }
    ParametersScreen #param-filter {
        height: 3;
    }
    ParametersScreen #param-detail {
        height: auto;
        max-height: 6;
        padding: 0 1;
        border-top: solid $primary;
    }
    ParametersScreen #param-result {
        height: auto;
        max-height: 3;
        padding: 0 1;
    }
    """

    def __init__(
        self,
        client: MavlinkClient,
        metadata: ParamMetadata | None = None,
        settings: ParamSettings | None = None,
    ) -> None:
        super().__init__()
        self.client = client
        self.metadata = metadata if metadata is not None else load_metadata()
        self._settings = settings
        self.params: ParamClient | None = None
        self._result_name: str | None = None
        """The parameter whose write (or read) the result line follows."""
        self._result_text: Text | None = None
        self._reading: str | None = None
        self._detail_for: str | None = None
        self._status: Text | None = None
        self._can_retry = False
        self._write_shown: tuple[object, ...] = ()
        """What the result line last said of the write it follows (said again only on news)."""

    def compose(self) -> ComposeResult:
        yield Header(show_clock=False)
        yield Static("", id="param-status")
        yield Input(placeholder="Filter by name or description (/)", id="param-filter")
        yield ParamTable(self.metadata, id="param-table")
        yield Static("", id="param-detail")
        yield Static("", id="param-result")
        yield Footer()

    def on_mount(self) -> None:
        self.sub_title = f"Parameters - {self.client.url}"
        self.params = ParamClient(self.client, self._settings, clock=self.client.now)
        for problem in self.metadata.problems[:3]:
            self._say(Text(f"Parameter metadata: {problem}", style="yellow"))
        self.params.fetch_all()
        self.query_one(ParamTable).focus()
        self.poll()
        self.set_interval(1.0 / POLL_HZ, self.poll)

    def on_unmount(self) -> None:
        if self.params is not None:
            self.params.close()

    # the timer

    def poll(self) -> None:
        params = self.params
        if params is None:
            return
        changed = params.poll()
        status = self._status_text()
        if status != self._status:
            self._status = status
            self.query_one("#param-status", Static).update(status)
        if changed or self._detail_for is None:
            table = self.query_one(ParamTable)
            table.show(params.entries, self.query_one("#param-filter", Input).value)
        for note in params.notes:
            self._say(Text(note, style="yellow"))
        params.notes.clear()
        if self._reading is not None and not params.reading(self._reading):
            name, self._reading = self._reading, None
            entry = params.get(name)
            if entry is not None and name in changed:
                value = format_value(entry.value, self.metadata.get(name))
                self._say(Text(f"{name} read from the bridge: {value}"))
        if self._result_name is not None and self._result_name in changed:
            self._show_write()
        self._show_detail()
        can_retry = self.check_action("retry_write", ()) is True
        if can_retry != self._can_retry:
            self._can_retry = can_retry
            self.refresh_bindings()

    def _status_text(self) -> Text:
        assert self.params is not None
        text = self.params.progress_text()
        state = self.params.fetch_state
        style = {
            FetchState.COMPLETE: "green",
            FetchState.INCOMPLETE: "bold yellow",
            FetchState.WAITING: "yellow",
        }.get(state, "")
        if state is FetchState.INCOMPLETE:
            text += " (R to ask again)"
        return Text(text, style=style)

    def _show_detail(self) -> None:
        name = self.query_one(ParamTable).selected
        if name == self._detail_for and name is not None:
            return
        self._detail_for = name
        detail = self.query_one("#param-detail", Static)
        detail.update("" if name is None else describe_parameter(name, self.metadata.get(name)))

    def _show_write(self) -> None:
        assert self.params is not None
        name = self._result_name
        status = self.params.writes.get(name) if name is not None else None
        if status is None:
            return
        news = (status.state, status.attempts, status.reason_final, status.sent_s)
        if news == self._write_shown:
            return
        self._write_shown = news
        text = Text(status.describe(self.params.settings), style=WRITE_STYLES[status.state])
        if status.state is WriteState.NO_ANSWER:
            text.append(": press w to try again", style="bold")
        self._say(text)

    def _say(self, text: Text) -> None:
        self._result_text = text
        self.query_one("#param-result", Static).update(text)

    @property
    def result_text(self) -> str:
        """The result line as plain text (what the last write or read came to)."""
        return self._result_text.plain if self._result_text is not None else ""

    # keys

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "retry_write":
            status = (
                self.params.writes.get(self._result_name)
                if self.params is not None and self._result_name is not None
                else None
            )
            return status is not None and status.state is WriteState.NO_ANSWER
        return True

    def action_back(self) -> None:
        self.app.pop_screen()

    def action_filter(self) -> None:
        self.query_one("#param-filter", Input).focus()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        if event.input.id == "param-filter":
            self.query_one(ParamTable).focus()

    def on_input_changed(self, event: Input.Changed) -> None:
        if event.input.id == "param-filter" and self.params is not None:
            self.query_one(ParamTable).show(self.params.entries, event.value)
            self._show_detail()

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        self._show_detail()

    def on_data_table_row_selected(self, event: DataTable.RowSelected) -> None:
        self.action_edit()

    def action_refresh(self) -> None:
        name = self.query_one(ParamTable).selected
        if name is None or self.params is None:
            return
        why = self.params.refresh(name)
        if why is not None:
            self._say(Text(f"{name} not read: {why}", style="yellow"))
            return
        self._reading = name
        self._say(Text(f"Reading {name} from the bridge..."))

    def action_refresh_all(self) -> None:
        if self.params is not None:
            self.params.fetch_all()
            self.poll()

    def action_edit(self) -> None:
        name = self.query_one(ParamTable).selected
        if name is None or self.params is None:
            return
        entry = self.params.get(name)
        if entry is None:
            return
        meta = self.metadata.get(name)

        def edited(parsed: ParsedValue | None) -> None:
            if parsed is not None:
                self._confirm_write(name, parsed)

        self.app.push_screen(ParamEditScreen(entry, meta), edited)

    def _confirm_write(self, name: str, parsed: ParsedValue) -> None:
        assert self.params is not None
        entry = self.params.get(name)
        now = format_value(entry.value, self.metadata.get(name)) if entry else "unknown"
        question = f"Write {name} = {parsed.text} to the bridge? It is {now} now."

        def answered(yes: bool | None) -> None:
            if yes:
                self._write(name, parsed.value)

        self.app.push_screen(ConfirmScreen(question, "Write"), answered)

    def _write(self, name: str, value: float) -> None:
        assert self.params is not None
        why = self.params.write(name, value)
        if why is not None:
            self._say(Text(f"{name} not written: {why}", style="yellow"))
            return
        self._result_name = name
        self._write_shown = ()
        self._show_write()
        self.refresh_bindings()

    def action_retry_write(self) -> None:
        if self.params is None or self._result_name is None:
            return
        why = self.params.retry_write(self._result_name)
        if why is not None:
            self._say(Text(f"{self._result_name} not written: {why}", style="yellow"))
            return
        self._write_shown = ()
        self._show_write()
