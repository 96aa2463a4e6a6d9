"""FrameDecoder: chunking, resynchronisation, auto-detection, sequence gaps, restarts, counters."""

from __future__ import annotations

import dataclasses
import random
import time

import pytest

from bridge.protocol.binary import (
    SAMPLE_WIRE_LEN,
    encode_command,
    encode_info,
    encode_sample,
    encode_text,
)
from bridge.protocol.decoder import DecoderStats, FrameDecoder
from bridge.protocol.text import format_sample
from bridge.records import (
    DeviceInfo,
    DeviceText,
    Frame,
    HostCommand,
    HostCommandType,
    MagStatus,
    RawSample,
)

INFO = DeviceInfo(firmware_version=(1, 2, 3), asa=(170, 171, 172), rate_hz=200)


def sample(seq: int, time_us: int | None = None, value: int = 0) -> RawSample:
    return RawSample(
        (seq % 300 - 150 + value, -(seq % 1000), 16384),
        (3, -4, seq % 7),
        (150, -35, -420 + value),
        temperature=1000 + seq % 50,
        mag_status=int(MagStatus.NEW) if seq % 2 else 0,
        time_us=(5000 * seq) & 0xFFFFFFFF if time_us is None else time_us,
        seq=seq,
    )


def text_sample(i: int) -> RawSample:
    return RawSample((i, -i, 16384 - i), (i % 5, -3, 2), (100 + i, -200, -32768 + i))


def wire_of(record: Frame, seq: int) -> bytes:
    if isinstance(record, RawSample):
        return encode_sample(record, seq)
    if isinstance(record, DeviceInfo):
        return encode_info(record, seq)
    if isinstance(record, DeviceText):
        return encode_text(record, seq)
    assert isinstance(record, HostCommand)
    return encode_command(record)


def stamped(record: Frame, arrival_s: float) -> Frame:
    return dataclasses.replace(record, arrival_s=arrival_s)


def binary_items() -> list[tuple[Frame, bytes]]:
    records: list[tuple[Frame, int]] = [
        (INFO, 0),
        (sample(1), 1),
        (DeviceText(6, "calibrated ±0.1 °"), 2),
        (sample(3), 3),
        (sample(4), 4),
        (sample(5), 5),
    ]
    return [(r, wire_of(r, seq)) for r, seq in records]


def text_items() -> list[tuple[Frame, bytes]]:
    items = []
    for i in range(5):
        s = text_sample(i)
        line = format_sample(s)
        if i == 2:
            line = line[:-1] + b"\r\n"
        if i == 3:
            line = b"  " + line.replace(b" ", b"   ")
        items.append((s, line))
    return items


def join(items: list[tuple[Frame, bytes]]) -> tuple[bytes, list[int]]:
    """The stream and the offset just past each frame's delimiter."""
    stream = b""
    ends = []
    for _, wire in items:
        stream += wire
        ends.append(len(stream))
    return stream, ends


# -- chunking ----------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["auto", "binary"])
@pytest.mark.parametrize("prefix", [b"", b"\x11\x22\x33garbage\x00\x05\x06\x00", b"\x00\x00"])
def test_binary_split_at_every_point(fmt: str, prefix: bytes) -> None:
    items = binary_items()
    body, ends = join(items)
    stream = prefix + body
    ends = [len(prefix) + e for e in ends]
    reference_stats = None
    for split in range(len(stream) + 1):
        decoder = FrameDecoder(fmt)
        frames = decoder.feed(stream[:split], 1.0) + decoder.feed(stream[split:], 2.0)
        expected = [
            stamped(r, 1.0 if end <= split else 2.0)
            for (r, _), end in zip(items, ends, strict=True)
        ]
        assert frames == expected, split
        stats = dataclasses.astuple(decoder.stats)
        assert reference_stats is None or stats == reference_stats, split
        reference_stats = stats
        assert decoder.stats.format == "binary"
        assert decoder.stats.frames_ok == len(items)
        assert decoder.stats.bytes_skipped == len(prefix)
        assert decoder.stats.samples_lost == 0
        assert decoder.pending_bytes == 0


