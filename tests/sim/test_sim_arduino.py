"""The simulated Arduino on a real pty, read through SerialSource like a real board: frames at
the configured rate, host commands, text format, unplug/replug, back-pressure, and captures."""

from __future__ import annotations

import itertools
import os
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from bridge.protocol import binary
from bridge.protocol.decoder import FrameDecoder
from bridge.protocol.text import parse_line
from bridge.records import DeviceInfo, DeviceText, HostCommand, HostCommandType, RawSample
from bridge.sim.arduino import SimArduinoSettings, SimulatedArduino
from bridge.sim.motion import TruthState
from bridge.sources.base import SourceError, SourceEventKind
from bridge.sources.capture import CaptureSource, CaptureWriter
from bridge.sources.serial_port import SerialSettings, SerialSource


class Truths:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.items: list[tuple[float, TruthState]] = []

    def __call__(self, t_wall: float, truth: TruthState) -> None:
        with self.lock:
            self.items.append((t_wall, truth))


@pytest.fixture
def make_sim(tmp_path: Path) -> Iterator[Callable[..., SimulatedArduino]]:
    sims: list[SimulatedArduino] = []

    def make(truth_sink=None, clock=time.monotonic, **kw) -> SimulatedArduino:
        kw.setdefault("link_path", str(tmp_path / f"ttySIM{len(sims)}"))
        sim = SimulatedArduino(SimArduinoSettings(**kw), truth_sink=truth_sink, clock=clock)
        sim.start()
        sims.append(sim)
        return sim

    yield make
    for sim in sims:
        sim.stop()


@pytest.fixture
def open_source() -> Iterator[Callable[..., SerialSource]]:
    sources: list[SerialSource] = []

    def open_(port: str, **kw) -> SerialSource:
        source = SerialSource(SerialSettings(port=port, **kw))
        source.open()
        sources.append(source)
        return source

    yield open_
    for source in sources:
        source.close()


def collect(source: SerialSource, decoder: FrameDecoder, duration_s: float) -> list:
    frames = []
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        frames.extend(decoder.feed(source.read(0.02), time.monotonic()))
    return frames


def wait_for(source: SerialSource, decoder: FrameDecoder, pred, timeout_s: float = 2.0) -> list:
    """Frames read until one satisfies ``pred`` (with the rest of that read after it)."""
    frames = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        frames.extend(decoder.feed(source.read(0.02), time.monotonic()))
        if any(pred(f) for f in frames):
            return frames
    raise AssertionError(f"no matching frame within {timeout_s} s; got {len(frames)} frames")


def samples_of(frames: list) -> list[RawSample]:
    return [f for f in frames if isinstance(f, RawSample)]


def infos_of(frames: list) -> list[DeviceInfo]:
    return [f for f in frames if isinstance(f, DeviceInfo)]


def send(source: SerialSource, command: HostCommand) -> None:
    source.write(binary.encode_command(command))


def is_info(frame: object) -> bool:
    return isinstance(frame, DeviceInfo)


def test_opening_boots_the_board_and_samples_arrive_at_rate(make_sim, open_source) -> None:
    truths = Truths()
    sim = make_sim(truth_sink=truths, rate_hz=200.0)
    assert os.path.islink(sim.port)
    source = open_source(sim.port)
    decoder = FrameDecoder("binary")
    first = wait_for(source, decoder, is_info)
    info = first[0]  # INFO is the first thing the rebooted board says
    assert isinstance(info, DeviceInfo)
    assert info.rate_hz == 200 and info.who_am_i == 0x71
    start = time.monotonic()
    frames = collect(source, decoder, 1.0)
    elapsed = time.monotonic() - start
    samples = samples_of(first + frames)
    assert 0.85 * 200 * elapsed <= len(samples) <= 1.1 * 200 * elapsed + 5
    seqs = [s.seq for s in samples]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # no gaps: nothing lost
    assert seqs[0] == 1  # INFO took seq 0
    dts = {b.time_us - a.time_us for a, b in itertools.pairwise(samples)}
    assert dts == {5000}
    stats = sim.stats()
    assert stats.host_attached and stats.boots >= 1 and stats.stalls == 0
    # Ground truth is stamped on the simulator clock at each sample's due time.
    with truths.lock:
        stamps = [t for t, _ in truths.items]
    assert len(stamps) >= len(samples)
    steps = [b - a for a, b in zip(stamps[-100:], stamps[-99:], strict=False)]
    assert all(abs(step - 0.005) < 1e-9 for step in steps)
    assert abs(stamps[-1] - time.monotonic()) < 0.1


