"""The signing key file and the signature check, against pymavlink's own signing on the other
side (a ground station's MAVLink object set up as ``mavutil.setup_signing`` does)."""

from __future__ import annotations

import hashlib
import os
import stat
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import all as dialect

from bridge.mavlink.signing import (
    MAX_STREAMS,
    SignedMavlink,
    SigningKey,
    SigningKeyError,
    key_from_passphrase,
    load_signing_key,
    needs_signature,
    now_timestamp_10us,
)

PASSPHRASE = "correct-horse-battery"


def _key_file(tmp_path: Path, text: str = PASSPHRASE + "\n", mode: int = 0o600) -> Path:
    path = tmp_path / "signing.key"
    path.write_bytes(text.encode("utf-8"))
    path.chmod(mode)
    return path


def _station(
    secret: bytes | None, system: int = 255, timestamp: int | None = None, component: int = 190
) -> Any:
    """A ground station's MAVLink object, signing as pymavlink's ``setup_signing`` does."""
    mav = dialect.MAVLink(None, srcSystem=system, srcComponent=component)
    if secret is not None:
        mav.signing.secret_key = secret
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 1
        mav.signing.timestamp = now_timestamp_10us() if timestamp is None else timestamp
    return mav


def _bridge(secret: bytes) -> SignedMavlink:
    mav = SignedMavlink(None, srcSystem=1, srcComponent=1)
    mav.enable_signing(SigningKey(secret, "test"), link_id=0)
    return mav


def _command(station: Any) -> bytes:
    msg = dialect.MAVLink_command_long_message(1, 1, 246, 0, 1, 0, 0, 0, 0, 0, 0)
    return bytes(msg.pack(station))


def _parse(mav: SignedMavlink, data: bytes) -> list[Any]:
    return [m for m in (mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]


# -- the key file ----------------------------------------------------------------------------


def test_key_is_sha256_of_the_passphrase_as_mavproxy_derives_it(tmp_path: Path) -> None:
    key = load_signing_key(_key_file(tmp_path))
    assert key.secret == hashlib.sha256(PASSPHRASE.encode("ascii")).digest()
    assert key.secret == key_from_passphrase(PASSPHRASE)
    assert PASSPHRASE not in repr(key)


def test_surrounding_blanks_and_crlf_are_not_part_of_the_passphrase(tmp_path: Path) -> None:
    key = load_signing_key(_key_file(tmp_path, f"  {PASSPHRASE}\r\nsecond line\n"))
    assert key.secret == key_from_passphrase(PASSPHRASE)


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o660, 0o606])
def test_a_key_file_others_can_read_or_write_is_refused(tmp_path: Path, mode: int) -> None:
    path = _key_file(tmp_path, mode=mode)
    with pytest.raises(SigningKeyError, match=f"chmod 600 {path}") as info:
        load_signing_key(path)
    assert f"{mode:04o}" in str(info.value)


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("", "empty"),
        ("\n\n", "empty"),
        ("short", "at least 8"),
        ("two words here", "without blanks"),
        ("pässphrase-long", "ASCII"),
    ],
)
def test_unusable_passphrases_are_refused(tmp_path: Path, text: str, why: str) -> None:
    with pytest.raises(SigningKeyError, match=why):
        load_signing_key(_key_file(tmp_path, text))


def test_missing_oversized_and_non_regular_key_files_are_refused(tmp_path: Path) -> None:
    with pytest.raises(SigningKeyError, match="does not exist"):
        load_signing_key(tmp_path / "nowhere")
    big = _key_file(tmp_path, "x" * 10_000)
    with pytest.raises(SigningKeyError, match="one line"):
        load_signing_key(big)
    with pytest.raises(SigningKeyError, match="not a regular file"):
        load_signing_key(tmp_path)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo, 0o600)
    with pytest.raises(SigningKeyError, match="not a regular file"):
        load_signing_key(fifo)  # opened non-blocking: no hang waiting for a writer
    assert stat.S_ISFIFO(fifo.stat().st_mode)


# -- the signature check ---------------------------------------------------------------------