@pytest.mark.parametrize("fmt", ["auto", "text"])
@pytest.mark.parametrize("prefix", [b"", b"MPU9250 init ok\r\n", b"6;7 8 9\n"])
def test_text_split_at_every_point(fmt: str, prefix: bytes) -> None:
    items = text_items()
    body, ends = join(items)
    stream = prefix + body
    ends = [len(prefix) + e for e in ends]
    reference_stats = None
    for split in range(len(stream) + 1):
        decoder = FrameDecoder(fmt)
        frames = decoder.feed(stream[:split], 1.0) + decoder.feed(stream[split:], 2.0)
        expected = [
            stamped(r, 1.0 if end <= split else 2.0)
            for (r, _), end in zip(items, ends, strict=True)
        ]
        assert frames == expected, split
        stats = dataclasses.astuple(decoder.stats)
        assert reference_stats is None or stats == reference_stats, split
        reference_stats = stats
        assert decoder.stats.format == "text"
        assert decoder.stats.frames_ok == len(items)
        if fmt == "auto":
            # Before detection nothing is known to be corrupt: the banner is skipped bytes.
            assert decoder.stats.frames_corrupt == 0
            assert decoder.stats.bytes_skipped == len(prefix)


@pytest.mark.parametrize("fmt", ["auto", "binary"])
def test_byte_by_byte_feeding_stamps_the_byte_that_completed_each_frame(fmt: str) -> None:
    items = binary_items()
    stream, ends = join(items)
    decoder = FrameDecoder(fmt)
    frames: list[Frame] = []
    for i in range(len(stream)):
        frames += decoder.feed(stream[i : i + 1], float(i))
    assert frames == [stamped(r, float(end - 1)) for (r, _), end in zip(items, ends, strict=True)]


def test_text_byte_by_byte() -> None:
    items = text_items()
    stream, ends = join(items)
    decoder = FrameDecoder()
    frames: list[Frame] = []
    for i in range(len(stream)):
        frames += decoder.feed(bytearray(stream[i : i + 1]), float(i))
    assert frames == [stamped(r, float(end - 1)) for (r, _), end in zip(items, ends, strict=True)]


# -- garbage, resynchronisation, counters -----------------------------------------------------


def test_garbage_between_binary_frames_is_counted_and_skipped() -> None:
    a, b, c, d, e = (encode_sample(sample(i), i) for i in range(1, 6))
    garbage1 = b"\x11\x22\x33\x00"  # a frame that fails COBS/CRC
    garbage2 = b"\x05\x01\x02\x03\x04\x00"  # COBS-valid, too short for a packet
    stream = a + b + c + garbage1 + d + b"\x00\x00" + garbage2 + e
    decoder = FrameDecoder()
    frames = decoder.feed(stream, 7.0)
    assert [f.seq for f in frames] == [1, 2, 3, 4, 5]
    stats = decoder.stats
    assert stats.frames_ok == 5
    assert stats.frames_corrupt == 2
    assert stats.bytes_skipped == len(garbage1) + 2 + len(garbage2)
    assert stats.samples_lost == 0
    assert "packet too short" in stats.last_error


def test_garbage_glued_to_a_frame_loses_only_that_frame() -> None:
    packets = [encode_sample(sample(i), i) for i in range(10, 15)]
    stream = b"".join(packets[:3]) + b"\xaa\xbb" + packets[3] + packets[4]
    decoder = FrameDecoder("binary")
    frames = decoder.feed(stream, 0.0)
    assert [f.seq for f in frames] == [10, 11, 12, 14]
    assert decoder.stats.frames_corrupt == 1
    assert decoder.stats.samples_lost == 1
    assert frames[-1].lost_before == 1
    assert decoder.stats.last_error.startswith("binary frame of 33 bytes:")


def test_garbage_lines_in_text() -> None:
    lines = [format_sample(text_sample(i)) for i in range(6)]
    stream = b"".join(lines[:3]) + b"hello\r\n" + lines[3] + b"\r\n  \n" + b"1 2 3;4\n" + lines[4]
    stream += b"1 2 3;4 5 6;7 8 40000\n" + lines[5]
    decoder = FrameDecoder()
    frames = decoder.feed(stream, 0.0)
    assert frames == [text_sample(i) for i in range(6)]
    stats = decoder.stats
    assert stats.frames_corrupt == 3
    assert stats.bytes_skipped == len(b"hello\r\n") + 4 + len(b"1 2 3;4\n") + 23
    assert "outside int16" in stats.last_error


