"""Consistent Overhead Byte Stuffing: removes every 0x00 from a packet so that 0x00 can delimit
packets on the wire (see firmware/PROTOCOL.md).

The encoded form is a chain of blocks ``code, data[code - 1]``: each block stands for its
``code - 1`` data bytes followed by a 0x00, except that a block with code 0xFF (254 data bytes)
and the last block have no 0x00 after them. Encoding adds one byte per started 254 bytes; a
packet of up to 254 bytes grows by exactly one byte. The encoder emits the canonical form (no
empty block after a final full 0xFF block); the decoder also accepts that empty block.
"""

from __future__ import annotations

_MAX_BLOCK = 254


class CobsError(ValueError):
    """The bytes are not a valid COBS encoding (the message says where and why)."""


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data``; the result contains no 0x00 and no delimiter is appended."""
    out = bytearray()
    blocks = bytes(data).split(b"\x00")
    last = len(blocks) - 1
    for index, block in enumerate(blocks):
        start = 0
        while len(block) - start >= _MAX_BLOCK:
            out.append(0xFF)
            out += block[start : start + _MAX_BLOCK]
            start += _MAX_BLOCK
        if index == last and start and start == len(block):
            break  # a final full block needs no empty block after it
        out.append(len(block) - start + 1)
        out += block[start:]
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Decode one COBS frame (without its 0x00 delimiter).

    Raises ``CobsError`` for an empty frame, a 0x00 inside the frame, or a block code that points
    past the end of the frame (a truncated frame).
    """
    n = len(data)
    if n == 0:
        raise CobsError("empty COBS frame: expected at least 1 byte")
    zero = data.find(b"\x00")
    if zero >= 0:
        raise CobsError(f"0x00 at offset {zero} inside a COBS frame of {n} bytes")
    # Fast path: the code bytes sit exactly where the decoded 0x00 bytes go (shifted by the
    # leading code), so overwrite them in place. Only a 0xFF block, which is not followed by a
    # 0x00, needs the general loop below (packets of 254 bytes without a zero).
    out = bytearray(data)
    code = out[0]
    i = code
    while i < n and code != 0xFF:
        code = out[i]
        out[i] = 0
        i += code
    if i == n:
        del out[0]
        return bytes(out)
    return _decode_blocks(data)


def _decode_blocks(data: bytes) -> bytes:
    """Block-by-block COBS decoding with a precise error for a truncated frame."""
    n = len(data)
    out = bytearray()
    i = 0
    while i < n:
        code = data[i]
        end = i + code
        if end > n:
            raise CobsError(
                f"COBS block at offset {i} has code {code}: expected at most {n - i} "
                f"(frame is {n} bytes), the frame is truncated"
            )
        out += data[i + 1 : end]
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)
