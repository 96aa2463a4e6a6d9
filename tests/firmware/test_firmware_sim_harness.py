"""The simavr harness (firmware/sim) with its own test firmware: the pty, the virtual MPU-9250
and AK8963 registers, the sample schedule, the INT pin, faults and pacing.

The test firmware (firmware/sim/testfw) is a line-oriented I2C-to-serial bridge, so each test
drives real bus transactions through the real pty and checks what the registers returned
against what the Python side fed. Skipped with a reason when the AVR toolchain or libsimavr is
missing, except under CI (environment variable CI set), where that is a failure.

Everything is asserted in simulated time (sample instants, counters), never in wall-clock time,
so a loaded machine only makes the tests slower: waits poll for what must happen, with generous
time-outs. ``harness_stats()`` doubles as a barrier: its STATS line follows, on the same pipe,
every USE line the harness printed before it, so afterwards the recorder holds every sample the
firmware can have read.
"""

from __future__ import annotations

import itertools
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import serial

from bridge.records import MagStatus, RawSample
from bridge.sim.firmware import FirmwareSim, FirmwareSimSettings
from bridge.sim.firmware_build import (
    BUILD_COMMAND,
    ENV_REPO,
    FirmwarePaths,
    firmware_paths,
    run_make,
    toolchain_problem,
)
from bridge.sim.harness import (
    NACK_MAG,
    NACK_MPU,
    FedSample,
    HarnessProcess,
    HarnessSettings,
    SensorRequest,
)
from bridge.sources.base import SourceError

REPO = Path(__file__).resolve().parents[2]
TIMEOUT_S = 30.0
"""Bound on any wait for the simulation, in wall-clock seconds: far longer than a loaded machine
needs, so it only ends a test that hangs."""


@pytest.fixture(scope="module")
def paths() -> FirmwarePaths:
    problem = toolchain_problem(for_firmware=False)
    if problem:
        if "CI" in os.environ:
            pytest.fail(f"CI must be able to simulate the firmware: {problem}")
        pytest.skip(problem)
    found = firmware_paths(REPO)
    run_make(found.make_commands()[1])
    return found


def _encoded(req: SensorRequest) -> tuple[RawSample, None]:
    """Every word derived from the request index, negative values included, so a burst read
    tells which record it came from and whether all its bytes belong to the same one."""
    i = req.index
    raw = RawSample(
        accel=(i, -i, 20000 - i),
        gyro=(-30000 + i, 3 * i, -7),
        mag=(i, -i, 321),
        temperature=-1000 - i,
    )
    return raw, None


def _words(raw: RawSample) -> tuple[int, ...]:
    return (*raw.accel, raw.temperature or 0, *raw.gyro)


class Recorder:
    """Collects the samples the harness put in the registers (called from its feed thread)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.items: list[FedSample] = []

    def __call__(self, fed: FedSample) -> None:
        with self.lock:
            self.items.append(fed)

    def snapshot(self) -> list[FedSample]:
        with self.lock:
            return list(self.items)

    def by_index(self) -> dict[int, FedSample]:
        return {f.request.index: f for f in self.snapshot()}

    def get(self, index: int, timeout_s: float = TIMEOUT_S) -> FedSample:
        """The fed sample `index`; its USE line may still be on its way when the firmware's
        reply (through the pty) has already arrived."""
        deadline = time.monotonic() + timeout_s
        while True:
            found = self.by_index().get(index)
            if found is not None:
                return found
            assert time.monotonic() < deadline, f"sample {index} was never used"
            time.sleep(0.005)

    def wait_for(self, what: str, check: Callable[[list[FedSample]], bool]) -> list[FedSample]:
        """The samples used so far, once ``check`` holds for them."""
        deadline = time.monotonic() + TIMEOUT_S
        while not check(items := self.snapshot()):
            assert time.monotonic() < deadline, f"never {what}; {len(items)} samples used"
            time.sleep(0.005)
        return items


def wait_sim_time(harness: HarnessProcess, seconds: float) -> dict[str, int]:
    """Let ``seconds`` of simulated time pass; the harness's counters after that."""
    target = harness.harness_stats()["sim_ns"] + round(seconds * 1e9)
    deadline = time.monotonic() + TIMEOUT_S
    while (stats := harness.harness_stats())["sim_ns"] < target:
        assert time.monotonic() < deadline, f"simulated time stuck at {stats['sim_ns']} ns"
        time.sleep(0.01)
    return stats


