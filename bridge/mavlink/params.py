"""The MAVLink parameter protocol over a ``ParameterTable``: PARAM_REQUEST_LIST,
PARAM_REQUEST_READ, PARAM_SET and PARAM_VALUE.

Encoding on the wire: every parameter goes out as MAV_PARAM_TYPE_REAL32, an INT32 one as the
whole-number float of its value. The two ways of packing an integer into PARAM_VALUE's float
are read differently by the two ground stations that matter here, and neither reads both:

- QGroundControl reads the union's bytes (``ParameterManager::_mavlinkParamUnionToVariant``,
  MAVLink's "bytewise" encoding). It translates ArduPilot's C cast only in its ArduPilot
  plugin (``APMFirmwarePlugin::_handleIncomingParamValue``), which a MAV_AUTOPILOT_GENERIC
  vehicle does not get.
- MAVProxy 1.8.75 reads the float as the value (C cast, ArduPilot's way) unless the vehicle's
  HEARTBEAT says MAV_AUTOPILOT_PX4 (``ParamState.handle_px4_param_value``).

So an INT32 sent bytewise shows in MAVProxy as 1.4e-45, and one sent C-cast shows in QGC as
1084227584; a REAL32 holding a whole number reads the same in both. Every INT32 parameter
here is small (|value| < 2**24), so REAL32 carries it exactly. AUTOPILOT_VERSION announces
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST, which is what this amounts to.

PARAM_SET is read in both encodings: a value sent with an integer MAV_PARAM_TYPE is taken as
a C cast when it is a whole number and as the union's bytes otherwise (a small integer sent
bytewise is a denormal float, never a whole number). A float32 is read as the shortest decimal
that rounds to it, so 0.3 sent as float32 arrives as 0.3 and a range written in decimals
holds at its ends.

A list is paced: each connection gets PARAM_VALUEs from ``tick`` at ``NETWORK_PARAMS_PER_S``
(UDP, TCP) or, on a serial link, at ``SERIAL_SHARE`` of the line's byte rate, so a 57600 baud
radio carries the list beside the streams instead of dropping both. Reads and the PARAM_SET
echo go at once.
"""

from __future__ import annotations

import logging
import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink.connection import EndpointError, parse_connection_string
from bridge.mavlink.links import Outbox
from bridge.mavlink.requests import EndpointRequest, SetParameter
from bridge.parameter_table import PARAM_ID_MAX_LEN, ParameterTable

log = logging.getLogger(__name__)

M = mavlink2
WIRE_TYPE = M.MAV_PARAM_TYPE_REAL32
"""The MAV_PARAM_TYPE every PARAM_VALUE carries (see the module docstring)."""
INTEGER_TYPES = frozenset(
    {
        M.MAV_PARAM_TYPE_UINT8,
        M.MAV_PARAM_TYPE_INT8,
        M.MAV_PARAM_TYPE_UINT16,
        M.MAV_PARAM_TYPE_INT16,
        M.MAV_PARAM_TYPE_UINT32,
        M.MAV_PARAM_TYPE_INT32,
    }
)
"""Integer types a PARAM_SET may name; 64-bit types do not fit PARAM_SET's float."""
NETWORK_PARAMS_PER_S = 200.0
"""PARAM_VALUEs per second of a list on UDP or TCP (about 8 kB/s)."""
SERIAL_SHARE = 0.3
"""The share of a serial line's bytes a list may take (ArduPilot gives its parameter
download a similar part of the link)."""
PARAM_VALUE_WIRE_BYTES = 39
"""PARAM_VALUE on the wire in MAVLink 2: 12 header, 25 payload, 2 CRC bytes."""
BURST = 10.0
"""PARAM_VALUEs that may go out in one ``tick`` after a pause."""
PENDING_EXPIRY_S = 2.0
"""A PARAM_SET whose SetParameter got no ``parameter_applied`` for this long is asked again
when the ground station repeats it."""
UNSET_INDEX = -1


def params_per_s(url: str) -> float:
    """The pace of a parameter list on the connection ``url``."""
    try:
        spec = parse_connection_string(url)
    except EndpointError:
        return NETWORK_PARAMS_PER_S
    if spec.kind != "serial":
        return NETWORK_PARAMS_PER_S
    bytes_per_s = spec.baud / 10.0  # 8N1: ten bits a byte
    return max(1.0, SERIAL_SHARE * bytes_per_s / PARAM_VALUE_WIRE_BYTES)


