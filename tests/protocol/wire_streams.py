"""Device streams for the decoder's fuzz and property tests, and a slow reference model.

A stream is built from valid frames, then damaged by corruption operations (random bytes, bit
flips, truncations, splices, duplicated pieces). Every byte carries its origin: the index of
the valid frame and the byte within it, or ``None`` for a byte the fuzzer inserted. The
reference model (``intact_frames``) reads only the stream, never the decoder: a frame is intact
where the bytes between two delimiters (or the start of the stream and a delimiter) are exactly
its wire bytes.
"""

from __future__ import annotations

import dataclasses
import random
from collections.abc import Sequence
from dataclasses import dataclass

from bridge.protocol.binary import encode_info, encode_sample, encode_text
from bridge.protocol.decoder import CORRUPT_REASONS, DecoderStats, FrameDecoder
from bridge.protocol.text import format_sample
from bridge.records import DeviceInfo, DeviceText, Frame, MagStatus, RawSample

RATE_HZ = 200
PERIOD_US = 1_000_000 // RATE_HZ
OPS = ("garbage", "flip", "truncate", "splice", "duplicate")
"""Corruption operations: insert random bytes, flip one bit, delete a short range, join the
start of one frame to the end of a later one (deleting what lies between), copy a piece."""

Origin = tuple[int, int] | None


@dataclass(frozen=True, slots=True)
class ValidFrame:
    record: Frame
    wire: bytes
    """Wire bytes including the delimiter."""


@dataclass(frozen=True, slots=True)
class Op:
    """One corruption: ``kind`` in ``OPS``; ``at`` and ``to`` are positions as fractions of the
    stream; ``size`` a byte count; ``data`` random bytes (for "garbage"); ``bit`` 0..7."""

    kind: str
    at: float
    to: float = 0.0
    size: int = 1
    data: bytes = b""
    bit: int = 0


@dataclass(slots=True)
class TaggedStream:
    data: bytearray
    origins: list[Origin]


def _counts(rng: random.Random) -> tuple[int, int, int]:
    return (rng.randint(-32768, 32767), rng.randint(-32768, 32767), rng.randint(-32768, 32767))


def binary_frames(rng: random.Random, count: int) -> list[ValidFrame]:
    """An INFO at seq 0, then SAMPLEs at 200 Hz (firmware time 5 ms per number, the numbers
    with occasional gaps) and an occasional TEXT, as the firmware sends them."""
    info = DeviceInfo(firmware_version=(1, 0, 0), rate_hz=RATE_HZ)
    frames = [ValidFrame(info, encode_info(info, 0))]
    seq = 0
    for _ in range(count - 1):
        seq += 1 if rng.random() < 0.9 else rng.randint(2, 5)
        if rng.random() < 0.1:
            text = DeviceText(
                rng.randint(0, 7), "".join(rng.choice("ok é\x00\n") for _ in range(9))
            )
            frames.append(ValidFrame(text, encode_text(text, seq & 0xFFFF)))
            continue
        s = RawSample(
            _counts(rng),
            _counts(rng),
            _counts(rng),
            temperature=rng.randint(-32768, 32767),
            mag_status=int(MagStatus.NEW) if rng.random() < 0.5 else 0,
            time_us=(1_000_000 + PERIOD_US * seq) & 0xFFFFFFFF,
            seq=seq & 0xFFFF,
        )
        frames.append(ValidFrame(s, encode_sample(s, seq & 0xFFFF)))
    return frames


def text_frames(rng: random.Random, count: int) -> list[ValidFrame]:
    """Lines of random int16 counts in the firmware's exact format."""
    frames = []
    for _ in range(count):
        s = RawSample(
            _counts(rng),
            _counts(rng),
            _counts(rng),
        )
        frames.append(ValidFrame(s, format_sample(s)))
    return frames


