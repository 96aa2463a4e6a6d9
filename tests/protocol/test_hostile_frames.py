"""Frames with a good checksum (or lines that parse) but hostile content: never delivered with
unusable content, never a crash, and sequence-gap accounting that random numbers cannot fool.

Packets are built here byte by byte (struct + the table CRC + COBS), not with the encoders, so
fields the encoders would refuse can be sent.
"""

from __future__ import annotations

import itertools
import random
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from wire_streams import check_counters

from bridge.protocol.cobs import cobs_encode
from bridge.protocol.crc import crc16_ccitt_false_py
from bridge.protocol.decoder import FrameDecoder
from bridge.protocol.sequence import DEFAULT_SEQUENCE_SETTINGS
from bridge.records import DeviceInfo, DeviceText, Frame, HostCommand, RawSample

PERIOD_US = 5000  # 200 Hz


def wire(packet_type: int, seq: int, payload: bytes) -> bytes:
    body = struct.pack("<BH", packet_type, seq) + payload
    return cobs_encode(body + struct.pack("<H", crc16_ccitt_false_py(body))) + b"\x00"


def info_payload(
    version: int = 1, gyro_fs: int = 0, accel_fs: int = 0, dlpf: int = 3, rate_hz: int = 200
) -> bytes:
    return struct.pack(
        "<12BHBB", version, 1, 0, 0, 0x71, 0x48, 176, 177, 165, gyro_fs, accel_fs, dlpf, rate_hz,
        0x16, 1,
    )  # fmt: skip


def sample_payload(time_us: int, value: int = 0) -> bytes:
    return struct.pack("<I3hh3hB3h", time_us, value, 0, 16384, 100, 1, 2, 3, 1, 150, -35, -420)


def sample_wire(seq: int, time_us: int) -> bytes:
    return wire(0x01, seq & 0xFFFF, sample_payload(time_us & 0xFFFFFFFF))


def usable(record: Frame) -> bool:
    """What downstream stages can use, stated independently of the decoder's checks."""
    if isinstance(record, RawSample):
        counts = (*record.accel, *record.gyro, *record.mag)
        return all(-32768 <= c <= 32767 for c in counts) and 0 <= record.mag_status <= 255
    if isinstance(record, DeviceInfo):
        return (
            record.protocol_version >= 1
            and record.gyro_fs_code <= 3
            and record.accel_fs_code <= 3
            and record.dlpf_cfg <= 7
            and 3 <= record.rate_hz <= 1000
        )
    if isinstance(record, DeviceText):
        return 0 <= record.severity <= 7
    return isinstance(record, HostCommand)


def decode(stream: bytes, fmt: str = "binary") -> tuple[list[Frame], FrameDecoder]:
    decoder = FrameDecoder(fmt)
    out = decoder.feed(stream, 0.0)
    check_counters(decoder)
    return out, decoder


# -- content ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("fields", "named"),
    [
        ({"version": 0}, "protocol_version"),
        ({"gyro_fs": 4}, "range codes"),
        ({"accel_fs": 255}, "range codes"),
        ({"dlpf": 8}, "dlpf_cfg"),
        ({"rate_hz": 0}, "rate_hz"),
        ({"rate_hz": 2}, "rate_hz"),
        ({"rate_hz": 1001}, "rate_hz"),
        ({"rate_hz": 65535}, "rate_hz"),
    ],
)
def test_info_with_impossible_fields_is_rejected_as_range(fields: dict, named: str) -> None:
    stream = sample_wire(1, 5000) + wire(0x02, 2, info_payload(**fields)) + sample_wire(3, 15000)
    out, decoder = decode(stream)
    assert [type(r) for r in out] == [RawSample, RawSample]
    assert (decoder.stats.frames_corrupt, decoder.stats.corrupt_range) == (1, 1)
    assert named in decoder.stats.last_error
    assert decoder.stats.samples_lost == 0  # its number was seen: it is corrupt, not lost


def test_info_of_a_newer_protocol_is_delivered_with_a_warning() -> None:
    out, decoder = decode(wire(0x02, 0, info_payload(version=2)))
    assert [type(r) for r in out] == [DeviceInfo]
    assert "protocol version 2" in decoder.stats.last_warning


@pytest.mark.parametrize("packet_type", [0x00, 0x04, 0x7F, 0x80, 0x85, 0xFF])
def test_unknown_type_with_a_good_crc(packet_type: int) -> None:
    out, decoder = decode(wire(packet_type, 5, b"\x01\x02\x03"))
    assert out == []
    assert (decoder.stats.frames_corrupt, decoder.stats.corrupt_unknown_type) == (1, 1)