def test_request_info_is_answered(make_sim, open_source) -> None:
    sim = make_sim()
    source = open_source(sim.port)
    decoder = FrameDecoder("binary")
    wait_for(source, decoder, is_info)
    collect(source, decoder, 0.1)
    send(source, HostCommand(HostCommandType.REQUEST_INFO))
    t0 = time.monotonic()
    wait_for(source, decoder, is_info, timeout_s=1.0)
    assert time.monotonic() - t0 < 0.2
    assert sim.stats().commands_received == 1
    assert samples_of(collect(source, decoder, 0.1))  # and the samples go on
    assert decoder.stats.samples_lost == 0 and decoder.stats.device_restarts == 0


def test_set_rate_changes_the_frame_rate(make_sim, open_source) -> None:
    sim = make_sim(rate_hz=200.0)
    source = open_source(sim.port)
    decoder = FrameDecoder("binary")
    wait_for(source, decoder, is_info)
    send(source, HostCommand(HostCommandType.SET_RATE, rate_hz=50))
    info = infos_of(wait_for(source, decoder, is_info))[-1]
    assert info.rate_hz == 50
    start = time.monotonic()
    samples = samples_of(collect(source, decoder, 1.0))
    elapsed = time.monotonic() - start
    assert 0.8 * 50 * elapsed <= len(samples) <= 1.2 * 50 * elapsed + 3
    dts = [b.time_us - a.time_us for a, b in itertools.pairwise(samples)]
    assert set(dts) == {20000}
    # The firmware can only divide 1 kHz: 400 Hz requested gives SMPLRT_DIV 2, 333 Hz.
    send(source, HostCommand(HostCommandType.SET_RATE, rate_hz=400))
    assert infos_of(wait_for(source, decoder, is_info))[-1].rate_hz == 333


def is_text(frame: object) -> bool:
    return isinstance(frame, DeviceText)


@pytest.mark.parametrize(
    ("packet", "reason"),
    [
        (binary.encode_command(HostCommand(HostCommandType.SET_RATE, rate_hz=5)), "out of range"),
        (
            binary.encode_command(
                HostCommand(HostCommandType.SET_RANGES, gyro_fs_code=4, accel_fs_code=0, dlpf_cfg=3)
            ),
            "out of range",
        ),
        (b"\x05\x81\x01\x00\xc8\x00\x12\x00", "bad command"),  # COBS ok, CRC wrong
    ],
)
def test_bad_commands_are_answered_with_a_warning(
    make_sim, open_source, packet: bytes, reason: str
) -> None:
    sim = make_sim()
    source = open_source(sim.port)
    decoder = FrameDecoder("binary")
    wait_for(source, decoder, is_info)
    source.write(packet)
    frames = wait_for(source, decoder, is_text)
    text = next(f for f in frames if is_text(f))
    assert text.severity == 4 and reason in text.text
    assert not infos_of(frames)  # nothing changed, so no INFO
    assert sim.stats().commands_rejected == 1
    assert decoder.stats.samples_lost == 0  # TEXT shares the sequence counter


def test_set_ranges_is_reported_in_info(make_sim, open_source) -> None:
    sim = make_sim()
    source = open_source(sim.port)
    decoder = FrameDecoder("binary")
    wait_for(source, decoder, is_info)
    send(
        source,
        HostCommand(HostCommandType.SET_RANGES, gyro_fs_code=3, accel_fs_code=2, dlpf_cfg=1),
    )
    info = infos_of(wait_for(source, decoder, is_info))[-1]
    assert (info.gyro_fs_code, info.accel_fs_code, info.dlpf_cfg) == (3, 2, 1)


