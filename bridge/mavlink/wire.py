"""MAVLink 2 packets framed straight from a message's field values, for the streams sent with
every sample.

pymavlink builds a message object, then packs it (``MAVLink.send``): on a small or virtual
machine, where the code that runs after a wake-up runs several times slower than in a busy loop,
the objects, their packing and the per-message bookkeeping were most of what a round of the
default streams cost. Here a builder gives the field values; ``payload`` packs them with the
message class's own ``struct`` (pymavlink's ``unpacker``, so field order and types are
pymavlink's) and ``frame`` adds the header and CRC as ``MAVLink_message._pack`` does for an
unsigned MAVLink 2 packet: trailing zero bytes of the payload dropped (at least one kept),
sequence, system and component from the connection's ``MAVLink`` object, CRC-16/MCRF4XX over
header and payload and the message's CRC extra. A signed connection keeps pymavlink's path,
which signs. ``tests/mavlink/test_wire.py`` checks the packets byte for byte against pymavlink's.
"""

from __future__ import annotations

import struct
from typing import Any

from pymavlink.generator import mavcrc

MAGIC_V2 = 0xFD
_HEADER = struct.Struct("<BBBBBBBHB")
"""magic, payload length, incompat flags, compat flags, seq, system, component, message id
(24 bits: low 16, high 8)."""
_CRC = struct.Struct("<B")
"""The CRC extra byte."""
_CRC16 = struct.Struct("<H")


def payload(cls: Any, fields: tuple[Any, ...]) -> bytes:
    """The payload of a message of pymavlink class ``cls`` with ``fields`` in its wire order
    (``cls.ordered_fieldnames``, arrays flattened), as pymavlink packs it."""
    packed: bytes = cls.unpacker.pack(*fields)
    return packed


def message(cls: Any, fields: tuple[Any, ...]) -> Any:
    """The pymavlink message of ``fields`` (as ``payload`` takes them), for what needs the
    object: a signing connection, a REQUEST_MESSAGE answer. Arrays are regrouped by
    ``cls.array_lengths``; a char array is one value already."""
    layout = [
        (name, 0 if cls.fieldtypes[cls.fieldnames.index(name)] == "char" else length)
        for name, length in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True)
    ]
    count = sum(length or 1 for _, length in layout)
    if count != len(fields):
        raise ValueError(f"{cls.msgname} takes {count} values in wire order, got {len(fields)}")
    values: dict[str, Any] = {}
    i = 0
    for name, length in layout:
        if length:
            values[name] = list(fields[i : i + length])
            i += length
        else:
            values[name] = fields[i]
            i += 1
    return cls(**values)


def frame(mav: Any, cls: Any, packed: bytes) -> bytes:
    """The unsigned MAVLink 2 packet of ``packed`` (``payload``'s bytes) for connection ``mav``,
    with its current sequence number (the caller advances it once the packet is written)."""
    body = packed.rstrip(b"\x00") or packed[:1]
    msg_id = cls.id
    header = _HEADER.pack(
        MAGIC_V2,
        len(body),
        0,
        0,
        mav.seq,
        mav.srcSystem,
        mav.srcComponent,
        msg_id & 0xFFFF,
        msg_id >> 16,
    )
    return header + body + _CRC16.pack(_crc(header[1:] + body + _CRC.pack(cls.crc_extra)))


def _crc(data: bytes) -> int:
    """CRC-16/MCRF4XX of ``data`` as pymavlink computes it: with the ``fastcrc`` function its
    ``x25crc`` uses when that is installed (pymavlink requires it), else with ``x25crc``."""
    fast = mavcrc.mcrf4xx
    if fast is not None:
        return int(fast(data, 0xFFFF))
    return int(mavcrc.x25crc(data).crc)


def signs(mav: Any) -> bool:
    """True when connection ``mav`` signs what it sends (then only pymavlink frames it)."""
    return bool(mav.signing.sign_outgoing)
