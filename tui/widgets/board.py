"""The board orientation panel: AHRS_ORIENTATION by name, where each IMU axis points on the
vehicle, a top view of the board, and the prompt to check it before calibrating."""

from __future__ import annotations

from rich.text import Text
from textual.widgets import Static

from tui.calibration_orientation import Orientation, drawing


class BoardOrientation(Static):
    """``show(orientation, checked)``; ``orientation`` None while AHRS_ORIENTATION is read."""

    DEFAULT_CSS = """
    BoardOrientation {
        border: round $primary;
        height: auto;
        padding: 0 1;
    }
    """

    def on_mount(self) -> None:
        self.border_title = "board orientation"

    def show(self, orientation: Orientation | None, checked: bool, error: str = "") -> None:
        text = Text()
        if orientation is None:
            text.append(error or "Reading AHRS_ORIENTATION from the bridge...", style="yellow")
            self.update(text)
            return
        text.append(f"{orientation.name}", style="bold")
        text.append(f" (AHRS_ORIENTATION {orientation.number})\n")
        for axis in orientation.axes:
            text.append(f"IMU {axis.imu_axis}: {axis.arrow} {axis.words}\n")
        text.append("\n".join(drawing(orientation)) + "\n", style="cyan")
        if checked:
            text.append("✓ checked", style="green")
        else:
            text.append(
                "Check: do the axes printed on the board point this way in the vehicle? "
                "Press o if they do; if not, set AHRS_ORIENTATION first.",
                style="bold yellow",
            )
        self.update(text)
