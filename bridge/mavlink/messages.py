"""Building MAVLink messages (common.xml, MAVLink 2) from the bridge's records.

Pure functions: records in, pymavlink message objects out; no sockets. The streams sent with
every sample also have a ``*_fields`` form (their values in wire order, ``bridge.mavlink.wire``),
from which the object is made. Units follow common.xml:
SCALED_IMU in mG, mrad/s and mgauss (int16, saturated); HIGHRES_IMU in SI floats with the field
in gauss; temperatures in cdegC for the integer messages, where 0 means "not provided" (a real
0 degC is sent as 1). Timestamps are bridge time: ``time_boot_ms``/``time_usec`` since bridge
start.

A builder never raises on a value that reaches it, so no estimate or sample can stop the
stream: a float field gets NaN (MAVLink's "unknown") for NaN, an infinity or a value beyond
float32's range (which would make pymavlink's packing raise OverflowError); integer fields
saturate; a time that cannot be one is 0 ("unknown").
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from bridge import quaternion as quat
from bridge.mavlink import wire
from bridge.records import STANDARD_GRAVITY_MPS2, Estimate, ImuSample

INT16_MIN, INT16_MAX = -32768, 32767
UINT16_MAX = 65535
UINT64_MAX = (1 << 64) - 1
FLOAT32_MAX = 3.4028234663852886e38
"""The largest finite float32: anything larger packs as an OverflowError."""
M = mavlink2
HIGHRES_ACC = M.HIGHRES_IMU_UPDATED_XACC | M.HIGHRES_IMU_UPDATED_YACC | M.HIGHRES_IMU_UPDATED_ZACC
HIGHRES_GYRO = (
    M.HIGHRES_IMU_UPDATED_XGYRO | M.HIGHRES_IMU_UPDATED_YGYRO | M.HIGHRES_IMU_UPDATED_ZGYRO
)
HIGHRES_MAG = M.HIGHRES_IMU_UPDATED_XMAG | M.HIGHRES_IMU_UPDATED_YMAG | M.HIGHRES_IMU_UPDATED_ZMAG
HIGHRES_TEMPERATURE = M.HIGHRES_IMU_UPDATED_TEMPERATURE
MAV_FRAME_LOCAL_NED = M.MAV_FRAME_LOCAL_NED
MAV_FRAME_BODY_FRD = M.MAV_FRAME_BODY_FRD
MAV_ESTIMATOR_TYPE_UNKNOWN = M.MAV_ESTIMATOR_TYPE_UNKNOWN
MAV_ESTIMATOR_TYPE_NAIVE = M.MAV_ESTIMATOR_TYPE_NAIVE
ODOMETRY_QUALITY_UNKNOWN = 0
"""ODOMETRY.quality: 0 is "unknown/unset" (-1 would claim the odometry has failed)."""
COVARIANCE_TRIANGLE_LENGTH = 21
"""The upper-right triangle (diagonal included) of a 6x6 covariance matrix."""

MG_PER_MPS2 = 1000.0 / STANDARD_GRAVITY_MPS2
MGAUSS_PER_UT = 10.0
"""1 gauss = 100 uT, so 1 mgauss = 0.1 uT."""
GAUSS_PER_UT = 0.01


def f32(value: float) -> float:
    """``value`` as a MAVLink float field can carry it: NaN when it is NaN, infinite or beyond
    float32's range (so the message always packs), else the value itself."""
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        return math.nan
    if -FLOAT32_MAX <= x <= FLOAT32_MAX:  # False for NaN and the infinities too
        return x
    return math.nan


def _first(values: np.ndarray | Sequence[float], count: int) -> Sequence[float]:
    """The first ``count`` values as Python numbers: one ``tolist`` instead of a NumPy scalar
    per element, which costs more than the field it fills (the builders run per message)."""
    if isinstance(values, np.ndarray):
        return values[:count].tolist()
    return values[:count]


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
    ms = time_s * 1000.0
    if not math.isfinite(ms):
        return 0
    return max(0, round(ms)) & 0xFFFFFFFF


