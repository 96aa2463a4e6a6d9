"""Building the MAVLink status, identity and reply messages (common.xml, MAVLink 2).

HEARTBEAT and SYS_STATUS from the link health, named values (the MAG_HDG heading and the
EST_FLAGS estimator flags), STATUSTEXT (split into chunks), and the replies to commands:
COMMAND_ACK, MESSAGE_INTERVAL, PING and AUTOPILOT_VERSION. Pure functions, no sockets; the
sensor and estimate messages are in ``bridge.mavlink.messages``.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from bridge import __version__
from bridge.mavlink.messages import UINT16_MAX, f32, time_boot_ms
from bridge.records import Estimate, LinkHealth

STATUSTEXT_CHUNK_BYTES = 50
"""STATUSTEXT.text is char[50]; longer texts are split into chunks sharing one id."""
NAMED_VALUE_NAME_BYTES = 10
MAG_HEADING_NAME = "MAG_HDG"
"""NAMED_VALUE_FLOAT name of the tilt-compensated magnetic heading (rad)."""
ESTIMATOR_FLAGS_NAME = "EST_FLAGS"
"""NAMED_VALUE_INT name of the estimator's state bits (``bridge.records.EstimatorFlags``:
INITIALISED 0x01, HEADING_FROM_MAG 0x02, AT_REST 0x04, MAG_DISTURBED 0x08, YAW_RELATIVE 0x10)."""
M = mavlink2
SENSORS_PRESENT = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_AHRS
)
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
)
"""AUTOPILOT_VERSION.capabilities. PARAM_ENCODE_C_CAST: a PARAM_VALUE's float is the value
itself (every parameter goes out as REAL32, see ``bridge.mavlink.params``)."""


def system_state(health: LinkHealth | None, calibrating: bool = False) -> int:
    """HEARTBEAT.system_status: CRITICAL while the device link is down or its gyro or
    accelerometer unusable (a frozen device clock, samples that are not finite), CALIBRATING
    while a calibration runs, BOOT before the first health report, else ACTIVE."""
    if health is not None and not (
        health.device_connected and health.gyro_healthy and health.accel_healthy
    ):
        return int(M.MAV_STATE_CRITICAL)
    if calibrating:
        return int(M.MAV_STATE_CALIBRATING)
    if health is None:
        return int(M.MAV_STATE_BOOT)
    return int(M.MAV_STATE_ACTIVE)


def heartbeat(
    health: LinkHealth | None, calibrating: bool = False
) -> mavlink2.MAVLink_heartbeat_message:
    """HEARTBEAT: a generic component (QGC and MAVSDK accept it as a vehicle from component 1).

    MAV_AUTOPILOT_GENERIC on purpose: with ARDUPILOTMEGA, QGroundControl and MAVProxy expect
    ArduPilot's whole parameter set. ``system_status`` from ``system_state``.
    """
    return mavlink2.MAVLink_heartbeat_message(
        type=M.MAV_TYPE_GENERIC,
        autopilot=M.MAV_AUTOPILOT_GENERIC,
        base_mode=0,
        custom_mode=0,
        system_status=system_state(health, calibrating),
        mavlink_version=3,
    )


def sensor_bits(health: LinkHealth | None) -> tuple[int, int, int]:
    """SYS_STATUS (present, enabled, health) bitmaps.

    Present and enabled name only what is there: gyro, accel and AHRS always, the compass when
    the device has one, LOGGING while a recorder runs. The sensors cannot be healthy while the
    device link is down, whatever the flags say.

    Health is a subset of present: no bit claims a sensor the bridge does not have. GEOFENCE
    in particular is clear in all three (the bridge has no fence). ArduPilot sets the GEOFENCE
    health bit on vehicles without a fence, and MAVProxy 1.8.75's fence module (loaded by
    default, ``mavproxy_fence.py`` ``handle_sys_status``) ignores the present bit and starts
    from "healthy", so it says "fence breach" once at the first SYS_STATUS from the bridge;
    that is MAVProxy's assumption, not a fault (``module unload fence`` silences it).
    """
    link = health if health is not None else LinkHealth()
    present = SENSORS_PRESENT
    if link.mag_present:
        present |= M.MAV_SYS_STATUS_SENSOR_3D_MAG
    if link.logging_present:
        present |= M.MAV_SYS_STATUS_LOGGING
    healthy = 0
    if link.logging_present and link.logging_healthy:
        healthy |= M.MAV_SYS_STATUS_LOGGING
    if link.device_connected:
        if link.gyro_healthy:
            healthy |= M.MAV_SYS_STATUS_SENSOR_3D_GYRO
        if link.accel_healthy:
            healthy |= M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
        if link.mag_present and link.mag_healthy:
            healthy |= M.MAV_SYS_STATUS_SENSOR_3D_MAG
        if link.ahrs_healthy:
            healthy |= M.MAV_SYS_STATUS_AHRS
    return present, present, healthy & present


def _count(value: int) -> int:
    """A SYS_STATUS uint16 counter: saturates at 65535, never negative."""
    return min(max(int(value), 0), UINT16_MAX)


def sys_status(health: LinkHealth | None) -> mavlink2.MAVLink_sys_status_message:
    """SYS_STATUS: sensor bits, no battery, the device link's drop rate (c%) and counters.

    ``errors_comm`` corrupt device frames; ``errors_count1`` device samples lost to sequence
    gaps; ``errors_count2`` device link interruptions (disconnects, silent periods);
    ``errors_count3`` device restarts; ``errors_count4`` MAVLink packets rejected. All since
    start, saturating at 65535 (see ``LinkHealth``).
    """
    link = health if health is not None else LinkHealth()
    present, enabled, healthy = sensor_bits(health)
    return mavlink2.MAVLink_sys_status_message(
        onboard_control_sensors_present=present,
        onboard_control_sensors_enabled=enabled,
        onboard_control_sensors_health=healthy,
        load=0,
        voltage_battery=UINT16_MAX,
        current_battery=-1,
        battery_remaining=-1,
        drop_rate_comm=min(max(int(link.drop_rate_comm), 0), 10000),
        errors_comm=_count(link.errors_comm),
        errors_count1=_count(link.samples_lost),
        errors_count2=_count(link.link_interruptions),
        errors_count3=_count(link.device_restarts),
        errors_count4=_count(link.mavlink_rejected),
    )


def _value_name(kind: str, name: str) -> bytes:
    encoded = name.encode("ascii")
    if len(encoded) > NAMED_VALUE_NAME_BYTES:
        raise ValueError(f"{kind} name {name!r} is longer than 10 characters")
    return encoded


def named_value_float(
    time_s: float, name: str, value: float
) -> mavlink2.MAVLink_named_value_float_message:
    """NAMED_VALUE_FLOAT; ``name`` is ASCII, at most 10 characters."""
    return mavlink2.MAVLink_named_value_float_message(
        time_boot_ms=time_boot_ms(time_s),
        name=_value_name("NAMED_VALUE_FLOAT", name),
        value=f32(value),  # NaN for a value float32 cannot carry, so it always packs
    )


def named_value_int(
    time_s: float, name: str, value: int
) -> mavlink2.MAVLink_named_value_int_message:
    """NAMED_VALUE_INT; ``name`` is ASCII, at most 10 characters; ``value`` an int32."""
    return mavlink2.MAVLink_named_value_int_message(
        time_boot_ms=time_boot_ms(time_s), name=_value_name("NAMED_VALUE_INT", name), value=value
    )


def estimator_flags(time_s: float, estimate: Estimate) -> mavlink2.MAVLink_named_value_int_message:
    """The estimator's flags as NAMED_VALUE_INT "EST_FLAGS" (see ``ESTIMATOR_FLAGS_NAME``)."""
    return named_value_int(time_s, ESTIMATOR_FLAGS_NAME, int(estimate.flags))