def test_text_format_lines_parse(make_sim, open_source) -> None:
    sim = make_sim(fmt="text", rate_hz=100.0, scenario="still")
    source = open_source(sim.port, baud=115200)
    data = b""
    end = time.monotonic() + 0.8
    while time.monotonic() < end:
        data += source.read(0.02)
    lines = data.split(b"\n")
    complete = [line + b"\n" for line in lines[:-1] if line]
    assert len(complete) >= 50
    samples = [parse_line(line) for line in complete]
    for s in samples:
        assert s.seq is None and s.time_us is None
    # Still and level with the default mounting (IMU z up): about +1 g on one axis at +/-2 g.
    az = sum(s.accel[2] for s in samples) / len(samples)
    assert abs(abs(az) - 16384) < 1500


def test_set_format_switches_to_text(make_sim, open_source) -> None:
    sim = make_sim()
    source = open_source(sim.port)
    decoder = FrameDecoder("binary")
    wait_for(source, decoder, is_info)
    send(source, HostCommand(HostCommandType.SET_FORMAT, text_format=True))
    data = b""
    end = time.monotonic() + 0.4
    while time.monotonic() < end:
        data += source.read(0.02)
    lines = data.split(b"\n")[-5:-1]  # ~80 lines at 200 Hz: the last complete ones are text
    assert len(lines) == 4
    for line in lines:
        parse_line(line + b"\n")
    send(source, HostCommand(HostCommandType.SET_FORMAT, text_format=False))
    decoder = FrameDecoder("binary")  # the text lines still in flight count as corrupt
    frames = wait_for(source, decoder, is_info)
    assert samples_of(frames + collect(source, decoder, 0.1))


def test_unplug_and_replug(make_sim, open_source) -> None:
    sim = make_sim()
    source = open_source(sim.port, reconnect_initial_s=0.05, reconnect_max_s=0.2)
    decoder = FrameDecoder("binary")
    wait_for(source, decoder, is_info)
    assert samples_of(collect(source, decoder, 0.2))
    sim.unplug()
    assert not os.path.lexists(sim.port)
    t0 = time.monotonic()
    got = b"".join(source.read(0.05) for _ in range(6))  # may drain a few bytes in flight
    assert time.monotonic() - t0 < 1.0
    assert not source.connected
    assert [e.kind for e in source.drain_events()] == [SourceEventKind.DISCONNECTED]
    assert source.read(0.05) == b""
    del got
    sim.replug()
    deadline = time.monotonic() + 3.0
    while not source.connected and time.monotonic() < deadline:
        assert source.read(0.05) == b""
    assert [e.kind for e in source.drain_events()] == [SourceEventKind.RECONNECTED]
    decoder = FrameDecoder("binary")  # a new byte stream after a reconnect
    frames = wait_for(source, decoder, is_info)
    assert isinstance(frames[0], DeviceInfo)
    after = samples_of(frames + collect(source, decoder, 0.3))
    assert len(after) > 30
    assert after[0].seq == 1  # rebooted: INFO took 0


def test_nobody_listening_drops_and_never_blocks(make_sim) -> None:
    sim = make_sim(rate_hz=1000.0, reset_on_open=False)
    time.sleep(0.3)
    stats = sim.stats()
    assert not stats.host_attached
    assert stats.samples_generated > 150
    assert stats.samples_dropped == stats.samples_generated
    assert stats.bytes_sent == 0


