"""CRC-16/CCITT-FALSE against the check value, the vectors and a bit-by-bit reference."""

from __future__ import annotations

import random

from bridge.protocol.crc import (
    CRC16_TABLE,
    crc16_ccitt_false,
    crc16_ccitt_false_py,
)


def reference_crc(data: bytes) -> int:
    """Bit-by-bit, straight from the definition: MSB first, poly 0x1021, init 0xFFFF."""
    crc = 0xFFFF
    for byte in data:
        for bit in range(7, -1, -1):
            top = (crc >> 15) & 1
            crc = (crc << 1) & 0xFFFF
            if top ^ ((byte >> bit) & 1):
                crc ^= 0x1021
    return crc


def test_check_value() -> None:
    assert reference_crc(b"123456789") == 0x29B1
    assert crc16_ccitt_false(b"123456789") == 0x29B1
    assert crc16_ccitt_false_py(b"123456789") == 0x29B1


def test_vectors_match_implementation_and_reference(vectors: dict) -> None:
    assert {"hex": b"123456789".hex(), "crc": 0x29B1} in vectors["crc16"]
    for case in vectors["crc16"]:
        data = bytes.fromhex(case["hex"])
        assert reference_crc(data) == case["crc"], case["hex"]
        assert crc16_ccitt_false(data) == case["crc"], case["hex"]
        assert crc16_ccitt_false_py(data) == case["crc"], case["hex"]


def test_random_data_agrees_with_reference() -> None:
    rng = random.Random(1021)
    for _ in range(300):
        data = rng.randbytes(rng.randint(0, 300))
        expected = reference_crc(data)
        assert crc16_ccitt_false(data) == expected
        assert crc16_ccitt_false_py(data) == expected


def test_continuation_equals_one_pass() -> None:
    rng = random.Random(7)
    data = rng.randbytes(100)
    for split in (0, 1, 37, 99, 100):
        head = crc16_ccitt_false(data[:split])
        assert crc16_ccitt_false(data[split:], head) == crc16_ccitt_false(data)
        assert crc16_ccitt_false_py(data[split:], head) == crc16_ccitt_false(data)


def test_table_entries_are_crcs_of_single_bytes_from_zero() -> None:
    # Entry i is the CRC register after shifting byte i through a zero register.
    for i, entry in enumerate(CRC16_TABLE):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        assert entry == crc & 0xFFFF
    assert len(CRC16_TABLE) == 256
