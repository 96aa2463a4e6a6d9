"""Gyro scale factors from a known number of full turns about each body axis.

Why it matters: a gyro scale error turns every rotation into a slightly wrong one. The ekf
estimates gyro scale errors as states, but only on axes it sees turning against a reference: on
a robot driving on the level, roll and pitch never turn and yaw is referenced only by the
magnetometer, which a disturbed indoor field makes weak. The z scale error of the default
simulated device (1.2 %) then costs about 1 deg per 90 deg turn in ``smr-square``, which no
other calibration removes.

Method: the device rests, is turned ``turns`` full turns about one body axis (X roll, Y pitch,
Z yaw, FRD) and put back where it started, and rests again. The gyro, less the bias measured in
the rest before the turn, is integrated over the turn: ``theta = sum((w_raw - bias) dt)``. For a
turn about a fixed body axis this vector is the rotation angle times the axis, each component
read through its axis' scale, so the scale correction is ``turns * 2 pi / |theta|`` (the norm
makes a few degrees of axis tilt cost only (tilt^2) times the difference of two scales). Checks:
the turn was about the asked axis (within 20 deg), the count is right (the implied scale within
``scale_range``: the MPU-9250's sensitivity tolerance is +/-3 %), and the device came back
(accelerometer within 5 deg of its start direction, magnetometer within 5 uT).

Accuracy: the scale is only as good as the return to the start: ending 2 deg off costs
2 / (360 turns) in scale, so several turns against a stop (a table edge, a wall) help. The bias
error (about 0.005 deg/s after a 1 s rest) costs 0.005 * duration / (360 * turns), negligible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bridge.calibration.accel_fit import angle_to
from bridge.calibration.stillness import Block

AXIS_NAMES = ("X", "Y", "Z")


@dataclass(frozen=True)
class GyroScaleSettings:
    min_rest_s: float = 1.0
    """Rest needed before a turn to measure the bias there (else the bias in force is used)."""
    settle_s: float = 1.0
    """Rest after the motion that ends a turn."""
    axis_tolerance_deg: float = 20.0
    scale_range: tuple[float, float] = (0.9, 1.1)
    return_tilt_max_deg: float = 5.0
    return_mag_max_ut: float = 5.0


DEFAULT_GYRO_SCALE_SETTINGS = GyroScaleSettings()


def prompt(axis: int, turns: int) -> str:
    unit = "full turn" if turns == 1 else "full turns"
    return f"Turn the vehicle {turns} {unit} about its {AXIS_NAMES[axis]} axis and put it back."


@dataclass(frozen=True)
class Turn:
    """One finished turn: rest, motion, rest."""

    angle_rads: np.ndarray
    """Integrated bias-corrected gyro per body axis over the turn."""
    duration_s: float
    start_accel: np.ndarray
    end_accel: np.ndarray
    start_mag: np.ndarray | None
    end_mag: np.ndarray | None
    bias_rads: np.ndarray
    bias_measured: bool
    """The bias came from the rest before the turn (else from the calibration in force)."""


class TurnTracker:
    """Follows blocks from a ``StillnessMonitor``: rest -> motion -> rest gives a ``Turn``."""

    LEAD_BLOCKS = 2
    """Still blocks just before the motion that count as the turn's start (0.5 s)."""
    MAX_REST_BLOCKS = 40
    """Rest kept for the bias (10 s): plenty, and the memory stays bounded."""

    def __init__(
        self,
        fallback_bias_rads: np.ndarray,
        settings: GyroScaleSettings = DEFAULT_GYRO_SCALE_SETTINGS,
    ) -> None:
        self.settings = settings
        self._fallback = np.asarray(fallback_bias_rads, dtype=float)
        self._rest: list[Block] = []
        self._turning = False
        self._angle = np.zeros(3)
        self._start_s = 0.0
        self._settled_s = 0.0
        self._bias = self._fallback
        self._bias_measured = False
        self._start: Block | None = None

    @property
    def turning(self) -> bool:
        return self._turning

    @property
    def angle_rads(self) -> np.ndarray:
        """Integrated so far in the current turn (zero while resting)."""
        return self._angle.copy()

    def _integrate(self, block: Block) -> None:
        dt = np.where(np.isfinite(block.dt) & (block.dt > 0), block.dt, 0.0)
        self._angle += dt @ (block.gyro - self._bias)

    def add(self, block: Block) -> Turn | None:
        if not self._turning:
            if block.still:
                self._rest = [*self._rest[-self.MAX_REST_BLOCKS + 1 :], block]
                return None
            # The motion starts. A turn that starts gently is already under way in the last
            # blocks judged still: they belong to the turn, not to the bias.
            lead = self._rest[-self.LEAD_BLOCKS :]
            rest = self._rest[: -self.LEAD_BLOCKS]
            rest_s = sum(b.end_s - b.start_s + float(np.median(b.dt)) for b in rest)
            if rest and rest_s >= self.settings.min_rest_s - 1e-9:
                self._bias = np.concatenate([b.gyro for b in rest]).mean(axis=0)
                self._bias_measured = True
            else:
                self._bias, self._bias_measured = self._fallback, False
            self._start = (rest or lead or [block])[-1]
            self._rest = []
            self._turning = True
            self._angle = np.zeros(3)
            self._start_s = (lead or [block])[0].start_s
            self._settled_s = 0.0
            for b in [*lead, block]:
                self._integrate(b)
            return None
        self._integrate(block)
        if not block.still:
            self._settled_s = 0.0
            return None
        self._settled_s += block.end_s - block.start_s + float(np.median(block.dt))
        if self._settled_s < self.settings.settle_s - 1e-9:
            return None
        assert self._start is not None
        turn = Turn(
            angle_rads=self._angle.copy(),
            duration_s=block.end_s - self._start_s,
            start_accel=self._start.accel_mean,
            end_accel=block.accel_mean,
            start_mag=self._start.mag_mean,
            end_mag=block.mag_mean,
            bias_rads=self._bias.copy(),
            bias_measured=self._bias_measured,
        )
        self._turning = False
        self._angle = np.zeros(3)
        self._rest = [block]
        return turn


