"""What every calibration session shares: progress reports, time limits, cancel and accept.

A session is a state machine fed uncalibrated body-frame samples (``ImuSample`` as
``bridge.units.UnitConverter`` makes them). It keeps time by the samples' ``time_s`` alone, so
a run is deterministic and a replayed capture calibrates exactly as the live device did. It
never sees MAVLink: the endpoint turns its ``CalibrationProgress`` reports into prompts, ACKs and
MAG_CAL_* messages.

Time limits: a session waiting for a person (to confirm a position, to turn the device, to
cover the sphere) ends FAILED with ``CalibrationFailure.TIMEOUT`` once ``wait_timeout_s`` of
sample time has passed without the step completing: 300 s by default, generous enough to fetch
a square block or read the instructions (ArduPilot itself waits for the key press without a
limit, but a bridge with nobody at the other end must not stay CALIBRATING forever). When no
samples arrive at all, no sample time passes: the pipeline's link monitor deals with a silent
device.
"""

from __future__ import annotations

import abc
import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from bridge.calibration.compass_fit import DEFAULT_COMPASS_FIT_SETTINGS, CompassFitSettings
from bridge.calibration.compass_minmax import DEFAULT_MINMAX_SETTINGS, MinMaxSettings
from bridge.calibration.gyro_bias import MIN_TEMPERATURE_SPAN_C
from bridge.calibration.gyro_scale import DEFAULT_GYRO_SCALE_SETTINGS, GyroScaleSettings
from bridge.calibration.model import CalibrationSet
from bridge.calibration.stillness import DEFAULT_STILLNESS_SETTINGS, StillnessSettings
from bridge.records import (
    AccelPosition,
    CalibrationFailure,
    CalibrationKind,
    CalibrationProgress,
    CalibrationState,
    ImuSample,
)


@dataclass(frozen=True)
class SessionSettings:
    stillness: StillnessSettings = DEFAULT_STILLNESS_SETTINGS
    gyro_still_s: float = 4.0
    """Still time a gyro calibration averages (ArduPilot: about 1 s if the gyro converges; 4 s
    brings the MPU-9250's noise in the mean to about 0.005 deg/s). Make it minutes, during
    warm-up, to fit the temperature slope."""
    accel_still_s: float = 2.0
    """Still time per accelerometer position, level and simple calibration."""
    start_grace_s: float = 5.0
    """Gyro, level and simple accelerometer: how long the device may take to come to rest after
    the start (the person presses the button, then puts the device down: a reaction time and a
    turn to level take a few seconds). Moving beyond it, or
    moving once measuring has begun, fails the calibration."""
    settle_timeout_s: float = 10.0
    """Six-position: after a confirmation, how long the device may take to come to rest for the
    whole still window before the position is asked for again."""
    position_tolerance_deg: float = 20.0
    fit_misalignment: bool = True
    """Fit the accelerometer's cross-axis terms (assumes square positions, see accel_fit)."""
    min_temperature_span_c: float = MIN_TEMPERATURE_SPAN_C
    wait_timeout_s: float = 300.0
    compass: CompassFitSettings = DEFAULT_COMPASS_FIT_SETTINGS
    minmax: MinMaxSettings = DEFAULT_MINMAX_SETTINGS
    gyro_scale: GyroScaleSettings = DEFAULT_GYRO_SCALE_SETTINGS
    max_turns: int = 10


DEFAULT_SESSION_SETTINGS = SessionSettings()

SUCCESS_TEXT = "Calibration successful"
FAILED_TEXT = "Calibration FAILED"
CANCELLED_TEXT = "Calibration cancelled: the previous calibration stays in force."


@dataclass
class _Clock:
    now_s: float | None = None
    deadline_s: float | None = None
    pending_s: float | None = None
    """A wait to start at the next sample's time (set before any sample was seen)."""