def test_a_packet_signed_with_the_key_is_taken_as_signed() -> None:
    secret = key_from_passphrase(PASSPHRASE)
    bridge, station = _bridge(secret), _station(secret)
    [msg] = _parse(bridge, _command(station))
    assert msg.get_signed()
    assert needs_signature(msg)


def test_unsigned_and_wrongly_signed_packets_parse_but_are_not_signed() -> None:
    secret = key_from_passphrase(PASSPHRASE)
    bridge = _bridge(secret)
    [unsigned] = _parse(bridge, _command(_station(None)))
    assert not unsigned.get_signed()
    [forged] = _parse(bridge, _command(_station(key_from_passphrase("another-passphrase"))))
    assert not forged.get_signed()
    assert bridge.signing_rejects == 1


def test_a_replayed_packet_is_not_signed() -> None:
    secret = key_from_passphrase(PASSPHRASE)
    bridge, station = _bridge(secret), _station(secret)
    packet = _command(station)
    [first] = _parse(bridge, packet)
    [again] = _parse(bridge, packet)
    assert first.get_signed() and not again.get_signed()
    [later] = _parse(bridge, _command(station))
    assert later.get_signed()


def test_a_new_stream_from_over_a_minute_ago_is_not_signed() -> None:
    secret = key_from_passphrase(PASSPHRASE)
    bridge = _bridge(secret)
    stale = _station(secret, timestamp=now_timestamp_10us() - 120 * 100_000)
    [msg] = _parse(bridge, _command(stale))
    assert not msg.get_signed()


def _forged_future_packet(station: Any) -> bytes:
    """A genuine packet's stream id with a far-future timestamp and a made-up signature."""
    packet = bytearray(_command(station))
    future = now_timestamp_10us() + 10**12
    packet[-12:-6] = future.to_bytes(6, "little")
    packet[-6:] = b"\x00" * 6
    return bytes(packet)


def test_a_forged_future_timestamp_does_not_lock_out_the_genuine_station() -> None:
    secret = key_from_passphrase(PASSPHRASE)
    bridge, station = _bridge(secret), _station(secret)
    [forged] = _parse(bridge, _forged_future_packet(station))
    assert not forged.get_signed()
    [genuine] = _parse(bridge, _command(station))
    assert genuine.get_signed()


def test_pymavlink_alone_is_locked_out_by_the_same_forgery() -> None:
    """The reference: pymavlink's own check moves the stream's timestamp before it checks the
    signature, which is why the bridge uses ``SignedMavlink``."""
    secret = key_from_passphrase(PASSPHRASE)
    plain = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    plain.signing.secret_key = secret
    plain.signing.timestamp = now_timestamp_10us()
    plain.signing.allow_unsigned_callback = lambda mav, msg_id: True
    station = _station(secret)
    plain.parse_buffer(_forged_future_packet(station))
    [genuine] = [m for m in plain.parse_buffer(_command(station)) or [] if m is not None]
    assert not genuine.get_signed()


def test_stream_table_stays_bounded_under_many_signed_streams() -> None:
    secret = key_from_passphrase(PASSPHRASE)
    bridge = _bridge(secret)
    accepted = 0
    for system in range(1, 256):
        for component in (1, 2):
            [msg] = _parse(bridge, _command(_station(secret, system=system, component=component)))
            accepted += msg.get_signed()
    assert accepted == 510
    assert len(bridge.signing.stream_timestamps) == MAX_STREAMS


def test_outgoing_packets_are_signed_and_a_station_with_the_key_accepts_them() -> None:
    secret = key_from_passphrase(PASSPHRASE)
    bridge = _bridge(secret)
    heartbeat = dialect.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 3)
    packet = bytes(heartbeat.pack(bridge))
    assert packet[2] & dialect.MAVLINK_IFLAG_SIGNED
    station = _station(secret)
    station.signing.allow_unsigned_callback = lambda mav, msg_id: False
    [msg] = station.parse_buffer(packet)
    assert msg.get_type() == "HEARTBEAT" and msg.get_signed()
