"""The real firmware in simavr: imu_bridge.elf runs unmodified against a virtual MPU-9250.

``firmware/sim/build/imu_sim`` (built by ``make -C firmware/sim``) runs the firmware ELF on a
simulated ATmega328P, puts its UART0 on a pseudo-terminal and answers its I2C traffic with a
register-level MPU-9250 + AK8963. The readings come from this module: for every sample the
virtual MPU-9250 will produce, the harness asks (time, dt, magnetometer due, ranges) and the
same scenario and sensor model the built-in simulator uses (``bridge.sim``) answer with raw
counts. The bridge then opens ``port`` with an ordinary ``SerialSource``, as it would a Nano.

- ``HarnessProcess`` runs the harness for any ELF and any ``provider`` (the harness's own tests
  use a test firmware and deterministic values).
- ``FirmwareSim`` is the launcher ``imu-bridge run --sim firmware`` uses, with the same shape as
  ``SimulatedArduino``: ``start()``, ``port``, ``stop()``, ``truth_sink(t_wall, truth)``.

Time: simulated time is paced to real time (``realtime=True``): it never runs ahead of the
clock, and when the machine (or the provider) is slow it falls behind and catches up, re-anchoring
after 0.25 s. The harness reports the CLOCK_MONOTONIC instant of simulated time 0 (``START``,
``ANCHOR``), so the instant of sample k on ``clock`` is ``anchor + t_k`` (plus the fixed offset
between ``clock`` and ``time.monotonic``): the truth of a sample is stamped with the time its
data-ready happened in the simulated world, as the firmware's ``micros()`` sees it. With
``realtime=False`` the simulation runs as fast as it can and these stamps run ahead of the clock,
as the built-in simulator's do. If the provider is late the harness waits for it (simulated time
stands still); after ``data_timeout_s`` without a record it gives up and exits.

Finding the files: ``bridge.sim.firmware_build`` (a checkout, or the sources installed with the
package and built by ``imu-bridge firmware build``).
"""

from __future__ import annotations

import collections
import contextlib
import errno
import logging
import os
import struct
import subprocess
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from bridge import rotations
from bridge.records import MagStatus, RawSample
from bridge.sim.firmware_build import BUILD_COMMAND, check_built, firmware_paths
from bridge.sim.motion import TruthState
from bridge.sim.scenarios import Scenario, create_scenario
from bridge.sim.sensor import DEFAULT_DEVICE_ERRORS, DEFAULT_SIM_INFO, Mpu9250Model, SensorErrors
from bridge.sources.base import SourceError

log = logging.getLogger(__name__)

NACK_MPU = 0x01
"""Fault mask bit: the MPU-9250 stops acknowledging its address."""
NACK_MAG = 0x02
"""Fault mask bit: the AK8963 stops acknowledging its address."""

_RECORD = struct.Struct("<cI10hB")
_START_TIMEOUT_S = 5.0
_STOP_TIMEOUT_S = 3.0
_CONTROL_TIMEOUT_S = 2.0
_READ_CHUNK = 65536
_STDERR_KEEP = 40


# --------------------------------------------------------------------------- the harness


@dataclass(frozen=True, slots=True)
class SensorRequest:
    """What the harness needs for one virtual MPU-9250 sample.

    ``time_s`` is simulated time since the harness started (it keeps running across MCU
    resets); ``dt_s`` the time since the previous sample; ``mag_ticks`` the AK8963 measurements
    completing with this sample (0 or 1, more when the sample rate is below 100 Hz); ranges and
    DLPF as configured in the registers; ``mag_16bit`` the AK8963 output width (the record
    always carries 16-bit counts; the harness divides by 4 for 14-bit output).
    """

    index: int
    time_s: float
    dt_s: float
    mag_ticks: int
    gyro_fs_code: int
    accel_fs_code: int
    dlpf_cfg: int
    mag_16bit: bool


@dataclass(frozen=True, slots=True)
class FedSample:
    """A record the firmware got: the request, the counts put in the registers, the truth
    behind them (None when the provider has none) and the sample instant on the clock."""

    request: SensorRequest
    raw: RawSample
    truth: TruthState | None
    t_wall_s: float


Provider = Callable[[SensorRequest], tuple[RawSample, TruthState | None]]
"""Answers one request with the counts (accel/gyro in MPU axes, mag in AK8963 axes, 16-bit;
``mag_status`` OVERFLOW marks an overflowed magnetometer reading) and optionally the truth."""


