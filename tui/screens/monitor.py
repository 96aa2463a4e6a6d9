"""The live monitor: everything the bridge publishes, refreshed a few times per second.

It reads a ``MavlinkClient`` snapshot on a timer (the client's reader thread never touches the
widgets) and sends the 2015 report's ``reset`` (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, param1 = 1)
on ``r``; the COMMAND_ACK shows up in the log.
"""

from __future__ import annotations

import math
from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import Screen
from textual.widgets import Footer, Header

from tui.client import MavlinkClient
from tui.widgets.attitude import AttitudePanel
from tui.widgets.estimator import EstimatorReadout
from tui.widgets.rate_table import RateTable
from tui.widgets.readouts import HealthReadout, ImuReadout, LinkReadout, PositionReadout
from tui.widgets.status_log import StatusLog

DEFAULT_REFRESH_HZ = 5.0
"""Screen refreshes per second: fast enough to follow a hand-held IMU, cheap on a terminal."""


class MonitorScreen(Screen[None]):
    """Link, health, attitude, IMU and position readouts on the left; the estimator's state,
    message rates and the log on the right; the keys in the footer."""

    AUTO_FOCUS = None
    """Nothing takes the focus (no focus highlight; every key reaches the bindings)."""

    BINDINGS: ClassVar[list[BindingType]] = [Binding("r", "reset", "Reset estimator")]

    DEFAULT_CSS = """
    MonitorScreen #columns {
        height: 1fr;
    }
    MonitorScreen #left {
        width: 1fr;
        min-width: 50;
    }
    MonitorScreen #right {
        width: 1fr;
    }
    """

    def __init__(self, client: MavlinkClient, refresh_hz: float = DEFAULT_REFRESH_HZ):
        if not (math.isfinite(refresh_hz) and refresh_hz > 0):
            raise ValueError(f"refresh rate must be a positive number of Hz, got {refresh_hz!r}")
        super().__init__()
        self.client = client
        self.refresh_hz = refresh_hz

    def compose(self) -> ComposeResult:
        yield Header(show_clock=False)
        with Horizontal(id="columns"):
            with Vertical(id="left"):
                yield LinkReadout(id="link")
                yield HealthReadout(id="health")
                yield AttitudePanel(id="attitude")
                yield ImuReadout(id="imu")
                yield PositionReadout(id="position")
            with Vertical(id="right"):
                yield EstimatorReadout(id="estimator")
                yield RateTable(id="rates")
                yield StatusLog(id="log")
        yield Footer()

    def on_mount(self) -> None:
        self.sub_title = self.client.url
        self.refresh_view()
        self.set_interval(1.0 / self.refresh_hz, self.refresh_view)

    def refresh_view(self) -> None:
        """Copy the client's state into every widget."""
        snapshot = self.client.snapshot()
        self.query_one(LinkReadout).show(snapshot)
        self.query_one(HealthReadout).show(snapshot)
        self.query_one(AttitudePanel).show(snapshot)
        self.query_one(ImuReadout).show(snapshot)
        self.query_one(PositionReadout).show(snapshot)
        self.query_one(EstimatorReadout).show(snapshot)
        self.query_one(RateTable).show(snapshot)
        log = self.query_one(StatusLog)
        log.add(self.client.log_since(log.next_index))

    def action_reset(self) -> None:
        """Restart the bridge's estimator and zero its position (the report's ``reset``)."""
        self.client.request_reset()
        self.refresh_view()
