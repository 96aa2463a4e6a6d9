"""SerialSource on real pseudo-terminals: open errors a user can act on, data both ways, and
surviving the device vanishing and coming back at the same path."""

from __future__ import annotations

import errno
import fcntl
import os
import struct
import sys
import termios
import time
import tty
from pathlib import Path

import pytest
import serial

from bridge.sources.base import ByteSource, MinimumReads, SourceError, SourceEventKind
from bridge.sources.serial_port import (
    MAX_READ_MINIMUM,
    SerialSettings,
    SerialSource,
    open_error_message,
)


class Pty:
    """A real pty pair with a stable symlink, standing in for a USB serial cable."""

    def __init__(self, link: Path) -> None:
        self.link = link
        self.master = -1
        self.plug()

    def plug(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        name = os.ttyname(slave)
        os.close(slave)
        self.master = master
        tmp = self.link.with_suffix(".tmp")
        tmp.symlink_to(name)
        os.replace(tmp, self.link)

    def unplug(self) -> None:
        os.close(self.master)
        self.master = -1
        self.link.unlink()

    def read_master(self, n: int, timeout_s: float = 1.0) -> bytes:
        os.set_blocking(self.master, False)
        got = b""
        deadline = time.monotonic() + timeout_s
        while len(got) < n and time.monotonic() < deadline:
            try:
                got += os.read(self.master, n - len(got))
            except BlockingIOError:
                time.sleep(0.005)
        return got

    def close(self) -> None:
        if self.master >= 0:
            os.close(self.master)
        if self.link.is_symlink():
            self.link.unlink()


@pytest.fixture
def pty(tmp_path: Path):
    p = Pty(tmp_path / "ttyFAKEUSB0")
    yield p
    p.close()


def read_until(source: SerialSource, n: int, timeout_s: float = 2.0) -> bytes:
    got = b""
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        got += source.read(0.05)
    return got


def replug(pty: Pty, source: SerialSource) -> None:
    """Plug the pty back in and read until the source has reconnected to it."""
    pty.plug()
    deadline = time.monotonic() + 2.0
    while not source.connected and time.monotonic() < deadline:
        source.read(0.05)
    assert source.connected


def test_bytes_flow_both_ways(pty: Pty) -> None:
    source = SerialSource(SerialSettings(port=str(pty.link), baud=500000))
    assert isinstance(source, ByteSource)
    assert source.description == f"serial {pty.link} @ 500000 baud"
    source.open()
    try:
        assert source.connected and not source.finished
        os.write(pty.master, b"\x00hello\x00")
        assert read_until(source, 7) == b"\x00hello\x00"
        source.write(b"\x83cmd")
        assert pty.read_master(4) == b"\x83cmd"
        assert source.bytes_read == 7 and source.bytes_written == 4
        t0 = time.monotonic()
        assert source.read(0.1) == b""  # timeout, nothing sent
        assert 0.09 <= time.monotonic() - t0 < 0.3
    finally:
        source.close()
    source.close()  # idempotent
    assert not source.connected


def test_unknown_port_lists_what_exists(tmp_path: Path) -> None:
    missing = str(tmp_path / "ttyUSB9")
    with pytest.raises(SourceError) as info:
        SerialSource(SerialSettings(port=missing)).open()
    message = str(info.value)
    assert message.startswith(f"serial port {missing} not found; available ports: ")
    listing = message.split("available ports: ", 1)[1]
    assert listing  # either real ports or the words "none found"
    listed = [p.device for p in serial.tools.list_ports.comports()]
    if not listed:
        assert listing == "none found"
    else:
        assert all(device in listing for device in listed)


def test_directory_and_regular_file_are_not_serial_devices(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match=r"is not a serial device \(it is a directory\)"):
        SerialSource(SerialSettings(port=str(tmp_path))).open()
    regular = tmp_path / "capture.bin"
    regular.write_bytes(b"\x00")
    with pytest.raises(SourceError, match=r"is not a serial device \(it is a regular file\)"):
        SerialSource(SerialSettings(port=str(regular))).open()


def test_character_device_that_is_not_a_tty() -> None:
    # /dev/null passes the path checks but rejects serial settings (ENOTTY from termios).
    with pytest.raises(SourceError, match="/dev/null is not a serial device"):
        SerialSource(SerialSettings(port="/dev/null")).open()


def test_second_open_of_the_same_port_is_busy(pty: Pty) -> None:
    first = SerialSource(SerialSettings(port=str(pty.link)))
    first.open()
    try:
        with pytest.raises(SourceError, match=r"is busy: another program has it open"):
            SerialSource(SerialSettings(port=str(pty.link))).open()
    finally:
        first.close()


@pytest.mark.parametrize(
    ("exc", "expected"),
    [
        (
            serial.SerialException(errno.EACCES, "could not open port /dev/ttyUSB0: denied"),
            "permission denied opening /dev/ttyUSB0: add your user to the 'dialout' group "
            "(sudo usermod -aG dialout $USER) and log in again",
        ),
        (PermissionError(errno.EPERM, "Operation not permitted"), "permission denied opening"),
        (serial.SerialException(errno.EBUSY, "Device or resource busy"), "is busy"),
        (
            serial.SerialException(errno.EAGAIN, "Could not exclusively lock port"),
            "is busy",
        ),
        (
            serial.SerialException(errno.ENOENT, "No such file or directory"),
            "serial port /dev/ttyUSB0 not found; available ports: ",
        ),
        (serial.SerialException(errno.ENXIO, "No such device or address"), "does not answer"),
        (serial.SerialException(errno.EISDIR, "Is a directory"), "is not a serial device"),
        (serial.SerialException(errno.EROFS, "Read-only file system"), "could not open serial"),
    ],
)
def test_errno_to_message_mapping(exc: BaseException, expected: str) -> None:
    assert expected in open_error_message("/dev/ttyUSB0", exc)


def test_termios_failure_wrapped_by_pyserial_is_found_in_the_chain() -> None:
    # pyserial raises a plain SerialException inside ``except termios.error`` (no errno of its
    # own); the mapping follows the implicit chain to the ENOTTY.
    def configure() -> None:
        try:
            raise termios.error(errno.ENOTTY, "Inappropriate ioctl for device")
        except termios.error as msg:
            raise serial.SerialException(f"configure failed: {msg}")  # noqa: B904

    with pytest.raises(serial.SerialException) as info:
        configure()
    assert open_error_message("/dev/ttyS4", info.value).startswith(
        "/dev/ttyS4 is not a serial device"
    )


def test_vanished_device_reconnects_at_the_same_path(pty: Pty) -> None:
    settings = SerialSettings(port=str(pty.link), reconnect_initial_s=0.05, reconnect_max_s=0.2)
    source = SerialSource(settings)
    source.open()
    try:
        os.write(pty.master, b"before")
        assert read_until(source, 6) == b"before"
        pty.unplug()
        # The next reads notice the loss, report it once and keep returning b"" on time.
        t0 = time.monotonic()
        for _ in range(5):
            assert source.read(0.05) == b""
        assert time.monotonic() - t0 < 0.6
        events = source.drain_events()
        assert [e.kind for e in events] == [SourceEventKind.DISCONNECTED]
        assert str(pty.link) in events[0].message and "reconnecting" in events[0].message
        assert not source.connected
        source.write(b"lost")
        assert source.write_bytes_dropped == 4
        # Still gone for a while: backoff keeps retrying without raising or reporting again.
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            assert source.read(0.05) == b""
        assert source.drain_events() == []
        replug(pty, source)
        assert [e.kind for e in source.drain_events()] == [SourceEventKind.RECONNECTED]
        os.write(pty.master, b"after")
        assert read_until(source, 5) == b"after"
        assert source.disconnect_count == 1 and source.reconnect_count == 1
    finally:
        source.close()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="VMIN in select is Linux's")
