"""COMMAND_LONG / COMMAND_INT handling: the result, the replies, and what the pipeline must do.

Results follow common.xml's MAV_RESULT wording: UNSUPPORTED for a command we do not implement
("not supported (unknown)"), DENIED for a supported command with a parameter value we cannot
honour (an unknown message id, a shutdown request), TEMPORARILY_REJECTED when waiting would help
(no sample yet), FAILED when it will not (no magnetometer).

The handler does no I/O: it asks the ``CommandLink`` of the connection the command came in on
for stream intervals and one-shot messages and returns a ``CommandOutcome`` the endpoint sends
(COMMAND_ACK first, then the replies).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink import status_messages

M = mavlink2
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN = M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
MAV_CMD_GET_MESSAGE_INTERVAL = M.MAV_CMD_GET_MESSAGE_INTERVAL
MAV_CMD_SET_MESSAGE_INTERVAL = M.MAV_CMD_SET_MESSAGE_INTERVAL
MAV_CMD_REQUEST_MESSAGE = M.MAV_CMD_REQUEST_MESSAGE
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES

MAV_RESULT_ACCEPTED = M.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED = M.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_DENIED = M.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED = M.MAV_RESULT_UNSUPPORTED
MAV_RESULT_FAILED = M.MAV_RESULT_FAILED
MAV_RESULT_IN_PROGRESS = M.MAV_RESULT_IN_PROGRESS

REBOOT_ACTION_NONE = M.REBOOT_SHUTDOWN_ACTION_NONE
REBOOT_ACTION_REBOOT = M.REBOOT_SHUTDOWN_ACTION_REBOOT
REBOOT_ACTION_POWER_ON = M.REBOOT_SHUTDOWN_ACTION_POWER_ON
"""REBOOT_SHUTDOWN_ACTION: POWER_ON on a powered component is ACCEPTED and does nothing."""


@dataclass(frozen=True)
class Command:
    """A command from either COMMAND_LONG or COMMAND_INT, with seven float parameters.

    COMMAND_INT's x and y become params 5 and 6 and z param 7; none of the commands we
    implement uses them as positions.
    """

    command: int
    params: tuple[float, float, float, float, float, float, float]
    source_system: int
    source_component: int
    target_system: int
    target_component: int


def from_command_long(msg: Any) -> Command:
    return Command(
        command=int(msg.command),
        params=(msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7),
        source_system=msg.get_srcSystem(),
        source_component=msg.get_srcComponent(),
        target_system=int(msg.target_system),
        target_component=int(msg.target_component),
    )


def from_command_int(msg: Any) -> Command:
    return Command(
        command=int(msg.command),
        params=(msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z),
        source_system=msg.get_srcSystem(),
        source_component=msg.get_srcComponent(),
        target_system=int(msg.target_system),
        target_component=int(msg.target_component),
    )


def addressed_to_us(
    target_system: int, target_component: int, system_id: int, component_id: int
) -> bool:
    """A message is ours when each target is our id or 0 (broadcast)."""
    return target_system in (0, system_id) and target_component in (0, component_id)


def whole_number(value: float) -> int | None:
    """``value`` as an int when it is a finite whole number (a float-encoded id), else None."""
    if not math.isfinite(value) or value != math.floor(value):
        return None
    return int(value)


class CommandLink(Protocol):
    """What the handler needs from the connection a command arrived on."""

    def knows_stream(self, msg_id: int) -> bool:
        """True for the ids this link streams periodically."""
        ...

    def set_stream_interval(self, msg_id: int, interval_s: float | None) -> None:
        """Set a stream's interval in s; None stops it."""
        ...

    def reset_stream_interval(self, msg_id: int) -> None:
        """Back to the configured default rate."""
        ...

    def stream_interval_us(self, msg_id: int) -> int:
        """As MESSAGE_INTERVAL reports it: -1 stopped, 0 not available, else us."""
        ...

    def build_once(self, msg_id: int) -> tuple[int, Any | None]:
        """(MAV_RESULT, message) for a one-shot request of ``msg_id``; message None unless
        the result is ACCEPTED."""
        ...


@dataclass(frozen=True)
class CommandOutcome:
    """What to answer: the COMMAND_ACK result, messages to send after it, and whether the
    pipeline must reset the estimator."""

    result: int
    replies: tuple[Any, ...] = ()
    reset_estimator: bool = False


