"""Recording and replay of raw device bytes, so a session can be reproduced exactly.

``CaptureWriter`` wraps a live source and appends every chunk its ``read()`` returned, stamped
with its arrival time; ``CaptureSource`` plays such a file back as a ``ByteSource`` at the recorded
pace (or faster), so the frames, units, calibration and estimator stages see the same bytes with
the same timing as in the recorded session. A long recording can be continued in numbered files
past a size limit (``bridge.rotating_file``); each of them is a capture of its own. Host
commands are not recorded: a capture is what the device said, not what it was told.

File format, version 1 (all integers little-endian)::

    magic      b"IMUBRIDGE-CAPTURE 1\\n"                     (20 bytes)
    record*    time_us  u64   arrival time, microseconds since capture start
               length   u32   number of data bytes that follow
               data     length bytes, exactly as the source returned them

A file ends after any complete record. A recorder that died mid-write leaves a truncated tail (a
partial header or fewer data bytes than ``length``); replay counts it in ``truncated_bytes``, logs
it and finishes cleanly after the last complete record.
"""

from __future__ import annotations

import logging
import math
import os
import struct
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from bridge.regular_files import NotARegularFile, open_for_reading
from bridge.rotating_file import FailureHandler, RotatingFile
from bridge.sources.base import ByteSource, SourceError, SourceEvent

log = logging.getLogger(__name__)

MAGIC = b"IMUBRIDGE-CAPTURE 1\n"
"""First bytes of every capture file (format version 1)."""
_MAGIC_PREFIX = b"IMUBRIDGE-CAPTURE "
_RECORD_HEADER = struct.Struct("<QI")
_FLUSH_INTERVAL_S = 1.0
"""How often the writer pushes buffered records to the OS, bounding loss on a crash."""


@dataclass(frozen=True, slots=True)
class CaptureRecord:
    """One recorded chunk: ``time_s`` since capture start and the bytes that arrived then."""

    time_s: float
    data: bytes


class _RecordReader:
    """Reads records from an open capture file positioned just after the magic line."""

    def __init__(self, file: BinaryIO, path: str) -> None:
        self._file = file
        self._path = path
        self.records = 0
        self.truncated_bytes = 0
        """Bytes of an incomplete record at the end of the file (0 for a clean file)."""
        self.exhausted = False

    def next(self) -> CaptureRecord | None:
        if self.exhausted:
            return None
        header = self._file.read(_RECORD_HEADER.size)
        if len(header) < _RECORD_HEADER.size:
            self._end(len(header), "a partial record header")
            return None
        time_us, length = _RECORD_HEADER.unpack(header)
        data = self._file.read(length)
        if len(data) < length:
            self._end(
                _RECORD_HEADER.size + len(data),
                f"a record of {length} bytes with only {len(data)} present",
            )
            return None
        self.records += 1
        return CaptureRecord(time_s=time_us / 1e6, data=data)

    def _end(self, tail_bytes: int, what: str) -> None:
        self.exhausted = True
        if tail_bytes:
            self.truncated_bytes = tail_bytes
            log.warning(
                "capture %s is truncated after record %d: %s (%d bytes ignored)",
                self._path,
                self.records,
                what,
                tail_bytes,
            )


def _open_capture(path: str) -> BinaryIO:
    """Open a capture for reading and check its magic line, or raise ``SourceError``."""
    try:
        file, _ = open_for_reading(path, "capture file")
    except FileNotFoundError:
        raise SourceError(f"capture file {path} not found") from None
    except NotARegularFile as exc:
        raise SourceError(exc.strerror) from None
    except OSError as exc:
        raise SourceError(f"cannot read capture file {path}: {exc.strerror or exc}") from exc
    head = file.read(len(MAGIC))
    if head != MAGIC:
        file.close()
        if head.startswith(_MAGIC_PREFIX):
            raise SourceError(
                f"capture file {path} has an unsupported format version "
                f"{head[len(_MAGIC_PREFIX) :].strip()!r}; this version reads {MAGIC.strip()!r}"
            )
        raise SourceError(
            f"{path} is not an imu-bridge capture: expected it to start with {MAGIC!r}, "
            f"found {head[: len(MAGIC)]!r}"
        )
    return file


