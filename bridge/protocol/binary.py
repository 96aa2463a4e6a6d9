"""The binary wire format: typed packets with a sequence number and a CRC, COBS-framed.

Packet (before COBS), all little-endian (byte layout in firmware/PROTOCOL.md):

    type u8 | seq u16 | payload | crc16 u16      crc16 = CRC-16/CCITT-FALSE(type..payload)

On the wire: ``cobs_encode(packet) + b"\\x00"``. Firmware to host: SAMPLE, INFO, TEXT; host to
firmware: SET_RATE, SET_RANGES, REQUEST_INFO, SET_FORMAT (``HostCommandType``).
"""

from __future__ import annotations

import struct

from bridge.protocol.cobs import cobs_encode
from bridge.protocol.crc import crc16_ccitt_false
from bridge.records import DeviceInfo, DeviceText, HostCommand, HostCommandType, RawSample

PROTOCOL_VERSION = 1
DEFAULT_BAUD_BINARY = 500_000
"""Exact on a 16 MHz AVR and on CH340/FT232 converters; 50 kB/s of payload at 8N1."""

TYPE_SAMPLE = 0x01
TYPE_INFO = 0x02
TYPE_TEXT = 0x03

HEADER_LEN = 3
"""type u8 + seq u16."""
CRC_LEN = 2
MIN_PACKET_LEN = HEADER_LEN + CRC_LEN
MAX_PACKET_LEN = 254
"""Largest packet before COBS; its encoding is at most 255 bytes plus the 0x00 delimiter."""
MAX_TEXT_LEN = 200
"""Most UTF-8 bytes in a TEXT packet's text."""

SAMPLE_PAYLOAD_LEN = 25
INFO_PAYLOAD_LEN = 16
SAMPLE_WIRE_LEN = 32
"""A SAMPLE on the wire: 30-byte packet + 1 COBS byte + 1 delimiter."""

MAV_SEVERITY_MAX = 7
FS_CODE_MAX = 3
"""GYRO_CONFIG FS_SEL and ACCEL_CONFIG AFS_SEL are 2-bit fields (0..3)."""
DLPF_CFG_MAX = 7
"""CONFIG DLPF_CFG is a 3-bit field (0..7)."""
INFO_RATE_MIN_HZ = 3
"""Slowest SAMPLE rate the divider gives: 1000 Hz / (1 + 255), rounded down."""
INFO_RATE_MAX_HZ = 1000
"""Fastest SAMPLE rate of the protocol (SMPLRT_DIV = 0 at the 1 kHz internal rate)."""

# type, seq, then the payload fields; the CRC is packed separately.
_SAMPLE = struct.Struct("<BHI3hh3hB3h")
_INFO = struct.Struct("<BH12BHBB")
_HEADER = struct.Struct("<BH")
_CRC = struct.Struct("<H")
_U8 = struct.Struct("<B")
_U16 = struct.Struct("<H")
_RANGES = struct.Struct("<3B")
assert _SAMPLE.size == HEADER_LEN + SAMPLE_PAYLOAD_LEN
assert _INFO.size == HEADER_LEN + INFO_PAYLOAD_LEN

_TYPE_NAMES = {
    TYPE_SAMPLE: "SAMPLE",
    TYPE_INFO: "INFO",
    TYPE_TEXT: "TEXT",
    **{int(t): t.name for t in HostCommandType},
}
_COMMAND_PAYLOAD_LEN = {
    HostCommandType.SET_RATE: 2,
    HostCommandType.SET_RANGES: 3,
    HostCommandType.REQUEST_INFO: 0,
    HostCommandType.SET_FORMAT: 1,
}
_FIXED_PAYLOAD_LEN = {
    TYPE_SAMPLE: SAMPLE_PAYLOAD_LEN,
    TYPE_INFO: INFO_PAYLOAD_LEN,
    **{int(t): n for t, n in _COMMAND_PAYLOAD_LEN.items()},
}


class PacketError(ValueError):
    """A COBS-decoded packet that is not a valid packet.

    ``kind`` is one of "length" (too short, too long, or wrong payload length for its type),
    "crc", "type" (unknown packet type) or "value" (a field outside its domain).
    """

    def __init__(self, kind: str, message: str, seq: int | None = None) -> None:
        super().__init__(message)
        self.kind = kind
        self.seq = seq
        """The packet's sequence number when its CRC was good (the error is in the content,
        the number is real: loss accounting must see it), else None."""


def type_name(packet_type: int) -> str:
    """``"SAMPLE (0x01)"`` style name for messages."""
    return f"{_TYPE_NAMES.get(packet_type, 'unknown')} (0x{packet_type:02X})"


def _frame(body: bytes) -> bytes:
    """type..payload -> wire bytes: append the CRC, COBS-encode, delimit."""
    return cobs_encode(body + _CRC.pack(crc16_ccitt_false(body))) + b"\x00"


def _pack(fmt: struct.Struct, what: str, *values: int) -> bytes:
    try:
        return fmt.pack(*values)
    except struct.error as exc:
        raise ValueError(f"cannot encode {what}: a field is out of range ({exc})") from exc


