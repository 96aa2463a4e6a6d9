"""What SYS_STATUS, STATUSTEXT and the stamps say when the device misbehaves without going
away: a frozen firmware clock, a silent spell, a non-finite estimate or calibration; and the
SYS_STATUS counters and logging bits as a pymavlink peer decodes them."""

from __future__ import annotations

import dataclasses
import math
from itertools import pairwise

import numpy as np
import pytest
from device_testkit import AHRS, SENSORS, HandFed, binary_stream
from pymavlink.dialects.v20 import common as mavlink2

from bridge.calibration.model import CalibrationSet
from bridge.mavlink import status_messages
from bridge.records import LinkHealth

LOGGING = 0x1000000
GEOFENCE = 0x100000


def test_sys_status_counters_and_logging_as_a_peer_decodes_them() -> None:
    health = LinkHealth(
        device_connected=True,
        gyro_healthy=True,
        accel_healthy=True,
        mag_healthy=True,
        ahrs_healthy=True,
        samples_lost=12,
        link_interruptions=3,
        device_restarts=70000,
        mavlink_rejected=65536,
        logging_present=True,
        logging_healthy=False,
    )
    peer = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    wire = status_messages.sys_status(health).pack(peer)
    (msg,) = mavlink2.MAVLink(None).parse_buffer(wire)
    assert (msg.errors_count1, msg.errors_count2, msg.errors_count3, msg.errors_count4) == (
        12,
        3,
        65535,
        65535,
    )
    assert msg.onboard_control_sensors_present & LOGGING
    assert msg.onboard_control_sensors_enabled & LOGGING
    assert not msg.onboard_control_sensors_health & LOGGING
    healthy_log = dataclasses.replace(health, logging_healthy=True)
    assert status_messages.sensor_bits(healthy_log)[2] & LOGGING
    # No recorder: LOGGING neither present nor healthy; GEOFENCE nowhere (the bridge has none).
    present, enabled, healthy = status_messages.sensor_bits(LinkHealth())
    assert not (present | enabled | healthy) & LOGGING
    assert not (present | enabled | healthy) & GEOFENCE
    assert healthy & ~present == 0  # nothing healthy that is not present


def test_recording_health_reaches_sys_status(tmp_path) -> None:
    bridge = HandFed(tmp_path)
    try:
        bridge.info()
        bridge.pipeline.set_recording_health(True, False)
        for k, frame in enumerate(binary_stream(1, 400)):
            bridge.feed(frame, (k + 1) * 0.005)
        got = bridge.settle()
        status = got.of("SYS_STATUS")[-1]
        assert status.onboard_control_sensors_present & LOGGING
        assert not status.onboard_control_sensors_health & LOGGING
        assert status.onboard_control_sensors_health & SENSORS == SENSORS
    finally:
        bridge.close()


def test_frozen_firmware_clock_is_reported_and_streams_keep_moving(tmp_path) -> None:
    bridge = HandFed(tmp_path)
    try:
        bridge.info()
        t = 0.0
        for frame in binary_stream(1, 400):
            t += 0.005
            bridge.feed(frame, t)
        # 2 s of samples whose firmware time is stuck at one value.
        for frame in binary_stream(401, 400, time_us=2_000_000):
            t += 0.005
            bridge.feed(frame, t)
        frozen_health = bridge.pipeline.health(t)
        for frame in binary_stream(801, 400):
            t += 0.005
            bridge.feed(frame, t)
        got = bridge.settle()
        assert "IMU clock frozen: stamping by arrival time" in got.texts()
        assert "IMU clock running again" in got.texts()
        spell = got.after_text("IMU clock frozen").in_order
        end = next(
            i for i, m in enumerate(spell) if getattr(m, "text", "") == "IMU clock running again"
        )
        during = [m for m in spell[:end] if m.get_type() == "ATTITUDE"]
        assert len(during) > 50  # ATTITUDE kept coming at its 50 Hz
        assert all(b.time_boot_ms > a.time_boot_ms for a, b in pairwise(during))
        status = [m for m in spell[:end] if m.get_type() == "SYS_STATUS"]
        assert status and all(s.onboard_control_sensors_health & SENSORS == 0 for s in status)
        assert frozen_health.reason == "device clock frozen" and not frozen_health.gyro_healthy
        assert got.of("SYS_STATUS")[-1].onboard_control_sensors_health & SENSORS == SENSORS
        assert bridge.pipeline.stats.samples == 1200
    finally:
        bridge.close()