def test_random_garbage_resynchronises_and_byte_counts_add_up() -> None:
    rng = random.Random(5)
    decoder = FrameDecoder()
    valid_bytes = 0
    fed = 0
    expected_seqs = []
    garbage_frames = 0
    stream = b"".join(encode_sample(sample(i), i) for i in range(3))
    valid_bytes += len(stream)
    expected_seqs += [0, 1, 2]
    for seq in range(3, 400):
        wire = encode_sample(sample(seq), seq)
        if rng.random() < 0.2:
            junk = bytes(rng.randint(1, 255) for _ in range(rng.randint(1, 40)))
            stream += junk + b"\x00"
            garbage_frames += 1
        stream += wire
        valid_bytes += len(wire)
        expected_seqs.append(seq)
    frames: list[Frame] = []
    pos = 0
    while pos < len(stream):
        n = rng.randint(1, 100)
        frames += decoder.feed(stream[pos : pos + n], pos)
        fed += len(stream[pos : pos + n])
        pos += n
    assert [f.seq for f in frames] == expected_seqs
    stats = decoder.stats
    assert stats.frames_corrupt == garbage_frames
    assert stats.frames_ok == len(expected_seqs)
    assert fed == valid_bytes + stats.bytes_skipped + decoder.pending_bytes
    assert stats.samples_lost == 0


@pytest.mark.parametrize("fmt", ["auto", "binary", "text"])
def test_random_noise_never_raises(fmt: str) -> None:
    rng = random.Random(fmt)
    decoder = FrameDecoder(fmt)
    alphabet = bytes(range(256)) + b"\x00" * 20 + b"\n" * 20 + b"0123456789 ;-" * 10
    fed = 0
    for _ in range(300):
        chunk = bytes(rng.choice(alphabet) for _ in range(rng.randint(0, 200)))
        frames = decoder.feed(chunk, 0.0)
        fed += len(chunk)
        assert isinstance(frames, list)
    stats = decoder.stats
    assert stats.format in (None, "binary", "text")
    assert stats.bytes_skipped <= fed
    assert decoder.pending_bytes <= 3 * 512 + 200


# -- overlong frames ----------------------------------------------------------------------------


@pytest.mark.parametrize("chunk", [1, 7, 100, 513, 10_000])
def test_overlong_binary_frame_is_discarded_once(chunk: int) -> None:
    good = [encode_sample(sample(i), i) for i in range(4)]
    stream = b"".join(good[:3]) + b"\x55" * 600 + b"\x00" + good[3]
    decoder = FrameDecoder()
    frames: list[Frame] = []
    for pos in range(0, len(stream), chunk):
        frames += decoder.feed(stream[pos : pos + chunk], 0.0)
        assert decoder.pending_bytes <= 512 + 32
    assert [f.seq for f in frames] == [0, 1, 2, 3]
    assert decoder.stats.frames_corrupt == 1
    assert decoder.stats.bytes_skipped == 601
    assert "longer than 512 bytes" in decoder.stats.last_error


def test_frame_of_512_bytes_is_not_overlong_but_still_corrupt() -> None:
    decoder = FrameDecoder("binary")
    decoder.feed(b"\x55" * 512 + b"\x00", 0.0)
    assert decoder.stats.frames_corrupt == 1
    assert "longer than" not in decoder.stats.last_error
    decoder.feed(b"\x55" * 513 + b"\x00", 0.0)
    assert decoder.stats.frames_corrupt == 2
    assert "longer than 512 bytes" in decoder.stats.last_error
    assert decoder.stats.bytes_skipped == 513 + 514


@pytest.mark.parametrize("chunk", [1, 50, 257, 10_000])
def test_overlong_text_line_is_discarded_once(chunk: int) -> None:
    lines = [format_sample(text_sample(i)) for i in range(4)]
    stream = b"".join(lines[:3]) + b"1 " * 150 + b"\n" + lines[3]
    decoder = FrameDecoder()
    frames: list[Frame] = []
    for pos in range(0, len(stream), chunk):
        frames += decoder.feed(stream[pos : pos + chunk], 0.0)
        assert decoder.pending_bytes <= 256 + 64
    assert frames == [text_sample(i) for i in range(4)]
    assert decoder.stats.frames_corrupt == 1
    assert decoder.stats.bytes_skipped == 301
    assert "longer than 256 bytes" in decoder.stats.last_error


# -- auto-detection ----------------------------------------------------------------------------


def test_auto_detect_waits_for_three_valid_frames() -> None:
    packets = [encode_sample(sample(i), i) for i in range(4)]
    decoder = FrameDecoder()
    assert decoder.stats.format is None
    assert decoder.feed(packets[0] + packets[1], 1.0) == []
    assert decoder.stats.format is None
    assert decoder.pending_bytes == 64
    frames = decoder.feed(packets[2], 2.0)
    assert decoder.stats.format == "binary"
    assert frames == [stamped(sample(0), 1.0), stamped(sample(1), 1.0), stamped(sample(2), 2.0)]
    assert decoder.feed(packets[3], 3.0) == [stamped(sample(3), 3.0)]
    assert decoder.stats.frames_ok == 4


