"""A three-trace line plot in braille dots (2 x 4 dots per cell), and the panel of the
monitor's plots with keys to choose which show.

The plot is drawn once per change of its history (``SeriesHistory.version``) or size, into
strips that ``render_line`` hands out; nothing is rebuilt per frame. The y axis fits the values
in the window (at least the plot's ``min_span``), the x axis is the last ``window_s`` seconds of
bridge time, newest on the right.
"""

from __future__ import annotations

from typing import ClassVar

from rich.segment import Segment
from rich.style import Style
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.strip import Strip
from textual.widget import Widget

from tui.widgets.plot_history import PLOTS, PlotHistories, PlotSpec, SeriesHistory

AXIS_COLORS = ("#ff6b6b", "#5fd75f", "#5fafff")
STALE_COLOR = "#5a5a5a"
BRAILLE_BASE = 0x2800
DOT_BITS = ((0x01, 0x02, 0x04, 0x40), (0x08, 0x10, 0x20, 0x80))
"""Braille dot bits by (column 0/1, row 0..3)."""


def plot_range(series: SeriesHistory, min_span: float) -> tuple[float, float]:
    """(low, high) of every value in the window, widened to at least ``min_span``."""
    values = [v for axis in series.values for v in axis]
    if not values:
        return -min_span / 2, min_span / 2
    low, high = min(values), max(values)
    if high - low < min_span:
        mid = (high + low) / 2
        low, high = mid - min_span / 2, mid + min_span / 2
    return low, high


def braille_rows(
    series: SeriesHistory, width: int, rows: int, low: float, high: float
) -> list[list[tuple[int, int]]]:
    """Per cell (dot bits, axis index of the last trace drawn there), ``rows`` x ``width``."""
    cells = [[(0, -1)] * width for _ in range(rows)]
    if width <= 0 or rows <= 0 or not series.times:
        return cells
    dots_x, dots_y = 2 * width, 4 * rows
    end = series.times[-1]
    start = end - series.window_s
    x_scale = (dots_x - 1) / series.window_s
    y_scale = (dots_y - 1) / (high - low)
    columns = [min(dots_x - 1, max(0, int((t - start) * x_scale))) for t in series.times]
    for axis_index, axis in enumerate(series.values):
        previous: int | None = None
        for x, value in zip(columns, axis, strict=True):
            y = min(dots_y - 1, max(0, int((high - value) * y_scale + 0.5)))
            y0, y1 = (y, y) if previous is None else (min(previous, y), max(previous, y))
            previous = y
            cx, bit_col = divmod(x, 2)
            for yy in range(y0, y1 + 1):
                cy, bit_row = divmod(yy, 4)
                bits, _ = cells[cy][cx]
                cells[cy][cx] = (bits | DOT_BITS[bit_col][bit_row], axis_index)
    return cells


class TracePlot(Widget):
    """One plot: a title row (name, unit, latest values, y range) above the braille traces."""

    DEFAULT_CSS = """
    TracePlot {
        height: 5;
        width: 1fr;
    }
    """

    def __init__(self, spec: PlotSpec, series: SeriesHistory, *, id: str | None = None):
        super().__init__(id=id)
        self.spec = spec
        self.series = series
        self.stale = False
        self._drawn: object = None
        self._strips: list[Strip] = []

    def update_plot(self, stale: bool) -> None:
        """Redraw if the history, the size or the staleness changed since the last draw."""
        self.stale = stale
        if self._key() != self._drawn:
            self.refresh()

    def _key(self) -> object:
        return (self.series.version, self.size, self.stale)

    def render_line(self, y: int) -> Strip:
        if self._key() != self._drawn:
            self._drawn = self._key()
            self._strips = self._draw()
        return self._strips[y] if 0 <= y < len(self._strips) else Strip.blank(self.size.width)

    def title_segments(self, low: float, high: float) -> list[Segment]:
        spec, latest = self.spec, self.series.latest
        dim = Style(dim=True)
        segments = [Segment(f"{spec.title} ", Style(bold=True))]
        for index, name in enumerate(spec.axes):
            color = STALE_COLOR if self.stale else AXIS_COLORS[index]
            value = "-" if latest is None else f"{latest[index]:.2f}"
            segments.append(Segment(f"{name} ", Style(color=color, bold=True)))
            segments.append(Segment(f"{value:>7} ", Style(strike=self.stale)))
        segments.append(Segment(f" {spec.unit} {low:.1f}..{high:.1f}", dim))
        if self.stale:
            segments.append(Segment(" STALE", Style(color="red", bold=True)))
        return segments

    def _draw(self) -> list[Strip]:
        width, height = self.size
        if width <= 0 or height <= 0:
            return []
        low, high = plot_range(self.series, self.spec.min_span)
        strips = [Strip(self.title_segments(low, high)).crop_extend(0, width, None)]
        rows = braille_rows(self.series, width, height - 1, low, high)
        styles = [Style(color=STALE_COLOR if self.stale else c) for c in AXIS_COLORS]
        empty = Style()
        for row in rows:
            segments: list[Segment] = []
            text, style = "", empty
            for bits, axis in row:
                cell_style = styles[axis] if bits else empty
                char = chr(BRAILLE_BASE + bits) if bits else " "
                if cell_style is style:
                    text += char
                else:
                    if text:
                        segments.append(Segment(text, style))
                    text, style = char, cell_style
            if text:
                segments.append(Segment(text, style))
            strips.append(Strip(segments, width))
        return strips


class PlotsPanel(Vertical):
    """The live plots; ``a g m t`` (when the panel has the focus) show or hide each plot."""

    can_focus = True

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("a", "toggle_plot('accel')", "Accel"),
        Binding("g", "toggle_plot('gyro')", "Gyro"),
        Binding("m", "toggle_plot('mag')", "Mag"),
        Binding("t", "toggle_plot('attitude')", "Attitude"),
    ]

    DEFAULT_CSS = """
    PlotsPanel {
        border: round $primary;
        padding: 0 1;
        height: auto;
    }
    PlotsPanel:focus {
        border: round $accent;
    }
    PlotsPanel.-stale {
        border: round $error 60%;
    }
    """

    def __init__(self, histories: PlotHistories, *, id: str | None = None):
        super().__init__(id=id)
        self.histories = histories
        self.border_title = "plots, last 10 s (2)"
        self.border_subtitle = "focus here: a g m t show/hide"

    def compose(self) -> ComposeResult:
        for spec in PLOTS:
            yield TracePlot(spec, self.histories.series[spec.key], id=f"plot-{spec.key}")

    @property
    def shown(self) -> list[str]:
        return [plot.spec.key for plot in self.query(TracePlot) if plot.display]

    def update_plots(self, stale: bool) -> None:
        self.set_class(stale, "-stale")
        for plot in self.query(TracePlot):
            if plot.display:
                plot.update_plot(stale)

    def action_toggle_plot(self, key: str) -> None:
        plot = self.query_one(f"#plot-{key}", TracePlot)
        plot.display = not plot.display
        hidden = [p.spec.key for p in self.query(TracePlot) if not p.display]
        self.border_subtitle = (
            f"hidden: {' '.join(hidden)} (a g m t)" if hidden else "focus here: a g m t show/hide"
        )