def test_data_resuming_after_a_silence_is_announced(tmp_path) -> None:
    bridge = HandFed(tmp_path)
    try:
        bridge.info()
        t = 0.0
        for frame in binary_stream(1, 200):
            t += 0.005
            bridge.feed(frame, t)
        for _ in range(25):  # 2.5 s without a sample
            t += 0.1
            bridge.idle(t)
        for frame in binary_stream(201 + 500, 400):  # 500 lost meanwhile
            t += 0.005
            bridge.feed(frame, t)
        got = bridge.settle()
        texts = got.texts()
        silent = texts.index("IMU silent: no samples for 0.5 s")
        resumed = [x for x in texts if x.startswith("IMU data resumed after ")]
        assert len(resumed) == 1 and texts.index(resumed[0]) > silent
        assert float(resumed[0].split()[4]) == pytest.approx(2.5, abs=0.11)
        status = got.of("SYS_STATUS")[-1]
        assert status.errors_count2 == 1  # one interruption
        assert status.errors_count1 == 500  # the samples lost in it
        assert status.onboard_control_sensors_health & SENSORS == SENSORS
    finally:
        bridge.close()


def test_non_finite_estimate_resets_the_estimator(tmp_path) -> None:
    bridge = HandFed(tmp_path)
    p = bridge.pipeline
    try:
        bridge.info()
        t = 0.0
        for frame in binary_stream(1, 200):
            t += 0.005
            bridge.feed(frame, t)
        state = p.estimator.get_state()
        state = dataclasses.replace(state, gyro_bias_rads=[math.nan] * 3)  # a NaN slipped in
        p.estimator.set_state(state)
        for frame in binary_stream(201, 100):
            t += 0.005
            bridge.feed(frame, t)
        unhealthy = p.health(t)
        for frame in binary_stream(301, 400):
            t += 0.005
            bridge.feed(frame, t)
        got = bridge.settle()
        assert got.texts().count("estimate became non-finite: estimator reset") == 1
        assert p.stats.estimate_resets == 1
        for m in got.of("ATTITUDE") + got.of("ATTITUDE_QUATERNION"):
            assert all(math.isfinite(v) for v in m.to_dict().values() if isinstance(v, float))
        assert not unhealthy.ahrs_healthy and unhealthy.reason == "estimate not finite"
        assert (
            got.after_text("non-finite").of("SYS_STATUS")[0].onboard_control_sensors_health & AHRS
            == 0
        )
        assert got.of("SYS_STATUS")[-1].onboard_control_sensors_health & AHRS == AHRS
        assert np.isfinite(p.last_estimate.quaternion).all()
    finally:
        bridge.close()


def test_non_finite_calibration_is_reported_not_fed_to_the_estimator(tmp_path) -> None:
    bad = CalibrationSet(gyro_bias_rads=(math.nan, 0.0, 0.0))
    bridge = HandFed(tmp_path, calibration=bad)
    p = bridge.pipeline
    try:
        bridge.info()
        t = 0.0
        for frame in binary_stream(1, 400):
            t += 0.005
            bridge.feed(frame, t)
        got = bridge.settle()
        warned = [x for x in got.texts() if x == "IMU samples not finite: check the calibration"]
        assert len(warned) == 1
        assert p.stats.samples_invalid == 400
        health = p.health(t)
        assert not health.gyro_healthy and not health.ahrs_healthy
        assert health.reason == "calibrated samples not finite"
        assert got.of("SYS_STATUS")[-1].onboard_control_sensors_health & (SENSORS | AHRS) == 0
    finally:
        bridge.close()


@pytest.mark.parametrize(
    ("health", "state"),
    [
        (LinkHealth(device_connected=True, gyro_healthy=True, accel_healthy=True), 4),
        (LinkHealth(device_connected=True, gyro_healthy=False, accel_healthy=False), 5),
        (LinkHealth(device_connected=False, gyro_healthy=True, accel_healthy=True), 5),
    ],
)
def test_heartbeat_is_critical_while_the_inertial_sensors_are_unusable(health, state) -> None:
    assert status_messages.heartbeat(health).system_status == state