def random_ops(rng: random.Random, count: int) -> list[Op]:
    ops = []
    for _ in range(count):
        kind = rng.choice(OPS)
        size = rng.choice([1, 2, 5, 20, 40, 300, 700])
        data = bytes(rng.getrandbits(8) for _ in range(size)) if kind == "garbage" else b""
        if kind == "garbage" and rng.random() < 0.3:
            data = data.replace(b"\x00", b"\x01").replace(b"\n", b"\x0b")  # no delimiter at all
        ops.append(Op(kind, rng.random(), rng.random(), size, data, rng.randrange(8)))
    return ops


def build(frames: Sequence[ValidFrame], ops: Sequence[Op]) -> TaggedStream:
    """The valid frames back to back, then ``ops`` applied in order."""
    data = bytearray()
    origins: list[Origin] = []
    for index, frame in enumerate(frames):
        data += frame.wire
        origins += [(index, k) for k in range(len(frame.wire))]
    stream = TaggedStream(data, origins)
    for op in ops:
        _apply(stream, op)
    return stream


def _apply(s: TaggedStream, op: Op) -> None:
    n = len(s.data)
    at = min(int(op.at * n), n)
    if op.kind == "garbage":
        s.data[at:at] = op.data
        s.origins[at:at] = [None] * len(op.data)
    elif n == 0:
        return
    elif op.kind == "flip":
        at = min(at, n - 1)
        s.data[at] ^= 1 << op.bit  # the origin stays: a second flip of the bit restores it
    elif op.kind == "truncate":
        del s.data[at : at + op.size]
        del s.origins[at : at + op.size]
    elif op.kind == "splice":
        end = at + 1 + int(op.to * 160)  # up to about five SAMPLEs away
        del s.data[at:end]
        del s.origins[at:end]
    elif op.kind == "duplicate":
        piece, where = s.data[at : at + op.size], min(int(op.to * n), n)
        s.data[where:where] = piece
        s.origins[where:where] = s.origins[at : at + op.size]


def intact_frames(stream: TaggedStream, frames: Sequence[ValidFrame], delim: int) -> list[int]:
    """Indices (into ``frames``) of the frames that survive intact, in stream order.

    A frame survives where the bytes between two delimiters (or the start of the stream and a
    delimiter) are exactly its wire bytes, its own delimiter included. Values decide, not
    origins: a truncation that takes a frame's delimiter together with whole frames after it,
    up to the last one's delimiter, leaves the first frame intact, ended by that delimiter, and
    a splice that joins two frames where their bytes agree leaves a frame intact too. (Neither
    wire format has its delimiter inside a frame: COBS removes every 0x00, and a text line has
    no newline inside.)
    """
    by_wire = {bytes(frame.wire): index for index, frame in enumerate(frames)}
    found = []
    data = bytes(stream.data)
    start = 0
    for j, byte in enumerate(data):
        if byte != delim:
            continue
        index = by_wire.get(data[start : j + 1])
        if index is not None:
            found.append(index)
        start = j + 1
    return found


def chunks(data: bytes, sizes: Sequence[int]) -> list[bytes]:
    """``data`` cut into reads of the given sizes (cycled)."""
    out, pos, k = [], 0, 0
    while pos < len(data):
        size = max(1, sizes[k % len(sizes)])
        out.append(data[pos : pos + size])
        pos += size
        k += 1
    return out


def plain(record: Frame) -> Frame:
    """The record without what the decoder stamps on it (arrival time, loss before it)."""
    if isinstance(record, RawSample):
        return dataclasses.replace(record, arrival_s=0.0, lost_before=0)
    if isinstance(record, DeviceInfo | DeviceText):
        return dataclasses.replace(record, arrival_s=0.0)
    return record


def check_counters(decoder: FrameDecoder) -> None:
    """The byte invariant and the corrupt-reason sum, exactly."""
    st: DecoderStats = decoder.stats
    assert st.bytes_received == st.bytes_delivered + st.bytes_skipped + decoder.pending_bytes, st
    reasons = sum(getattr(st, "corrupt_" + reason) for reason in CORRUPT_REASONS)
    assert reasons == st.frames_corrupt, st


def is_subsequence(small: Sequence[object], big: Sequence[object]) -> bool:
    it = iter(big)
    return all(any(x == y for y in it) for x in small)