def param_name(raw: Any) -> str:
    """PARAM_*.param_id as text: pymavlink gives str or bytes, NUL-padded to 16."""
    text = raw.decode("ascii", "replace") if isinstance(raw, (bytes, bytearray)) else str(raw)
    return text.split("\x00", 1)[0]


def from_float32(value: float) -> float:
    """The shortest decimal that rounds to the float32 ``value`` (0.3f -> 0.3)."""
    if not math.isfinite(value):
        return float(value)
    return float(str(np.float32(value)))


def decode_set_value(value: float, param_type: int) -> float | str:
    """PARAM_SET's value as a number, or why it cannot be read (see the module docstring)."""
    if param_type == M.MAV_PARAM_TYPE_REAL32:
        return from_float32(value)
    if param_type not in INTEGER_TYPES:
        return f"MAV_PARAM_TYPE {param_type} not supported: REAL32 or int32"
    if math.isfinite(value) and value == math.floor(value):
        return float(value)  # C cast
    unsigned = param_type in (
        M.MAV_PARAM_TYPE_UINT8,
        M.MAV_PARAM_TYPE_UINT16,
        M.MAV_PARAM_TYPE_UINT32,
    )
    raw = struct.pack("<f", value)
    return float(struct.unpack("<I" if unsigned else "<i", raw)[0])  # bytewise


def resolve(table: ParameterTable, name: str) -> str | None:
    """``name`` as the table spells it: exact, else the one name equal ignoring case (MAVProxy
    writes names in capitals), else None."""
    if name in table:
        return name
    folded = [spec.name for spec in table if spec.name.upper() == name.upper()]
    return folded[0] if len(folded) == 1 else None


def param_value(table: ParameterTable, name: str) -> mavlink2.MAVLink_param_value_message:
    """PARAM_VALUE of ``name`` with its current value, index and the table's count."""
    return mavlink2.MAVLink_param_value_message(
        param_id=name.encode("ascii")[:PARAM_ID_MAX_LEN],
        param_value=float(table.value(name)),
        param_type=WIRE_TYPE,
        param_count=len(table),
        param_index=table.index_of(name),
    )


@dataclass
class _ListState:
    """One connection's list in progress and its send budget."""

    rate_per_s: float
    next_index: int | None = None
    tokens: float = BURST
    last_s: float | None = None


@dataclass
class _Pending:
    link: Any
    value: float
    since_s: float


