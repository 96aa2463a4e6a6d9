"""Building MAVLink messages (common.xml, MAVLink 2) from the bridge's records.

Pure functions: records in, pymavlink message objects out; no sockets. Units follow common.xml:
SCALED_IMU in mG, mrad/s and mgauss (int16, saturated); HIGHRES_IMU in SI floats with the field
in gauss; temperatures in cdegC for the integer messages, where 0 means "not provided" (a real
0 degC is sent as 1). Timestamps are bridge time: ``time_boot_ms``/``time_usec`` since bridge
start.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from bridge import __version__
from bridge.records import STANDARD_GRAVITY_MPS2, Estimate, ImuSample, LinkHealth

INT16_MIN, INT16_MAX = -32768, 32767
UINT16_MAX = 65535
STATUSTEXT_CHUNK_BYTES = 50
"""STATUSTEXT.text is char[50]; longer texts are split into chunks sharing one id."""
NAMED_VALUE_NAME_BYTES = 10
MAG_HEADING_NAME = "MAG_HDG"
"""NAMED_VALUE_FLOAT name of the tilt-compensated magnetic heading (rad)."""

MAV_TYPE_GENERIC = 0
MAV_AUTOPILOT_GENERIC = 0
MAV_STATE_BOOT = 1
MAV_STATE_ACTIVE = 4
MAV_STATE_CRITICAL = 5

SENSOR_3D_GYRO = 0x1
SENSOR_3D_ACCEL = 0x2
SENSOR_3D_MAG = 0x4
SENSOR_GEOFENCE = 0x100000
SENSOR_AHRS = 0x200000

HIGHRES_ACC = 1 | 2 | 4
HIGHRES_GYRO = 8 | 16 | 32
HIGHRES_MAG = 64 | 128 | 256
HIGHRES_TEMPERATURE = 4096

CAPABILITY_COMMAND_INT = 8
CAPABILITY_MAVLINK2 = 8192
FIRMWARE_VERSION_TYPE_DEV = 0
FIRMWARE_VERSION_TYPE_OFFICIAL = 255

MG_PER_MPS2 = 1000.0 / STANDARD_GRAVITY_MPS2
MGAUSS_PER_UT = 10.0
"""1 gauss = 100 uT, so 1 mgauss = 0.1 uT."""
GAUSS_PER_UT = 0.01


def saturate_int16(value: float) -> int:
    """Round to the nearest integer and clamp to int16; NaN becomes 0."""
    if math.isnan(value):
        return 0
    if value >= INT16_MAX:
        return INT16_MAX
    if value <= INT16_MIN:
        return INT16_MIN
    return round(value)


def time_boot_ms(time_s: float) -> int:
    """Seconds since bridge start -> uint32 milliseconds (wraps after 49.7 days); 0 if unknown."""
    if not math.isfinite(time_s):
        return 0
    return max(0, round(time_s * 1000.0)) & 0xFFFFFFFF


def time_usec(time_s: float) -> int:
    """Seconds since bridge start -> microseconds; 0 if unknown."""
    if not math.isfinite(time_s):
        return 0
    return max(0, round(time_s * 1e6))


def temperature_cdegc(temperature_c: float) -> int:
    """degC -> int16 cdegC as RAW_IMU/SCALED_IMU want it: 0 = not provided, so 0 degC -> 1."""
    if math.isnan(temperature_c):
        return 0
    value = saturate_int16(temperature_c * 100.0)
    return 1 if value == 0 else value


def heartbeat(health: LinkHealth | None) -> mavlink2.MAVLink_heartbeat_message:
    """HEARTBEAT: a generic component (QGC and MAVSDK accept it as a vehicle from component 1).

    ``health`` None means no health report yet: MAV_STATE_BOOT.
    """
    if health is None:
        state = MAV_STATE_BOOT
    elif not health.device_connected:
        state = MAV_STATE_CRITICAL
    else:
        state = MAV_STATE_ACTIVE
    return mavlink2.MAVLink_heartbeat_message(
        type=MAV_TYPE_GENERIC,
        autopilot=MAV_AUTOPILOT_GENERIC,
        base_mode=0,
        custom_mode=0,
        system_status=state,
        mavlink_version=3,
    )


def sensor_bits(health: LinkHealth | None) -> tuple[int, int, int]:
    """SYS_STATUS (present, enabled, health) bitmaps.

    The sensors cannot be healthy while the device link is down, whatever the flags say. The
    GEOFENCE health bit is always set (never present): MAVProxy reports a fence breach otherwise.
    """
    link = health if health is not None else LinkHealth()
    present = SENSOR_3D_GYRO | SENSOR_3D_ACCEL | SENSOR_AHRS
    if link.mag_present:
        present |= SENSOR_3D_MAG
    healthy = SENSOR_GEOFENCE
    if link.device_connected:
        if link.gyro_healthy:
            healthy |= SENSOR_3D_GYRO
        if link.accel_healthy:
            healthy |= SENSOR_3D_ACCEL
        if link.mag_present and link.mag_healthy:
            healthy |= SENSOR_3D_MAG
        if link.ahrs_healthy:
            healthy |= SENSOR_AHRS
    return present, present, healthy


def sys_status(health: LinkHealth | None) -> mavlink2.MAVLink_sys_status_message:
    """SYS_STATUS: sensor bits, no battery, device-link drop rate (c%) and error count."""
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
        errors_comm=min(max(int(link.errors_comm), 0), UINT16_MAX),
        errors_count1=0,
        errors_count2=0,
        errors_count3=0,
        errors_count4=0,
    )


def raw_imu(sample: ImuSample) -> mavlink2.MAVLink_raw_imu_message | None:
    """RAW_IMU: the counts exactly as the device sent them (MPU axes; magnetometer in AK8963
    axes), or None when the sample carries no raw record."""
    raw = sample.raw
    if raw is None:
        return None
    ax, ay, az = (saturate_int16(v) for v in raw.accel)
    gx, gy, gz = (saturate_int16(v) for v in raw.gyro)
    mx, my, mz = (saturate_int16(v) for v in raw.mag)
    return mavlink2.MAVLink_raw_imu_message(
        time_usec=time_usec(sample.time_s),
        xacc=ax,
        yacc=ay,
        zacc=az,
        xgyro=gx,
        ygyro=gy,
        zgyro=gz,
        xmag=mx,
        ymag=my,
        zmag=mz,
        id=0,
        temperature=temperature_cdegc(sample.temperature_c),
    )


def _vec3(values: np.ndarray | Sequence[float] | None) -> tuple[float, float, float]:
    if values is None:
        return (0.0, 0.0, 0.0)
    return (float(values[0]), float(values[1]), float(values[2]))


def scaled_imu(sample: ImuSample, mag_ut: np.ndarray | None) -> mavlink2.MAVLink_scaled_imu_message:
    """SCALED_IMU: calibrated body-frame values in mG, mrad/s and mgauss.

    ``mag_ut`` is the latest magnetometer reading (held between fresh ones), None if never.
    """
    ax, ay, az = (saturate_int16(v * MG_PER_MPS2) for v in _vec3(sample.accel_mps2))
    gx, gy, gz = (saturate_int16(v * 1000.0) for v in _vec3(sample.gyro_rads))
    mx, my, mz = (saturate_int16(v * MGAUSS_PER_UT) for v in _vec3(mag_ut))
    return mavlink2.MAVLink_scaled_imu_message(
        time_boot_ms=time_boot_ms(sample.time_s),
        xacc=ax,
        yacc=ay,
        zacc=az,
        xgyro=gx,
        ygyro=gy,
        zgyro=gz,
        xmag=mx,
        ymag=my,
        zmag=mz,
        temperature=temperature_cdegc(sample.temperature_c),
    )


def highres_imu(
    sample: ImuSample, mag_ut: np.ndarray | None, mag_updated: bool
) -> mavlink2.MAVLink_highres_imu_message:
    """HIGHRES_IMU: SI floats, field in gauss; ``fields_updated`` says what is new.

    ``mag_updated``: a fresh magnetometer reading arrived since this link's previous
    HIGHRES_IMU. There is no barometer: the pressure fields are 0 and never flagged.
    """
    updated = HIGHRES_ACC | HIGHRES_GYRO
    if mag_updated and mag_ut is not None:
        updated |= HIGHRES_MAG
    temperature = 0.0
    if not math.isnan(sample.temperature_c):
        temperature = float(sample.temperature_c)
        updated |= HIGHRES_TEMPERATURE
    ax, ay, az = _vec3(sample.accel_mps2)
    gx, gy, gz = _vec3(sample.gyro_rads)
    mx, my, mz = (v * GAUSS_PER_UT for v in _vec3(mag_ut))
    return mavlink2.MAVLink_highres_imu_message(
        time_usec=time_usec(sample.time_s),
        xacc=ax,
        yacc=ay,
        zacc=az,
        xgyro=gx,
        ygyro=gy,
        zgyro=gz,
        xmag=mx,
        ymag=my,
        zmag=mz,
        abs_pressure=0.0,
        diff_pressure=0.0,
        pressure_alt=0.0,
        temperature=temperature,
        fields_updated=updated,
        id=0,
    )


def attitude(time_s: float, estimate: Estimate) -> mavlink2.MAVLink_attitude_message:
    """ATTITUDE: roll, pitch, yaw (rad) and body rates (rad/s)."""
    roll, pitch, yaw = _vec3(estimate.euler_rad)
    p, q, r = _vec3(estimate.rates_rads)
    return mavlink2.MAVLink_attitude_message(
        time_boot_ms=time_boot_ms(time_s),
        roll=roll,
        pitch=pitch,
        yaw=yaw,
        rollspeed=p,
        pitchspeed=q,
        yawspeed=r,
    )


def attitude_quaternion(
    time_s: float, estimate: Estimate
) -> mavlink2.MAVLink_attitude_quaternion_message:
    """ATTITUDE_QUATERNION: q1..q4 = w, x, y, z; repr_offset_q all zero ("not supported")."""
    w, x, y, z = (float(v) for v in estimate.quaternion[:4])
    p, q, r = _vec3(estimate.rates_rads)
    return mavlink2.MAVLink_attitude_quaternion_message(
        time_boot_ms=time_boot_ms(time_s),
        q1=w,
        q2=x,
        q3=y,
        q4=z,
        rollspeed=p,
        pitchspeed=q,
        yawspeed=r,
        repr_offset_q=[0.0, 0.0, 0.0, 0.0],
    )


def local_position_ned(
    time_s: float, estimate: Estimate
) -> mavlink2.MAVLink_local_position_ned_message:
    """LOCAL_POSITION_NED: position (m) and velocity (m/s) in NED."""
    x, y, z = _vec3(estimate.position_m)
    vx, vy, vz = _vec3(estimate.velocity_mps)
    return mavlink2.MAVLink_local_position_ned_message(
        time_boot_ms=time_boot_ms(time_s), x=x, y=y, z=z, vx=vx, vy=vy, vz=vz
    )


def named_value_float(
    time_s: float, name: str, value: float
) -> mavlink2.MAVLink_named_value_float_message:
    """NAMED_VALUE_FLOAT; ``name`` is ASCII, at most 10 characters."""
    encoded = name.encode("ascii")
    if len(encoded) > NAMED_VALUE_NAME_BYTES:
        raise ValueError(f"NAMED_VALUE_FLOAT name {name!r} is longer than 10 characters")
    return mavlink2.MAVLink_named_value_float_message(
        time_boot_ms=time_boot_ms(time_s), name=encoded, value=float(value)
    )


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
    release = FIRMWARE_VERSION_TYPE_DEV if "dev" in version else FIRMWARE_VERSION_TYPE_OFFICIAL
    return (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8) | release


def autopilot_version() -> mavlink2.MAVLink_autopilot_version_message:
    """AUTOPILOT_VERSION: MAVLink 2 and COMMAND_INT capable, the bridge's version, no ids."""
    zeros8 = [0] * 8
    return mavlink2.MAVLink_autopilot_version_message(
        capabilities=CAPABILITY_MAVLINK2 | CAPABILITY_COMMAND_INT,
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
