"""Property-based tests of the frame decoder (hypothesis, derandomized so every run is the same).

Properties: the decoder never raises; every valid frame that survives intact is delivered, in
order, exactly once (binary) or at least once in order (text, which has no checksum); the byte
invariant and the corrupt-reason sum hold exactly after every read; pending bytes stay bounded.
The expected frames come from the stream's construction (``wire_streams``), not the decoder.
"""

from __future__ import annotations

import random

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from wire_streams import (
    OPS,
    Op,
    binary_frames,
    build,
    check_counters,
    chunks,
    intact_frames,
    is_subsequence,
    plain,
    text_frames,
)

from bridge.protocol.decoder import MAX_PENDING_BYTES, FrameDecoder
from bridge.records import Frame

PROPERTY = settings(
    derandomize=True,
    max_examples=200,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)

ops_strategy = st.lists(
    st.builds(
        Op,
        kind=st.sampled_from(OPS),
        at=st.floats(0.0, 1.0),
        to=st.floats(0.0, 1.0),
        size=st.integers(1, 600),
        data=st.binary(max_size=600),
        bit=st.integers(0, 7),
    ),
    max_size=12,
)
sizes_strategy = st.lists(st.integers(1, 400), min_size=1, max_size=12)


def decode_all(decoder: FrameDecoder, data: bytes, sizes: list[int]) -> list[Frame]:
    out: list[Frame] = []
    for i, chunk in enumerate(chunks(data, sizes)):
        out += decoder.feed(chunk, float(i))
        check_counters(decoder)
        assert decoder.pending_bytes <= MAX_PENDING_BYTES
    return out


@PROPERTY
@given(
    seed=st.integers(0, 2**32 - 1),
    count=st.integers(1, 60),
    ops=ops_strategy,
    sizes=sizes_strategy,
)
def test_binary_intact_frames_come_out_exactly_once_in_order(
    seed: int, count: int, ops: list[Op], sizes: list[int]
) -> None:
    frames = binary_frames(random.Random(seed), count)
    stream = build(frames, ops)
    got = decode_all(FrameDecoder("binary"), bytes(stream.data), sizes)
    expected = [plain(frames[i].record) for i in intact_frames(stream, frames, 0x00)]
    assert [plain(r) for r in got] == expected


@PROPERTY
@given(
    seed=st.integers(0, 2**32 - 1),
    count=st.integers(1, 60),
    ops=ops_strategy,
    sizes=sizes_strategy,
)
def test_text_intact_lines_come_out_in_order(
    seed: int, count: int, ops: list[Op], sizes: list[int]
) -> None:
    frames = text_frames(random.Random(seed), count)
    stream = build(frames, ops)
    got = [plain(r) for r in decode_all(FrameDecoder("text"), bytes(stream.data), sizes)]
    expected = [plain(frames[i].record) for i in intact_frames(stream, frames, 0x0A)]
    assert is_subsequence(expected, got)
    assert len(got) - len(expected) <= len(ops)  # a damaged line may still parse


@PROPERTY
@given(
    seed=st.integers(0, 2**32 - 1),
    count=st.integers(1, 40),
    binary=st.booleans(),
    ops=ops_strategy,
    sizes=sizes_strategy,
)
def test_auto_detection_delivers_a_suffix_of_the_intact_frames(
    seed: int, count: int, binary: bool, ops: list[Op], sizes: list[int]
) -> None:
    rng = random.Random(seed)
    frames = binary_frames(rng, count) if binary else text_frames(rng, count)
    stream = build(frames, ops)
    got = [plain(r) for r in decode_all(FrameDecoder("auto"), bytes(stream.data), sizes)]
    expected = [
        plain(frames[i].record) for i in intact_frames(stream, frames, 0x00 if binary else 0x0A)
    ]
    known = [r for r in got if r in expected]
    if binary:
        assert known == got
    assert known == expected[len(expected) - len(known) :]


@PROPERTY
@given(
    data=st.binary(max_size=3000),
    fmt=st.sampled_from(["auto", "binary", "text"]),
    sizes=sizes_strategy,
)
def test_arbitrary_bytes_never_raise_and_every_byte_is_counted(
    data: bytes, fmt: str, sizes: list[int]
) -> None:
    decoder = FrameDecoder(fmt)
    decode_all(decoder, data, sizes)
    decoder.reset()
    check_counters(decoder)
    assert decoder.pending_bytes == 0
    assert decoder.stats.bytes_received == len(data)


def test_a_frame_whose_delimiter_went_with_the_frames_after_it_is_still_intact() -> None:
    """Found by the property above: a truncation from a frame's delimiter to just before a
    later frame's delimiter leaves the first frame's bytes ended by a delimiter, which is the
    frame intact; the model and the decoder agree on it."""
    frames = binary_frames(random.Random(3), 3)
    first, _, third = (bytes(f.wire) for f in frames)
    data = first[:-1] + third[-1:]
    got = [plain(r) for r in decode_all(FrameDecoder("binary"), data, [1])]
    stream = build(frames, [])
    stream.data[:] = data
    assert intact_frames(stream, frames, 0x00) == [0]
    assert got == [plain(frames[0].record)]