def test_auto_detect_text() -> None:
    lines = [format_sample(text_sample(i)) for i in range(3)]
    decoder = FrameDecoder()
    assert decoder.feed(lines[0] + lines[1], 1.0) == []
    assert decoder.stats.format is None
    assert decoder.feed(lines[2], 2.0) == [
        stamped(text_sample(0), 1.0),
        stamped(text_sample(1), 1.0),
        stamped(text_sample(2), 2.0),
    ]
    assert decoder.stats.format == "text"


def test_auto_detect_needs_the_three_in_a_row() -> None:
    p = [encode_sample(sample(i), i) for i in range(6)]
    stream = p[0] + p[1] + b"\x42\x00" + p[3] + b"\x01\x02\x00" + p[4] + p[5]
    decoder = FrameDecoder()
    assert decoder.feed(stream, 0.0) == []
    assert decoder.stats.format is None
    frames = decoder.feed(encode_sample(sample(6), 6), 0.0)
    assert [f.seq for f in frames] == [4, 5, 6]
    assert decoder.stats.frames_corrupt == 0
    assert decoder.stats.bytes_skipped == len(stream) - len(p[4] + p[5])
    assert decoder.stats.samples_lost == 0  # loss counting starts with the first frame returned


def test_auto_detect_decides_on_the_earliest_third_frame() -> None:
    # A TEXT packet whose text holds three report lines: in the byte stream the third text line
    # ends before the third binary packet does, so the rule picks text.
    lines = "\n" + "".join(format_sample(text_sample(i)).decode() for i in range(3))
    stream = (
        encode_info(INFO, 0) + encode_text(DeviceText(6, lines), 1) + encode_sample(sample(2), 2)
    )
    decoder = FrameDecoder()
    frames = decoder.feed(stream, 0.0)
    assert decoder.stats.format == "text"
    assert frames == [text_sample(i) for i in range(3)]
    # With the lines in the fourth packet, binary completes first.
    stream = encode_info(INFO, 0) + encode_sample(sample(1), 1) + encode_sample(sample(2), 2)
    stream += encode_text(DeviceText(6, lines), 3)
    decoder = FrameDecoder()
    frames = decoder.feed(stream, 0.0)
    assert decoder.stats.format == "binary"
    assert [type(f) for f in frames] == [DeviceInfo, RawSample, RawSample, DeviceText]


def test_undecided_bytes_stay_bounded() -> None:
    rng = random.Random(3)
    decoder = FrameDecoder()
    total = 0
    for _ in range(200):
        chunk = bytes(rng.randint(1, 255) for _ in range(500)).replace(b"\n", b" ")
        decoder.feed(chunk, 0.0)
        total += len(chunk)
        assert decoder.pending_bytes <= 600
    assert decoder.stats.format is None
    assert decoder.stats.bytes_skipped + decoder.pending_bytes == total
    assert decoder.stats.frames_corrupt == 0


def test_fixed_format_does_not_detect() -> None:
    lines = b"".join(format_sample(text_sample(i)) for i in range(5))
    decoder = FrameDecoder("binary")
    assert decoder.feed(lines, 0.0) == []
    assert decoder.stats.format == "binary"
    packets = b"".join(encode_sample(sample(i), i) for i in range(5))
    decoder = FrameDecoder("text")
    assert decoder.feed(packets + b"\n", 0.0) == []
    assert decoder.stats.frames_corrupt >= 1
    assert decoder.stats.format == "text"


def test_unknown_format_is_rejected() -> None:
    with pytest.raises(ValueError, match="unknown wire format 'cobs'"):
        FrameDecoder("cobs")
    assert FrameDecoder().fmt == "auto"


# -- sequence numbers --------------------------------------------------------------------------


def feed_records(decoder: FrameDecoder, records: list[tuple[Frame, int]]) -> list[Frame]:
    return decoder.feed(b"".join(wire_of(r, seq) for r, seq in records), 0.0)


