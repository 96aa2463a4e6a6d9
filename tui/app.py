"""The terminal UI application: ``imu-bridge tui`` runs ``run_monitor``.

The app owns nothing but the screens; the MAVLink link is a ``tui.client.MavlinkClient``, made
here from a connection string or handed in (tests, a caller that wants to keep the link). The
monitor is the home screen; ``c`` opens the calibration walkthroughs and ``p`` the parameters
on top of it (escape comes back), each a MAVLink client of the bridge like the monitor.
"""

from __future__ import annotations

from typing import ClassVar

from textual.app import App
from textual.binding import Binding, BindingType

from bridge.mavlink.connection import EndpointError
from bridge.mavlink.signing import SigningKey
from tui.client import MavlinkClient
from tui.mavlink_names import SEVERITY_ERROR
from tui.screens.help import HelpScreen
from tui.screens.monitor import MonitorScreen
from tui.settings import DEFAULT_URL

__all__ = ["MonitorApp", "run_monitor"]


class MonitorApp(App[None]):
    """The monitor as an app. With no ``client`` one is made for ``url`` and closed on exit;
    a given client is started if needed and left open for its owner to close."""

    TITLE = "imu-bridge monitor"
    ENABLE_COMMAND_PALETTE = False
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("ctrl+q", "quit", "Quit", key_display="^q", priority=True),
        Binding("q", "quit", "Quit", show=False),
        Binding("question_mark", "help", "Help", key_display="?"),
        Binding("c", "open('calibration')", "Calibrate"),
        Binding("p", "open('parameters')", "Params"),
    ]

    def __init__(self, url: str = DEFAULT_URL, client: MavlinkClient | None = None):
        super().__init__()
        if client is not None and client.url != url:
            raise ValueError(
                f"MonitorApp was given url {url!r} but a client for {client.url!r}: pass the "
                "client's own url (or no client)"
            )
        self.url = url
        self.client = client if client is not None else MavlinkClient(url)
        self._owns_client = client is None

    def on_mount(self) -> None:
        if not self.client.running:
            try:
                self.client.start()
            except EndpointError as exc:  # shown on the screen: the link panel says "not open"
                self.client.note(SEVERITY_ERROR, f"cannot open {self.url}: {exc}")
        self.push_screen(MonitorScreen(self.client))

    def action_help(self) -> None:
        """Every key of the screen in front, from its bindings (the monitor has its own ``?``)."""
        if not isinstance(self.screen, HelpScreen):
            self.push_screen(HelpScreen.for_screen(self.screen))

    def action_open(self, which: str) -> None:
        """Open the calibration or parameters screen over the monitor (once: from the other
        one, go back to the monitor first, so screens never pile up)."""
        # Imported when first opened: the monitor's first frame does not wait for them.
        from tui.screens.calibration import CalibrationScreen
        from tui.screens.parameters import ParametersScreen

        screen_type: type[CalibrationScreen] | type[ParametersScreen] = (
            CalibrationScreen if which == "calibration" else ParametersScreen
        )
        if isinstance(self.screen, screen_type):
            return
        if not isinstance(self.screen, MonitorScreen):
            self.bell()
            self.notify("Go back to the monitor first (escape).", severity="warning")
            return
        self.push_screen(screen_type(self.client))

    def on_unmount(self) -> None:
        if self._owns_client:
            self.client.close()


def run_monitor(url: str = DEFAULT_URL, signing_key: SigningKey | None = None) -> None:
    """Run the live monitor on ``url`` until the user presses q.

    The connection is opened before the terminal switches to full screen, so a bad connection
    string or a busy port raises ``bridge.mavlink.EndpointError`` with a readable message.
    """
    with MavlinkClient(url, signing_key=signing_key) as client:
        MonitorApp(url, client).run()
