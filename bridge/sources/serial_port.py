"""A serial port as a byte source, via pyserial, that reconnects by itself.

Open errors are mapped to messages a user can act on (port not found with the ports that do
exist, permission denied with the dialout fix, busy, not a serial device). Mid-run, when the device
vanishes (USB cable pulled, the Arduino re-enumerated, a pty master closed: reads fail with
``SerialException``/``OSError``, often EIO or "readiness to read but returned no data"), the port
is closed, a ``disconnected`` event is queued and the same path is retried with exponential backoff
from ``reconnect_initial_s`` up to ``reconnect_max_s``. ``read()`` never blocks longer than its
timeout while that happens; a ``reconnected`` event follows when the path opens again.

DTR and the Arduino reset: pyserial asserts DTR when it opens a port, and an Arduino Nano (its
auto-reset capacitor on DTR) reboots on that edge, on the first open and on every reconnect. That
is intended here: the firmware sends INFO at boot, so a fresh open brings the ranges, ASA and rate
with it, and its sequence numbers restart at 0 (the pipeline must treat the restart as a reboot,
not as a gap). The bootloader delays the first bytes by roughly 0.5-2 s after the open. Opening
also discards whatever the device sent before (pyserial flushes the input buffer).

The port is opened with ``exclusive=True`` on POSIX (an advisory ``flock``), so two bridges, or a
bridge and another program that also locks, cannot interleave reads on one device.

Reads that wait for several bytes (``set_read_minimum``): on Linux a tty's ``select`` reports it
readable only once ``VMIN`` bytes are waiting when ``VTIME`` is 0 (the n_tty line discipline's
``input_available_p``; USB serial converters and ptys alike), so the loop can sleep through the
frames before the one a stream is due with and wake once, when that one has arrived, instead of
once for the frames before and once for it. The bytes that arrive meanwhile wake only the
kernel. Elsewhere (macOS, the BSDs, Windows) ``select`` does not count ``VMIN``, so the minimum
is not offered there.
"""

from __future__ import annotations

import errno
import logging
import os
import select
import stat
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import serial
import serial.tools.list_ports

from bridge.sources.base import (
    MAX_READ_MINIMUM,
    EventQueue,
    SourceError,
    SourceEvent,
    SourceEventKind,
)

log = logging.getLogger(__name__)

_READ_CHUNK_BYTES = 65536
"""Bytes asked of one ``os.read``; at 500000 baud the device sends at most ~50 kB/s, so one
read nearly always empties the kernel's buffer (a full chunk is followed by another read)."""

READ_MINIMUM_WORKS = sys.platform.startswith("linux")
"""Where ``select`` honours ``VMIN`` (see the module docstring)."""

_PERMISSION_ERRNOS = frozenset({errno.EACCES, errno.EPERM})
_BUSY_ERRNOS = frozenset({errno.EBUSY, errno.EAGAIN, errno.EWOULDBLOCK})
_NOT_TTY_ERRNOS = frozenset({errno.ENOTTY, errno.EISDIR, errno.EINVAL})
_GONE_ERRNOS = frozenset({errno.ENXIO, errno.ENODEV, errno.EIO})


@dataclass(frozen=True)
class SerialSettings:
    """Where the device is and how to talk to it.

    ``baud`` 500000 is exact on a 16 MHz AVR (the UART divides 16 MHz by 8 * (UBRR + 1) in
    double-speed mode: UBRR 3 gives 500000 exactly, while 115200 needs UBRR 16, which gives
    117647, 2.1 % fast) and on CH340/FT232 USB converters; the 2015 text firmware uses 115200
    (docs/HARDWARE.md). Reconnect backoff doubles from ``reconnect_initial_s`` to at
    most ``reconnect_max_s`` seconds between attempts: 0.5 s, so data resumes within about half
    a second of the device coming back however long it was gone (an attempt is one failed
    ``stat`` of a missing path). Every attempt opens ``port`` by name, so a symlink
    (/dev/serial/by-id/...) is resolved again and follows the device to its new node.
    ``write_timeout_s`` bounds how long one host command may wait for the OS buffer before it
    is dropped and counted.
    """

    port: str
    baud: int = 500000
    reconnect_initial_s: float = 0.2
    reconnect_max_s: float = 0.5
    write_timeout_s: float = 0.5


