"""Seeded corruption fuzzer of the frame decoder, checked against an independent model.

Streams of valid frames are damaged (random bytes, bit flips, truncations, splices, duplicated
pieces) and fed in arbitrary reads. What the decoder must return comes from the stream's
construction (``wire_streams.intact_frames``), never from the decoder itself.
"""

from __future__ import annotations

import random

import pytest
from wire_streams import (
    ValidFrame,
    binary_frames,
    build,
    check_counters,
    chunks,
    intact_frames,
    is_subsequence,
    plain,
    random_ops,
    text_frames,
)

from bridge.protocol.decoder import (
    MAX_BINARY_FRAME,
    MAX_PENDING_BYTES,
    MAX_TEXT_FRAME,
    FrameDecoder,
)
from bridge.records import Frame

SEEDS = range(40)
FRAMES = 250


def _frames(kind: str, rng: random.Random) -> tuple[list[ValidFrame], int]:
    if kind == "binary":
        return binary_frames(rng, FRAMES), 0x00
    return text_frames(rng, FRAMES), 0x0A


def _run(fmt: str, kind: str, seed: int) -> tuple[list[Frame], list[Frame], int, FrameDecoder]:
    """Decode one fuzzed stream; (delivered, expected intact, number of ops, decoder)."""
    rng = random.Random(f"{kind}-{fmt}-{seed}")
    frames, delim = _frames(kind, rng)
    ops = random_ops(rng, rng.randint(0, 30))
    stream = build(frames, ops)
    sizes = [rng.choice([1, 2, 7, 31, 32, 33, 64, 255, 256, 1000]) for _ in range(40)]
    decoder = FrameDecoder(fmt)
    limit = {"binary": MAX_BINARY_FRAME, "text": MAX_TEXT_FRAME, "auto": MAX_PENDING_BYTES}[fmt]
    delivered: list[Frame] = []
    for i, chunk in enumerate(chunks(bytes(stream.data), sizes)):
        delivered += decoder.feed(chunk, float(i))
        check_counters(decoder)
        assert decoder.pending_bytes <= limit
    expected = [plain(frames[i].record) for i in intact_frames(stream, frames, delim)]
    return [plain(r) for r in delivered], expected, len(ops), decoder


@pytest.mark.parametrize("seed", SEEDS)
def test_fuzzed_binary_delivers_exactly_the_intact_frames(seed: int) -> None:
    got, expected, _, decoder = _run("binary", "binary", seed)
    assert got == expected
    assert decoder.stats.frames_ok == len(expected)


@pytest.mark.parametrize("seed", SEEDS)
def test_fuzzed_text_delivers_every_intact_line(seed: int) -> None:
    # Text has no checksum: a flipped digit can still parse, so a damaged line may be delivered
    # too (at most one per operation); every intact line must be, in order.
    got, expected, n_ops, _ = _run("text", "text", seed)
    assert is_subsequence(expected, got)
    assert len(got) - len(expected) <= n_ops


@pytest.mark.parametrize("seed", SEEDS[:20])
@pytest.mark.parametrize("kind", ["binary", "text"])
def test_fuzzed_auto_detection_delivers_a_suffix_of_the_intact_frames(kind: str, seed: int) -> None:
    # Frames before the 3 that decide the format are skipped; from there on nothing is missed.
    got, expected, _, decoder = _run("auto", kind, seed)
    known = [r for r in got if r in expected]
    if kind == "binary":
        assert known == got
    if expected:
        assert decoder.stats.format in (kind, None)
    assert known == expected[len(expected) - len(known) :]


@pytest.mark.parametrize("fmt", ["auto", "binary", "text"])
def test_undelimited_stream_never_grows(fmt: str) -> None:
    rng = random.Random(5)
    noise = bytes(rng.choice(range(1, 256)) for _ in range(200_000)).replace(b"\n", b"\x0b")
    decoder = FrameDecoder(fmt)
    for pos in range(0, len(noise), 4096):
        decoder.feed(noise[pos : pos + 4096], 0.0)
        check_counters(decoder)
        assert decoder.pending_bytes <= MAX_PENDING_BYTES
    if fmt != "auto":
        limit = MAX_BINARY_FRAME if fmt == "binary" else MAX_TEXT_FRAME
        assert decoder.stats.frames_corrupt == decoder.stats.corrupt_length
        # One overlong frame, discarded up to a delimiter that never comes.
        assert decoder.stats.frames_corrupt == 1
        assert decoder.pending_bytes == 0
        assert decoder.stats.bytes_skipped == len(noise)
        assert limit < len(noise)


@pytest.mark.parametrize("kind", ["binary", "text"])
def test_auto_detection_with_endless_empty_frames_stays_bounded(kind: str) -> None:
    # Two valid frames, then nothing but delimiters: the run may never decide, and the probe
    # must not keep every byte since its start.
    rng = random.Random(3)
    frames, delim = _frames(kind, rng)
    decoder = FrameDecoder("auto")
    decoder.feed(b"".join(f.wire for f in frames[1:3]), 0.0)
    filler = bytes([delim]) if kind == "binary" else b" \r\n"
    for _ in range(2000):
        decoder.feed(filler * 50, 0.0)
        check_counters(decoder)
        assert decoder.pending_bytes <= MAX_PENDING_BYTES
    assert decoder.stats.format is None
    # The stream recovers as soon as frames come again.
    out = decoder.feed(b"".join(f.wire for f in frames[3:8]), 1.0)
    assert [plain(r) for r in out] == [plain(f.record) for f in frames[3:8]]
    check_counters(decoder)


def test_byte_invariant_on_a_small_stream() -> None:
    """bytes_received == bytes_delivered + bytes_skipped + pending_bytes, figure by figure."""
    rng = random.Random(1)
    frames = binary_frames(rng, 6)
    wires = [f.wire for f in frames]
    stream = b"\x01\x02\x00" + wires[0] + b"\x00" + wires[1] + wires[2][:-3]
    decoder = FrameDecoder("binary")
    decoder.feed(stream, 0.0)
    st = decoder.stats
    assert st.bytes_received == len(stream)
    assert st.bytes_delivered == len(wires[0]) + len(wires[1])
    assert st.bytes_skipped == 3 + 1  # the garbage frame with its 0x00, the empty frame
    assert decoder.pending_bytes == len(wires[2]) - 3
    assert (st.frames_corrupt, st.corrupt_cobs + st.corrupt_crc + st.corrupt_length) == (1, 1)
    decoder.reset()
    assert st.bytes_skipped == 4 + len(wires[2]) - 3
    check_counters(decoder)