def test_seq_gap_rule_from_the_vectors(vectors: dict) -> None:
    """Section 1.5's rule, with firmware times that match the gap (5 ms per number at 200 Hz):
    the cross-check with the clock must then confirm exactly the vector's loss. INFO and TEXT
    carry no time, so their gap is confirmed by the SAMPLE that follows them."""
    for case in vectors["seq_gaps"]:
        last, seq = case["last_seq"], case["seq"]
        step = (seq - last) & 0xFFFF
        t0 = 1_000_000
        first = sample(last, time_us=t0)
        records: list[tuple[Frame, int]] = [(first, last)]
        if case["packet"] == "sample":
            records.append((sample(seq, time_us=t0 + 5000 * step), seq))
        else:
            second = INFO if case["packet"] == "info" else DeviceText(6, "hello")
            records.append((second, seq))
            after = (seq + 1) & 0xFFFF
            records.append((sample(after, time_us=t0 + 5000 * (step + 1)), after))
        decoder = FrameDecoder("binary")
        frames = feed_records(decoder, records)
        assert len(frames) == len(records)
        assert decoder.stats.samples_lost == case["lost"], case
        assert decoder.stats.device_restarts == int(case["restart"]), case
        assert decoder.stats.sequence_glitches == 0, case


def test_gaps_over_all_packet_types_and_lost_before() -> None:
    records: list[tuple[Frame, int]] = [
        (sample(10), 10),
        (sample(11), 11),
        (sample(13), 13),  # 12 lost
        (INFO, 14),
        (DeviceText(4, "x"), 16),  # 15 lost
        (sample(20), 20),  # 17..19 lost
        (sample(21), 21),
    ]
    decoder = FrameDecoder("binary")
    frames = feed_records(decoder, records)
    assert decoder.stats.samples_lost == 5
    assert [f.lost_before for f in frames if isinstance(f, RawSample)] == [0, 0, 1, 4, 0]
    assert decoder.stats.device_restarts == 0


def test_wrap_around_65535_to_0() -> None:
    seqs = [65533, 65534, 65535, 0, 1, 2]
    base = 0xFFFFFFFF - 12_000  # firmware micros wraps too
    records = [(sample(s, time_us=(base + 5000 * i) & 0xFFFFFFFF), s) for i, s in enumerate(seqs)]
    decoder = FrameDecoder()
    frames = feed_records(decoder, records)
    assert [f.seq for f in frames] == seqs
    assert decoder.stats.samples_lost == 0
    assert decoder.stats.device_restarts == 0
    decoder = FrameDecoder("binary")
    feed_records(
        decoder,
        [(sample(65534, base), 65534), (sample(65535, base + 5000), 65535), (sample(1, 7000), 1)],
    )
    assert decoder.stats.samples_lost == 1


def test_restart_on_boot_info() -> None:
    records: list[tuple[Frame, int]] = [(sample(s), s) for s in range(1000, 1005)]
    records += [(INFO, 0), (sample(1, time_us=400_000), 1), (sample(2, time_us=405_000), 2)]
    decoder = FrameDecoder("binary")
    frames = feed_records(decoder, records)
    assert len(frames) == 8
    assert decoder.stats.device_restarts == 1
    assert decoder.stats.samples_lost == 0
    assert all(f.lost_before == 0 for f in frames if isinstance(f, RawSample))


def test_restart_on_backwards_step_and_on_firmware_clock_going_back() -> None:
    decoder = FrameDecoder("binary")
    feed_records(decoder, [(sample(40000), 40000), (sample(5, time_us=10_000), 5)])
    assert (decoder.stats.device_restarts, decoder.stats.samples_lost) == (1, 0)
    # Forward in seq (would be 49 lost) but micros went back from 50 s to 1 ms: a reboot whose
    # INFO was missed.
    decoder = FrameDecoder("binary")
    feed_records(
        decoder,
        [(sample(100, time_us=50_000_000), 100), (sample(150, time_us=1000), 150)],
    )
    assert (decoder.stats.device_restarts, decoder.stats.samples_lost) == (1, 0)
    # A genuine gap keeps its loss: time moves forward.
    decoder = FrameDecoder("binary")
    feed_records(
        decoder,
        [(sample(100, time_us=50_000_000), 100), (sample(150, time_us=50_250_000), 150)],
    )
    assert (decoder.stats.device_restarts, decoder.stats.samples_lost) == (0, 49)


# -- reset, counters, commands, speed ---------------------------------------------------------