@dataclass(frozen=True)
class HarnessSettings:
    """How to run ``imu_sim``; see ``firmware/sim/README.md`` for the options behind these.

    ``realtime`` paces simulated time to the clock; ``reset_on_open`` resets the MCU when a host
    opens the pty (DTR on a Nano); ``duration_s`` stops after that much simulated time;
    ``asa`` the AK8963 fuse-ROM bytes; ``lookahead_ms`` how far ahead requests are made;
    ``fault_mask`` devices that do not answer from the start (NACK_MPU | NACK_MAG).
    """

    harness: str
    firmware_elf: str
    realtime: bool = True
    reset_on_open: bool = True
    link_path: str | None = None
    who_am_i: int = 0x71
    asa: tuple[int, int, int] = (128, 128, 128)
    duration_s: float | None = None
    lookahead_ms: float = 20.0
    data_timeout_s: float = 10.0
    fault_mask: int = 0
    int_pin: str = "D2"
    extra_args: tuple[str, ...] = ()

    def command(self) -> list[str]:
        cmd = [
            self.harness,
            "--who-am-i",
            str(self.who_am_i),
            "--asa",
            ",".join(str(a) for a in self.asa),
            "--lookahead-ms",
            str(self.lookahead_ms),
            "--data-timeout-ms",
            str(max(1, round(self.data_timeout_s * 1000))),
            "--fault",
            str(self.fault_mask),
            "--int-pin",
            self.int_pin,
        ]
        if not self.realtime:
            cmd.append("--fast")
        if self.reset_on_open:
            cmd.append("--reset-on-open")
        if self.link_path:
            cmd += ["--link", self.link_path]
        if self.duration_s is not None:
            cmd += ["--duration-s", repr(float(self.duration_s))]
        return [*cmd, *self.extra_args, self.firmware_elf]


@dataclass(slots=True)
class HarnessCounters:
    """What the driving side saw, since ``start()``."""

    requests: int = 0
    records_sent: int = 0
    used: int = 0
    cancelled: int = 0
    mcu_resets: int = 0
    host_opens: int = 0
    re_anchors: int = 0
    last_stats: dict[str, int] = field(default_factory=dict)
    exit_code: int | None = None
    exit_reason: str = ""


def _int16(v: int) -> int:
    return max(-32768, min(32767, int(v)))