class Board:
    """The test firmware on the other end of the pty."""

    def __init__(self, port: str) -> None:
        self.serial = serial.Serial(port, 500000, timeout=TIMEOUT_S)
        # Opening resets the MCU, which then prints its banner. Bytes of the power-on banner
        # that were on the line when the port opened may come first, as on a real UART.
        deadline = time.monotonic() + TIMEOUT_S
        line = b""
        while line != b"TESTFW 1\n":
            assert time.monotonic() < deadline, f"no boot banner; last line {line!r}"
            line = self.serial.readline()

    def cmd(self, line: str) -> str:
        self.serial.write(line.encode() + b"\n")
        reply = self.serial.readline()
        assert reply.endswith(b"\n"), f"{line!r}: no reply, got {reply!r}"
        return reply.decode().strip()

    def read(self, addr: int, reg: int, n: int) -> list[int]:
        reply = self.cmd(f"R {addr:x} {reg:x} {n:x}")
        assert reply.startswith("OK"), f"read 0x{addr:02x}/0x{reg:02x}: {reply}"
        return [int(b, 16) for b in reply.split()[1:]]

    def write(self, addr: int, reg: int, *values: int) -> str:
        return self.cmd(f"W {addr:x} {reg:x} " + " ".join(f"{v:x}" for v in values))

    def poll_samples(self, n: int) -> list[tuple[int, ...]]:
        """n consecutive data-ready bursts of 0x3B..0x48 as signed big-endian words."""
        self.serial.write(f"P {n:x}\n".encode())
        out = []
        for _ in range(n):
            line = self.serial.readline().decode().split()
            assert line and line[0] == "S", f"poll: {line}"
            b = [int(x, 16) for x in line[1:]]
            words = [(b[2 * k] << 8) | b[2 * k + 1] for k in range(7)]
            out.append(tuple(w - 0x10000 if w & 0x8000 else w for w in words))
        return out

    def int_pin(self) -> int:
        reply = self.cmd("I")
        assert reply in ("INT 0", "INT 1"), reply
        return int(reply[-1])

    def close(self) -> None:
        self.serial.close()


@pytest.fixture
def start(paths: FirmwarePaths) -> Iterator[Callable[..., tuple[HarnessProcess, Recorder]]]:
    running: list[HarnessProcess] = []

    def start_(provider=_encoded, **kw) -> tuple[HarnessProcess, Recorder]:
        recorder = Recorder()
        settings = HarnessSettings(
            harness=str(paths.harness), firmware_elf=str(paths.test_elf), **kw
        )
        harness = HarnessProcess(settings, provider, on_use=recorder)
        harness.start()
        running.append(harness)
        return harness, recorder

    yield start_
    for harness in running:
        harness.stop()


@pytest.fixture
def board_of() -> Iterator[Callable[[HarnessProcess], Board]]:
    boards: list[Board] = []

    def open_(harness: HarnessProcess) -> Board:
        board = Board(harness.port)
        boards.append(board)
        return board

    yield open_
    for board in boards:
        board.close()


MPU, AK = 0x68, 0x0C


def _set_200hz(board: Board) -> None:
    assert board.write(MPU, 0x1A, 0x03) == "OK"  # CONFIG: DLPF_CFG 3
    assert board.write(MPU, 0x19, 0x04) == "OK"  # SMPLRT_DIV 4: 1 kHz / 5


# --------------------------------------------------------------------------- pty and boot


