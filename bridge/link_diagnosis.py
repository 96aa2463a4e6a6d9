"""Why bytes arrive but nothing decodes: a guess the person can act on.

A wrong port, a wrong baud rate, another firmware, or a device in the other wire format all
give the same symptom: bytes, and not one frame. The frame decoder counts those bytes as
skipped; this module watches the raw bytes themselves and, once they have arrived for
``after_s`` seconds with no valid frame, names the likeliest cause from their statistics:

- **wrong baud rate**: a UART reading at the wrong rate turns each byte into framing garbage:
  many 0x00 (framing errors read as NUL) and 0xFF (idle line), and bytes made of one or two
  runs of equal bits (0x80, 0xC0, 0xF0, 0xFE, 0x07 ...: a slow bit spread over several
  sampling periods). In uniformly random bytes such "run" bytes are 16 of 256 (6 %);
- **wrong format**: printable text lines, but not ``ax ay az;gx gy gz;mx my mz`` (another
  sketch, a serial console, the text format expected as binary);
- **not this firmware**: 0x00-delimited frames, mostly of one length, valid COBS, whose CRC
  fails (another protocol, or a firmware of another protocol version);
- **the other wire format**: this firmware's own frames (good CRC) or the report's own text
  lines, while ``--format`` asks for the other one;
- otherwise: bytes with no structure the bridge knows (a different device on this port).

Times are seconds on the bridge clock.
"""

from __future__ import annotations

import enum
from collections import Counter
from dataclasses import dataclass

from bridge.protocol.cobs import CobsError, cobs_decode
from bridge.protocol.crc import crc16_ccitt_false
from bridge.protocol.text import TextFrameError, parse_line

SAMPLE_BYTES = 4096
"""The most recent bytes kept for the statistics."""
_RUN_BYTES = frozenset(
    b for n in range(9) for b in (((0xFF << n) & 0xFF), (0xFF >> n))
)  # bytes with at most one bit transition: 0x00, 0x80, 0xC0 ... 0xFF, 0x7F ... 0x01
_PRINTABLE = frozenset(range(0x20, 0x7F)) | {0x09, 0x0A, 0x0D}


class InputProblem(enum.Enum):
    """The cause guessed for input that does not decode."""

    WRONG_BAUD = "wrong baud"
    WRONG_FORMAT = "wrong format"
    OTHER_FIRMWARE = "other firmware"
    FORMAT_MISMATCH = "format setting"
    UNKNOWN = "unknown device"


_ADVICE = {
    InputProblem.WRONG_BAUD: "framing garbage, typical of a wrong baud rate: check --baud "
    "(firmware 500000, the report's text sketch 115200)",
    InputProblem.WRONG_FORMAT: "text lines that are not 'ax ay az;gx gy gz;mx my mz': "
    "another sketch, or check --format",
    InputProblem.OTHER_FIRMWARE: "0x00-delimited frames whose CRC fails: not this firmware "
    "(or another protocol version); flash firmware/imu_bridge",
    InputProblem.FORMAT_MISMATCH: "the device speaks the other wire format: use --format auto",
    InputProblem.UNKNOWN: "bytes but no known framing: is this the IMU's port?",
}


@dataclass(frozen=True)
class DiagnosisSettings:
    """``after_s``: bytes without a frame for this long make the input unusable (s);
    ``repeat_s``: while it lasts, the report is repeated this often (s); ``min_bytes``: fewer
    bytes than this over ``after_s`` are too few to judge (a line that is merely noisy)."""

    after_s: float = 3.0
    repeat_s: float = 30.0
    min_bytes: int = 32


DEFAULT_DIAGNOSIS_SETTINGS = DiagnosisSettings()


@dataclass(frozen=True, slots=True)
class ByteStatistics:
    """Shares (0..1) of the sampled bytes, and the 0x00-delimited frames among them."""

    count: int
    nul_or_ff: float
    high_bit: float
    run_like: float
    printable: float
    lines: int
    lines_valid: float
    """Share of the complete lines that are the report's ``ax ay az;gx gy gz;mx my mz``."""
    frames: int
    frames_one_length: float
    frames_cobs_valid: float
    frames_crc_valid: float


