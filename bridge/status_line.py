"""What a running bridge is doing, told to the person who started it.

On a terminal a one-line status (samples/s, MAVLink clients seen, device frames corrupt and
samples lost, the estimator's state) is redrawn in place about once a second; every log line
is written over a cleared status line and the status drawn again under it, so the two never
mix. When stdout is not a terminal (a log file, a pipe, a service) nothing is redrawn: a plain
summary goes to the log at INFO every ``log_every_s`` seconds instead, so a log file grows by
one line a minute, never by a line a second.

The reporter only reads the pipeline's counters (``pipeline.stats``, ``pipeline.decoder.stats``,
``pipeline.endpoint.stats``, ``pipeline.last_estimate``) from its own timer thread; it never
changes the pipeline.
"""

from __future__ import annotations

import contextlib
import logging
import math
import shutil
import threading
import time
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass
from types import TracebackType
from typing import TYPE_CHECKING, TextIO

from bridge.records import Estimate, EstimatorFlags

if TYPE_CHECKING:
    from bridge.mavlink.links import EndpointStats
    from bridge.pipeline import Pipeline

log = logging.getLogger("imu-bridge")

CLEAR_LINE = "\r\x1b[K"
"""Carriage return, then erase to the end of the line (ANSI EL), as terminals since the VT100."""


@dataclass(frozen=True)
class StatusSettings:
    """``refresh_s``: seconds between redraws of the terminal status line. ``log_every_s``:
    seconds between the plain summaries logged when stdout is not a terminal."""

    refresh_s: float = 1.0
    log_every_s: float = 60.0

    def __post_init__(self) -> None:
        for name in ("refresh_s", "log_every_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a number of seconds > 0, got {value}")


DEFAULT_STATUS_SETTINGS = StatusSettings()


def clients_seen(stats: EndpointStats, internal: Collection[str] = ()) -> int:
    """MAVLink clients seen: the ground stations the endpoint serves now (a udpout output's
    destination counts once it has sent a packet), but for the ``internal`` outputs (the
    bridge's own simulated operator)."""
    return sum(
        c.clients
        for c in stats.connections
        if c.packets_received > 0 and c.connection not in internal
    )


def estimator_state(estimate: Estimate | None) -> str:
    """The estimator's state in a few words, from its flags (``EstimatorFlags``)."""
    if estimate is None:
        return "waiting for samples"
    flags = estimate.flags
    if EstimatorFlags.INITIALISED not in flags:
        return "starting"
    if EstimatorFlags.MAG_DISTURBED in flags:
        words = "ok, compass disturbed"
    elif EstimatorFlags.HEADING_FROM_MAG in flags:
        words = "ok"
    elif EstimatorFlags.YAW_RELATIVE in flags:
        words = "ok, yaw relative to start"
    else:
        words = "converging (no compass heading yet)"
    if EstimatorFlags.AT_REST in flags:
        words += ", at rest"
    return words


@dataclass(frozen=True)
class BridgeStatus:
    """One reading of the counters. ``samples_per_s`` over the last interval; ``frames_corrupt``
    and ``samples_lost`` since start; ``device_connected`` the source's link state."""

    samples_per_s: float
    clients: int
    frames_corrupt: int
    samples_lost: int
    disconnects: int
    device_connected: bool
    estimator: str
    estimator_state: str

    def line(self) -> str:
        """The terminal's status line."""
        device = "" if self.device_connected else " | device disconnected"
        clients = f"{self.clients} client" + ("" if self.clients == 1 else "s")
        return (
            f"{self.samples_per_s:6.1f} samples/s | {clients} | "
            f"{self.frames_corrupt} corrupt, {self.samples_lost} lost{device} | "
            f"{self.estimator}: {self.estimator_state}"
        )

    def summary(self) -> str:
        """The log's periodic line."""
        clients = f"{self.clients} MAVLink client" + ("" if self.clients == 1 else "s")
        return (
            f"status: {self.samples_per_s:.1f} samples/s, {clients}, "
            f"{self.frames_corrupt} corrupt frames, {self.samples_lost} samples lost, "
            f"{self.disconnects} disconnects, device "
            f"{'connected' if self.device_connected else 'disconnected'}, "
            f"{self.estimator} {self.estimator_state}"
        )