def available_ports() -> list[str]:
    """Serial ports the OS lists (USB converters, onboard UARTs), as ``device (description)``."""
    found = []
    for info in sorted(serial.tools.list_ports.comports(), key=lambda p: p.device):
        desc = info.description if info.description and info.description != "n/a" else ""
        found.append(f"{info.device} ({desc})" if desc else info.device)
    return found


def not_found_message(port: str) -> str:
    ports = available_ports()
    listing = ", ".join(ports) if ports else "none found"
    return f"serial port {port} not found; available ports: {listing}"


def permission_message(port: str) -> str:
    return (
        f"permission denied opening {port}: add your user to the 'dialout' group "
        "(sudo usermod -aG dialout $USER) and log in again"
    )


def busy_message(port: str) -> str:
    return (
        f"serial port {port} is busy: another program has it open (a serial monitor, "
        "ModemManager, another imu-bridge); close it and try again"
    )


def not_serial_message(port: str, what: str) -> str:
    return (
        f"{port} is not a serial device ({what}); expected a serial port such as "
        "/dev/ttyUSB0 or /dev/ttyACM0"
    )


def _errno_of(exc: BaseException) -> int | None:
    """The errno behind an open failure, following pyserial's wrapped exceptions.

    pyserial raises ``SerialException(errno, msg)`` for os.open/flock failures, but wraps a
    ``termios.error`` (args ``(errno, text)``) in a plain message, so the chain is searched too.
    """
    seen: set[int] = set()
    current: BaseException | None = exc
    while current is not None and id(current) not in seen:
        seen.add(id(current))
        code = getattr(current, "errno", None)
        if isinstance(code, int):
            return code
        if current.args and isinstance(current.args[0], int):
            return current.args[0]
        current = current.__cause__ or current.__context__
    return None


def open_error_message(port: str, exc: BaseException) -> str:
    """Turn an exception from opening ``port`` into a message that says what to do."""
    code = _errno_of(exc)
    if code == errno.ENOENT:
        return not_found_message(port)
    if code in _PERMISSION_ERRNOS:
        return permission_message(port)
    if code in _BUSY_ERRNOS:
        return busy_message(port)
    if code in _NOT_TTY_ERRNOS or "Could not configure port" in str(exc):
        return not_serial_message(port, "it does not accept serial port settings")
    if code in _GONE_ERRNOS:
        return (
            f"serial port {port} exists but the device does not answer ({exc}); "
            "unplug and replug it"
        )
    return f"could not open serial port {port}: {exc}"


def check_port_path(port: str) -> None:
    """Reject paths that cannot be a serial port before pyserial tries them (POSIX only)."""
    if os.name != "posix":
        return
    try:
        mode = os.stat(port).st_mode
    except FileNotFoundError:
        raise SourceError(not_found_message(port)) from None
    except PermissionError:
        raise SourceError(permission_message(port)) from None
    except OSError as exc:
        raise SourceError(open_error_message(port, exc)) from exc
    if stat.S_ISDIR(mode):
        raise SourceError(not_serial_message(port, "it is a directory"))
    if stat.S_ISREG(mode):
        raise SourceError(not_serial_message(port, "it is a regular file"))
    if not stat.S_ISCHR(mode):
        raise SourceError(not_serial_message(port, "it is not a character device"))


def open_serial(settings: SerialSettings) -> serial.Serial:
    """Open the port non-blocking (timeout 0) or raise ``SourceError`` with a specific message."""
    check_port_path(settings.port)
    port = serial.Serial()
    port.port = settings.port
    port.baudrate = settings.baud
    port.timeout = 0
    port.write_timeout = settings.write_timeout_s
    if os.name == "posix":
        port.exclusive = True
    try:
        port.open()
    except (serial.SerialException, OSError, ValueError) as exc:
        raise SourceError(open_error_message(settings.port, exc)) from exc
    return port