def evaluate_turn(
    turn: Turn, axis: int, turns: int, settings: GyroScaleSettings = DEFAULT_GYRO_SCALE_SETTINGS
) -> tuple[float | None, str]:
    """The scale correction for ``axis`` from ``turn``, or None and what was wrong."""
    angle = turn.angle_rads
    total = float(np.linalg.norm(angle))
    name = AXIS_NAMES[axis]
    if total == 0.0:
        return None, f"the vehicle did not turn about its {name} axis"
    if abs(float(angle[axis])) < math.cos(math.radians(settings.axis_tolerance_deg)) * total:
        dominant = int(np.argmax(np.abs(angle)))
        if dominant != axis:
            return (
                None,
                f"the vehicle turned about its {AXIS_NAMES[dominant]} axis, expected {name}",
            )
        return (
            None,
            f"the turn was more than {settings.axis_tolerance_deg:g} deg off the {name} axis",
        )
    counted = total / (2.0 * math.pi)
    scale = turns / counted
    if not settings.scale_range[0] <= scale <= settings.scale_range[1]:
        return None, f"counted {counted:.2f} turns about {name}, expected {turns}"
    tilt = math.degrees(
        angle_to(turn.start_accel / np.linalg.norm(turn.start_accel), turn.end_accel)
    )
    if tilt > settings.return_tilt_max_deg:
        return None, (
            f"the vehicle did not come back to where it started: it ends {tilt:.0f} deg tilted "
            f"from its start (at most {settings.return_tilt_max_deg:g})"
        )
    if turn.start_mag is not None and turn.end_mag is not None:
        change = float(np.linalg.norm(turn.end_mag - turn.start_mag))
        if change > settings.return_mag_max_ut:
            return None, (
                f"the vehicle did not come back to its starting heading (the magnetometer reads "
                f"{change:.0f} uT differently, at most {settings.return_mag_max_ut:g})"
            )
    return scale, ""
