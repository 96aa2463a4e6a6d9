"""The live monitor: everything the bridge publishes, refreshed a few times per second.

Seven panels in three columns: attitude and plots; link, sensors and position; messages and
log. A wide terminal shows the columns side by side (two on a medium one, the third below);
a narrow one stacks them and scrolls, and the keys 1..7 jump to a panel from anywhere, so
every panel is reachable at 80x24. The link state is on the top line, always in view.

It reads a ``MavlinkClient`` snapshot on a timer (the client's reader thread never touches the
widgets); the plots take every HIGHRES_IMU and ATTITUDE through a subscription, so they show
the streams at their full rate whatever the refresh rate. Each widget redraws only when what it
shows changed. ``r`` asks, then sends the 2015 report's ``reset``
(MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, param1 = 1); the COMMAND_ACK shows in the log.
"""

from __future__ import annotations

import math
from typing import ClassVar

from textual import events
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical, VerticalScroll
from textual.screen import Screen
from textual.widget import Widget
from textual.widgets import Footer

from tui.client import MavlinkClient, MessageQueue
from tui.screens.confirm import ConfirmScreen
from tui.screens.help import HelpScreen
from tui.screens.inspector import InspectorScreen
from tui.widgets.attitude import AttitudePanel
from tui.widgets.estimator import EstimatorReadout
from tui.widgets.link_bar import LinkBar
from tui.widgets.odometry import PositionReadout
from tui.widgets.plot_history import PlotHistories
from tui.widgets.rate_table import MessagesPanel, RateTable
from tui.widgets.readouts import HealthReadout, ImuReadout, LinkReadout, is_stale
from tui.widgets.status_log import StatusLog
from tui.widgets.stream_control import request_rate, stepped_rate
from tui.widgets.trace_plot import PlotsPanel

DEFAULT_REFRESH_HZ = 4.0
"""Screen refreshes per second: fast enough to follow a hand-held IMU, cheap on a terminal."""
TABLE_REFRESH_HZ = 1.0
"""The message table's refreshes per second: its rates are averages over seconds anyway, and a
DataTable redraw is the most expensive thing on the screen."""
PLOT_REFRESH_HZ = 2.0
"""The plots' and the numeric readouts' redraws per second (the attitude panel keeps the full
rate): the plots are the largest area on the screen and a 10 s trace moves by a column or two
between redraws; numbers that change faster than this cannot be read anyway."""
WIDE_COLUMNS = 150
"""Terminal columns from which the three columns sit side by side."""
MEDIUM_COLUMNS = 110
"""Terminal columns from which two columns sit side by side (the third below them)."""
PANELS: tuple[tuple[str, str], ...] = (
    ("attitude", "Attitude"),
    ("plots", "Plots"),
    ("link-section", "Link"),
    ("sensors-section", "Sensors"),
    ("position-section", "Position"),
    ("rates", "Messages"),
    ("log", "Log"),
)
"""(id of the widget focused by the jump key, name), for the keys 1..7."""


class Section(Vertical):
    """A focusable group of readouts (Tab and the jump keys move between panels)."""

    can_focus = True

    DEFAULT_CSS = """
    Section {
        height: auto;
    }
    Section:focus > Readout {
        border: round $accent;
    }
    """


