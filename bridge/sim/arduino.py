"""The built-in simulated Arduino: firmware behaviour on the far end of a pseudo-terminal.

A thread owns the master side of a pty and acts like the imu_bridge firmware on a Nano: it sends
INFO at boot, then one SAMPLE per data-ready instant (binary COBS packets, or the 2015 report's
text lines), and answers host commands (REQUEST_INFO, SET_RATE, SET_RANGES, SET_FORMAT). The
bridge opens the slave side with an ordinary ``SerialSource``, so the whole serial path, including
reconnects, is exercised without hardware.

Like the real board:

- Opening the port reboots it (``reset_on_open``): a Nano resets when the host asserts DTR, so
  after the host opens the port the firmware boots again after ``boot_delay_s``: sequence numbers
  restart at 0, rate, ranges and format return to their defaults, and INFO is the first packet.
  (The pty has no DTR line; the simulator sees the open as the master's hang-up flag clearing.)
  The boot delay also keeps INFO out of the input flush pyserial performs right after opening.
- Nobody listening means bytes are lost, as on a UART: while no host has the port open nothing
  is written, and in real time, when the host reads too slowly and the pty buffer fills, whole
  packets are dropped and counted rather than the thread blocking.
- ``unplug()`` closes the master (the host's reads then fail: EIO or end-of-file) and removes
  ``link_path``; ``replug()`` opens a fresh pty and points ``link_path`` at it again, so a
  reconnecting ``SerialSource`` finds the device at the same path.

Timing: the board's clock (the ``time_us`` it sends) starts at 0 at each boot. With
``realtime=True`` (the default: a demo a person or a ground station watches) a sample with device
time ``t`` is due at ``boot + t`` on ``clock``. A thread that falls behind (a loaded machine)
sends what is due at once, so no sample is skipped; only past ``_MAX_LAG_S`` behind (a stalled
machine) does it resume pacing from now and count a stall. ``truth_sink(t_wall, truth)`` gets
every sample with ``t_wall = boot + t``, the data-ready instant on the device's own clock: it
never jumps, so the truth stays on the timeline the bridge maps the device's timestamps onto.
With ``realtime=False`` the board runs in lock-step with the host: samples are produced as fast
as the host consumes them (never dropped), ``t_wall`` on the same timeline (ahead of the clock).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import queue
import select
import threading
import time
from collections.abc import Callable

from bridge.protocol import binary as wire
from bridge.protocol import text as text_wire
from bridge.protocol.decoder import FrameDecoder
from bridge.records import DeviceText, HostCommand, HostCommandType
from bridge.sim.arduino_settings import (
    DEFAULT_SIM_ARDUINO,
    FORMATS,
    SimArduinoSettings,
    SimArduinoStats,
)
from bridge.sim.device import (
    MAX_SET_RATE_HZ,
    MIN_SET_RATE_HZ,
    SimulatedImu,
    produced_rate_hz,
)
from bridge.sim.motion import TruthState
from bridge.sim.pty_device import PtyDevice, point_link
from bridge.sim.scenarios import Scenario, create_scenario
from bridge.sim.sensor import Mpu9250Model
from bridge.sources.base import SourceError

log = logging.getLogger(__name__)

_MAX_LAG_S = 1.0
"""Lag behind the due time (s) past which the simulator stops catching up and resumes from now
(a stall): long enough that a loaded machine never gets there, short enough that a suspended one
does not come back to a burst of minutes of samples."""
_DETACHED_POLL_S = 0.005
"""How often the simulator checks whether a host opened the port while nobody has it open."""
_MAX_QUEUED_BYTES = 4096
"""Output backlog (beyond the pty buffer) past which new packets are dropped in real time."""
_FAST_BATCH_BYTES = 1024
"""With realtime=False, samples are generated in batches of about this many wire bytes."""
_READ_CHUNK_BYTES = 4096
_REQUEST_TIMEOUT_S = 2.0
_MAV_SEVERITY_WARNING = 4


class SimulatedArduino:
    """The simulated board; ``start()`` it, open ``port`` with a ``SerialSource``, ``stop()`` it.

    ``truth_sink`` is called from the simulator thread; keep it quick and thread-safe.
    """

    def __init__(
        self,
        settings: SimArduinoSettings = DEFAULT_SIM_ARDUINO,
        truth_sink: Callable[[float, TruthState], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        scenario: Scenario | None = None,
    ) -> None:
        """``scenario``: the motion to simulate, when not the named ``settings.scenario`` (e.g.
        a ``bridge.sim.poses.ControllableMotion`` the simulated operator moves)."""
        if settings.fmt not in FORMATS:
            raise ValueError(
                f"simulator format {settings.fmt!r} unknown; expected one of {FORMATS}"
            )
        if not 0 < settings.rate_hz <= MAX_SET_RATE_HZ:
            raise ValueError(
                f"simulator rate_hz must be in (0, {MAX_SET_RATE_HZ}] Hz, got {settings.rate_hz}"
            )
        if not settings.boot_delay_s >= 0:
            raise ValueError(f"simulator boot_delay_s must be >= 0, got {settings.boot_delay_s}")
        self._settings = settings
        self._truth_sink = truth_sink
        self._clock = clock
        self._scenario: Scenario = (
            scenario if scenario is not None else create_scenario(settings.scenario, settings.seed)
        )
        self._counters = SimArduinoStats()
        self._pty: PtyDevice | None = None
        self._slave_name = ""
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._requests: queue.Queue[tuple[str, threading.Event]] = queue.Queue()
        self._wake_r, self._wake_w = -1, -1
        self._attached = False
        # Firmware state, reset at every boot.
        self._imu: SimulatedImu | None = None
        self._fmt = settings.fmt
        self._boot_at_s: float | None = None
        self._truth_zero_s = 0.0
        """``clock`` reading at device time 0 of this boot: the truth stamps' origin."""
        self._pace_zero_s = 0.0
        """``clock`` reading at which device time 0 is due: the truth origin, moved later by
        each stall."""
        self._decoder = FrameDecoder("binary")
        self._out = bytearray()
        self._master_ready = True
        """Whether the master may have news since the last look: the last wait saw it readable
        (host bytes, or the hang-up of a host that closed the port) or did not watch it. Only
        then are the hang-up flag and the host's bytes read, so an idle wake-up (most of them
        in real time) makes no system call beyond its wait and its write."""

    # ----------------------------------------------------------------- control (caller thread)

    @property
    def settings(self) -> SimArduinoSettings:
        return self._settings

    @property
    def port(self) -> str:
        """The path a ``SerialSource`` should open: ``link_path`` if set, else the pty slave."""
        return self._settings.link_path or self._slave_name

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def stats(self) -> SimArduinoStats:
        return dataclasses.replace(self._counters, host_attached=self._attached)

    def start(self) -> None:
        """Create the pty (and ``link_path``) and start the firmware thread; or SourceError."""
        if self._thread is not None:
            raise SourceError("simulated Arduino already started")
        self._plug()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="sim-arduino", daemon=True)
        self._thread.start()
        log.info("simulated Arduino on %s (%s)", self.port, self._settings.scenario)

    def stop(self) -> None:
        """Stop the thread, close the pty and remove ``link_path``; idempotent."""
        thread, self._thread = self._thread, None
        if thread is not None:
            self._stop.set()
            self._wake()
            thread.join(timeout=_REQUEST_TIMEOUT_S)
            if thread.is_alive():
                log.error("simulated Arduino thread did not stop within %.1f s", _REQUEST_TIMEOUT_S)
        self._unplug()
        for fd in (self._wake_r, self._wake_w):
            if fd >= 0:
                os.close(fd)
        self._wake_r, self._wake_w = -1, -1

    def unplug(self) -> None:
        """Pull the cable: close the master and remove ``link_path``; returns once done."""
        self._request("unplug")

    def replug(self) -> None:
        """Plug back in: a fresh pty at ``link_path``; the board boots again (INFO, seq 0)."""
        self._request("replug")

    def __enter__(self) -> SimulatedArduino:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _request(self, what: str) -> None:
        if not self.running:
            raise SourceError(f"simulated Arduino is not running; cannot {what}")
        done = threading.Event()
        self._requests.put((what, done))
        self._wake()
        if not done.wait(_REQUEST_TIMEOUT_S):
            raise SourceError(f"simulated Arduino did not {what} within {_REQUEST_TIMEOUT_S} s")

    def _wake(self) -> None:
        if self._wake_w >= 0:
            with contextlib.suppress(BlockingIOError):  # a wake-up is already pending
                os.write(self._wake_w, b"x")

    # ----------------------------------------------------------------- pty and link management

    def _plug(self) -> None:
        pty = PtyDevice("the simulator")
        self._pty = pty
        self._slave_name = pty.slave_name
        link = self._settings.link_path
        if link is not None:
            try:
                point_link(link, pty.slave_name)
            except OSError as exc:
                pty.close()
                self._pty = None
                raise SourceError(f"cannot create the simulator link {link}: {exc}") from exc
        self._attached = False
        self._master_ready = True
        self._power_on()

    def _unplug(self) -> None:
        pty, self._pty = self._pty, None
        if pty is not None:
            pty.close()
        link = self._settings.link_path
        if link is not None and os.path.islink(link) and os.readlink(link) == self._slave_name:
            os.unlink(link)
        self._attached = False
        self._out.clear()
        self._imu = None
        self._boot_at_s = None

    def _power_on(self) -> None:
        """Schedule a boot; without reset_on_open the board runs from power-on like a Nano."""
        self._imu = None
        self._boot_at_s = self._clock() + self._settings.boot_delay_s

    # ----------------------------------------------------------------- firmware (sim thread)

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self._serve_requests()
                timeout_s = self._step()
                self._wait(timeout_s)
        except Exception:
            log.exception("simulated Arduino thread failed")
            raise

    def _serve_requests(self) -> None:
        if self._requests.empty():
            return  # the usual case, checked without raising queue.Empty on every wake-up
        while True:
            try:
                what, done = self._requests.get_nowait()
            except queue.Empty:
                return
            try:
                if what == "unplug":
                    self._unplug()
                    log.info("simulated Arduino unplugged")
                elif what == "replug" and self._pty is None:
                    self._plug()
                    log.info("simulated Arduino replugged on %s", self.port)
            except SourceError:
                log.exception("simulated Arduino could not %s", what)
            finally:
                done.set()

    def _step(self) -> float:
        """Do what is due now; return how long the thread may sleep (s)."""
        pty = self._pty
        if pty is None:
            return 0.05
        # While attached the wait watches the master, and a hang-up makes it readable.
        attached = pty.host_attached() if self._master_ready else self._attached
        if attached != self._attached:
            self._attached = attached
            if attached:
                log.debug("host opened the simulated port")
                if self._settings.reset_on_open:
                    self._power_on()
            else:
                log.debug("host closed the simulated port")
                self._out.clear()
                self._decoder = FrameDecoder("binary")
        now = self._clock()
        if self._boot_at_s is not None:
            if now < self._boot_at_s:
                return min(self._boot_at_s - now, _DETACHED_POLL_S)
            self._boot(now)
        if attached and self._master_ready:
            self._read_commands(pty)
        if self._imu is None:
            return _DETACHED_POLL_S
        if self._settings.realtime:
            return self._emit_realtime(pty, attached)
        return self._emit_fast(pty, attached)

    def _boot(self, now: float) -> None:
        s = self._settings
        self._boot_at_s = None
        self._imu = SimulatedImu(self._scenario, Mpu9250Model(seed=s.seed), s.rate_hz)
        self._fmt = s.fmt
        self._truth_zero_s = now
        self._pace_zero_s = now
        self._out.clear()
        self._decoder = FrameDecoder("binary")
        self._counters.boots += 1
        self._send_info()

    def _emit_realtime(self, pty: PtyDevice, attached: bool) -> float:
        imu = self._imu
        assert imu is not None
        now = self._clock()
        next_s = imu.time_s  # read once per sample: each read takes the device's lock
        lag_s = now - (self._pace_zero_s + next_s)
        if lag_s > _MAX_LAG_S:
            self._counters.stalls += 1
            log.debug("simulated Arduino fell %.3f s behind; resuming from now", lag_s)
            self._pace_zero_s = now - next_s
        while self._pace_zero_s + next_s <= now:
            self._emit_sample(attached)
            next_s = imu.time_s
            if len(self._out) >= _FAST_BATCH_BYTES:
                self._flush(pty, attached)  # a catch-up burst goes out as the pty takes it
        self._flush(pty, attached)
        wait_s = max(0.0, self._pace_zero_s + next_s - self._clock())
        return wait_s if attached else min(wait_s, _DETACHED_POLL_S)

    def _emit_fast(self, pty: PtyDevice, attached: bool) -> float:
        if not attached:
            return _DETACHED_POLL_S
        while len(self._out) < _FAST_BATCH_BYTES:
            self._emit_sample(attached)
        self._flush(pty, attached)
        return 0.0 if not self._out else _DETACHED_POLL_S

    def _emit_sample(self, attached: bool) -> None:
        imu = self._imu
        assert imu is not None
        t_wall = self._truth_zero_s + imu.time_s
        raw, truth = imu.next_sample()
        self._counters.samples_generated += 1
        if self._truth_sink is not None:
            self._truth_sink(t_wall, truth)
        if self._fmt == "text":
            packet = text_wire.format_sample(raw)
        else:
            assert raw.seq is not None  # SimulatedImu numbers every sample
            packet = wire.encode_sample(raw, raw.seq)
        self._queue(packet, attached, is_sample=True)

    def _send_info(self) -> None:
        imu = self._imu
        if imu is None or self._fmt != "binary":
            return  # the 2015 text format has no INFO line
        self._queue(wire.encode_info(imu.info, imu.next_seq()), self._attached, is_sample=False)
        self._counters.infos_sent += 1

    def _queue(self, packet: bytes, attached: bool, is_sample: bool) -> None:
        too_full = self._settings.realtime and len(self._out) + len(packet) > _MAX_QUEUED_BYTES
        if not attached or too_full:
            if is_sample:
                self._counters.samples_dropped += 1
            return
        self._out += packet
        if is_sample:
            self._counters.samples_sent += 1

    def _flush(self, pty: PtyDevice, attached: bool) -> None:
        if not attached:
            self._out.clear()
            return
        written = pty.write_some(self._out)
        if written is None:
            self._out.clear()  # the host closed the port between the check and the write
            return
        self._counters.bytes_sent += written
        del self._out[:written]

    def _read_commands(self, pty: PtyDevice) -> None:
        while data := pty.read_some(_READ_CHUNK_BYTES):
            corrupt_before = self._decoder.stats.frames_corrupt
            frames = self._decoder.feed(data, self._clock())
            if self._decoder.stats.frames_corrupt != corrupt_before:
                self._counters.commands_rejected += 1
                self._warn(f"bad command: {self._decoder.stats.last_error}")
            for frame in frames:
                if isinstance(frame, HostCommand):
                    self._handle_command(frame)
                else:
                    self._counters.commands_rejected += 1
                    self._warn(f"unexpected {type(frame).__name__} packet from the host")

    def _handle_command(self, cmd: HostCommand) -> None:
        """Apply a host command as PROTOCOL.md section 1.4 specifies (INFO or TEXT WARNING)."""
        imu = self._imu
        assert imu is not None
        self._counters.commands_received += 1
        if cmd.type == HostCommandType.REQUEST_INFO:
            self._send_info()
        elif cmd.type == HostCommandType.SET_RATE:
            if not MIN_SET_RATE_HZ <= cmd.rate_hz <= MAX_SET_RATE_HZ:
                self._reject(
                    f"SET_RATE {cmd.rate_hz} Hz out of range {MIN_SET_RATE_HZ}..{MAX_SET_RATE_HZ}"
                )
                return
            # The next sample comes one new period after the last one, on the same device clock.
            imu.set_rate(produced_rate_hz(cmd.rate_hz))
            self._send_info()
        elif cmd.type == HostCommandType.SET_RANGES:
            codes = (cmd.gyro_fs_code, cmd.accel_fs_code, cmd.dlpf_cfg)
            if not (0 <= codes[0] <= 3 and 0 <= codes[1] <= 3 and 1 <= codes[2] <= 6):
                self._reject(f"SET_RANGES {codes} out of range (gyro 0..3, accel 0..3, dlpf 1..6)")
                return
            imu.set_ranges(*codes)
            self._send_info()
        elif cmd.type == HostCommandType.SET_FORMAT:
            self._fmt = "text" if cmd.text_format else "binary"
            self._send_info()  # switching to binary, INFO comes first; in text, nothing
        else:
            self._reject(f"unknown command type 0x{int(cmd.type):02x}")

    def _reject(self, why: str) -> None:
        self._counters.commands_rejected += 1
        self._warn(why)

    def _warn(self, text: str) -> None:
        """A TEXT WARNING to the host, as the firmware reports bad commands (binary only)."""
        log.debug("simulated Arduino: %s", text)
        imu = self._imu
        if imu is None or self._fmt != "binary":
            return
        message = DeviceText(
            severity=_MAV_SEVERITY_WARNING, text=text.encode()[:200].decode("utf-8", "ignore")
        )
        self._queue(wire.encode_text(message, imu.next_seq()), self._attached, is_sample=False)

    def _wait(self, timeout_s: float) -> None:
        """Sleep up to ``timeout_s``, waking early for a host command, room in the pty buffer
        for a backlog, or a control request."""
        fds = [self._wake_r]
        wfds = []
        pty = self._pty
        master = pty.master if pty is not None and self._attached else None
        if master is not None:
            fds.append(master)
            if self._out:
                wfds.append(master)
        try:
            ready, _, _ = select.select(fds, wfds, [], max(0.0, timeout_s))
        except OSError:
            self._master_ready = True
            return
        self._master_ready = master is None or master in ready
        if self._wake_r in ready:
            with contextlib.suppress(BlockingIOError):
                os.read(self._wake_r, 64)
