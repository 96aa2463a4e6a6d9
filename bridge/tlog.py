"""MAVLink telemetry logs (``.tlog``), as MAVProxy and the ground stations write them.

A tlog is the packets one after the other, each preceded by its time: an 8-byte big-endian
unsigned count of microseconds since the UNIX epoch, then the packet exactly as on the wire
(MAVLink 1 or 2, signature included). pymavlink reads it (``mavutil.mavlink_connection(path)``,
``mavlogdump.py``, ``mavsummarize.py``), and so do QGroundControl's and Mission Planner's log
players.

``TlogWriter`` writes one, continued in numbered files past a size limit and flushed regularly
(``bridge.rotating_file``); ``iter_tlog`` reads one back without pymavlink, for checks and for a
truncated tail, which it counts instead of failing on.
"""

from __future__ import annotations

import logging
import struct
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from bridge.regular_files import open_for_reading
from bridge.rotating_file import FailureHandler, RotatingFile

log = logging.getLogger(__name__)

_STAMP = struct.Struct(">Q")
_V1_MAGIC = 0xFE
_V2_MAGIC = 0xFD
_V1_OVERHEAD = 8
"""MAVLink 1: magic, len, seq, sysid, compid, msgid, payload, 2 CRC bytes."""
_V2_OVERHEAD = 12
"""MAVLink 2: magic, len, incompat, compat, seq, sysid, compid, 3 msgid bytes, payload, CRC."""
_V2_SIGNED = 0x01
_V2_SIGNATURE_LEN = 13


class TlogWriter:
    """Writes MAVLink packets to a tlog at ``path``, created (or truncated) at once.

    ``write(packet, time_s)`` stamps the packet with ``time_s`` (UNIX seconds) when given, else
    with ``clock()`` (UNIX seconds, ``time.time`` by default: a replay injects its own clock, so
    its log carries the recorded times and is the same every time). Stamps never go backwards:
    a clock that steps back repeats the last stamp. ``max_bytes`` None never rotates; otherwise
    the log continues in ``NAME-1.tlog``, ``NAME-2.tlog``, ... (``paths``). Data is flushed to
    the OS once it has waited ``flush_interval_s`` on ``clock`` (at the next ``write`` or
    ``flush_if_due``), so a kill of the bridge loses at most about that much.

    Writing never raises once the log is open: a full disk or another write error stops the
    log (``failed``, the failure handler) and later packets are ignored, so the endpoint that
    logs through it carries on. Only a regular file is written (a FIFO is refused at once).
    """

    def __init__(
        self,
        path: Path,
        max_bytes: int | None,
        flush_interval_s: float = 1.0,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self._clock = clock
        self._file = RotatingFile(
            Path(path), max_bytes, b"", "tlog", flush_interval_s=flush_interval_s, clock=clock
        )
        self._last_us = 0
        self.packets_written = 0
        self._file.open()

    @property
    def path(self) -> Path:
        """The file being written."""
        return self._file.path

    @property
    def paths(self) -> list[Path]:
        """Every file of this log so far, in order."""
        return list(self._file.paths)

    @property
    def closed(self) -> bool:
        return not self._file.is_open

    @property
    def failed(self) -> str | None:
        """Why the log stopped on an error (a full disk...), None while it has not."""
        return self._file.failed

    def set_failure_handler(self, handler: FailureHandler | None) -> None:
        """Call ``handler(reason)`` once, with a one-line reason, when the log stops on an
        error (at once when it already has)."""
        self._file.set_failure_handler(handler)

    def write(self, packet: bytes, time_s: float | None = None) -> None:
        """Log one packet (its wire bytes) at ``time_s`` UNIX seconds, or now by ``clock``.
        Does nothing once closed."""
        if not self._file.is_open:
            return
        stamp_s = self._clock() if time_s is None else time_s
        time_us = max(self._last_us, round(stamp_s * 1e6), 0)
        self._last_us = time_us
        if self._file.write(_STAMP.pack(time_us) + bytes(packet)):
            self.packets_written += 1

    def flush_if_due(self) -> None:
        """Flush if data has waited the flush interval; call it when idle (the endpoint's tick)."""
        self._file.flush_if_due()

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        """Flush and close; later writes are ignored. Safe to call twice."""
        self._file.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


@dataclass(frozen=True, slots=True)
class TlogRecord:
    """One logged packet: its stamp in UNIX seconds and its wire bytes."""

    time_s: float
    packet: bytes


@dataclass
class TlogReadStats:
    """What ``iter_tlog`` met: complete packets, and the bytes of an incomplete or unframed
    tail it stopped at (0 for a clean file)."""

    packets: int = 0
    truncated_bytes: int = 0


def packet_length(data: bytes) -> int | None:
    """The length of the MAVLink packet at the start of ``data`` from its header, or None when
    ``data`` does not start with a packet's magic byte or is too short to tell."""
    if not data:
        return None
    if data[0] == _V1_MAGIC and len(data) >= 2:
        return _V1_OVERHEAD + data[1]
    if data[0] == _V2_MAGIC and len(data) >= 3:
        signed = data[2] & _V2_SIGNED
        return _V2_OVERHEAD + data[1] + (_V2_SIGNATURE_LEN if signed else 0)
    return None


def iter_tlog(path: Path, stats: TlogReadStats | None = None) -> Iterator[TlogRecord]:
    """The complete packets of a tlog, in order, framed by their MAVLink headers (CRCs are not
    checked: that is pymavlink's job). Stops at the first incomplete or unframed record, counting
    its bytes in ``stats.truncated_bytes`` and logging a warning."""
    stats = stats if stats is not None else TlogReadStats()
    file, _ = open_for_reading(path, "tlog")
    with file:
        data = file.read()
    offset = 0
    while offset < len(data):
        start = offset + _STAMP.size
        length = packet_length(data[start : start + 3])
        if length is None or start + length > len(data):
            stats.truncated_bytes = len(data) - offset
            log.warning(
                "tlog %s ends in an incomplete or unframed packet after %d packets "
                "(%d bytes ignored)",
                path,
                stats.packets,
                stats.truncated_bytes,
            )
            return
        (time_us,) = _STAMP.unpack_from(data, offset)
        stats.packets += 1
        yield TlogRecord(time_s=time_us / 1e6, packet=data[start : start + length])
        offset = start + length
