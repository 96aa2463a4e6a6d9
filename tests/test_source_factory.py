"""The source factory: each kind of source is built from settings, simulators start and stop with
it, and a bad combination is refused with a message that says what was wrong."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from bridge.protocol.decoder import FrameDecoder
from bridge.records import DeviceInfo, RawSample
from bridge.sim.arduino import SimulatedArduino
from bridge.source_factory import SourceSettings, default_baud, open_source
from bridge.sources.capture import CaptureSource, CaptureWriter, iter_capture
from bridge.sources.serial_port import SerialSource


def read_frames(source, want: int, timeout_s: float = 10.0) -> list:
    """Frames from ``source`` until ``want`` samples arrived (bounded in time, not paced)."""
    decoder = FrameDecoder("auto")
    frames: list = []
    deadline = time.monotonic() + timeout_s
    while sum(isinstance(f, RawSample) for f in frames) < want and time.monotonic() < deadline:
        data = source.read(0.05)
        if data:
            frames += decoder.feed(data, time.monotonic())
    return frames


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({}, "exactly one source"),
        ({"port": "/dev/ttyUSB0", "sim": "python"}, "port, sim"),
        ({"sim": "arduino"}, "simulator 'arduino' unknown"),
        ({"sim": "python", "sim_scenario": "loop"}, "scenario 'loop' unknown"),
        ({"sim": "python", "sim_format": "csv"}, "format 'csv' unknown"),
        ({"sim": "python", "sim_rate_hz": 0.0}, "rate must be in"),
        ({"sim": "firmware", "sim_rate_hz": 100.0}, "firmware boots at 200 Hz"),
        ({"port": "/dev/ttyUSB0", "baud": 0}, "baud must be a positive"),
        ({"capture": "x.cap", "capture_speed": -1.0}, "capture_speed must be >= 0"),
    ],
)
def test_bad_combinations_are_refused_with_the_reason(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        SourceSettings(**kwargs)


def test_serial_port_defaults_to_the_baud_of_its_wire_format() -> None:
    assert default_baud("text") == 115200
    assert default_baud("binary") == default_baud("auto") == 500000
    for fmt, baud in (("text", 115200), ("auto", 500000)):
        opened = open_source(SourceSettings(port="/dev/ttyUSB9", fmt=fmt))
        assert isinstance(opened.source, SerialSource)
        assert opened.source.settings.baud == baud
        assert opened.simulator is None
        assert f"@ {baud} baud" in opened.description
    opened = open_source(SourceSettings(port="/dev/ttyUSB9", fmt="text", baud=9600))
    assert isinstance(opened.source, SerialSource)
    assert opened.source.settings.baud == 9600


def test_simulator_runs_behind_a_serial_source_and_stops_with_it(tmp_path: Path) -> None:
    truths: list[float] = []
    settings = SourceSettings(sim="python", sim_scenario="still", sim_seed=4, record=None)
    with open_source(settings, truth_sink=lambda t, truth: truths.append(t)) as opened:
        sim = opened.simulator
        assert isinstance(sim, SimulatedArduino) and sim.running
        assert isinstance(opened.source, SerialSource)
        assert opened.source.settings.port == sim.port
        assert "simulated IMU (still, binary, 200 Hz)" in opened.description
        opened.source.open()
        try:
            frames = read_frames(opened.source, 20)
        finally:
            opened.source.close()
    assert not sim.running
    assert any(isinstance(f, DeviceInfo) for f in frames)
    assert sum(isinstance(f, RawSample) for f in frames) >= 20
    assert truths  # the truth sink saw the generated samples


def test_record_wraps_any_source_and_a_capture_replays_it(tmp_path: Path) -> None:
    capture = tmp_path / "run.cap"
    settings = SourceSettings(sim="python", sim_scenario="still", record=str(capture))
    with open_source(settings) as opened:
        assert isinstance(opened.source, CaptureWriter)
        assert f"recording to {capture}" in opened.description
        opened.source.open()
        try:
            recorded = read_frames(opened.source, 10)
        finally:
            opened.source.close()
    assert sum(isinstance(f, RawSample) for f in recorded) >= 10
    assert sum(len(r.data) for r in iter_capture(capture)) > 0

    with open_source(SourceSettings(capture=str(capture), capture_speed=0.0)) as replay:
        assert isinstance(replay.source, CaptureSource)
        replay.source.open()
        try:
            replayed = read_frames(replay.source, 10)
        finally:
            replay.source.close()
    samples = [f.seq for f in replayed if isinstance(f, RawSample)]
    assert samples[:10] == [f.seq for f in recorded if isinstance(f, RawSample)][:10]