class SerialSource:
    """A ``ByteSource`` on a serial port that survives the device vanishing and coming back.

    Use from one thread (the pipeline's); ``write()`` may also come from another thread.
    ``clock`` is a monotonic clock in seconds that runs at real speed; it stamps events and
    schedules reconnect attempts.
    """

    def __init__(self, settings: SerialSettings, clock: Callable[[], float] = time.monotonic):
        self._settings = settings
        self._clock = clock
        self._events = EventQueue(clock)
        self._lock = threading.Lock()
        self._port: serial.Serial | None = None
        self._opened = False
        self._closed = False
        self._backoff_s = settings.reconnect_initial_s
        self._next_attempt_s = 0.0
        self._last_retry_error = ""
        self._read_timeout_s: float | None = 0.0
        self._read_minimum = 1
        self._vmin: tuple[serial.Serial, int] | None = None
        """The port and the ``VMIN`` last set on it (None: pyserial's own, which waits for 1)."""
        self._read_minimum_works = READ_MINIMUM_WORKS
        self.bytes_read = 0
        self.bytes_written = 0
        self.write_bytes_dropped = 0
        """Host command bytes dropped because the port was gone or the write timed out."""
        self.disconnect_count = 0
        self.reconnect_count = 0

    @property
    def settings(self) -> SerialSettings:
        return self._settings

    @property
    def description(self) -> str:
        return f"serial {self._settings.port} @ {self._settings.baud} baud"

    @property
    def connected(self) -> bool:
        return self._port is not None

    @property
    def finished(self) -> bool:
        return False

    @property
    def read_minimum_supported(self) -> bool:
        """Whether ``set_read_minimum`` makes reads wait for the bytes (Linux ttys)."""
        return self._read_minimum_works

    def set_read_minimum(self, nbytes: int) -> None:
        """From the next read on, wait (up to the read's timeout) until ``nbytes`` (1 to
        ``MAX_READ_MINIMUM``) are waiting, and return at least those when they came; 1 is a
        plain read. Ignored where ``read_minimum_supported`` is False."""
        self._read_minimum = max(1, min(int(nbytes), MAX_READ_MINIMUM))

    def open(self) -> None:
        """Open the port or raise ``SourceError``; no retry here, a wrong path is a user error."""
        if self._closed:
            raise SourceError(f"{self.description} was closed; create a new source")
        if self._opened:
            return
        port = open_serial(self._settings)
        with self._lock:
            self._port = port
            self._opened = True
        log.info("opened %s", self.description)

    def read(self, timeout_s: float) -> bytes:
        deadline = self._clock() + max(0.0, timeout_s)
        port = self._port
        if port is None:
            if not self._opened:
                raise SourceError(f"{self.description}: read() before open()")
            if self._closed:
                time.sleep(max(0.0, timeout_s))
                return b""
            port = self._try_reconnect(deadline)
            if port is None:
                return b""
        remaining = max(0.0, deadline - self._clock())
        try:
            return self._read_port(port, remaining)
        except (serial.SerialException, OSError) as exc:
            self._lost(port, f"read failed: {exc}")
            return b""

    def write(self, data: bytes) -> None:
        if not data:
            return
        with self._lock:
            port = self._port
            if port is None:
                self.write_bytes_dropped += len(data)
                return
            try:
                written = port.write(data)
            except serial.SerialTimeoutException:
                self.write_bytes_dropped += len(data)
                log.warning("%s: write timed out; %d bytes dropped", self.description, len(data))
                return
            except (serial.SerialException, OSError) as exc:
                self.write_bytes_dropped += len(data)
                lost_error = f"write failed: {exc}"
            else:
                self.bytes_written += written or 0
                return
        self._lost(port, lost_error)

    def close(self) -> None:
        with self._lock:
            self._closed = True
            port, self._port = self._port, None
        if port is not None:
            _close_quietly(port)

    def drain_events(self) -> list[SourceEvent]:
        return self._events.drain()

    def _read_port(self, port: serial.Serial, timeout_s: float) -> bytes:
        if os.name == "posix":
            minimum = self._read_minimum if self._read_minimum_works else 1
            vmin = self._vmin
            if (vmin is None and minimum > 1) or (
                vmin is not None and (vmin[0] is not port or vmin[1] != minimum)
            ):
                minimum = self._apply_vmin(port, minimum)
            data = drain_posix(port.fileno(), timeout_s, minimum)
        else:
            if self._read_timeout_s != timeout_s:
                port.timeout = timeout_s
                self._read_timeout_s = timeout_s
            data = port.read(max(1, port.in_waiting))
            if data:
                data += port.read(port.in_waiting)
        self.bytes_read += len(data)
        return data

    def _apply_vmin(self, port: serial.Serial, minimum: int) -> int:
        """Set ``VMIN`` to ``minimum`` (``VTIME`` 0) on ``port``; the minimum in force (1, and
        no more attempts, if the port refuses: not a tty)."""
        try:
            set_vmin(port.fileno(), minimum)
        except OSError as exc:
            log.info("%s: reads wait for one byte at a time (%s)", self.description, exc)
            self._read_minimum_works = False
            self._vmin = None
            return 1
        self._vmin = (port, minimum)
        return minimum

    def _lost(self, port: serial.Serial, why: str) -> None:
        with self._lock:
            if self._port is not port:
                return
            self._port = None
            self._backoff_s = self._settings.reconnect_initial_s
            self._next_attempt_s = self._clock() + self._backoff_s
            self._last_retry_error = ""
        _close_quietly(port)
        self.disconnect_count += 1
        message = f"{self._settings.port} disconnected ({why}); reconnecting"
        log.warning("%s", message)
        self._events.push(SourceEventKind.DISCONNECTED, message)

    def _try_reconnect(self, deadline_s: float) -> serial.Serial | None:
        """Attempt reopening when the backoff allows, sleeping no later than ``deadline_s``."""
        while True:
            now = self._clock()
            if now >= self._next_attempt_s:
                try:
                    port = open_serial(self._settings)
                except SourceError as exc:
                    self._retry_failed(str(exc))
                else:
                    return self._reconnected(port)
                now = self._clock()
            if now >= deadline_s:
                return None
            time.sleep(max(0.0, min(deadline_s, self._next_attempt_s) - now))

    def _reconnected(self, port: serial.Serial) -> serial.Serial | None:
        with self._lock:
            if self._closed:
                _close_quietly(port)
                return None
            self._port = port
        self.reconnect_count += 1
        path = self._settings.port
        node = os.path.realpath(path)
        message = f"{path} reconnected" + (f" (now {node})" if node != path else "")
        log.warning("%s", message)
        self._events.push(SourceEventKind.RECONNECTED, message)
        return port

    def _retry_failed(self, error: str) -> None:
        if error != self._last_retry_error:
            log.info("%s: still unavailable: %s", self._settings.port, error)
            self._last_retry_error = error
        self._backoff_s = min(self._backoff_s * 2.0, self._settings.reconnect_max_s)
        self._next_attempt_s = self._clock() + self._backoff_s


