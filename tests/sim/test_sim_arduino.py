"""The simulated Arduino on a real pty, read through SerialSource like a real board: frames at
the configured rate, host commands, text format, unplug/replug, back-pressure, and captures.

Nothing here depends on how fast the machine is: streams are read by count and checked by
sequence number and device time; the pacing itself is checked against a clock the test moves
(``ManualClock``), or as "never ahead of the clock", which holds at any speed. Waits poll with
generous time-outs that only end a test that hangs.
"""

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
from bridge.sim.sensor import DEFAULT_SIM_INFO
from bridge.sources.base import SourceError, SourceEventKind
from bridge.sources.capture import CaptureSource, CaptureWriter
from bridge.sources.serial_port import SerialSettings, SerialSource

TIMEOUT_S = 30.0
"""Bound on any wait, in wall-clock seconds: far longer than a loaded machine needs."""


class Truths:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.items: list[tuple[float, TruthState]] = []

    def __call__(self, t_wall: float, truth: TruthState) -> None:
        with self.lock:
            self.items.append((t_wall, truth))

    def stamps(self) -> list[float]:
        with self.lock:
            return [t for t, _ in self.items]


class ManualClock:
    """A clock (s) that only moves when the test moves it: the simulator's pacing then does
    exactly what the test says, however slow the machine."""

    def __init__(self, start_s: float = 0.0) -> None:
        self.now_s = start_s

    def __call__(self) -> float:
        return self.now_s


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


def wait_for(
    source: SerialSource, decoder: FrameDecoder, pred, timeout_s: float = TIMEOUT_S
) -> list:
    """Frames read until one satisfies ``pred`` (with the rest of that read after it)."""
    frames = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        frames.extend(decoder.feed(source.read(0.02), time.monotonic()))
        if any(pred(f) for f in frames):
            return frames
    raise AssertionError(f"no matching frame within {timeout_s} s; got {len(frames)} frames")


def read_samples(source: SerialSource, decoder: FrameDecoder, count: int) -> list:
    """Frames read until they hold ``count`` samples (the rest of that read included)."""
    frames: list = []
    end = time.monotonic() + TIMEOUT_S
    while len(samples_of(frames)) < count:
        assert time.monotonic() < end, f"{len(samples_of(frames))} of {count} samples"
        frames.extend(decoder.feed(source.read(0.02), time.monotonic()))
    return frames


def read_bytes(source: SerialSource, done) -> bytes:
    """Bytes read until ``done(data)``."""
    data = b""
    end = time.monotonic() + TIMEOUT_S
    while not done(data):
        assert time.monotonic() < end, f"gave up after {len(data)} bytes"
        data += source.read(0.02)
    return data


def eventually(what: str, check) -> None:
    end = time.monotonic() + TIMEOUT_S
    while not check():
        assert time.monotonic() < end, f"never {what}"
        time.sleep(0.005)


def samples_of(frames: list) -> list[RawSample]:
    return [f for f in frames if isinstance(f, RawSample)]


def infos_of(frames: list) -> list[DeviceInfo]:
    return [f for f in frames if isinstance(f, DeviceInfo)]


def send(source: SerialSource, command: HostCommand) -> None:
    source.write(binary.encode_command(command))


def is_info(frame: object) -> bool:
    return isinstance(frame, DeviceInfo)


def test_opening_boots_the_board_and_samples_arrive_at_rate(make_sim, open_source) -> None:
    sim = make_sim(rate_hz=200.0)
    assert os.path.islink(sim.port)
    source = open_source(sim.port)
    decoder = FrameDecoder("binary")
    first = wait_for(source, decoder, is_info)
    info = first[0]  # INFO is the first thing the rebooted board says
    assert isinstance(info, DeviceInfo)
    assert info.rate_hz == 200 and info.who_am_i == 0x71
    assert info.firmware_version == DEFAULT_SIM_INFO.firmware_version
    samples = samples_of(first + read_samples(source, decoder, 200))
    seqs = [s.seq for s in samples]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # no gaps: nothing lost
    assert seqs[0] == 1  # INFO took seq 0
    dts = {b.time_us - a.time_us for a, b in itertools.pairwise(samples)}
    assert dts == {5000}
    assert samples[0].time_us == 0  # the device clock starts at the boot
    stats = sim.stats()
    assert stats.host_attached and stats.boots >= 1


def test_truth_is_stamped_on_the_device_clock_never_after_the_sample_arrives(
    make_sim, open_source
) -> None:
    truths = Truths()
    # Booted once, at start: sample k (seq k + 1, after INFO) is truth k.
    sim = make_sim(truth_sink=truths, rate_hz=200.0, reset_on_open=False)
    source = open_source(sim.port)
    samples = samples_of(read_samples(source, FrameDecoder("binary"), 200))
    stamps = truths.stamps()
    assert sim.stats().boots == 1
    t0_us, t0_s = samples[0].time_us, stamps[samples[0].seq - 1]
    for s in samples:
        stamp = stamps[s.seq - 1]
        # As far apart as the device's timestamps say...
        assert stamp - t0_s == pytest.approx((s.time_us - t0_us) * 1e-6, abs=1e-9)
        # ...and paced: due at its stamp, never sent before it (at any machine speed).
        assert s.arrival_s >= stamp