def test_pty_carries_the_boot_banner_and_every_byte_value(start, board_of) -> None:
    harness, _ = start()
    board = board_of(harness)  # opening the port resets the MCU: the banner comes again
    board.serial.write(b"X ff\n")
    data = board.serial.read(256)
    assert data == bytes(range(255)) + b"\n"
    assert harness.counters.mcu_resets == 1
    assert harness.counters.host_opens == 1


def test_every_open_resets_the_mcu_while_simulated_time_goes_on(start, board_of) -> None:
    harness, recorder = start()
    board_of(harness).close()
    harness.harness_stats()  # every sample used so far is in the recorder
    t_first = recorder.snapshot()[-1].request.time_s
    board_of(harness)  # banner checked again
    stats = harness.harness_stats()
    assert stats["resets"] == 2
    times = [f.request.time_s for f in recorder.snapshot()]
    assert all(b > a for a, b in itertools.pairwise(times))
    assert times[-1] > t_first


# --------------------------------------------------------------------------- MPU-9250


def test_who_am_i_and_power_on_registers(start, board_of) -> None:
    board = board_of(start()[0])
    assert board.read(MPU, 0x75, 1) == [0x71]
    assert board.read(MPU, 0x6B, 1) == [0x01]  # PWR_MGMT_1 after power-on
    assert board.read(MPU, 0x19, 4) == [0, 0, 0, 0]
    board9255 = board_of(start(who_am_i=0x73)[0])
    assert board9255.read(MPU, 0x75, 1) == [0x73]


def test_h_reset_restores_defaults_and_keeps_answering(start, board_of) -> None:
    board = board_of(start()[0])
    assert board.write(MPU, 0x1B, 0x18) == "OK"
    assert board.write(MPU, 0x37, 0x22) == "OK"
    assert board.read(MPU, 0x1B, 1) == [0x18]
    assert board.write(MPU, 0x6B, 0x80) == "OK"
    assert board.read(MPU, 0x6B, 1) == [0x01]  # reset bit cleared itself, clock source 1
    assert board.read(MPU, 0x1B, 1) == [0x00]
    assert board.read(MPU, 0x37, 1) == [0x00]  # bypass gone with the reset
    assert board.cmd("R c 0 1") == "NACK A"
    assert board.read(MPU, 0x75, 1) == [0x71]


def test_data_registers_hold_the_fed_values_one_sample_per_data_ready(start, board_of) -> None:
    harness, recorder = start()
    board = board_of(harness)
    _set_200hz(board)
    assert board.write(MPU, 0x1B, 0x18) == "OK"  # gyro +/-2000 deg/s
    assert board.write(MPU, 0x1C, 0x10) == "OK"  # accel +/-8 g
    bursts = board.poll_samples(12)
    indices = []
    for words in bursts:
        index = words[0]
        assert words == _words(_encoded(recorder.get(index).request)[0]), "a torn burst"
        indices.append(index)
    fed = recorder.by_index()
    # The first burst may be a sample from before the rate change; after it, consecutive.
    assert indices[2:] == list(range(indices[2], indices[2] + 10))
    for index in indices[2:]:
        req = fed[index].request
        assert (req.gyro_fs_code, req.accel_fs_code, req.dlpf_cfg) == (3, 2, 3)
        assert req.dt_s == pytest.approx(0.005, abs=1e-9)
    times = [fed[i].request.time_s for i in indices[2:]]
    assert [b - a for a, b in itertools.pairwise(times)] == pytest.approx([0.005] * 9, abs=1e-9)


def test_burst_reads_never_tear_across_a_new_sample(start, board_of) -> None:
    harness, recorder = start()
    board = board_of(harness)  # power-on rate, 1 kHz: bursts often straddle a data-ready
    for words in board.poll_samples(150):
        assert words == _words(_encoded(recorder.get(words[0]).request)[0])
    assert harness.harness_stats()["mpu_deferred"] > 0