def set_vmin(fd: int, minimum: int) -> None:
    """Set the tty ``fd``'s ``VMIN`` to ``minimum`` and ``VTIME`` to 0; ``OSError`` (for
    termios's own error too) when it is not a tty."""
    import termios  # POSIX only; called only where the minimum works (Linux)

    try:
        attrs = termios.tcgetattr(fd)
        attrs[6][termios.VMIN] = minimum
        attrs[6][termios.VTIME] = 0
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
    except termios.error as exc:
        raise OSError(*exc.args) from exc


def drain_posix(fd: int, timeout_s: float, minimum: int = 1) -> bytes:
    """Wait up to ``timeout_s`` for the port, then take every byte waiting, without blocking.

    The port's descriptor is non-blocking (pyserial opens it ``O_NONBLOCK``), so reads go to
    it directly: pyserial's ``read()`` would wait in a second ``select`` of its own, and
    changing its timeout re-applies termios. Reading until the kernel's buffer is empty hands
    the pipeline everything that arrived while it was busy in one piece, so a backlog costs
    one turn of its loop, not one per USB transfer. A descriptor that is ready but reads
    nothing is a vanished device (Linux reports a pulled USB converter or a closed pty master
    that way): ``SerialException``, as pyserial raises it. With ``VMIN`` set to ``minimum``, a
    read can return fewer bytes than the ``select`` saw waiting (the tty hands them over in
    pieces), so the reads go on until ``minimum`` bytes are in or none is left.
    """
    ready, _, _ = select.select([fd], [], [], timeout_s)
    if not ready:
        return b""
    chunks: list[bytes] = []
    got = 0
    while True:
        try:
            chunk = os.read(fd, _READ_CHUNK_BYTES)
        except (BlockingIOError, InterruptedError):
            break
        if not chunk:
            if chunks:
                break
            raise serial.SerialException(
                "device reports readiness to read but returned no data "
                "(device disconnected or multiple access on port?)"
            )
        chunks.append(chunk)
        got += len(chunk)
        if len(chunk) < _READ_CHUNK_BYTES and got >= minimum:
            break
    return chunks[0] if len(chunks) == 1 else b"".join(chunks)


def _close_quietly(port: serial.Serial) -> None:
    try:
        port.close()
    except (serial.SerialException, OSError) as exc:
        log.debug("closing %s: %s", port.port, exc)
