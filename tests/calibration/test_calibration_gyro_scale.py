"""Gyro scale from full turns: the judgement of a turn, and the tracker on a simulated device."""

from __future__ import annotations

import math

import numpy as np
import pytest
from calibration_sim import Operator, true_calibration

from bridge.calibration.gyro_scale import Turn, TurnTracker, evaluate_turn, prompt
from bridge.calibration.stillness import StillnessMonitor
from bridge.sim import PERFECT_DEVICE, SensorErrors

G = np.array([0.0, 0.0, -9.80665])


def turn(angle: tuple[float, float, float], end_accel: np.ndarray = G, end_mag=(20, 0, 40)) -> Turn:
    return Turn(
        angle_rads=np.array(angle),
        duration_s=8.0,
        start_accel=G,
        end_accel=np.asarray(end_accel, dtype=float),
        start_mag=np.array([20.0, 0, 40]),
        end_mag=np.asarray(end_mag, dtype=float),
        bias_rads=np.zeros(3),
        bias_measured=True,
    )


def test_prompt_wording() -> None:
    assert prompt(0, 1) == "Turn the vehicle 1 full turn about its X axis and put it back."
    assert prompt(2, 3) == "Turn the vehicle 3 full turns about its Z axis and put it back."


def test_scale_is_the_turns_over_the_integrated_angle() -> None:
    scale, problem = evaluate_turn(turn((0.0, 0.0, -2 * math.pi * 2 * 1.012)), 2, 2)
    assert problem == ""
    assert scale == pytest.approx(1 / 1.012)
    # A 5 deg tilt of the turn axis costs (almost) nothing: the norm is used.
    tilt = math.radians(5.0)
    total = 2 * math.pi * 1.01
    scale, _ = evaluate_turn(turn((total * math.sin(tilt), 0.0, total * math.cos(tilt))), 2, 1)
    assert scale == pytest.approx(1 / 1.01, rel=1e-12)


@pytest.mark.parametrize(
    ("angle", "kwargs", "axis", "text"),
    [
        ((2 * math.pi, 0.0, 0.0), {}, 1, "the vehicle turned about its X axis, expected Y"),
        ((0.0, 0.0, 3 * math.pi), {}, 2, "counted 1.50 turns about Z, expected 1"),
        ((0.0, 0.0, 0.0), {}, 0, "the vehicle did not turn about its X axis"),
        ((2 * math.pi, 0.0, 0.0), {"end_accel": [0, 3.0, -9.3]}, 0, "it ends 18 deg tilted"),
        ((0, 0, 2 * math.pi), {"end_mag": [12, 6, 40]}, 2, "reads 10 uT differently"),
    ],
)
def test_bad_turns_are_explained(angle: tuple, kwargs: dict, axis: int, text: str) -> None:
    scale, problem = evaluate_turn(turn(angle, **kwargs), axis, 1)
    assert scale is None
    assert text in problem


def test_tracker_measures_the_scale_of_a_simulated_gyro() -> None:
    """A device with only gyro scale errors and a bias, turned 2 turns about each axis."""
    errors = SensorErrors(
        gyro_bias_rads=(0.02, -0.01, 0.015), gyro_scale_error=(0.02, -0.015, 0.012)
    )
    op = Operator(errors, seed=3)
    truth = true_calibration(errors)
    monitor = StillnessMonitor()
    tracker = TurnTracker(np.zeros(3))
    op.recording = True
    for axis in range(3):
        op.record = []
        op.hold(1.5)
        op.turn(axis, 2)
        op.hold(1.5)
        turns = [t for s in op.record if (b := monitor.add(s)) and (t := tracker.add(b))]
        assert len(turns) == 1, axis
        assert turns[0].bias_measured
        body_bias = op.board_matrix @ np.array(errors.gyro_bias_rads)
        assert turns[0].bias_rads == pytest.approx(body_bias, abs=2e-4)
        scale, problem = evaluate_turn(turns[0], axis, 2)
        assert problem == ""
        assert scale == pytest.approx(truth.gyro_scale[axis], rel=2e-4)


def test_a_perfect_gyro_counts_exact_turns() -> None:
    op = Operator(PERFECT_DEVICE, seed=0)
    monitor, tracker = StillnessMonitor(), TurnTracker(np.zeros(3))
    op.recording = True
    op.hold(1.5)
    op.turn(0, 1)
    op.hold(1.5)
    found = [t for s in op.record if (b := monitor.add(s)) and (t := tracker.add(b))]
    assert len(found) == 1
    assert found[0].angle_rads[0] == pytest.approx(2 * math.pi, rel=2e-4)
    assert abs(found[0].angle_rads[1]) < 1e-3 and abs(found[0].angle_rads[2]) < 1e-3
