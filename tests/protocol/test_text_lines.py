"""The 2015 report's text lines: vectors, round trip, tolerance and specific errors."""

from __future__ import annotations

import random

import pytest

from bridge.protocol.text import TextFrameError, format_sample, parse_line
from bridge.records import MagStatus, RawSample


def test_vectors(vectors: dict) -> None:
    lines = vectors["text_lines"]
    assert {line["error"] for line in lines if "error" in line} == {"fields", "number", "range"}
    assert any(line["line"].endswith("\r\n") for line in lines if "fields" in line)
    for case in lines:
        raw = case["line"].encode("ascii")
        if "error" in case:
            with pytest.raises(TextFrameError) as info:
                parse_line(raw)
            assert info.value.kind == case["error"], case["line"]
            continue
        f = case["fields"]
        sample = parse_line(raw, arrival_s=3.25)
        assert sample == RawSample(
            tuple(f["accel"]),
            tuple(f["gyro"]),
            tuple(f["mag"]),
            temperature=None,
            mag_status=int(MagStatus.NEW),
            time_us=None,
            seq=None,
            arrival_s=3.25,
        )
        if case["canonical"]:
            assert format_sample(sample) == raw


def test_report_format_by_hand() -> None:
    sample = parse_line(b"-120 85 16390;12 -7 3;150 -35 -420\n", 1.0)
    assert sample.accel == (-120, 85, 16390)
    assert sample.gyro == (12, -7, 3)
    assert sample.mag == (150, -35, -420)
    assert sample.mag_status == MagStatus.NEW
    assert (sample.temperature, sample.time_us, sample.seq) == (None, None, None)
    assert format_sample(sample) == b"-120 85 16390;12 -7 3;150 -35 -420\n"


def test_line_end_is_optional_for_parse_line() -> None:
    assert parse_line(b"1 2 3;4 5 6;7 8 9") == parse_line(b"1 2 3;4 5 6;7 8 9\r\n")


def test_random_round_trip() -> None:
    rng = random.Random(2015)
    for _ in range(500):
        counts = [rng.choice([-32768, 32767, 0, rng.randint(-32768, 32767)]) for _ in range(9)]
        sample = RawSample(tuple(counts[0:3]), tuple(counts[3:6]), tuple(counts[6:9]))
        line = format_sample(sample)
        assert (
            line
            == (
                " ".join(map(str, counts[0:3]))
                + ";"
                + " ".join(map(str, counts[3:6]))
                + ";"
                + " ".join(map(str, counts[6:9]))
                + "\n"
            ).encode()
        )
        assert parse_line(line) == sample


@pytest.mark.parametrize(
    ("line", "kind", "message"),
    [
        (b"1 2 3;4 5 6\n", "fields", "expected 3 sensors separated by ';' got 2"),
        (b"1 2 3;4 5;7 8 9\n", "fields", "gyro: expected 3 values got 2"),
        (b"1 2 3;4 5 6;7 8 9 1\n", "fields", "mag: expected 3 values got 4"),
        (b"1 2 3;4 q 6;7 8 9\n", "number", "gyro value b'q' is not a decimal integer"),
        (b"1 2 3;4 5 6;7 8 9\x00\n", "number", "mag value"),
        (b"1 2 -32769;4 5 6;7 8 9\n", "range", "accel z value -32769 outside int16"),
        (b"1 2 3;4 5 6;7 99999 9\n", "range", "mag y value 99999 outside int16"),
        (b"\n", "fields", "empty text line"),
        (b"1 " * 200 + b"\n", "fields", "expected at most 256"),
    ],
)
def test_errors_are_specific(line: bytes, kind: str, message: str) -> None:
    with pytest.raises(TextFrameError, match=message) as info:
        parse_line(line)
    assert info.value.kind == kind
    assert isinstance(info.value, ValueError)


def test_format_rejects_counts_outside_int16() -> None:
    with pytest.raises(ValueError, match="int16"):
        format_sample(RawSample((0, 0, 0), (0, 40000, 0), (0, 0, 0)))
