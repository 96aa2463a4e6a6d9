"""Calibration from a recording: the live session over a capture gives the live result.

Each test records a simulated device into a capture (the bytes the firmware sends, as `imu-bridge
run --record` keeps them), runs the calibration offline (`imu-bridge calibrate KIND --capture`),
and compares with the same calibration run live: an in-process pipeline fed the capture's bytes
with the calibration started over its control plane, as a ground station starts it, and, for the
steps a person confirms, confirmed at the same samples.
"""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path

import numpy as np
import pytest

from bench.replay_speed import write_sim_capture
from bridge.calibration import store
from bridge.calibration.accel_fit import SIX_POSITIONS
from bridge.calibration.model import CalibrationSet
from bridge.calibration.offline import calibrate_offline
from bridge.calibration.sessions import start_session
from bridge.cli import main
from bridge.mavlink.endpoint import MavlinkEndpoint
from bridge.mavlink.requests import StartCalibration, StepCalibration
from bridge.offline_data import capture_samples
from bridge.pipeline import Pipeline
from bridge.protocol import binary as wire
from bridge.records import CalibrationKind, CalibrationState, Estimate, ImuSample
from bridge.replay import ReplaySource, VirtualClock
from bridge.settings import DEFAULT_PIPELINE_SETTINGS
from bridge.sim.device import SimulatedImu
from bridge.sim.person import SimulatedPerson
from bridge.sim.poses import ControllableMotion
from bridge.sim.scenarios import create_scenario
from bridge.sim.sensor import Mpu9250Model
from bridge.sources.capture import MAGIC, iter_capture

_RECORD = struct.Struct("<QI")
GCS = (255, 190, "udpin:127.0.0.1:14550")
"""Who asks: a ground station's system, component and connection."""


def values(c: CalibrationSet) -> np.ndarray:
    return np.array([x for v in dataclasses.astuple(c) for x in np.ravel(v)], dtype=float)


def assert_identical(a: CalibrationSet, b: CalibrationSet) -> None:
    np.testing.assert_array_equal(values(a), values(b))  # NaN equals NaN here


def live_calibration(
    capture: Path, kind: CalibrationKind, confirm_at: tuple[float, ...] = (), turns: int = 1
) -> CalibrationSet:
    """A live pipeline fed the capture's bytes, the calibration started before the first byte
    and confirmed after the samples of ``confirm_at`` (sample times); the calibration in force
    at the end."""
    clock = VirtualClock()
    settings = DEFAULT_PIPELINE_SETTINGS
    endpoint = MavlinkEndpoint(settings.endpoint, clock=clock)
    pending = set(confirm_at)

    def sink(sample: ImuSample, estimate: Estimate) -> None:
        if sample.time_s in pending:
            pending.discard(sample.time_s)
            pipeline.control.handle(StepCalibration(*GCS, None))

    pipeline = Pipeline(
        ReplaySource(capture, clock), settings, clock=clock, endpoint=endpoint, estimate_sink=sink
    )
    pipeline.control.handle(StartCalibration(*GCS, kind, autosave=True, turns=turns))
    for record in iter_capture(capture):
        clock.time_s = record.time_s
        pipeline.process(record.data, record.time_s)
    assert not pending
    assert not pipeline.control.calibrating, "the live calibration did not finish"
    return pipeline.settings.calibration


def record_person(path: Path, act: list[str], rest_s: float = 5.0, seed: int = 0) -> None:
    """A capture of the simulated device lying still, then handled by a person: each entry of
    ``act`` is a position name (placed there) or "turn X" / "turn Y" / "turn Z" (one full turn),
    each followed by ``rest_s`` of rest."""
    motion = ControllableMotion(create_scenario("still", seed))
    imu = SimulatedImu(motion, Mpu9250Model(seed=seed), 200.0)
    person = SimulatedPerson(motion, seed=seed)
    with path.open("wb") as fh:
        fh.write(MAGIC)
        info = wire.encode_info(imu.info, imu.next_seq())
        fh.write(_RECORD.pack(50_000, len(info)) + info)

        def run_until(t_s: float) -> None:
            while motion.now_s < t_s:
                t = imu.time_s
                raw, _ = imu.next_sample()
                assert raw.seq is not None
                packet = wire.encode_sample(raw, raw.seq)
                fh.write(_RECORD.pack(round((0.052 + t) * 1e6), len(packet)) + packet)

        run_until(rest_s)
        for step in act:
            if step.startswith("turn "):
                change = person.turn_about(step[-1], 1)
            else:
                change = person.place(next(p for p in SIX_POSITIONS if p.name == step))
            run_until(change.settled_s + rest_s)


