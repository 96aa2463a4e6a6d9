"""Offline replay: a capture's records through the same pipeline as a live run.

A live run stamps each chunk of device bytes with its arrival time on the bridge clock; a
capture keeps those chunks with their arrival times. Replay hands the pipeline every record in
order on a virtual clock that reads the record's arrival time, so the timebase, the estimator,
the stream schedules and the health checks see exactly the timeline they saw live, only as fast
as the CPU allows. With ``realtime`` the records are paced to their recorded times on the wall
clock and MAVLink goes out as in a live run; the virtual clock still drives the pipeline, so the
output is the same either way.

The outputs are the CSV of estimates (``bridge.estimate_csv``), a MAVLink tlog of what the
endpoint sent and received (``bridge.tlog``, stamped with the record times) and, optionally,
live MAVLink connections. Nothing depends on the wall clock, so two replays with the same
settings write byte-identical files.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from bridge.estimate_csv import EstimateCsvWriter
from bridge.mavlink.endpoint import MavlinkEndpoint
from bridge.pipeline import Pipeline
from bridge.records import Estimate, ImuSample
from bridge.settings import PipelineSettings
from bridge.sources.base import SourceError, SourceEvent
from bridge.sources.capture import MAGIC, PACE_SLACK_S, CaptureRecord, iter_capture
from bridge.tlog import TlogWriter

log = logging.getLogger(__name__)

_RECORD_HEADER_BYTES = 12
"""time_us u64 + length u32 before each record's data (``bridge.sources.capture``)."""
PROGRESS_AFTER_S = 1.0
"""The progress line appears once a replay has run this long (wall seconds): long replays."""
_PROGRESS_INTERVAL_S = 0.25
_PROGRESS_CHECK_RECORDS = 64


class VirtualClock:
    """The replay's clock: seconds since capture start, set to each record's arrival time."""

    def __init__(self) -> None:
        self.time_s = 0.0

    def __call__(self) -> float:
        return self.time_s


