"""Calibrate the default simulated device once, the way the simulated operator would, so that the
first ``imu-bridge run --sim`` starts from a calibration made by the project's own routines.

The simulated device lies still at the start of a scenario; a ``SimulatedPerson`` keeps it still
for the gyro, turns it into the six accelerometer positions and confirms each once it has been
still for a moment, tumbles it for the compass, and makes the gyro-scale turns about X, Y and Z,
while ``bridge.calibration.sessions`` sessions are fed its samples exactly as the pipeline feeds
them: through ``bridge.units.UnitConverter``, uncalibrated, in the body frame. Everything runs in
simulated time, as fast as the machine goes (about a minute of device time, a few seconds of
wall clock); no MAVLink, no wall clock. Each session starts from the result of the one before.

Nothing here reads the simulator's hidden errors: the device (``Mpu9250Model``) is only sampled,
as a real one would be, and the result is whatever the routines made of its samples.

    calibration = calibrate_simulated_device()      # a CalibrationSet
    bridge.calibration.store.save(calibration, path)  # where a user's calibration would go
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from bridge.calibration.model import IDENTITY_CALIBRATION, CalibrationSet
from bridge.calibration.sessions import (
    DEFAULT_SESSION_SETTINGS,
    CalibrationSession,
    SessionSettings,
    start_session,
)
from bridge.records import AccelPosition, CalibrationKind, CalibrationProgress, CalibrationState
from bridge.sim.device import SimulatedImu
from bridge.sim.operator_prompts import parse_prompt
from bridge.sim.person import DEFAULT_PERSON, PersonSettings, SimulatedPerson
from bridge.sim.poses import ControllableMotion
from bridge.sim.scenarios import create_scenario
from bridge.sim.sensor import Mpu9250Model
from bridge.units import DEFAULT_UNITS_SETTINGS, UnitConverter, UnitsSettings

FIRST_START_KINDS = (
    CalibrationKind.GYRO,
    CalibrationKind.ACCEL,
    CalibrationKind.COMPASS,
    CalibrationKind.GYRO_SCALE,
)
"""What a first start calibrates. The gyro scale is in it because heading needs it: the default
device's 1.2 % z scale error costs up to 2.5 deg of heading after the quick turns of a hand
(the estimator learns the scale only slowly, and not about the vertical); with it, the ekf stays
within 1.6 deg of the truth over the handheld scenario."""


@dataclass(frozen=True)
class FirstStartSettings:
    """How the first-start calibration runs (simulated seconds)."""

    kinds: tuple[CalibrationKind, ...] = FIRST_START_KINDS
    scenario: str = "handheld"
    """Where the device lies at the start (every built-in scenario rests at time 0)."""
    seed: int = 0
    """Seeds the person, the scenario and (when no device is given) the device's noise."""
    rate_hz: float = 200.0
    units: UnitsSettings = DEFAULT_UNITS_SETTINGS
    """The bridge's units settings (board orientation): the calibration is in its body frame."""
    sessions: SessionSettings = DEFAULT_SESSION_SETTINGS
    person: PersonSettings = DEFAULT_PERSON
    confirm_after_s: float = 1.5
    """Still time before the person confirms a position or a turn."""
    settle_s: float = 1.0
    """Still time before a calibration is started (the device is put down first)."""
    max_session_s: float = 600.0
    """Give up on a session after this much simulated time (the sessions' own time limit, 300 s
    by default, normally ends one first)."""


DEFAULT_FIRST_START = FirstStartSettings()


class FirstStartError(RuntimeError):
    """A first-start calibration step failed; the message is the session's own reason."""


ProgressSink = Callable[[CalibrationProgress], None]


