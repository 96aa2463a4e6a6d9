"""A thin ground station for scripts: the parameter protocol and the calibrations, spoken to a
running bridge exactly as QGroundControl and MAVProxy speak them, so ``imu-bridge param`` and
``imu-bridge calibrate`` are MAVLink clients like any other.

Every message read is dispatched to the one operation running (``recv_match(type=...)`` would
throw the others away). The station announces itself with HEARTBEAT until the bridge's arrives,
so a bridge output of the udpin kind learns where to send.
"""

from __future__ import annotations

import contextlib
import math
import select
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink.client import CLIENT_COMPONENT_ID, CLIENT_SYSTEM_ID
from bridge.mavlink.connection import EndpointError, open_connection, read_pending
from bridge.mavlink.signing import SigningKey, sign_connection
from bridge.mavlink.status_messages import STATUSTEXT_CHUNK_BYTES

MAV_TYPE_GCS = mavlink2.MAV_TYPE_GCS
MAV_AUTOPILOT_INVALID = mavlink2.MAV_AUTOPILOT_INVALID
RETRY_S = 0.5
"""How often an unanswered request is sent again (UDP may drop it)."""
MAV_PARAM_TYPE_REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32


@dataclass
class Conversation:
    """What the bridge said while an operation ran: STATUSTEXTs in order, and the rest by type."""

    texts: list[tuple[int, str]] = field(default_factory=list)
    last: dict[str, Any] = field(default_factory=dict)


