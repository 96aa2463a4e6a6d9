"""The real firmware (firmware/build/imu_bridge.elf) in the simavr harness, read through the
bridge's own SerialSource and FrameDecoder: INFO at boot, SAMPLEs at 200 Hz and 1 kHz with no
loss and exactly the counts the sensor model fed, host commands, sensor faults and recovery.

Skipped with a reason when the AVR toolchain or libsimavr is missing, except under CI
(environment variable CI set), where that is a failure.

The simulation is paced to real time, as for a user, but nothing here depends on it keeping up:
streams are collected by count, checked by sequence and by simulated time, and every wait has a
generous time-out. How fast and how promptly the firmware delivers in real time is
bench/firmware_rate.py's business.
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from bridge.protocol.binary import encode_command
from bridge.protocol.decoder import FrameDecoder
from bridge.records import (
    DeviceInfo,
    DeviceText,
    Frame,
    HostCommand,
    HostCommandType,
    MagStatus,
    RawSample,
)
from bridge.sim.firmware import FirmwareSim, FirmwareSimSettings
from bridge.sim.firmware_build import FirmwarePaths, firmware_paths, run_make, toolchain_problem
from bridge.sim.harness import FedSample
from bridge.sim.motion import TruthState
from bridge.sim.sensor import DEFAULT_SIM_INFO
from bridge.sources.serial_port import SerialSettings, SerialSource

REPO = Path(__file__).resolve().parents[2]
_LATENCY_US = 100
"""Bound on the firmware's data-ready interrupt latency (its micros() timestamp), in simulated
time."""
TIMEOUT_S = 60.0
"""Bound on any wait for the firmware, in wall-clock seconds: far longer than a loaded machine
needs (it may run the simulation at half speed), so it only ends a test that hangs."""


def _unavailable(reason: str) -> None:
    if "CI" in os.environ:
        pytest.fail(f"CI must run the firmware in the simulator: {reason}")
    pytest.skip(reason)


@pytest.fixture(scope="module")
def paths() -> FirmwarePaths:
    problem = toolchain_problem()
    if problem:
        _unavailable(problem)
    found = firmware_paths(REPO)
    for command in found.make_commands():
        run_make(command)
    return found


class Link:
    """The bridge's side of the serial line: SerialSource bytes through a FrameDecoder."""

    def __init__(self, port: str) -> None:
        self.source = SerialSource(SerialSettings(port=port, baud=500000))
        self.source.open()
        self.decoder = FrameDecoder("binary")
        self.frames: list[Frame] = []

    def samples(self, count: int) -> list[RawSample]:
        """The next ``count`` SAMPLEs (other frames are kept in self.frames)."""
        got: list[RawSample] = []
        deadline = time.monotonic() + TIMEOUT_S
        while len(got) < count:
            assert time.monotonic() < deadline, f"{len(got)} of {count} SAMPLEs in {TIMEOUT_S} s"
            data = self.source.read(0.05)
            for frame in self.decoder.feed(data, time.monotonic()) if data else []:
                self.frames.append(frame)
                if isinstance(frame, RawSample) and len(got) < count:
                    got.append(frame)
        return got

    def during(self, sim: FirmwareSim, seconds: float) -> list[Frame]:
        """The frames that arrive while ``seconds`` of simulated time pass."""
        got: list[Frame] = []
        target = sim.harness.harness_stats()["sim_ns"] + round(seconds * 1e9)
        deadline = time.monotonic() + TIMEOUT_S
        while sim.harness.harness_stats()["sim_ns"] < target:
            assert time.monotonic() < deadline, "simulated time does not advance"
            data = self.source.read(0.05)
            got += self.decoder.feed(data, time.monotonic()) if data else []
        got += self.decoder.feed(self.source.read(0.05), time.monotonic())
        self.frames += got
        return got

    def until(
        self, what: str, check: Callable[[Frame], bool], timeout_s: float = TIMEOUT_S
    ) -> Frame:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            data = self.source.read(0.05)
            for frame in self.decoder.feed(data, time.monotonic()) if data else []:
                self.frames.append(frame)
                if check(frame):
                    return frame
        raise AssertionError(f"no {what} within {timeout_s} s; got {self.frames[-5:]}")

    def info(self, timeout_s: float = TIMEOUT_S) -> DeviceInfo:
        frame = self.until("INFO", lambda f: isinstance(f, DeviceInfo), timeout_s)
        assert isinstance(frame, DeviceInfo)
        return frame

    def send(self, command: HostCommand) -> None:
        self.source.write(b"\x00" + encode_command(command))

    def close(self) -> None:
        self.source.close()


