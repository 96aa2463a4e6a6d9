"""A small MAVLink client of the bridge, used by ``imu-bridge heading``.

It listens where the bridge sends (by default the bridge's default output, udpout to
127.0.0.1:14550), waits for the bridge's HEARTBEAT, asks for the MAG_HDG NAMED_VALUE_FLOAT with
REQUEST_MESSAGE and returns the first heading that arrives (from the reply or the bridge's own
1 Hz stream). Every message read is dispatched; none is thrown away while waiting for another.
"""

from __future__ import annotations

import math
import select
import time
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink import commands, status_messages
from bridge.mavlink.connection import EndpointError, open_connection, read_pending
from bridge.mavlink.signing import SigningKey, sign_connection

CLIENT_SYSTEM_ID = 255
"""Ground-station system id, as MAVProxy and QGroundControl use."""
CLIENT_COMPONENT_ID = 190
"""MAV_COMP_ID_MISSIONPLANNER: a ground-station component."""
MAV_TYPE_GCS = mavlink2.MAV_TYPE_GCS
MAV_AUTOPILOT_INVALID = mavlink2.MAV_AUTOPILOT_INVALID
REQUEST_RETRY_S = 0.5
"""Resend REQUEST_MESSAGE this often until a heading arrives (UDP may drop it)."""


def request_mag_heading(
    url: str = "udpin:127.0.0.1:14550",
    timeout_s: float = 5.0,
    signing_key: SigningKey | None = None,
) -> float:
    """The bridge's latest tilt-compensated magnetic heading, in radians.

    Raises ``TimeoutError`` when no bridge heartbeat or no heading arrives within ``timeout_s``,
    ``EndpointError`` when the connection cannot be opened or the bridge has no magnetometer.
    """
    conn = open_connection(url, CLIENT_SYSTEM_ID, CLIENT_COMPONENT_ID)
    if signing_key is not None:
        sign_connection(conn, signing_key)
    try:
        return _HeadingRequest(conn, url, timeout_s).run()
    finally:
        conn.close()


class _HeadingRequest:
    def __init__(self, conn: Any, url: str, timeout_s: float):
        self._conn = conn
        self._url = url
        self._timeout_s = timeout_s
        self._bridge: tuple[int, int] | None = None
        self._heading: float | None = None
        self._failure: str | None = None
        self._rejected = False
        self._last_request_s = -math.inf

    def run(self) -> float:
        deadline = time.monotonic() + self._timeout_s
        while True:
            for msg in read_pending(self._conn).messages:
                self._dispatch(msg)
            if self._heading is not None:
                return self._heading
            if self._failure is not None:
                raise EndpointError(self._failure)
            now = time.monotonic()
            if now >= deadline:
                raise TimeoutError(self._timeout_message())
            if now - self._last_request_s >= REQUEST_RETRY_S:
                self._last_request_s = now
                if self._bridge is None:
                    # A bridge output of the udpin kind only learns where to send from what it
                    # receives, so announce ourselves as a ground station until it answers.
                    self._conn.mav.heartbeat_send(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, 0)
                else:
                    self._send_request()
            self._wait(min(deadline - now, 0.05))

    def _dispatch(self, msg: Any) -> None:
        kind = msg.get_type()
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT":
            if self._bridge is None and msg.type != MAV_TYPE_GCS:
                self._bridge = source
        elif kind == "NAMED_VALUE_FLOAT":
            from_bridge = self._bridge is None or source == self._bridge
            if (
                from_bridge
                and msg.name == status_messages.MAG_HEADING_NAME
                and math.isfinite(msg.value)
            ):
                self._heading = float(msg.value)
        elif kind == "COMMAND_ACK":
            if msg.command != commands.MAV_CMD_REQUEST_MESSAGE or source != self._bridge:
                return
            if msg.result == commands.MAV_RESULT_FAILED:
                self._failure = (
                    f"the bridge on {self._url} has no magnetometer, so it has no magnetic heading"
                )
            elif msg.result == commands.MAV_RESULT_TEMPORARILY_REJECTED:
                self._rejected = True
            elif msg.result != commands.MAV_RESULT_ACCEPTED:
                self._failure = (
                    f"the bridge on {self._url} refused the heading request "
                    f"(MAV_RESULT {msg.result})"
                )

    def _send_request(self) -> None:
        assert self._bridge is not None
        system, component = self._bridge
        self._conn.mav.command_long_send(
            system,
            component,
            commands.MAV_CMD_REQUEST_MESSAGE,
            0,
            float(mavlink2.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT),
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        )

    def _wait(self, seconds: float) -> None:
        fd = getattr(self._conn, "fd", None)
        if fd is None:
            time.sleep(max(seconds, 0.0))
            return
        select.select([fd], [], [], max(seconds, 0.0))

    def _timeout_message(self) -> str:
        limit = f"{self._timeout_s:g} s"
        if self._bridge is None:
            return (
                f"no bridge heartbeat on {self._url} within {limit}: is `imu-bridge run` running "
                "with an output to this address?"
            )
        if self._rejected:
            return (
                f"the bridge on {self._url} has no magnetic heading yet (within {limit}): is the "
                "device connected and its magnetometer answering?"
            )
        return f"no magnetic heading from the bridge on {self._url} within {limit}"
