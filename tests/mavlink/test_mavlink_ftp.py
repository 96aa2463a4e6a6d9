"""MAVLink FTP is answered with a NAK a client recognises, so MAVProxy falls back to
PARAM_REQUEST_LIST at once."""

from __future__ import annotations

import struct
import time

import pytest
from mavlink_testkit import GCS_COMPONENT, GCS_SYSTEM, of_type
from pymavlink.dialects.v20 import common as mavlink2

HEADER = "<HBBBBBBI"  # MAVLink FTP: seq, session, opcode, size, req_opcode, burst, pad, offset
M = mavlink2


def request(peer, opcode: int, data: bytes = b"", seq: int = 41, session: int = 3, target=(1, 1)):
    body = struct.pack(HEADER, seq, session, opcode, len(data), 0, 0, 0, 0) + data
    peer.conn.mav.file_transfer_protocol_send(0, *target, list(body) + [0] * (251 - len(body)))


def replies(endpoint, peer) -> list:
    time.sleep(0.02)
    for _ in range(5):
        endpoint.poll()
        time.sleep(0.005)
    endpoint.statustext(6, "end")
    return of_type(peer.collect_until_marker("end"), "FILE_TRANSFER_PROTOCOL")


def decode(msg) -> tuple:
    payload = bytes(msg.payload)
    seq, session, opcode, size, req_opcode, burst, _pad, offset = struct.unpack_from(
        HEADER, payload
    )
    return seq, session, opcode, size, req_opcode, burst, offset, payload[12 : 12 + size]


def test_mavproxy_parameter_download_is_refused_as_file_not_found(linked):
    endpoint, peer = linked
    request(peer, M.MAV_FTP_OPCODE_OPENFILERO, b"@PARAM/param.pck")
    (answer,) = replies(endpoint, peer)
    assert (answer.target_network, answer.target_system, answer.target_component) == (
        0,
        GCS_SYSTEM,
        GCS_COMPONENT,
    )
    # The request's sequence + 1, its session and opcode, one byte of error code.
    assert decode(answer) == (
        42,
        3,
        M.MAV_FTP_OPCODE_NAK,
        1,
        M.MAV_FTP_OPCODE_OPENFILERO,
        0,
        0,
        bytes([M.MAV_FTP_ERR_FILENOTFOUND]),
    )


@pytest.mark.parametrize(
    ("opcode", "error"),
    [
        (M.MAV_FTP_OPCODE_LISTDIRECTORY, M.MAV_FTP_ERR_FILENOTFOUND),
        (M.MAV_FTP_OPCODE_CALCFILECRC, M.MAV_FTP_ERR_FILENOTFOUND),
        (M.MAV_FTP_OPCODE_CREATEFILE, M.MAV_FTP_ERR_FILEPROTECTED),
        (M.MAV_FTP_OPCODE_REMOVEFILE, M.MAV_FTP_ERR_FILEPROTECTED),
        (M.MAV_FTP_OPCODE_BURSTREADFILE, M.MAV_FTP_ERR_INVALIDSESSION),
        (M.MAV_FTP_OPCODE_TERMINATESESSION, M.MAV_FTP_ERR_INVALIDSESSION),
        (200, M.MAV_FTP_ERR_UNKNOWNCOMMAND),
    ],
)
def test_every_operation_gets_the_error_it_would_meet(linked, opcode, error):
    endpoint, peer = linked
    request(peer, opcode, seq=65535)
    (answer,) = replies(endpoint, peer)
    seq, _, answer_opcode, size, req_opcode, _, _, data = decode(answer)
    assert (seq, answer_opcode, size, req_opcode, data) == (
        0,
        M.MAV_FTP_OPCODE_NAK,
        1,
        opcode,
        bytes([error]),
    )


def test_reset_sessions_is_acknowledged(linked):
    endpoint, peer = linked
    request(peer, M.MAV_FTP_OPCODE_RESETSESSION, seq=7, session=0)
    (answer,) = replies(endpoint, peer)
    assert decode(answer)[:5] == (8, 0, M.MAV_FTP_OPCODE_ACK, 0, M.MAV_FTP_OPCODE_RESETSESSION)


def test_replies_and_other_systems_requests_get_no_answer(linked):
    endpoint, peer = linked
    request(peer, M.MAV_FTP_OPCODE_NAK)
    request(peer, M.MAV_FTP_OPCODE_ACK)
    request(peer, M.MAV_FTP_OPCODE_OPENFILERO, b"@PARAM/param.pck", target=(9, 1))
    assert replies(endpoint, peer) == []
