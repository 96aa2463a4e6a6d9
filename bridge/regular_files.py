"""Opening the bridge's own files (config, calibration, captures, tlogs) as regular files only.

A path a user types can name anything: a FIFO (whose ``open`` waits for a peer, and would hang
the bridge's start or its recording), a character device (``/dev/zero`` never ends, ``/dev/full``
never takes a byte), a socket or a folder. Every file the bridge reads or records is opened here
with ``O_NONBLOCK``, so the ``open`` itself never waits, then checked with ``fstat`` on the open
descriptor (no race with a rename in between): anything but a regular file is refused with a
``NotARegularFile`` (an ``OSError``) that names the path and what it is. The descriptor is put
back in blocking mode before it is handed on.

``read_text`` also caps the size (checked with ``fstat`` before a byte is read, and again while
reading, for a file that grows) and decodes UTF-8 with the byte offset of the first bad byte in
the error, so a hostile or mistaken file is refused in microseconds, whatever its size.
"""

from __future__ import annotations

import errno
import fcntl
import os
import stat
from pathlib import Path
from typing import BinaryIO

TEXT_FILE_MAX_BYTES = 1_000_000
"""Largest config or calibration file read (1 MB): a real one is a few kB."""

EXCERPT_CHARS = 40
"""Characters of a bad value an error message quotes at most."""


class NotARegularFile(OSError):
    """A path that names a FIFO, a device, a socket or a folder instead of a regular file."""


class FileTooLarge(OSError):
    """A file larger than the reader's cap."""


class NotUtf8(ValueError):
    """A text file that is not UTF-8; the message has the byte offset of the first bad byte."""


def excerpt(value: object, limit: int = EXCERPT_CHARS) -> str:
    """``repr(value)``, cut to ``limit`` characters with "..." and the full length when longer,
    so an error never echoes a megabyte of a bad value."""
    text = repr(value)
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... ({len(text)} characters)"


def kind_of(mode: int) -> str:
    """What a file of ``st_mode`` ``mode`` is, in words."""
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISDIR(mode):
        return "a directory"
    return "not a regular file"


def _refuse(path: Path, what: str, verb: str, kind: str) -> NotARegularFile:
    return NotARegularFile(
        errno.EINVAL, f"cannot {verb} {what} {path}: it is {kind}, not a regular file"
    )


def _checked(fd: int, path: Path, what: str, verb: str) -> os.stat_result:
    """``fstat`` of ``fd``; closes it and raises when it is not a regular file."""
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise _refuse(path, what, verb, kind_of(st.st_mode))
        flags = fcntl.fcntl(fd, fcntl.F_GETFL)
        fcntl.fcntl(fd, fcntl.F_SETFL, flags & ~os.O_NONBLOCK)
    except BaseException:
        os.close(fd)
        raise
    return st


def _open_fd(path: Path, flags: int, what: str, verb: str) -> int:
    try:
        return os.open(path, flags | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0), 0o666)
    except IsADirectoryError:
        raise _refuse(path, what, verb, "a directory") from None
    except OSError as exc:
        if exc.errno == errno.ENXIO:  # a FIFO opened for writing with no reader
            try:
                mode = os.stat(path).st_mode
            except OSError:
                raise exc from None
            raise _refuse(path, what, verb, kind_of(mode)) from None
        raise


def open_for_reading(path: str | os.PathLike[str], what: str) -> tuple[BinaryIO, int]:
    """``path`` open for reading in binary, and its size in bytes; ``NotARegularFile`` for
    anything else, other ``OSError`` (``FileNotFoundError``...) as ``open`` raises them."""
    p = Path(path)
    fd = _open_fd(p, os.O_RDONLY, what, "read")
    st = _checked(fd, p, what, "read")
    return os.fdopen(fd, "rb"), st.st_size


def open_for_writing(path: str | os.PathLike[str], what: str) -> BinaryIO:
    """``path`` created or truncated for writing in binary; an existing FIFO, device or folder
    is refused (``NotARegularFile``) before anything is written or truncated."""
    p = Path(path)
    fd = _open_fd(p, os.O_WRONLY | os.O_CREAT, what, "write")
    _checked(fd, p, what, "write")
    try:
        os.ftruncate(fd, 0)
    except BaseException:
        os.close(fd)
        raise
    return os.fdopen(fd, "wb")


def read_text(path: str | os.PathLike[str], what: str, max_bytes: int = TEXT_FILE_MAX_BYTES) -> str:
    """The UTF-8 text of the regular file ``path`` (``what`` names it in errors: "config
    file"). ``FileTooLarge`` past ``max_bytes``, ``NotARegularFile``, ``NotUtf8`` with the
    offset of the first bad byte; other ``OSError`` as ``open`` raises them."""
    p = Path(path)
    file, size = open_for_reading(p, what)
    with file:
        if size > max_bytes:
            raise _too_large(p, what, max_bytes, f"{size} bytes")
        data = file.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise _too_large(p, what, max_bytes, "more than that")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise NotUtf8(
            f"cannot read {what} {p}: not UTF-8 text (byte {data[exc.start]:#04x} at offset "
            f"{exc.start})"
        ) from None


def _too_large(path: Path, what: str, max_bytes: int, found: str) -> FileTooLarge:
    return FileTooLarge(
        errno.EFBIG,
        f"cannot read {what} {path}: too large ({found}; at most {max_bytes} bytes are read, "
        "a real one is a few kB)",
    )