def iter_capture(path: str | os.PathLike[str]) -> Iterator[CaptureRecord]:
    """All complete records of a capture, in file order; raises ``SourceError`` like replay."""
    name = os.fspath(path)
    with _open_capture(name) as file:
        reader = _RecordReader(file, name)
        while (record := reader.next()) is not None:
            yield record


class CaptureWriter:
    """A ``ByteSource`` that passes another one through and records what it reads.

    The file is created by ``open()`` (after the wrapped source opened), and the capture clock
    starts then. ``close()`` closes both the file and the wrapped source. With ``max_bytes`` the
    capture continues in ``NAME-1.EXT``, ``NAME-2.EXT``, ... once a file would pass that size
    (``paths``); each file is a capture of its own, its times counted from its own start, so it
    replays on its own (a frame cut by the change of file is counted by the decoder as skipped
    bytes). Records are flushed to the OS once they have waited ``flush_interval_s``.

    A failed write after ``open`` (a full disk) never reaches the reader: recording stops,
    ``failed`` says why, the failure handler is told once, and ``read`` goes on passing the
    source's bytes through. Only a regular file is recorded to (a FIFO is refused at ``open``).
    """

    def __init__(
        self,
        source: ByteSource,
        path: str | os.PathLike[str],
        clock: Callable[[], float] = time.monotonic,
        max_bytes: int | None = None,
        flush_interval_s: float = _FLUSH_INTERVAL_S,
    ) -> None:
        self._source = source
        self._path = os.fspath(path)
        self._clock = clock
        self._file = RotatingFile(
            Path(self._path),
            max_bytes,
            MAGIC,
            "capture",
            flush_interval_s=flush_interval_s,
            clock=clock,
        )
        self._start_s = 0.0
        self.records_written = 0
        self.bytes_recorded = 0

    @property
    def path(self) -> str:
        """The file being written."""
        return os.fspath(self._file.path)

    @property
    def paths(self) -> list[Path]:
        """Every file of this capture so far, in order."""
        return list(self._file.paths)

    @property
    def source(self) -> ByteSource:
        return self._source

    @property
    def failed(self) -> str | None:
        """Why recording stopped on an error (a full disk...), None while it has not; the
        source is read and passed on all the same."""
        return self._file.failed

    def set_failure_handler(self, handler: FailureHandler | None) -> None:
        """Call ``handler(reason)`` once, with a one-line reason, when recording stops on an
        error (at once when it already has)."""
        self._file.set_failure_handler(handler)

    @property
    def description(self) -> str:
        return f"{self._source.description}, recording to {self._path}"

    @property
    def connected(self) -> bool:
        return self._source.connected

    @property
    def finished(self) -> bool:
        return self._source.finished

    def open(self) -> None:
        self._source.open()
        try:
            self._file.open()
        except OSError as exc:
            self._source.close()
            raise SourceError(exc.strerror or str(exc)) from exc
        self._start_s = self._clock()

    def read(self, timeout_s: float) -> bytes:
        data = self._source.read(timeout_s)
        file = self._file
        if not file.is_open:
            return data
        if data:
            now = self._clock()
            size = _RECORD_HEADER.size + len(data)
            if not file.room_for(size):
                if not file.rotate():
                    return data  # recording stopped (``failed``); the bytes still go on
                self._start_s = now
            time_us = max(0, round((now - self._start_s) * 1e6))
            if file.write(_RECORD_HEADER.pack(time_us, len(data)) + data):
                self.records_written += 1
                self.bytes_recorded += len(data)
        else:
            file.flush_if_due()
        return data

    def write(self, data: bytes) -> None:
        self._source.write(data)

    def drain_events(self) -> list[SourceEvent]:
        return self._source.drain_events()

    def flush(self) -> None:
        self._file.flush()

    def stop_recording(self) -> None:
        """Close the capture file and record no more; the source stays open and is passed on."""
        self._file.close()

    def close(self) -> None:
        try:
            self._file.close()
        finally:
            self._source.close()


PACE_SLACK_S = 0.002
"""A paced replay hands out a record up to this early rather than sleep for it: a sleep and a
turn of the reader's loop per record would cost more than the record (at 1 kHz, one per
millisecond), and 2 ms is within what the USB link itself adds (it delivers every 1 ms)."""
MAX_RECORDS_PER_READ = 256
"""At most this many due records are joined into one read, so a replay that fell behind
catches up in bounded pieces."""