def byte_statistics(data: bytes) -> ByteStatistics:
    """The statistics ``diagnose`` judges ``data`` by."""
    n = max(len(data), 1)
    counts = Counter(data)
    chunks = [c for c in data.split(b"\x00")[1:-1] if 4 <= len(c) <= 256]
    cobs_valid = crc_valid = 0
    for chunk in chunks:
        try:
            packet = cobs_decode(chunk)
        except CobsError:
            continue
        cobs_valid += 1
        if len(packet) >= 5:
            crc = int.from_bytes(packet[-2:], "little")
            crc_valid += crc16_ccitt_false(packet[:-2]) == crc
    lines = data.split(b"\n")[1:-1]
    valid_lines = 0
    for line in lines:
        try:
            parse_line(line)
        except TextFrameError:
            continue
        valid_lines += 1
    most = Counter(len(c) for c in chunks).most_common(1)
    nframes = max(len(chunks), 1)
    return ByteStatistics(
        count=len(data),
        nul_or_ff=(counts[0x00] + counts[0xFF]) / n,
        high_bit=sum(v for b, v in counts.items() if b & 0x80) / n,
        run_like=sum(v for b, v in counts.items() if b in _RUN_BYTES) / n,
        printable=sum(v for b, v in counts.items() if b in _PRINTABLE) / n,
        lines=counts[0x0A],
        lines_valid=valid_lines / max(len(lines), 1),
        frames=len(chunks),
        frames_one_length=(most[0][1] / nframes) if most else 0.0,
        frames_cobs_valid=cobs_valid / nframes,
        frames_crc_valid=crc_valid / nframes,
    )


def diagnose(data: bytes) -> InputProblem:
    """The likeliest reason ``data`` (bytes that decoded to nothing) is unusable."""
    s = byte_statistics(data)
    if (s.frames >= 3 and s.frames_crc_valid >= 0.5) or (s.lines >= 3 and s.lines_valid >= 0.5):
        return InputProblem.FORMAT_MISMATCH
    if s.printable >= 0.9 and s.lines >= 2:
        return InputProblem.WRONG_FORMAT
    if (
        s.frames >= 3
        and s.frames_one_length >= 0.5
        and s.frames_cobs_valid >= 0.5
        and s.frames_crc_valid < 0.5
    ):
        return InputProblem.OTHER_FIRMWARE
    if s.run_like >= 0.3 or s.nul_or_ff >= 0.25:
        return InputProblem.WRONG_BAUD
    return InputProblem.UNKNOWN


def describe(problem: InputProblem) -> str:
    """What to tell the person about ``problem``."""
    return _ADVICE[problem]


class InputWatch:
    """Watches one device stream: told the bytes read and the frames decoded, it says when the
    input has been unusable for ``after_s`` and why, then again every ``repeat_s``."""

    def __init__(self, settings: DiagnosisSettings = DEFAULT_DIAGNOSIS_SETTINGS) -> None:
        self.settings = settings
        self.reports = 0
        self.problem: InputProblem | None = None
        """The current diagnosis while the input is unusable, else None."""
        self._sample = bytearray()
        self._since_frame_s: float | None = None
        self._bytes_since_frame = 0
        self._last_report_s = -float("inf")

    def restart(self) -> None:
        """Forget what was seen (a new connection)."""
        self._sample.clear()
        self._since_frame_s = None
        self._bytes_since_frame = 0
        self.problem = None

    def observe(self, data: bytes, frames: int, now_s: float) -> None:
        """``data`` read at ``now_s`` decoded to ``frames`` valid frames."""
        if frames > 0:
            self._sample.clear()
            self._since_frame_s = None
            self._bytes_since_frame = 0
            self.problem = None
            return
        if not data:
            return
        if self._since_frame_s is None:
            self._since_frame_s = now_s
        self._bytes_since_frame += len(data)
        self._sample += data
        if len(self._sample) > SAMPLE_BYTES:
            del self._sample[: len(self._sample) - SAMPLE_BYTES]

    def check(self, now_s: float) -> InputProblem | None:
        """A diagnosis to report now (first after ``after_s``, then every ``repeat_s``)."""
        s = self.settings
        start = self._since_frame_s
        if start is None or now_s - start < s.after_s or self._bytes_since_frame < s.min_bytes:
            return None
        self.problem = diagnose(bytes(self._sample))
        if now_s - self._last_report_s < s.repeat_s:
            return None
        self._last_report_s = now_s
        self.reports += 1
        return self.problem