class StatusReader:
    """Reads a pipeline's counters; the sample rate is over the time since the last read."""

    def __init__(
        self,
        pipeline: Pipeline,
        clock: Callable[[], float] = time.monotonic,
        internal_outputs: Collection[str] = (),
    ) -> None:
        """``internal_outputs``: MAVLink outputs to the bridge's own helpers (the simulated
        operator under ``--sim``), not counted as clients."""
        self._pipeline = pipeline
        self._clock = clock
        self._internal = frozenset(internal_outputs)
        self._last_t = clock()
        self._last_samples = pipeline.stats.samples

    def read(self) -> BridgeStatus:
        p = self._pipeline
        now, samples = self._clock(), p.stats.samples
        dt = now - self._last_t
        rate = (samples - self._last_samples) / dt if dt > 0 else 0.0
        self._last_t, self._last_samples = now, samples
        decoder = p.decoder.stats
        return BridgeStatus(
            samples_per_s=rate,
            clients=clients_seen(p.endpoint.stats, self._internal),
            frames_corrupt=decoder.frames_corrupt,
            samples_lost=decoder.samples_lost,
            disconnects=p.stats.disconnects,
            device_connected=p.source.connected,
            estimator=p.settings.estimator,
            estimator_state=estimator_state(p.last_estimate),
        )


class _ClearingHandler(logging.Handler):
    """Stands in for a log handler while the status line is shown: the line is cleared before
    the record is written and drawn again after it."""

    def __init__(self, inner: logging.Handler, reporter: StatusReporter) -> None:
        super().__init__(inner.level)
        self.inner = inner
        self._reporter = reporter

    def emit(self, record: logging.LogRecord) -> None:
        try:
            with self._reporter.writing():
                self.inner.handle(record)
        except Exception:  # a closed terminal: logging's own report, as any handler does
            self.handleError(record)


class StatusReporter:
    """Shows a pipeline's status while it runs: ``with StatusReporter(pipeline, sys.stdout):``.

    ``stream.isatty()`` chooses the terminal line or the periodic log summary; ``enabled``
    False shows neither (``--quiet``)."""

    def __init__(
        self,
        pipeline: Pipeline,
        stream: TextIO,
        settings: StatusSettings = DEFAULT_STATUS_SETTINGS,
        enabled: bool = True,
        internal_outputs: Collection[str] = (),
    ) -> None:
        self.settings = settings
        self.enabled = enabled
        self.terminal = stream.isatty()
        self._stream = stream
        self._reader = StatusReader(pipeline, internal_outputs=internal_outputs)
        self._lock = threading.RLock()
        self._shown = ""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="status", daemon=True)
        self._swapped: list[tuple[logging.Logger, logging.Handler, _ClearingHandler]] = []

    def __enter__(self) -> StatusReporter:
        if self.enabled:
            if self.terminal:
                self._wrap_log_handlers()
            self._thread.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        with self._lock:
            self._clear()
            self._shown = ""
        self._unwrap_log_handlers()

    def _loop(self) -> None:
        interval = self.settings.refresh_s if self.terminal else self.settings.log_every_s
        while not self._stop.wait(interval):
            status = self._reader.read()
            if not self.terminal:
                log.info("%s", status.summary())
                continue
            try:
                self.show(status.line())
            except (OSError, ValueError) as exc:  # the terminal went away (closed, hung up)
                log.debug("status line stopped: %s", exc)
                return

    def show(self, text: str) -> None:
        """Draw ``text`` as the status line, cut to the terminal's width so it never wraps."""
        width = max(10, shutil.get_terminal_size((80, 24)).columns - 1)
        with self._lock:
            self._shown = text[:width]
            self._draw()

    @contextlib.contextmanager
    def writing(self) -> Iterator[None]:
        """A block that writes a line of its own: the status is cleared first, drawn after."""
        with self._lock:
            self._clear()
            try:
                yield
            finally:
                self._draw()

    def _clear(self) -> None:
        if self.terminal and self._shown:
            self._stream.write(CLEAR_LINE)
            self._stream.flush()

    def _draw(self) -> None:
        if self.terminal and self._shown:
            self._stream.write(CLEAR_LINE + self._shown)
            self._stream.flush()

    def _wrap_log_handlers(self) -> None:
        """Route the log through ``_ClearingHandler``s (the root logger's and ours)."""
        for logger in (logging.getLogger(), log):
            for handler in list(logger.handlers):
                wrapper = _ClearingHandler(handler, self)
                logger.removeHandler(handler)
                logger.addHandler(wrapper)
                self._swapped.append((logger, handler, wrapper))

    def _unwrap_log_handlers(self) -> None:
        for logger, handler, wrapper in reversed(self._swapped):
            logger.removeHandler(wrapper)
            logger.addHandler(handler)
        self._swapped.clear()
