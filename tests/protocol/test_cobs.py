"""COBS against the published examples, a plain reference implementation and malformed input."""

from __future__ import annotations

import random

import pytest

from bridge.protocol.cobs import CobsError, cobs_decode, cobs_encode


def reference_encode(data: bytes) -> bytes:
    """Byte at a time: close a block at each zero or when it holds 254 bytes; a block that
    was closed full at the very end of the data needs no empty block after it."""
    out = bytearray()
    block = bytearray()
    closed_full = False
    for byte in data:
        closed_full = False
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block = bytearray()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(0xFF)
                out += block
                block = bytearray()
                closed_full = True
    if not closed_full:
        out.append(len(block) + 1)
        out += block
    return bytes(out)


def reference_decode(encoded: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(encoded):
        code = encoded[i]
        assert code != 0
        block = encoded[i + 1 : i + code]
        assert len(block) == code - 1, "truncated"
        out += block
        i += code
        if code != 0xFF and i < len(encoded):
            out.append(0)
    return bytes(out)


def test_vectors(vectors: dict) -> None:
    cases = [(bytes.fromhex(c["decoded"]), bytes.fromhex(c["encoded"])) for c in vectors["cobs"]]
    published = {
        "": "01",
        "00": "0101",
        "0000": "010101",
        "11220033": "0311220233",
        "11223344": "0511223344",
    }
    as_hex = {d.hex(): e.hex() for d, e in cases}
    for decoded, encoded in published.items():
        assert as_hex[decoded] == encoded
    assert as_hex[bytes(range(1, 255)).hex()] == "ff" + bytes(range(1, 255)).hex()
    for decoded, encoded in cases:
        assert cobs_encode(decoded) == encoded
        assert reference_encode(decoded) == encoded
        assert cobs_decode(encoded) == decoded
        assert reference_decode(encoded) == decoded


@pytest.mark.parametrize("zero_share", [0.0, 0.02, 0.3, 1.0])
def test_random_round_trip_matches_reference(zero_share: float) -> None:
    rng = random.Random(int(zero_share * 100))
    for _ in range(300):
        n = rng.choice([0, 1, 2, 253, 254, 255, 508, 509, rng.randint(0, 800)])
        data = bytes(0 if rng.random() < zero_share else rng.randint(1, 255) for _ in range(n))
        encoded = cobs_encode(data)
        assert encoded == reference_encode(data)
        assert 0 not in encoded
        assert len(encoded) <= len(data) + 1 + len(data) // 254
        if len(data) <= 254:
            assert len(encoded) == len(data) + 1
        assert cobs_decode(encoded) == data


def test_decoder_accepts_empty_block_after_final_full_block() -> None:
    data = bytes(range(1, 255))
    assert cobs_decode(b"\xff" + data + b"\x01") == data


@pytest.mark.parametrize(
    ("encoded", "message"),
    [
        (b"", "empty COBS frame"),
        (b"\x02\x11\x00\x01", "0x00 at offset 2"),
        (b"\x05\x11\x22\x33", "code 5: expected at most 4"),
        (b"\x02\x11\x04\x22", "block at offset 2 has code 4: expected at most 2"),
        (b"\xff" + bytes(range(1, 100)), "truncated"),
    ],
)
def test_malformed_input_raises_specific_error(encoded: bytes, message: str) -> None:
    with pytest.raises(CobsError, match=message):
        cobs_decode(encoded)
    assert issubclass(CobsError, ValueError)


def test_every_truncation_of_a_block_is_detected() -> None:
    # Cutting a frame inside a block (not at a block boundary) must always be an error.
    data = bytes(range(1, 40)) + b"\x00" + bytes(range(40, 90))
    encoded = cobs_encode(data)
    boundaries = {0, 40, len(encoded)}  # block starts: 0 and 40 (block 1 = code + 39 bytes)
    for cut in range(1, len(encoded)):
        if cut in boundaries:
            continue
        with pytest.raises(CobsError):
            cobs_decode(encoded[:cut])
