"""Bytes from the device -> typed records, for either wire format, with every loss counted.

``FrameDecoder.feed`` takes whatever the source read (any chunking: a frame may arrive split
over many reads) and returns the complete records in stream order. It never raises on bad
input: corrupt frames, skipped bytes, sequence gaps and device restarts go into ``stats``.

Auto-detection ("auto"): until a format is decided, both framings run side by side over the
incoming bytes; the first to produce 3 consecutive valid frames (binary: packets with a good
CRC; text: lines that parse) wins, and those 3 frames are returned. Bytes before them count as
skipped, not corrupt, since nothing is known about the stream yet. Blank lines and empty binary
frames (two delimiters in a row) are neither valid nor corrupt: their bytes count as skipped.

Every byte is accounted for, exactly, at any point between calls::

    bytes_received == bytes_delivered + bytes_skipped + pending_bytes

and every frame that was not delivered is counted once as corrupt, under exactly one reason::

    frames_corrupt == corrupt_crc + corrupt_cobs + corrupt_length + corrupt_parse
                      + corrupt_range + corrupt_unknown_type

Nothing grows without bound: a locked decoder holds at most one incomplete frame (512 bytes
binary, 256 text), and while detecting the probe buffer holds at most ``MAX_PENDING_BYTES``.

Content checks: a frame with a good CRC (or a line that parses) is still rejected, reason
"range", when its content is unusable: an INFO with protocol version 0, range codes above 3, a
DLPF code above 7 or a rate outside 3..1000 Hz; a TEXT with a severity above 7; a SAMPLE whose
firmware clock did not advance; a text value outside int16. Sequence numbers (binary) are
accounted by ``SequenceTracker`` (see bridge/protocol/sequence.py): gaps are losses only when the
firmware clock supports them; other jumps count as ``sequence_glitches``, restarts as
``device_restarts``. The loss before each sample is also put into ``RawSample.lost_before``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from bridge.protocol.binary import (
    PROTOCOL_VERSION,
    SAMPLE_WIRE_LEN,
    PacketError,
    decode_packet_with_seq,
)
from bridge.protocol.cobs import CobsError, cobs_decode
from bridge.protocol.sequence import (
    DEFAULT_SEQUENCE_SETTINGS,
    SequenceSettings,
    SequenceTracker,
)
from bridge.protocol.text import MAX_LINE_LEN, TextFrameError, parse_line
from bridge.records import DeviceInfo, Frame, RawSample

FORMATS = ("auto", "text", "binary")
MAX_BINARY_FRAME = 512
"""A binary frame (COBS bytes) longer than this without a 0x00 is discarded as corrupt."""
MAX_TEXT_FRAME = MAX_LINE_LEN
"""A text line longer than this without a newline is discarded as corrupt."""
DETECT_FRAMES = 3
"""Consecutive valid frames that decide the format in "auto" mode."""
MAX_PENDING_BYTES = (DETECT_FRAMES + 1) * (MAX_BINARY_FRAME + 1)
"""Most bytes held between calls: while detecting, a probe keeps at most two valid frames, the
empty frames or blank lines among them (at most one frame's worth) and one incomplete frame."""

CORRUPT_REASONS = ("crc", "cobs", "length", "parse", "range", "unknown_type")
"""Why a frame was rejected; each has a ``corrupt_<reason>`` counter in ``DecoderStats``."""

_PACKET_REASONS = {"crc": "crc", "length": "length", "type": "unknown_type", "value": "range"}
_TEXT_REASONS = {"fields": "parse", "number": "parse", "range": "range"}


@dataclass(slots=True)
class DecoderStats:
    """Counters since the decoder was created (``reset`` keeps them).

    Invariants (between calls): ``bytes_received == bytes_delivered + bytes_skipped +
    FrameDecoder.pending_bytes``; ``frames_corrupt`` is the sum of the ``corrupt_*`` counters.
    """

    frames_ok: int = 0
    """Valid frames returned (samples, INFO, TEXT, commands)."""
    frames_corrupt: int = 0
    """Frames rejected after the format was known (incl. overlong frames); the sum of the
    ``corrupt_*`` counters below."""
    bytes_skipped: int = 0
    """Bytes that are not part of a returned frame: corrupt frames with their delimiters,
    empty frames and blank lines, everything before detection, partial data dropped by reset."""
    samples_lost: int = 0
    """Packets missing from the sequence numbers (binary) where the firmware clock confirms the
    gap; nearly all of them are samples."""
    device_restarts: int = 0
    """Sequence restarts seen (firmware reboot) within one connection."""
    format: str | None = None
    """The format in use, "text" or "binary"; None while "auto" has not decided yet."""
    last_error: str = ""
    """Why the most recent corrupt frame was rejected."""
    bytes_received: int = 0
    """Every byte given to ``feed``."""
    bytes_delivered: int = 0
    """Bytes of the returned frames, each with its delimiter (0x00 or the line's newline)."""
    corrupt_crc: int = 0
    """Binary frames whose CRC-16 did not match."""
    corrupt_cobs: int = 0
    """Binary frames that are not valid COBS (a block code past the end: a truncated frame)."""
    corrupt_length: int = 0
    """Binary packets too short, too long or of the wrong payload length for their type;
    binary frames over 512 bytes and text lines over 256 bytes without a delimiter."""
    corrupt_parse: int = 0
    """Text lines that are not ``ax ay az;gx gy gz;mx my mz`` of decimal integers."""
    corrupt_range: int = 0
    """Frames that decode but whose content is unusable: text values outside int16, INFO with
    impossible version, range codes or rate, TEXT severity above 7."""
    corrupt_unknown_type: int = 0
    """Binary packets with a good CRC and a packet type this bridge does not know."""
    sequence_glitches: int = 0
    """Sequence jumps the firmware clock does not support (not counted as lost samples)."""
    time_jumps: int = 0
    """SAMPLEs whose firmware time leapt far beyond what their sequence numbers allow."""
    clock_frozen: int = 0
    """SAMPLEs whose firmware time did not advance since the previous one (delivered: their
    counts are fine, and the time base stamps them by arrival)."""
    last_warning: str = ""
    """The most recent oddity that did not reject a frame (a glitch, a time jump, an INFO of a
    protocol version this bridge does not know)."""


def _is_blank(line: bytes) -> bool:
    """A line of nothing but blanks (and the CR of a CRLF): skipped, not corrupt."""
    return not line.strip(b" \t\r")


_Candidate = tuple[int | None, Frame, int]
"""(seq or None for text, record, bytes including the delimiter) of a frame found by a probe."""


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
        self.run: list[_Candidate] = []
        """The consecutive valid frames seen last."""
        self.run_start = 0
        self.neutral = 0
        """Bytes of empty frames / blank lines inside the run (counted as skipped on lock);
        more than ``limit`` of them end the run, so the probe buffer stays bounded."""


class FrameDecoder:
    """Stateful decoder of one device stream; ``fmt`` is "auto", "text" or "binary"."""

    def __init__(
        self, fmt: str = "auto", sequence: SequenceSettings = DEFAULT_SEQUENCE_SETTINGS
    ) -> None:
        if fmt not in FORMATS:
            raise ValueError(f"unknown wire format {fmt!r}: expected one of {', '.join(FORMATS)}")
        self._fmt = fmt
        self._stats = DecoderStats(format=None if fmt == "auto" else fmt)
        self._tail = b""
        self._discarding = False
        self._seq = SequenceTracker(sequence)
        self._start_detection()

    @property
    def fmt(self) -> str:
        """The format asked for ("auto", "text" or "binary"); ``stats.format`` is the one in use."""
        return self._fmt

    @property
    def pending_bytes(self) -> int:
        """Bytes held back: an incomplete frame, or undecided bytes while detecting."""
        return len(self._tail) + len(self._probe_buf)

    def bytes_for_samples(self, samples: int) -> int:
        """The bytes still to come before ``samples`` more binary SAMPLE frames are complete,
        the part of a frame already held counted; 0 unless the stream is binary (text lines
        have no fixed length)."""
        if samples <= 0 or self._stats.format != "binary":
            return 0
        return samples * SAMPLE_WIRE_LEN - len(self._tail)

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
        self._seq.reset()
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
        self._stats.bytes_received += len(data)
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

    # -- counting --------------------------------------------------------------------------

    def _corrupt(self, reason: str, nbytes: int, message: str) -> None:
        """Count one rejected frame of ``nbytes`` (with its delimiter) under ``reason``."""
        stats = self._stats
        stats.frames_corrupt += 1
        stats.bytes_skipped += nbytes
        stats.last_error = message
        name = "corrupt_" + reason
        setattr(stats, name, getattr(stats, name) + 1)

    def _accept_binary(self, seq: int, frame: Frame, nbytes: int, out: list[Frame]) -> None:
        """Account a CRC-valid packet's number and time; deliver it unless it is unusable."""
        stats = self._stats
        time_us = frame.time_us if isinstance(frame, RawSample) else None
        step = self._seq.observe(seq, time_us, boot_info=isinstance(frame, DeviceInfo))
        if step.frozen:
            # The counts are fine; only the time is not. Delivered, so that the time base
            # downstream stamps it by arrival and the bridge reports the frozen clock.
            stats.clock_frozen += 1
            stats.last_warning = (
                f"SAMPLE seq {seq}: firmware time {time_us} us did not advance since the "
                "previous SAMPLE (frozen clock)"
            )
        if step.restart:
            stats.device_restarts += 1
        elif step.glitch:
            stats.sequence_glitches += 1
            stats.last_warning = (
                f"sequence number jumped to {seq} without the firmware time to match: "
                "not counted as lost samples"
            )
        if step.time_jump:
            stats.time_jumps += 1
            stats.last_warning = (
                f"SAMPLE seq {seq}: firmware time jumped to {time_us} us, far beyond the "
                "sequence numbers"
            )
        if isinstance(frame, DeviceInfo):
            self._seq.set_rate(frame.rate_hz)
            if frame.protocol_version > PROTOCOL_VERSION:
                stats.last_warning = (
                    f"device speaks protocol version {frame.protocol_version}; this bridge "
                    f"knows {PROTOCOL_VERSION} (newer packet types will count as unknown)"
                )
        if step.lost:
            stats.samples_lost += step.lost
            if isinstance(frame, RawSample):
                frame = dataclasses.replace(frame, lost_before=step.lost)
        stats.frames_ok += 1
        stats.bytes_delivered += nbytes
        out.append(frame)

    def _note_number(self, seq: int) -> None:
        """A rejected packet with a good CRC still used up its number: account it (as a packet
        without time), so it is counted corrupt and not also lost."""
        if self._seq.observe(seq, None).restart:
            self._stats.device_restarts += 1

    def _accept_text(self, frame: Frame, nbytes: int, out: list[Frame]) -> None:
        stats = self._stats
        stats.frames_ok += 1
        stats.bytes_delivered += nbytes
        out.append(frame)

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
            except CobsError as exc:
                self._corrupt("cobs", n + 1, f"binary frame of {n} bytes: {exc}")
                continue
            except PacketError as exc:
                self._corrupt(_PACKET_REASONS[exc.kind], n + 1, f"binary frame of {n} bytes: {exc}")
                if exc.seq is not None:
                    self._note_number(exc.seq)
                continue
            self._accept_binary(seq, frame, n + 1, out)
        if self._discarding:
            stats.bytes_skipped += len(tail)
            tail = b""
        elif len(tail) > MAX_BINARY_FRAME:
            self._overlong_binary(len(tail))
            self._discarding = True
            tail = b""
        self._tail = tail

    def _overlong_binary(self, skipped: int) -> None:
        self._corrupt(
            "length",
            skipped,
            f"binary frame longer than {MAX_BINARY_FRAME} bytes without a 0x00 delimiter: "
            "discarded",
        )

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
                self._corrupt(_TEXT_REASONS[exc.kind], n + 1, str(exc))
                continue
            self._accept_text(frame, n + 1, out)
        if self._discarding:
            stats.bytes_skipped += len(tail)
            tail = b""
        elif len(tail) > MAX_TEXT_FRAME:
            self._overlong_text(len(tail))
            self._discarding = True
            tail = b""
        self._tail = tail

    def _overlong_text(self, skipped: int) -> None:
        self._corrupt(
            "length",
            skipped,
            f"text line longer than {MAX_TEXT_FRAME} bytes without a newline: discarded",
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
        for seq, frame, nbytes in winner.run:
            if seq is None:
                self._accept_text(frame, nbytes, out)
            else:
                self._accept_binary(seq, frame, nbytes, out)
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
                    if probe.neutral > probe.limit:
                        probe.run = []
                continue
            record = self._probe_frame(probe, chunk, self._arrival_at(j))
            if record is None:
                probe.run = []
                continue
            if not probe.run:
                probe.run_start = start
                probe.neutral = 0
            probe.run.append((record[0], record[1], j + 1 - start))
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