def time_usec(time_s: float) -> int:
    """Seconds since bridge start -> uint64 microseconds (saturated); 0 if unknown."""
    us = time_s * 1e6
    if not math.isfinite(us):
        return 0
    return min(UINT64_MAX, max(0, round(us)))


def temperature_cdegc(temperature_c: float) -> int:
    """degC -> int16 cdegC as RAW_IMU/SCALED_IMU want it: 0 = not provided, so 0 degC -> 1."""
    if math.isnan(temperature_c):
        return 0
    value = saturate_int16(temperature_c * 100.0)
    return 1 if value == 0 else value


def raw_imu_fields(sample: ImuSample) -> tuple[int, ...] | None:
    """RAW_IMU's fields in wire order: the counts exactly as the device sent them (MPU axes;
    magnetometer in AK8963 axes), or None when the sample carries no raw record."""
    raw = sample.raw
    if raw is None:
        return None
    ax, ay, az = raw.accel
    gx, gy, gz = raw.gyro
    mx, my, mz = raw.mag
    s = saturate_int16
    return (
        time_usec(sample.time_s),
        s(ax),
        s(ay),
        s(az),
        s(gx),
        s(gy),
        s(gz),
        s(mx),
        s(my),
        s(mz),
        0,  # id: the first IMU
        temperature_cdegc(sample.temperature_c),
    )


def raw_imu(sample: ImuSample) -> mavlink2.MAVLink_raw_imu_message | None:
    """RAW_IMU (``raw_imu_fields``), or None when the sample carries no raw record."""
    fields = raw_imu_fields(sample)
    return None if fields is None else wire.message(mavlink2.MAVLink_raw_imu_message, fields)


def _vec3(values: np.ndarray | Sequence[float] | None) -> tuple[float, float, float]:
    if values is None:
        return (0.0, 0.0, 0.0)
    a, b, c = _first(values, 3)
    return (f32(a), f32(b), f32(c))


def _floats3(values: np.ndarray | Sequence[float] | None) -> tuple[float, float, float]:
    """Three values as floats, infinities and huge values kept (an int16 field saturates)."""
    if values is None:
        return (0.0, 0.0, 0.0)
    a, b, c = _first(values, 3)
    return (float(a), float(b), float(c))


def scaled_imu_fields(sample: ImuSample, mag_ut: np.ndarray | None) -> tuple[int, ...]:
    """SCALED_IMU's fields in wire order: calibrated body-frame values in mG, mrad/s and
    mgauss.

    ``mag_ut`` is the latest magnetometer reading (held between fresh ones), None if never.
    """
    ax, ay, az = _floats3(sample.accel_mps2)
    gx, gy, gz = _floats3(sample.gyro_rads)
    mx, my, mz = _floats3(mag_ut)
    s = saturate_int16
    return (
        time_boot_ms(sample.time_s),
        s(ax * MG_PER_MPS2),
        s(ay * MG_PER_MPS2),
        s(az * MG_PER_MPS2),
        s(gx * 1000.0),
        s(gy * 1000.0),
        s(gz * 1000.0),
        s(mx * MGAUSS_PER_UT),
        s(my * MGAUSS_PER_UT),
        s(mz * MGAUSS_PER_UT),
        temperature_cdegc(sample.temperature_c),
    )


def scaled_imu(sample: ImuSample, mag_ut: np.ndarray | None) -> mavlink2.MAVLink_scaled_imu_message:
    """SCALED_IMU (``scaled_imu_fields``)."""
    return wire.message(mavlink2.MAVLink_scaled_imu_message, scaled_imu_fields(sample, mag_ut))


