"""REQUEST_DATA_STREAM for one client, and the log line that says who changed which streams.

A ground station's stream request changes only what that ground station receives (its
``Client.schedule``). Every change is logged at INFO with the client's address and MAVLink ids,
so "why did ATTITUDE drop to 4 Hz" has an answer in the log: MAVProxy sends REQUEST_DATA_STREAM
for all streams at 4 Hz about 15 s after it connects unless told ``set streamrate -1``; with
``EndpointSettings.accept_request_data_stream`` False the bridge ignores such requests.
"""

from __future__ import annotations

import logging
from typing import Any

from bridge.mavlink import registry
from bridge.mavlink.clients import Client

log = logging.getLogger(__name__)


def group_ids(group: int) -> list[int] | None:
    """The message ids of REQUEST_DATA_STREAM group ``group``; None for a group we do not send."""
    if group == registry.DATA_STREAM_ALL:
        return [i for ids in registry.DATA_STREAM_GROUPS.values() for i in ids]
    if group in registry.DATA_STREAM_GROUPS:
        return list(registry.DATA_STREAM_GROUPS[group])
    return None


def request_data_stream(client: Client, msg: Any, accept: bool) -> None:
    """Apply REQUEST_DATA_STREAM ``msg`` (already checked to be addressed to us) to
    ``client``'s schedule, or only log it when ``accept`` is False."""
    group = int(msg.req_stream_id)
    msg_ids = group_ids(group)
    if msg_ids is None:
        log.debug("REQUEST_DATA_STREAM for group %d, which we do not send", group)
        return
    rate_hz: float | None
    if msg.start_stop == 0:
        rate_hz = 0.0
    elif msg.req_message_rate == 0:
        rate_hz = None  # "start" without a rate: the configured defaults
    else:
        rate_hz = float(msg.req_message_rate)
    what = _describe(rate_hz)
    names = "all streams" if group == registry.DATA_STREAM_ALL else f"stream group {group}"
    if not accept:
        log.info(
            "ignoring REQUEST_DATA_STREAM from %s: %s to %s (REQUEST_DATA_STREAM is switched "
            "off in the settings)",
            client.name,
            names,
            what,
        )
        return
    before = [client.schedule.interval_s(i) for i in msg_ids if client.schedule.knows(i)]
    client.schedule.set_group_rate(msg_ids, rate_hz)
    after = [client.schedule.interval_s(i) for i in msg_ids if client.schedule.knows(i)]
    level = logging.INFO if before != after else logging.DEBUG
    log.log(level, "REQUEST_DATA_STREAM from %s: %s to %s", client.name, names, what)


def _describe(rate_hz: float | None) -> str:
    if rate_hz is None:
        return "the default rates"
    return "off" if rate_hz == 0 else f"{rate_hz:g} Hz"


def log_interval_request(client: Client, msg_id: int, interval_us: float) -> None:
    """Log an accepted SET_MESSAGE_INTERVAL: who set which message to what."""
    row = registry.BY_ID.get(msg_id)
    name = row.name if row is not None else f"message {msg_id}"
    if interval_us == 0:
        what = "its default rate"
    elif interval_us < 0:
        what = "off"
    else:
        used = client.schedule.interval_s(msg_id)
        what = f"{interval_us:g} us"
        if used is not None and abs(used * 1e6 - interval_us) > 0.5:
            what += f" (capped at {used * 1e6:.0f} us)"
    log.info("SET_MESSAGE_INTERVAL from %s: %s to %s", client.name, name, what)