def test_sample_rate_follows_smplrt_div_and_sleep(start, board_of) -> None:
    harness, recorder = start()
    board = board_of(harness)
    assert board.write(MPU, 0x1A, 0x01) == "OK"
    assert board.write(MPU, 0x19, 0x09) == "OK"  # 1 kHz / 10 = 100 Hz
    harness.harness_stats()  # the samples used before the rate changed are in the recorder
    before = len(recorder.snapshot())
    # The first sample after the change keeps its instant; the period changes after it.
    slow = recorder.wait_for("11 samples at 100 Hz", lambda fed: len(fed) >= before + 11)
    tail = slow[-10:]
    assert all(f.request.dlpf_cfg == 1 for f in tail)
    gaps = [b.request.time_s - a.request.time_s for a, b in itertools.pairwise(tail)]
    assert gaps == pytest.approx([0.010] * 9, abs=1e-9)
    assert board.write(MPU, 0x6B, 0x41) == "OK"  # SLEEP
    harness.harness_stats()  # the samples used before the write are in the recorder now
    count = len(recorder.snapshot())
    asleep = wait_sim_time(harness, 0.1)  # ten periods
    assert len(recorder.snapshot()) == count
    assert board.write(MPU, 0x6B, 0x01) == "OK"
    recorder.wait_for("5 samples after waking", lambda fed: len(fed) >= count + 5)
    assert harness.harness_stats()["mpu_samples"] >= asleep["mpu_samples"] + 5


def test_int_pin_latched_and_pulsed_with_polarity(start, board_of) -> None:
    harness, recorder = start()
    board = board_of(harness)
    assert board.int_pin() == 0  # not enabled: idle low
    assert board.write(MPU, 0x1A, 0x03) == "OK"
    assert board.write(MPU, 0x19, 0xFF) == "OK"  # 1 kHz / 256: a data-ready every 256 ms
    assert board.write(MPU, 0x37, 0x20) == "OK"  # latched, active high
    assert board.write(MPU, 0x38, 0x01) == "OK"  # raw data ready interrupt
    board.read(MPU, 0x3A, 1)  # clear what is pending
    deadline = time.monotonic() + TIMEOUT_S
    while board.int_pin() == 0:
        assert time.monotonic() < deadline, "INT never asserted"
    assert board.int_pin() == 1  # latched: it stays asserted
    # Asleep, the sensor makes no further data-ready, however long the host takes.
    assert board.write(MPU, 0x6B, 0x41) == "OK"
    assert board.int_pin() == 1
    assert board.read(MPU, 0x3A, 1) == [0x01]  # reading INT_STATUS clears it and the pin
    assert board.int_pin() == 0
    assert board.read(MPU, 0x3A, 1) == [0x00]
    assert board.write(MPU, 0x37, 0xA0) == "OK"  # active low: idles high
    assert board.int_pin() == 1
    assert board.write(MPU, 0x37, 0x00) == "OK"  # 50 us pulses: idle low, status stays set
    harness.harness_stats()
    used = len(recorder.snapshot())
    assert board.write(MPU, 0x6B, 0x01) == "OK"  # awake: the next data-ready pulses
    recorder.wait_for("a data-ready after waking", lambda fed: len(fed) > used)
    assert board.write(MPU, 0x6B, 0x41) == "OK"  # asleep again: the last pulse has ended
    assert board.int_pin() == 0
    assert board.read(MPU, 0x3A, 1) == [0x01]


# --------------------------------------------------------------------------- AK8963


def test_ak8963_appears_only_with_bypass_and_without_i2c_master(start, board_of) -> None:
    board = board_of(start()[0])
    assert board.cmd("R c 0 1") == "NACK A"
    assert board.write(MPU, 0x37, 0x02) == "OK"
    assert board.read(AK, 0x00, 1) == [0x48]
    assert board.write(MPU, 0x6A, 0x20) == "OK"  # USER_CTRL I2C_MST_EN takes the aux bus
    assert board.cmd("R c 0 1") == "NACK A"
    assert board.write(MPU, 0x6A, 0x00) == "OK"
    assert board.read(AK, 0x00, 1) == [0x48]