def split_statustext(text: str) -> list[bytes]:
    """UTF-8 ``text`` in chunks of at most 50 bytes, never splitting a character.

    When a long text fills its last chunk exactly, an empty chunk follows: a receiver only knows
    a chunk is the last one when it contains a NUL.
    """
    data = text.encode("utf-8")
    if len(data) <= STATUSTEXT_CHUNK_BYTES:
        return [data]
    chunks: list[bytes] = []
    start = 0
    while start < len(data):
        end = min(start + STATUSTEXT_CHUNK_BYTES, len(data))
        # Back off to a character boundary (UTF-8 continuation bytes are 0b10xxxxxx).
        while end < len(data) and end > start and (data[end] & 0xC0) == 0x80:
            end -= 1
        chunks.append(data[start:end])
        start = end
    if len(chunks[-1]) == STATUSTEXT_CHUNK_BYTES:
        chunks.append(b"")
    return chunks


def statustext(severity: int, text: str, text_id: int) -> list[mavlink2.MAVLink_statustext_message]:
    """STATUSTEXT message(s) for ``text``. ``text_id`` (1..65535) ties the chunks of a long
    text together; a text that fits in one message is sent with id 0 ("the only chunk")."""
    if not (0 <= severity <= 7):
        raise ValueError(f"STATUSTEXT severity must be a MAV_SEVERITY 0..7, got {severity}")
    chunks = split_statustext(text)
    if len(chunks) == 1:
        return [mavlink2.MAVLink_statustext_message(severity, chunks[0], 0, 0)]
    if not (1 <= text_id <= UINT16_MAX):
        raise ValueError(f"STATUSTEXT id must be 1..65535 for a chunked text, got {text_id}")
    if len(chunks) > 256:
        raise ValueError(f"STATUSTEXT text too long for 256 chunks ({len(text)} characters)")
    return [
        mavlink2.MAVLink_statustext_message(severity, chunk, text_id, seq)
        for seq, chunk in enumerate(chunks)
    ]