class HarnessProcess:
    """Runs ``imu_sim`` and feeds it; ``on_use`` is called (from the reader thread) for every
    sample the virtual MPU-9250 put into its registers, in order."""

    def __init__(
        self,
        settings: HarnessSettings,
        provider: Provider,
        on_use: Callable[[FedSample], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._settings = settings
        self._provider = provider
        self._on_use = on_use
        self._clock = clock
        self._proc: subprocess.Popen[bytes] | None = None
        self._reader: threading.Thread | None = None
        self._err_reader: threading.Thread | None = None
        self._write_lock = threading.Lock()
        self._pending: dict[int, tuple[SensorRequest, RawSample, TruthState | None]] = {}
        self._counters = HarnessCounters()
        self._port = ""
        self._anchor_s = 0.0
        self._clock_offset_s = 0.0
        self._started = threading.Event()
        self._stats_event = threading.Event()
        self._fault_event = threading.Event()
        self._reset_event = threading.Event()
        self._exited = threading.Event()
        self._stderr: collections.deque[str] = collections.deque(maxlen=_STDERR_KEEP)
        self._failure: str | None = None

    # ------------------------------------------------------------------ control

    @property
    def settings(self) -> HarnessSettings:
        return self._settings

    @property
    def port(self) -> str:
        """The pty a host opens: ``link_path`` if set, else the pty slave."""
        return self._settings.link_path or self._port

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    @property
    def pid(self) -> int | None:
        """The harness process id (SIGUSR1 / SIGUSR2 set the fault mask to 3 / 0)."""
        return self._proc.pid if self._proc is not None else None

    @property
    def counters(self) -> HarnessCounters:
        return self._counters

    @property
    def failure(self) -> str | None:
        """Why the harness stopped on its own (bad provider, no data, firmware crash)."""
        return self._failure

    def stderr_tail(self) -> str:
        return "\n".join(self._stderr)

    def start(self) -> None:
        """Start the harness; returns once its pty exists. SourceError when it cannot run."""
        if self._proc is not None:
            raise SourceError("the firmware simulation is already running")
        for what, path in (
            ("simulation harness", self._settings.harness),
            ("firmware", self._settings.firmware_elf),
        ):
            if not Path(path).is_file():
                raise SourceError(
                    f"the {what} {path} does not exist; build it with `{BUILD_COMMAND}`"
                )
        self._clock_offset_s = self._clock() - time.monotonic()
        try:
            self._proc = subprocess.Popen(
                self._settings.command(),
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                bufsize=0,
            )
        except OSError as exc:
            raise SourceError(f"cannot start {self._settings.harness}: {exc}") from exc
        self._reader = threading.Thread(target=self._read_stdout, name="imu-sim-feed", daemon=True)
        self._err_reader = threading.Thread(
            target=self._read_stderr, name="imu-sim-log", daemon=True
        )
        self._reader.start()
        self._err_reader.start()
        if not self._started.wait(_START_TIMEOUT_S) or not self._port:
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._proc.wait(1.0)
            self._err_reader.join(1.0)
            self.stop()
            raise SourceError(
                f"the firmware simulation did not start within {_START_TIMEOUT_S:.0f} s"
                + (f":\n{self.stderr_tail()}" if self._stderr else "")
            )
        log.info("firmware simulation: %s on %s", self._settings.firmware_elf, self.port)

    def stop(self) -> None:
        """Ask the harness to quit, then make sure it did; idempotent."""
        if self._proc is None:
            return
        with contextlib.suppress(SourceError, OSError):
            self._send(b"Q")
        proc, self._proc = self._proc, None
        try:
            proc.wait(_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.terminate()
            try:
                proc.wait(_STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if proc.stdin is not None:
            with contextlib.suppress(OSError):
                proc.stdin.close()
        for thread in (self._reader, self._err_reader):
            if thread is not None:
                thread.join(_STOP_TIMEOUT_S)
        for pipe in (proc.stdout, proc.stderr):
            if pipe is not None:
                pipe.close()

    def wait(self, timeout_s: float) -> int | None:
        """Wait for the harness to exit by itself (``duration_s``); its exit code or None."""
        proc = self._proc
        if proc is None:
            return self._counters.exit_code
        try:
            code = proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None
        if self._reader is not None:
            self._reader.join(_STOP_TIMEOUT_S)
        return code

    def set_fault(self, mask: int) -> None:
        """Make devices stop answering on the bus (NACK_MPU, NACK_MAG) or, with 0, answer again.
        Returns once the harness applied it."""
        if not 0 <= mask <= 0xFF:
            raise ValueError(f"fault mask must be a byte, got {mask}")
        self._fault_event.clear()
        self._send(bytes((ord("F"), mask)))
        self._wait_for(self._fault_event, "apply the fault mask")

    def reset_mcu(self) -> None:
        """Reset the simulated MCU (as DTR or the reset button would); returns once done."""
        self._reset_event.clear()
        self._send(b"R")
        self._wait_for(self._reset_event, "reset the MCU")

    def harness_stats(self) -> dict[str, int]:
        """The harness's counters (simulated time, samples, I2C, pty bytes ...)."""
        self._stats_event.clear()
        self._send(b"S")
        self._wait_for(self._stats_event, "report its counters")
        return dict(self._counters.last_stats)

    def _wait_for(self, event: threading.Event, what: str) -> None:
        if not event.wait(_CONTROL_TIMEOUT_S):
            raise SourceError(
                f"the firmware simulation did not {what} within {_CONTROL_TIMEOUT_S} s"
            )

    def _send(self, data: bytes) -> None:
        proc = self._proc
        if proc is None or proc.stdin is None:
            raise SourceError("the firmware simulation is not running")
        view = memoryview(data)
        with self._write_lock:
            try:
                while view:
                    view = view[os.write(proc.stdin.fileno(), view) :]
            except (OSError, ValueError) as exc:
                raise SourceError("the firmware simulation has exited") from exc

    # ------------------------------------------------------------------ feed (reader thread)

    def _read_stdout(self) -> None:
        proc = self._proc
        assert proc is not None and proc.stdout is not None
        fd = proc.stdout.fileno()
        partial = b""
        try:
            while True:
                try:
                    chunk = os.read(fd, _READ_CHUNK)
                except OSError as exc:
                    if exc.errno == errno.EINTR:
                        continue
                    break
                if not chunk:
                    break
                lines = (partial + chunk).split(b"\n")
                partial = lines.pop()
                out = bytearray()
                for line in lines:
                    self._handle_line(line.decode("ascii", "replace"), out)
                if out:
                    self._send_records(bytes(out))
        except Exception as exc:
            self._failure = f"feeding the firmware simulation failed: {exc!r}"
            log.exception("firmware simulation feed failed")
            with contextlib.suppress(SourceError, OSError):
                self._send(b"Q")
        finally:
            self._started.set()
            self._exited.set()

    def _send_records(self, data: bytes) -> None:
        try:
            self._send(data)
        except SourceError:
            return  # the harness exited; its EXIT line (or none) says why
        self._counters.records_sent += len(data) // _RECORD.size

    def _handle_line(self, line: str, out: bytearray) -> None:
        parts = line.split()
        if not parts:
            return
        kind = parts[0]
        c = self._counters
        if kind == "REQ":
            req = SensorRequest(
                index=int(parts[1]),
                time_s=int(parts[2]) * 1e-9,
                dt_s=int(parts[3]) * 1e-9,
                mag_ticks=int(parts[4]),
                gyro_fs_code=int(parts[5]),
                accel_fs_code=int(parts[6]),
                dlpf_cfg=int(parts[7]),
                mag_16bit=parts[8] == "1",
            )
            c.requests += 1
            raw, truth = self._provider(req)
            self._pending[req.index] = (req, raw, truth)
            out += _RECORD.pack(
                b"D",
                req.index,
                *(_int16(v) for v in raw.accel),
                _int16(raw.temperature or 0),
                *(_int16(v) for v in raw.gyro),
                *(_int16(v) for v in raw.mag),
                1 if raw.mag_status & MagStatus.OVERFLOW else 0,
            )
        elif kind == "USE":
            entry = self._pending.pop(int(parts[1]), None)
            if entry is None:
                log.warning("firmware simulation used sample %s it never asked for", parts[1])
                return
            c.used += 1
            req, raw, truth = entry
            if self._on_use is not None:
                t_wall = self._anchor_s + req.time_s + self._clock_offset_s
                self._on_use(FedSample(req, raw, truth, t_wall))
        elif kind == "CANCEL":
            first = int(parts[1])
            for index in [i for i in self._pending if i >= first]:
                del self._pending[index]
                c.cancelled += 1
        elif kind in ("START", "ANCHOR"):
            self._anchor_s = int(parts[1]) * 1e-9
            if kind == "ANCHOR":
                c.re_anchors += 1
                log.debug("firmware simulation fell behind real time and resumed from now")
        elif kind == "PTY":
            self._port = parts[1]
            self._started.set()
        elif kind == "HOST":
            if parts[1] == "1":
                c.host_opens += 1
        elif kind == "RESET":
            c.mcu_resets += 1
            self._reset_event.set()
        elif kind == "FAULT":
            self._fault_event.set()
        elif kind == "STATS":
            c.last_stats = {
                key: int(value) for key, _, value in (p.partition("=") for p in parts[1:])
            }
            self._stats_event.set()
        elif kind == "EXIT":
            c.exit_code = int(parts[1])
            c.exit_reason = " ".join(parts[2:])
            if c.exit_code != 0:
                self._failure = (
                    f"the firmware simulation stopped ({c.exit_reason}, exit {c.exit_code})"
                    + (f": {self._stderr[-1]}" if self._stderr else "")
                )
                log.error("%s", self._failure)
        else:
            log.debug("firmware simulation: %s", line)

    def _read_stderr(self) -> None:
        proc = self._proc
        assert proc is not None and proc.stderr is not None
        for raw_line in proc.stderr:
            text = raw_line.decode("utf-8", "replace").rstrip()
            if not text:
                continue
            self._stderr.append(text)
            if text.startswith("imu_sim:"):
                log.warning("%s", text)
            else:
                log.debug("%s", text)


# --------------------------------------------------------------------------- the launcher


@dataclass(frozen=True)
class FirmwareSimSettings:
    """The firmware simulation as ``imu-bridge run --sim firmware`` uses it.

    ``scenario`` and ``seed`` as for the built-in simulator (same motion, same sensor model, same
    noise for the same seed). ``repo_dir``: the checkout (see the module docstring);
    ``firmware_elf``/``harness`` override the built files. ``history``: how many fed samples
    ``fed_samples()`` keeps (for tests and benchmarks).
    """

    scenario: str = "tumble"
    seed: int = 0
    realtime: bool = True
    link_path: str | None = None
    reset_on_open: bool = True
    repo_dir: str | None = None
    firmware_elf: str | None = None
    harness: str | None = None
    errors: SensorErrors = DEFAULT_DEVICE_ERRORS
    board_orientation: str | int = rotations.DEFAULT_BOARD_ORIENTATION
    duration_s: float | None = None
    data_timeout_s: float = 10.0
    history: int = 10000


DEFAULT_FIRMWARE_SIM = FirmwareSimSettings()


class ModelProvider:
    """Answers harness requests from a scenario and an ``Mpu9250Model``: the same chain of
    motion and sensor errors as ``SimulatedImu``, sampled at the instants the firmware's
    configuration makes the virtual MPU-9250 produce."""

    def __init__(self, scenario: Scenario, model: Mpu9250Model) -> None:
        self._scenario = scenario
        self._model = model
        self._ranges = (model.info.gyro_fs_code, model.info.accel_fs_code, model.info.dlpf_cfg)

    @property
    def model(self) -> Mpu9250Model:
        return self._model

    def __call__(self, req: SensorRequest) -> tuple[RawSample, TruthState]:
        ranges = (req.gyro_fs_code, req.accel_fs_code, req.dlpf_cfg)
        if ranges != self._ranges:
            self._model.set_ranges(*ranges)
            self._ranges = ranges
        truth = self._scenario.truth(req.time_s)
        raw = self._model.sample(truth, req.dt_s, req.mag_ticks > 0)
        return raw, truth


class FirmwareSim:
    """``start()`` it, open ``port`` with a ``SerialSource``, ``stop()`` it.

    ``truth_sink(t_wall, truth)`` is called from the feeder thread for every sample the virtual
    MPU-9250 produced, with ``t_wall`` its data-ready instant on ``clock``.
    """

    def __init__(
        self,
        settings: FirmwareSimSettings = DEFAULT_FIRMWARE_SIM,
        truth_sink: Callable[[float, TruthState], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._settings = settings
        self._truth_sink = truth_sink
        self._clock = clock
        self._history: collections.deque[FedSample] = collections.deque(maxlen=settings.history)
        self._history_lock = threading.Lock()
        self._harness: HarnessProcess | None = None
        self._provider: ModelProvider | None = None

    @property
    def settings(self) -> FirmwareSimSettings:
        return self._settings

    @property
    def port(self) -> str:
        return self._harness.port if self._harness is not None else ""

    @property
    def running(self) -> bool:
        return self._harness is not None and self._harness.running

    @property
    def harness(self) -> HarnessProcess:
        if self._harness is None:
            raise SourceError("the firmware simulation is not started")
        return self._harness

    @property
    def model(self) -> Mpu9250Model:
        if self._provider is None:
            raise SourceError("the firmware simulation is not started")
        return self._provider.model

    def start(self) -> None:
        """Locate the built harness and firmware, start them; SourceError saying how to build
        them when they are missing."""
        if self._harness is not None:
            raise SourceError("the firmware simulation is already started")
        s = self._settings
        if s.harness and s.firmware_elf:
            harness, elf = Path(s.harness), Path(s.firmware_elf)
        else:
            paths = firmware_paths(s.repo_dir)
            elf = Path(s.firmware_elf) if s.firmware_elf else paths.firmware_elf
            harness = Path(s.harness) if s.harness else paths.harness
            if s.harness:
                paths = replace(paths, sim_build=harness.parent)
            check_built(paths, elf)
        info = DEFAULT_SIM_INFO
        model = Mpu9250Model(
            errors=s.errors, info=info, board_orientation=s.board_orientation, seed=s.seed
        )
        self._provider = ModelProvider(create_scenario(s.scenario, s.seed), model)
        self._harness = HarnessProcess(
            HarnessSettings(
                harness=str(harness),
                firmware_elf=str(elf),
                realtime=s.realtime,
                reset_on_open=s.reset_on_open,
                link_path=s.link_path,
                who_am_i=info.who_am_i,
                asa=info.asa,
                duration_s=s.duration_s,
                data_timeout_s=s.data_timeout_s,
            ),
            self._provider,
            on_use=self._used,
            clock=self._clock,
        )
        try:
            self._harness.start()
        except SourceError:
            self._harness = None
            raise

    def stop(self) -> None:
        harness, self._harness = self._harness, None
        if harness is not None:
            harness.stop()

    def set_fault(self, mpu: bool = True, mag: bool = True) -> None:
        """Make the MPU-9250 and/or the AK8963 stop answering; ``set_fault(False, False)`` heals."""
        self.harness.set_fault((NACK_MPU if mpu else 0) | (NACK_MAG if mag else 0))

    def reset_mcu(self) -> None:
        self.harness.reset_mcu()

    def fed_samples(self) -> list[FedSample]:
        """The most recent samples the firmware could read, oldest first."""
        with self._history_lock:
            return list(self._history)

    def __enter__(self) -> FirmwareSim:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _used(self, fed: FedSample) -> None:
        with self._history_lock:
            self._history.append(fed)
        if self._truth_sink is not None and fed.truth is not None:
            self._truth_sink(fed.t_wall_s, fed.truth)
