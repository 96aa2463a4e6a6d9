"""Bytes from the device -> typed records, for either wire format, with every loss counted.

``FrameDecoder.feed`` takes whatever the source read (any chunking: a frame may arrive split
over many reads) and returns the complete records in stream order. It never raises on bad
input: corrupt frames, skipped bytes, sequence gaps and device restarts go into ``stats``.

Auto-detection ("auto"): until a format is decided, both framings run side by side over the
incoming bytes; the first to produce 3 consecutive valid frames (binary: packets with a good
CRC; text: lines that parse) wins, and those 3 frames are returned. Bytes before them count as
skipped, not corrupt, since nothing is known about the stream yet. Blank lines and empty binary
frames (two delimiters in a row) are neither valid nor corrupt: their bytes count as skipped.

Sequence numbers (binary): the firmware numbers all its packets with one 16-bit counter, so the
gap is computed over every packet: lost = (seq - last_seq - 1) mod 65536. A step backwards (seq
not ahead of the last one within half the counter range), an INFO with seq 0 that does not
simply follow 65535, or a SAMPLE whose firmware micros are behind the previous SAMPLE's is a
device restart: it is counted in ``device_restarts`` and no loss is counted. The loss before each
sample is also put into ``RawSample.lost_before``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from bridge.protocol.binary import PacketError, decode_packet_with_seq
from bridge.protocol.cobs import CobsError, cobs_decode
from bridge.protocol.text import MAX_LINE_LEN, TextFrameError, parse_line
from bridge.records import DeviceInfo, Frame, RawSample

FORMATS = ("auto", "text", "binary")
MAX_BINARY_FRAME = 512
"""A binary frame (COBS bytes) longer than this without a 0x00 is discarded as corrupt."""
MAX_TEXT_FRAME = MAX_LINE_LEN
"""A text line longer than this without a newline is discarded as corrupt."""
DETECT_FRAMES = 3
"""Consecutive valid frames that decide the format in "auto" mode."""

_SEQ_MASK = 0xFFFF
_SEQ_HALF = 0x8000
_TIME_MASK = 0xFFFFFFFF
_TIME_HALF = 0x80000000


@dataclass(slots=True)
class DecoderStats:
    """Counters since the decoder was created (``reset`` keeps them)."""

    frames_ok: int = 0
    """Valid frames returned (samples, INFO, TEXT, commands)."""
    frames_corrupt: int = 0
    """Frames that failed to decode after the format was known (incl. overlong frames)."""
    bytes_skipped: int = 0
    """Bytes that are not part of a returned frame: corrupt frames with their delimiters,
    empty frames and blank lines, everything before detection, partial data dropped by reset."""
    samples_lost: int = 0
    """Packets missing from the sequence numbers (binary); nearly all of them are samples."""
    device_restarts: int = 0
    """Sequence restarts seen (firmware reboot) within one connection."""
    format: str | None = None
    """The format in use, "text" or "binary"; None while "auto" has not decided yet."""
    last_error: str = ""
    """Why the most recent corrupt frame was rejected."""


def _is_blank(line: bytes) -> bool:
    """A line of nothing but blanks (and the CR of a CRLF): skipped, not corrupt."""
    return not line.strip(b" \t\r")


class _Probe:
    """One framing's view of the stream while the format is undecided."""

    __slots__ = ("delim", "discarding", "limit", "name", "neutral", "pos", "run", "run_start")

    def __init__(self, name: str, delim: bytes, limit: int) -> None:
        self.name = name
        self.delim = delim
        self.limit = limit
        self.pos = 0
        """Start of the next (incomplete) frame in the probe buffer."""
        self.discarding = False
        """The incomplete frame is already longer than ``limit``: skip to the next delimiter."""
        self.run: list[tuple[int | None, Frame]] = []
        """(seq, record) of the consecutive valid frames seen last."""
        self.run_start = 0
        self.neutral = 0
        """Bytes of empty frames / blank lines inside the run (counted as skipped on lock)."""


