"""MAVLink 2 message signing: the key file, which messages must be signed, and the signature
check.

The key file holds a passphrase; the 32-byte secret key is its SHA-256, as MAVProxy's
``signing key PASSPHRASE`` derives it (``mavproxy_signing.passphrase_to_key``: the passphrase
encoded as ASCII, then SHA-256). So a ground station that is given the same passphrase signs with
the same key. MAVProxy takes the passphrase as one word on its command line, so a passphrase
with blanks or non-ASCII characters is refused here rather than left to fail there.

When signing is on, every packet the bridge sends is signed, and a packet it receives is taken
as signed only if its signature is good (the MAVLink 2 signing scheme: SHA-256 over the key and
the packet, first 48 bits; a timestamp per (link id, system, component) stream that must never
go backwards). Unsigned packets still parse, so telemetry requests and heartbeats keep working
for a ground station without the key, but the messages that change the bridge's state
(``REQUIRES_SIGNATURE``) are refused unless signed.

``SignedMavlink`` replaces pymavlink's signature check with one that checks the signature
before it records the stream's timestamp: pymavlink records the timestamp first, so one forged
packet with a far-future timestamp would make every later genuine packet of that stream "old",
and forged packets with made-up stream ids would grow its table without bound. Here only a
genuine packet moves a stream's timestamp, and the table is bounded.
"""

from __future__ import annotations

import hashlib
import os
import stat
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import all as dialect

M = dialect

MAX_KEY_FILE_BYTES = 4096
"""A passphrase file is a line of text; anything larger is not a key file."""
MIN_PASSPHRASE_CHARS = 8
"""Shorter passphrases are refused: the key is only as strong as the passphrase."""
MAX_STREAMS = 256
"""Signed (link id, system, component) streams remembered; the oldest is forgotten beyond it."""
NEW_STREAM_WINDOW_10US = 6000 * 1000
"""A new stream's first timestamp may be at most 60 s behind ours (as pymavlink and the
MAVLink C library accept), in the signing timestamp's 10 us units."""
_EPOCH_2015_S = 1420070400
"""The signing timestamp counts 10 us units since 2015-01-01 00:00 UTC."""

REQUIRES_SIGNATURE = frozenset(
    {
        M.MAVLINK_MSG_ID_COMMAND_LONG,
        M.MAVLINK_MSG_ID_COMMAND_INT,
        M.MAVLINK_MSG_ID_COMMAND_ACK,
        M.MAVLINK_MSG_ID_PARAM_SET,
        M.MAVLINK_MSG_ID_PARAM_EXT_SET,
        M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM,
        M.MAVLINK_MSG_ID_SETUP_SIGNING,
    }
)
"""Messages that change the bridge's state or make it act: commands (estimator reset, stream
intervals, REQUEST_MESSAGE, calibration), COMMAND_ACK (it confirms calibration positions),
parameter writes, stream-rate requests, and a new signing key. Everything else (HEARTBEAT,
PING, parameter reads, MAVLink FTP, which the bridge answers with a NAK so that ground stations
fall back to the parameter protocol at once) is answered for any ground station."""


@dataclass
class SigningStats:
    """What signing let in and kept out since the endpoint opened with signing on."""

    signed: int = 0
    """Messages needing a signature that came with a good one, and were handled."""
    unsigned_refused: int = 0
    """Messages needing a signature that came without one, refused."""
    badly_signed_refused: int = 0
    """Messages needing a signature whose signature was wrong, replayed or stale, refused."""

    @property
    def refused(self) -> int:
        return self.unsigned_refused + self.badly_signed_refused


class SigningKeyError(Exception):
    """The signing key file cannot be used; the message says why and how to fix it."""


@dataclass(frozen=True)
class SigningKey:
    """A signing key and where it came from (for messages; never the passphrase)."""

    secret: bytes
    """The 32-byte secret key."""
    source: str
    """The key file's path."""

    def __post_init__(self) -> None:
        if len(self.secret) != 32:
            raise ValueError(f"a MAVLink signing key is 32 bytes, got {len(self.secret)}")

    def __repr__(self) -> str:
        return f"SigningKey(source={self.source!r})"


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key MAVProxy's ``signing key PASSPHRASE`` uses: SHA-256 of the ASCII text."""
    return hashlib.sha256(passphrase.encode("ascii")).digest()


