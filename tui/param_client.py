"""The MAVLink parameter protocol from the ground station's side, over a ``MavlinkClient``:
fetch the whole list, read one, write one and learn whether the bridge took it.

Fetching: PARAM_REQUEST_LIST, then every PARAM_VALUE is kept by its 0-based ``param_index``
until ``param_count`` of them are in. UDP may drop some, so, as QGroundControl and MAVProxy
do, when nothing has arrived for ``list_gap_s`` the missing indices are asked for one by one
(PARAM_REQUEST_READ by index, ``batch`` at a time), each at most ``read_attempts`` times; after
that the fetch ends "incomplete" with the indices still missing. No PARAM_VALUE at all: the list
is asked for again, as often.

Writing: PARAM_SET with the value as MAV_PARAM_TYPE_REAL32 (the bridge serves every parameter
as REAL32, whole numbers included). The answer is the PARAM_VALUE echo: the value written means
accepted, any other value (the unchanged one) means refused, and the bridge then sends a
STATUSTEXT saying why, which is read from the client's log (``log_since``): the first warning
that names the parameter, or after ``reason_wait_s`` any warning since the write. A STATUSTEXT
naming the parameter without an echo ("Unknown parameter X") is a refusal too. Without either
the PARAM_SET is sent again every ``write_timeout_s``, ``write_attempts`` times in all, and then
the write ends with no answer (``retry_write`` starts it again). No write while a list comes in:
a list's PARAM_VALUE with the old value could not be told from a refusal's echo.

Everything here runs on the UI thread: ``poll(now)`` drains the subscription and does the
retries; the client's reader thread only fills the queue.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink.params import param_name
from tui.event_log import ORIGIN_VEHICLE, LogEntry
from tui.mavlink_names import SEVERITY_WARNING
from tui.param_state import (
    FetchState,
    ParamEntry,
    ParamSettings,
    WriteState,
    WriteStatus,
)
from tui.param_values import as_float32

__all__ = [
    "FetchState",
    "ParamClient",
    "ParamEntry",
    "ParamSettings",
    "WriteState",
    "WriteStatus",
]

WIRE_TYPE = mavlink2.MAV_PARAM_TYPE_REAL32
PARAM_ID_LEN = 16
BY_NAME = -1
"""PARAM_REQUEST_READ's param_index that means "by param_id"."""


class LinkClient(Protocol):
    """What ``ParamClient`` needs of ``tui.client.MavlinkClient``."""

    @property
    def vehicle(self) -> tuple[int, int] | None: ...

    def subscribe(self, types: Any, size: int = ...) -> Any: ...

    def unsubscribe(self, queue: Any) -> None: ...

    def send_message(self, write: Callable[[Any], None]) -> bool: ...

    def log_since(self, index: int = 0) -> list[LogEntry]: ...


@dataclass
class _Read:
    sent_s: float
    log_index: int
    attempts: int = 1


@dataclass
class _Fetch:
    state: FetchState = FetchState.IDLE
    received: set[int] = field(default_factory=set)
    last_progress_s: float = 0.0
    list_attempts: int = 0
    attempts_by_index: dict[int, int] = field(default_factory=dict)
    gave_up: tuple[int, ...] = ()


