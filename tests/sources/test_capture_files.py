"""Capture recording and replay: the documented file format, byte-exact round trips, pacing,
and damaged files."""

from __future__ import annotations

import struct
import time
from pathlib import Path

import pytest

from bridge.sources.base import ByteSource, SourceError
from bridge.sources.capture import (
    MAGIC,
    CaptureSource,
    CaptureWriter,
    iter_capture,
)

CHUNKS = [
    (0.000, b"\x00\x05first"),
    (0.050, bytes(range(256))),
    (0.120, b""),  # an empty record is legal and must replay as an empty chunk
    (0.150, b"\x00" * 3),
    (0.300, b"last chunk\n"),
]


def write_by_hand(path: Path, chunks: list[tuple[float, bytes]], tail: bytes = b"") -> None:
    """An independent writer of the documented format, the reference for the reader."""
    with open(path, "wb") as f:
        f.write(b"IMUBRIDGE-CAPTURE 1\n")
        for t_s, data in chunks:
            f.write(struct.pack("<QI", round(t_s * 1e6), len(data)))
            f.write(data)
        f.write(tail)


def replay_all(source: CaptureSource, timeout_s: float = 0.05) -> list[tuple[float, bytes]]:
    """(seconds since the first read, chunk) for every non-empty chunk until finished."""
    out = []
    start = time.monotonic()
    deadline = start + 5.0
    while not source.finished and time.monotonic() < deadline:
        data = source.read(timeout_s)
        if data:
            out.append((time.monotonic() - start, data))
    assert source.finished
    return out


def test_magic_is_the_documented_line() -> None:
    assert MAGIC == b"IMUBRIDGE-CAPTURE 1\n"


def test_capture_source_reads_a_hand_written_file(tmp_path: Path) -> None:
    path = tmp_path / "hand.cap"
    write_by_hand(path, CHUNKS)
    records = list(iter_capture(path))
    assert [(r.time_s, r.data) for r in records] == CHUNKS
    source = CaptureSource(path, speed=0)
    assert isinstance(source, ByteSource)
    source.open()
    got = replay_all(source)
    assert [d for _, d in got] == [d for _, d in CHUNKS if d]
    assert source.records_replayed == len(CHUNKS)
    assert source.truncated_bytes == 0
    assert not source.connected


def test_writer_round_trip_is_byte_exact(tmp_path: Path) -> None:
    original = tmp_path / "orig.cap"
    copy = tmp_path / "copy.cap"
    write_by_hand(original, CHUNKS)
    writer = CaptureWriter(CaptureSource(original, speed=1.0), copy)
    writer.open()
    assert "recording to" in writer.description
    seen = []
    deadline = time.monotonic() + 5.0
    while not writer.finished and time.monotonic() < deadline:
        data = writer.read(0.05)
        if data:
            seen.append(data)
    writer.close()
    assert seen == [d for _, d in CHUNKS if d]
    recorded = list(iter_capture(copy))
    assert [r.data for r in recorded] == seen
    # Arrival times were recorded on the writer's clock while replaying at real pace: each
    # chunk arrives no earlier than its original time and not much later.
    originals = [t for t, d in CHUNKS if d]
    for rec, t_orig in zip(recorded, originals, strict=True):
        assert t_orig - 0.005 <= rec.time_s <= t_orig + 0.1
    assert copy.read_bytes().startswith(MAGIC)
    assert writer.records_written == len(seen)
    assert writer.bytes_recorded == sum(len(d) for d in seen)


@pytest.mark.parametrize("speed", [1.0, 3.0])
def test_replay_keeps_the_recorded_pace(tmp_path: Path, speed: float) -> None:
    path = tmp_path / "paced.cap"
    write_by_hand(path, CHUNKS)
    source = CaptureSource(path, speed=speed)
    source.open()
    got = replay_all(source, timeout_s=0.02)
    expected = [t / speed for t, d in CHUNKS if d]
    assert len(got) == len(expected)
    for (t_got, _), t_want in zip(got, expected, strict=True):
        assert t_want - 0.002 <= t_got <= t_want + 0.06


@pytest.mark.parametrize("speed", [0.0, float("inf")])
def test_replay_as_fast_as_possible(tmp_path: Path, speed: float) -> None:
    path = tmp_path / "fast.cap"
    write_by_hand(path, [(i * 10.0, b"x%d" % i) for i in range(200)])  # 2000 s recorded
    source = CaptureSource(path, speed=speed)
    source.open()
    start = time.monotonic()
    got = replay_all(source)
    assert time.monotonic() - start < 1.0
    assert [d for _, d in got] == [b"x%d" % i for i in range(200)]
    assert "as fast as possible" in source.description