def message_interval(msg_id: int, interval_us: int) -> mavlink2.MAVLink_message_interval_message:
    """MESSAGE_INTERVAL: -1 stopped, 0 not available, > 0 the interval in us."""
    return mavlink2.MAVLink_message_interval_message(message_id=msg_id, interval_us=interval_us)


def command_ack(
    command: int, result: int, target_system: int, target_component: int
) -> mavlink2.MAVLink_command_ack_message:
    """COMMAND_ACK addressed to the command's sender."""
    return mavlink2.MAVLink_command_ack_message(
        command=command,
        result=result,
        progress=0,
        result_param2=0,
        target_system=target_system,
        target_component=target_component,
    )


def ping_reply(
    request_time_usec: int, request_seq: int, sender_system: int, sender_component: int
) -> mavlink2.MAVLink_ping_message:
    """PING response: the request's own timestamp and sequence back, addressed to the pinger."""
    return mavlink2.MAVLink_ping_message(
        time_usec=request_time_usec,
        seq=request_seq,
        target_system=sender_system,
        target_component=sender_component,
    )


def software_version_word(version: str = __version__) -> int:
    """AUTOPILOT_VERSION.flight_sw_version: major, minor, patch, FIRMWARE_VERSION_TYPE bytes."""
    parts: list[int] = []
    for piece in version.split(".")[:3]:
        digits = ""
        for char in piece:
            if not char.isdigit():
                break
            digits += char
        parts.append(min(int(digits or "0"), 255))
    parts += [0] * (3 - len(parts))
    release = M.FIRMWARE_VERSION_TYPE_DEV if "dev" in version else M.FIRMWARE_VERSION_TYPE_OFFICIAL
    return (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8) | release


def autopilot_version() -> mavlink2.MAVLink_autopilot_version_message:
    """AUTOPILOT_VERSION: ``CAPABILITIES``, the bridge's version, no ids."""
    zeros8 = [0] * 8
    return mavlink2.MAVLink_autopilot_version_message(
        capabilities=CAPABILITIES,
        flight_sw_version=software_version_word(),
        middleware_sw_version=0,
        os_sw_version=0,
        board_version=0,
        flight_custom_version=zeros8,
        middleware_custom_version=zeros8,
        os_custom_version=zeros8,
        vendor_id=0,
        product_id=0,
        uid=0,
        uid2=[0] * 18,
    )