def test_a_read_can_wait_for_a_number_of_bytes(pty: Pty) -> None:
    source = SerialSource(SerialSettings(port=str(pty.link)))
    assert isinstance(source, MinimumReads) and source.read_minimum_supported
    source.open()
    try:
        source.set_read_minimum(64)
        os.write(pty.master, b"a" * 32)
        t0 = time.monotonic()
        assert source.read(0.1) == b""  # half of them: the read waits out its timeout
        assert time.monotonic() - t0 >= 0.09
        for _ in range(31):  # the rest, a byte at a time, as a USB converter may hand it on
            os.write(pty.master, b"b")
        assert source.read(0.5) == b""  # 63 bytes: still waiting
        os.write(pty.master, b"c")
        got = source.read(0.5)
        assert got == b"a" * 32 + b"b" * 31 + b"c"  # all 64 in one read, once the 64th came
        # Back to 1: a read returns at the first byte again.
        source.set_read_minimum(1)
        os.write(pty.master, b"d")
        assert source.read(0.5) == b"d"
        # Beyond what termios can hold: clamped to MAX_READ_MINIMUM.
        source.set_read_minimum(10_000)
        os.write(pty.master, b"e" * MAX_READ_MINIMUM)
        assert len(source.read(0.5)) == MAX_READ_MINIMUM
    finally:
        source.close()