def test_ak8963_fuse_rom_holds_asa_only_in_fuse_mode(start, board_of) -> None:
    board = board_of(start(asa=(176, 177, 165))[0])
    assert board.write(MPU, 0x37, 0x02) == "OK"
    assert board.read(AK, 0x10, 3) == [0, 0, 0]  # power-down: fuse ROM not readable
    assert board.write(AK, 0x0A, 0x0F) == "OK"
    assert board.read(AK, 0x10, 3) == [176, 177, 165]
    assert board.write(AK, 0x0A, 0x00) == "OK"
    assert board.read(AK, 0x0A, 1) == [0x00]


def _mag_words(b: list[int]) -> tuple[int, ...]:
    words = [b[1 + 2 * k] | (b[2 + 2 * k] << 8) for k in range(3)]  # after ST1, little-endian
    return tuple(w - 0x10000 if w & 0x8000 else w for w in words)


def test_ak8963_continuous_mode_drdy_dor_and_data(start, board_of) -> None:
    harness, recorder = start()
    board = board_of(harness)
    _set_200hz(board)
    assert board.write(MPU, 0x37, 0x02) == "OK"
    assert board.write(AK, 0x0A, 0x16) == "OK"  # 16-bit, 100 Hz
    recorder.wait_for(  # several measurements, none read
        "4 AK8963 measurements", lambda fed: sum(f.request.mag_ticks > 0 for f in fed) >= 4
    )
    assert board.write(AK, 0x0A, 0x10) == "OK"  # power-down: no more measurements
    block = board.read(AK, 0x02, 8)  # ST1, HXL..HZH, ST2
    assert block[0] == 0x03  # DRDY | DOR (measurements were skipped)
    assert block[7] == 0x10  # ST2: BITM (16-bit), no overflow
    mx, my, mz = _mag_words(block)
    measured = recorder.get(mx)
    assert measured.request.mag_ticks > 0 and (mx, my, mz) == measured.raw.mag
    fed = recorder.by_index()
    later = [f for f in fed.values() if f.request.index > mx and f.request.mag_ticks]
    assert later == []  # the registers hold the latest measurement
    assert board.read(AK, 0x02, 1) == [0x00]  # read through ST2: DRDY and DOR cleared
    # 100 Hz on the simulated clock: a measurement with every second 200 Hz sample.
    ticks = [f.request.time_s for f in fed.values() if f.request.mag_ticks]
    assert len(ticks) >= 4
    gaps = [b - a for a, b in itertools.pairwise(ticks)]
    assert gaps == pytest.approx([0.010] * len(gaps), abs=1e-9)


def test_ak8963_single_measurement(start, board_of) -> None:
    harness, recorder = start()
    board = board_of(harness)
    assert board.write(MPU, 0x37, 0x02) == "OK"
    assert board.write(AK, 0x0A, 0x11) == "OK"  # 16-bit single measurement
    recorder.wait_for("the measurement", lambda fed: any(f.request.mag_ticks for f in fed))
    wait_sim_time(harness, 0.02)  # and no second one
    assert board.read(AK, 0x0A, 1) == [0x10]  # back in power-down by itself
    block = board.read(AK, 0x02, 8)
    assert block[0] == 0x01  # one measurement: DRDY without DOR
    ticked = [f for f in recorder.snapshot() if f.request.mag_ticks]
    assert len(ticked) == 1 and _mag_words(block) == ticked[0].raw.mag
    assert board.read(AK, 0x02, 1) == [0x00]