def test_request_info_is_answered(make_sim, open_source) -> None:
    sim = make_sim()
    source = open_source(sim.port)
    decoder = FrameDecoder("binary")
    wait_for(source, decoder, is_info)
    read_samples(source, decoder, 20)
    send(source, HostCommand(HostCommandType.REQUEST_INFO))
    wait_for(source, decoder, is_info)
    assert sim.stats().commands_received == 1
    read_samples(source, decoder, 20)  # and the samples go on
    assert decoder.stats.samples_lost == 0 and decoder.stats.device_restarts == 0


def test_set_rate_changes_the_frame_rate(make_sim, open_source) -> None:
    sim = make_sim(rate_hz=200.0)
    source = open_source(sim.port)
    decoder = FrameDecoder("binary")
    wait_for(source, decoder, is_info)
    send(source, HostCommand(HostCommandType.SET_RATE, rate_hz=50))
    frames = wait_for(source, decoder, is_info)
    info = infos_of(frames)[-1]
    assert info.rate_hz == 50
    after_info = frames[frames.index(info) + 1 :]
    samples = samples_of(after_info + read_samples(source, decoder, 50))
    dts = [b.time_us - a.time_us for a, b in itertools.pairwise(samples)]
    assert set(dts) == {20000}
    assert decoder.stats.samples_lost == 0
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
    data = read_bytes(source, lambda d: d.count(b"\n") > 50)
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
    # Binary packets end in 0x00, which text never contains: what follows the last one is text.
    data = read_bytes(source, lambda d: d.rpartition(b"\x00")[2].count(b"\n") >= 5)
    lines = data.rpartition(b"\x00")[2].split(b"\n")[1:-1]  # the first may be cut short
    assert len(lines) >= 4
    for line in lines:
        parse_line(line + b"\n")
    send(source, HostCommand(HostCommandType.SET_FORMAT, text_format=False))
    decoder = FrameDecoder("binary")  # the text lines still in flight count as corrupt
    wait_for(source, decoder, is_info)
    read_samples(source, decoder, 5)


def test_unplug_and_replug(make_sim, open_source) -> None:
    sim = make_sim()
    source = open_source(sim.port, reconnect_initial_s=0.05, reconnect_max_s=0.2)
    decoder = FrameDecoder("binary")
    wait_for(source, decoder, is_info)
    read_samples(source, decoder, 10)
    sim.unplug()
    assert not os.path.lexists(sim.port)
    for _ in range(6):  # may drain a few bytes in flight; each read returns, none hangs
        source.read(0.05)
    assert not source.connected
    assert [e.kind for e in source.drain_events()] == [SourceEventKind.DISCONNECTED]
    assert source.read(0.05) == b""
    sim.replug()
    deadline = time.monotonic() + TIMEOUT_S
    while not source.connected:
        assert time.monotonic() < deadline, "never reconnected"
        assert source.read(0.05) == b""
    assert [e.kind for e in source.drain_events()] == [SourceEventKind.RECONNECTED]
    decoder = FrameDecoder("binary")  # a new byte stream after a reconnect
    frames = wait_for(source, decoder, is_info)
    assert isinstance(frames[0], DeviceInfo)
    after = samples_of(frames + read_samples(source, decoder, 30))
    assert after[0].seq == 1  # rebooted: INFO took 0
    seqs = [s.seq for s in after]
    assert seqs == list(range(1, len(after) + 1))


def test_nobody_listening_drops_and_never_blocks(make_sim) -> None:
    sim = make_sim(rate_hz=1000.0, reset_on_open=False)
    eventually("150 samples generated", lambda: sim.stats().samples_generated > 150)
    sim.stop()  # the counters hold still from here
    stats = sim.stats()
    assert not stats.host_attached
    assert stats.samples_dropped == stats.samples_generated
    assert stats.bytes_sent == 0