def highres_imu_fields(
    sample: ImuSample, mag_ut: np.ndarray | None, mag_updated: bool
) -> tuple[float | int, ...]:
    """HIGHRES_IMU's fields in wire order: SI floats, field in gauss; ``fields_updated`` says
    what is new.

    ``mag_updated``: a fresh magnetometer reading arrived since this link's previous
    HIGHRES_IMU. There is no barometer: the pressure fields are 0 and never flagged.
    """
    updated = HIGHRES_ACC | HIGHRES_GYRO
    if mag_updated and mag_ut is not None:
        updated |= HIGHRES_MAG
    temperature = f32(sample.temperature_c)
    if temperature == temperature:  # not NaN
        updated |= HIGHRES_TEMPERATURE
    else:
        temperature = 0.0
    mx, my, mz = _vec3(mag_ut)
    return (
        time_usec(sample.time_s),
        *_vec3(sample.accel_mps2),
        *_vec3(sample.gyro_rads),
        f32(mx * GAUSS_PER_UT),
        f32(my * GAUSS_PER_UT),
        f32(mz * GAUSS_PER_UT),
        0.0,  # abs_pressure
        0.0,  # diff_pressure
        0.0,  # pressure_alt
        temperature,
        updated,
        0,  # id: the first IMU
    )


def highres_imu(
    sample: ImuSample, mag_ut: np.ndarray | None, mag_updated: bool
) -> mavlink2.MAVLink_highres_imu_message:
    """HIGHRES_IMU (``highres_imu_fields``)."""
    fields = highres_imu_fields(sample, mag_ut, mag_updated)
    return wire.message(mavlink2.MAVLink_highres_imu_message, fields)


def attitude_fields(time_s: float, estimate: Estimate) -> tuple[float | int, ...]:
    """ATTITUDE's fields in wire order: roll, pitch, yaw (rad) and body rates (rad/s)."""
    return (time_boot_ms(time_s), *_vec3(estimate.euler_rad), *_vec3(estimate.rates_rads))


def attitude(time_s: float, estimate: Estimate) -> mavlink2.MAVLink_attitude_message:
    """ATTITUDE (``attitude_fields``)."""
    return wire.message(mavlink2.MAVLink_attitude_message, attitude_fields(time_s, estimate))


def attitude_quaternion_fields(time_s: float, estimate: Estimate) -> tuple[float | int, ...]:
    """ATTITUDE_QUATERNION's fields in wire order, ``repr_offset_q`` flattened: q1..q4 = w, x,
    y, z; repr_offset_q all zero ("not supported")."""
    w, x, y, z = _first(estimate.quaternion, 4)
    return (
        time_boot_ms(time_s),
        f32(w),
        f32(x),
        f32(y),
        f32(z),
        *_vec3(estimate.rates_rads),
        0.0,
        0.0,
        0.0,
        0.0,
    )


def attitude_quaternion(
    time_s: float, estimate: Estimate
) -> mavlink2.MAVLink_attitude_quaternion_message:
    """ATTITUDE_QUATERNION (``attitude_quaternion_fields``)."""
    fields = attitude_quaternion_fields(time_s, estimate)
    return wire.message(mavlink2.MAVLink_attitude_quaternion_message, fields)


def local_position_ned_fields(time_s: float, estimate: Estimate) -> tuple[float | int, ...]:
    """LOCAL_POSITION_NED's fields in wire order: position (m) and velocity (m/s) in NED."""
    return (time_boot_ms(time_s), *_vec3(estimate.position_m), *_vec3(estimate.velocity_mps))


def local_position_ned(
    time_s: float, estimate: Estimate
) -> mavlink2.MAVLink_local_position_ned_message:
    """LOCAL_POSITION_NED (``local_position_ned_fields``)."""
    fields = local_position_ned_fields(time_s, estimate)
    return wire.message(mavlink2.MAVLink_local_position_ned_message, fields)


def covariance_triangle(matrix: np.ndarray) -> list[float]:
    """The row-major upper-right triangle of a 6x6 matrix, diagonal included: (0,0)..(0,5),
    (1,1)..(1,5), ..., (5,5) -- the 21 values ODOMETRY's covariance fields carry."""
    m = np.asarray(matrix, dtype=float)
    if m.shape != (6, 6):
        raise ValueError(f"a 6x6 covariance matrix was expected, got shape {m.shape}")
    rows = m.tolist()
    return [f32(rows[i][j]) for i in range(6) for j in range(i, 6)]


def _covariance3(cov: np.ndarray | None, what: str) -> np.ndarray | None:
    if cov is None:
        return None
    m = np.asarray(cov, dtype=float)
    if m.shape != (3, 3):
        raise ValueError(f"Estimate.{what} must be 3x3 or None, got shape {m.shape}")
    return m