def test_gyro_from_a_still_capture_is_the_live_result(tmp_path: Path) -> None:
    capture = tmp_path / "still.cap"
    write_sim_capture(capture, 200.0, 12.0, "still", seed=0)
    saved = tmp_path / "calibration.toml"
    assert main(["calibrate", "gyro", "--capture", str(capture), "--save", str(saved)]) == 0
    offline = store.load(saved)
    assert offline.gyro_bias_rads != (0.0, 0.0, 0.0)
    assert_identical(offline, live_calibration(capture, CalibrationKind.GYRO))
    # The same session fed the same samples directly: the reference.
    session = start_session(CalibrationKind.GYRO, store.IDENTITY_CALIBRATION)
    for sample in capture_samples(capture):
        session.feed(sample)
    assert session.progress.result is not None
    assert_identical(offline, session.progress.result)


def test_compass_from_a_tumble_capture_is_the_live_result(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    capture = tmp_path / "tumble.cap"
    write_sim_capture(capture, 200.0, 150.0, "tumble", seed=1)
    saved = tmp_path / "calibration.toml"
    assert main(["calibrate", "compass", "--capture", str(capture), "--save", str(saved)]) == 0
    out = capsys.readouterr().out
    assert "Calibration successful" in out and "mag_offset_ut" in out
    offline = store.load(saved)
    assert offline.mag_offset_ut != (0.0, 0.0, 0.0)
    assert_identical(offline, live_calibration(capture, CalibrationKind.COMPASS))


def test_six_positions_are_confirmed_from_the_data_as_live(tmp_path: Path) -> None:
    capture = tmp_path / "six.cap"
    record_person(capture, ["LEFT", "RIGHT", "NOSEDOWN", "NOSEUP", "BACK", "LEVEL"])
    outcome = calibrate_offline(capture_samples(capture), CalibrationKind.ACCEL)
    assert outcome.ok, outcome.summary
    assert len(outcome.confirmations) == 6
    assert outcome.result is not None
    live = live_calibration(capture, CalibrationKind.ACCEL, tuple(outcome.confirmations))
    assert_identical(outcome.result, live)


def test_gyro_scale_turns_are_confirmed_from_the_data_as_live(tmp_path: Path) -> None:
    capture = tmp_path / "turns.cap"
    record_person(capture, ["turn X", "turn Y", "turn Z"])
    outcome = calibrate_offline(capture_samples(capture), CalibrationKind.GYRO_SCALE)
    assert outcome.ok, outcome.summary
    assert outcome.result is not None
    assert all(abs(s - 1.0) < 0.05 for s in outcome.result.gyro_scale)
    live = live_calibration(capture, CalibrationKind.GYRO_SCALE, tuple(outcome.confirmations))
    assert_identical(outcome.result, live)


def test_a_recording_that_ends_too_early_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    capture = tmp_path / "short.cap"
    write_sim_capture(capture, 200.0, 1.0, "still", seed=0)
    saved = tmp_path / "calibration.toml"
    assert main(["calibrate", "gyro", "--capture", str(capture), "--save", str(saved)]) == 1
    assert "the recording ended before the gyro calibration finished" in capsys.readouterr().out
    assert not saved.exists()
    outcome = calibrate_offline(capture_samples(capture), CalibrationKind.LEVEL)
    assert outcome.progress.state is not CalibrationState.SUCCESS
