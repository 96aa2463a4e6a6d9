"""Calibration sessions: the state machines the pipeline feeds while a calibration runs.

    session = start_session(CalibrationKind.ACCEL, calibrator.calibration)
    for sample in uncalibrated_samples:          # body frame FRD, SI, before calibration
        progress = session.feed(sample)          # a CalibrationProgress when something changed
        ...
    session.confirm()                            # "press any key" (or confirm(AccelPosition.LEFT))
    session.cancel()                             # CANCELLED; the old calibration stays
    session.accept()                             # a compass result awaiting acceptance
    session.progress                             # the latest report

On SUCCESS, ``progress.result`` is the complete new ``CalibrationSet``: ``current`` with only the
calibrated terms replaced (a level calibration keeps the accelerometer offsets, a gyro
calibration the compass, ...). Sessions use the samples' time only, never the wall clock.

Kinds (``bridge.records.CalibrationKind``) and their modules: GYRO, LEVEL, SIMPLE_ACCEL
(``session_still``), ACCEL (``session_accel``), COMPASS, COMPASS_MINMAX (``session_compass``),
GYRO_SCALE (``session_gyro_scale``); settings in ``session_base.SessionSettings``.
"""

from __future__ import annotations

from bridge.calibration.model import CalibrationSet
from bridge.calibration.session_accel import SixPositionSession
from bridge.calibration.session_base import (
    DEFAULT_SESSION_SETTINGS,
    CalibrationSession,
    SessionSettings,
)
from bridge.calibration.session_compass import CompassSession, MinMaxCompassSession
from bridge.calibration.session_gyro_scale import GyroScaleSession
from bridge.calibration.session_still import GyroSession, LevelSession, SimpleAccelSession
from bridge.records import CalibrationKind

__all__ = [
    "DEFAULT_SESSION_SETTINGS",
    "CalibrationSession",
    "SessionSettings",
    "start_session",
]


def start_session(
    kind: CalibrationKind,
    current: CalibrationSet,
    *,
    autosave: bool = True,
    turns: int = 1,
    settings: SessionSettings = DEFAULT_SESSION_SETTINGS,
) -> CalibrationSession:
    """A new session of ``kind`` that will replace terms of ``current``. ``autosave`` (compass):
    False makes a successful fit wait for ``accept()``. ``turns`` (gyro scale): full turns per
    axis, 1..``settings.max_turns``; out of range, the session is FAILED from the start, with the
    reason, so the caller reports it like any other failure."""
    if kind is CalibrationKind.GYRO:
        return GyroSession(current, settings)
    if kind is CalibrationKind.LEVEL:
        return LevelSession(current, settings)
    if kind is CalibrationKind.SIMPLE_ACCEL:
        return SimpleAccelSession(current, settings)
    if kind is CalibrationKind.ACCEL:
        return SixPositionSession(current, settings)
    if kind is CalibrationKind.COMPASS:
        return CompassSession(current, settings, autosave=autosave)
    if kind is CalibrationKind.COMPASS_MINMAX:
        return MinMaxCompassSession(current, settings)
    if kind is CalibrationKind.GYRO_SCALE:
        return GyroScaleSession(current, settings, turns)
    raise ValueError(f"unknown calibration kind {kind!r}")