def test_ak8963_14_bit_mode_and_overflow(start, board_of) -> None:
    def overflowing(req: SensorRequest) -> tuple[RawSample, None]:
        raw, _ = _encoded(req)
        return RawSample(
            accel=raw.accel,
            gyro=raw.gyro,
            mag=(4 * 25 + 1, -4 * 30 - 1, 4002),
            temperature=raw.temperature,
            mag_status=int(MagStatus.NEW | MagStatus.OVERFLOW),
        ), None

    harness, recorder = start(provider=overflowing)
    board = board_of(harness)
    assert board.write(MPU, 0x37, 0x02) == "OK"
    assert board.write(AK, 0x0A, 0x06) == "OK"  # 14-bit, 100 Hz
    recorder.wait_for("a measurement", lambda fed: any(f.request.mag_ticks for f in fed))
    block = board.read(AK, 0x02, 8)
    assert block[0] & 0x01
    assert _mag_words(block) == (25, -30, 1001)  # 16-bit counts / 4, rounded
    assert block[7] == 0x08  # ST2: HOFL, BITM clear in 14-bit mode


def test_ak8963_soft_reset_powers_down(start, board_of) -> None:
    harness, recorder = start()
    board = board_of(harness)
    assert board.write(MPU, 0x37, 0x02) == "OK"
    assert board.write(AK, 0x0A, 0x16) == "OK"
    assert board.write(AK, 0x0B, 0x01) == "OK"  # CNTL2 SRST
    assert board.read(AK, 0x0A, 1) == [0x00]
    wait_sim_time(harness, 0.03)  # three periods of continuous mode 2
    assert board.read(AK, 0x02, 1) == [0x00]  # no measurement in power-down
    assert not any(f.request.mag_ticks for f in recorder.snapshot())


# --------------------------------------------------------------------------- faults, feed, pacing


def test_nack_fault_and_recovery(start, board_of) -> None:
    harness, _ = start()
    board = board_of(harness)
    assert board.write(MPU, 0x37, 0x02) == "OK"
    harness.set_fault(NACK_MPU | NACK_MAG)
    assert board.cmd("R 68 75 1") == "NACK A"
    assert board.cmd("R c 0 1") == "NACK A"
    harness.set_fault(NACK_MAG)
    assert board.read(MPU, 0x75, 1) == [0x71]
    assert board.cmd("R c 0 1") == "NACK A"
    harness.set_fault(0)
    assert board.read(AK, 0x00, 1) == [0x48]
    assert harness.harness_stats()["i2c_nacks"] == 3


def test_signals_toggle_the_fault_for_manual_use(start, board_of) -> None:
    harness, _ = start()
    board = board_of(harness)
    assert harness.pid is not None

    def who_am_i_until(reply: str) -> None:
        deadline = time.monotonic() + TIMEOUT_S
        while board.cmd("R 68 75 1") != reply:
            assert time.monotonic() < deadline, f"never got {reply!r}"

    os.kill(harness.pid, signal.SIGUSR1)
    who_am_i_until("NACK A")
    os.kill(harness.pid, signal.SIGUSR2)
    who_am_i_until("OK 71")


def test_fault_mask_at_start(start, board_of) -> None:
    board = board_of(start(fault_mask=NACK_MPU)[0])
    assert board.cmd("R 68 75 1") == "NACK A"


def test_harness_stops_when_the_provider_falls_silent(start) -> None:
    release = threading.Event()

    def stalls(req: SensorRequest) -> tuple[RawSample, None]:
        if req.index == 30:
            release.wait(TIMEOUT_S)  # silent until the harness has given up
        return _encoded(req)

    harness, recorder = start(provider=stalls, data_timeout_s=1.0)
    deadline = time.monotonic() + TIMEOUT_S
    try:
        while harness.running:  # the harness gives up while the provider is still silent
            assert time.monotonic() < deadline, "the harness kept waiting for the record"
            time.sleep(0.01)
    finally:
        release.set()
    assert harness.wait(TIMEOUT_S) == 4  # and the released feed reads its last lines
    assert harness.counters.exit_reason == "no-data"
    assert "no record for sample 30" in harness.stderr_tail()
    assert [f.request.index for f in recorder.snapshot()] == list(range(30))