def test_slow_reader_loses_whole_packets_not_the_thread(make_sim, open_source) -> None:
    sim = make_sim(rate_hz=1000.0)
    source = open_source(sim.port)
    decoder = FrameDecoder("binary")
    frames = wait_for(source, decoder, is_info)
    dropped_before = sim.stats().samples_dropped  # any generated before the port was open
    # Not reading: the pty buffer and the simulator's backlog fill up, then packets drop.
    eventually("a packet dropped", lambda: sim.stats().samples_dropped > dropped_before)
    stats = sim.stats()
    # Read through the backlog (the pty buffer and the simulator's queue) to the first fresh
    # sample.
    gaps: list[int] = []
    deadline = time.monotonic() + TIMEOUT_S
    while not gaps:
        assert time.monotonic() < deadline, f"no gap in the sequence; {stats}"
        frames += decoder.feed(source.read(0.02), time.monotonic())
        seqs = [s.seq for s in samples_of(frames)]
        gaps = [b - a for a, b in itertools.pairwise(seqs) if b - a != 1]
    # Whole packets were lost, without corrupting any frame.
    assert all(g > 1 for g in gaps), (stats, gaps, len(seqs))
    assert decoder.stats.samples_lost == sum(g - 1 for g in gaps)
    assert decoder_errors(decoder) == 0
    threads = [t for t in threading.enumerate() if t.name == "sim-arduino"]
    sim.stop()
    assert not any(t.is_alive() for t in threads)  # the thread was never stuck on the pty


def decoder_errors(decoder: FrameDecoder) -> int:
    return decoder.stats.frames_corrupt


def test_not_realtime_runs_as_fast_as_the_reader(make_sim, open_source) -> None:
    # The clock never moves: paced, the board would send one sample; in lock-step with the
    # reader it sends as many as the reader takes, and loses none.
    sim = make_sim(realtime=False, rate_hz=200.0, clock=ManualClock(), boot_delay_s=0.0)
    source = open_source(sim.port)
    samples = samples_of(read_samples(source, FrameDecoder("binary"), 2000))  # 10 s of data
    seqs = [s.seq for s in samples]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # back-pressure, not loss
    assert {b.time_us - a.time_us for a, b in itertools.pairwise(samples)} == {5000}
    assert sim.stats().samples_dropped == 0


def _paced_by(clock: ManualClock, make_sim, open_source, truths: Truths):
    """A 200 Hz board on ``clock``, booted at 0 before the host opened the port, and the first
    100 samples the host got after the clock moved to 0.5 s."""
    sim = make_sim(
        clock=clock, truth_sink=truths, rate_hz=200.0, reset_on_open=False, boot_delay_s=0.0
    )
    source = open_source(sim.port)
    eventually("the host seen", lambda: sim.stats().host_attached)
    decoder = FrameDecoder("binary")
    clock.now_s = 0.5  # the samples due at 0.005 .. 0.5 s: 100
    return sim, source, decoder, samples_of(read_samples(source, decoder, 100))


def _check_device_clock(samples: list[RawSample], truths: Truths) -> None:
    """No sample skipped, device time in 5 ms steps, truth stamped on the device's clock."""
    seqs = [s.seq for s in samples]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert {b.time_us - a.time_us for a, b in itertools.pairwise(samples)} == {5000}
    stamps = truths.stamps()  # booted at clock 0: truth k is seq k + 1, at device time
    for s in samples:
        assert stamps[s.seq - 1] == pytest.approx(s.time_us * 1e-6, abs=1e-9)


def test_falling_behind_catches_up_without_skipping(make_sim, open_source) -> None:
    clock, truths = ManualClock(), Truths()
    sim, source, decoder, first = _paced_by(clock, make_sim, open_source, truths)
    assert first[-1].time_us == 500_000  # due at 0.5 s: sent, the next one not
    clock.now_s = 1.3  # 0.8 s late (a loaded machine): the 160 samples due go out at once
    later = samples_of(read_samples(source, decoder, 160))
    assert later[-1].time_us == 1_300_000
    _check_device_clock(first + later, truths)
    assert sim.stats().stalls == 0


def test_stall_resumes_from_now_on_the_same_device_clock(make_sim, open_source) -> None:
    clock, truths = ManualClock(), Truths()
    sim, source, decoder, first = _paced_by(clock, make_sim, open_source, truths)
    clock.now_s = 3.0  # the clock jumps 2.5 s (a stalled machine): no burst of 500 samples
    eventually("the stall noticed", lambda: sim.stats().stalls == 1)
    clock.now_s = 3.1  # 0.1 s on: 20 samples, continuing the device clock where it was
    later = samples_of(read_samples(source, decoder, 21))
    assert later[-1].time_us == 500_000 + 21 * 5000
    _check_device_clock(first + later, truths)
    assert sim.stats().stalls == 1


def test_capture_round_trip_of_a_live_session(make_sim, tmp_path: Path) -> None:
    sim = make_sim()
    path = tmp_path / "session.cap"
    writer = CaptureWriter(SerialSource(SerialSettings(port=sim.port)), path)
    writer.open()
    live = b""
    end = time.monotonic() + TIMEOUT_S
    while len(live) <= 1000:
        assert time.monotonic() < end, f"only {len(live)} bytes"
        live += writer.read(0.02)
    writer.close()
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