def handle_command(cmd: Command, link: CommandLink, component_id: int) -> CommandOutcome:
    """Decide the outcome of ``cmd`` (already checked to be addressed to us)."""
    if cmd.command == MAV_CMD_SET_MESSAGE_INTERVAL:
        return _set_message_interval(cmd, link)
    if cmd.command == MAV_CMD_GET_MESSAGE_INTERVAL:
        return _get_message_interval(cmd, link)
    if cmd.command == MAV_CMD_REQUEST_MESSAGE:
        return _request_message(cmd, link)
    if cmd.command == MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
        return _request_capabilities(cmd, link)
    if cmd.command == MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
        return _reboot(cmd, component_id)
    return CommandOutcome(MAV_RESULT_UNSUPPORTED)


def _set_message_interval(cmd: Command, link: CommandLink) -> CommandOutcome:
    msg_id = whole_number(cmd.params[0])
    if msg_id is None or not link.knows_stream(msg_id):
        return CommandOutcome(MAV_RESULT_DENIED)
    interval_us = cmd.params[1]
    if not math.isfinite(interval_us) or (interval_us < 0 and interval_us != -1):
        return CommandOutcome(MAV_RESULT_DENIED)
    if interval_us == 0:
        link.reset_stream_interval(msg_id)
    elif interval_us == -1:
        link.set_stream_interval(msg_id, None)
    else:
        link.set_stream_interval(msg_id, interval_us * 1e-6)
    return CommandOutcome(MAV_RESULT_ACCEPTED)


def _get_message_interval(cmd: Command, link: CommandLink) -> CommandOutcome:
    msg_id = whole_number(cmd.params[0])
    if msg_id is None or not (0 <= msg_id <= 0xFFFF):
        return CommandOutcome(MAV_RESULT_DENIED)
    reply = status_messages.message_interval(msg_id, link.stream_interval_us(msg_id))
    return CommandOutcome(MAV_RESULT_ACCEPTED, (reply,))


def _request_message(cmd: Command, link: CommandLink) -> CommandOutcome:
    msg_id = whole_number(cmd.params[0])
    if msg_id is None:
        return CommandOutcome(MAV_RESULT_DENIED)
    if msg_id == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
        # param2 names the message whose interval is wanted (MESSAGE_INTERVAL's description).
        return _get_message_interval(
            Command(
                MAV_CMD_GET_MESSAGE_INTERVAL,
                (cmd.params[1], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                cmd.source_system,
                cmd.source_component,
                cmd.target_system,
                cmd.target_component,
            ),
            link,
        )
    result, message = link.build_once(msg_id)
    if result != MAV_RESULT_ACCEPTED or message is None:
        return CommandOutcome(result if result != MAV_RESULT_ACCEPTED else MAV_RESULT_FAILED)
    return CommandOutcome(MAV_RESULT_ACCEPTED, (message,))


def _request_capabilities(cmd: Command, link: CommandLink) -> CommandOutcome:
    flag = whole_number(cmd.params[0])
    if flag == 0:
        return CommandOutcome(MAV_RESULT_ACCEPTED)
    if flag != 1:
        return CommandOutcome(MAV_RESULT_DENIED)
    result, message = link.build_once(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    if result != MAV_RESULT_ACCEPTED or message is None:
        return CommandOutcome(result if result != MAV_RESULT_ACCEPTED else MAV_RESULT_FAILED)
    return CommandOutcome(MAV_RESULT_ACCEPTED, (message,))


def _reboot(cmd: Command, component_id: int) -> CommandOutcome:
    """PREFLIGHT_REBOOT_SHUTDOWN: "reboot" resets the estimator (the bridge keeps running).

    param1 is the action for the autopilot, which is what this component presents as; when it
    is NONE, param3 applies if param4 names this component or all (0). param2 (companion
    computer) does not concern us. Shutdown and bootloader/mass-storage reboots are valid
    requests we cannot honour: DENIED.
    """
    action = whole_number(cmd.params[0])
    if action == REBOOT_ACTION_NONE:
        component_action = whole_number(cmd.params[2])
        target = whole_number(cmd.params[3])
        if component_action not in (None, REBOOT_ACTION_NONE) and target in (0, component_id):
            action = component_action
    if action in (REBOOT_ACTION_NONE, REBOOT_ACTION_POWER_ON):
        return CommandOutcome(MAV_RESULT_ACCEPTED)
    if action == REBOOT_ACTION_REBOOT:
        return CommandOutcome(MAV_RESULT_ACCEPTED, reset_estimator=True)
    return CommandOutcome(MAV_RESULT_DENIED)