class CalibrationSession(abc.ABC):
    """The shared machinery; subclasses implement ``_on_sample`` and, if the person confirms
    steps, ``_on_confirm``."""

    kind: CalibrationKind

    def __init__(self, current: CalibrationSet, settings: SessionSettings) -> None:
        self.current = current
        self.settings = settings
        self._clock = _Clock()
        self._progress = CalibrationProgress(self.kind, CalibrationState.WAITING)
        self._prompt = ""
        """The instruction in force; refusals repeat it after saying why."""
        self._start_wait()

    # --- the public API --------------------------------------------------------------------

    @property
    def progress(self) -> CalibrationProgress:
        return self._progress

    def feed(self, sample: ImuSample) -> CalibrationProgress | None:
        """One uncalibrated sample; the new progress when something changed, else None."""
        if self._progress.finished:
            return None
        before = self._progress
        t = sample.time_s
        if not math.isfinite(t):
            return None
        clock = self._clock
        clock.now_s = t
        if clock.pending_s is not None:
            clock.deadline_s, clock.pending_s = t + clock.pending_s, None
        self._on_sample(sample)
        if not self._progress.finished and clock.deadline_s is not None and t > clock.deadline_s:
            self._fail(CalibrationFailure.TIMEOUT, self._timeout_reason())
        return self._progress if self._progress is not before else None

    def confirm(self, position: AccelPosition | None = None) -> CalibrationProgress:
        """The person says "in position / go on". Refused (state unchanged, the message says
        why) when this session has nothing to confirm now."""
        if self._progress.finished:
            return self._refuse("the calibration has ended")
        return self._on_confirm(position)

    def cancel(self) -> CalibrationProgress:
        """End now without a result (also discards a compass result awaiting acceptance)."""
        if self._progress.finished and not self._progress.awaiting_accept:
            return self._progress
        return self._set(
            state=CalibrationState.CANCELLED,
            message=CANCELLED_TEXT,
            result=None,
            awaiting_accept=False,
            position=None,
        )

    def accept(self) -> CalibrationProgress:
        """Apply a result that awaits acceptance (compass with autosave off)."""
        if not self._progress.awaiting_accept:
            return self._refuse("there is no calibration result waiting to be accepted")
        return self._set(awaiting_accept=False, message=f"{SUCCESS_TEXT}: accepted")

    # --- for subclasses ----------------------------------------------------------------------

    @abc.abstractmethod
    def _on_sample(self, sample: ImuSample) -> None:
        """One still-or-moving sample for this kind's measurement (each kind has its own)."""

    def _on_confirm(self, position: AccelPosition | None) -> CalibrationProgress:
        return self._refuse("there is nothing to confirm: this calibration needs no steps")

    def _timeout_reason(self) -> str:
        return f"nothing happened for {self.settings.wait_timeout_s:g} s"

    def _start_wait(self) -> None:
        """(Re)start the wait_timeout_s clock, from the next sample's time."""
        self._clock.deadline_s = None
        self._clock.pending_s = self.settings.wait_timeout_s

    def _set(self, **changes: Any) -> CalibrationProgress:
        """Replace the progress if anything changes (percentages in whole percent, so a report
        goes out at most once per percent)."""
        if "completion_pct" in changes:
            changes["completion_pct"] = float(round(changes["completion_pct"]))
        p = self._progress
        if any(getattr(p, k) != v for k, v in changes.items()):
            self._progress = dataclasses.replace(p, **changes)
        return self._progress

    def _ask(self, prompt: str, why: str = "", **changes: Any) -> CalibrationProgress:
        """Show ``prompt`` (after ``why``, when something went wrong) as the instruction."""
        self._prompt = prompt
        return self._set(message=_sentence(why) + " " + prompt if why else prompt, **changes)

    def _refuse(self, why: str) -> CalibrationProgress:
        """Say why a request is refused. A finished session's last report stays as it is: the
        answer is a copy of it with the reason."""
        if self._progress.finished:
            return dataclasses.replace(self._progress, message=_sentence(why))
        if not self._prompt:
            return self._set(message=_sentence(why))
        return self._ask(self._prompt, why)

    def _succeed(self, result: CalibrationSet, message: str, **changes: Any) -> None:
        self._set(
            state=CalibrationState.SUCCESS,
            message=message,
            result=result,
            completion_pct=100.0,
            failure=CalibrationFailure.NONE,
            **changes,
        )

    def _fail(self, failure: CalibrationFailure, reason: str, **changes: Any) -> None:
        self._set(
            state=CalibrationState.FAILED,
            message=f"{FAILED_TEXT}: {reason}",
            failure=failure,
            result=None,
            **changes,
        )


def _sentence(text: str) -> str:
    """``text`` with a capital first letter and a full stop."""
    text = text[0].upper() + text[1:] if text else text
    return text if text.endswith(".") else text + "."
