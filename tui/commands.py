"""COMMAND_LONG to the vehicle, with the MAVLink retry rules and results in the log.

A command is pending until its COMMAND_ACK arrives. Without one it is resent after
``command_timeout_s`` with ``confirmation`` counting the resends (as MAVLink asks, so the
vehicle can tell a repeat from a new command), at most ``command_attempts`` sends in all, then
reported as unanswered. MAV_RESULT_IN_PROGRESS means the vehicle has it and is working (a gyro
calibration, say): it is never resent after that, and the final answer is awaited for up to
``command_in_progress_timeout_s`` since the last IN_PROGRESS. One
command of each MAV_CMD is pending at a time: sending it again replaces the older one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from tui.event_log import EventLog
from tui.mavlink_names import SEVERITY_INFO, SEVERITY_WARNING, command_name, result_name
from tui.settings import ClientSettings

MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN = 246
REBOOT_ACTION_REBOOT = 1
"""param1 of MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: the bridge restarts its estimator."""
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5
COMMAND_LONG_PARAMS = 7


@dataclass
class PendingCommand:
    """A sent command awaiting its COMMAND_ACK. ``sent_s`` is the last send (monotonic
    seconds); ``attempts`` counts the sends so far."""

    label: str
    command: int
    params: tuple[float, ...]
    target: tuple[int, int]
    sent_s: float
    attempts: int
    in_progress: bool = False
    """An IN_PROGRESS answer came: the vehicle has it; wait for the final one, never resend."""


def command_long_params(params: Sequence[float]) -> tuple[float, ...]:
    """``params`` as COMMAND_LONG's seven floats, the missing ones 0."""
    values = tuple(float(p) for p in params)
    if len(values) > COMMAND_LONG_PARAMS:
        raise ValueError(f"COMMAND_LONG has 7 parameters, got {len(values)}")
    return values + (0.0,) * (COMMAND_LONG_PARAMS - len(values))


def send_command_long(mav: Any, pending: PendingCommand, confirmation: int) -> None:
    """Write ``pending`` as a COMMAND_LONG on pymavlink's ``mav`` (the connection's encoder)."""
    system, component = pending.target
    mav.command_long_send(system, component, pending.command, confirmation, *pending.params)


class CommandTracker:
    """The pending commands and what became of them (logged as "``label``: RESULT").

    Not thread-safe: the client calls it with its state lock held.
    """

    def __init__(self, settings: ClientSettings, log: EventLog):
        self._timeout_s = settings.command_timeout_s
        self._attempts = settings.command_attempts
        self._in_progress_timeout_s = settings.command_in_progress_timeout_s
        self._identity = settings.identity
        self._log = log
        self._pending: dict[int, PendingCommand] = {}

    def start(
        self,
        label: str,
        command: int,
        params: tuple[float, ...],
        target: tuple[int, int],
        now_s: float,
    ) -> PendingCommand:
        """Register a command about to be sent for the first time (confirmation 0)."""
        pending = PendingCommand(label, command, params, target, now_s, 1)
        self._pending[command] = pending
        self._log.append(
            SEVERITY_INFO, f"{label}: sent {command_name(command)} to {target[0]}/{target[1]}"
        )
        return pending

    def acknowledged(
        self, msg: Any, source: tuple[int, int], now_s: float
    ) -> tuple[PendingCommand, int] | None:
        """Take a COMMAND_ACK from ``source``; answers to another ground station, or to a
        command not pending for that vehicle, are ignored. Returns the command it finished
        with its MAV_RESULT (None if it finished none)."""
        target = (getattr(msg, "target_system", 0), getattr(msg, "target_component", 0))
        ours = self._identity
        if target[0] not in (0, ours[0]) or target[1] not in (0, ours[1]):
            return None  # an answer to another ground station
        pending = self._pending.get(int(msg.command))
        if pending is None or pending.target != source:
            return None
        result = int(msg.result)
        if result == MAV_RESULT_IN_PROGRESS:
            pending.sent_s = now_s  # still working: keep waiting, do not resend
            if not pending.in_progress:  # the vehicle may repeat it: say it once
                self._log.append(SEVERITY_INFO, f"{pending.label}: in progress")
            pending.in_progress = True
            return None
        del self._pending[pending.command]
        severity = SEVERITY_INFO if result == MAV_RESULT_ACCEPTED else SEVERITY_WARNING
        self._log.append(severity, f"{pending.label}: COMMAND_ACK {result_name(result)}")
        return pending, result

    def due(self, now_s: float) -> list[tuple[PendingCommand, int]]:
        """The commands to resend now with their confirmation numbers; those out of attempts
        are dropped and reported."""
        resend: list[tuple[PendingCommand, int]] = []
        for command, pending in list(self._pending.items()):
            if pending.in_progress:
                if now_s - pending.sent_s >= self._in_progress_timeout_s:
                    del self._pending[command]
                    self._log.append(
                        SEVERITY_WARNING,
                        f"{pending.label}: in progress, but no final COMMAND_ACK within "
                        f"{self._in_progress_timeout_s:g} s",
                    )
                continue
            if now_s - pending.sent_s < self._timeout_s:
                continue
            if pending.attempts >= self._attempts:
                del self._pending[command]
                self._log.append(
                    SEVERITY_WARNING,
                    f"{pending.label}: no COMMAND_ACK from {pending.target[0]}/"
                    f"{pending.target[1]} after {pending.attempts} tries",
                )
                continue
            pending.attempts += 1
            pending.sent_s = now_s
            resend.append((pending, pending.attempts - 1))
        return resend
