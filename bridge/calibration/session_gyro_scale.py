"""The gyro scale calibration as a session: a known number of full turns about X, Y and Z.

Per axis the prompt is "Turn the vehicle N full turns about its X axis and put it back." and
the person confirms like an accelerometer position. Either order works: confirm, then turn (the
turn is measured when the device rests again), or turn, put it down and confirm (the last turn
made while the prompt stood is measured). A turn that is wrong (other axis, wrong count, not put
back; see ``bridge.calibration.gyro_scale``) is refused and the axis asked for again with the
reason. After Z: SUCCESS with ``gyro_scale`` replaced.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from bridge.calibration.gyro_scale import AXIS_NAMES, Turn, TurnTracker, evaluate_turn, prompt
from bridge.calibration.model import CalibrationSet
from bridge.calibration.session_base import SUCCESS_TEXT, CalibrationSession, SessionSettings
from bridge.calibration.stillness import StillnessMonitor
from bridge.records import (
    AccelPosition,
    CalibrationFailure,
    CalibrationKind,
    CalibrationProgress,
    CalibrationState,
    ImuSample,
)


class GyroScaleSession(CalibrationSession):
    kind = CalibrationKind.GYRO_SCALE

    def __init__(self, current: CalibrationSet, settings: SessionSettings, turns: int) -> None:
        super().__init__(current, settings)
        self.turns = turns
        self._monitor = StillnessMonitor(settings.stillness)
        self._tracker = TurnTracker(np.array(current.gyro_bias_rads), settings.gyro_scale)
        self._axis = 0
        self._scales: list[float] = []
        self._pending: Turn | None = None
        self._ask_axis()
        if not 1 <= turns <= settings.max_turns:
            self._fail(
                CalibrationFailure.FIT,
                f"the number of turns must be 1..{settings.max_turns}, got {turns}",
            )

    def _ask_axis(self, why: str = "") -> None:
        self._pending = None
        self._ask(
            prompt(self._axis, self.turns),
            why,
            state=CalibrationState.WAITING,
            completion_pct=100.0 * self._axis / 3.0,
        )
        self._start_wait()

    def _on_confirm(self, position: AccelPosition | None) -> CalibrationProgress:
        if self._progress.state is CalibrationState.COLLECTING:
            return self._refuse(
                f"already measuring the turn about {AXIS_NAMES[self._axis]}: finish it and put "
                "the vehicle down"
            )
        if self._pending is not None:
            self._evaluate(self._pending)
            return self._progress
        self._start_wait()
        return self._set(state=CalibrationState.COLLECTING)

    def _on_sample(self, sample: ImuSample) -> None:
        block = self._monitor.add(sample)
        if block is None:
            return
        turn = self._tracker.add(block)
        if self._tracker.turning:
            done = float(np.linalg.norm(self._tracker.angle_rads)) / (2.0 * math.pi * self.turns)
            self._set(completion_pct=100.0 * (self._axis + min(0.99, done)) / 3.0)
        if turn is None:
            return
        if self._progress.state is CalibrationState.COLLECTING:
            self._evaluate(turn)
        else:
            self._pending = turn

    def _evaluate(self, turn: Turn) -> None:
        scale, problem = evaluate_turn(turn, self._axis, self.turns, self.settings.gyro_scale)
        if scale is None:
            self._ask_axis(problem)
            return
        self._scales.append(scale)
        self._axis += 1
        if self._axis < 3:
            self._ask_axis()
            return
        s = self._scales
        result = dataclasses.replace(self.current, gyro_scale=(s[0], s[1], s[2]))
        text = ", ".join(f"{v:.4f}" for v in s)
        self._succeed(result, f"{SUCCESS_TEXT}: gyro scale {text}")

    def _timeout_reason(self) -> str:
        return f"the vehicle was not turned about its {AXIS_NAMES[self._axis]} axis in time"
