"""A binary log file written in whole records, continued in a numbered file past a size limit and
pushed to the operating system regularly, so a long run never grows one file without bound and a
crash or kill of the bridge loses at most the last flush interval.

The capture writer (``bridge.sources.capture``) and the tlog writer (``bridge.tlog``) both write
through it. A record is never split between two files: a file is continued in the next one when
the next record would take it past ``max_bytes`` (a record larger than that still gets a file of
its own). The files of one recording are ``NAME.EXT``, ``NAME-1.EXT``, ``NAME-2.EXT``, ...; each
starts with the format's header, so each one reads on its own.

Flushing is to the OS (``file.flush()``), not to the disk (no fsync): it survives the bridge
process dying, which is what the interval bounds; a power cut may lose what the OS still held.

Recording never stops the bridge: once the first file is open, a failed write, flush, rotation
or close (a full disk, ENOSPC; a file-size limit, EFBIG; a vanished USB stick, EIO) stops the
recording instead of raising. The file is closed, ``failed`` keeps a one-line reason, and the
failure handler (``set_failure_handler``) is called once with it; later writes do nothing.
Files are only ever regular files (``bridge.regular_files``): a FIFO or a device where a file
should go is refused at ``open``, never waited on.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

from bridge.regular_files import NotARegularFile, open_for_writing

FailureHandler = Callable[[str], None]
"""Called once with a one-line reason when a recording stops on an error."""

log = logging.getLogger(__name__)


def numbered_path(path: Path, index: int) -> Path:
    """The ``index``-th continuation of ``path``: ``run.tlog`` -> ``run-1.tlog`` (0: ``path``)."""
    if index == 0:
        return path
    return path.with_name(f"{path.stem}-{index}{path.suffix}")


class RotatingFile:
    """One recording's sequence of files. ``what`` names it in errors and in the log ("tlog").

    ``clock`` (seconds, any origin) times the flushes: data written is flushed once it has waited
    ``flush_interval_s``, at the next ``write`` or ``flush_if_due`` call, whichever comes first.
    A clock that steps backwards flushes at once rather than waiting for it to catch up.
    """

    def __init__(
        self,
        path: Path,
        max_bytes: int | None,
        header: bytes,
        what: str,
        flush_interval_s: float,
        clock: Callable[[], float],
    ) -> None:
        if max_bytes is not None and max_bytes <= len(header):
            raise ValueError(
                f"{what} size limit must exceed its {len(header)}-byte header, got {max_bytes}"
            )
        if not flush_interval_s >= 0:
            raise ValueError(f"flush interval must be >= 0 s, got {flush_interval_s}")
        self._first = Path(path)
        self._max_bytes = max_bytes
        self._header = header
        self._what = what
        self._flush_interval_s = flush_interval_s
        self._clock = clock
        self._file: BinaryIO | None = None
        self._index = 0
        self._size = 0
        self._dirty_since: float | None = None
        self.paths: list[Path] = []
        """Every file written so far, in order; the last one is being written."""
        self.bytes_written = 0
        """Record bytes written over all files (headers not counted)."""
        self.failed: str | None = None
        """Why the recording stopped on an error (None: it has not)."""
        self._on_failure: FailureHandler | None = None

    def set_failure_handler(self, handler: FailureHandler | None) -> None:
        """Call ``handler(reason)`` once when the recording stops on an error (at once when it
        already has)."""
        self._on_failure = handler
        if handler is not None and self.failed is not None:
            handler(self.failed)

    @property
    def path(self) -> Path:
        """The file being written (the first one before ``open``)."""
        return self.paths[-1] if self.paths else self._first

    @property
    def is_open(self) -> bool:
        return self._file is not None

    def open(self) -> None:
        """Create the first file (truncating one of that name) and write its header; raises
        ``OSError`` with the path in its message."""
        self._open(numbered_path(self._first, self._index))

    def room_for(self, size: int) -> bool:
        """Whether a record of ``size`` bytes fits in the current file (an empty one always)."""
        if self._max_bytes is None or self._size <= len(self._header):
            return True
        return self._size + size <= self._max_bytes

    def rotate(self) -> bool:
        """Close the current file and continue in the next numbered one; False when that
        failed (the recording has then stopped, ``failed`` says why)."""
        if self._file is None:
            return False
        old = self.path
        try:
            self._close_file()
        except OSError as exc:
            self._fail(exc)
            return False
        self._index += 1
        try:
            self._open(numbered_path(self._first, self._index))
        except OSError as exc:
            self._fail(exc, numbered_path(self._first, self._index))
            return False
        log.info(
            "%s %s reached its size limit; recording continues in %s", self._what, old, self.path
        )
        return True

    def write(self, record: bytes) -> bool:
        """Append one record (rotating first if it does not fit); flushes when one is due.
        False when nothing was written: not open, or the recording stopped on an error."""
        if self._file is None:
            return False
        if not self.room_for(len(record)) and not self.rotate():
            return False
        assert self._file is not None
        try:
            self._file.write(record)
        except OSError as exc:
            self._fail(exc)
            return False
        self._size += len(record)
        self.bytes_written += len(record)
        now = self._clock()
        if self._dirty_since is None:
            self._dirty_since = now
        self.flush_if_due(now)
        return self._file is not None

    def flush_if_due(self, now: float | None = None) -> None:
        """Flush if data has waited ``flush_interval_s`` (or the clock stepped back)."""
        if self._dirty_since is None:
            return
        now = self._clock() if now is None else now
        waited = now - self._dirty_since
        if waited >= self._flush_interval_s or waited < 0:
            self.flush()

    def flush(self) -> None:
        """Push what is buffered to the OS (an error stops the recording, never raises)."""
        if self._file is not None:
            try:
                self._file.flush()
            except OSError as exc:
                self._fail(exc)
        self._dirty_since = None

    def close(self) -> None:
        """Flush and close; safe to call twice; an error stops the recording, never raises."""
        try:
            self._close_file()
        except OSError as exc:
            self._fail(exc)

    def _open(self, path: Path) -> None:
        file: BinaryIO | None = None
        try:
            file = open_for_writing(path, f"{self._what} file")
            file.write(self._header)
            file.flush()  # a file on disk is always a valid (empty) one of its format
        except OSError as exc:
            if file is not None:
                _close_quietly(file)
            if isinstance(exc, NotARegularFile):
                raise  # its message names the path and what it is
            raise OSError(
                exc.errno, f"cannot write {self._what} file {path}: {exc.strerror or exc}"
            ) from exc
        self._file = file
        self._size = len(self._header)
        self._dirty_since = None
        self.paths.append(path)

    def _close_file(self) -> None:
        file, self._file = self._file, None
        self._dirty_since = None
        if file is not None:
            try:
                file.close()
            except OSError:
                _close_quietly(file)
                raise

    def _fail(self, exc: OSError, path: Path | None = None) -> None:
        """Stop recording on ``exc`` writing ``path`` (None: the current file): close quietly,
        keep the reason, tell the handler once."""
        path = self.path if path is None else path
        file, self._file = self._file, None
        self._dirty_since = None
        if file is not None:
            _close_quietly(file)
        if self.failed is not None:
            return
        why = str(exc.strerror or exc)
        if str(path) not in why:
            why = f"cannot write {path}: {why}"
        self.failed = f"{self._what} recording stopped: {why}"
        log.error("%s", self.failed)
        if self._on_failure is not None:
            self._on_failure(self.failed)


def _close_quietly(file: BinaryIO) -> None:
    """Close ``file`` even when its buffer cannot be flushed (the data is lost either way): a
    buffered file closes its descriptor even when the final flush fails."""
    with contextlib.suppress(OSError):
        file.close()