def encode_sample(s: RawSample, seq: int) -> bytes:
    """Wire bytes of a SAMPLE packet. ``s.time_us`` and ``s.temperature`` must be set (the
    binary format always carries them); counts must fit int16, ``time_us`` uint32."""
    if s.time_us is None or s.temperature is None:
        raise ValueError("cannot encode SAMPLE: time_us and temperature are required, got None")
    body = _pack(
        _SAMPLE,
        "SAMPLE",
        TYPE_SAMPLE,
        seq,
        s.time_us,
        *s.accel,
        s.temperature,
        *s.gyro,
        s.mag_status,
        *s.mag,
    )
    return _frame(body)


def encode_info(i: DeviceInfo, seq: int) -> bytes:
    """Wire bytes of an INFO packet."""
    body = _pack(
        _INFO,
        "INFO",
        TYPE_INFO,
        seq,
        i.protocol_version,
        *i.firmware_version,
        i.who_am_i,
        i.ak8963_wia,
        *i.asa,
        i.gyro_fs_code,
        i.accel_fs_code,
        i.dlpf_cfg,
        i.rate_hz,
        i.mag_mode,
        i.flags,
    )
    return _frame(body)


def encode_text(t: DeviceText, seq: int) -> bytes:
    """Wire bytes of a TEXT packet; the UTF-8 text must be at most 200 bytes (the firmware
    truncates at a character boundary; here an overlong text is an error)."""
    raw = t.text.encode("utf-8")
    if len(raw) > MAX_TEXT_LEN:
        raise ValueError(f"cannot encode TEXT: {len(raw)} UTF-8 bytes, at most {MAX_TEXT_LEN}")
    if not 0 <= t.severity <= MAV_SEVERITY_MAX:
        raise ValueError(f"cannot encode TEXT: severity {t.severity} outside MAV_SEVERITY 0..7")
    return _frame(_pack(_HEADER, "TEXT", TYPE_TEXT, seq) + bytes((t.severity,)) + raw)


def encode_command(c: HostCommand) -> bytes:
    """Wire bytes of a host-to-firmware command, with sequence number ``c.seq``.

    Only the byte layout is checked here (u8/u16 ranges); whether a rate or range code is
    acceptable is the firmware's decision (it answers a rejected command with a TEXT warning).
    """
    kind = HostCommandType(c.type)
    header = _pack(_HEADER, kind.name, int(kind), c.seq)
    if kind is HostCommandType.SET_RATE:
        payload = _pack(_U16, "SET_RATE", c.rate_hz)
    elif kind is HostCommandType.SET_RANGES:
        payload = _pack(_RANGES, "SET_RANGES", c.gyro_fs_code, c.accel_fs_code, c.dlpf_cfg)
    elif kind is HostCommandType.SET_FORMAT:
        payload = bytes((1 if c.text_format else 0,))
    else:
        payload = b""
    return _frame(header + payload)


def packet_seq(packet: bytes) -> int:
    """Sequence number of a COBS-decoded packet (bytes 1..2), without validating it."""
    return packet[1] | (packet[2] << 8)


def _length_error(packet_type: int, expected: str, got: int) -> PacketError:
    return PacketError(
        "length",
        f"wrong payload length for {type_name(packet_type)}: expected {expected} got {got}",
    )


def _check_info(version: int, gyro_fs: int, accel_fs: int, dlpf: int, rate_hz: int) -> None:
    """Reject an INFO whose fields cannot describe a working device (a good CRC over bad
    content): the units stage would scale samples with ranges or a rate that do not exist.

    Firmware version, WHO_AM_I, WIA, ASA, magnetometer mode and flags are reported as the
    device read them (clones answer other WHO_AM_I values) and are not judged here."""
    if version == 0:
        raise PacketError("value", "INFO protocol_version 0: expected 1 or later")
    if gyro_fs > FS_CODE_MAX or accel_fs > FS_CODE_MAX:
        raise PacketError(
            "value",
            f"INFO range codes gyro {gyro_fs} accel {accel_fs}: expected 0..{FS_CODE_MAX}",
        )
    if dlpf > DLPF_CFG_MAX:
        raise PacketError("value", f"INFO dlpf_cfg {dlpf}: expected 0..{DLPF_CFG_MAX}")
    if not INFO_RATE_MIN_HZ <= rate_hz <= INFO_RATE_MAX_HZ:
        raise PacketError(
            "value",
            f"INFO rate_hz {rate_hz}: expected {INFO_RATE_MIN_HZ}..{INFO_RATE_MAX_HZ} Hz",
        )