class _Run:
    """The device, the person and the clock of one first-start calibration."""

    def __init__(self, settings: FirstStartSettings, device: Mpu9250Model | None) -> None:
        s = settings
        motion = ControllableMotion(create_scenario(s.scenario, s.seed))
        model = device if device is not None else Mpu9250Model(seed=s.seed)
        self.imu = SimulatedImu(motion, model, s.rate_hz)
        self.units = UnitConverter(s.units)
        self.units.set_device_info(self.imu.info)
        self.person = SimulatedPerson(motion, s.person, seed=s.seed)
        self.motion = motion
        self.settings = s
        self._dt_s = 1.0 / s.rate_hz

    def step(self, session: CalibrationSession | None) -> CalibrationProgress | None:
        raw, truth = self.imu.next_sample()
        sample = self.units.convert(raw, truth.time_s, self._dt_s)
        return None if session is None else session.feed(sample)

    def wait_until(self, t_s: float) -> None:
        """Let the device run, without a session, until ``t_s``."""
        while self.motion.now_s < t_s:
            self.step(None)


def calibrate_simulated_device(
    settings: FirstStartSettings = DEFAULT_FIRST_START,
    device: Mpu9250Model | None = None,
    current: CalibrationSet = IDENTITY_CALIBRATION,
    on_progress: ProgressSink | None = None,
) -> CalibrationSet:
    """Calibrate a simulated device (``device``, or the default one the simulators build:
    ``Mpu9250Model(seed=settings.seed)``) with ``settings.kinds`` in order, starting from
    ``current``; returns the new calibration set. ``on_progress`` sees every report of every
    session. Raises ``FirstStartError`` with the session's reason when a step fails."""
    run = _Run(settings, device)
    for kind in settings.kinds:
        current = _calibrate(run, kind, current, on_progress)
    return current


def _calibrate(
    run: _Run, kind: CalibrationKind, current: CalibrationSet, on_progress: ProgressSink | None
) -> CalibrationSet:
    s = run.settings
    run.wait_until(run.person.hold_still().settled_s + s.settle_s)
    session = start_session(kind, current, settings=s.sessions)
    progress = session.progress
    deadline_s = run.motion.now_s + s.max_session_s
    confirm_at = math.inf
    asked = ""
    if on_progress is not None:
        on_progress(progress)
    if kind in (CalibrationKind.COMPASS, CalibrationKind.COMPASS_MINMAX):
        run.person.tumble()  # until the fit is done, whatever the prompts say meanwhile
        asked = progress.message
    while not progress.finished:
        if progress.state is CalibrationState.WAITING and progress.message != asked:
            asked = progress.message
            confirm_at = _act(run, kind, progress) + s.confirm_after_s
        if run.motion.now_s >= confirm_at:
            confirm_at = math.inf
            progress = session.confirm(None)
            if on_progress is not None:
                on_progress(progress)
        if run.motion.now_s > deadline_s:
            raise FirstStartError(
                f"first-start {kind.value} calibration did not finish within "
                f"{s.max_session_s:g} s of simulated time: {progress.message}"
            )
        report = run.step(session)
        if report is not None:
            progress = report
            if on_progress is not None:
                on_progress(progress)
    if progress.awaiting_accept:
        progress = session.accept()
        if on_progress is not None:
            on_progress(progress)
    run.person.hold_still()
    if progress.state is not CalibrationState.SUCCESS or progress.result is None:
        raise FirstStartError(f"first-start {kind.value} calibration: {progress.message}")
    assert isinstance(progress.result, CalibrationSet)
    return progress.result


def _act(run: _Run, kind: CalibrationKind, progress: CalibrationProgress) -> float:
    """Do what a waiting session asks; returns when the device rests again (inf: it won't)."""
    person = run.person
    if kind is CalibrationKind.ACCEL and progress.position is not None:
        if progress.position in (AccelPosition.SUCCESS, AccelPosition.FAILED):
            return math.inf
        return person.place(progress.position).settled_s
    prompt = parse_prompt(progress.message)
    if prompt is not None and prompt.kind == "turns":
        return person.turn_about(prompt.axis, prompt.turns).settled_s
    return person.hold_still().settled_s
