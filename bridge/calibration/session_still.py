"""Calibrations of a device left still: gyro bias, level trim, simple accelerometer offsets.

Each waits up to ``SessionSettings.start_grace_s`` for the device to come to rest (the person
presses the button, then lets go of the device), then measures. It fails with
``CalibrationFailure.MOVED`` and the reason when the device is still moving at the end of that
grace (a calibration started while the device moves fails; motion within the grace starts the
measurement over), or as soon as a block of samples is not still after it, and succeeds after
its still time
(``SessionSettings.gyro_still_s`` / ``accel_still_s``).
"""

from __future__ import annotations

import abc
import dataclasses
import math

import numpy as np

from bridge.calibration.accel_fit import (
    OFFSET_MAX_MPS2,
    TRIM_MAX_RAD,
    AccelPosition,
    level_trim,
    position_problem,
    simple_offsets,
)
from bridge.calibration.gyro_bias import fit_gyro_bias
from bridge.calibration.model import CalibrationSet
from bridge.calibration.session_base import SUCCESS_TEXT, CalibrationSession, SessionSettings
from bridge.calibration.stillness import Block, StillnessMonitor
from bridge.records import CalibrationFailure, CalibrationKind, CalibrationState, ImuSample


class _StillSession(CalibrationSession, abc.ABC):
    prompt_text = ""

    def __init__(self, current: CalibrationSet, settings: SessionSettings) -> None:
        super().__init__(current, settings)
        self._monitor = StillnessMonitor(settings.stillness)
        self._blocks: list[Block] = []
        self._collected_s = 0.0
        self._started_s: float | None = None
        self._ask(self.prompt_text, state=CalibrationState.COLLECTING)

    def _duration_s(self) -> float:
        return self.settings.accel_still_s

    def _on_sample(self, sample: ImuSample) -> None:
        if self._started_s is None:
            self._started_s = sample.time_s
        block = self._monitor.add(sample)
        if block is None:
            return
        if not block.still and block.end_s - self._started_s < self.settings.start_grace_s:
            # The person is still putting the device down: start measuring again.
            self._blocks.clear()
            self._collected_s = 0.0
            return
        if not block.still:
            self._fail(
                CalibrationFailure.MOVED,
                f"the vehicle moved ({block.reason}); put it down, keep it still and start again",
            )
            return
        self._blocks.append(block)
        self._collected_s += block.end_s - block.start_s + float(np.median(block.dt))
        duration = self._duration_s()
        self._set(completion_pct=min(99.0, 100.0 * self._collected_s / duration))
        if self._collected_s >= duration - 1e-9:
            self._finish()

    def _timeout_reason(self) -> str:
        return f"the vehicle was not still for {self._duration_s():g} s"

    def _accel_mean(self) -> np.ndarray:
        return np.concatenate([b.accel for b in self._blocks]).mean(axis=0)

    @abc.abstractmethod
    def _finish(self) -> None:
        """Compute the result from the still blocks and succeed (or fail with the reason)."""


class GyroSession(_StillSession):
    """Gyro bias (and its temperature slope over a long enough warm-up): ``gyro_bias_rads``,
    ``reference_temperature_c`` and, when fitted, ``gyro_temp_coeff_rads_per_degc``."""

    kind = CalibrationKind.GYRO
    prompt_text = "Hold the vehicle still: measuring the gyro bias."

    def _duration_s(self) -> float:
        return self.settings.gyro_still_s

    def _finish(self) -> None:
        gyro = np.concatenate([b.gyro for b in self._blocks])
        temperature = np.concatenate([b.temperature for b in self._blocks])
        fit = fit_gyro_bias(gyro, temperature, self.settings.min_temperature_span_c)
        coeff = fit.temp_coeff_rads_per_degc
        result = dataclasses.replace(
            self.current,
            gyro_bias_rads=fit.bias_rads,
            reference_temperature_c=fit.reference_temperature_c,
            gyro_temp_coeff_rads_per_degc=(
                coeff if coeff is not None else self.current.gyro_temp_coeff_rads_per_degc
            ),
        )
        text = ", ".join(f"{math.degrees(b):.3f}" for b in fit.bias_rads)
        message = f"{SUCCESS_TEXT}: gyro bias {text} deg/s"
        if coeff is not None:
            slope = ", ".join(f"{math.degrees(k):.4f}" for k in coeff)
            message += (
                f", temperature slope {slope} deg/s/degC over {fit.temperature_span_c:.1f} degC"
            )
        self._succeed(result, message)


class LevelSession(_StillSession):
    """Level trim: the roll and pitch the calibrated accelerometer reads with the vehicle level
    become ``level_trim_rad``; everything else stays."""

    kind = CalibrationKind.LEVEL
    prompt_text = "Hold the vehicle still on a level surface: measuring the level trim."

    def _finish(self) -> None:
        c = self.current
        calibrated = c.accel_matrix() @ (self._accel_mean() - np.array(c.accel_offset_mps2))
        roll, pitch = level_trim(calibrated)
        worst = max(abs(roll), abs(pitch))
        if worst > TRIM_MAX_RAD:
            self._fail(
                CalibrationFailure.POSITION,
                f"the vehicle is tilted {math.degrees(worst):.0f} deg; the level trim is at most "
                f"{math.degrees(TRIM_MAX_RAD):.0f} deg: place the vehicle level",
            )
            return
        result = dataclasses.replace(c, level_trim_rad=(roll, pitch))
        self._succeed(
            result,
            f"{SUCCESS_TEXT}: level trim roll {math.degrees(roll):.2f} deg, pitch "
            f"{math.degrees(pitch):.2f} deg",
        )


class SimpleAccelSession(_StillSession):
    """ArduPilot's simple accelerometer calibration: offsets from one level position; scales 1,
    misalignment 0, level trim 0 (as ArduPilot resets them)."""

    kind = CalibrationKind.SIMPLE_ACCEL
    prompt_text = "Hold the vehicle still on a level surface: measuring the accelerometer offsets."

    def _finish(self) -> None:
        mean = self._accel_mean()
        tolerance = math.radians(self.settings.position_tolerance_deg)
        problem = position_problem(AccelPosition.LEVEL, mean, tolerance)
        if problem:
            self._fail(CalibrationFailure.POSITION, problem)
            return
        offsets = simple_offsets(mean)
        for axis, o in zip("xyz", offsets, strict=True):
            if abs(o) > OFFSET_MAX_MPS2:
                self._fail(
                    CalibrationFailure.FIT,
                    f"accelerometer offset {axis} {o:.2f} m/s^2 is beyond 1 g",
                )
                return
        result = dataclasses.replace(
            self.current,
            accel_offset_mps2=offsets,
            accel_scale=(1.0, 1.0, 1.0),
            accel_offdiag=(0.0, 0.0, 0.0),
            level_trim_rad=(0.0, 0.0),
        )
        text = ", ".join(f"{o:.3f}" for o in offsets)
        self._succeed(result, f"{SUCCESS_TEXT}: accelerometer offsets {text} m/s^2")
