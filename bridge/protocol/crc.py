"""CRC-16/CCITT-FALSE, the checksum of every binary packet (see firmware/PROTOCOL.md).

Parameters: width 16, polynomial 0x1021, initial value 0xFFFF, input and output not reflected,
final XOR 0x0000; check value (CRC of the ASCII bytes ``123456789``) 0x29B1. On the AVR this is
avr-libc's ``_crc_xmodem_update`` started from 0xFFFF (not ``_crc_ccitt_update``, which is the
reflected variant).
"""

from __future__ import annotations

import binascii

CRC16_INIT = 0xFFFF
CRC16_POLY = 0x1021
CRC16_CHECK = 0x29B1
"""CRC-16/CCITT-FALSE of b"123456789"."""


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ CRC16_POLY) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


CRC16_TABLE: tuple[int, ...] = _make_table()
"""Byte-at-a-time table: ``crc = ((crc << 8) & 0xFFFF) ^ CRC16_TABLE[(crc >> 8) ^ byte]``.
The same table, as C, is in firmware/PROTOCOL.md for firmware that does not use avr-libc."""


def crc16_ccitt_false(data: bytes, crc: int = CRC16_INIT) -> int:
    """CRC-16/CCITT-FALSE of ``data``, continuing from ``crc`` (pass a previous result to
    checksum a message in pieces).

    ``binascii.crc_hqx`` is exactly this algorithm (polynomial 0x1021, MSB first, caller's
    initial value, no final XOR), table-driven in C; it is more than ten times faster than the
    pure-Python loop of ``crc16_ccitt_false_py``, which matters at 1000 packets per second.
    """
    return binascii.crc_hqx(data, crc)


def crc16_ccitt_false_py(data: bytes, crc: int = CRC16_INIT) -> int:
    """The same CRC with ``CRC16_TABLE`` in Python: the byte loop a firmware implements."""
    table = CRC16_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ byte]
    return crc