@pytest.mark.parametrize("severity", [8, 9, 200, 255])
def test_text_severity_beyond_mav_severity(severity: int) -> None:
    out, decoder = decode(wire(0x03, 5, bytes((severity,)) + b"hi"))
    assert out == []
    assert decoder.stats.corrupt_range == 1


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        (b"nan 0 0;0 0 0;0 0 0\n", "parse"),
        (b"0 inf 0;0 0 0;0 0 0\n", "parse"),
        (b"0 0 -inf;0 0 0;0 0 0\n", "parse"),
        (b"0 0 0;1e999 0 0;0 0 0\n", "parse"),
        (b"0 0 0;0 0x10 0;0 0 0\n", "parse"),
        ("0 0 0;0 0 ٣;0 0 0\n".encode(), "parse"),  # an Arabic-Indic digit
        ("0 0 0;0 0 0;１ 0 0\n".encode(), "parse"),  # a fullwidth digit
        (b"0 0 0;0 0 0;0 0 99999999999999999999999999\n", "range"),
        (b"-32769 0 0;0 0 0;0 0 0\n", "range"),
    ],
)
def test_text_lines_with_non_finite_or_out_of_range_values(line: bytes, reason: str) -> None:
    good = b"1 2 3;4 5 6;7 8 9\n"
    out, decoder = decode(good + line + good, "text")
    assert len(out) == 2
    assert decoder.stats.frames_corrupt == 1
    assert getattr(decoder.stats, "corrupt_" + reason) == 1


# -- firmware time and sequence numbers ------------------------------------------------------


def test_frozen_firmware_clock_is_counted_and_its_samples_kept() -> None:
    times = [PERIOD_US * s for s in range(1, 21)]
    for s in range(10, 15):
        times[s - 1] = times[8]  # the clock stops at sample 9 for five samples
    out, decoder = decode(b"".join(sample_wire(s, times[s - 1]) for s in range(1, 21)))
    assert [r.seq for r in out if isinstance(r, RawSample)] == list(range(1, 21))
    st_ = decoder.stats
    assert (st_.clock_frozen, st_.frames_corrupt) == (5, 0)
    assert "did not advance" in st_.last_warning
    assert (st_.samples_lost, st_.device_restarts, st_.sequence_glitches) == (0, 0, 0)


def test_firmware_time_leaping_ahead_is_counted() -> None:
    times = [1_000_000 + PERIOD_US * s for s in range(1, 11)]
    times[4] += 10_000_000  # sample 5 claims 10 s later, with the next number
    out, decoder = decode(b"".join(sample_wire(s, times[s - 1]) for s in range(1, 11)))
    assert len(out) == 10  # the counts are fine; the time base downstream sees the step
    assert decoder.stats.time_jumps == 1
    assert "jumped" in decoder.stats.last_warning
    # Sample 6 is then behind sample 5: by section 1.5 a restart, and nothing counted lost.
    assert (decoder.stats.device_restarts, decoder.stats.samples_lost) == (1, 0)


def test_a_gap_the_firmware_clock_supports_is_lost_samples() -> None:
    seqs = [*range(1, 11), 50, 51]
    out, decoder = decode(b"".join(sample_wire(s, PERIOD_US * s) for s in seqs))
    assert decoder.stats.samples_lost == 39
    assert [r.lost_before for r in out if isinstance(r, RawSample)][-2:] == [39, 0]
    assert decoder.stats.sequence_glitches == 0


def test_a_backward_number_with_the_clock_running_on_is_a_glitch_not_a_reboot() -> None:
    seqs = [*range(1, 6), 3, 7, 8]  # a SAMPLE numbered 3 where 6 was due
    out, decoder = decode(b"".join(sample_wire(s, PERIOD_US * i) for i, s in enumerate(seqs, 1)))
    assert len(out) == 8
    assert (decoder.stats.device_restarts, decoder.stats.sequence_glitches) == (0, 1)
    assert decoder.stats.samples_lost == 3  # 3 -> 7: the clock allows it (slack), so believed
    # A real reboot: micros back near 0.
    out, decoder = decode(sample_wire(500, 9_000_000) + sample_wire(1, 40_000))
    assert (decoder.stats.device_restarts, decoder.stats.sequence_glitches) == (1, 0)


def test_a_gap_the_firmware_clock_does_not_support_is_a_glitch() -> None:
    stream = wire(0x02, 0, info_payload()) + b"".join(
        sample_wire(s, PERIOD_US * s) for s in range(1, 6)
    )
    stream += sample_wire(20000, PERIOD_US * 6) + sample_wire(20001, PERIOD_US * 7)
    out, decoder = decode(stream)
    assert len(out) == 8
    assert (decoder.stats.samples_lost, decoder.stats.sequence_glitches) == (0, 1)
    assert "without the firmware time" in decoder.stats.last_warning


