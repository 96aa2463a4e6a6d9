"""No value that reaches a message builder stops the stream: every builder's message packs for
NaN, infinities and values beyond float32, and pymavlink's own parser reads it back with NaN in
float fields that could not carry the value and saturated integers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink import messages, status_messages
from bridge.records import Estimate, EstimatorFlags, ImuSample, RawSample

EXTREMES = [math.nan, math.inf, -math.inf, 1e308, -1e308, 3.5e38, -3.5e38]
"""NaN, the infinities, the largest doubles and values just beyond float32's range."""

FLOAT32_MAX = float(np.finfo(np.float32).max)


def sample(value: float) -> ImuSample:
    return ImuSample(
        time_s=value,
        dt_s=value,
        gyro_rads=np.full(3, value),
        accel_mps2=np.full(3, value),
        mag_ut=np.full(3, value),
        temperature_c=value,
        raw=RawSample(accel=(32767, -32768, 0), gyro=(0, 0, 0), mag=(0, 0, 0)),
    )


def estimate(value: float, covariances: bool) -> Estimate:
    cov = np.full((3, 3), value) if covariances else None
    return Estimate(
        time_s=value,
        quaternion=np.full(4, value),
        euler_rad=np.full(3, value),
        rates_rads=np.full(3, value),
        velocity_mps=np.full(3, value),
        position_m=np.full(3, value),
        mag_heading_rad=value,
        attitude_covariance=cov,
        velocity_covariance=cov,
        position_covariance=cov,
        flags=EstimatorFlags.INITIALISED,
    )


def builds(value: float):
    s, e = sample(value), estimate(value, covariances=True)
    yield messages.raw_imu(s)
    yield messages.scaled_imu(s, s.mag_ut)
    yield messages.scaled_imu(s, None)
    yield messages.highres_imu(s, s.mag_ut, True)
    yield messages.attitude(value, e)
    yield messages.attitude_quaternion(value, e)
    yield messages.local_position_ned(value, e)
    yield messages.odometry(value, e, 1 << 40)
    yield messages.odometry(value, estimate(value, covariances=False), 3)
    yield status_messages.named_value_float(value, status_messages.MAG_HEADING_NAME, value)


def round_trip(msg):
    sender = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    wire = msg.pack(sender)
    receiver = mavlink2.MAVLink(None)
    parsed = receiver.parse_buffer(wire)
    assert parsed is not None and len(parsed) == 1, msg.get_type()
    assert parsed[0].get_type() == msg.get_type()
    return parsed[0]


def float_fields(msg):
    for name, kind in zip(msg.fieldnames, msg.fieldtypes, strict=True):
        if kind == "float":
            value = getattr(msg, name)
            yield from ((name, v) for v in (value if isinstance(value, list) else [value]))


@pytest.mark.parametrize("value", EXTREMES, ids=str)
def test_every_builder_packs_and_round_trips_any_float(value: float) -> None:
    for msg in builds(value):
        back = round_trip(msg)
        for name, got in float_fields(back):
            # A float that could not be carried is NaN; the rest are finite float32 values.
            assert math.isnan(got) or (math.isfinite(got) and abs(got) <= FLOAT32_MAX), name
        for name, kind in zip(back.fieldnames, back.fieldtypes, strict=True):
            if kind != "float":
                assert getattr(back, name) == getattr(msg, name), (msg.get_type(), name)


def test_an_unrepresentable_float_is_nan_and_a_representable_one_is_kept() -> None:
    for value in EXTREMES:
        back = round_trip(messages.attitude(1.0, estimate(value, covariances=False)))
        assert math.isnan(back.roll) and math.isnan(back.yawspeed)
    back = round_trip(messages.attitude(1.0, estimate(3.0e38, covariances=False)))
    assert back.roll == pytest.approx(3.0e38, rel=1e-6)


def test_integer_fields_saturate_and_impossible_times_are_unknown() -> None:
    scaled = round_trip(messages.scaled_imu(sample(math.inf), np.full(3, -math.inf)))
    assert (scaled.xacc, scaled.xgyro, scaled.xmag) == (32767, 32767, -32768)
    assert scaled.time_boot_ms == 0 and scaled.temperature == 32767
    huge = round_trip(messages.highres_imu(sample(1e308), None, False))
    assert huge.time_usec == 0  # 1e308 s is not a time since bridge start
    assert math.isnan(huge.xacc) and huge.temperature == 0.0  # not provided...
    assert huge.fields_updated & messages.HIGHRES_TEMPERATURE == 0  # ...and not flagged
    far = round_trip(messages.highres_imu(sample(1e15), None, False))
    assert far.time_usec == messages.UINT64_MAX  # saturated, not wrapped
    odo = round_trip(messages.odometry(1.0, estimate(0.0, covariances=False), 1 << 40))
    assert odo.reset_counter == 0


def test_ordinary_values_are_untouched() -> None:
    s = sample(0.25)
    back = round_trip(messages.highres_imu(s, s.mag_ut, True))
    assert back.xacc == pytest.approx(0.25) and back.xmag == pytest.approx(0.0025)
    assert back.time_usec == 250_000 and back.temperature == pytest.approx(0.25)
