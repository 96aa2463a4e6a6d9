"""Calibration from a recording: the live sessions fed recorded samples, steps confirmed for you.

The session is the live one (``bridge.calibration.sessions.start_session``) and it is fed the
samples the live pipeline would feed it (``bridge.offline_data.capture_samples``: after the
units stage, body frame, before calibration), so a recording calibrates exactly as the device
did live. What a person does live, pressing "in position" for the six accelerometer positions
and the gyro-scale turns, is done here from the data, as the simulated person of the first-start
calibration does it: a step is confirmed once the session asks for it and the device has then
been still for ``still_s`` in a new orientation:

- six-position: the device has moved since the last confirmation (none yet: no need) and rests
  with its gravity direction more than ``new_orientation_deg`` away from the last position the
  session took (the first position: anywhere);
- gyro scale: the device has moved (the turn) since the axis was asked for, and rests again.

Stillness is judged with the sessions' own ``StillnessMonitor`` and settings. A compass result
that awaits acceptance is accepted. Gyro, level, simple accelerometer and compass sessions need
no confirmation: they are only fed.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from bridge.calibration.model import IDENTITY_CALIBRATION, CalibrationSet
from bridge.calibration.sessions import DEFAULT_SESSION_SETTINGS, SessionSettings, start_session
from bridge.calibration.stillness import StillnessMonitor
from bridge.records import CalibrationKind, CalibrationProgress, CalibrationState, ImuSample

CONFIRMED_KINDS = (CalibrationKind.ACCEL, CalibrationKind.GYRO_SCALE)
"""Sessions whose steps a person confirms; the others run on the samples alone."""


@dataclass(frozen=True)
class AutoConfirmSettings:
    """When the offline driver confirms a step."""

    still_s: float = 1.5
    """Rest before a confirmation, s (the simulated person waits 1.5 s)."""
    new_orientation_deg: float = 30.0
    """Six-position: how far (deg) gravity must have turned from the last position taken; the
    six positions are 90 deg apart."""


DEFAULT_AUTO_CONFIRM = AutoConfirmSettings()


@dataclass
class OfflineCalibration:
    """How an offline calibration ended. ``progress`` is the session's last report (its
    ``message`` is what a ground station shows), ``result`` the new set on success."""

    kind: CalibrationKind
    progress: CalibrationProgress
    samples_fed: int
    confirmations: list[float] = field(default_factory=list)
    """Sample times (s) at which a step was confirmed."""
    messages: list[str] = field(default_factory=list)
    """Every distinct message the session gave, in order."""

    @property
    def ok(self) -> bool:
        return self.progress.state is CalibrationState.SUCCESS and self.result is not None

    @property
    def result(self) -> CalibrationSet | None:
        r = self.progress.result
        return r if isinstance(r, CalibrationSet) else None

    @property
    def summary(self) -> str:
        if self.progress.finished:
            return self.progress.message
        return (
            f"the recording ended before the {self.kind.value} calibration finished "
            f"({self.samples_fed} samples fed); it last said: {self.progress.message}"
        )


class _Confirmer:
    """Decides from the samples when the person would confirm the step in force."""

    def __init__(self, settings: SessionSettings, auto: AutoConfirmSettings) -> None:
        self._monitor = StillnessMonitor(settings.stillness)
        self._auto = auto
        self._still_from_s: float | None = None
        self._still_accel: list[np.ndarray] = []
        self.moved = False
        """A block that was not still since the last confirmation (or the last ask)."""
        self.taken_direction: np.ndarray | None = None
        """Six-position: gravity direction of the last position the session took."""

    def add(self, sample: ImuSample) -> None:
        block = self._monitor.add(sample)
        if block is None:
            return
        if block.still:
            if self._still_from_s is None:
                self._still_from_s = block.start_s
                self._still_accel = []
            self._still_accel.append(block.accel_mean)
        else:
            self._still_from_s = None
            self.moved = True

    def rest_direction(self, now_s: float) -> np.ndarray | None:
        """The gravity direction while the device has rested ``still_s`` up to ``now_s``."""
        if self._still_from_s is None or now_s - self._still_from_s < self._auto.still_s:
            return None
        mean = np.mean(self._still_accel, axis=0)
        norm = float(np.linalg.norm(mean))
        return mean / norm if norm > 0 else None

    def new_orientation(self, direction: np.ndarray) -> bool:
        if self.taken_direction is None:
            return True
        cos = float(np.clip(direction @ self.taken_direction, -1.0, 1.0))
        return math.degrees(math.acos(cos)) > self._auto.new_orientation_deg


def calibrate_offline(
    samples: Iterable[ImuSample],
    kind: CalibrationKind,
    current: CalibrationSet = IDENTITY_CALIBRATION,
    *,
    turns: int = 1,
    start_s: float = -math.inf,
    settings: SessionSettings = DEFAULT_SESSION_SETTINGS,
    auto: AutoConfirmSettings = DEFAULT_AUTO_CONFIRM,
) -> OfflineCalibration:
    """Run a ``kind`` session replacing terms of ``current`` over ``samples`` (uncalibrated,
    body frame, as the pipeline feeds sessions), from the first sample at or after ``start_s``
    (sample time, s) until it ends or the samples do; steps are confirmed as described above."""
    session = start_session(kind, current, autosave=True, turns=turns, settings=settings)
    progress = session.progress
    outcome = OfflineCalibration(kind, progress, 0, messages=[progress.message])
    confirmer = _Confirmer(settings, auto)
    asked = progress.message
    taken = progress.completion_pct
    for sample in samples:
        if sample.time_s < start_s:
            continue
        confirmer.add(sample)
        report = session.feed(sample)
        outcome.samples_fed += 1
        if report is not None:
            progress = report
        if kind in CONFIRMED_KINDS and progress.state is CalibrationState.WAITING:
            if progress.message != asked:
                asked = progress.message
                if kind is CalibrationKind.GYRO_SCALE:
                    confirmer.moved = False  # the turn is still to come
            if kind is CalibrationKind.ACCEL and progress.completion_pct > taken:
                taken = progress.completion_pct  # a position was taken where the device rests
                confirmer.taken_direction = confirmer.rest_direction(sample.time_s)
                confirmer.moved = False
            if _should_confirm(kind, confirmer, sample.time_s, outcome):
                progress = session.confirm(None)
                outcome.confirmations.append(sample.time_s)
                confirmer.moved = False
        if progress.awaiting_accept:
            progress = session.accept()
        if not outcome.messages or progress.message != outcome.messages[-1]:
            outcome.messages.append(progress.message)
        if progress.finished:
            break
    outcome.progress = progress
    return outcome


def _should_confirm(
    kind: CalibrationKind, confirmer: _Confirmer, now_s: float, outcome: OfflineCalibration
) -> bool:
    direction = confirmer.rest_direction(now_s)
    if direction is None:
        return False
    if kind is CalibrationKind.GYRO_SCALE:
        return confirmer.moved
    if outcome.confirmations and not confirmer.moved:
        return False  # confirmed here already: the device must be put somewhere else first
    return confirmer.new_orientation(direction)


def describe(calibration: CalibrationSet) -> list[str]:
    """The terms of ``calibration``, one line each, in the set's own units."""
    lines = []
    for name in CalibrationSet.__dataclass_fields__:
        value = getattr(calibration, name)
        if isinstance(value, tuple):
            text = ", ".join(f"{v:.6g}" for v in value)
            lines.append(f"{name:32s} {text}")
        else:
            lines.append(f"{name:32s} {value:.6g}")
    return lines