def test_without_a_previous_sample_time_only_a_few_losses_are_believed() -> None:
    # After the boot INFO nothing tells how long it has been: a jump to 30000 is a glitch, a
    # step of a few numbers is believed.
    out, decoder = decode(wire(0x02, 0, info_payload()) + sample_wire(30000, 123))
    assert len(out) == 2
    assert (decoder.stats.samples_lost, decoder.stats.sequence_glitches) == (0, 1)
    out, decoder = decode(wire(0x02, 0, info_payload()) + sample_wire(4, 123))
    assert out[1].lost_before == 3  # type: ignore[union-attr]
    assert (decoder.stats.samples_lost, decoder.stats.sequence_glitches) == (3, 0)


def test_random_sequence_numbers_do_not_invent_losses() -> None:
    rng = random.Random(11)
    n, hostile = 3000, 0
    stream = wire(0x02, 0, info_payload())
    for s in range(1, n + 1):
        seq = s
        if rng.random() < 0.2:
            seq, hostile = rng.getrandbits(16), hostile + 1
        stream += sample_wire(seq, 1_000_000 + PERIOD_US * s)
    out, decoder = decode(stream)
    st_ = decoder.stats
    assert len(out) == n + 1  # the counts are fine in every one of them
    # Every hostile number is noticed, going to it or coming back from it; the clock ran on
    # by one period each time, so none of them looks like a reboot.
    assert st_.sequence_glitches >= hostile
    assert st_.device_restarts == 0
    # Nothing was lost; each glitch-free step can admit at most the slack the rule allows.
    slack = DEFAULT_SEQUENCE_SETTINGS.slack_packets + 2
    assert st_.samples_lost <= 2 * hostile * slack
    seqs = [r.seq or 0 for r in out if isinstance(r, RawSample)]
    steps = [(b - a) & 0xFFFF for a, b in itertools.pairwise(seqs)]
    naive = sum(step - 1 for step in steps if 0 < step <= 0x8000)
    assert naive > 1000 * st_.samples_lost  # what the numbers alone would have claimed


# -- anything with a good CRC ----------------------------------------------------------------

_packet = st.one_of(
    st.tuples(st.just(0x01), st.binary(min_size=25, max_size=25)),
    st.tuples(st.just(0x02), st.binary(min_size=16, max_size=16)),
    st.tuples(st.integers(0, 255), st.binary(max_size=40)),
)


@settings(derandomize=True, max_examples=300, deadline=None, database=None)
@given(
    packets=st.lists(st.tuples(_packet, st.integers(0, 0xFFFF), st.booleans()), max_size=40),
    chunk=st.integers(1, 200),
)
def test_checksum_valid_hostile_packets_never_deliver_unusable_content(
    packets: list[tuple[tuple[int, bytes], int, bool]], chunk: int
) -> None:
    stream = b""
    for index, ((packet_type, payload), seq, follow_on) in enumerate(packets):
        # Mix arbitrary numbers with ones that follow on, so sequence checks run both ways.
        stream += wire(packet_type, index if follow_on else seq, payload)
    decoder = FrameDecoder("binary")
    out: list[Frame] = []
    for pos in range(0, len(stream), chunk):
        out += decoder.feed(stream[pos : pos + chunk], 0.0)
        check_counters(decoder)
    assert all(usable(r) for r in out), [r for r in out if not usable(r)]
    assert decoder.stats.frames_ok + decoder.stats.frames_corrupt == len(packets)


@settings(derandomize=True, max_examples=100, deadline=None, database=None)
@given(
    # From the second SAMPLE on: the first one has no earlier firmware time to be checked with.
    hostile=st.lists(st.tuples(st.integers(2, 400), st.integers(0, 0xFFFF)), max_size=30),
    rate_hz=st.sampled_from([10, 200, 1000]),
)
def test_random_numbers_among_good_ones_never_count_as_many_losses(
    hostile: list[tuple[int, int]], rate_hz: int
) -> None:
    period_us = 1_000_000 // rate_hz
    numbers = dict(hostile)  # position -> the number sent instead of the right one
    stream = wire(0x02, 0, info_payload(rate_hz=rate_hz))
    for s in range(1, 401):
        stream += sample_wire(numbers.get(s, s), 7_000_000 + period_us * s)
    out, decoder = decode(stream)
    st_ = decoder.stats
    assert len(out) == 401
    assert st_.device_restarts == 0
    # Nothing was lost: every confirmed loss fits in the slack the rule allows per glitch.
    slack = DEFAULT_SEQUENCE_SETTINGS.slack_packets + 2
    assert st_.samples_lost <= 2 * len(numbers) * slack
    if not numbers:
        assert (st_.samples_lost, st_.sequence_glitches) == (0, 0)
