"""Stream-rate requests from the message table: the rate steps of + and -, the interval
SET_MESSAGE_INTERVAL takes, and sending it through the client.

SET_MESSAGE_INTERVAL (MAV_CMD 511): param1 the message id, param2 the interval in
microseconds, -1 to stop the stream, 0 to restore the bridge's default. The bridge clamps a
sample-driven stream to its sample rate and acknowledges with COMMAND_ACK, which the client
logs, so the user sees in the log whether the bridge took it.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import all as dialect

RATE_STEPS_HZ: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 25.0, 50.0, 100.0, 200.0)
"""What + and - step through (Hz); 0 stops the stream."""
MAX_RATE_HZ = 1000.0
INTERVAL_STOP_US = -1.0
INTERVAL_DEFAULT_US = 0.0


def nearest_step(rate_hz: float) -> int:
    """Index of the step closest to ``rate_hz`` (a measured rate is never exactly a step)."""
    return min(range(len(RATE_STEPS_HZ)), key=lambda i: abs(RATE_STEPS_HZ[i] - rate_hz))


def stepped_rate(current_hz: float, up: bool) -> float:
    """The next step above (``up``) or below ``current_hz``; the ends stay where they are."""
    index = nearest_step(current_hz)
    if up:
        return RATE_STEPS_HZ[min(index + 1, len(RATE_STEPS_HZ) - 1)]
    return RATE_STEPS_HZ[max(index - 1, 0)]


def parse_rate(text: str) -> float | None:
    """A typed rate: a number of Hz in 0..MAX_RATE_HZ (0 stops the stream), or "default".
    None for "default"; ValueError with the reason for anything else."""
    word = text.strip().lower().removesuffix("hz").strip()
    if word in ("d", "default"):
        return None
    try:
        value = float(word)
    except ValueError:
        raise ValueError(f"{text!r} is not a rate: type a number of Hz or 'default'") from None
    if not math.isfinite(value) or not 0.0 <= value <= MAX_RATE_HZ:
        raise ValueError(f"a rate must be 0..{MAX_RATE_HZ:.0f} Hz (0 stops it), got {text!r}")
    return value


def interval_us(rate_hz: float | None) -> float:
    """SET_MESSAGE_INTERVAL's param2 for ``rate_hz`` (None: the bridge's default)."""
    if rate_hz is None:
        return INTERVAL_DEFAULT_US
    if rate_hz <= 0:
        return INTERVAL_STOP_US
    return round(1e6 / rate_hz)


def rate_label(kind: str, rate_hz: float | None) -> str:
    if rate_hz is None:
        return f"{kind} stream at its default rate"
    if rate_hz <= 0:
        return f"stop {kind} stream"
    return f"{kind} stream at {rate_hz:g} Hz"


def request_rate(client: Any, kind: str, msg_id: int, rate_hz: float | None) -> bool:
    """Ask the bridge for ``rate_hz`` (None: its default, 0: off) of message ``msg_id`` named
    ``kind``, through the client's ``set_message_rate`` (which logs the COMMAND_ACK as "rate
    KIND ..."); a client without one gets the COMMAND_LONG directly."""
    method = getattr(client, "set_message_rate", None)
    if callable(method):
        return bool(method(msg_id, rate_hz))
    return bool(
        client.send_command(
            rate_label(kind, rate_hz),
            dialect.MAV_CMD_SET_MESSAGE_INTERVAL,
            (float(msg_id), interval_us(rate_hz)),
        )
    )
