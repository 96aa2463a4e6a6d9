#!/usr/bin/env python3
"""Regenerate firmware/protocol-vectors.json, the wire-protocol test vectors.

The vectors are read by the bridge's tests (tests/protocol) and by the firmware's tests, so both
sides are held to one contract (firmware/PROTOCOL.md). The CRC check value and the COBS examples
are the published ones, written out here literally; packets are built with the bridge's encoders
and every vector is checked against the decoder before it is written. The tests additionally
check every packet with an independent reference CRC, COBS and byte-offset layout.

    python tools/make_protocol_vectors.py          # rewrite the file
    python tools/make_protocol_vectors.py --check  # exit 1 if the file is not up to date
"""

from __future__ import annotations

import argparse
import contextlib
import json
import struct
import sys
from pathlib import Path
from typing import Any

from bridge.protocol.binary import (
    PacketError,
    decode_packet,
    encode_command,
    encode_info,
    encode_sample,
    encode_text,
)
from bridge.protocol.cobs import CobsError, cobs_decode, cobs_encode
from bridge.protocol.crc import crc16_ccitt_false
from bridge.protocol.text import TextFrameError, parse_line
from bridge.records import (
    DeviceInfo,
    DeviceText,
    HostCommand,
    HostCommandType,
    MagStatus,
    RawSample,
)

VECTORS_PATH = Path(__file__).resolve().parents[1] / "firmware" / "protocol-vectors.json"

DESCRIPTION = (
    "imu-bridge wire protocol test vectors (see firmware/PROTOCOL.md). Hex strings are lowercase "
    "bytes without separators. packets[].wire is the complete wire form incl. the 0x00 "
    "delimiter; packets[].packet is the COBS-decoded packet (type, seq, payload, crc) where one "
    "exists. decode_only vectors cannot be re-encoded from their fields (invalid UTF-8 is "
    "replaced by U+FFFD when decoded). text_lines[].canonical: the line is exactly what "
    "format_sample writes for its fields. seq_gaps: how the host counts lost packets from "
    "consecutive firmware sequence numbers."
)

# Published COBS examples (Cheshire & Baker's scheme; the usual table of examples), hex.
_COBS_CLASSIC: list[tuple[str, str]] = [
    ("", "01"),
    ("00", "0101"),
    ("0000", "010101"),
    ("001100", "01021101"),
    ("11220033", "0311220233"),
    ("11223344", "0511223344"),
    ("11000000", "0211010101"),
]


def _cobs_long_cases() -> list[tuple[bytes, bytes]]:
    """The published 254/255-byte examples around the 0xFF block boundary."""
    r1_fe = bytes(range(0x01, 0xFF))  # 01..FE, 254 bytes
    return [
        (r1_fe, b"\xff" + r1_fe),
        (b"\x00" + r1_fe, b"\x01\xff" + r1_fe),
        (bytes(range(0x01, 0x100)), b"\xff" + r1_fe + b"\x02\xff"),
        (bytes(range(0x02, 0x100)) + b"\x00", b"\xff" + bytes(range(0x02, 0x100)) + b"\x01\x01"),
        (
            bytes(range(0x03, 0x100)) + b"\x00\x01",
            b"\xfe" + bytes(range(0x03, 0x100)) + b"\x02\x01",
        ),
    ]


def _crc_cases() -> list[dict[str, Any]]:
    inputs = [
        b"123456789",  # the check value, 0x29B1
        b"",
        b"\x00",
        b"\xff",
        b"\x00\x00",
        bytes(range(256)),
        b"\x01\x2a\x00",  # a packet header: type SAMPLE, seq 42
    ]
    cases = [{"hex": data.hex(), "crc": crc16_ccitt_false(data)} for data in inputs]
    if cases[0]["crc"] != 0x29B1:
        raise AssertionError("CRC-16/CCITT-FALSE check value of 123456789 must be 0x29B1")
    return cases


def _sample_fields(s: RawSample) -> dict[str, Any]:
    return {
        "seq": s.seq,
        "time_us": s.time_us,
        "accel": list(s.accel),
        "temperature": s.temperature,
        "gyro": list(s.gyro),
        "mag_status": s.mag_status,
        "mag": list(s.mag),
    }