def load_signing_key(path: str | Path) -> SigningKey:
    """Read the passphrase in ``path`` and derive the key; raises ``SigningKeyError``.

    The file must be a regular file of at most ``MAX_KEY_FILE_BYTES`` that neither its group nor
    other users can read or write (a key others can read signs for them too): ``chmod 600``.
    Its first line, without surrounding blanks, is the passphrase: printable ASCII, no blanks,
    at least ``MIN_PASSPHRASE_CHARS`` characters.
    """
    name = str(path)
    try:
        fd = os.open(name, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0))
    except FileNotFoundError:
        raise SigningKeyError(f"signing key file {name} does not exist") from None
    except OSError as exc:
        raise SigningKeyError(f"cannot open signing key file {name}: {exc.strerror}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise SigningKeyError(f"signing key file {name} is not a regular file")
        if os.name == "posix" and info.st_mode & 0o077:
            mode = stat.S_IMODE(info.st_mode)
            raise SigningKeyError(
                f"signing key file {name} can be read or written by other users (mode "
                f"{mode:04o}): make it private with chmod 600 {name}"
            )
        if info.st_size > MAX_KEY_FILE_BYTES:
            raise SigningKeyError(
                f"signing key file {name} is {info.st_size} bytes; a passphrase file holds one "
                f"line (at most {MAX_KEY_FILE_BYTES} bytes)"
            )
        data = os.read(fd, MAX_KEY_FILE_BYTES + 1)
    except OSError as exc:
        raise SigningKeyError(f"cannot read signing key file {name}: {exc.strerror}") from None
    finally:
        os.close(fd)
    lines = data.splitlines()
    passphrase_bytes = lines[0].strip() if lines else b""
    if not passphrase_bytes:
        raise SigningKeyError(f"signing key file {name} is empty: write a passphrase in it")
    if not all(0x21 <= b <= 0x7E for b in passphrase_bytes):
        raise SigningKeyError(
            f"the passphrase in {name} must be printable ASCII without blanks (MAVProxy's "
            "'signing key PASSPHRASE' takes it as one ASCII word)"
        )
    if len(passphrase_bytes) < MIN_PASSPHRASE_CHARS:
        raise SigningKeyError(
            f"the passphrase in {name} has {len(passphrase_bytes)} characters; use at least "
            f"{MIN_PASSPHRASE_CHARS}"
        )
    return SigningKey(key_from_passphrase(passphrase_bytes.decode("ascii")), name)


def load_key(path: str | Path | None) -> SigningKey | None:
    """``load_signing_key(path)``, or None (signing off) when no path is given."""
    return None if not path else load_signing_key(path)


def now_timestamp_10us(wall_s: float | None = None) -> int:
    """The signing timestamp for ``wall_s`` (UNIX seconds; now if None): 10 us since 2015."""
    wall = time.time() if wall_s is None else wall_s
    return int(max(wall - _EPOCH_2015_S, 0.0) * 100_000)


class SignedMavlink(dialect.MAVLink):
    """pymavlink's MAVLink object with the signature checked before any stream state moves.

    ``enable(key, link_id)`` turns signing on: outgoing packets are signed, incoming unsigned
    or badly signed ones still parse (``get_signed()`` is False for them), so the endpoint can
    refuse the ones in ``REQUIRES_SIGNATURE`` and count them.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.signing_rejects = 0
        """Signed packets whose signature or timestamp was wrong (taken as unsigned)."""

    def enable_signing(self, key: SigningKey, link_id: int = 0) -> None:
        signing = self.signing
        signing.secret_key = key.secret
        signing.sign_outgoing = True
        signing.link_id = link_id & 0xFF
        signing.timestamp = now_timestamp_10us()
        signing.allow_unsigned_callback = _parse_unsigned

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        signing = self.signing
        key = signing.secret_key
        digest = hashlib.sha256(bytes(key) + bytes(msgbuf[:-6])).digest()[:6]
        if digest != bytes(msgbuf[-6:]):
            self.signing_rejects += 1
            return False
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        stream_key = (msgbuf[-13], srcSystem, srcComponent)
        streams: dict[tuple[int, int, int], int] = signing.stream_timestamps
        last = streams.get(stream_key)
        if last is not None and timestamp <= last:
            self.signing_rejects += 1  # a replayed or reordered packet
            return False
        if last is None and timestamp + NEW_STREAM_WINDOW_10US < signing.timestamp:
            self.signing_rejects += 1  # a new stream starting more than a minute in the past
            return False
        streams.pop(stream_key, None)
        streams[stream_key] = timestamp
        if len(streams) > MAX_STREAMS:
            del streams[next(iter(streams))]  # the stream not heard from for longest
        signing.timestamp = max(signing.timestamp, timestamp)
        return True


def _parse_unsigned(mav: Any, msg_id: int) -> bool:
    """Let unsigned and badly signed packets parse; the endpoint decides what they may do."""
    return True


def needs_signature(msg: Any) -> bool:
    """Whether ``msg`` (a parsed pymavlink message) may act only when signed."""
    return int(msg.get_msgId()) in REQUIRES_SIGNATURE


def carries_signature(msg: Any) -> bool:
    """Whether ``msg`` came with a signature block, good or not (``get_signed`` is True only
    for a good one)."""
    header = getattr(msg, "_header", None)
    return bool(header is not None and header.incompat_flags & M.MAVLINK_IFLAG_SIGNED)


def sign_connection(conn: Any, key: SigningKey, link_id: int = 0) -> None:
    """Sign what a pymavlink connection (``mavutil.mavlink_connection``) sends with ``key``,
    with the checks of ``SignedMavlink`` on what it receives; for the bridge's own clients
    (``imu-bridge param``, ``calibrate``, ``heading``, ``tui``)."""
    old = conn.mav
    mav = SignedMavlink(conn, srcSystem=old.srcSystem, srcComponent=old.srcComponent)
    mav.robust_parsing = old.robust_parsing
    mav.enable_signing(key, link_id)
    conn.mav = mav