class Truths:
    def __init__(self) -> None:
        self.items: list[tuple[float, TruthState]] = []

    def __call__(self, t_wall: float, truth: TruthState) -> None:
        self.items.append((t_wall, truth))


@pytest.fixture
def running(paths: FirmwarePaths) -> Iterator[tuple[FirmwareSim, Link, Truths]]:
    truths = Truths()
    sim = FirmwareSim(
        FirmwareSimSettings(scenario="tumble", seed=3, repo_dir=str(paths.source.parent)), truths
    )
    sim.start()
    link = Link(sim.port)
    try:
        yield sim, link, truths
    finally:
        link.close()
        sim.stop()


def _samples(frames: list[Frame]) -> list[RawSample]:
    return [f for f in frames if isinstance(f, RawSample)]


def _fed(sim: FirmwareSim) -> list[FedSample]:
    """The samples fed so far, including every one behind a SAMPLE already received: the
    harness's STATS line follows the USE lines printed before it on the same pipe."""
    sim.harness.harness_stats()
    return sim.fed_samples()


def _key(raw: RawSample) -> tuple[int, ...]:
    return (*raw.accel, raw.temperature or 0, *raw.gyro)


def _match(samples: list[RawSample], fed: list[FedSample]) -> list[FedSample]:
    """The fed sample behind each SAMPLE, checking that consecutive SAMPLEs are consecutive
    fed samples (nothing skipped, nothing repeated)."""
    position = {_key(f.raw): i for i, f in enumerate(fed)}
    assert len(position) == len(fed), "fed samples are not distinct; use a noisy model"
    first = position[_key(samples[0])]
    matched = fed[first : first + len(samples)]
    assert [_key(s) for s in samples] == [_key(f.raw) for f in matched]
    return matched


def _check_stream(samples: list[RawSample], fed: list[FedSample], period_us: int) -> None:
    matched = _match(samples, fed)
    # The firmware stamps micros() in its INT interrupt: exact on average, late by the
    # interrupt latency (other interrupts running) now and then.
    steps = [(b.time_us - a.time_us) % 2**32 for a, b in itertools.pairwise(samples)]
    assert sum(steps) / len(steps) == pytest.approx(period_us, abs=1)
    assert min(steps) >= period_us - _LATENCY_US and max(steps) <= period_us + _LATENCY_US
    t0_us, f0 = samples[0].time_us, matched[0].request.time_s
    for s, f in zip(samples, matched, strict=True):
        elapsed_us = (s.time_us - t0_us) % 2**32
        assert elapsed_us == pytest.approx((f.request.time_s - f0) * 1e6, abs=_LATENCY_US)
    # A NEW magnetometer reading is the latest AK8963 measurement completed by then.
    latest: dict[int, tuple[int, int, int] | None] = {}
    mag = None
    for f in fed:
        if f.request.mag_ticks:
            mag = f.raw.mag
        latest[f.request.index] = mag
    new = [(s, f) for s, f in zip(samples, matched, strict=True) if s.mag_status & MagStatus.NEW]
    assert new
    for s, f in new:
        assert s.mag == latest[f.request.index]


def test_info_at_boot_reports_the_virtual_sensor(running) -> None:
    sim, link, _ = running
    info = link.info()
    assert info.protocol_version == 1
    assert info.firmware_version == DEFAULT_SIM_INFO.firmware_version  # as the Python board
    assert (info.who_am_i, info.ak8963_wia) == (0x71, 0x48)
    assert info.asa == sim.model.info.asa
    assert (info.gyro_fs_code, info.accel_fs_code, info.dlpf_cfg) == (0, 0, 3)
    assert info.rate_hz == 200
    assert info.mag_mode == 0x16
    assert info.mag_present
    assert link.decoder.stats.device_restarts == 0