class ParamClient:
    """The parameter table as the bridge reports it, and the requests to keep it current. See
    the module docstring. ``close`` ends the subscription."""

    def __init__(
        self,
        client: LinkClient,
        settings: ParamSettings | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._client = client
        self.settings = settings if settings is not None else ParamSettings()
        self._clock = clock
        self._queue = client.subscribe(["PARAM_VALUE"])
        self._entries: dict[str, ParamEntry] = {}
        self._by_index: dict[int, str] = {}
        self.count: int | None = None
        self._fetch = _Fetch()
        self._reads: dict[str, _Read] = {}
        self.writes: dict[str, WriteStatus] = {}
        self.notes: list[str] = []
        """What the screen should say once (a read that failed, a count that changed)."""
        existing = client.log_since(0)
        self._log_next = existing[-1].index + 1 if existing else 0
        self._texts: list[LogEntry] = []
        """The bridge's warnings since the oldest open write or read."""

    def close(self) -> None:
        self._client.unsubscribe(self._queue)

    # the table

    @property
    def entries(self) -> list[ParamEntry]:
        """Every parameter known, in the bridge's order (those without an index last)."""
        return sorted(
            self._entries.values(),
            key=lambda e: (e.index < 0, e.index if e.index >= 0 else 0, e.name),
        )

    def get(self, name: str) -> ParamEntry | None:
        return self._entries.get(name)

    @property
    def fetch_state(self) -> FetchState:
        return self._fetch.state

    @property
    def received(self) -> int:
        """Parameters of the current fetch received so far."""
        return len(self._fetch.received)

    @property
    def missing(self) -> list[int]:
        """Indices of the current fetch not received (empty before the count is known)."""
        if self.count is None:
            return []
        return [i for i in range(self.count) if i not in self._fetch.received]

    def progress_text(self) -> str:
        """ "received 37 of 95", "95 parameters", ... for the status line."""
        state = self._fetch.state
        if state is FetchState.WAITING:
            return "Waiting for the bridge's heartbeat before asking for the parameters"
        if state is FetchState.LISTING:
            if self.count is None:
                return "Asking the bridge for its parameters..."
            return f"Parameters: received {self.received} of {self.count}"
        if state is FetchState.COMPLETE:
            return f"{self.count} parameters, all received"
        if state is FetchState.INCOMPLETE:
            gone = self._fetch.gave_up
            if self.count is None:
                return "No answer from the bridge to the parameter list request"
            shown = ", ".join(str(i) for i in gone[:8]) + (" ..." if len(gone) > 8 else "")
            return (
                f"Parameters: received {self.received} of {self.count}; no answer for index {shown}"
            )
        return f"{len(self._entries)} parameters" if self._entries else "No parameters yet"

    # requests

    def fetch_all(self) -> None:
        """Ask for the whole list again (values stay shown until replaced)."""
        self._fetch = _Fetch(state=FetchState.WAITING, last_progress_s=self._clock())
        self._start_fetch(self._clock())

    def refresh(self, name: str) -> str | None:
        """Ask for ``name``'s value again; the reason when it cannot be sent."""
        target = self._client.vehicle
        if target is None:
            return "no bridge heartbeat yet"
        self._absorb_log()
        self._reads[name] = _Read(self._clock(), self._log_next)
        self._send_read(target, name, BY_NAME)
        return None

    def reading(self, name: str) -> bool:
        return name in self._reads

    def write(self, name: str, value: float) -> str | None:
        """Send PARAM_SET ``name`` = ``value``; the reason when it cannot be sent. The outcome
        shows in ``writes[name]``."""
        target = self._client.vehicle
        if target is None:
            return "no bridge heartbeat yet, so there is nobody to send it to"
        if self._fetch.state in (FetchState.LISTING, FetchState.WAITING):
            return "the parameter list is still coming in: write when it is complete"
        if len(name.encode("ascii", "replace")) > PARAM_ID_LEN:
            return f"{name} is longer than {PARAM_ID_LEN} characters"
        now = self._clock()
        entry = self._entries.get(name)
        self._absorb_log()
        status = WriteStatus(
            name, as_float32(value), entry.value if entry else None, now, log_index=self._log_next
        )
        self.writes[name] = status
        self._send_set(target, status)
        return None

    def retry_write(self, name: str) -> str | None:
        old = self.writes.get(name)
        if old is None:
            return f"no write of {name} to retry"
        return self.write(name, old.value)

    # the UI thread's timer

    def poll(self, now: float | None = None) -> set[str]:
        """Take in what arrived, do what is due; the names whose value or write changed."""
        now = self._clock() if now is None else now
        changed: set[str] = set()
        vehicle = self._client.vehicle
        for msg in self._queue.drain():
            if vehicle is not None and (msg.get_srcSystem(), msg.get_srcComponent()) != vehicle:
                continue  # another vehicle's parameters
            name = self._value_received(msg, now)
            if name is not None:
                changed.add(name)
        changed |= self._texts_received(now)
        changed |= self._due(now, vehicle)
        return changed

    # incoming

    def _value_received(self, msg: Any, now: float) -> str | None:
        try:
            name = param_name(msg.param_id)
            value = as_float32(float(msg.param_value))
            count = int(msg.param_count)
            index = int(msg.param_index)
        except (AttributeError, TypeError, ValueError):
            return None
        if not name:
            return None
        if count > 0 and count != self.count:
            if self.count is not None:
                self.notes.append(
                    f"The bridge now has {count} parameters (was {self.count}): "
                    "the list is fetched again"
                )
                self._entries.clear()
                self._by_index.clear()
                if self._fetch.state is not FetchState.LISTING:
                    self._fetch = _Fetch(state=FetchState.LISTING, last_progress_s=now)
                    self._send_list()
                else:
                    self._fetch.received.clear()
            self.count = count
        if not (0 <= index < (self.count or 0)):
            index = self._entries[name].index if name in self._entries else -1
        self._entries[name] = ParamEntry(name, value, index)
        if index >= 0:
            self._by_index[index] = name
        self._reads.pop(name, None)
        fetch = self._fetch
        if fetch.state in (FetchState.LISTING, FetchState.INCOMPLETE) and index >= 0:
            if index not in fetch.received:
                fetch.received.add(index)
                fetch.last_progress_s = now
            if self.count is not None and len(fetch.received) >= self.count:
                fetch.state = FetchState.COMPLETE
        status = self.writes.get(name)
        if status is not None and status.state is WriteState.SENDING:
            status.echoed = value
            if value == status.value:
                status.state = WriteState.ACCEPTED
            else:
                status.state = WriteState.REFUSED
                status.refused_s = now
        return name

    def _absorb_log(self) -> None:
        new = self._client.log_since(self._log_next)
        if new:
            self._log_next = new[-1].index + 1
        for entry in new:
            if entry.origin == ORIGIN_VEHICLE and entry.severity <= SEVERITY_WARNING:
                self._texts.append(entry)

    def _texts_received(self, now: float) -> set[str]:
        self._absorb_log()
        changed: set[str] = set()
        for name, status in self.writes.items():
            if status.done:
                continue
            reason = self._reason_for(name, status.log_index)
            if status.state is WriteState.SENDING and reason:
                status.state, status.reason, status.reason_final = (
                    WriteState.REFUSED,
                    reason,
                    True,
                )
                status.refused_s = now
                changed.add(name)
            elif status.state is WriteState.REFUSED and not status.reason_final:
                if reason:
                    status.reason, status.reason_final = reason, True
                    changed.add(name)
                elif status.refused_s is not None and (
                    now - status.refused_s >= self.settings.reason_wait_s
                ):
                    status.reason = self._any_warning_since(status.log_index)
                    status.reason_final = True
                    changed.add(name)
        for name in list(self._reads):
            reason = self._reason_for(name, self._reads[name].log_index)
            if reason and "unknown parameter" in reason.lower():
                del self._reads[name]
                self.notes.append(f"Reading {name}: {reason}")
                changed.add(name)
        oldest = min(
            [s.log_index for s in self.writes.values() if not s.done]
            + [r.log_index for r in self._reads.values()],
            default=self._log_next,
        )
        self._texts = [e for e in self._texts if e.index >= oldest]
        return changed

    def _reason_for(self, name: str, since_index: int) -> str:
        """The first warning since ``since_index`` naming ``name`` as a whole word."""
        pattern = re.compile(rf"(?<![A-Z0-9_]){re.escape(name.upper())}(?![A-Z0-9_])")
        for entry in self._texts:
            if entry.index >= since_index and pattern.search(entry.text.upper()):
                return entry.text
        return ""

    def _any_warning_since(self, since_index: int) -> str:
        return "; ".join(entry.text for entry in self._texts if entry.index >= since_index)

    # retries

    def _due(self, now: float, target: tuple[int, int] | None) -> set[str]:
        changed: set[str] = set()
        if target is None:
            return changed
        if self._fetch.state is FetchState.WAITING:
            self._start_fetch(now)
        elif self._fetch.state is FetchState.LISTING:
            self._fetch_retries(now, target)
        for name, read in list(self._reads.items()):
            if now - read.sent_s < self.settings.read_timeout_s:
                continue
            if read.attempts >= self.settings.read_attempts:
                del self._reads[name]
                self.notes.append(f"No answer from the bridge to a read of {name}")
                changed.add(name)
                continue
            read.attempts += 1
            read.sent_s = now
            self._send_read(target, name, BY_NAME)
        for name, status in self.writes.items():
            if status.state is not WriteState.SENDING:
                continue
            if now - status.sent_s < self.settings.write_timeout_s:
                continue
            changed.add(name)
            if status.attempts >= self.settings.write_attempts:
                status.state = WriteState.NO_ANSWER
                continue
            status.attempts += 1
            status.sent_s = now
            self._send_set(target, status)
        return changed

    def _start_fetch(self, now: float) -> None:
        if self._client.vehicle is None:
            return
        self._fetch.state = FetchState.LISTING
        self._fetch.last_progress_s = now
        self._fetch.list_attempts = 1
        self._send_list()

    def _fetch_retries(self, now: float, target: tuple[int, int]) -> None:
        fetch = self._fetch
        if now - fetch.last_progress_s < self.settings.list_gap_s:
            return
        fetch.last_progress_s = now
        if self.count is None:
            if fetch.list_attempts >= self.settings.read_attempts:
                fetch.state = FetchState.INCOMPLETE
                return
            fetch.list_attempts += 1
            self._send_list()
            return
        due = [
            i
            for i in self.missing
            if fetch.attempts_by_index.get(i, 0) < self.settings.read_attempts
        ]
        if not due:
            fetch.state = FetchState.INCOMPLETE
            fetch.gave_up = tuple(self.missing)
            return
        for index in due[: self.settings.batch]:
            fetch.attempts_by_index[index] = fetch.attempts_by_index.get(index, 0) + 1
            self._send_read(target, "", index)

    # sending

    def _send_list(self) -> None:
        target = self._client.vehicle
        if target is None:
            return
        system, component = target
        self._client.send_message(lambda mav: mav.param_request_list_send(system, component))

    def _send_read(self, target: tuple[int, int], name: str, index: int) -> None:
        system, component = target
        raw = name.encode("ascii", "replace")[:PARAM_ID_LEN]
        self._client.send_message(
            lambda mav: mav.param_request_read_send(system, component, raw, index)
        )

    def _send_set(self, target: tuple[int, int], status: WriteStatus) -> None:
        system, component = target
        raw = status.name.encode("ascii", "replace")[:PARAM_ID_LEN]
        value = status.value
        self._client.send_message(
            lambda mav: mav.param_set_send(system, component, raw, value, WIRE_TYPE)
        )