def test_slow_reader_loses_whole_packets_not_the_thread(make_sim, open_source) -> None:
    sim = make_sim(rate_hz=1000.0)
    source = open_source(sim.port)
    decoder = FrameDecoder("binary")
    frames = wait_for(source, decoder, is_info)
    dropped_before = sim.stats().samples_dropped  # any generated before the port was open
    time.sleep(1.2)  # ~38 kB produced, more than the pty and the simulator's backlog hold
    stats = sim.stats()
    assert stats.samples_dropped > dropped_before, stats
    # Read through the backlog (the pty buffer and the simulator's queue) to the first fresh
    # sample; on a loaded machine draining ~20 kB of pty can take a while.
    gaps: list[int] = []
    deadline = time.monotonic() + 3.0
    while not gaps and time.monotonic() < deadline:
        frames += collect(source, decoder, 0.1)
        seqs = [s.seq for s in samples_of(frames)]
        gaps = [b - a for a, b in itertools.pairwise(seqs) if b - a != 1]
    # Whole packets were lost, without corrupting any frame.
    assert gaps and all(g > 1 for g in gaps), (stats, gaps, len(seqs))
    assert decoder.stats.samples_lost == sum(g - 1 for g in gaps)
    assert decoder_errors(decoder) == 0
    t0 = time.monotonic()
    sim.stop()
    assert time.monotonic() - t0 < 1.0


def decoder_errors(decoder: FrameDecoder) -> int:
    return decoder.stats.frames_corrupt


def test_not_realtime_runs_as_fast_as_the_reader(make_sim, open_source) -> None:
    sim = make_sim(realtime=False, rate_hz=200.0)
    source = open_source(sim.port)
    decoder = FrameDecoder("binary")
    wait_for(source, decoder, is_info)
    start = time.monotonic()
    samples: list[RawSample] = []
    while len(samples) < 2000 and time.monotonic() - start < 3.0:
        samples.extend(samples_of(decoder.feed(source.read(0.02), time.monotonic())))
    assert len(samples) >= 2000
    assert time.monotonic() - start < 3.0  # 10 s of data at 200 Hz
    seqs = [s.seq for s in samples]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # back-pressure, not loss
    assert sim.stats().samples_dropped == 0


def test_stall_skips_ahead_instead_of_bursting(make_sim, open_source) -> None:
    offset = [0.0]

    def clock() -> float:
        return time.monotonic() + offset[0]

    sim = make_sim(clock=clock, rate_hz=200.0)
    source = open_source(sim.port)
    decoder = FrameDecoder("binary")
    wait_for(source, decoder, is_info)
    collect(source, decoder, 0.1)
    offset[0] = 2.0  # the simulator's clock jumps 2 s: 400 samples "late"
    samples = samples_of(collect(source, decoder, 0.3))
    assert sim.stats().stalls == 1
    assert len(samples) < 0.3 * 200 * 1.3 + 5  # no burst of the missed 400


def test_capture_round_trip_of_a_live_session(make_sim, tmp_path: Path) -> None:
    sim = make_sim()
    path = tmp_path / "session.cap"
    writer = CaptureWriter(SerialSource(SerialSettings(port=sim.port)), path)
    writer.open()
    live = b""
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        live += writer.read(0.02)
    writer.close()
    assert len(live) > 1000
    replay = CaptureSource(path, speed=0)
    replay.open()
    replayed = b""
    while not replay.finished:
        replayed += replay.read(0.02)
    assert replayed == live
    live_frames = FrameDecoder("binary").feed(live, 0.0)
    assert live_frames == FrameDecoder("binary").feed(replayed, 0.0)
    assert any(isinstance(f, DeviceInfo) for f in live_frames)


def test_link_path_that_is_not_a_link_is_refused(tmp_path: Path) -> None:
    occupied = tmp_path / "ttyUSB0"
    occupied.write_text("not a device")
    sim = SimulatedArduino(SimArduinoSettings(link_path=str(occupied)))
    with pytest.raises(SourceError, match="exists and is not a symlink"):
        sim.start()
    assert occupied.read_text() == "not a device"


def test_bad_settings_are_rejected() -> None:
    with pytest.raises(ValueError, match="format 'csv' unknown"):
        SimulatedArduino(SimArduinoSettings(fmt="csv"))
    with pytest.raises(ValueError, match=r"rate_hz must be in \(0, 1000\] Hz, got 0.0"):
        SimulatedArduino(SimArduinoSettings(rate_hz=0.0))
    with pytest.raises(ValueError, match="boot_delay_s must be >= 0"):
        SimulatedArduino(SimArduinoSettings(boot_delay_s=-1.0))