def test_read_timeout_returns_empty_before_a_chunk_is_due(tmp_path: Path) -> None:
    path = tmp_path / "late.cap"
    write_by_hand(path, [(0.0, b"a"), (0.5, b"b")])
    source = CaptureSource(path)
    source.open()
    assert source.read(0.1) == b"a"
    t0 = time.monotonic()
    assert source.read(0.05) == b""
    assert 0.04 <= time.monotonic() - t0 < 0.2
    assert not source.finished


@pytest.mark.parametrize(
    ("tail", "tail_len"),
    [
        (struct.pack("<QI", 400_000, 10)[:7], 7),  # partial record header
        (struct.pack("<QI", 400_000, 10) + b"abc", 15),  # header promises 10 bytes, 3 present
    ],
)
def test_truncated_tail_is_counted_and_replay_stops_cleanly(
    tmp_path: Path, tail: bytes, tail_len: int
) -> None:
    path = tmp_path / "cut.cap"
    write_by_hand(path, CHUNKS[:2], tail=tail)
    source = CaptureSource(path, speed=0)
    source.open()
    got = replay_all(source)
    assert [d for _, d in got] == [CHUNKS[0][1], CHUNKS[1][1]]
    assert source.truncated_bytes == tail_len
    assert source.read(0.01) == b""  # reading past the end stays quiet
    assert len(list(iter_capture(path))) == 2


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    source = CaptureSource(tmp_path / "nope.cap")
    with pytest.raises(SourceError, match=r"capture file .*nope\.cap not found"):
        source.open()


def test_directory_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="is a directory"):
        CaptureSource(tmp_path).open()


def test_bad_magic_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "notes.txt"
    path.write_bytes(b"ax ay az;gx gy gz;mx my mz\n")
    with pytest.raises(SourceError, match="is not an imu-bridge capture: expected it to start"):
        CaptureSource(path).open()
    empty = tmp_path / "empty.cap"
    empty.write_bytes(b"")
    with pytest.raises(SourceError, match="is not an imu-bridge capture"):
        CaptureSource(empty).open()


def test_newer_format_version_is_named(tmp_path: Path) -> None:
    path = tmp_path / "v2.cap"
    path.write_bytes(b"IMUBRIDGE-CAPTURE 2\n" + b"\x00" * 12)
    with pytest.raises(SourceError, match="unsupported format version b'2'"):
        CaptureSource(path).open()


def test_misuse_is_reported(tmp_path: Path) -> None:
    path = tmp_path / "ok.cap"
    write_by_hand(path, CHUNKS)
    with pytest.raises(ValueError, match="speed must be >= 0"):
        CaptureSource(path, speed=-1.0)
    source = CaptureSource(path)
    with pytest.raises(SourceError, match=r"read\(\) before open\(\)"):
        source.read(0.01)
    source.open()
    source.write(b"\x01\x02\x03")
    assert source.write_bytes_dropped == 3
    assert source.drain_events() == []
    source.close()


def test_writer_cannot_create_its_file(tmp_path: Path) -> None:
    original = tmp_path / "orig.cap"
    write_by_hand(original, CHUNKS)
    inner = CaptureSource(original)
    writer = CaptureWriter(inner, tmp_path / "missing-dir" / "out.cap")
    with pytest.raises(SourceError, match=r"cannot write capture file .*out\.cap"):
        writer.open()


def test_paced_replay_hands_out_what_is_due_together(tmp_path: Path) -> None:
    """Records closer than the pacing slack come in one read, joined in order; the rest of
    the capture still arrives whole and in order, and later records still wait their turn."""
    path = tmp_path / "dense.cap"
    dense = [(i * 0.0002, b"r%02d;" % i) for i in range(10)]  # 10 records within 2 ms
    write_by_hand(path, [*dense, (0.2, b"late")])
    source = CaptureSource(path, speed=1.0)
    source.open()
    first = source.read(0.05)
    assert first == b"".join(d for _, d in dense)
    assert source.records_replayed == len(dense)
    assert source.read(0.01) == b""  # "late" is 0.2 s away: not handed out early
    got = replay_all(source)
    assert [d for _, d in got] == [b"late"]
    assert source.records_replayed == len(dense) + 1
