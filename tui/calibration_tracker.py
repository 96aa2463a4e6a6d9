"""Where a calibration stands, from what the bridge says: a pure state machine the walkthrough
screen feeds with messages (``client.subscribe``: COMMAND_ACK, COMMAND_LONG, MAG_CAL_PROGRESS,
MAG_CAL_REPORT, HEARTBEAT) and STATUSTEXT lines (``client.log_since``), and asks what to show.

It never sends anything: ``start`` returns the command for the screen to send, ``next`` says
whether a confirmation may go out now. Times are the caller's monotonic seconds, so tests feed
constructed messages at chosen times.

Rules it keeps, from what ground-station users complain about:

- Next only when the bridge asks (a prompt, or ACCELCAL_VEHICLE_POS naming a position), once per
  request: the bridge repeats the position every second until it hears the confirmation, and a
  repeat that crossed ours in flight (within ``REPEAT_GRACE_S``) must not skip a step. A repeat
  past that grace means the confirmation got lost, and Next comes back.
- Never looks stuck: ``stall`` says when the bridge has not answered or not progressed.
- Locked while busy: ``busy`` is True while a calibration of ours runs and while the bridge's
  HEARTBEAT says CALIBRATING for one someone else started.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import all as dialect

from tui.calibration_kinds import (
    KINDS,
    MAG_CAL_FAILURES,
    POSITION_FAILED,
    POSITION_SUCCESS,
    SIX_POSITIONS,
    Kind,
    asked_position,
    asked_turns,
    reason_before_prompt,
    start_command,
)

REPEAT_GRACE_S = 3.0
"""A position request repeated this soon after our confirmation crossed it in flight."""
ANSWER_TIMEOUT_S = 3.0
"""No COMMAND_ACK to a start (or cancel) this long: say the bridge does not answer."""
COMPASS_QUIET_S = 5.0
"""No new compass progress this long: say so (the device may have stopped turning)."""
SUCCESS_WORDS = "Calibration successful"
FAILED_WORDS = "Calibration FAILED"
CANCELLED_WORDS = "Calibration cancelled"
FINAL_ACK_COMMANDS = {Kind.GYRO, Kind.LEVEL}
"""Kinds whose final COMMAND_ACK (after IN_PROGRESS) carries the result."""


class Phase(enum.Enum):
    IDLE = "idle"
    STARTING = "starting"
    RUNNING = "running"
    WAITING = "waiting"
    """The bridge asks the person for something and waits for Next."""
    MEASURING = "measuring"
    """Next was sent: the bridge measures the position or the turn."""
    ACCEPT = "accept"
    """A compass result waits for Accept or Cancel."""
    SUCCESS = "success"
    FAILED = "failed"
    CANCELLED = "cancelled"
    REFUSED = "refused"


ACTIVE = frozenset({Phase.STARTING, Phase.RUNNING, Phase.WAITING, Phase.MEASURING, Phase.ACCEPT})
ENDED = frozenset({Phase.SUCCESS, Phase.FAILED, Phase.CANCELLED, Phase.REFUSED})
STEP_DONE, STEP_CURRENT, STEP_PENDING = "done", "current", "pending"


@dataclass
class CompassState:
    """The latest MAG_CAL_PROGRESS / MAG_CAL_REPORT of compass 0."""

    pct: int = 0
    mask: bytes = bytes(10)
    attempt: int = 0
    status: int = dialect.MAG_CAL_NOT_STARTED
    report: Any | None = None

    @property
    def sections(self) -> int:
        return sum(bin(b).count("1") for b in self.mask)


@dataclass
class CalibrationTracker:
    """See the module docstring. One tracker follows one calibration at a time."""

    kind: Kind | None = None
    phase: Phase = Phase.IDLE
    instruction: str = ""
    """The bridge's latest prompt or instruction (the walkthrough shows it as the one step)."""
    reason: str = ""
    """Why it failed or was refused, or why a step is asked for again."""
    result: str = ""
    """The bridge's success text ("Calibration successful: gyro bias ...")."""
    step: int | None = None
    """Six positions: index 0..5 into SIX_POSITIONS; gyro scale: axis 0..2."""
    turns: int = 1
    compass: CompassState = field(default_factory=CompassState)
    ack_progress: int | None = None
    """COMMAND_ACK.progress of an IN_PROGRESS answer, when the bridge fills it (0..100)."""
    remote_busy: bool = False
    """The bridge's HEARTBEAT says CALIBRATING."""
    started_s: float = 0.0
    answered_s: float | None = None
    progress_s: float = 0.0
    """When the bridge last showed progress (a prompt, a new percentage, a step)."""
    confirmed_s: float | None = None
    cancel_s: float | None = None
    accept_s: float | None = None
    requests: int = 0
    """Requests for the person so far (each prompt, each re-ask): a new one resets the turn
    count and the rest measurement."""
    _command: int | None = None
    _request_open: bool = False
    """The bridge's current request is still unconfirmed."""

    # -- what the screen asks ----------------------------------------------------------------

    @property
    def busy(self) -> bool:
        return self.phase in ACTIVE or self.remote_busy

    @property
    def ours_running(self) -> bool:
        return self.phase in ACTIVE

    @property
    def can_next(self) -> bool:
        return self.phase is Phase.WAITING and self._request_open

    @property
    def can_accept(self) -> bool:
        return self.phase is Phase.ACCEPT and self.accept_s is None

    def steps(self) -> list[str]:
        """Done / current / pending for each of the six positions or three axes."""
        count = 6 if self.kind is Kind.ACCEL else 3
        if self.phase is Phase.SUCCESS:
            return [STEP_DONE] * count
        if self.step is None:
            return [STEP_PENDING] * count
        return [
            STEP_DONE if i < self.step else STEP_CURRENT if i == self.step else STEP_PENDING
            for i in range(count)
        ]

    def fraction(self) -> float | None:
        """Progress 0..1 as far as the bridge tells it; None when it does not (gyro, level:
        the screen then shows the time it normally takes)."""
        if self.phase is Phase.SUCCESS:
            return 1.0
        if self.kind is Kind.COMPASS:
            return self.compass.pct / 100.0
        if self.kind in (Kind.ACCEL, Kind.GYRO_SCALE):
            return 0.0 if self.step is None else self.step / (6 if self.kind is Kind.ACCEL else 3)
        if self.ack_progress is not None:
            return self.ack_progress / 100.0
        return None

    def stall(self, now_s: float) -> str | None:
        """Why the walkthrough may look stuck, in words, or None while all is well."""
        if self.cancel_s is not None and self.phase in ACTIVE:
            waited = now_s - self.cancel_s
            return (
                f"Cancel sent {waited:.0f} s ago; waiting for the bridge." if waited > 2 else None
            )
        if self.phase is Phase.ACCEPT and self.accept_s is not None:
            waited = now_s - self.accept_s
            if waited > ANSWER_TIMEOUT_S:
                return (
                    f"Accept sent {waited:.0f} s ago, but the bridge has not reported the result "
                    "applied (MAG_CAL_REPORT autosaved)."
                )
            return None
        if self.phase is Phase.STARTING:
            waited = now_s - self.started_s
            if waited > ANSWER_TIMEOUT_S:
                return f"The bridge has not answered the start for {waited:.0f} s."
            return None
        if self.phase not in (Phase.RUNNING, Phase.MEASURING) or self.kind is None:
            return None
        quiet = now_s - self.progress_s
        limit = COMPASS_QUIET_S if self.kind is Kind.COMPASS else KINDS[self.kind].expected_s
        if quiet <= limit:
            return None
        if self.kind is Kind.COMPASS:
            return (
                f"No compass progress for {quiet:.0f} s: keep rotating the device, "
                "through the orientations not covered yet."
            )
        return f"No word from the bridge for {quiet:.0f} s: keep the device still, or cancel."

    # -- what the screen tells it ------------------------------------------------------------

    def start(self, kind: Kind, now_s: float, turns: int = 1) -> tuple[int, tuple[float, ...]]:
        """Begin following ``kind``; returns (command, params) to send. RuntimeError while busy
        (the screen locks its buttons, this is the last guard)."""
        if self.busy:
            raise RuntimeError("a calibration is running: cancel it or wait for its end")
        command, params = start_command(kind, turns)
        fresh = CalibrationTracker(kind=kind, phase=Phase.STARTING, turns=turns)
        fresh.started_s = fresh.progress_s = now_s
        fresh.instruction = KINDS[kind].advice
        fresh._command = command
        fresh.remote_busy = self.remote_busy
        self.__dict__.update(fresh.__dict__)
        return command, params

    def next(self, now_s: float) -> bool:
        """The person pressed Next: True when a confirmation should go out now (the bridge
        asks and nothing was confirmed for this request yet), else False (ignored)."""
        if not self.can_next:
            return False
        self._request_open = False
        self.confirmed_s = now_s
        self.phase = Phase.MEASURING
        self.progress_s = now_s
        return True

    def cancel_sent(self, now_s: float) -> None:
        self.cancel_s = now_s

    def accept_sent(self, now_s: float) -> None:
        self.accept_s = now_s
        self.progress_s = now_s

    def forget(self) -> None:
        """Back to the menu after an ended calibration (keeps whether the bridge is busy)."""
        if self.phase in ENDED:
            busy = self.remote_busy
            self.__dict__.update(CalibrationTracker().__dict__)
            self.remote_busy = busy

    def feed(self, msg: Any, now_s: float) -> None:
        """One message from the bridge; types other than those below are ignored."""
        kind = msg.get_type()
        try:
            if kind == "HEARTBEAT":
                self.remote_busy = int(msg.system_status) == dialect.MAV_STATE_CALIBRATING
            elif kind == "COMMAND_ACK":
                self._ack(msg, now_s)
            elif kind == "COMMAND_LONG" and msg.command == dialect.MAV_CMD_ACCELCAL_VEHICLE_POS:
                self._position_request(int(msg.param1), now_s)
            elif kind == "MAG_CAL_PROGRESS":
                self._mag_progress(msg, now_s)
            elif kind == "MAG_CAL_REPORT":
                self._mag_report(msg, now_s)
        except (AttributeError, TypeError, ValueError):
            return  # a malformed message changes nothing

    def statustext(self, text: str, now_s: float) -> None:
        """One STATUSTEXT line from the bridge (reassembled)."""
        if " calibration refused: " in text and self.phase in (Phase.STARTING, Phase.REFUSED):
            self.reason = text  # names the calibration that runs
            return
        if self.phase in (Phase.SUCCESS, Phase.FAILED) and self.kind in FINAL_ACK_COMMANDS:
            # the final ACK may be read before the text that says what came out
            if text.startswith(SUCCESS_WORDS) and not self.result:
                self.result = text
            elif text.startswith(FAILED_WORDS):
                self.reason = text.removeprefix(FAILED_WORDS).lstrip(":. ") or self.reason
            return
        if self.phase not in ACTIVE or self.kind is None:
            return
        if self.phase is Phase.STARTING and self.kind not in FINAL_ACK_COMMANDS:
            # The first prompt may be read before the ACK that came just ahead of it.
            if not text.startswith(("Place vehicle", "Turn the vehicle")):
                return
            self._answered(now_s, Phase.RUNNING)
        if text.startswith(SUCCESS_WORDS):
            self.result = text
            if self.kind is Kind.COMPASS and self.phase is Phase.ACCEPT:
                return  # the report says whether it waits for Accept or was applied
            if self.kind not in FINAL_ACK_COMMANDS and self.kind is not Kind.COMPASS:
                self._end(Phase.SUCCESS, now_s)
            return
        if text.startswith(FAILED_WORDS):
            self.reason = text.removeprefix(FAILED_WORDS).lstrip(":. ") or "no reason given"
            if self.kind not in FINAL_ACK_COMMANDS and self.kind is not Kind.COMPASS:
                self._end(Phase.FAILED, now_s)  # the compass ends at its MAG_CAL_REPORT
            return
        if text.startswith(CANCELLED_WORDS):
            self.reason = text
            self._end(Phase.CANCELLED, now_s)
            return
        if " calibration ended: " in text:
            self.reason = text  # the bridge gave the run up ("... calibration ended: ...")
            self._end(Phase.FAILED, now_s)
            return
        self._prompt(text, now_s)

    # -- the rules ---------------------------------------------------------------------------

    def _answered(self, now_s: float, phase: Phase) -> None:
        self.answered_s = now_s
        self.progress_s = now_s
        if self.phase is Phase.STARTING:
            self.phase = phase

    def _end(self, phase: Phase, now_s: float) -> None:
        self.phase = phase
        self.progress_s = now_s
        self._request_open = False

    def _ack(self, msg: Any, now_s: float) -> None:
        command, result = int(msg.command), int(msg.result)
        if self.kind is None or self.phase not in ACTIVE:
            return
        if command == self._command and self.phase is Phase.STARTING:
            if result == dialect.MAV_RESULT_IN_PROGRESS:
                self._answered(now_s, Phase.RUNNING)
            elif result == dialect.MAV_RESULT_ACCEPTED:
                if self.kind in FINAL_ACK_COMMANDS:
                    self._answered(now_s, Phase.RUNNING)
                    self._end(Phase.SUCCESS, now_s)
                else:
                    self._answered(now_s, Phase.RUNNING)
            else:
                self.reason = _refusal(result)
                self._end(Phase.REFUSED, now_s)
            return
        if command == self._command and self.kind in FINAL_ACK_COMMANDS:
            if result == dialect.MAV_RESULT_IN_PROGRESS:
                progress = int(getattr(msg, "progress", 0) or 0)
                if 0 < progress <= 100:
                    self.ack_progress = progress
                    self.progress_s = now_s
            elif result == dialect.MAV_RESULT_ACCEPTED:
                self._end(Phase.SUCCESS, now_s)
            else:
                self.reason = self.reason or _refusal(result)
                self._end(Phase.FAILED, now_s)
            return
        accept = command == dialect.MAV_CMD_DO_ACCEPT_MAG_CAL and self.accept_s is not None
        if accept and result != dialect.MAV_RESULT_ACCEPTED:
            self.reason = "The bridge refused the Accept: " + _refusal(result)
            self.accept_s = None

    def _position_request(self, position: int, now_s: float) -> None:
        if self.kind is not Kind.ACCEL or self.phase not in ACTIVE:
            return
        if self.phase is Phase.STARTING:
            self._answered(now_s, Phase.RUNNING)
        if position == POSITION_SUCCESS:
            self._end(Phase.SUCCESS, now_s)
            return
        if position == POSITION_FAILED:
            self.reason = self.reason or "the bridge reported the calibration FAILED"
            self._end(Phase.FAILED, now_s)
            return
        if position not in SIX_POSITIONS:
            return
        index = SIX_POSITIONS.index(position)
        if index == self.step and not self._request_open:
            crossed = self.confirmed_s is not None and now_s - self.confirmed_s <= REPEAT_GRACE_S
            if crossed or self.phase is not Phase.MEASURING:
                return  # a duplicate: ignored
            self.reason = "The bridge still asks for this position: press Next again."
        elif index == self.step:
            return  # the repeat of a request we have not confirmed yet
        self._ask(index, now_s)

    def _prompt(self, text: str, now_s: float) -> None:
        """A STATUSTEXT that is neither an end nor a refusal: a prompt or an instruction."""
        if self.kind is Kind.ACCEL:
            position = asked_position(text)
            if position is None:
                self.instruction = text
                return
            self.reason = reason_before_prompt(text)
            self._ask(SIX_POSITIONS.index(position), now_s, text)
            return
        if self.kind is Kind.GYRO_SCALE:
            asked = asked_turns(text)
            if asked is None:
                self.instruction = text
                return
            self.turns = asked[1]
            self.reason = reason_before_prompt(text)
            self._ask(asked[0], now_s, text)
            return
        self.instruction = text
        self.progress_s = now_s

    def _ask(self, step: int, now_s: float, text: str = "") -> None:
        if step != self.step:
            self.reason = reason_before_prompt(text) if text else ""
        self.step = step
        if text:
            self.instruction = text[len(reason_before_prompt(text)) :].strip()
        self.phase = Phase.WAITING
        self.requests += 1
        self._request_open = True
        self.confirmed_s = None
        self.progress_s = now_s

    def _mag_progress(self, msg: Any, now_s: float) -> None:
        if self.kind is not Kind.COMPASS or self.phase not in ACTIVE or msg.compass_id != 0:
            return
        if self.phase is Phase.STARTING:
            self._answered(now_s, Phase.RUNNING)
        c = self.compass
        pct = int(msg.completion_pct)
        mask = bytes(msg.completion_mask)
        if pct != c.pct or mask != c.mask or int(msg.attempt) != c.attempt:
            self.progress_s = now_s
        c.pct, c.mask, c.attempt, c.status = pct, mask, int(msg.attempt), int(msg.cal_status)

    def _mag_report(self, msg: Any, now_s: float) -> None:
        if self.kind is not Kind.COMPASS or self.phase not in ACTIVE or msg.compass_id != 0:
            return
        if self.phase is Phase.STARTING:
            return  # a repeat of an earlier calibration's report
        status = int(msg.cal_status)
        self.compass.report = msg
        self.compass.status = status
        self.progress_s = now_s
        if status == dialect.MAG_CAL_SUCCESS:
            if int(msg.autosaved):
                self.compass.pct = 100
                self._end(Phase.SUCCESS, now_s)
            elif self.accept_s is None:
                self.phase = Phase.ACCEPT
            return
        why = MAG_CAL_FAILURES.get(status, f"MAG_CAL_REPORT status {status}")
        self.reason = f"{self.reason}; {why}" if self.reason else why
        self._end(Phase.FAILED, now_s)


def _refusal(result: int) -> str:
    """A COMMAND_ACK result in words (the STATUSTEXT that follows says why)."""
    words = {
        dialect.MAV_RESULT_TEMPORARILY_REJECTED: "refused for now: another calibration is running",
        dialect.MAV_RESULT_DENIED: "refused: the bridge does not accept these settings",
        dialect.MAV_RESULT_UNSUPPORTED: "not supported by the bridge",
        dialect.MAV_RESULT_FAILED: "the bridge reported a failure",
    }
    return words.get(result, f"the bridge answered MAV_RESULT {result}")
