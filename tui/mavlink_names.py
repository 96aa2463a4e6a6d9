"""MAVLink enum values as the words the screens show (common.xml names without their prefix).

The names come from pymavlink's dialect tables, so a value the dialect does not know shows as
"ENUM value" instead of failing.
"""

from __future__ import annotations

from bridge.mavlink import mavutil

SEVERITY_ERROR = 3
SEVERITY_WARNING = 4
SEVERITY_INFO = 6
"""MAV_SEVERITY values the client logs its own notes at."""


def _enum_name(enum: str, value: int, prefix: str) -> str:
    entry = mavutil.mavlink.enums.get(enum, {}).get(int(value))
    if entry is None or entry.name.endswith("_ENUM_END"):
        return f"{enum} {int(value)}"
    return entry.name.removeprefix(prefix)


def severity_name(severity: int) -> str:
    """MAV_SEVERITY 0..7 as a word (EMERGENCY .. DEBUG)."""
    return _enum_name("MAV_SEVERITY", severity, "MAV_SEVERITY_")


def result_name(result: int) -> str:
    """MAV_RESULT as a word (ACCEPTED, DENIED, ...)."""
    return _enum_name("MAV_RESULT", result, "MAV_RESULT_")


def mav_state_name(state: int) -> str:
    """MAV_STATE (HEARTBEAT.system_status) as a word (BOOT, ACTIVE, CRITICAL, ...)."""
    return _enum_name("MAV_STATE", state, "MAV_STATE_")


def command_name(command: int) -> str:
    """MAV_CMD as its common.xml name without the prefix (PREFLIGHT_REBOOT_SHUTDOWN)."""
    return _enum_name("MAV_CMD", command, "MAV_CMD_")