class MonitorScreen(Screen[None]):
    """See the module docstring."""

    AUTO_FOCUS = None
    """Nothing takes the focus at first: every key reaches the screen's bindings."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("question_mark", "help", "Help", key_display="?"),
        Binding("space", "pause", "Pause", key_display="space"),
        Binding("r", "reset", "Reset est."),
        Binding("1", "jump(0)", "Panels", key_display="1-7"),
        *(
            Binding(str(i + 1), f"jump({i})", name, show=False)
            for i, (_, name) in enumerate(PANELS)
            if i
        ),
    ]

    DEFAULT_CSS = """
    MonitorScreen #panels {
        height: 1fr;
        layout: grid;
        grid-size: 1;
        grid-rows: auto;
        grid-columns: 1fr;
    }
    MonitorScreen .column {
        height: auto;
    }
    MonitorScreen StatusLog {
        height: 12;
    }
    MonitorScreen #panels.-medium {
        grid-size: 2;
    }
    MonitorScreen #panels.-medium #col-3 {
        column-span: 2;
    }
    MonitorScreen #panels.-wide {
        grid-size: 3;
        grid-columns: 1fr 56 50;
        grid-rows: 1fr;
        overflow-y: hidden;
    }
    MonitorScreen #panels.-wide .column {
        height: 1fr;
        overflow-y: auto;
    }
    MonitorScreen #panels.-wide StatusLog {
        height: 1fr;
        min-height: 8;
    }
    """

    def __init__(self, client: MavlinkClient, refresh_hz: float = DEFAULT_REFRESH_HZ):
        if not (math.isfinite(refresh_hz) and refresh_hz > 0):
            raise ValueError(f"refresh rate must be a positive number of Hz, got {refresh_hz!r}")
        super().__init__()
        self.client = client
        self.refresh_hz = refresh_hz
        self.paused = False
        self.histories = PlotHistories()
        self._queue: MessageQueue | None = None
        self._frames = 0
        self._table_every = max(1, round(refresh_hz / TABLE_REFRESH_HZ))
        self._plots_every = max(1, round(refresh_hz / PLOT_REFRESH_HZ))
        self._was_stale = False
        self._requested_hz: dict[str, float] = {}
        """The last rate asked for per message type (what + and - step from)."""

    def compose(self) -> ComposeResult:
        yield LinkBar(id="bar")
        with VerticalScroll(id="panels"):
            with Vertical(id="col-1", classes="column"):
                yield AttitudePanel(id="attitude")
                yield PlotsPanel(self.histories, id="plots")
            with Vertical(id="col-2", classes="column"):
                with Section(id="link-section"):
                    yield LinkReadout(id="link")
                    yield EstimatorReadout(id="estimator")
                with Section(id="sensors-section"):
                    yield HealthReadout(id="health")
                    yield ImuReadout(id="imu")
                with Section(id="position-section"):
                    yield PositionReadout(id="position")
            with Vertical(id="col-3", classes="column"):
                yield MessagesPanel(id="messages")
                yield StatusLog(id="log")
        yield Footer()

    def on_mount(self) -> None:
        self._titles()
        self._queue = self.client.subscribe(self.histories.message_types, size=4000)
        self.refresh_view()
        self.set_interval(1.0 / self.refresh_hz, self.refresh_view)

    def on_unmount(self) -> None:
        if self._queue is not None:
            self.client.unsubscribe(self._queue)

    def _titles(self) -> None:
        self.query_one("#link", LinkReadout).border_title = "link (3)"
        self.query_one("#health", HealthReadout).border_title = "sensor health (4)"
        self.query_one(
            "#position", PositionReadout
        ).border_title = "position & velocity, ODOMETRY (5)"

    def on_resize(self, event: events.Resize) -> None:
        width = event.size.width
        panels = self.query_one("#panels")
        panels.set_class(width >= WIDE_COLUMNS, "-wide")
        panels.set_class(MEDIUM_COLUMNS <= width < WIDE_COLUMNS, "-medium")

    def refresh_view(self) -> None:
        """Copy the client's state into every widget (each redraws only if it changed)."""
        if self._queue is not None:
            self.histories.add_messages(self._queue.drain())
        snapshot = self.client.snapshot()
        self.query_one(LinkBar).show(snapshot, self.paused)
        log = self.query_one(StatusLog)
        log.add(self.client.log_since(log.next_index))
        if self.paused:
            return
        stale = is_stale(snapshot)
        self._frames += 1
        self.query_one(AttitudePanel).show(snapshot)
        # The plots and the readouts take turns (each at PLOT_REFRESH_HZ), so no frame redraws
        # both: the screen's cost is what changes per frame.
        turn = self._frames % self._plots_every
        everything = self._plots_every == 1 or self._frames == 1 or stale != self._was_stale
        self._was_stale = stale  # going stale (or fresh again) shows everywhere at once
        if turn == 0 or everything:
            self.query_one(LinkReadout).show(snapshot)
            self.query_one(EstimatorReadout).show(snapshot)
            self.query_one(HealthReadout).show(snapshot)
            self.query_one(ImuReadout).show(snapshot)
            self.query_one(PositionReadout).show(snapshot)
        if turn == 1 or everything:
            self.query_one(PlotsPanel).update_plots(stale)
        if self._frames % self._table_every == 1 or self._table_every == 1:
            self.query_one(MessagesPanel).show(snapshot)

    # actions

    def action_help(self) -> None:
        self.app.push_screen(HelpScreen.for_screen(self))

    def action_pause(self) -> None:
        """Freeze what is shown (the plots keep recording, and show it all on resume)."""
        self.paused = not self.paused
        self.refresh_view()

    def action_jump(self, index: int) -> None:
        widget_id, _ = PANELS[index]
        target: Widget = self.query_one(f"#{widget_id}")
        target.focus(scroll_visible=False)
        self.call_after_refresh(target.scroll_visible, top=True, animate=False)

    def action_reset(self) -> None:
        """Ask, then restart the bridge's estimator and zero its position (``reset``)."""

        def answered(yes: bool | None) -> None:
            if yes:
                self.client.request_reset()
                self.refresh_view()

        self.app.push_screen(
            ConfirmScreen(
                "Reset the estimator? Its attitude starts again from the sensors and the "
                "position goes back to zero.",
                "Reset",
            ),
            answered,
        )

    # the message table

    def _current_hz(self, kind: str) -> float:
        """What + and - step from: the bridge's answer to the interval request, else the rate
        last asked for, else the measured rate."""
        snapshot = self.client.snapshot()
        intervals = getattr(snapshot, "message_intervals_us", {})
        interval = intervals.get(kind)
        if interval is not None and interval != 0:
            return 0.0 if interval < 0 else 1e6 / interval
        return self._requested_hz.get(kind, snapshot.rates_hz.get(kind, 0.0))

    def _request(self, kind: str, rate_hz: float | None) -> None:
        msg_id = self.client.snapshot().message_ids.get(kind)
        if msg_id is None:
            return
        if request_rate(self.client, kind, msg_id, rate_hz):
            if rate_hz is None:
                self._requested_hz.pop(kind, None)
            else:
                self._requested_hz[kind] = rate_hz

    def on_rate_table_rate_request(self, event: RateTable.RateRequest) -> None:
        if event.up is None:
            self._request(event.kind, None)
        else:
            self._request(event.kind, stepped_rate(self._current_hz(event.kind), event.up))

    def on_messages_panel_rate_typed(self, event: MessagesPanel.RateTyped) -> None:
        self._request(event.kind, event.rate_hz)

    def on_rate_table_inspect(self, event: RateTable.Inspect) -> None:
        def age(kind: str) -> float | None:
            return self.client.snapshot().message_age_s.get(kind)

        self.app.push_screen(InspectorScreen(event.kind, self.client.latest, age))