class CaptureSource:
    """Replays a capture file as a ``ByteSource``.

    ``speed`` scales the recorded pace: 1.0 real time, 2.0 twice as fast, 0 or ``inf`` as fast
    as the reader asks. Pacing starts at the first ``read()``, so a slow start-up elsewhere in the
    pipeline does not make the first chunks burst out late. Paced, each ``read()`` returns every
    record due by then (and those due within ``PACE_SLACK_S``) joined in order, and sleeps only
    when the next is due later than that; as fast as possible, it returns one recorded chunk,
    exactly as it was recorded. ``finished`` turns True once the last complete record was
    delivered; a truncated tail is counted in ``truncated_bytes``.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        speed: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if math.isnan(speed) or speed < 0:
            raise ValueError(
                f"capture replay speed must be >= 0 (0 = as fast as possible), got {speed}"
            )
        self._path = os.fspath(path)
        self._speed = speed
        self._clock = clock
        self._file: BinaryIO | None = None
        self._reader: _RecordReader | None = None
        self._pending: CaptureRecord | None = None
        self._start_s: float | None = None
        self._finished = False
        self.bytes_replayed = 0
        self.write_bytes_dropped = 0
        """Host command bytes the pipeline sent to the replay; a recording cannot answer them."""

    @property
    def path(self) -> str:
        return self._path

    @property
    def description(self) -> str:
        pace = "as fast as possible" if self._as_fast_as_possible else f"x{self._speed:g}"
        return f"capture {Path(self._path).name} ({pace})"

    @property
    def connected(self) -> bool:
        return self._reader is not None and not self._finished

    @property
    def finished(self) -> bool:
        return self._finished

    @property
    def records_replayed(self) -> int:
        return 0 if self._reader is None else self._reader.records - (self._pending is not None)

    @property
    def truncated_bytes(self) -> int:
        return 0 if self._reader is None else self._reader.truncated_bytes

    @property
    def _as_fast_as_possible(self) -> bool:
        return self._speed == 0 or math.isinf(self._speed)

    def open(self) -> None:
        if self._file is not None:
            return
        self._file = _open_capture(self._path)
        self._reader = _RecordReader(self._file, self._path)

    def read(self, timeout_s: float) -> bytes:
        if self._reader is None:
            raise SourceError(f"{self.description}: read() before open()")
        if self._finished:
            time.sleep(max(0.0, timeout_s))
            return b""
        now = self._clock()
        if self._start_s is None:
            self._start_s = now
        if self._pending is None:
            self._pending = self._reader.next()
            if self._pending is None:
                self._finish()
                return b""
        if self._as_fast_as_possible:
            record, self._pending = self._pending, None
            self.bytes_replayed += len(record.data)
            return record.data
        if self._due_s(self._pending) > now + PACE_SLACK_S:
            wait_s = min(self._due_s(self._pending) - now, max(0.0, timeout_s))
            time.sleep(wait_s)
            now = self._clock()
            if self._due_s(self._pending) > now + PACE_SLACK_S:
                return b""
        return self._take_due(now)

    def _due_s(self, record: CaptureRecord) -> float:
        """When ``record`` is due on ``clock`` (pacing starts at the first read)."""
        assert self._start_s is not None
        return self._start_s + record.time_s / self._speed

    def _take_due(self, now: float) -> bytes:
        """The pending record and every one after it due by ``now + PACE_SLACK_S`` (at most
        ``MAX_RECORDS_PER_READ``), joined; the first not yet due stays pending."""
        assert self._reader is not None and self._pending is not None
        chunks = [self._pending.data]
        self._pending = None
        while len(chunks) < MAX_RECORDS_PER_READ:
            record = self._reader.next()
            if record is None:
                break
            if self._due_s(record) > now + PACE_SLACK_S:
                self._pending = record
                break
            chunks.append(record.data)
        data = chunks[0] if len(chunks) == 1 else b"".join(chunks)
        self.bytes_replayed += len(data)
        return data

    def write(self, data: bytes) -> None:
        self.write_bytes_dropped += len(data)

    def drain_events(self) -> list[SourceEvent]:
        return []

    def close(self) -> None:
        file, self._file = self._file, None
        if file is not None:
            file.close()

    def _finish(self) -> None:
        if not self._finished:
            self._finished = True
            log.info("capture %s finished", self._path)
        self.close()
