"""The six-position accelerometer calibration as a session, with ArduPilot's prompts.

Flow per position (level, left, right, nose down, nose up, back, ArduPilot's order):

- WAITING: "Place vehicle <position> and press any key.". ``confirm(None)`` (QGroundControl,
  MAVProxy) or ``confirm(position)`` naming this position (Mission Planner) goes on; naming
  another position is refused with the reason, the state stays WAITING.
- COLLECTING: the device must come to rest within ``settle_timeout_s`` and stay still for
  ``accel_still_s``; motion restarts the still window. A second confirmation now is refused
  (duplicate). If it never comes to rest, or its mean is more than ``position_tolerance_deg``
  from the position asked for, the position is asked for again, saying what was wrong (e.g.
  "The vehicle is on its RIGHT side, expected on its LEFT side.").

After the sixth position the fit runs (``bridge.calibration.accel_fit``): SUCCESS with the new
offsets, scales and misalignment, and the level trim from the level position as ArduPilot sets
AHRS_TRIM after its accelerometer calibration (only when within its 10 deg), or FAILED with the
reason. ``position`` is AccelPosition.SUCCESS / FAILED at the end, as in ACCELCAL_VEHICLE_POS.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from bridge.calibration.accel_fit import (
    POSITION_NAMES,
    SIX_POSITIONS,
    TRIM_MAX_RAD,
    AccelFit,
    fit_six_position,
    level_trim,
    position_problem,
    prompt,
)
from bridge.calibration.model import CalibrationSet, symmetric
from bridge.calibration.session_base import SUCCESS_TEXT, CalibrationSession, SessionSettings
from bridge.calibration.stillness import Block, StillnessMonitor
from bridge.records import (
    AccelPosition,
    CalibrationFailure,
    CalibrationKind,
    CalibrationProgress,
    CalibrationState,
    ImuSample,
)


class SixPositionSession(CalibrationSession):
    kind = CalibrationKind.ACCEL

    def __init__(self, current: CalibrationSet, settings: SessionSettings) -> None:
        super().__init__(current, settings)
        self._monitor = StillnessMonitor(settings.stillness)
        self._index = 0
        self._means: dict[AccelPosition, np.ndarray] = {}
        self._block_means: dict[AccelPosition, np.ndarray] = {}
        self._window: list[Block] = []
        self._confirmed_s: float | None = None
        self._last_reason = ""
        self.accel_fit: AccelFit | None = None
        """The six-position fit, once it ran (offsets, scales, misalignment, residuals)."""
        self._ask_position()

    @property
    def _position(self) -> AccelPosition:
        return SIX_POSITIONS[self._index]

    def _ask_position(self, why: str = "") -> None:
        self._confirmed_s = None
        self._window = []
        self._ask(
            prompt(self._position),
            why,
            state=CalibrationState.WAITING,
            position=self._position,
            completion_pct=100.0 * self._index / 6.0,
        )
        self._start_wait()

    def _on_confirm(self, position: AccelPosition | None) -> CalibrationProgress:
        expected = self._position
        if self._progress.state is CalibrationState.COLLECTING:
            return self._refuse(f"already measuring the vehicle {POSITION_NAMES[expected]}")
        if position is not None and position != expected:
            if position in self._means:
                why = f"the {position.name} position is done already"
            elif position in POSITION_NAMES:
                should = POSITION_NAMES[expected]
                why = f"{position.name} confirmed, but the vehicle should be {should}"
            else:
                why = f"position {int(position)} is not one of the six"
            return self._refuse(why)
        self._confirmed_s = self._clock.now_s
        self._monitor.restart_hold()
        self._window = []
        self._last_reason = ""
        self._start_wait()
        return self._set(state=CalibrationState.COLLECTING)

    def _fail(self, failure: CalibrationFailure, reason: str, **changes: Any) -> None:
        """Every failure ends at ACCELCAL_VEHICLE_POS FAILED, as ArduPilot's does."""
        super()._fail(failure, reason, **{"position": AccelPosition.FAILED, **changes})

    def _on_sample(self, sample: ImuSample) -> None:
        block = self._monitor.add(sample)
        if self._progress.state is not CalibrationState.COLLECTING:
            return
        if self._confirmed_s is None:  # confirmed before the first sample
            self._confirmed_s = sample.time_s
        if block is not None:
            if block.still:
                self._window.append(block)
            else:
                self._window = []
                self._last_reason = block.reason
        collected = sum(b.end_s - b.start_s + float(np.median(b.dt)) for b in self._window)
        duration = self.settings.accel_still_s
        self._set(completion_pct=100.0 * (self._index + min(1.0, collected / duration)) / 6.0)
        if collected >= duration - 1e-9:
            self._take_position()
        elif sample.time_s - self._confirmed_s > self.settings.settle_timeout_s + duration:
            reason = self._last_reason or "it did not settle"
            self._ask_position(f"the vehicle did not keep still ({reason})")

    def _take_position(self) -> None:
        accel = np.concatenate([b.accel for b in self._window])
        mean = accel.mean(axis=0)
        tolerance = math.radians(self.settings.position_tolerance_deg)
        problem = position_problem(self._position, mean, tolerance)
        if problem:
            self._ask_position(problem)
            return
        self._means[self._position] = mean
        self._block_means[self._position] = np.array([b.accel_mean for b in self._window])
        if self._index < 5:
            self._index += 1
            self._ask_position()
            return
        self._finish()

    def _finish(self) -> None:
        fit = fit_six_position(
            self._means, self._block_means, fit_misalignment=self.settings.fit_misalignment
        )
        self.accel_fit = fit
        problem = fit.problem()
        if problem:
            self._fail(CalibrationFailure.FIT, problem)
            return
        offset = np.array(fit.offset_mps2)
        level = symmetric(fit.scale, fit.offdiag) @ (self._means[AccelPosition.LEVEL] - offset)
        roll, pitch = level_trim(level)
        message = f"{SUCCESS_TEXT}: residual {fit.residual_mps2:.4f} m/s^2"
        if max(abs(roll), abs(pitch)) > TRIM_MAX_RAD:
            message += (
                f" (level trim not set: the level position was "
                f"{math.degrees(max(abs(roll), abs(pitch))):.0f} deg off level)"
            )
            roll = pitch = 0.0
        result = dataclasses.replace(
            self.current,
            accel_offset_mps2=fit.offset_mps2,
            accel_scale=fit.scale,
            accel_offdiag=fit.offdiag,
            level_trim_rad=(roll, pitch),
        )
        self._succeed(result, message, position=AccelPosition.SUCCESS)

    def _timeout_reason(self) -> str:
        return f"the vehicle was not placed {POSITION_NAMES[self._position]} in time"