def test_the_read_minimum_is_set_again_on_a_reconnected_port(pty: Pty) -> None:
    settings = SerialSettings(port=str(pty.link), reconnect_initial_s=0.05, reconnect_max_s=0.1)
    source = SerialSource(settings)
    source.open()
    try:
        source.set_read_minimum(8)
        assert source.read(0.02) == b""
        pty.unplug()
        source.read(0.05)
        replug(pty, source)
        os.write(pty.master, b"1234")
        assert source.read(0.1) == b""  # the new port waits for 8 too
        os.write(pty.master, b"5678")
        assert source.read(0.5) == b"12345678"
    finally:
        source.close()


def test_read_while_reconnecting_respects_the_timeout(pty: Pty) -> None:
    settings = SerialSettings(port=str(pty.link), reconnect_initial_s=1.0, reconnect_max_s=5.0)
    source = SerialSource(settings)
    source.open()
    try:
        pty.unplug()
        assert source.read(0.05) == b""
        durations = []
        for _ in range(3):
            t0 = time.monotonic()
            assert source.read(0.1) == b""
            durations.append(time.monotonic() - t0)
        assert all(0.09 <= d < 0.25 for d in durations), durations
    finally:
        source.close()


def test_read_before_open_is_a_usage_error(pty: Pty) -> None:
    source = SerialSource(SerialSettings(port=str(pty.link)))
    with pytest.raises(SourceError, match=r"read\(\) before open\(\)"):
        source.read(0.01)
    source.write(b"x")  # nothing to send to yet: dropped and counted
    assert source.write_bytes_dropped == 1


def test_reconnect_follows_the_symlink_to_a_new_node(pty: Pty) -> None:
    """A by-id symlink moved to a new device node: each attempt resolves the path again, and
    the attempts are at most ``reconnect_max_s`` apart however long the device was gone."""
    source = SerialSource(SerialSettings(port=str(pty.link)))
    assert source.settings.reconnect_max_s <= 0.5
    source.open()
    try:
        old_node = os.path.realpath(pty.link)
        pty.unplug()
        end = time.monotonic() + 2.0  # gone long enough for the backoff to reach its cap
        while time.monotonic() < end:
            assert source.read(0.05) == b""
        held = [os.openpty()]  # until the freed node is taken: the device gets another
        while os.ttyname(held[-1][1]) != old_node and len(held) < 50:
            held.append(os.openpty())
        pty.plug()
        for fds in held:
            for fd in fds:
                os.close(fd)
        new_node = os.path.realpath(pty.link)
        assert new_node != old_node
        back = time.monotonic()
        while not source.connected and time.monotonic() < back + 5.0:
            source.read(0.01)
        assert source.connected
        assert time.monotonic() - back < 2.0  # within one capped backoff, with slack
        events = [e for e in source.drain_events() if e.kind is SourceEventKind.RECONNECTED]
        assert len(events) == 1 and events[0].message.endswith(f"(now {new_node})")
        os.write(pty.master, b"new node")
        assert read_until(source, 8) == b"new node"
    finally:
        source.close()


def test_one_read_takes_everything_waiting(pty: Pty) -> None:
    """Frames written while the reader was busy come back in one read, in order."""
    source = SerialSource(SerialSettings(port=str(pty.link), baud=500000))
    source.open()
    try:
        frames = [b"\x05frame%03d\x00" % i for i in range(50)]
        for frame in frames:
            os.write(pty.master, frame)
        expected = b"".join(frames)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:  # wait until the kernel holds every byte
            time.sleep(0.01)
            if _waiting(pty) >= len(expected):
                break
        assert source.read(0.5) == expected
        assert source.bytes_read == len(expected)
    finally:
        source.close()


def _waiting(pty: Pty) -> int:
    """Bytes waiting at the slave side, as the reader will see them (FIONREAD on the link)."""
    fd = os.open(pty.link, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        raw = fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0")
        return int(struct.unpack("i", raw)[0])
    finally:
        os.close(fd)
