"""The calibration walkthrough tests' rig: the real CLI bridge on the simulator (its simulated
person moves the device when asked but never confirms), a MavlinkClient listening where it
sends, and a bare app showing ``CalibrationScreen``; plus readers of what the screen shows."""

from __future__ import annotations

import io
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from bridge_harness import cli_bridge
from rich.console import Console
from textual.app import App
from tui_testkit import free_udp_port

from tui.client import MavlinkClient
from tui.screens.calibration import CalibrationScreen

SIZE = (120, 48)


@contextmanager
def simulated_bridge(folder: Path) -> Iterator[MavlinkClient]:
    """``imu-bridge run --sim`` on the never-calibrated simulated device, sending to a client
    that is started and has seen the bridge's heartbeat."""
    port = free_udp_port()
    client = MavlinkClient(f"udpin:127.0.0.1:{port}")
    client.start()
    try:
        with cli_bridge(folder, port) as proc:
            deadline = time.monotonic() + 30.0
            while client.vehicle is None:
                assert proc.poll() is None, proc.communicate()[1]
                assert time.monotonic() < deadline, "no bridge heartbeat within 30 s"
                time.sleep(0.05)
            yield client
    finally:
        client.close()


class CalibrationApp(App[None]):
    """Just the calibration screen on a given (started) client."""

    def __init__(self, client: MavlinkClient) -> None:
        super().__init__()
        self.client = client

    def on_mount(self) -> None:
        self.push_screen(CalibrationScreen(self.client))


def shown(app: Any, widget_id: str) -> str:
    """The plain text a widget of the calibration screen shows (what was last given to its
    ``update``: a string, Rich Text or a Rich table, rendered without styles)."""
    content = app.screen.query_one(f"#{widget_id}").content
    if isinstance(content, str):
        return content
    plain = getattr(content, "plain", None)
    if isinstance(plain, str):
        return plain
    console = Console(width=160, record=True, file=io.StringIO())
    console.print(content)
    return console.export_text()