def decode_packet_with_seq(
    packet: bytes, arrival_s: float = 0.0
) -> tuple[int, RawSample | DeviceInfo | DeviceText | HostCommand]:
    """(seq, record) of one COBS-decoded packet (without the delimiter).

    The seq is returned for every type because the firmware numbers all its packets with one
    counter, so loss detection needs INFO and TEXT numbers too. ``RawSample.seq`` and
    ``HostCommand.seq`` also carry it. Raises ``PacketError`` (see its ``kind``).
    """
    n = len(packet)
    if n < MIN_PACKET_LEN:
        raise PacketError(
            "length", f"packet too short: expected at least {MIN_PACKET_LEN} bytes got {n}"
        )
    if n > MAX_PACKET_LEN:
        raise PacketError(
            "length", f"packet too long: expected at most {MAX_PACKET_LEN} bytes got {n}"
        )
    body_len = n - CRC_LEN
    expected_crc = crc16_ccitt_false(packet[:body_len])
    got_crc = packet[body_len] | (packet[body_len + 1] << 8)
    if expected_crc != got_crc:
        raise PacketError("crc", f"bad CRC: expected 0x{expected_crc:04X} got 0x{got_crc:04X}")
    seq = packet[1] | (packet[2] << 8)
    try:
        return seq, _decode_checked(packet, seq, arrival_s)
    except PacketError as exc:
        exc.seq = seq
        raise


def _decode_checked(
    packet: bytes, seq: int, arrival_s: float
) -> RawSample | DeviceInfo | DeviceText | HostCommand:
    """The record of a packet whose length and CRC are good."""
    packet_type = packet[0]
    body_len = len(packet) - CRC_LEN
    payload_len = body_len - HEADER_LEN

    if packet_type == TYPE_SAMPLE:
        if payload_len != SAMPLE_PAYLOAD_LEN:
            raise _length_error(packet_type, str(SAMPLE_PAYLOAD_LEN), payload_len)
        (_, _, t, ax, ay, az, temp, gx, gy, gz, status, mx, my, mz) = _SAMPLE.unpack_from(packet)
        sample = RawSample(
            (ax, ay, az), (gx, gy, gz), (mx, my, mz), temp, status, t, seq, arrival_s
        )
        return sample

    if packet_type == TYPE_INFO:
        if payload_len != INFO_PAYLOAD_LEN:
            raise _length_error(packet_type, str(INFO_PAYLOAD_LEN), payload_len)
        (
            _,
            _,
            ver,
            fw_major,
            fw_minor,
            fw_patch,
            who,
            wia,
            asa_x,
            asa_y,
            asa_z,
            gyro_fs,
            accel_fs,
            dlpf,
            rate,
            mag_mode,
            flags,
        ) = _INFO.unpack_from(packet)
        _check_info(ver, gyro_fs, accel_fs, dlpf, rate)
        info = DeviceInfo(
            protocol_version=ver,
            firmware_version=(fw_major, fw_minor, fw_patch),
            who_am_i=who,
            ak8963_wia=wia,
            asa=(asa_x, asa_y, asa_z),
            gyro_fs_code=gyro_fs,
            accel_fs_code=accel_fs,
            dlpf_cfg=dlpf,
            rate_hz=rate,
            mag_mode=mag_mode,
            flags=flags,
            arrival_s=arrival_s,
        )
        return info

    if packet_type == TYPE_TEXT:
        if not 1 <= payload_len <= 1 + MAX_TEXT_LEN:
            raise _length_error(packet_type, f"1..{1 + MAX_TEXT_LEN}", payload_len)
        severity = packet[HEADER_LEN]
        if severity > MAV_SEVERITY_MAX:
            raise PacketError("value", f"TEXT severity {severity} outside MAV_SEVERITY 0..7")
        text = packet[HEADER_LEN + 1 : body_len].decode("utf-8", errors="replace")
        return DeviceText(severity, text, arrival_s)

    expected_len = _FIXED_PAYLOAD_LEN.get(packet_type)
    if expected_len is None:
        raise PacketError("type", f"unknown packet type 0x{packet_type:02X}")
    if payload_len != expected_len:
        raise _length_error(packet_type, str(expected_len), payload_len)
    kind = HostCommandType(packet_type)
    if kind is HostCommandType.SET_RATE:
        command = HostCommand(kind, rate_hz=_U16.unpack_from(packet, HEADER_LEN)[0], seq=seq)
    elif kind is HostCommandType.SET_RANGES:
        gyro_fs, accel_fs, dlpf = _RANGES.unpack_from(packet, HEADER_LEN)
        command = HostCommand(
            kind, gyro_fs_code=gyro_fs, accel_fs_code=accel_fs, dlpf_cfg=dlpf, seq=seq
        )
    elif kind is HostCommandType.SET_FORMAT:
        value = packet[HEADER_LEN]
        if value > 1:
            raise PacketError("value", f"SET_FORMAT value {value}: expected 0 (binary) or 1 (text)")
        command = HostCommand(kind, text_format=value == 1, seq=seq)
    else:
        command = HostCommand(kind, seq=seq)
    return command


def decode_packet(
    packet: bytes, arrival_s: float = 0.0
) -> RawSample | DeviceInfo | DeviceText | HostCommand:
    """The record in one COBS-decoded packet (without the delimiter); raises ``PacketError``."""
    return decode_packet_with_seq(packet, arrival_s)[1]