def _info_fields(i: DeviceInfo, seq: int) -> dict[str, Any]:
    return {
        "seq": seq,
        "protocol_version": i.protocol_version,
        "firmware_version": list(i.firmware_version),
        "who_am_i": i.who_am_i,
        "ak8963_wia": i.ak8963_wia,
        "asa": list(i.asa),
        "gyro_fs_code": i.gyro_fs_code,
        "accel_fs_code": i.accel_fs_code,
        "dlpf_cfg": i.dlpf_cfg,
        "rate_hz": i.rate_hz,
        "mag_mode": i.mag_mode,
        "flags": i.flags,
    }


def _command_fields(c: HostCommand) -> dict[str, Any]:
    fields: dict[str, Any] = {"seq": c.seq, "command": HostCommandType(c.type).name}
    if c.type == HostCommandType.SET_RATE:
        fields["rate_hz"] = c.rate_hz
    elif c.type == HostCommandType.SET_RANGES:
        fields.update(
            gyro_fs_code=c.gyro_fs_code, accel_fs_code=c.accel_fs_code, dlpf_cfg=c.dlpf_cfg
        )
    elif c.type == HostCommandType.SET_FORMAT:
        fields["text_format"] = c.text_format
    return fields


def _packet_vector(name: str, kind: str, wire: bytes, fields: dict[str, Any]) -> dict[str, Any]:
    return {
        "name": name,
        "type": kind,
        "wire": wire.hex(),
        "packet": cobs_decode(wire[:-1]).hex(),
        "fields": fields,
    }


def _with_crc(body: bytes) -> bytes:
    return body + struct.pack("<H", crc16_ccitt_false(body))


def _frame(packet: bytes) -> bytes:
    return cobs_encode(packet) + b"\x00"


def _no_zero_sample() -> RawSample:
    """A SAMPLE whose packet has no 0x00 at all (COBS: a single 31-byte block)."""
    for seq in range(0x0101, 0x0200):
        s = RawSample(
            (0x0101, 0x0202, 0x0303),
            (0x0404, 0x0505, 0x0606),
            (0x0707, 0x0808, 0x0909),
            0x0A0A,
            int(MagStatus.NEW),
            0x01020304,
            seq,
        )
        if b"\x00" not in cobs_decode(encode_sample(s, seq)[:-1]):
            return s
    raise AssertionError("no zero-free sample found")


def _samples() -> list[tuple[str, RawSample]]:
    new = int(MagStatus.NEW)
    return [
        ("sample_zero", RawSample((0, 0, 0), (0, 0, 0), (0, 0, 0), 0, 0, 0, 0)),
        (
            "sample_level_typical",
            RawSample((-120, 85, 16390), (12, -7, 3), (150, -35, -420), 1234, new, 1234567, 42),
        ),
        (
            "sample_max",
            RawSample(
                (32767, 32767, 32767),
                (32767, 32767, 32767),
                (32767, 32767, 32767),
                32767,
                new,
                0xFFFFFFFF,
                65535,
            ),
        ),
        (
            "sample_min",
            RawSample(
                (-32768, -32768, -32768),
                (-32768, -32768, -32768),
                (-32768, -32768, -32768),
                -32768,
                new | int(MagStatus.OVERRUN),
                0x80000000,
                32768,
            ),
        ),
        (
            "sample_mag_not_new",
            RawSample((1, -1, 2), (-3, 4, -5), (150, -35, -420), -400, 0, 1239567, 43),
        ),
        (
            "sample_mag_overflow",
            RawSample(
                (0, 0, 16384),
                (0, 0, 0),
                (32760, -32760, 4912),
                0,
                new | int(MagStatus.OVERFLOW),
                5000,
                7,
            ),
        ),
        (
            "sample_mag_error",
            RawSample((0, 0, -16384), (1, 2, 3), (0, 0, 0), 100, int(MagStatus.ERROR), 10000, 8),
        ),
        (
            "sample_mag_all_bits",
            RawSample((256, -256, 255), (-255, 1, -1), (10, 20, 30), 333, 0x0F, 0x00FF00FF, 0x00FF),
        ),
        ("sample_no_zero_bytes", _no_zero_sample()),
    ]


