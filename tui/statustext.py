"""STATUSTEXT as text: its raw UTF-8 bytes, and MAVLink 2 chunks joined into whole lines."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

STATUSTEXT_TEXT_BYTES = 50
"""STATUSTEXT.text is char[50]; a chunk shorter than that is the last of its text."""

_MAVLINK2_MAGIC = 0xFD
_MAVLINK1_MAGIC = 0xFE
_MAVLINK2_HEADER_BYTES = 10
_MAVLINK1_HEADER_BYTES = 6


def statustext_bytes(msg: Any) -> bytes:
    """The raw text bytes of a received STATUSTEXT (up to the first NUL).

    pymavlink decodes ``text`` as ASCII, which mangles the UTF-8 the bridge may send, so the
    bytes are taken from the packet itself when it is available (payload: severity u8, then
    text char[50]; MAVLink 2 may have cut trailing zeros).
    """
    buf = bytes(msg.get_msgbuf() or b"")
    payload = b""
    if len(buf) >= _MAVLINK2_HEADER_BYTES and buf[0] == _MAVLINK2_MAGIC:
        payload = buf[_MAVLINK2_HEADER_BYTES : _MAVLINK2_HEADER_BYTES + buf[1]]
    elif len(buf) >= _MAVLINK1_HEADER_BYTES and buf[0] == _MAVLINK1_MAGIC:
        payload = buf[_MAVLINK1_HEADER_BYTES : _MAVLINK1_HEADER_BYTES + buf[1]]
    if payload:
        return payload[1 : 1 + STATUSTEXT_TEXT_BYTES].split(b"\x00", 1)[0]
    return str(msg.text).encode("utf-8", errors="replace")


@dataclass
class _PendingText:
    severity: int
    chunks: dict[int, bytes]
    started_s: float


class StatustextAssembler:
    """Joins MAVLink 2 STATUSTEXT chunks (same non-zero ``id``, ``chunk_seq`` 0, 1, ...) into
    texts. A chunk shorter than 50 bytes ends its text; a text whose end never comes (a lost
    chunk) is given out as far as it got, marked, after ``timeout_s`` or when a text with
    another id starts from the same sender."""

    def __init__(self, timeout_s: float):
        self._timeout_s = timeout_s
        self._pending: dict[tuple[int, int, int], _PendingText] = {}

    def add(
        self,
        source: tuple[int, int],
        severity: int,
        text_id: int,
        chunk_seq: int,
        data: bytes,
        now_s: float,
    ) -> list[tuple[int, str]]:
        """Feed one STATUSTEXT received at ``now_s`` (seconds, any monotonic clock); returns
        the (severity, text) pairs that are now complete."""
        done: list[tuple[int, str]] = []
        if text_id == 0:
            done.append((severity, _decode(data)))
            return done
        key = (source[0], source[1], text_id)
        for other in [k for k in self._pending if k[:2] == source and k != key]:
            done.append(self._flush(other))
        pending = self._pending.setdefault(key, _PendingText(severity, {}, now_s))
        pending.chunks[chunk_seq] = data
        if len(data) < STATUSTEXT_TEXT_BYTES:
            complete = all(seq in pending.chunks for seq in range(chunk_seq + 1))
            done.append(self._flush(key, complete))
        return done

    def add_message(self, msg: Any, source: tuple[int, int], now_s: float) -> list[tuple[int, str]]:
        """``add`` for a received pymavlink STATUSTEXT (MAVLink 1 ones have no id: id 0)."""
        text_id = int(getattr(msg, "id", 0) or 0)
        chunk_seq = int(getattr(msg, "chunk_seq", 0) or 0)
        return self.add(source, int(msg.severity), text_id, chunk_seq, statustext_bytes(msg), now_s)

    def expire(self, now_s: float) -> list[tuple[int, str]]:
        """Give out texts whose last chunk is overdue at ``now_s`` (the clock of ``add``)."""
        overdue = [k for k, p in self._pending.items() if now_s - p.started_s >= self._timeout_s]
        return [self._flush(k) for k in overdue]

    def _flush(self, key: tuple[int, int, int], complete: bool = False) -> tuple[int, str]:
        pending = self._pending.pop(key)
        data = b"".join(pending.chunks[seq] for seq in sorted(pending.chunks))
        text = _decode(data)
        if not complete:
            text += " [incomplete: chunks lost]"
        return pending.severity, text


def _decode(data: bytes) -> str:
    return data.decode("utf-8", errors="replace")