def test_paced_simulated_time_never_runs_ahead_of_real_time(start) -> None:
    harness, _ = start()
    seen = [harness.harness_stats()["sim_ns"]]
    deadline = time.monotonic() + TIMEOUT_S
    while seen[-1] < 300_000_000:
        assert time.monotonic() < deadline, f"simulated time stuck at {seen[-1]} ns"
        stats = harness.harness_stats()
        # Simulated time t is reached at epoch + t on the clock at the earliest; one 200 us
        # slice (and the 100 us the pacing tolerates) may run before the harness checks.
        assert stats["sim_ns"] * 1e-9 <= time.monotonic() - harness.epoch_s + 0.001
        seen.append(stats["sim_ns"])
        time.sleep(0.02)
    assert seen == sorted(seen)
    assert stats["host_waits"] == 0


def test_unpaced_simulated_time_never_waits_for_the_clock(start) -> None:
    harness, _ = start(realtime=False)
    stats = wait_sim_time(harness, 0.3)
    assert stats["sleeps"] == 0 and stats["lags"] == 0


def test_unpaced_waits_for_a_slow_host_instead_of_losing_output(start, board_of) -> None:
    """Lock-step: a host that stops reading stops simulated time; nothing is dropped."""
    harness, _ = start(realtime=False)
    board = board_of(harness)
    # 3060 lines of 44 bytes, more than the pty and the harness's ring hold; 60 bytes of
    # commands, which testfw's 63-byte receive buffer takes at once.
    polls, per_poll = 12, 0xFF
    board.serial.write(f"P {per_poll:x}\n".encode() * polls)
    deadline = time.monotonic() + TIMEOUT_S
    while (stats := harness.harness_stats())["host_waits"] == 0:
        assert time.monotonic() < deadline, f"the harness never waited for the host: {stats}"
        time.sleep(0.01)
    time.sleep(0.2)  # the host still does not read: simulated time stands still
    assert harness.harness_stats()["sim_ns"] == stats["sim_ns"]
    lines = [board.serial.readline() for _ in range(polls * per_poll)]
    assert all(line.startswith(b"S ") and len(line) == 44 for line in lines), lines[-3:]
    stats = harness.harness_stats()
    assert stats["dropped_full"] == 0 and stats["host_waits"] >= 1


def test_duration_ends_the_run_after_that_much_simulated_time(start) -> None:
    harness, recorder = start(realtime=False, duration_s=0.25)
    assert harness.wait(TIMEOUT_S) == 0
    assert harness.counters.exit_reason == "duration"
    last = recorder.snapshot()[-1].request.time_s
    assert 0.24 <= last <= 0.25


def test_a_file_that_is_not_an_avr_elf_is_refused_with_the_reason(
    paths: FirmwarePaths, tmp_path: Path
) -> None:
    bogus = tmp_path / "firmware.elf"
    bogus.write_text("not an ELF\n")
    harness = HarnessProcess(HarnessSettings(str(paths.harness), str(bogus)), _encoded)
    with pytest.raises(SourceError, match="not a readable AVR ELF"):
        harness.start()


# --------------------------------------------------------------------------- locating files


def test_a_folder_that_is_not_a_checkout_says_how_to_point_at_one(
    tmp_path: Path, monkeypatch
) -> None:
    monkeypatch.delenv(ENV_REPO, raising=False)
    with pytest.raises(SourceError, match=ENV_REPO):
        FirmwareSim(FirmwareSimSettings(repo_dir=str(tmp_path))).start()


def test_missing_build_says_how_to_build(tmp_path: Path, monkeypatch) -> None:
    (tmp_path / "firmware" / "sim").mkdir(parents=True)
    (tmp_path / "firmware" / "Makefile").write_text("all:\n")
    (tmp_path / "firmware" / "sim" / "Makefile").write_text("all:\n")
    monkeypatch.setenv(ENV_REPO, str(tmp_path))
    with pytest.raises(SourceError) as err:
        FirmwareSim().start()
    message = str(err.value)
    assert BUILD_COMMAND in message
    assert f"make -C {tmp_path.resolve() / 'firmware'}" in message
    assert "imu_sim" in message and "imu_bridge.elf" in message