def _infos() -> list[tuple[str, DeviceInfo, int]]:
    return [
        (
            "info_mpu9250_boot",
            DeviceInfo(
                protocol_version=1,
                firmware_version=(1, 0, 0),
                who_am_i=0x71,
                ak8963_wia=0x48,
                asa=(176, 177, 165),
                gyro_fs_code=0,
                accel_fs_code=0,
                dlpf_cfg=3,
                rate_hz=200,
                mag_mode=0x16,
                flags=0x01,
            ),
            0,
        ),
        (
            "info_mpu9255_fast",
            DeviceInfo(
                protocol_version=1,
                firmware_version=(2, 5, 17),
                who_am_i=0x73,
                ak8963_wia=0x48,
                asa=(128, 127, 255),
                gyro_fs_code=3,
                accel_fs_code=3,
                dlpf_cfg=1,
                rate_hz=1000,
                mag_mode=0x16,
                flags=0x01,
            ),
            1234,
        ),
        (
            "info_no_magnetometer",
            DeviceInfo(
                protocol_version=1,
                firmware_version=(1, 2, 3),
                who_am_i=0x71,
                ak8963_wia=0x00,
                asa=(128, 128, 128),
                gyro_fs_code=1,
                accel_fs_code=2,
                dlpf_cfg=2,
                rate_hz=500,
                mag_mode=0x00,
                flags=0x00,
            ),
            65535,
        ),
    ]


def _texts() -> list[tuple[str, DeviceText, int]]:
    return [
        ("text_empty", DeviceText(6, ""), 5),
        ("text_ascii_warning", DeviceText(4, "AK8963 not answering"), 300),
        ("text_utf8", DeviceText(3, "Température ±2 °C — 温度"), 301),
        ("text_max_length", DeviceText(7, "x" * 200), 302),
        ("text_emergency", DeviceText(0, "I2C bus stuck"), 0),
    ]


def _commands() -> list[tuple[str, HostCommand]]:
    t = HostCommandType
    return [
        ("command_request_info", HostCommand(t.REQUEST_INFO, seq=0)),
        ("command_set_rate_200", HostCommand(t.SET_RATE, rate_hz=200, seq=1)),
        ("command_set_rate_1000", HostCommand(t.SET_RATE, rate_hz=1000, seq=2)),
        (
            "command_set_ranges",
            HostCommand(t.SET_RANGES, gyro_fs_code=3, accel_fs_code=2, dlpf_cfg=1, seq=3),
        ),
        ("command_set_format_text", HostCommand(t.SET_FORMAT, text_format=True, seq=4)),
        ("command_set_format_binary", HostCommand(t.SET_FORMAT, text_format=False, seq=65535)),
    ]


def _corrupt(valid_sample_wire: bytes) -> list[tuple[str, bytes]]:
    """(name, wire) pairs of frames the host must reject; the error kind is derived below."""
    packet = cobs_decode(valid_sample_wire[:-1])
    flipped_payload = bytearray(packet)
    flipped_payload[10] ^= 0x01
    flipped_crc = bytearray(packet)
    flipped_crc[-1] ^= 0x80
    flipped_type = bytearray(packet)
    flipped_type[0] ^= 0x02
    sample_header = packet[:3]
    info_body = cobs_decode(encode_info(_infos()[0][1], 9)[:-1])[:-2]
    return [
        ("corrupt_flipped_payload_bit", _frame(bytes(flipped_payload))),
        ("corrupt_flipped_crc_bit", _frame(bytes(flipped_crc))),
        ("corrupt_flipped_type_bit", _frame(bytes(flipped_type))),
        ("corrupt_truncated_wire", valid_sample_wire[:-6] + b"\x00"),
        ("corrupt_cobs_code_past_end", bytes.fromhex("0511223300")),
        ("corrupt_empty_packet", bytes.fromhex("0100")),
        ("corrupt_header_only", _frame(sample_header)),
        ("corrupt_header_and_crc_only", _frame(_with_crc(sample_header))),
        ("corrupt_sample_payload_short", _frame(_with_crc(packet[:-3]))),
        ("corrupt_sample_payload_long", _frame(_with_crc(packet[:-2] + b"\x00"))),
        ("corrupt_info_payload_long", _frame(_with_crc(info_body + b"\x01"))),
        ("corrupt_request_info_with_payload", _frame(_with_crc(b"\x83\x05\x00\x00"))),
        ("corrupt_set_rate_payload_short", _frame(_with_crc(b"\x81\x06\x00\xc8"))),
        ("corrupt_text_without_severity", _frame(_with_crc(b"\x03\x07\x00"))),
        ("corrupt_text_too_long", _frame(_with_crc(b"\x03\x08\x00\x06" + b"y" * 201))),
        ("corrupt_packet_too_long", _frame(_with_crc(b"\x03\x09\x00\x06" + b"y" * 250))),
        ("corrupt_unknown_type_0x00", _frame(_with_crc(b"\x00\x0a\x00"))),
        ("corrupt_unknown_type_0x04", _frame(_with_crc(b"\x04\x0b\x00"))),
        ("corrupt_unknown_type_0x80", _frame(_with_crc(b"\x80\x0c\x00\x01"))),
        ("corrupt_text_severity_8", _frame(_with_crc(b"\x03\x0d\x00\x08hi"))),
        ("corrupt_set_format_value_2", _frame(_with_crc(b"\x84\x0e\x00\x02"))),
    ]


