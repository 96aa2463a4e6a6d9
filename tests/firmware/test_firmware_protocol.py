"""The firmware's own protocol code (firmware/imu_bridge/protocol.c) against the shared vectors.

protocol.c is compiled for the host together with firmware/tests/protocol_host_test.c, a small
runner that answers one request per stdin line (see its header). Every test sends its requests
in one run and compares the answers with firmware/protocol-vectors.json, and with the bridge's
independent Python implementation on seeded random inputs.
"""

from __future__ import annotations

import json
import random
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from firmware_toolchain import FIRMWARE_DIR, SKETCH_DIR, VECTORS_PATH, require_tool

from bridge.protocol import binary as wire
from bridge.protocol import text as text_wire
from bridge.records import DeviceInfo, DeviceText, HostCommand, HostCommandType, RawSample

VECTORS: dict[str, Any] = json.loads(VECTORS_PATH.read_text())
RUNNER_SOURCE = FIRMWARE_DIR / "tests" / "protocol_host_test.c"
PROTOCOL_SOURCE = SKETCH_DIR / "protocol.c"
HOST_CC_HINT = "apt-get install gcc"
FIRMWARE_TO_HOST_TYPES = (0x01, 0x02, 0x03)
COMMAND_CODES = {t.name: int(t) for t in HostCommandType}