def test_reset_forgets_partial_data_and_seq_but_keeps_counters() -> None:
    packets = [encode_sample(sample(i), i) for i in range(100, 106)]
    decoder = FrameDecoder()
    decoder.feed(b"".join(packets[:3]) + b"\x99\x00", 0.0)
    assert decoder.stats.frames_corrupt == 1
    decoder.feed(packets[3][:10], 0.0)
    decoder.reset()
    assert decoder.stats.format is None  # "auto" detects again after a reconnect
    assert decoder.stats.frames_ok == 3
    assert decoder.stats.frames_corrupt == 1
    assert decoder.stats.bytes_skipped == 2 + 10
    assert decoder.pending_bytes == 0
    after = [encode_info(INFO, 0)] + [encode_sample(sample(i), i) for i in range(1, 4)]
    frames = decoder.feed(packets[3][10:] + b"".join(after), 1.0)
    assert [type(f) for f in frames] == [DeviceInfo, RawSample, RawSample, RawSample]
    assert decoder.stats.device_restarts == 0  # the last seq (102) was forgotten
    assert decoder.stats.samples_lost == 0
    assert decoder.stats.format == "binary"


def test_reset_in_fixed_format_keeps_it() -> None:
    decoder = FrameDecoder("text")
    decoder.feed(b"1 2 3;", 0.0)
    decoder.reset()
    assert decoder.stats.format == "text"
    assert decoder.feed(b"4 5 6;7 8 9\n", 0.0) == []  # the first half was forgotten
    assert decoder.stats.frames_corrupt == 1


def test_blank_lines_and_empty_frames_are_not_corrupt() -> None:
    decoder = FrameDecoder("text")
    decoder.feed(b"\n\r\n  \t\n" + format_sample(text_sample(1)), 0.0)
    assert (decoder.stats.frames_corrupt, decoder.stats.bytes_skipped) == (0, 7)
    decoder = FrameDecoder("binary")
    decoder.feed(b"\x00\x00" + encode_sample(sample(1), 1) + b"\x00", 0.0)
    assert (decoder.stats.frames_corrupt, decoder.stats.bytes_skipped) == (0, 3)


def test_host_commands_decode_for_the_firmware_side() -> None:
    commands = [
        HostCommand(HostCommandType.REQUEST_INFO, seq=1),
        HostCommand(HostCommandType.SET_RATE, rate_hz=500, seq=2),
        HostCommand(HostCommandType.SET_RANGES, gyro_fs_code=1, accel_fs_code=2, dlpf_cfg=3, seq=3),
        HostCommand(HostCommandType.SET_FORMAT, text_format=True, seq=4),
    ]
    decoder = FrameDecoder("binary")
    frames = decoder.feed(b"\x00" + b"".join(encode_command(c) for c in commands), 0.0)
    assert frames == commands
    assert decoder.stats.frames_ok == 4


def test_empty_feed() -> None:
    decoder = FrameDecoder()
    assert decoder.feed(b"", 1.0) == []
    assert decoder.stats == DecoderStats()


def test_binary_decoding_is_fast_enough_for_1khz() -> None:
    stream = b"".join(encode_sample(sample(i & 0xFFFF), i & 0xFFFF) for i in range(20_000))
    decoder = FrameDecoder("binary")
    start = time.perf_counter()
    count = 0
    for pos in range(0, len(stream), 256):  # serial reads of a few hundred bytes
        count += len(decoder.feed(stream[pos : pos + 256], 0.0))
    elapsed = time.perf_counter() - start
    assert count == 20_000
    assert decoder.stats.samples_lost == 0
    # Measured at about 5 us per sample; 100 us would still be only 10 % of a core at 1 kHz.
    assert elapsed / count < 100e-6


def test_bytes_for_samples_counts_the_frames_still_to_come_in_a_binary_stream() -> None:
    frames = [encode_sample(sample(seq), seq) for seq in range(3)]
    assert all(len(frame) == SAMPLE_WIRE_LEN for frame in frames)
    assert FrameDecoder("auto").bytes_for_samples(4) == 0  # the format is not known yet
    decoder = FrameDecoder("binary")
    assert decoder.bytes_for_samples(4) == 4 * SAMPLE_WIRE_LEN
    decoder.feed(frames[0] + frames[1][:10], 1.0)
    # Ten bytes of the next frame are in: four more frames need 4 x 32 - 10 bytes.
    assert decoder.bytes_for_samples(4) == 4 * SAMPLE_WIRE_LEN - 10
    assert decoder.bytes_for_samples(0) == 0
    decoder.feed(frames[1][10:], 1.1)
    assert decoder.bytes_for_samples(1) == SAMPLE_WIRE_LEN
    text = FrameDecoder("text")
    text.feed(format_sample(text_sample(1)), 1.0)
    assert text.bytes_for_samples(4) == 0  # lines have no fixed length