class FrameDecoder:
    """Stateful decoder of one device stream; ``fmt`` is "auto", "text" or "binary"."""

    def __init__(self, fmt: str = "auto") -> None:
        if fmt not in FORMATS:
            raise ValueError(f"unknown wire format {fmt!r}: expected one of {', '.join(FORMATS)}")
        self._fmt = fmt
        self._stats = DecoderStats(format=None if fmt == "auto" else fmt)
        self._tail = b""
        self._discarding = False
        self._last_seq: int | None = None
        self._last_time_us: int | None = None
        self._pending_lost = 0
        self._start_detection()

    @property
    def fmt(self) -> str:
        """The format asked for ("auto", "text" or "binary"); ``stats.format`` is the one in use."""
        return self._fmt

    @property
    def pending_bytes(self) -> int:
        """Bytes held back: an incomplete frame, or undecided bytes while detecting."""
        return len(self._tail) + len(self._probe_buf)

    @property
    def stats(self) -> DecoderStats:
        """The live counters (not a copy: ``dataclasses.replace(stats)`` keeps a snapshot)."""
        return self._stats

    def reset(self) -> None:
        """Forget partial data and the last sequence number (after a reconnect); keep counters.

        In "auto" mode the format is detected again, since the device may have changed.
        """
        self._stats.bytes_skipped += len(self._tail) + len(self._probe_buf)
        self._tail = b""
        self._discarding = False
        self._last_seq = None
        self._last_time_us = None
        self._pending_lost = 0
        if self._fmt == "auto":
            self._stats.format = None
        self._start_detection()

    def feed(self, data: bytes, arrival_s: float) -> list[Frame]:
        """Decode ``data`` (any chunk of the stream) received at ``arrival_s`` (bridge clock).

        Returns the records completed by this chunk, in stream order, stamped ``arrival_s``
        (the time the end of the frame arrived). Never raises on bad input.
        """
        out: list[Frame] = []
        if not data:
            return out
        if type(data) is not bytes:
            data = bytes(data)
        fmt = self._stats.format
        if fmt is None:
            rest = self._detect(data, arrival_s, out)
            if not rest:
                return out
            data = rest
            fmt = self._stats.format
        if fmt == "binary":
            self._feed_binary(data, arrival_s, out)
        else:
            self._feed_text(data, arrival_s, out)
        return out

    # -- binary ----------------------------------------------------------------------------

    def _feed_binary(self, data: bytes, arrival_s: float, out: list[Frame]) -> None:
        stats = self._stats
        if self._tail:
            data = self._tail + data
        parts = data.split(b"\x00")
        tail = parts.pop()
        for part in parts:
            if self._discarding:
                self._discarding = False
                stats.bytes_skipped += len(part) + 1
                continue
            n = len(part)
            if n == 0:
                stats.bytes_skipped += 1
                continue
            if n > MAX_BINARY_FRAME:
                self._overlong_binary(n + 1)
                continue
            try:
                seq, frame = decode_packet_with_seq(cobs_decode(part), arrival_s)
            except (CobsError, PacketError) as exc:
                stats.frames_corrupt += 1
                stats.bytes_skipped += n + 1
                stats.last_error = f"binary frame of {n} bytes: {exc}"
                continue
            out.append(self._track(seq, frame))
        if self._discarding:
            stats.bytes_skipped += len(tail)
            tail = b""
        elif len(tail) > MAX_BINARY_FRAME:
            self._overlong_binary(len(tail))
            self._discarding = True
            tail = b""
        self._tail = tail

    def _overlong_binary(self, skipped: int) -> None:
        stats = self._stats
        stats.frames_corrupt += 1
        stats.bytes_skipped += skipped
        stats.last_error = (
            f"binary frame longer than {MAX_BINARY_FRAME} bytes without a 0x00 delimiter: discarded"
        )

    def _track(self, seq: int, frame: Frame) -> Frame:
        """Count a valid binary frame, detect loss and restarts, stamp ``lost_before``."""
        stats = self._stats
        stats.frames_ok += 1
        last, self._last_seq = self._last_seq, seq
        time_us = frame.time_us if type(frame) is RawSample else None
        if last is not None:
            step = (seq - last) & _SEQ_MASK
            restart = (
                step == 0
                or step > _SEQ_HALF
                or (seq == 0 and step != 1 and type(frame) is DeviceInfo)
            )
            if not restart and time_us is not None and self._last_time_us is not None:
                restart = ((time_us - self._last_time_us) & _TIME_MASK) > _TIME_HALF
            if restart:
                stats.device_restarts += 1
                self._pending_lost = 0
                self._last_time_us = None
            elif step != 1:
                stats.samples_lost += step - 1
                self._pending_lost += step - 1
        if time_us is not None:
            self._last_time_us = time_us
            if self._pending_lost and type(frame) is RawSample:
                frame = dataclasses.replace(frame, lost_before=self._pending_lost)
                self._pending_lost = 0
        return frame

    # -- text ------------------------------------------------------------------------------

    def _feed_text(self, data: bytes, arrival_s: float, out: list[Frame]) -> None:
        stats = self._stats
        if self._tail:
            data = self._tail + data
        lines = data.split(b"\n")
        tail = lines.pop()
        for line in lines:
            if self._discarding:
                self._discarding = False
                stats.bytes_skipped += len(line) + 1
                continue
            n = len(line)
            if n > MAX_TEXT_FRAME:
                self._overlong_text(n + 1)
                continue
            try:
                frame = parse_line(line, arrival_s)
            except TextFrameError as exc:
                if _is_blank(line):
                    stats.bytes_skipped += n + 1  # a blank line: harmless, not corrupt
                    continue
                stats.frames_corrupt += 1
                stats.bytes_skipped += n + 1
                stats.last_error = str(exc)
                continue
            stats.frames_ok += 1
            out.append(frame)
        if self._discarding:
            stats.bytes_skipped += len(tail)
            tail = b""
        elif len(tail) > MAX_TEXT_FRAME:
            self._overlong_text(len(tail))
            self._discarding = True
            tail = b""
        self._tail = tail

    def _overlong_text(self, skipped: int) -> None:
        stats = self._stats
        stats.frames_corrupt += 1
        stats.bytes_skipped += skipped
        stats.last_error = (
            f"text line longer than {MAX_TEXT_FRAME} bytes without a newline: discarded"
        )

    # -- auto-detection --------------------------------------------------------------------

    def _start_detection(self) -> None:
        self._probe_buf = b""
        self._probe_times: list[tuple[int, float]] = []
        self._probes = (
            _Probe("binary", b"\x00", MAX_BINARY_FRAME),
            _Probe("text", b"\n", MAX_TEXT_FRAME),
        )

    def _detect(self, data: bytes, arrival_s: float, out: list[Frame]) -> bytes:
        """Run both framings over the undecided bytes. On a decision, lock the format, return
        the 3 deciding frames in ``out`` and the bytes after them (for the locked decoder);
        otherwise return b"" and keep what may still start a run."""
        buf = self._probe_buf + data
        self._probe_times.append((len(buf), arrival_s))
        winner: _Probe | None = None
        winner_end = 0
        for probe in self._probes:
            end = self._scan(probe, buf)
            if end is not None and (winner is None or end < winner_end):
                winner, winner_end = probe, end
        stats = self._stats
        if winner is None:
            cut = min(p.run_start if p.run else p.pos for p in self._probes)
            if cut:
                stats.bytes_skipped += cut
                buf = buf[cut:]
                for p in self._probes:
                    p.pos -= cut
                    p.run_start -= cut
                self._probe_times = [(e - cut, t) for e, t in self._probe_times if e > cut]
            self._probe_buf = buf
            return b""
        stats.format = winner.name
        stats.bytes_skipped += winner.run_start + winner.neutral
        for seq, frame in winner.run:
            if seq is None:
                stats.frames_ok += 1
                out.append(frame)
            else:
                out.append(self._track(seq, frame))
        self._start_detection()
        return buf[winner_end:]

    def _scan(self, probe: _Probe, buf: bytes) -> int | None:
        """Advance ``probe`` over the complete frames in ``buf``; the end offset of its
        deciding frame once it has ``DETECT_FRAMES`` valid frames in a row, else None."""
        while True:
            j = buf.find(probe.delim, probe.pos)
            if j < 0:
                if not probe.discarding and len(buf) - probe.pos > probe.limit:
                    probe.discarding = True
                    probe.run = []
                    probe.pos = len(buf)
                elif probe.discarding:
                    probe.pos = len(buf)
                return None
            start, probe.pos = probe.pos, j + 1
            if probe.discarding:
                probe.discarding = False
                continue
            chunk = buf[start:j]
            if (not chunk) if probe.name == "binary" else _is_blank(chunk):
                if probe.run:
                    probe.neutral += len(chunk) + 1
                continue
            record = self._probe_frame(probe, chunk, self._arrival_at(j))
            if record is None:
                probe.run = []
                continue
            if not probe.run:
                probe.run_start = start
                probe.neutral = 0
            probe.run.append(record)
            if len(probe.run) >= DETECT_FRAMES:
                return probe.pos

    def _arrival_at(self, offset: int) -> float:
        """Arrival time of the feed that delivered the byte at ``offset`` of the probe buffer."""
        for end, arrival_s in self._probe_times:
            if offset < end:
                return arrival_s
        return self._probe_times[-1][1]

    @staticmethod
    def _probe_frame(
        probe: _Probe, chunk: bytes, arrival_s: float
    ) -> tuple[int | None, Frame] | None:
        if len(chunk) > probe.limit:
            return None
        try:
            if probe.name == "binary":
                return decode_packet_with_seq(cobs_decode(chunk), arrival_s)
            return None, parse_line(chunk, arrival_s)
        except (CobsError, PacketError, TextFrameError):
            return None
