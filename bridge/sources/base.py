"""What every byte source offers the pipeline, and the events it reports.

A source hands the pipeline raw device bytes and takes host commands back. Live sources (a serial
port, the simulated Arduino on a pty) survive the device vanishing: ``read()`` keeps returning
``b""`` while they reconnect on their own, and the pipeline learns of the gap through
``drain_events()``, so one unplugged cable never ends a session. Replayed sources (a capture) end
by setting ``finished``.
"""

from __future__ import annotations

import enum
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable


class SourceError(Exception):
    """A source could not be opened or used; the message says what was wrong and what to do."""


class SourceEventKind(str, enum.Enum):
    """Link transitions a source reports."""

    DISCONNECTED = "disconnected"
    """The device vanished (cable pulled, device reset by the OS, pty closed); retrying."""
    RECONNECTED = "reconnected"
    """The device is back at the same path and bytes flow again."""


@dataclass(frozen=True, slots=True)
class SourceEvent:
    """One link transition; ``time_s`` is on the source's clock (``time.monotonic`` by default)."""

    kind: SourceEventKind
    message: str
    time_s: float


class EventQueue:
    """A small thread-safe queue of ``SourceEvent`` for sources to share.

    Bounded so a source that flaps for hours while nobody drains cannot grow without limit;
    ``dropped`` counts what fell off the front.
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic, max_events: int = 1000) -> None:
        self._clock = clock
        self._max_events = max_events
        self._events: list[SourceEvent] = []
        self._lock = threading.Lock()
        self.dropped = 0

    def push(self, kind: SourceEventKind, message: str) -> SourceEvent:
        event = SourceEvent(kind=kind, message=message, time_s=self._clock())
        with self._lock:
            self._events.append(event)
            excess = len(self._events) - self._max_events
            if excess > 0:
                del self._events[:excess]
                self.dropped += excess
        return event

    def drain(self) -> list[SourceEvent]:
        with self._lock:
            events, self._events = self._events, []
        return events


@runtime_checkable
class ByteSource(Protocol):
    """The interface the pipeline reads device bytes through.

    Call ``open()`` once, then ``read()`` in a loop from one thread; ``write()`` may be called
    between reads. ``close()`` is idempotent.
    """

    @property
    def description(self) -> str:
        """Human-readable name for logs and the UI, e.g. ``serial /dev/ttyUSB0 @ 500000 baud``."""
        ...

    @property
    def connected(self) -> bool:
        """True while the device is attached and bytes can flow."""
        ...

    @property
    def finished(self) -> bool:
        """True once a finite source (a capture) has delivered everything; live sources: False."""
        ...

    def open(self) -> None:
        """Open the device; raises ``SourceError`` with a specific message when it cannot."""
        ...

    def read(self, timeout_s: float) -> bytes:
        """Wait up to ``timeout_s`` seconds for bytes and return what arrived.

        Returns ``b""`` on timeout and also while disconnected or reconnecting: a vanished device
        never raises here, it is reported through ``drain_events()``.
        """
        ...

    def write(self, data: bytes) -> None:
        """Send host command bytes to the device; dropped (and counted) while disconnected."""
        ...

    def close(self) -> None: ...

    def drain_events(self) -> list[SourceEvent]:
        """Link transitions since the last call, oldest first."""
        ...


MAX_READ_MINIMUM = 255
"""The most bytes a ``MinimumReads`` read can wait for (termios ``VMIN`` is one byte)."""


@runtime_checkable
class MinimumReads(Protocol):
    """A source whose reads can wait until a number of bytes has arrived (a tty on Linux:
    ``bridge.sources.serial_port``); the loop uses it to wake once per stream period
    (``bridge.loop_timing``)."""

    @property
    def read_minimum_supported(self) -> bool:
        """Whether ``set_read_minimum`` has any effect here."""
        ...

    def set_read_minimum(self, nbytes: int) -> None:
        """From the next read on, wait until ``nbytes`` (at most ``MAX_READ_MINIMUM``) are
        waiting (1: any)."""
        ...
