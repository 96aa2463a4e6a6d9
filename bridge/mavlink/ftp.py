"""MAVLink FTP, answered with a NAK: the bridge has no file system to offer.

MAVProxy asks for ``@PARAM/param.pck`` by FTP before it uses PARAM_REQUEST_LIST, and keeps
retrying unless the request is refused; a NAK makes it fall back at once. The reply follows
the FTP protocol's rules so that a client recognises it as the answer to its request: the
request's sequence number plus one, its session and its opcode (``req_opcode``), addressed to
the sender, with the error code as the one payload byte. The error says what a client would
find: no such file for a read, write-protected for a change, no such session for a session
operation, an unknown opcode for anything else. ResetSessions is acknowledged (there is
nothing to reset).
"""

from __future__ import annotations

import struct
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2
HEADER = struct.Struct("<HBBBBBBI")
"""seq u16, session u8, opcode u8, size u8, req_opcode u8, burst_complete u8, padding u8,
offset u32 (MAVLink FTP's 12-byte header)."""
PAYLOAD_BYTES = 251
"""FILE_TRANSFER_PROTOCOL.payload is uint8_t[251]."""

NOT_FOUND = frozenset(
    {
        M.MAV_FTP_OPCODE_OPENFILERO,
        M.MAV_FTP_OPCODE_LISTDIRECTORY,
        M.MAV_FTP_OPCODE_CALCFILECRC,
    }
)
PROTECTED = frozenset(
    {
        M.MAV_FTP_OPCODE_CREATEFILE,
        M.MAV_FTP_OPCODE_OPENFILEWO,
        M.MAV_FTP_OPCODE_REMOVEFILE,
        M.MAV_FTP_OPCODE_CREATEDIRECTORY,
        M.MAV_FTP_OPCODE_REMOVEDIRECTORY,
        M.MAV_FTP_OPCODE_TRUNCATEFILE,
        M.MAV_FTP_OPCODE_RENAME,
    }
)
NO_SESSION = frozenset(
    {
        M.MAV_FTP_OPCODE_TERMINATESESSION,
        M.MAV_FTP_OPCODE_READFILE,
        M.MAV_FTP_OPCODE_BURSTREADFILE,
        M.MAV_FTP_OPCODE_WRITEFILE,
    }
)


def error_for(opcode: int) -> int:
    """The MAV_FTP_ERR the bridge answers ``opcode`` with."""
    if opcode in NOT_FOUND:
        return int(M.MAV_FTP_ERR_FILENOTFOUND)
    if opcode in PROTECTED:
        return int(M.MAV_FTP_ERR_FILEPROTECTED)
    if opcode in NO_SESSION:
        return int(M.MAV_FTP_ERR_INVALIDSESSION)
    return int(M.MAV_FTP_ERR_UNKNOWNCOMMAND)


def reply(msg: Any) -> mavlink2.MAVLink_file_transfer_protocol_message | None:
    """The answer to a FILE_TRANSFER_PROTOCOL request, or None when it is not a request (an
    ACK or NAK itself, or too short to hold a header)."""
    payload = bytes(msg.payload)
    if len(payload) < HEADER.size:
        return None
    seq, session, opcode, _size, _req, _burst, _pad, _offset = HEADER.unpack_from(payload)
    if opcode in (M.MAV_FTP_OPCODE_ACK, M.MAV_FTP_OPCODE_NAK):
        return None
    if opcode == M.MAV_FTP_OPCODE_RESETSESSION:
        answer, data = int(M.MAV_FTP_OPCODE_ACK), b""
    else:
        answer, data = int(M.MAV_FTP_OPCODE_NAK), bytes([error_for(opcode)])
    header = HEADER.pack((seq + 1) & 0xFFFF, session, answer, len(data), opcode, 0, 0, 0)
    body = header + data
    return mavlink2.MAVLink_file_transfer_protocol_message(
        target_network=0,
        target_system=msg.get_srcSystem(),
        target_component=msg.get_srcComponent(),
        payload=list(body) + [0] * (PAYLOAD_BYTES - len(body)),
    )