def _error_kind(wire: bytes) -> str:
    try:
        packet = cobs_decode(wire[:-1])
    except CobsError:
        return "cobs"
    try:
        decode_packet(packet)
    except PacketError as exc:
        return exc.kind
    raise AssertionError(f"corrupt vector {wire.hex()} decodes without error")


_TEXT_OK: list[tuple[str, bool]] = [
    ("-120 85 16390;12 -7 3;150 -35 -420\n", True),
    ("0 0 0;0 0 0;0 0 0\n", True),
    ("32767 32767 32767;32767 32767 32767;32767 32767 32767\n", True),
    ("-32768 -32768 -32768;-32768 -32768 -32768;-32768 -32768 -32768\n", True),
    ("1 -2 3;-4 5 -6;7 -8 9\n", True),
    ("1 -2 3;-4 5 -6;7 -8 9\r\n", False),
    ("  1  -2   3 ; -4 5 -6 ;7 -8 9  \n", False),
    ("1\t-2\t3;-4\t5\t-6;7\t-8\t9\n", False),
    ("007 -0 00;0 0 0;0 0 0\n", False),
]

_TEXT_BAD: list[str] = [
    "1 2 3;4 5 6\n",
    "1 2 3;4 5;7 8 9\n",
    "1 2 3;4 5 6;7 8 9 10\n",
    "1 2 3;4 5 6;7 8 9;\n",
    "1 2 3,4 5 6,7 8 9\n",
    "123;456;789\n",
    "1 2 3;4 x 6;7 8 9\n",
    "1 2 3;4 5 6;7 8 1.5\n",
    "+1 2 3;4 5 6;7 8 9\n",
    "1 2 3;4 5 6;7 8 -\n",
    "1 2 3;4 5 6;7 8 9e2\n",
    "1 2 3;4 5 6;7 8 9\r\r\n",
    "32768 0 0;0 0 0;0 0 0\n",
    "0 0 0;-32769 0 0;0 0 0\n",
    "0 0 0;0 0 0;0 0 100000\n",
]


def _text_lines() -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    for line, canonical in _TEXT_OK:
        s = parse_line(line.encode("ascii"))
        out.append(
            {
                "line": line,
                "canonical": canonical,
                "fields": {"accel": list(s.accel), "gyro": list(s.gyro), "mag": list(s.mag)},
            }
        )
    for line in _TEXT_BAD:
        try:
            parse_line(line.encode("ascii"))
        except TextFrameError as exc:
            out.append({"line": line, "error": exc.kind})
        else:
            raise AssertionError(f"bad text line {line!r} parsed")
    return out


