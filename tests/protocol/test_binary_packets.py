"""Binary packets: the vectors both ways, an independent layout reference, and every error."""

from __future__ import annotations

import random
from typing import Any

import pytest

from bridge.protocol.binary import (
    SAMPLE_WIRE_LEN,
    PacketError,
    decode_packet,
    decode_packet_with_seq,
    encode_command,
    encode_info,
    encode_sample,
    encode_text,
    packet_seq,
)
from bridge.protocol.cobs import CobsError, cobs_decode, cobs_encode
from bridge.records import DeviceInfo, DeviceText, HostCommand, HostCommandType, RawSample


def ref_crc(data: bytes) -> int:
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def ref_cobs_decode(encoded: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(encoded):
        code = encoded[i]
        out += encoded[i + 1 : i + code]
        i += code
        if code != 0xFF and i < len(encoded):
            out.append(0)
    return bytes(out)


def u16(b: bytes, o: int) -> int:
    return b[o] + 256 * b[o + 1]


def i16(b: bytes, o: int) -> int:
    v = u16(b, o)
    return v - 65536 if v >= 32768 else v


def u32(b: bytes, o: int) -> int:
    return b[o] + 256 * b[o + 1] + 65536 * b[o + 2] + 16777216 * b[o + 3]


def reference_fields(packet: bytes) -> tuple[str, dict[str, Any]]:
    """Decode by the byte offsets of firmware/PROTOCOL.md, written out independently."""
    assert ref_crc(packet[:-2]) == u16(packet, len(packet) - 2)
    t, seq = packet[0], u16(packet, 1)
    if t == 0x01:
        assert len(packet) == 30
        return "sample", {
            "seq": seq,
            "time_us": u32(packet, 3),
            "accel": [i16(packet, 7), i16(packet, 9), i16(packet, 11)],
            "temperature": i16(packet, 13),
            "gyro": [i16(packet, 15), i16(packet, 17), i16(packet, 19)],
            "mag_status": packet[21],
            "mag": [i16(packet, 22), i16(packet, 24), i16(packet, 26)],
        }
    if t == 0x02:
        assert len(packet) == 21
        return "info", {
            "seq": seq,
            "protocol_version": packet[3],
            "firmware_version": [packet[4], packet[5], packet[6]],
            "who_am_i": packet[7],
            "ak8963_wia": packet[8],
            "asa": [packet[9], packet[10], packet[11]],
            "gyro_fs_code": packet[12],
            "accel_fs_code": packet[13],
            "dlpf_cfg": packet[14],
            "rate_hz": u16(packet, 15),
            "mag_mode": packet[17],
            "flags": packet[18],
        }
    if t == 0x03:
        return "text", {
            "seq": seq,
            "severity": packet[3],
            "text": packet[4:-2].decode("utf-8", errors="replace"),
        }
    fields: dict[str, Any] = {"seq": seq}
    if t == 0x81:
        assert len(packet) == 7
        fields.update(command="SET_RATE", rate_hz=u16(packet, 3))
    elif t == 0x82:
        assert len(packet) == 8
        fields.update(
            command="SET_RANGES",
            gyro_fs_code=packet[3],
            accel_fs_code=packet[4],
            dlpf_cfg=packet[5],
        )
    elif t == 0x83:
        assert len(packet) == 5
        fields.update(command="REQUEST_INFO")
    elif t == 0x84:
        assert len(packet) == 6
        fields.update(command="SET_FORMAT", text_format=packet[3] == 1)
    else:
        raise AssertionError(f"type 0x{t:02x}")
    return "command", fields


def encode_record(record: Any, seq: int) -> bytes:
    if isinstance(record, RawSample):
        return encode_sample(record, seq)
    if isinstance(record, DeviceInfo):
        return encode_info(record, seq)
    if isinstance(record, DeviceText):
        return encode_text(record, seq)
    return encode_command(record)


def good_vectors(vectors: dict) -> list[dict]:
    return [v for v in vectors["packets"] if v["type"] != "corrupt"]


def test_vectors_decode_to_their_fields(vectors: dict, to_record: Any) -> None:
    for v in good_vectors(vectors):
        wire = bytes.fromhex(v["wire"])
        assert wire.endswith(b"\x00") and wire.count(0) == 1, v["name"]
        packet = cobs_decode(wire[:-1])
        assert packet.hex() == v["packet"], v["name"]
        seq, record = decode_packet_with_seq(packet, arrival_s=2.5)
        assert seq == v["fields"]["seq"] == packet_seq(packet), v["name"]
        assert record == to_record(v["type"], v["fields"], 2.5), v["name"]
        assert decode_packet(packet, 2.5) == record


def test_fields_encode_to_the_vector_wire(vectors: dict, to_record: Any) -> None:
    for v in good_vectors(vectors):
        if v.get("decode_only"):
            continue
        record = to_record(v["type"], v["fields"])
        assert encode_record(record, v["fields"]["seq"]).hex() == v["wire"], v["name"]


def test_vectors_match_the_documented_layout(vectors: dict) -> None:
    for v in good_vectors(vectors):
        wire = bytes.fromhex(v["wire"])
        packet = ref_cobs_decode(wire[:-1])
        kind, fields = reference_fields(packet)
        assert kind == v["type"], v["name"]
        assert fields == v["fields"], v["name"]


def test_corrupt_vectors_are_rejected_with_their_error_kind(vectors: dict) -> None:
    corrupt = [v for v in vectors["packets"] if v["type"] == "corrupt"]
    assert {v["error"] for v in corrupt} == {"cobs", "length", "crc", "type", "value"}
    for v in corrupt:
        wire = bytes.fromhex(v["wire"])
        if v["error"] == "cobs":
            with pytest.raises(CobsError):
                cobs_decode(wire[:-1])
            continue
        packet = cobs_decode(wire[:-1])
        with pytest.raises(PacketError) as info:
            decode_packet(packet)
        assert info.value.kind == v["error"], v["name"]
        if v["error"] != "crc" and len(packet) >= 5:
            # The CRC is good: the vector tests the length/type/value check, not the CRC.
            assert ref_crc(packet[:-2]) == u16(packet, len(packet) - 2), v["name"]


def test_vector_coverage(vectors: dict) -> None:
    by_name = {v["name"]: v for v in vectors["packets"]}
    samples = [v["fields"] for v in by_name.values() if v["type"] == "sample"]
    values = {x for s in samples for key in ("accel", "gyro", "mag") for x in s[key]}
    assert {-32768, 32767, 0} <= values
    assert {s["mag_status"] for s in samples} >= {0, 1, 3, 5, 8, 15}
    infos = [v["fields"] for v in by_name.values() if v["type"] == "info"]
    assert {i["who_am_i"] for i in infos} == {0x71, 0x73}
    texts = [v["fields"]["text"] for v in by_name.values() if v["type"] == "text"]
    assert "" in texts and any(not t.isascii() for t in texts)
    commands = {v["fields"]["command"] for v in by_name.values() if v["type"] == "command"}
    assert commands == {t.name for t in HostCommandType}


def test_sample_is_32_bytes_on_the_wire() -> None:
    rng = random.Random(32)
    for _ in range(200):
        s = RawSample(
            tuple(rng.randint(-32768, 32767) for _ in range(3)),
            tuple(rng.randint(-32768, 32767) for _ in range(3)),
            tuple(rng.randint(-32768, 32767) for _ in range(3)),
            rng.randint(-32768, 32767),
            rng.randint(0, 15),
            rng.getrandbits(32),
            rng.getrandbits(16),
        )
        wire = encode_sample(s, s.seq)
        assert len(wire) == SAMPLE_WIRE_LEN
        assert wire.index(0) == len(wire) - 1
        assert decode_packet(cobs_decode(wire[:-1])) == s


def test_every_single_bit_error_is_detected(vectors: dict) -> None:
    for name in ("sample_level_typical", "info_mpu9250_boot", "command_set_ranges"):
        v = next(p for p in vectors["packets"] if p["name"] == name)
        packet = bytes.fromhex(v["packet"])
        for bit in range(len(packet) * 8):
            damaged = bytearray(packet)
            damaged[bit // 8] ^= 1 << (bit % 8)
            with pytest.raises(PacketError) as info:
                decode_packet(bytes(damaged))
            assert info.value.kind == "crc"


def with_crc(body: bytes) -> bytes:
    crc = ref_crc(body)
    return body + bytes((crc & 0xFF, crc >> 8))


@pytest.mark.parametrize(
    ("packet", "kind", "message"),
    [
        (b"\x01\x00", "length", "packet too short: expected at least 5 bytes got 2"),
        (with_crc(b"\x03\x00\x00" + b"a" * 250), "length", "expected at most 254 bytes got 255"),
        (b"\x01\x00\x00\x12\x34", "crc", r"bad CRC: expected 0x[0-9A-F]{4} got 0x3412"),
        (with_crc(b"\x05\x00\x00"), "type", "unknown packet type 0x05"),
        (
            with_crc(b"\x01\x00\x00" + bytes(24)),
            "length",
            r"wrong payload length for SAMPLE \(0x01\): expected 25 got 24",
        ),
        (
            with_crc(b"\x02\x00\x00" + bytes(15)),
            "length",
            r"wrong payload length for INFO \(0x02\): expected 16 got 15",
        ),
        (
            with_crc(b"\x03\x00\x00"),
            "length",
            r"wrong payload length for TEXT \(0x03\): expected 1..201 got 0",
        ),
        (
            with_crc(b"\x82\x00\x00\x01\x02"),
            "length",
            r"wrong payload length for SET_RANGES \(0x82\): expected 3 got 2",
        ),
        (with_crc(b"\x03\x00\x00\x09"), "value", "TEXT severity 9 outside MAV_SEVERITY 0..7"),
        (with_crc(b"\x84\x00\x00\x07"), "value", "SET_FORMAT value 7"),
    ],
)
def test_packet_errors_are_specific(packet: bytes, kind: str, message: str) -> None:
    with pytest.raises(PacketError, match=message) as info:
        decode_packet(packet)
    assert info.value.kind == kind
    assert isinstance(info.value, ValueError)


def test_bad_crc_message_names_both_values() -> None:
    body = b"\x83\x01\x00"
    crc = ref_crc(body)
    wrong = crc ^ 0x0101
    with pytest.raises(PacketError, match=f"expected 0x{crc:04X} got 0x{wrong:04X}"):
        decode_packet(body + bytes((wrong & 0xFF, wrong >> 8)))


def test_encoders_reject_what_the_layout_cannot_hold() -> None:
    good = RawSample((0, 0, 0), (0, 0, 0), (0, 0, 0), 0, 1, 0, 0)
    with pytest.raises(ValueError, match="out of range"):
        encode_sample(RawSample((0, 0, 32768), (0, 0, 0), (0, 0, 0), 0, 1, 0), 0)
    with pytest.raises(ValueError, match="time_us and temperature are required"):
        encode_sample(RawSample((0, 0, 0), (0, 0, 0), (0, 0, 0)), 0)
    with pytest.raises(ValueError, match="out of range"):
        encode_sample(good, 65536)
    with pytest.raises(ValueError, match="out of range"):
        encode_info(DeviceInfo(rate_hz=70000), 0)
    with pytest.raises(ValueError, match="201 UTF-8 bytes, at most 200"):
        encode_text(DeviceText(6, "x" * 199 + "é"), 0)
    with pytest.raises(ValueError, match="severity 8"):
        encode_text(DeviceText(8, "x"), 0)
    with pytest.raises(ValueError, match="out of range"):
        encode_command(HostCommand(HostCommandType.SET_RATE, rate_hz=-1))
    assert len(encode_text(DeviceText(6, "x" * 198 + "é"), 0)) == 3 + 1 + 200 + 2 + 2


def test_text_with_invalid_utf8_is_kept_with_replacements() -> None:
    packet = with_crc(b"\x03\x04\x00\x03ok \xff\xc3")
    assert decode_packet(packet, 1.0) == DeviceText(3, "ok \ufffd\ufffd", 1.0)


def test_random_records_round_trip() -> None:
    rng = random.Random(99)
    for _ in range(100):
        info = DeviceInfo(
            firmware_version=(rng.randint(0, 255), rng.randint(0, 255), rng.randint(0, 255)),
            who_am_i=rng.choice([0x71, 0x73, 0x00]),
            asa=(rng.randint(0, 255), rng.randint(0, 255), rng.randint(0, 255)),
            gyro_fs_code=rng.randint(0, 3),
            accel_fs_code=rng.randint(0, 3),
            dlpf_cfg=rng.randint(0, 7),
            rate_hz=rng.randint(3, 1000),
            flags=rng.randint(0, 1),
        )
        seq = rng.getrandbits(16)
        assert decode_packet_with_seq(cobs_decode(encode_info(info, seq)[:-1])) == (seq, info)
        text = DeviceText(rng.randint(0, 7), "".join(rng.choice("aé€😀\n\x00") for _ in range(40)))
        assert decode_packet(cobs_decode(encode_text(text, seq)[:-1])) == text
        command = HostCommand(
            HostCommandType.SET_RANGES,
            gyro_fs_code=rng.randint(0, 255),
            accel_fs_code=rng.randint(0, 255),
            dlpf_cfg=rng.randint(0, 255),
            seq=seq,
        )
        assert decode_packet(cobs_decode(encode_command(command)[:-1])) == command


def test_wire_is_cobs_of_packet_plus_one_delimiter() -> None:
    command = HostCommand(HostCommandType.SET_RATE, rate_hz=500, seq=0x0100)
    wire = encode_command(command)
    body = b"\x81\x00\x01" + (500).to_bytes(2, "little")
    assert wire == cobs_encode(with_crc(body)) + b"\x00"
