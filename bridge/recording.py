"""One recorded run: the folder, the run's file names, and the two writers of ``--record DIR``.

Every recorded run keeps two files in the folder, named for the time it started:

- ``imu-bridge-YYYYmmdd-HHMMSS.capture``: the raw device bytes with their arrival times
  (``bridge.sources.capture``), so the run replays bit-exactly with ``--capture``;
- ``imu-bridge-YYYYmmdd-HHMMSS.tlog``: every MAVLink packet the bridge sent and received
  (``bridge.tlog``), for pymavlink's tools and the ground stations' log viewers.

Both continue in numbered files (``...-1.capture``, ``...-1.tlog``) past ``max_file_bytes`` and
are flushed at least every ``flush_interval_s``. Two runs started in the same second get
``-b``, ``-c``, ... after the time, so no run overwrites another.

A recording never stops the bridge. Once its files are open, a write that fails (a full disk,
a file-size limit, a removed drive) stops the whole recording, both files, and the bridge runs
on: ``RunRecording.failed`` keeps the one-line reason and the handler given to
``set_failure_handler`` is called once with it, so the person running the bridge is told (the
files up to the failure stay readable). Only regular files are recorded to: a FIFO or device
of a run's name is refused when the file is opened, never waited on.
"""

from __future__ import annotations

import dataclasses
import stat
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

from bridge.regular_files import kind_of
from bridge.rotating_file import FailureHandler
from bridge.tlog import TlogWriter

if TYPE_CHECKING:
    from bridge.source_factory import SourceSettings
    from bridge.sources.capture import CaptureWriter

CAPTURE_SUFFIX = ".capture"
TLOG_SUFFIX = ".tlog"
DEFAULT_MAX_FILE_BYTES = 100_000_000
"""100 MB per file."""


class RecordingError(Exception):
    """The recording folder cannot be used; the message says why."""


@dataclass(frozen=True)
class RecordingSettings:
    """Where and how a run is recorded.

    ``folder``: created if missing. ``max_file_bytes``: size in bytes after which each file
    continues in a numbered one (None: never). ``flush_interval_s``: the longest, in seconds,
    recorded data waits before it is pushed to the OS (what a crash of the bridge may lose).
    ``prefix``: the start of every file name.
    """

    folder: Path
    max_file_bytes: int | None = DEFAULT_MAX_FILE_BYTES
    flush_interval_s: float = 1.0
    prefix: str = "imu-bridge"

    def __post_init__(self) -> None:
        if self.max_file_bytes is not None and self.max_file_bytes < 1024:
            raise ValueError(
                f"recording file size limit must be at least 1024 bytes, got {self.max_file_bytes}"
            )
        if not 0 < self.flush_interval_s <= 1.0:
            raise ValueError(
                f"recording flush interval must be in (0, 1] s, got {self.flush_interval_s}"
            )


def run_name(prefix: str, started: datetime) -> str:
    """The base name of a run's files: ``PREFIX-YYYYmmdd-HHMMSS`` in local time."""
    return f"{prefix}-{started:%Y%m%d-%H%M%S}"


class RunRecording:
    """The files of one recorded run, named when it is made (the folder is created then).

    ``source_settings(settings)`` records a source's bytes in the capture; ``open_tlog()``
    creates the tlog writer (give it to ``MavlinkEndpoint.attach_tlog``); ``attach_capture``
    takes the capture writer the source factory made, so that a failure of either stops both
    and is reported once (``set_failure_handler``, ``failed``). Raises ``RecordingError`` when
    the folder cannot be created or is a file.
    """

    def __init__(
        self,
        settings: RecordingSettings,
        started: datetime | None = None,
        tlog_clock: Callable[[], float] = time.time,
    ) -> None:
        self.settings = settings
        self._tlog_clock = tlog_clock
        folder = Path(settings.folder)
        if folder.exists() and not folder.is_dir():
            mode = folder.stat().st_mode
            what = "a file" if stat.S_ISREG(mode) else kind_of(mode)
            raise RecordingError(
                f"--record takes a folder, where each run keeps a capture and a tlog; "
                f"{folder} is {what}"
            )
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RecordingError(
                f"cannot create the recording folder {folder}: {exc.strerror or exc}"
            ) from exc
        base = run_name(settings.prefix, started or datetime.now())
        name = base
        for letter in "bcdefghijklmnopqrstuvwxyz":
            taken = (folder / f"{name}{suffix}" for suffix in (CAPTURE_SUFFIX, TLOG_SUFFIX))
            if not any(path.exists() for path in taken):
                break
            name = f"{base}-{letter}"
        else:
            raise RecordingError(f"too many recordings named {base} in {folder}")
        self.name = name
        self.capture_path = folder / f"{name}{CAPTURE_SUFFIX}"
        self.tlog_path = folder / f"{name}{TLOG_SUFFIX}"
        self.failed: str | None = None
        """Why the recording stopped on an error (None: it has not)."""
        self._on_failure: FailureHandler | None = None
        self._tlog: TlogWriter | None = None
        self._capture: CaptureWriter | None = None

    def set_failure_handler(self, handler: FailureHandler | None) -> None:
        """Call ``handler(reason)`` once, with a one-line reason, when the recording stops on
        an error (at once when it already has). The handler runs on the thread that wrote."""
        self._on_failure = handler
        if handler is not None and self.failed is not None:
            handler(self.failed)

    def attach_capture(self, writer: CaptureWriter) -> None:
        """Watch the capture writer of this run (``OpenedSource.source`` when recording)."""
        self._capture = writer
        writer.set_failure_handler(self._stopped)

    def _stopped(self, reason: str) -> None:
        if self.failed is not None:
            return
        self.failed = reason
        if self._tlog is not None:
            self._tlog.close()
        if self._capture is not None:
            self._capture.stop_recording()
        if self._on_failure is not None:
            self._on_failure(reason)

    def source_settings(self, settings: SourceSettings) -> SourceSettings:
        """``settings`` with the source's bytes recorded in this run's capture (the source
        factory wraps the source in a ``CaptureWriter``, which creates it at ``open``)."""
        return dataclasses.replace(
            settings,
            record=str(self.capture_path),
            record_max_bytes=self.settings.max_file_bytes,
        )

    def open_tlog(self) -> TlogWriter:
        """This run's tlog, created now; raises ``OSError`` naming it when it cannot be. A
        write error later stops the recording (``failed``) instead of raising."""
        tlog = TlogWriter(
            self.tlog_path,
            self.settings.max_file_bytes,
            flush_interval_s=self.settings.flush_interval_s,
            clock=self._tlog_clock,
        )
        self._tlog = tlog
        tlog.set_failure_handler(self._stopped)
        if self.failed is not None:
            tlog.close()
        return tlog

    def describe(self) -> str:
        """The log line that says where this run is recorded."""
        size = self.settings.max_file_bytes
        limit = "" if size is None else f", files of up to {size / 1e6:g} MB"
        return f"recording to {self.capture_path} and {self.tlog_path}{limit}"
