"""Stream rates the MAVLink way: MAV_CMD_SET_MESSAGE_INTERVAL / GET_MESSAGE_INTERVAL.

A ground station changes how often a vehicle sends a message with COMMAND_LONG
MAV_CMD_SET_MESSAGE_INTERVAL (param1 the message id, param2 the interval in microseconds:
-1 stops the stream, 0 puts it back to the vehicle's default) and asks for the current one with
MAV_CMD_GET_MESSAGE_INTERVAL, answered by a MESSAGE_INTERVAL message (interval_us -1 stopped,
0 not available, else microseconds). The bridge keeps such rates per connection, as ArduPilot
and PX4 do.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import all as dialect

MAV_CMD_SET_MESSAGE_INTERVAL = dialect.MAV_CMD_SET_MESSAGE_INTERVAL
MAV_CMD_GET_MESSAGE_INTERVAL = dialect.MAV_CMD_GET_MESSAGE_INTERVAL
INTERVAL_STOP_US = -1
"""SET_MESSAGE_INTERVAL param2 (and MESSAGE_INTERVAL.interval_us): the stream is off."""
INTERVAL_DEFAULT_US = 0
"""SET_MESSAGE_INTERVAL param2: back to the default rate (MESSAGE_INTERVAL: not available)."""

_IDS_BY_NAME: dict[str, int] = {
    str(cls.msgname): msg_id for msg_id, cls in dialect.mavlink_map.items()
}


def message_id(message: str | int) -> int:
    """The MAVLink id of ``message``, a type name ("ATTITUDE") or an id; raises ValueError
    for a name the dialect does not know."""
    if isinstance(message, int):
        if not (0 <= message <= 0xFFFFFF):
            raise ValueError(f"MAVLink message ids are 0..16777215, got {message}")
        return message
    try:
        return _IDS_BY_NAME[message.upper()]
    except KeyError:
        raise ValueError(f"unknown MAVLink message {message!r}") from None


def message_name(msg_id: int) -> str:
    """The type name of message ``msg_id`` ("ATTITUDE"), or "MESSAGE_<id>" if unknown."""
    cls = dialect.mavlink_map.get(msg_id)
    return str(cls.msgname) if cls is not None else f"MESSAGE_{msg_id}"


def interval_param_us(rate_hz: float | None) -> float:
    """SET_MESSAGE_INTERVAL's param2 for ``rate_hz``: None the default rate (0), 0 Hz off (-1),
    else the interval in us. Raises ValueError for a negative or non-finite rate."""
    if rate_hz is None:
        return float(INTERVAL_DEFAULT_US)
    if not (math.isfinite(rate_hz) and rate_hz >= 0):
        raise ValueError(f"a stream rate must be a finite number of Hz >= 0, got {rate_hz!r}")
    if rate_hz == 0:
        return float(INTERVAL_STOP_US)
    return round(1e6 / rate_hz)


def rate_from_interval_us(interval_us: int) -> float | None:
    """The rate in Hz a MESSAGE_INTERVAL reports: 0.0 for a stopped stream, None for "not
    available" (0), else 1e6 / interval."""
    if interval_us == INTERVAL_STOP_US or interval_us < 0:
        return 0.0
    if interval_us == 0:
        return None
    return 1e6 / interval_us


def describe_rate(rate_hz: float | None) -> str:
    """``rate_hz`` as said in the log: "default", "off" or "12.5 Hz"."""
    if rate_hz is None:
        return "default"
    if rate_hz == 0:
        return "off"
    return f"{rate_hz:g} Hz"


def interval_reply(msg: Any) -> tuple[str, int]:
    """(message type name, interval_us) from a received MESSAGE_INTERVAL."""
    return message_name(int(msg.message_id)), int(msg.interval_us)
