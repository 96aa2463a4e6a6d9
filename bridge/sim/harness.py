"""Running the simavr harness (``firmware/sim/build/imu_sim``) and feeding it sensor records.

``HarnessProcess`` starts the harness for any firmware ELF, answers its requests for sensor
samples with a ``Provider`` (counts for one virtual MPU-9250 sample, and the truth behind them),
and reports every sample the virtual sensor put into its registers (``on_use``). The harness's
stdin/stdout protocol is specified in ``firmware/sim/README.md``. ``bridge.sim.firmware`` builds
the launcher ``imu-bridge run --sim firmware`` uses on top of it; the harness's own tests use it
with a test firmware and deterministic values.

Time: see ``bridge.sim.firmware``; ``epoch_s`` is the clock's reading at simulated time 0.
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
from dataclasses import dataclass, field
from pathlib import Path

from bridge.records import MagStatus, RawSample
from bridge.sim.firmware_build import BUILD_COMMAND
from bridge.sim.motion import TruthState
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
    behind them (None when the provider has none) and ``t_wall_s``, the sample instant on the
    clock: ``epoch + request.time_s`` (see the module docstring)."""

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

    ``realtime`` paces simulated time to the clock (False: lock-step, as fast as the machine,
    the provider and the host allow); ``reset_on_open`` resets the MCU when a host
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
    """Times the paced harness fell more than 0.25 s behind real time and stopped catching up
    (sample stamps do not move; see the module docstring)."""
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
        self._epoch_s = 0.0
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
    def epoch_s(self) -> float:
        """The instant of simulated time 0 on ``clock`` (s; the harness's ``START``). Sample
        ``k`` is stamped ``epoch_s + t_k``; paced, simulated time ``t`` is never reached before
        ``epoch_s + t`` on the clock."""
        return self._epoch_s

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
        """Wait for the harness to exit by itself (``duration_s``, a failure); its exit code or
        None. Its last output (``counters``, ``stderr_tail()``) has been read when this returns,
        unless the provider still holds up the feed."""
        proc = self._proc
        if proc is None:
            return self._counters.exit_code
        try:
            code = proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None
        for thread in (self._reader, self._err_reader):
            if thread is not None:
                thread.join(_STOP_TIMEOUT_S)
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
                for line in lines:
                    self._handle_line(line.decode("ascii", "replace"))
        except Exception as exc:
            self._failure = f"feeding the firmware simulation failed: {exc!r}"
            log.exception("firmware simulation feed failed")
            with contextlib.suppress(SourceError, OSError):
                self._send(b"Q")
        finally:
            self._started.set()
            self._exited.set()

    def _send_record(self, record: bytes) -> None:
        """Send one record at once: holding it back for the requests read with it would make
        the harness wait for it whenever a later request takes the provider long."""
        try:
            self._send(record)
        except SourceError:
            return  # the harness exited; its EXIT line (or none) says why
        self._counters.records_sent += 1

    def _handle_line(self, line: str) -> None:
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
            self._send_record(
                _RECORD.pack(
                    b"D",
                    req.index,
                    *(_int16(v) for v in raw.accel),
                    _int16(raw.temperature or 0),
                    *(_int16(v) for v in raw.gyro),
                    *(_int16(v) for v in raw.mag),
                    1 if raw.mag_status & MagStatus.OVERFLOW else 0,
                )
            )
        elif kind == "USE":
            entry = self._pending.pop(int(parts[1]), None)
            if entry is None:
                log.warning("firmware simulation used sample %s it never asked for", parts[1])
                return
            c.used += 1
            req, raw, truth = entry
            if self._on_use is not None:
                t_wall = self._epoch_s + req.time_s
                self._on_use(FedSample(req, raw, truth, t_wall))
        elif kind == "CANCEL":
            first = int(parts[1])
            for index in [i for i in self._pending if i >= first]:
                del self._pending[index]
                c.cancelled += 1
        elif kind == "START":
            self._epoch_s = int(parts[1]) * 1e-9 + self._clock_offset_s
        elif kind == "ANCHOR":
            # The pacing gave up catching up; the device's clock (and so the stamps) did not
            # jump, so the stamps stay where they are.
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