class ParameterServer:
    """Serves one ``ParameterTable`` (``set_table``); requests come from ``handle_*``, paced
    lists go out from ``pump`` and echoes from ``applied``."""

    def __init__(self, outbox: Outbox, system_id: int, component_id: int):
        self._outbox = outbox
        self._ids = (system_id, component_id)
        self._table: ParameterTable | None = None
        self._lists: dict[Any, _ListState] = {}
        """Lists in progress, by client (a ``Client`` is hashed by identity)."""
        self._pending: dict[str, _Pending] = {}

    @property
    def table(self) -> ParameterTable | None:
        return self._table

    def set_table(self, table: ParameterTable) -> None:
        """Serve ``table`` from now on. The same names in the same order: lists go on, and the
        values that changed are announced (but not those a SetParameter waits for: their echo
        comes from ``applied``). Other names: lists in progress start again from index 0."""
        old, self._table = self._table, table
        same = old is not None and [s.name for s in old] == [s.name for s in table]
        if not same:
            self._pending.clear()
            for state in self._lists.values():
                if state.next_index is not None:
                    state.next_index = 0
            return
        assert old is not None
        for spec in table:
            name = spec.name
            if name not in self._pending and table.value(name) != old.value(name):
                self._outbox.send(None, param_value(table, name))

    def _for_us(self, msg: Any) -> bool:
        system, component = self._ids
        return msg.target_system in (0, system) and msg.target_component in (0, component)

    def _list_state(self, link: Any) -> _ListState:
        state = self._lists.get(link)
        if state is None:
            state = self._lists[link] = _ListState(params_per_s(link.url))
        return state

    def forget(self, link: Any) -> None:
        """``link`` (a client) is gone: drop its list in progress."""
        self._lists.pop(link, None)

    def handle_request_list(self, link: Any, msg: Any) -> None:
        """PARAM_REQUEST_LIST: every parameter, 0-based, paced on this connection (a list
        asked for again starts again)."""
        if not self._for_us(msg):
            return
        if self._table is None:
            log.debug("PARAM_REQUEST_LIST before the parameter table was set: nothing to send")
            return
        self._list_state(link).next_index = 0

    def handle_request_read(self, link: Any, msg: Any) -> None:
        """PARAM_REQUEST_READ by index, or by name when the index is -1; an unknown one gets a
        STATUSTEXT instead of a PARAM_VALUE (as ArduPilot answers)."""
        if not self._for_us(msg) or self._table is None:
            return
        table = self._table
        index = int(msg.param_index)
        if index >= 0:
            if index >= len(table):
                self._outbox.text(
                    M.MAV_SEVERITY_WARNING,
                    f"Unknown parameter index {index} (0..{len(table) - 1})",
                    link,
                )
                return
            name = table.at(index).name
        else:
            wanted = param_name(msg.param_id)
            found = resolve(table, wanted)
            if found is None:
                self._outbox.text(M.MAV_SEVERITY_WARNING, f"Unknown parameter {wanted}", link)
                return
            name = found
        self._outbox.send(link, param_value(table, name))

    def handle_set(self, link: Any, msg: Any, now_s: float) -> list[EndpointRequest]:
        """PARAM_SET: checked against the table; a refusal answers the unchanged value and a
        STATUSTEXT saying why, an unchanged value is echoed at once, a change becomes a
        ``SetParameter`` for the pipeline (echoed when it calls ``applied``)."""
        if not self._for_us(msg) or self._table is None:
            return []
        table = self._table
        wanted = param_name(msg.param_id)
        name = resolve(table, wanted)
        if name is None:
            self._outbox.text(M.MAV_SEVERITY_WARNING, f"Unknown parameter {wanted}", link)
            return []
        value = decode_set_value(float(msg.param_value), int(msg.param_type))
        why = value if isinstance(value, str) else table.check(name, value)
        if why is not None:
            self._outbox.send(link, param_value(table, name))
            self._outbox.text(M.MAV_SEVERITY_WARNING, why, link)
            return []
        assert isinstance(value, float)
        if from_float32(table.value(name)) == value:
            self._outbox.send(None, param_value(table, name))
            return []
        pending = self._pending.get(name)
        if (
            pending is not None
            and pending.value == value
            and now_s - pending.since_s < PENDING_EXPIRY_S
        ):
            return []  # a repeat while the pipeline applies it
        self._pending[name] = _Pending(link, value, now_s)
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        return [SetParameter(source[0], source[1], link.url, name, value)]

    def applied(self, name: str, accepted: bool, why: str = "") -> None:
        """The pipeline applied (or refused) a write: echo PARAM_VALUE with the table's value
        on every connection, and say why on the requester's when it was refused."""
        if self._table is None or name not in self._table:
            log.warning("parameter_applied for %r, which is not in the parameter table", name)
            return
        pending = self._pending.pop(name, None)
        self._outbox.send(None, param_value(self._table, name))
        if not accepted:
            text = why or f"{name} was not changed"
            self._outbox.text(
                M.MAV_SEVERITY_WARNING, text, pending.link if pending is not None else None
            )

    def pump(self, now_s: float, links: Iterable[Any]) -> None:
        """Send the lists in progress, each within its connection's budget."""
        table = self._table
        if table is None:
            return
        count = len(table)
        for link in links:
            state = self._lists.get(link)
            if state is None or state.next_index is None:
                continue
            if state.last_s is not None and now_s > state.last_s:
                state.tokens = min(BURST, state.tokens + (now_s - state.last_s) * state.rate_per_s)
            state.last_s = now_s
            while state.tokens >= 1.0 and state.next_index < count:
                self._outbox.send(link, param_value(table, table.at(state.next_index).name))
                state.next_index += 1
                state.tokens -= 1.0
            if state.next_index >= count:
                state.next_index = None