class ReplaySource:
    """A ``ByteSource`` that hands out a capture's records and moves ``clock`` to each one's
    arrival time; with ``realtime`` it waits for the record's time on the wall clock first,
    unless it is due within ``PACE_SLACK_S``: records come one per read (each moves the
    virtual clock), but a run of them due close together goes out without a sleep each.

    Host commands are dropped (a recording cannot answer). ``truncated_bytes`` counts an
    incomplete last record (a recorder killed mid-write) once the file is read to its end.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        clock: VirtualClock,
        realtime: bool = False,
        on_record: Callable[[ReplaySource], None] | None = None,
    ) -> None:
        self._path = os.fspath(path)
        self._clock = clock
        self._realtime = realtime
        self._on_record = on_record
        self._records: Iterator[CaptureRecord] | None = None
        self._pending: CaptureRecord | None = None
        self._wall_start_s: float | None = None
        self._finished = False
        self.file_bytes = 0
        self.bytes_read = len(MAGIC)
        """File bytes consumed so far (magic line, record headers and data)."""
        self.records = 0
        self.data_bytes = 0
        self.first_time_s = math.nan
        self.last_time_s = math.nan
        self.truncated_bytes = 0
        self.write_bytes_dropped = 0

    @property
    def path(self) -> str:
        return self._path

    @property
    def description(self) -> str:
        pace = "real time" if self._realtime else "as fast as possible"
        return f"replay of {Path(self._path).name} ({pace})"

    @property
    def connected(self) -> bool:
        return self._records is not None and not self._finished

    @property
    def finished(self) -> bool:
        return self._finished

    @property
    def duration_s(self) -> float:
        """Seconds of recording from the first record to the last replayed so far."""
        return 0.0 if self.records == 0 else self.last_time_s - self.first_time_s

    def open(self) -> None:
        if self._records is not None:
            return
        try:
            self.file_bytes = os.path.getsize(self._path)
        except OSError:
            self.file_bytes = 0  # iter_capture raises the clear error below
        records = iter_capture(self._path)
        # The generator checks the file on its first step: do it now, so a bad file fails here.
        first = next(records, None)
        self._records = records
        self._pending = first
        if first is None:
            self._finish()

    def read(self, timeout_s: float) -> bytes:
        if self._records is None:
            raise SourceError(f"{self.description}: read() before open()")
        if self._finished:
            if self._realtime:
                time.sleep(max(0.0, timeout_s))
            return b""
        if self._pending is None:
            self._pending = next(self._records, None)
            if self._pending is None:
                self._finish()
                return b""
        record = self._pending
        if self._realtime:
            now = time.monotonic()
            if self._wall_start_s is None:
                self._wall_start_s = now - record.time_s
            due_s = self._wall_start_s + record.time_s
            if due_s > now + PACE_SLACK_S:
                time.sleep(min(due_s - now, max(0.0, timeout_s)))
                if time.monotonic() + PACE_SLACK_S < due_s:
                    return b""
        self._pending = None
        self._clock.time_s = record.time_s
        if self.records == 0:
            self.first_time_s = record.time_s
        self.last_time_s = record.time_s
        self.records += 1
        self.data_bytes += len(record.data)
        self.bytes_read += _RECORD_HEADER_BYTES + len(record.data)
        if self._on_record is not None and self.records % _PROGRESS_CHECK_RECORDS == 0:
            self._on_record(self)
        return record.data

    def write(self, data: bytes) -> None:
        self.write_bytes_dropped += len(data)

    def drain_events(self) -> list[SourceEvent]:
        return []

    def close(self) -> None:
        records, self._records = self._records, None
        if records is not None and not self._finished:
            self._finished = True
            close = getattr(records, "close", None)  # the generator's file
            if close is not None:
                close()

    def _finish(self) -> None:
        self._finished = True
        if self.file_bytes:
            self.truncated_bytes = max(0, self.file_bytes - self.bytes_read)


class _OfflineEndpoint(MavlinkEndpoint):
    """The endpoint of a replay with no MAVLink output: it stays closed, so it builds and
    sends nothing (the pipeline still hands it every sample and estimate)."""

    def open(self) -> None:
        if self.settings.outputs:
            super().open()


class ProgressLine:
    """A one-line progress report on a terminal (``\\r``-rewritten): percent of the file,
    recorded seconds and speed as a multiple of real time. Silent on anything but a terminal
    and during the first ``PROGRESS_AFTER_S`` of a replay."""

    def __init__(self, stream: TextIO, enabled: bool | None = None) -> None:
        self._stream = stream
        self._enabled = stream.isatty() if enabled is None else enabled
        self._start_s = time.monotonic()
        self._last_s = self._start_s
        self._shown = False

    def update(self, source: ReplaySource) -> None:
        if not self._enabled:
            return
        now = time.monotonic()
        if now - self._start_s < PROGRESS_AFTER_S or now - self._last_s < _PROGRESS_INTERVAL_S:
            return
        self._last_s = now
        share = source.bytes_read / source.file_bytes if source.file_bytes else 0.0
        speed = source.duration_s / (now - self._start_s)
        self._stream.write(
            f"\rreplay {100.0 * share:5.1f}%  {source.duration_s:8.1f} s  x{speed:.1f} real time "
        )
        self._stream.flush()
        self._shown = True

    def done(self) -> None:
        if self._shown:
            self._stream.write("\n")
            self._stream.flush()


@dataclass(frozen=True)
class ReplaySettings:
    """What a replay reads and writes.

    ``capture``: the capture file. ``realtime``: pace records to their recorded times (wall
    clock) instead of as fast as possible. ``csv_path``/``tlog_path``: the estimate CSV and the
    MAVLink tlog to write (None: not written). ``outputs``: MAVLink connection strings to send
    to while replaying (empty: none). ``progress``: show the progress line (None: on a
    terminal only).
    """

    capture: str
    realtime: bool = False
    csv_path: str | None = None
    tlog_path: str | None = None
    outputs: tuple[str, ...] = ()
    progress: bool | None = None


@dataclass(frozen=True)
class ReplayResult:
    """What a replay did. ``duration_s``: recorded seconds replayed; ``elapsed_s``: wall
    seconds it took; ``speed``: their ratio (multiple of real time)."""

    samples: int
    records: int
    duration_s: float
    elapsed_s: float
    frames_ok: int
    frames_corrupt: int
    samples_lost: int
    bytes_skipped: int
    truncated_bytes: int
    csv_rows: int

    @property
    def speed(self) -> float:
        return self.duration_s / self.elapsed_s if self.elapsed_s > 0 else math.inf

    def summary(self) -> str:
        tail = (
            f"; truncated tail of {self.truncated_bytes} bytes ignored"
            if self.truncated_bytes
            else ""
        )
        return (
            f"replayed {self.samples} samples ({self.records} records, {self.duration_s:.1f} s "
            f"recorded) in {self.elapsed_s:.2f} s: x{self.speed:.1f} real time; "
            f"{self.frames_corrupt} corrupt frames, {self.samples_lost} lost samples, "
            f"{self.bytes_skipped} bytes skipped{tail}"
        )


def _sink_socket() -> socket.socket:
    """A local UDP socket nobody reads: the output a replay with a tlog and no MAVLink output
    sends to, so that every message is built, sent and logged (a udpout output has its one
    client, the destination, from the start), and the datagrams end in the kernel's buffer."""
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    return sink


