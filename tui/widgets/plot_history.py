"""The recent history of three-axis values for the live plots, unwrapped where they are angles.

Each ``SeriesHistory`` keeps the last ``window_s`` seconds of samples stamped with the bridge's
own time (HIGHRES_IMU.time_usec, ATTITUDE.time_boot_ms), so the plots do not depend on when the
UI got round to reading them. Angles that wrap (roll at +-180 deg, heading at 0/360 deg) are
unwrapped -- each step is taken as the shortest turn -- so a device turning through the wrap
draws a continuous line instead of jumping from the top of the plot to the bottom; the value
shown beside the plot is the wrapped one. At most ``max_points`` samples are kept per window
(arrivals closer together than window_s / max_points are skipped), which bounds the drawing
work whatever the stream rate.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

DEFAULT_WINDOW_S = 10.0
DEFAULT_MAX_POINTS = 250
RESTART_JUMP_S = 1.0
"""Bridge time going back by more than this means the bridge restarted: history starts anew."""
GAUSS_TO_UT = 100.0


class SeriesHistory:
    """Three axes over time. ``wraps[i]`` is True for an angle in degrees that wraps at 360."""

    def __init__(
        self,
        wraps: Sequence[bool] = (False, False, False),
        window_s: float = DEFAULT_WINDOW_S,
        max_points: int = DEFAULT_MAX_POINTS,
    ):
        self.window_s = window_s
        self._min_step_s = window_s / max_points
        self._wraps = tuple(wraps)
        self.times: deque[float] = deque()
        self.values: tuple[deque[float], ...] = tuple(deque() for _ in self._wraps)
        self.latest: tuple[float, ...] | None = None
        """The latest values as received (angles wrapped)."""
        self.version = 0
        """Changes whenever a sample is kept or the history is cleared (redraw when it does)."""

    def clear(self) -> None:
        self.times.clear()
        for axis in self.values:
            axis.clear()
        self.latest = None
        self.version += 1

    def add(self, time_s: float, values: Sequence[float]) -> None:
        if not all(math.isfinite(v) for v in values) or not math.isfinite(time_s):
            return
        if self.times and time_s < self.times[-1] - RESTART_JUMP_S:
            self.clear()
        self.latest = tuple(values)
        if self.times and time_s - self.times[-1] < self._min_step_s:
            return
        for axis, value, wraps in zip(self.values, values, self._wraps, strict=True):
            if wraps and axis:
                step = (value - axis[-1] + 180.0) % 360.0 - 180.0
                value = axis[-1] + step
            axis.append(value)
        self.times.append(time_s)
        while self.times and self.times[0] < time_s - self.window_s:
            self.times.popleft()
            for axis in self.values:
                axis.popleft()
        self.version += 1


Extract = Callable[[Any], tuple[float, tuple[float, float, float]]]


@dataclass(frozen=True)
class PlotSpec:
    """One plot: its key (toggle), title, unit, axis names, the message it reads, how to get
    (time s, three values) out of it, which axes wrap, and the smallest span of the y axis
    (so sensor noise is not blown up to the full height)."""

    key: str
    title: str
    unit: str
    axes: tuple[str, str, str]
    message: str
    extract: Extract
    wraps: tuple[bool, bool, bool] = (False, False, False)
    min_span: float = 1.0


def _accel(m: Any) -> tuple[float, tuple[float, float, float]]:
    return m.time_usec * 1e-6, (float(m.xacc), float(m.yacc), float(m.zacc))


def _gyro(m: Any) -> tuple[float, tuple[float, float, float]]:
    d = math.degrees
    return m.time_usec * 1e-6, (d(m.xgyro), d(m.ygyro), d(m.zgyro))


def _mag(m: Any) -> tuple[float, tuple[float, float, float]]:
    g = GAUSS_TO_UT
    return m.time_usec * 1e-6, (m.xmag * g, m.ymag * g, m.zmag * g)


def _attitude(m: Any) -> tuple[float, tuple[float, float, float]]:
    d = math.degrees
    return m.time_boot_ms * 1e-3, (d(m.roll), d(m.pitch), d(m.yaw) % 360.0)


PLOTS: tuple[PlotSpec, ...] = (
    PlotSpec("accel", "accel", "m/s^2", ("x", "y", "z"), "HIGHRES_IMU", _accel, min_span=0.5),
    PlotSpec("gyro", "gyro", "deg/s", ("x", "y", "z"), "HIGHRES_IMU", _gyro, min_span=2.0),
    PlotSpec("mag", "mag", "uT", ("x", "y", "z"), "HIGHRES_IMU", _mag, min_span=2.0),
    PlotSpec(
        "attitude",
        "attitude",
        "deg",
        ("roll", "pitch", "hdg"),
        "ATTITUDE",
        _attitude,
        wraps=(True, False, True),
        min_span=2.0,
    ),
)
"""The monitor's plots, in screen order. Heading is 0..360 as everywhere on the monitor."""


class PlotHistories:
    """One history per plot, fed with the messages the monitor subscribed to."""

    def __init__(self, specs: Sequence[PlotSpec] = PLOTS, window_s: float = DEFAULT_WINDOW_S):
        self.specs = tuple(specs)
        self.series = {spec.key: SeriesHistory(spec.wraps, window_s) for spec in self.specs}

    @property
    def message_types(self) -> list[str]:
        return sorted({spec.message for spec in self.specs})

    def add_messages(self, messages: Sequence[Any]) -> None:
        for msg in messages:
            kind = msg.get_type()
            for spec in self.specs:
                if spec.message == kind:
                    try:
                        time_s, values = spec.extract(msg)
                    except (AttributeError, TypeError, ValueError):
                        continue  # a malformed message: nothing to plot
                    self.series[spec.key].add(time_s, values)
