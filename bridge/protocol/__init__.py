"""Wire formats between the firmware and the bridge: text lines and COBS/CRC binary packets.

The byte layout is specified in firmware/PROTOCOL.md; firmware/protocol-vectors.json holds the
test vectors that both these tests and the firmware's tests check.
"""

from bridge.protocol.binary import (
    DEFAULT_BAUD_BINARY,
    MAX_PACKET_LEN,
    PROTOCOL_VERSION,
    SAMPLE_WIRE_LEN,
    TYPE_INFO,
    TYPE_SAMPLE,
    TYPE_TEXT,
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
from bridge.protocol.crc import crc16_ccitt_false
from bridge.protocol.decoder import FORMATS, DecoderStats, FrameDecoder
from bridge.protocol.text import DEFAULT_BAUD_TEXT, TextFrameError, format_sample, parse_line

__all__ = [
    "DEFAULT_BAUD_BINARY",
    "DEFAULT_BAUD_TEXT",
    "FORMATS",
    "MAX_PACKET_LEN",
    "PROTOCOL_VERSION",
    "SAMPLE_WIRE_LEN",
    "TYPE_INFO",
    "TYPE_SAMPLE",
    "TYPE_TEXT",
    "CobsError",
    "DecoderStats",
    "FrameDecoder",
    "PacketError",
    "TextFrameError",
    "cobs_decode",
    "cobs_encode",
    "crc16_ccitt_false",
    "decode_packet",
    "decode_packet_with_seq",
    "encode_command",
    "encode_info",
    "encode_sample",
    "encode_text",
    "format_sample",
    "packet_seq",
    "parse_line",
]
