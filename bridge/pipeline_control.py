"""The control plane, the pipeline's way back: the endpoint's requests carried to the stages.

The MAVLink endpoint turns what a ground station asks into typed requests
(``bridge.mavlink.requests``); the pipeline hands each one here. This object applies them:

- ``SetParameter``: the settings store checks and saves the new value (config file or
  calibration file), then the running stages are rebuilt from the new settings and the endpoint
  echoes PARAM_VALUE; a refused or unsaved write echoes the old value and says why.
- ``StartCalibration`` ... ``AcceptCalibration``: one calibration session at a time
  (``bridge.calibration.sessions``), fed the samples as the units stage made them, before the
  calibration in force; its progress goes back to the endpoint, which renders the protocol.
  A finished calibration becomes a new version in the calibration file and is applied at once.
- ``ApplyCalibration``, ``RollbackCalibration``: a calibration set put in force, or the one
  before it; ``ResetEstimator``: the report's ``reset``.

After any change to the calibration in force the estimator restarts: what it learnt (gyro
bias, attitude from the old accelerometer and compass corrections) no longer holds.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import TYPE_CHECKING

from bridge.calibration.model import CalibrationSet
from bridge.calibration.sessions import CalibrationSession, start_session
from bridge.fusion.interface import create_estimator
from bridge.mavlink.requests import (
    AcceptCalibration,
    ApplyCalibration,
    CancelCalibration,
    EndpointRequest,
    ResetEstimator,
    RollbackCalibration,
    SetParameter,
    StartCalibration,
    StepCalibration,
)
from bridge.records import (
    CalibrationKind,
    CalibrationProgress,
    CalibrationState,
    ImuSample,
)
from bridge.settings import PipelineSettings
from bridge.settings_store import SettingsStore, SettingsWriteError
from bridge.units import UnitConverter

if TYPE_CHECKING:
    from bridge.pipeline import Pipeline

log = logging.getLogger(__name__)

MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_INFO = 6


class ControlPlane:
    """Owns the settings store and the running calibration session of one pipeline."""

    def __init__(self, pipeline: Pipeline, store: SettingsStore) -> None:
        self._pipeline = pipeline
        self.store = store
        self.session: CalibrationSession | None = None

    @property
    def calibrating(self) -> bool:
        return self.session is not None

    def publish_parameters(self) -> None:
        """Hand the endpoint the parameter table of the running settings."""
        p = self._pipeline
        p.endpoint.set_parameters(self.store.parameter_table(p.settings))

    # -- requests ---------------------------------------------------------------------------

    def handle(self, request: EndpointRequest) -> None:
        if isinstance(request, ResetEstimator):
            self._pipeline.reset_estimator()
        elif isinstance(request, SetParameter):
            self._set_parameter(request.name, request.value)
        elif isinstance(request, StartCalibration):
            self._start(request)
        elif isinstance(request, StepCalibration):
            if self.session is not None:
                self._report(self.session.confirm(request.position))
        elif isinstance(request, CancelCalibration):
            if self.session is not None:
                self._report(self.session.cancel())
        elif isinstance(request, AcceptCalibration):
            if self.session is not None:
                self._report(self.session.accept())
        elif isinstance(request, ApplyCalibration):
            self._put_in_force(request.calibration, "applied")
        elif isinstance(request, RollbackCalibration):
            self._roll_back()
        else:  # pragma: no cover - a request type added without a handler here
            log.warning("no handler for %s", type(request).__name__)

    def feed(self, sample: ImuSample) -> None:
        """One sample before calibration, while a session runs."""
        if self.session is not None:
            progress = self.session.feed(sample)
            if progress is not None:
                self._report(progress)

    # -- parameters -------------------------------------------------------------------------

    def _set_parameter(self, name: str, value: float) -> None:
        p = self._pipeline
        try:
            settings = self.store.set_parameter(p.settings, name, value)
        except (ValueError, SettingsWriteError) as exc:
            log.warning("parameter %s = %g refused: %s", name, value, exc)
            p.endpoint.parameter_applied(name, False, str(exc))
            return
        self.reconfigure(settings)
        log.info("parameter %s = %g", name, value)
        p.endpoint.parameter_applied(name, True)

    def reconfigure(self, settings: PipelineSettings) -> None:
        """Rebuild what ``settings`` changed: units (board orientation), calibration, estimator,
        timebase and stream rates; then republish the parameter table."""
        p = self._pipeline
        old, p.settings = p.settings, settings
        if settings.units != old.units:
            p.units = UnitConverter(settings.units)
            if p.info is not None:
                p.units.set_device_info(p.info)
        if settings.timebase != old.timebase:
            p.timebase.settings = settings.timebase
        if settings.endpoint != old.endpoint:
            p.endpoint.update_settings(settings.endpoint)
        if settings.calibration != old.calibration:
            p.calibrator.set_calibration(settings.calibration)
            p.reset_estimator("calibration changed")
        elif (
            settings.estimator != old.estimator
            or settings.estimator_settings != old.estimator_settings
        ):
            self._rebuild_estimator(keep_state=settings.estimator == old.estimator)
        self.publish_parameters()

    def _rebuild_estimator(self, keep_state: bool) -> None:
        p = self._pipeline
        estimator = create_estimator(
            p.settings.estimator,
            rate_hz=p.estimator_rate_hz,
            settings=p.settings.estimator_settings,
        )
        if keep_state:
            # New tuning, same filter: carry the attitude, bias and position over.
            estimator.set_state(p.estimator.get_state())
        p.estimator = estimator
        how = "state kept" if keep_state else "fresh start"
        log.info("estimator %s rebuilt (%s)", p.settings.estimator, how)

    # -- calibration ------------------------------------------------------------------------

    def _start(self, request: StartCalibration) -> None:
        p = self._pipeline
        if self.session is not None:
            # The endpoint refuses a second calibration itself; this only guards the pipeline.
            log.warning("%s calibration refused: one is running", request.kind.value)
            return
        self.session = start_session(
            request.kind, p.settings.calibration, autosave=request.autosave, turns=request.turns
        )
        log.info("%s calibration started", request.kind.value)
        self._report(self.session.progress)

    def _report(self, progress: CalibrationProgress) -> None:
        p = self._pipeline
        if progress.state is CalibrationState.SUCCESS and not progress.awaiting_accept:
            result = progress.result
            assert isinstance(result, CalibrationSet)
            saved = self._put_in_force(result, progress.kind.value, announce=False)
            if saved is None:
                progress = dataclasses.replace(
                    progress, message=progress.message + " (refused: a value out of range)"
                )
            elif not saved:
                progress = dataclasses.replace(
                    progress, message=progress.message + " (in force for this run only)"
                )
        p.endpoint.calibration_update(progress)
        if progress.message:
            log.info("%s calibration: %s", progress.kind.value, progress.message)
        if progress.finished and not progress.awaiting_accept:  # a result to accept stays
            self.session = None
            if progress.state is CalibrationState.FAILED:
                reason = progress.failure.value
                log.warning("%s calibration failed (%s)", progress.kind.value, reason)

    def _put_in_force(
        self, calibration: CalibrationSet, kind: CalibrationKind | str, announce: bool = True
    ) -> bool | None:
        """Apply ``calibration`` as a new version; False when it could not be saved (it is
        then in force for this run only, and the person is told); None when it was refused
        (a term out of its range, NaN: nothing changed, and the person is told)."""
        p = self._pipeline
        saved = True
        try:
            calibration = self.store.apply_calibration(calibration, kind).calibration
        except ValueError as exc:
            p.warn(str(exc))
            return None
        except SettingsWriteError as exc:
            saved = False
            p.warn(f"calibration not saved: {exc}")
        self.reconfigure(dataclasses.replace(p.settings, calibration=calibration))
        if announce:
            p.endpoint.statustext(MAV_SEVERITY_INFO, "Calibration applied")
        return saved

    def _roll_back(self) -> None:
        p = self._pipeline
        try:
            history = self.store.roll_back()
        except (ValueError, SettingsWriteError) as exc:
            p.warn(f"rollback refused: {exc}")
            return
        self.reconfigure(dataclasses.replace(p.settings, calibration=history.calibration))
        p.endpoint.statustext(
            MAV_SEVERITY_INFO, f"Calibration rolled back to version {history.current_version}"
        )