@pytest.fixture(scope="module")
def runner(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    cc = require_tool("cc", HOST_CC_HINT)
    exe = tmp_path_factory.mktemp("protocol_host") / "protocol_host_test"
    flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", f"-I{SKETCH_DIR}"]
    build = subprocess.run(
        [cc, *flags, str(RUNNER_SOURCE), str(PROTOCOL_SOURCE), "-o", str(exe)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert build.returncode == 0, f"host build of protocol.c failed:\n{build.stderr}"
    yield exe


def ask(runner: Path, requests: list[str]) -> list[str]:
    """One answer line per request line."""
    done = subprocess.run(
        [str(runner)],
        input="\n".join(requests) + "\n",
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert done.returncode == 0, f"runner failed: {done.stderr}"
    answers = done.stdout.splitlines()
    assert len(answers) == len(requests)
    return answers


def packets(kind: str) -> list[dict[str, Any]]:
    return [p for p in VECTORS["packets"] if p["type"] == kind]


def sample_request(seq: int, f: dict[str, Any]) -> str:
    values = [seq, f["time_us"], *f["accel"], f["temperature"], *f["gyro"], f["mag_status"]]
    return "sample " + " ".join(map(str, [*values, *f["mag"]]))


def info_request(f: dict[str, Any]) -> str:
    values = [f["seq"], *f["firmware_version"], f["who_am_i"], f["ak8963_wia"], *f["asa"]]
    values += [f["gyro_fs_code"], f["accel_fs_code"], f["dlpf_cfg"], f["rate_hz"]]
    return "info " + " ".join(map(str, [*values, f["mag_mode"], f["flags"]]))


def text_request(seq: int, severity: int, text: bytes, max_chars: int = 200) -> str:
    return f"text {seq} {severity} {max_chars} {text.hex() or '-'}"


def command_answer(f: dict[str, Any]) -> str:
    """The runner's rendering of a command vector's fields."""
    code = COMMAND_CODES[f["command"]]
    rate = f.get("rate_hz", 0)
    codes = [f.get("gyro_fs_code", 0), f.get("accel_fs_code", 0), f.get("dlpf_cfg", 0)]
    text_format = int(f.get("text_format", False))
    return f"command {code:02x} {f['seq']} {rate} {codes[0]} {codes[1]} {codes[2]} {text_format}"


# -- CRC and COBS --------------------------------------------------------------------------


def test_crc16_matches_vectors(runner: Path) -> None:
    cases = VECTORS["crc16"]
    answers = ask(runner, [f"crc {c['hex'] or '-'}" for c in cases])
    assert [int(a) for a in answers] == [c["crc"] for c in cases]
    assert 0x29B1 in [int(a) for a in answers]  # the CRC-16/CCITT-FALSE check value


def test_cobs_in_place_encoder_matches_vectors(runner: Path) -> None:
    # The firmware encodes its own packets, which are at most 254 bytes (PROTOCOL.md 1.1).
    cases = [c for c in VECTORS["cobs"] if len(c["decoded"]) // 2 <= 254]
    assert len(cases) >= 8
    answers = ask(runner, [f"cobs_encode {c['decoded'] or '-'}" for c in cases])
    assert answers == [c["encoded"] + "00" for c in cases]


def test_cobs_decoder_matches_vectors(runner: Path) -> None:
    cases = VECTORS["cobs"]
    answers = ask(runner, [f"cobs_decode {c['encoded']}" for c in cases])
    assert answers == [c["decoded"] for c in cases]


def test_cobs_decoder_rejects_malformed_frames(runner: Path) -> None:
    frames = [p["wire"][:-2] for p in packets("corrupt") if p["error"] == "cobs"]
    frames += ["", "00", "0500", "03112233"]  # empty, 0x00 inside, code past the end
    assert ask(runner, [f"cobs_decode {f or '-'}" for f in frames]) == ["error"] * len(frames)


# -- firmware -> host packets ----------------------------------------------------------------


def test_sample_packets_match_vectors(runner: Path) -> None:
    cases = packets("sample")
    answers = ask(runner, [sample_request(c["fields"]["seq"], c["fields"]) for c in cases])
    assert answers == [c["wire"] for c in cases]
    assert all(len(a) // 2 == 32 for a in answers)  # 32 wire bytes per SAMPLE


def test_info_packets_match_vectors(runner: Path) -> None:
    cases = packets("info")
    assert all(c["fields"]["protocol_version"] == 1 for c in cases)  # protocol.c sends 1
    answers = ask(runner, [info_request(c["fields"]) for c in cases])
    assert answers == [c["wire"] for c in cases]


def test_text_packets_match_vectors(runner: Path) -> None:
    cases = [c for c in packets("text") if not c.get("decode_only")]
    requests = [
        text_request(c["fields"]["seq"], c["fields"]["severity"], c["fields"]["text"].encode())
        for c in cases
    ]
    assert ask(runner, requests) == [c["wire"] for c in cases]


@pytest.mark.parametrize(
    ("text", "max_chars"),
    [
        ("y" * 250, 200),
        ("x" * 199 + "é", 200),  # a 2-byte character across the 200-byte limit
        ("x" * 198 + "€", 200),  # a 3-byte one
        ("€" * 67, 200),
        ("a" * 196 + "😀", 200),  # a 4-byte character that ends exactly at the limit
        ("a" * 79 + "😀", 80),  # the firmware's own 80-character buffer
        ("b" * 80, 80),
    ],
    ids=["ascii", "2-byte", "3-byte", "all-3-byte", "4-byte-fits", "4-byte-80", "ascii-80"],
)
def test_long_text_is_cut_at_a_character_boundary(runner: Path, text: str, max_chars: int) -> None:
    kept = text.encode()[:max_chars].decode("utf-8", "ignore")  # whole characters only
    expected = wire.encode_text(DeviceText(severity=4, text=kept), 77).hex()
    assert ask(runner, [text_request(77, 4, text.encode(), max_chars)]) == [expected]


def test_random_packets_match_the_bridge_encoder(runner: Path) -> None:
    rng = random.Random(20240601)
    samples, infos = [], []
    for _ in range(200):
        samples.append(
            RawSample(
                accel=tuple(rng.randint(-32768, 32767) for _ in range(3)),  # type: ignore[arg-type]
                gyro=tuple(rng.randint(-32768, 32767) for _ in range(3)),  # type: ignore[arg-type]
                mag=tuple(rng.randint(-32768, 32767) for _ in range(3)),  # type: ignore[arg-type]
                temperature=rng.randint(-32768, 32767),
                mag_status=rng.randint(0, 15),
                time_us=rng.randint(0, 2**32 - 1),
                seq=rng.randint(0, 65535),
            )
        )
        infos.append(
            DeviceInfo(
                firmware_version=(rng.randint(0, 255), rng.randint(0, 255), rng.randint(0, 255)),
                who_am_i=rng.randint(0, 255),
                ak8963_wia=rng.randint(0, 255),
                asa=(rng.randint(0, 255), rng.randint(0, 255), rng.randint(0, 255)),
                gyro_fs_code=rng.randint(0, 3),
                accel_fs_code=rng.randint(0, 3),
                dlpf_cfg=rng.randint(0, 7),
                rate_hz=rng.randint(0, 65535),
                mag_mode=rng.randint(0, 255),
                flags=rng.randint(0, 1),
            )
        )
    requests = [sample_request(s.seq or 0, sample_fields(s)) for s in samples]
    info_seqs = [rng.randint(0, 65535) for _ in infos]
    requests += [info_request(info_fields(i, seq)) for i, seq in zip(infos, info_seqs, strict=True)]
    expected = [wire.encode_sample(s, s.seq or 0).hex() for s in samples]
    expected += [wire.encode_info(i, seq).hex() for i, seq in zip(infos, info_seqs, strict=True)]
    assert ask(runner, requests) == expected


def sample_fields(s: RawSample) -> dict[str, Any]:
    return {
        "time_us": s.time_us,
        "accel": s.accel,
        "temperature": s.temperature,
        "gyro": s.gyro,
        "mag_status": s.mag_status,
        "mag": s.mag,
    }


def info_fields(i: DeviceInfo, seq: int) -> dict[str, Any]:
    fields: dict[str, Any] = {name: getattr(i, name) for name in DeviceInfo.__slots__}
    fields["seq"] = seq
    return fields


# -- host -> firmware commands -------------------------------------------------------------


def test_command_vectors_decode_through_the_receiver(runner: Path) -> None:
    cases = packets("command")
    answers = ask(runner, [f"rx {c['wire']}" for c in cases])
    assert answers == [command_answer(c["fields"]) for c in cases]


def firmware_error(vector: dict[str, Any]) -> str:
    """The error the firmware reports for a corrupt vector.

    The firmware receives host commands only, so a well-framed packet of a firmware-to-host type
    (SAMPLE, INFO, TEXT) with a bad payload is, for it, first of all not a command: "type".
    Framing, overall length and CRC errors come first and are the vector's own.
    """
    packet = bytes.fromhex(vector.get("packet", ""))
    well_framed = vector["error"] in ("length", "value") and 5 <= len(packet) <= 254
    if well_framed and packet[0] in FIRMWARE_TO_HOST_TYPES:
        return "type"
    return vector["error"]


def test_corrupt_vectors_are_rejected_with_their_error(runner: Path) -> None:
    cases = packets("corrupt")
    answers = ask(runner, [f"parse {c['wire'][:-2] or '-'}" for c in cases])
    for case, answer in zip(cases, answers, strict=True):
        kind, error, packet_type = answer.split()
        assert kind == "invalid", case["name"]
        assert error == firmware_error(case), case["name"]
        if error == "type":
            assert int(packet_type, 16) == bytes.fromhex(case["packet"])[0], case["name"]
    # The vectors exercise every check the firmware makes.
    assert {a.split()[1] for a in answers} == {"cobs", "length", "crc", "type", "value"}


def test_receiver_resynchronises_after_bad_and_overlong_frames(runner: Path) -> None:
    by_name = {p["name"]: p["wire"] for p in VECTORS["packets"]}
    stream = (
        "00"  # the host's leading delimiter: an empty frame, ignored
        + by_name["command_request_info"]
        + "00"  # another empty frame
        + by_name["corrupt_flipped_payload_bit"]  # 32 bytes: longer than the 16-byte buffer
        + by_name["command_set_rate_200"]
        + by_name["corrupt_set_format_value_2"]
        + by_name["corrupt_request_info_with_payload"]
        + "0511223300"  # COBS code past the end
        + by_name["corrupt_unknown_type_0x04"]
        + by_name["command_set_ranges"]
        + "01" * 16  # exactly fills the buffer: still parsed (15 zeros, a bad CRC), not overlong
        + "00"
        + "02" * 17  # one byte too many
        + "00"
        + by_name["command_set_format_binary"]
    )
    events = ask(runner, [f"rx {stream}"])[0].split(" | ")
    commands = {c["name"]: command_answer(c["fields"]) for c in packets("command")}
    assert events == [
        commands["command_request_info"],
        "too_long",
        commands["command_set_rate_200"],
        "invalid value 00",
        "invalid length 00",
        "invalid cobs 00",
        "invalid type 04",
        commands["command_set_ranges"],
        "invalid crc 00",
        "too_long",
        commands["command_set_format_binary"],
    ]


def test_random_commands_from_the_bridge_encoder(runner: Path) -> None:
    rng = random.Random(7)
    commands = []
    for seq in rng.sample(range(65536), 100):
        kind = rng.choice(list(HostCommandType))
        commands.append(
            HostCommand(
                type=kind,
                seq=seq,
                rate_hz=rng.randint(0, 65535) if kind == HostCommandType.SET_RATE else 0,
                gyro_fs_code=rng.randint(0, 255) if kind == HostCommandType.SET_RANGES else 0,
                accel_fs_code=rng.randint(0, 255) if kind == HostCommandType.SET_RANGES else 0,
                dlpf_cfg=rng.randint(0, 255) if kind == HostCommandType.SET_RANGES else 0,
                text_format=rng.random() < 0.5 if kind == HostCommandType.SET_FORMAT else False,
            )
        )
    stream = b"\x00" + b"".join(wire.encode_command(c) for c in commands)
    events = ask(runner, [f"rx {stream.hex()}"])[0].split(" | ")
    expected = [
        f"command {int(c.type):02x} {c.seq} {c.rate_hz} {c.gyro_fs_code} {c.accel_fs_code} "
        f"{c.dlpf_cfg} {int(c.text_format)}"
        for c in commands
    ]
    assert events == expected


# -- command value limits ----------------------------------------------------------------------


def test_set_rate_limits_and_divider_match_the_reference(runner: Path) -> None:
    rates = [*range(0, 1101), 65535]
    answers = ask(runner, [f"rate {r}" for r in rates])
    for rate, answer in zip(rates, answers, strict=True):
        valid, divider, produced = map(int, answer.split())
        assert valid == (10 <= rate <= 1000), rate
        if not valid:
            assert divider == 255
            continue
        # round(1000 / rate) - 1 with halves rounded up, then 1 kHz / (1 + div) rounded down.
        expected_div = int(1000 / rate + 0.5) - 1
        assert (divider, produced) == (expected_div, 1000 // (1 + expected_div)), rate
    answer_for = dict(zip(rates, answers, strict=True))
    assert answer_for[200] == "1 4 200"  # the default: SMPLRT_DIV 4
    assert answer_for[1000] == "1 0 1000"
    assert answer_for[10] == "1 99 10"
    assert answer_for[400] == "1 2 333"  # 2.5 rounds up


def test_set_ranges_limits(runner: Path) -> None:
    triples = [(g, a, d) for g in range(6) for a in range(6) for d in range(9)] + [(255, 0, 3)]
    answers = ask(runner, [f"ranges {g} {a} {d}" for g, a, d in triples])
    for (g, a, d), answer in zip(triples, answers, strict=True):
        assert answer == str(int(g <= 3 and a <= 3 and 1 <= d <= 6)), (g, a, d)


# -- text format ---------------------------------------------------------------------------------


def test_text_lines_match_the_canonical_vectors(runner: Path) -> None:
    cases = [c for c in VECTORS["text_lines"] if c.get("canonical")]
    assert len(cases) >= 4
    fields = [c["fields"] for c in cases]
    requests = ["line " + " ".join(map(str, [*f["accel"], *f["gyro"], *f["mag"]])) for f in fields]
    answers = ask(runner, requests)
    assert answers == [c["line"].replace("\n", "\\n") for c in cases]


def test_random_text_lines_match_the_bridge_formatter(runner: Path) -> None:
    rng = random.Random(3)
    samples = [
        RawSample(
            accel=tuple(rng.randint(-32768, 32767) for _ in range(3)),  # type: ignore[arg-type]
            gyro=tuple(rng.randint(-32768, 32767) for _ in range(3)),  # type: ignore[arg-type]
            mag=tuple(rng.choice([0, -1, 1, rng.randint(-32768, 32767)]) for _ in range(3)),  # type: ignore[arg-type]
        )
        for _ in range(300)
    ]
    requests = ["line " + " ".join(map(str, [*s.accel, *s.gyro, *s.mag])) for s in samples]
    expected = [text_wire.format_sample(s).decode().replace("\n", "\\n") for s in samples]
    assert ask(runner, requests) == expected