def odometry_estimator_type(estimate: Estimate) -> int:
    """ODOMETRY.estimator_type for ``estimate``.

    MAV_ESTIMATOR_TYPE has no entry for an inertial-only (IMU and compass) estimator. NAIVE is
    "an estimator without any real covariance feedback": exactly an estimate with no covariance
    at all. An estimator that has covariances (the EKF, the report's Kalman filters) is not
    naive, and every other entry is wrong for it: VISION, VIO, GPS, GPS_INS, MOCAP and LIDAR
    name aiding sensors the bridge does not have, and AUTOPILOT means the vehicle's own flight
    estimator, which the bridge is not (it may run beside one). So those are UNKNOWN.
    """
    covariances = (
        estimate.attitude_covariance,
        estimate.velocity_covariance,
        estimate.position_covariance,
    )
    if all(c is None for c in covariances):
        return MAV_ESTIMATOR_TYPE_NAIVE
    return MAV_ESTIMATOR_TYPE_UNKNOWN


def odometry(
    time_s: float, estimate: Estimate, reset_counter: int
) -> mavlink2.MAVLink_odometry_message:
    """ODOMETRY: pose in MAV_FRAME_LOCAL_NED, twist in MAV_FRAME_BODY_FRD, with covariances.

    Pose: NED position (m) and the attitude quaternion (w, x, y, z, body FRD -> NED). Its
    covariance states are (x, y, z, roll, pitch, yaw); the orientation part uses fixed axes of
    the pose frame, as ROS REP 147 (which ODOMETRY follows) does, so the estimator's attitude
    covariance -- small rotations about N, E and D -- goes in as it is. Twist: the NED velocity
    rotated into the body frame (v_body = R^T v_ned, R = body -> NED) with its covariance
    rotated alike (R^T C R), and the body rates. Elements we do not know are NaN: the rate
    variances, the position-attitude and velocity-rate cross terms, and every element of a
    block the estimator has no covariance for; when the position (resp. velocity) covariance is
    missing, element 0 is NaN, which marks the whole array unknown. ``reset_counter`` is sent
    modulo 256 (uint8; receivers look for a change).
    """
    q = np.asarray(estimate.quaternion[:4], dtype=float)
    with np.errstate(all="ignore"):  # a NaN or huge estimate gives NaN fields, not warnings
        r = quat.to_matrix(q)
        x, y, z = _vec3(estimate.position_m)
        v_ned = np.array(_vec3(estimate.velocity_mps))
        vx, vy, vz = (f32(v) for v in (r.T @ v_ned).tolist())
        p, qr, rr = _vec3(estimate.rates_rads)

        pose = np.full((6, 6), math.nan)
        position_cov = _covariance3(estimate.position_covariance, "position_covariance")
        attitude_cov = _covariance3(estimate.attitude_covariance, "attitude_covariance")
        if position_cov is not None:
            pose[:3, :3] = position_cov
        if attitude_cov is not None:
            pose[3:, 3:] = attitude_cov

        twist = np.full((6, 6), math.nan)
        velocity_cov = _covariance3(estimate.velocity_covariance, "velocity_covariance")
        if velocity_cov is not None:
            twist[:3, :3] = r.T @ velocity_cov @ r

    return mavlink2.MAVLink_odometry_message(
        time_usec=time_usec(time_s),
        frame_id=MAV_FRAME_LOCAL_NED,
        child_frame_id=MAV_FRAME_BODY_FRD,
        x=x,
        y=y,
        z=z,
        q=[f32(v) for v in q.tolist()],
        vx=vx,
        vy=vy,
        vz=vz,
        rollspeed=p,
        pitchspeed=qr,
        yawspeed=rr,
        pose_covariance=covariance_triangle(pose),
        velocity_covariance=covariance_triangle(twist),
        reset_counter=reset_counter & 0xFF,
        estimator_type=odometry_estimator_type(estimate),
        quality=ODOMETRY_QUALITY_UNKNOWN,
    )
