"""A simulated person handling a simulated device, for the calibration tests and benchmark.

``Operator`` owns an MPU-9250 model (``bridge.sim.sensor``) and the units stage, and moves the
device as a person would: holds it still, moves it smoothly to an orientation, turns it about a
body axis, tumbles it through all orientations. Every motion is sampled at ``rate_hz`` and each
uncalibrated body-frame sample is fed to ``session`` (a ``bridge.calibration.sessions`` session)
its progress reports are kept in ``reports``; while ``recording``, the samples are kept too,
with the true gyro bias behind each. The sessions see only the
samples; the device's errors stay here, for scoring.

``run_six_position`` and ``run_gyro_scale`` do what those sessions ask, in order.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from bridge import quaternion as qm
from bridge.calibration.accel_fit import SIX_POSITIONS
from bridge.calibration.sessions import CalibrationSession
from bridge.records import AccelPosition, CalibrationProgress, ImuSample
from bridge.rotations import DEFAULT_BOARD_ORIENTATION, rotation_matrix
from bridge.sim import (
    DEFAULT_DEVICE_ERRORS,
    DEFAULT_FIELD,
    DEFAULT_SIM_INFO,
    MagneticField,
    Mpu9250Model,
    SensorErrors,
    SimulatedImu,
)
from bridge.sim.motion import TruthState, truth_from_pose
from bridge.sim.person import POSITION_EULER_DEG
from bridge.sim.scenarios import TumbleScenario
from bridge.units import UnitConverter, UnitsSettings

POSES_DEG = POSITION_EULER_DEG
"""(roll, pitch) of each six-position orientation, as the simulated person holds it."""


# --- the simulated person --------------------------------------------------------------------


class _Script:
    """A scenario from a pose function of the time since the segment began (truth by finite
    differences, ``truth_from_pose``), or a scenario shifted to start now."""

    name = "operator"
    description = "the simulated person's motion"

    def __init__(
        self,
        start_s: float,
        pose: Callable[[float], np.ndarray] | None = None,
        scenario: TumbleScenario | None = None,
    ) -> None:
        self._start = start_s
        self._pose = pose
        self._scenario = scenario

    def truth(self, t_s: float) -> TruthState:
        local = t_s - self._start
        if self._scenario is not None:
            return dataclasses.replace(self._scenario.truth(max(0.0, local)), time_s=t_s)
        assert self._pose is not None
        pose = self._pose
        return dataclasses.replace(
            truth_from_pose(lambda t: (pose(t - self._start), np.zeros(3)), t_s), time_s=t_s
        )


def _smooth(u: float) -> float:
    u = min(1.0, max(0.0, u))
    return u * u * u * (10.0 + u * (6.0 * u - 15.0))  # smootherstep: rest-to-rest, jerk-free


@dataclass
class Operator:
    """A simulated device and the person holding it; every motion feeds ``session`` (if set)
    with the uncalibrated samples, and records them."""

    errors: SensorErrors = DEFAULT_DEVICE_ERRORS
    seed: int = 0
    rate_hz: float = 200.0
    field_: MagneticField = DEFAULT_FIELD
    board: str = DEFAULT_BOARD_ORIENTATION
    session: CalibrationSession | None = None
    time_s: float = 0.0
    quaternion: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    reports: list[CalibrationProgress] = field(default_factory=list)
    """Every progress report the sessions returned, in order."""
    record: list[ImuSample] = field(default_factory=list)
    true_bias: list[np.ndarray] = field(default_factory=list)
    """While ``recording``: every sample, and the true body-frame gyro bias at it."""
    recording: bool = False

    def __post_init__(self) -> None:
        self.model = Mpu9250Model(self.errors, DEFAULT_SIM_INFO, self.board, self.field_, self.seed)
        self.units = UnitConverter(UnitsSettings(board_orientation=self.board))
        self.units.set_device_info(self.model.info)
        self.board_matrix = rotation_matrix(self.board)

    def _run(self, scenario: _Script, seconds: float, stop: bool = False) -> Iterator[ImuSample]:
        imu = SimulatedImu(scenario, self.model, self.rate_hz, start_time_s=self.time_s)
        truth = None
        for _ in range(max(1, round(seconds * self.rate_hz))):
            raw, truth = imu.next_sample()
            sample = self.units.convert(raw, truth.time_s, 1.0 / self.rate_hz)
            if self.recording:
                self.record.append(sample)
                self.true_bias.append(self.board_matrix @ self.model.gyro_bias_rads)
            if self.session is not None and (report := self.session.feed(sample)) is not None:
                self.reports.append(report)
            yield sample
            if stop and self.session is not None and self.session.progress.finished:
                break
        assert truth is not None
        self.time_s = truth.time_s + 1.0 / self.rate_hz
        self.quaternion = np.array(truth.quaternion)

    def still_samples(self, seconds: float) -> Iterator[ImuSample]:
        """Hold still where it is, yielding the samples."""
        q = self.quaternion.copy()
        yield from self._run(_Script(self.time_s, lambda t: q), seconds)

    def tumble_samples(self, seconds: float, seed: int = 0) -> Iterator[ImuSample]:
        """Tumble (``TumbleScenario``, from its 3 s rest), yielding the samples."""
        yield from self._run(_Script(self.time_s, scenario=TumbleScenario(seed)), seconds)

    def hold(self, seconds: float) -> None:
        for _ in self.still_samples(seconds):
            pass

    def move_to(
        self, roll_deg: float, pitch_deg: float, yaw_deg: float, seconds: float = 1.5
    ) -> None:
        """A smooth move (slerp, rest to rest) to the ZYX Euler angles, then a moment still."""
        q0 = self.quaternion.copy()
        q1 = np.array(qm.from_euler(*np.radians([roll_deg, pitch_deg, yaw_deg])))
        if float(q0 @ q1) < 0:
            q1 = -q1
        step = np.array(qm.log(qm.multiply(qm.conjugate(q0), q1)))
        pose = lambda t: np.array(qm.multiply(q0, qm.exp(step * _smooth(t / seconds))))  # noqa: E731
        for _ in self._run(_Script(self.time_s, pose), seconds):
            pass
        self.quaternion = q1

    def turn(self, axis: int, turns: float, seconds_per_turn: float = 4.0) -> None:
        """Turn ``turns`` full turns about body axis 0/1/2 (X/Y/Z), rest to rest."""
        q0 = self.quaternion.copy()
        unit = np.eye(3)[axis]
        seconds = seconds_per_turn * abs(turns)
        angle = 2.0 * math.pi * turns
        pose = lambda t: np.array(qm.multiply(q0, qm.exp(unit * angle * _smooth(t / seconds))))  # noqa: E731
        for _ in self._run(_Script(self.time_s, pose), seconds):
            pass

    def tumble(self, seconds: float, seed: int = 0, stop: bool = True) -> None:
        """Turn through all orientations (``TumbleScenario``, from its 3 s rest); stops early when
        the session finishes, if ``stop``."""
        for _ in self._run(_Script(self.time_s, scenario=TumbleScenario(seed)), seconds, stop):
            pass

    def confirm(self, position: AccelPosition | None = None) -> None:
        assert self.session is not None
        self.session.confirm(position)


def run_six_position(op: Operator, yaw_deg: float = 30.0, still_s: float = 3.0) -> None:
    """Each position: move there, confirm, hold (ArduPilot's order)."""
    for position in SIX_POSITIONS:
        roll, pitch = POSES_DEG[position]
        op.move_to(roll, pitch, yaw_deg)
        op.confirm()
        op.hold(still_s)


def run_gyro_scale(op: Operator, turns: int = 1) -> None:
    """Per axis: rest, turn, rest, confirm (the person confirms after putting it back)."""
    for axis in range(3):
        op.hold(1.5)
        op.turn(axis, turns)
        op.hold(1.5)
        op.confirm()
