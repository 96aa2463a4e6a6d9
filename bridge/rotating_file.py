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
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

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

    def rotate(self) -> Path:
        """Close the current file and continue in the next numbered one; returns its path."""
        old = self.path
        self._close_file()
        self._index += 1
        self._open(numbered_path(self._first, self._index))
        log.info(
            "%s %s reached its size limit; recording continues in %s", self._what, old, self.path
        )
        return self.path

    def write(self, record: bytes) -> None:
        """Append one record (rotating first if it does not fit); flushes when one is due."""
        if self._file is None:
            return
        if not self.room_for(len(record)):
            self.rotate()
            assert self._file is not None
        self._file.write(record)
        self._size += len(record)
        self.bytes_written += len(record)
        now = self._clock()
        if self._dirty_since is None:
            self._dirty_since = now
        self.flush_if_due(now)

    def flush_if_due(self, now: float | None = None) -> None:
        """Flush if data has waited ``flush_interval_s`` (or the clock stepped back)."""
        if self._dirty_since is None:
            return
        now = self._clock() if now is None else now
        waited = now - self._dirty_since
        if waited >= self._flush_interval_s or waited < 0:
            self.flush()

    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()
        self._dirty_since = None

    def close(self) -> None:
        """Flush and close; safe to call twice."""
        self._close_file()

    def _open(self, path: Path) -> None:
        try:
            file = open(path, "wb")  # noqa: SIM115 - held until close()
        except OSError as exc:
            raise OSError(
                exc.errno, f"cannot write {self._what} file {path}: {exc.strerror or exc}"
            ) from exc
        file.write(self._header)
        file.flush()  # a file on disk is always a valid (empty) one of its format
        self._file = file
        self._size = len(self._header)
        self._dirty_since = None
        self.paths.append(path)

    def _close_file(self) -> None:
        file, self._file = self._file, None
        self._dirty_since = None
        if file is not None:
            file.close()