# (last seq, seq, packet type, lost, restart): the host's loss/restart rule (PROTOCOL.md).
_SEQ_GAPS: list[tuple[int, int, str, int, bool]] = [
    (10, 11, "sample", 0, False),
    (10, 12, "sample", 1, False),
    (10, 20, "text", 9, False),
    (65535, 0, "sample", 0, False),
    (65534, 1, "sample", 2, False),
    (65535, 0, "info", 0, False),
    (0, 32768, "sample", 32767, False),
    (0, 32769, "sample", 0, True),
    (100, 50, "sample", 0, True),
    (100, 100, "sample", 0, True),
    (40000, 0, "info", 0, True),
    (5, 0, "info", 0, True),
]


def build_vectors() -> dict[str, Any]:
    cobs_cases = [(bytes.fromhex(d), bytes.fromhex(e)) for d, e in _COBS_CLASSIC]
    cobs_cases += _cobs_long_cases()
    for decoded, encoded in cobs_cases:
        if cobs_encode(decoded) != encoded or cobs_decode(encoded) != decoded:
            raise AssertionError(f"COBS example {decoded.hex()} does not match")

    packets: list[dict[str, Any]] = []
    samples = _samples()
    for name, s in samples:
        packets.append(_packet_vector(name, "sample", encode_sample(s, s.seq), _sample_fields(s)))
    for name, info, seq in _infos():
        packets.append(
            _packet_vector(name, "info", encode_info(info, seq), _info_fields(info, seq))
        )
    for name, text, seq in _texts():
        fields = {"seq": seq, "severity": text.severity, "text": text.text}
        packets.append(_packet_vector(name, "text", encode_text(text, seq), fields))
    bad_utf8 = _frame(_with_crc(b"\x03\x10\x00\x04bad \xff\xfe end \xc3"))
    vector = _packet_vector(
        "text_invalid_utf8",
        "text",
        bad_utf8,
        {"seq": 16, "severity": 4, "text": "bad \ufffd\ufffd end \ufffd"},
    )
    vector["decode_only"] = True
    packets.append(vector)
    for name, command in _commands():
        packets.append(
            _packet_vector(name, "command", encode_command(command), _command_fields(command))
        )
    typical_wire = encode_sample(samples[1][1], samples[1][1].seq)
    for name, wire in _corrupt(typical_wire):
        entry: dict[str, Any] = {"name": name, "type": "corrupt", "wire": wire.hex()}
        with contextlib.suppress(CobsError):
            entry["packet"] = cobs_decode(wire[:-1]).hex()
        entry["error"] = _error_kind(wire)
        packets.append(entry)

    return {
        "description": DESCRIPTION,
        "protocol_version": 1,
        "crc16": _crc_cases(),
        "cobs": [{"decoded": d.hex(), "encoded": e.hex()} for d, e in cobs_cases],
        "packets": packets,
        "text_lines": _text_lines(),
        "seq_gaps": [
            {"last_seq": last, "seq": seq, "packet": kind, "lost": lost, "restart": restart}
            for last, seq, kind, lost, restart in _SEQ_GAPS
        ],
    }


def render(vectors: dict[str, Any]) -> str:
    """JSON with one vector per line, so that diffs of the file show which vectors changed."""
    lines = ["{"]
    keys = list(vectors)
    for index, key in enumerate(keys):
        comma = "," if index < len(keys) - 1 else ""
        value = vectors[key]
        if isinstance(value, list):
            lines.append(f"  {json.dumps(key)}: [")
            items = [json.dumps(item, ensure_ascii=False) for item in value]
            lines.extend(
                f"    {item}{',' if i < len(items) - 1 else ''}" for i, item in enumerate(items)
            )
            lines.append(f"  ]{comma}")
        else:
            lines.append(f"  {json.dumps(key)}: {json.dumps(value, ensure_ascii=False)}{comma}")
    lines.append("}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check the file is current")
    args = parser.parse_args(argv)
    text = render(build_vectors())
    if args.check:
        current = VECTORS_PATH.read_text(encoding="utf-8") if VECTORS_PATH.exists() else ""
        if current != text:
            print(f"{VECTORS_PATH} is out of date: run {Path(__file__).name}", file=sys.stderr)
            return 1
        return 0
    VECTORS_PATH.write_text(text, encoding="utf-8")
    print(f"wrote {VECTORS_PATH}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
