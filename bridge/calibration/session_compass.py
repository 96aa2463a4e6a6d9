"""Compass calibrations as sessions: ArduPilot's ellipsoid fit, and the 2015 report's min/max.

Both wait (WAITING) until the device starts turning, collect while the person turns it through
all orientations (COLLECTING, with ``completion_pct`` and the 80-section ``completion_mask``),
and end with the fit. The ellipsoid session with ``autosave`` False ends SUCCESS with
``awaiting_accept`` True: the pipeline applies ``result`` only after ``accept()`` (MAV_CMD_
DO_ACCEPT_MAG_CAL); ``cancel()`` discards it. Both fail with TIMEOUT when the turning does not
complete within ``wait_timeout_s``.
"""

from __future__ import annotations

import abc
import dataclasses

from bridge.calibration import geodesic
from bridge.calibration.compass_fit import CompassCollector, CompassResult
from bridge.calibration.compass_minmax import MinMaxCollector
from bridge.calibration.model import CalibrationSet
from bridge.calibration.session_base import SUCCESS_TEXT, CalibrationSession, SessionSettings
from bridge.records import CalibrationKind, CalibrationState, ImuSample

PROMPT = "Turn the vehicle slowly through all orientations, upside down included."


class _CompassSession(CalibrationSession):
    def __init__(self, current: CalibrationSet, settings: SessionSettings) -> None:
        super().__init__(current, settings)
        self._ask(PROMPT, state=CalibrationState.WAITING)

    def _finish(self, result: CompassResult, autosave: bool) -> None:
        fit = result.report()
        if result.reason:
            self._fail(result.failure, result.reason, fit=fit, completion_mask=self._mask())
            return
        new = dataclasses.replace(
            self.current,
            mag_offset_ut=result.center_ut,
            mag_diag=result.diag,
            mag_offdiag=result.offdiag,
        )
        message = f"{SUCCESS_TEXT}: fitness {result.fitness_mgauss:.1f} mGauss, field "
        message += f"{result.radius_ut:.1f} uT"
        if not autosave:
            message += "; accept to apply it"
        self._succeed(new, message, fit=fit, awaiting_accept=not autosave)

    @abc.abstractmethod
    def _mask(self) -> bytes:
        """The 80-section coverage mask of this method's samples (MAG_CAL_PROGRESS)."""


class CompassSession(_CompassSession):
    """ArduPilot's CompassCalibrator (``bridge.calibration.compass_fit``)."""

    kind = CalibrationKind.COMPASS

    def __init__(
        self, current: CalibrationSet, settings: SessionSettings, autosave: bool = True
    ) -> None:
        self.autosave = autosave
        self.collector = CompassCollector(settings.compass)
        super().__init__(current, settings)

    def _mask(self) -> bytes:
        return self.collector.mask

    def _on_sample(self, sample: ImuSample) -> None:
        if sample.mag_ut is None or not self.collector.add(sample.mag_ut):
            return
        c = self.collector
        if c.result is not None:
            self._finish(c.result, self.autosave)
            return
        state = CalibrationState.COLLECTING if len(c.samples) > 1 or c.step > 1 else None
        self._set(
            completion_pct=min(99.0, c.completion_pct),
            completion_mask=c.mask,
            **({"state": state} if state else {}),
        )

    def _timeout_reason(self) -> str:
        covered = geodesic.count(self.collector.mask)
        return (
            f"the turning did not cover the sphere in {self.settings.wait_timeout_s:g} s "
            f"({covered} of 80 sections, {self.collector.completion_pct:.0f} %): turn the "
            "vehicle through all orientations"
        )


class MinMaxCompassSession(_CompassSession):
    """The 2015 report's min/max method (``bridge.calibration.compass_minmax``); it has nothing
    to accept: its result is final."""

    kind = CalibrationKind.COMPASS_MINMAX
    CHECK_EVERY = 100
    """Readings between exact coverage checks (each looks at every reading so far)."""
    TURNING_RANGE_UT = 5.0
    """An axis' range beyond this (many times the AK8963's noise) means the turning began."""

    def __init__(self, current: CalibrationSet, settings: SessionSettings) -> None:
        self.collector = MinMaxCollector(settings.minmax)
        self._since_check = 0
        super().__init__(current, settings)

    def _mask(self) -> bytes:
        return self.collector.mask

    def _on_sample(self, sample: ImuSample) -> None:
        if sample.mag_ut is None:
            return
        c = self.collector
        c.add(sample.mag_ut)
        self._since_check += 1
        if self._since_check >= self.CHECK_EVERY:
            self._since_check = 0
            if not c.missing_directions():
                self._finish(c.result(), autosave=True)
                return
        turning = float((c.high - c.low).max()) > self.TURNING_RANGE_UT
        state = CalibrationState.COLLECTING if turning else CalibrationState.WAITING
        self._set(state=state, completion_pct=c.completion_pct, completion_mask=c.mask)

    def _timeout_reason(self) -> str:
        missing = ", ".join(self.collector.missing_directions())
        return (
            f"the field never pointed along {missing} within {self.settings.wait_timeout_s:g} s: "
            "turn the vehicle about all three axes"
        )
