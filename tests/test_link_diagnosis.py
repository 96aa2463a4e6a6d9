"""Unusable input (bytes but no frame) is reported with a guess at why: wrong baud rate, wrong
format, not this firmware; once, then at most every 30 s; and the sensors are unhealthy."""

from __future__ import annotations

import random
from itertools import pairwise

import pytest
from device_testkit import AHRS, SENSORS, HandFed, binary_stream
from uart_model import misread

from bridge.link_diagnosis import InputProblem, InputWatch, diagnose
from bridge.protocol.cobs import cobs_encode
from bridge.protocol.text import format_sample
from bridge.records import RawSample

BINARY = b"".join(binary_stream(1, 400))
TEXT = b"".join(
    format_sample(RawSample(accel=(10 * k, -200, 16384), gyro=(5, -3, k), mag=(120, -40, 300)))
    for k in range(300)
)


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (misread(BINARY, 500000, 115200), InputProblem.WRONG_BAUD),  # --baud 115200, fw 500000
        (misread(BINARY, 500000, 1000000), InputProblem.WRONG_BAUD),
        (misread(TEXT, 115200, 500000), InputProblem.WRONG_BAUD),  # report's sketch, default baud
        (misread(TEXT, 115200, 9600), InputProblem.WRONG_BAUD),
        (b"Temp: 23.51 C, Hum: 40 %\r\n" * 100, InputProblem.WRONG_FORMAT),
        (b"ax=1,ay=2,az=16384\n" * 100, InputProblem.WRONG_FORMAT),
        (
            b"".join(cobs_encode(random.Random(k).randbytes(30)) + b"\x00" for k in range(100)),
            InputProblem.OTHER_FIRMWARE,
        ),
        (random.Random(7).randbytes(4000), InputProblem.UNKNOWN),
        (BINARY, InputProblem.FORMAT_MISMATCH),  # this firmware, --format text
        (TEXT, InputProblem.FORMAT_MISMATCH),  # the report's sketch, --format binary
    ],
    ids=[
        "bin@115200",
        "bin@1M",
        "text@500k",
        "text@9600",
        "sensor-console",
        "csv",
        "cobs",
        "random",
        "binary-as-text",
        "text-as-binary",
    ],
)
def test_diagnosis_names_the_likely_cause(data: bytes, expected: InputProblem) -> None:
    assert diagnose(data) is expected


def test_the_uart_model_reads_its_own_rate_exactly() -> None:
    assert misread(BINARY, 500000, 500000) == BINARY
    assert misread(TEXT, 115200, 115200) == TEXT


def test_watch_waits_then_repeats_slowly_and_clears_on_frames() -> None:
    watch = InputWatch()
    garbage = random.Random(1).randbytes(100)
    reports = []
    for k in range(700):  # 70 s of garbage at 10 reads a second
        now = k * 0.1
        watch.observe(garbage, 0, now)
        if (problem := watch.check(now)) is not None:
            reports.append(now)
    assert reports[0] == pytest.approx(3.0, abs=0.11)
    assert [b - a for a, b in pairwise(reports)] == pytest.approx([30.0, 30.0], abs=0.11)
    assert problem is None and watch.problem is InputProblem.UNKNOWN
    watch.observe(b"frames", 3, 70.0)
    assert watch.problem is None and watch.check(75.0) is None


def test_random_bytes_are_reported_once_and_the_sensors_unhealthy(tmp_path) -> None:
    bridge = HandFed(tmp_path, fmt="auto")
    try:
        rng = random.Random(3)
        for k in range(1, 101):  # 10 s of random bytes, 500 bytes every 0.1 s
            bridge.feed(rng.randbytes(500), k * 0.1)
        got = bridge.settle()
        unusable = [t for t in got.texts() if "IMU input unusable" in t]
        assert len(unusable) == 1, got.texts()
        assert unusable[0].startswith("IMU input unusable (unknown device?)")
        status = got.after_text("IMU input unusable").of("SYS_STATUS")
        assert status and all(
            s.onboard_control_sensors_health & (SENSORS | AHRS) == 0 for s in status
        )
        health = bridge.pipeline.health(bridge.clock.now_s)
        assert health.reason == "unusable input: unknown device"
        assert bridge.pipeline.stats.samples == 0
        # Then the right bytes: the diagnosis clears and the sensors are healthy again.
        bridge.info()
        for k, frame in enumerate(binary_stream(1, 400)):
            bridge.feed(frame, 10.0 + (k + 1) * 0.005)
        got = bridge.settle()
        assert bridge.pipeline.input_watch.problem is None
        assert bridge.pipeline.health(bridge.clock.now_s).reason == ""
        assert got.of("SYS_STATUS")[-1].onboard_control_sensors_health & SENSORS == SENSORS
    finally:
        bridge.close()


def test_wrong_baud_garbage_over_a_minute_is_reported_every_30_s(tmp_path) -> None:
    bridge = HandFed(tmp_path, fmt="binary")
    garbage = misread(b"".join(binary_stream(1, 2000)), 500000, 115200)
    try:
        for k in range(1, 651):  # 65 s
            chunk = garbage[(k * 100) % (len(garbage) - 100) :][:100]
            bridge.feed(chunk, k * 0.1)
        got = bridge.settle()
        unusable = [t for t in got.texts() if "IMU input unusable" in t]
        assert len(unusable) == 3, unusable
        assert all(t.startswith("IMU input unusable (wrong baud?)") for t in unusable)
    finally:
        bridge.close()


@pytest.mark.parametrize(
    ("fmt", "data"), [("text", BINARY), ("binary", TEXT)], ids=["binary-as-text", "text-as-binary"]
)
def test_the_other_wire_format_is_named(tmp_path, fmt: str, data: bytes) -> None:
    bridge = HandFed(tmp_path, fmt=fmt)
    try:
        for k in range(40):  # 4 s of the device's bytes in 0.1 s reads
            chunk = data[(k * 500) % (len(data) - 500) :][:500]
            bridge.feed(chunk, (k + 1) * 0.1)
        got = bridge.settle()
        unusable = [t for t in got.texts() if t.startswith("IMU input unusable")]
        assert len(unusable) == 1
        assert unusable[0].startswith("IMU input unusable (format setting?)")
        assert bridge.pipeline.health(bridge.clock.now_s).reason == "unusable input: format setting"
    finally:
        bridge.close()