class GroundStation:
    """A connection to one bridge. Use as a context manager; every wait is bounded by
    ``timeout_s`` (TimeoutError naming what did not come)."""

    def __init__(
        self,
        url: str = "udpin:127.0.0.1:14550",
        timeout_s: float = 10.0,
        on_text: Callable[[int, str], None] | None = None,
        signing_key: SigningKey | None = None,
    ) -> None:
        """``signing_key`` signs what is sent (a bridge with signing on takes commands and
        parameter writes only when signed)."""
        self.url = url
        self.timeout_s = timeout_s
        self._on_text = on_text
        self._conn: Any = open_connection(url, CLIENT_SYSTEM_ID, CLIENT_COMPONENT_ID)
        if signing_key is not None:
            sign_connection(self._conn, signing_key)
        self.bridge: tuple[int, int] | None = None
        self.conversation = Conversation()
        self._handler: Callable[[Any], None] | None = None
        self._chunks: dict[int, list[str]] = {}

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> GroundStation:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- the loop ---------------------------------------------------------------------------

    def pump(self, seconds: float) -> None:
        """Read and dispatch for up to ``seconds``."""
        end = time.monotonic() + seconds
        while True:
            for msg in read_pending(self._conn).messages:
                self._dispatch(msg)
            left = end - time.monotonic()
            if left <= 0:
                return
            fd = getattr(self._conn, "fd", None)
            if fd is None:
                time.sleep(min(left, 0.02))
            else:
                select.select([fd], [], [], min(left, 0.05))

    def wait_until(
        self,
        what: str,
        done: Callable[[], bool],
        resend: Callable[[], None] | None = None,
        timeout_s: float | None = None,
    ) -> None:
        """Pump until ``done()``; ``resend`` every ``RETRY_S``; TimeoutError naming ``what``."""
        limit = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + limit
        next_send = 0.0
        while not done():
            now = time.monotonic()
            if now >= deadline:
                raise TimeoutError(f"no {what} from the bridge on {self.url} within {limit:g} s")
            if resend is not None and now >= next_send:
                next_send = now + RETRY_S
                resend()
            self.pump(0.05)

    def connect(self) -> tuple[int, int]:
        """Wait for the bridge's HEARTBEAT; its (system, component)."""
        if self.bridge is None:
            self.wait_until(
                "HEARTBEAT (is `imu-bridge run` sending to this address?)",
                lambda: self.bridge is not None,
                resend=lambda: self._conn.mav.heartbeat_send(
                    MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, 0
                ),
            )
        assert self.bridge is not None
        return self.bridge

    def _dispatch(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT" and self.bridge is None and msg.type != MAV_TYPE_GCS:
            self.bridge = source
        if self.bridge is not None and source != self.bridge:
            return
        if kind == "STATUSTEXT":
            text = self._statustext(msg)
            if text is not None:
                self.conversation.texts.append((int(msg.severity), text))
                if self._on_text is not None:
                    self._on_text(int(msg.severity), text)
        self.conversation.last[kind] = msg
        if self._handler is not None:
            self._handler(msg)

    def _statustext(self, msg: Any) -> str | None:
        """A whole text: MAVLink 2 splits long ones into 50-byte chunks sharing an id; the
        last chunk is the one shorter than 50 bytes. None while a text is incomplete."""
        raw = msg.text if isinstance(msg.text, str) else msg.text.decode("utf-8", "replace")
        text_id = int(getattr(msg, "id", 0) or 0)
        if text_id == 0:
            return raw
        parts = self._chunks.setdefault(text_id, [])
        parts.append(raw)
        if len(raw.encode("utf-8")) >= STATUSTEXT_CHUNK_BYTES:
            return None
        del self._chunks[text_id]
        return "".join(parts)

    @contextlib.contextmanager
    def listening(self, handler: Callable[[Any], None]) -> Iterator[None]:
        """Dispatch every message from the bridge to ``handler`` while the block runs."""
        previous, self._handler = self._handler, handler
        try:
            yield
        finally:
            self._handler = previous

    # -- sending ----------------------------------------------------------------------------

    def command(self, command: int, *params: float) -> None:
        system, component = self.connect()
        values = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self._conn.mav.command_long_send(system, component, command, 0, *values)

    def command_and_ack(self, command: int, *params: float, timeout_s: float | None = None) -> int:
        """Send a COMMAND_LONG until its COMMAND_ACK arrives; the MAV_RESULT. An IN_PROGRESS
        ACK (5) keeps waiting for the final one."""
        results: list[int] = []

        def on(msg: Any) -> None:
            if msg.get_type() == "COMMAND_ACK" and msg.command == command and msg.result != 5:
                results.append(int(msg.result))

        sent = [False]

        def send() -> None:
            if not sent[0] or not self._acked_in_progress(command):
                self.command(command, *params)
                sent[0] = True

        with self.listening(on):
            self.wait_until(
                f"COMMAND_ACK for command {command}", lambda: bool(results), send, timeout_s
            )
        return results[0]

    def _acked_in_progress(self, command: int) -> bool:
        ack = self.conversation.last.get("COMMAND_ACK")
        return ack is not None and ack.command == command and ack.result == 5

    def send_ack(self, command: int, result: int) -> None:
        """A COMMAND_ACK from us (how QGroundControl and MAVProxy confirm an accel position)."""
        system, component = self.connect()
        self._conn.mav.command_ack_send(command, result, 0, 0, system, component)

    # -- parameters -------------------------------------------------------------------------

    def param_list(self) -> dict[str, float]:
        """Every parameter by name, in index order; missing indices are asked for again."""
        got: dict[int, tuple[str, float]] = {}
        count = [-1]

        def on(msg: Any) -> None:
            if msg.get_type() != "PARAM_VALUE":
                return
            count[0] = int(msg.param_count)
            if 0 <= msg.param_index < msg.param_count:
                got[int(msg.param_index)] = (_param_name(msg.param_id), float(msg.param_value))

        system, component = self.connect()
        with self.listening(on):
            self._conn.mav.param_request_list_send(system, component)
            self.wait_until("PARAM_VALUE", lambda: count[0] >= 0)
            deadline = time.monotonic() + self.timeout_s
            while len(got) < count[0]:
                if time.monotonic() > deadline:
                    raise TimeoutError(
                        f"only {len(got)} of {count[0]} parameters from the bridge on {self.url}"
                    )
                self.pump(0.3)
                for index in sorted(set(range(count[0])) - set(got))[:20]:
                    self._conn.mav.param_request_read_send(system, component, b"", index)
        return dict(got[i] for i in sorted(got))

    def param_get(self, name: str) -> float:
        values: list[float] = []
        system, component = self.connect()

        def on(msg: Any) -> None:
            if msg.get_type() == "PARAM_VALUE" and _param_name(msg.param_id) == name:
                values.append(float(msg.param_value))

        with self.listening(on):
            self.wait_until(
                f"PARAM_VALUE {name}",
                lambda: bool(values),
                lambda: self._conn.mav.param_request_read_send(
                    system, component, name.encode("ascii"), -1
                ),
            )
        return values[0]

    def param_set(self, name: str, value: float) -> tuple[float | None, str]:
        """Write a parameter; (the value the bridge echoes, why it refused or ""). A refused
        write echoes the unchanged value, with a STATUSTEXT saying why; an unknown name gets
        only the STATUSTEXT (the value is then None). Values go as REAL32, as the bridge sends
        them (an INT32 parameter holds a whole number)."""
        system, component = self.connect()
        echoes: list[float] = []
        texts_before = len(self.conversation.texts)

        def on(msg: Any) -> None:
            if msg.get_type() == "PARAM_VALUE" and _param_name(msg.param_id) == name:
                echoes.append(float(msg.param_value))

        def unknown() -> bool:
            return any(
                "unknown parameter" in text.lower()
                for _, text in self.conversation.texts[texts_before:]
            )

        with self.listening(on):
            self.wait_until(
                f"PARAM_VALUE echo of {name}",
                lambda: bool(echoes) or unknown(),
                lambda: self._conn.mav.param_set_send(
                    system, component, name.encode("ascii"), float(value), MAV_PARAM_TYPE_REAL32
                ),
            )
            self.pump(0.2)  # the STATUSTEXT that explains a refusal follows the echo
        reasons = "; ".join(t for _, t in self.conversation.texts[texts_before:])
        if not echoes:
            return None, reasons or f"unknown parameter {name}"
        echoed = echoes[-1]
        if math.isclose(echoed, float(value), rel_tol=1e-6, abs_tol=1e-9):
            return echoed, ""
        return echoed, reasons or "the bridge kept the old value"


def _param_name(raw: Any) -> str:
    text = raw if isinstance(raw, str) else bytes(raw).decode("ascii", "replace")
    return text.rstrip("\x00")


def open_station(
    url: str,
    timeout_s: float,
    on_text: Callable[[int, str], None] | None = None,
    signing_key: SigningKey | None = None,
) -> GroundStation:
    """A connected ``GroundStation``; EndpointError or TimeoutError with the reason."""
    station = GroundStation(url, timeout_s, on_text, signing_key)
    try:
        station.connect()
    except (TimeoutError, EndpointError):
        station.close()
        raise
    return station