def run_replay(
    replay: ReplaySettings,
    settings: PipelineSettings,
    stop: threading.Event | None = None,
    progress_stream: TextIO | None = None,
) -> ReplayResult:
    """Replay ``replay.capture`` through a pipeline built from ``settings`` (its endpoint's
    outputs replaced by ``replay.outputs``). Raises ``SourceError`` for an unreadable capture,
    ``EndpointError`` for an output that cannot open, ``OSError`` for an output file."""
    outputs = replay.outputs
    discard = None
    if not outputs and replay.tlog_path is not None:
        discard = _sink_socket()
        outputs = (f"udpout:127.0.0.1:{discard.getsockname()[1]}",)
    # The clock is the capture's, moved by each record: a hold would sleep in wall time.
    settings = dataclasses.replace(
        settings,
        endpoint=dataclasses.replace(settings.endpoint, outputs=outputs),
        read_hold_max_s=0.0,
    )
    clock = VirtualClock()
    progress = ProgressLine(
        progress_stream if progress_stream is not None else _stderr(), replay.progress
    )
    source = ReplaySource(replay.capture, clock, replay.realtime, progress.update)
    endpoint = _OfflineEndpoint(settings.endpoint, clock=clock)
    with contextlib.ExitStack() as stack:
        if discard is not None:
            stack.callback(discard.close)
        csv_writer: EstimateCsvWriter | None = None
        if replay.csv_path is not None:
            fh = stack.enter_context(open(replay.csv_path, "w", encoding="utf-8", newline=""))
            csv_writer = EstimateCsvWriter(fh)
        if replay.tlog_path is not None:
            # One file, stamped on the virtual clock: the recorded times, the same every run.
            tlog = TlogWriter(Path(replay.tlog_path), None, clock=clock)
            stack.callback(tlog.close)
            endpoint.attach_tlog(tlog)
            stack.callback(endpoint.attach_tlog, None)

        def sink(sample: ImuSample, estimate: Estimate) -> None:
            if csv_writer is not None:
                csv_writer.write(estimate)

        pipeline = Pipeline(
            source,
            settings,
            clock=clock,
            endpoint=endpoint,
            estimate_sink=sink if csv_writer is not None else None,
        )
        started_s = time.monotonic()
        try:
            pipeline.run(stop=stop)
        finally:
            progress.done()
        elapsed_s = time.monotonic() - started_s
    d = pipeline.decoder.stats
    return ReplayResult(
        samples=pipeline.stats.samples,
        records=source.records,
        duration_s=source.duration_s,
        elapsed_s=elapsed_s,
        frames_ok=d.frames_ok,
        frames_corrupt=d.frames_corrupt,
        samples_lost=d.samples_lost,
        bytes_skipped=d.bytes_skipped,
        truncated_bytes=source.truncated_bytes,
        csv_rows=0 if csv_writer is None else csv_writer.rows,
    )


def _stderr() -> TextIO:
    import sys

    return sys.stderr
