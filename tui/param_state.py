"""What the parameter client keeps: its retry timing, a parameter as the bridge reported it,
where a fetch stands, and each write with what became of it (``tui.param_client``)."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from tui.param_values import format_number

__all__ = ["FetchState", "ParamEntry", "ParamSettings", "WriteState", "WriteStatus"]


@dataclass(frozen=True)
class ParamSettings:
    """Timing of the retries, in seconds of the client's clock; attempts count the first."""

    list_gap_s: float = 1.0
    batch: int = 10
    read_timeout_s: float = 1.0
    read_attempts: int = 5
    write_timeout_s: float = 1.0
    write_attempts: int = 3
    reason_wait_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("list_gap_s", "read_timeout_s", "write_timeout_s", "reason_wait_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")
        for name in ("batch", "read_attempts", "write_attempts"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")


@dataclass(frozen=True)
class ParamEntry:
    """A parameter as the bridge last reported it: ``value`` is the float32 as its shortest
    decimal, ``index`` 0-based (-1 when the bridge gave none)."""

    name: str
    value: float
    index: int


class FetchState(enum.Enum):
    IDLE = "idle"
    WAITING = "waiting for the bridge's heartbeat"
    LISTING = "receiving"
    COMPLETE = "complete"
    INCOMPLETE = "incomplete"


class WriteState(enum.Enum):
    SENDING = "sending"
    ACCEPTED = "accepted"
    REFUSED = "refused"
    NO_ANSWER = "no answer"


@dataclass
class WriteStatus:
    """One write and what became of it. ``previous`` is the value before it (None: unknown),
    ``echoed`` the value the bridge answered with, ``reason`` its STATUSTEXT."""

    name: str
    value: float
    previous: float | None
    sent_s: float
    attempts: int = 1
    state: WriteState = WriteState.SENDING
    echoed: float | None = None
    reason: str = ""
    refused_s: float | None = None
    reason_final: bool = False
    log_index: int = 0
    """The client's log position when it was first sent: a reason is looked for after it."""

    @property
    def done(self) -> bool:
        return self.state is not WriteState.SENDING and (
            self.state is not WriteState.REFUSED or self.reason_final
        )

    def describe(self, settings: ParamSettings) -> str:
        """One line for the screen."""
        wanted = format_number(self.value)
        if self.state is WriteState.SENDING:
            return (
                f"Writing {self.name} = {wanted}... "
                f"(attempt {self.attempts} of {settings.write_attempts})"
            )
        if self.state is WriteState.ACCEPTED:
            return f"{self.name} = {wanted}: accepted by the bridge"
        if self.state is WriteState.REFUSED:
            why = self.reason or ("waiting for the reason..." if not self.reason_final else "")
            kept = "" if self.echoed is None else f" It stays {format_number(self.echoed)}."
            why = (why or "no reason given").rstrip(".")
            return f"{self.name} = {wanted} refused by the bridge: {why}.{kept}"
        total = settings.write_attempts * settings.write_timeout_s
        return (
            f"No answer from the bridge to {self.name} = {wanted} in {total:g} s "
            f"({self.attempts} tries)"
        )