def test_samples_at_200hz_without_loss_carry_the_fed_counts(running) -> None:
    sim, link, truths = running
    link.info()
    samples = link.samples(400)
    assert link.decoder.stats.samples_lost == 0
    assert link.decoder.stats.frames_corrupt == 0
    fed = _fed(sim)
    _check_stream(samples, fed, 5000)
    news = sum(1 for s in samples if s.mag_status & MagStatus.NEW)
    assert news == pytest.approx(len(samples) / 2, abs=1)  # AK8963 at 100 Hz
    # Truth is stamped at each sample's instant on the device's clock: as far apart as the
    # firmware's micros() says, and never after the sample's bytes arrive (paced, the
    # simulation can fall behind the clock, never run ahead of it).
    matched = _match(samples, fed)
    t0_us, t0_s = samples[0].time_us, matched[0].t_wall_s
    for s, f in zip(samples, matched, strict=True):
        elapsed_us = (s.time_us - t0_us) % 2**32
        assert elapsed_us == pytest.approx((f.t_wall_s - t0_s) * 1e6, abs=_LATENCY_US)
        assert s.arrival_s > f.t_wall_s
    sunk = dict(truths.items)
    assert all(sunk[f.t_wall_s] is f.truth for f in matched)
    stamps = [t for t, _ in truths.items]
    assert all(b > a for a, b in itertools.pairwise(stamps))


def test_set_rate_1000_streams_without_loss(running) -> None:
    sim, link, _ = running
    link.info()
    link.send(HostCommand(HostCommandType.SET_RATE, rate_hz=1000))
    info = link.until("INFO at 1000 Hz", lambda f: isinstance(f, DeviceInfo) and f.rate_hz == 1000)
    assert isinstance(info, DeviceInfo)
    lost_before = link.decoder.stats.samples_lost
    samples = link.samples(1500)
    assert link.decoder.stats.samples_lost == lost_before == 0
    assert link.decoder.stats.frames_corrupt == 0
    _check_stream(samples, _fed(sim), 1000)


def test_set_ranges_reach_the_sensor_model(running) -> None:
    sim, link, _ = running
    link.info()
    link.send(HostCommand(HostCommandType.SET_RANGES, gyro_fs_code=3, accel_fs_code=2, dlpf_cfg=2))
    info = link.until(
        "INFO with new ranges", lambda f: isinstance(f, DeviceInfo) and f.gyro_fs_code == 3
    )
    assert isinstance(info, DeviceInfo)
    assert (info.accel_fs_code, info.dlpf_cfg) == (2, 2)
    samples = link.samples(100)
    matched = _match(samples, _fed(sim))
    for f in matched:
        assert (f.request.gyro_fs_code, f.request.accel_fs_code, f.request.dlpf_cfg) == (3, 2, 2)


def test_magnetometer_fault_is_flagged_and_recovers(running) -> None:
    sim, link, _ = running
    link.info()
    sim.set_fault(mpu=False, mag=True)
    link.until(
        "SAMPLE with mag ERROR",
        lambda f: isinstance(f, RawSample) and bool(f.mag_status & MagStatus.ERROR),
    )
    link.samples(20)  # the accel/gyro stream goes on
    sim.set_fault(mpu=False, mag=False)
    link.until(
        "SAMPLE with a fresh reading",
        lambda f: isinstance(f, RawSample) and f.mag_status == MagStatus.NEW,
    )


def test_sensor_fault_stops_samples_with_an_error_and_recovers(running) -> None:
    sim, link, _ = running
    link.info()
    sim.set_fault(mpu=True, mag=True)
    text = link.until(
        "TEXT about the lost sensor", lambda f: isinstance(f, DeviceText) and f.severity <= 4
    )
    assert isinstance(text, DeviceText)
    assert not _samples(link.during(sim, 0.3))
    sim.set_fault(mpu=False, mag=False)
    link.until("SAMPLE after recovery", lambda f: isinstance(f, RawSample))
    assert link.decoder.stats.frames_corrupt == 0
