"""The estimator runs at the device's real sample rate: from INFO in the binary format, measured
from arrivals in the text format, and keeps its state when the rate changes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bridge.mavlink.endpoint import EndpointSettings
from bridge.pipeline import Pipeline
from bridge.protocol.binary import encode_info, encode_sample
from bridge.protocol.text import format_sample
from bridge.records import DeviceInfo, RawSample
from bridge.settings import PipelineSettings
from bridge.sources.capture import CaptureSource

LEVEL = RawSample(accel=(0, 0, 16384), gyro=(3, -2, 1), mag=(120, -40, 300), temperature=0)


class Clock:
    def __init__(self) -> None:
        self.now_s = 0.0

    def __call__(self) -> float:
        return self.now_s


def pipeline(tmp_path: Path, fmt: str, estimator: str = "ekf") -> tuple[Pipeline, Clock]:
    """A pipeline fed by hand (``process``); its source is never read."""
    capture = tmp_path / "unused.cap"
    capture.write_bytes(b"")
    clock = Clock()
    settings = PipelineSettings(
        fmt=fmt, estimator=estimator, endpoint=EndpointSettings(outputs=("udpout:127.0.0.1:9",))
    )
    return Pipeline(CaptureSource(capture), settings, clock=clock), clock


def binary_samples(rate_hz: int, count: int, first_seq: int) -> list[bytes]:
    period_us = round(1e6 / rate_hz)
    return [
        encode_sample(
            RawSample(
                accel=LEVEL.accel,
                gyro=LEVEL.gyro,
                mag=LEVEL.mag,
                temperature=0,
                time_us=k * period_us,
                seq=first_seq + k,
            ),
            first_seq + k,
        )
        for k in range(count)
    ]


@pytest.mark.parametrize("estimator", ["ekf", "report2015"])
def test_info_sets_the_estimator_rate_and_the_state_carries_over(tmp_path, estimator) -> None:
    p, clock = pipeline(tmp_path, "binary", estimator)
    assert p.estimator_rate_hz == 200.0
    p.process(encode_info(DeviceInfo(rate_hz=200), 0), 0.0)
    for k, frame in enumerate(binary_samples(200, 400, 1)):
        clock.now_s = k / 200.0
        p.process(frame, clock.now_s)
    before = p.estimator
    q_before = before.quaternion.copy()
    p.process(encode_info(DeviceInfo(rate_hz=500), 401), clock.now_s)
    assert p.estimator_rate_hz == 500.0
    assert p.estimator is not before
    # The attitude (and everything else) carries over: not a reset.
    assert np.array_equal(p.estimator.quaternion, q_before)
    assert p.estimator.flags == before.flags


def test_text_follows_the_measured_rate(tmp_path) -> None:
    p, clock = pipeline(tmp_path, "text")
    line = format_sample(LEVEL)
    for k in range(1200):  # 12 s at 100 Hz
        clock.now_s = k / 100.0
        p.process(line, clock.now_s)
    assert p.stats.samples == 1200
    assert p.estimator_rate_hz == 100.0


def test_text_at_the_nominal_rate_keeps_its_estimator(tmp_path) -> None:
    p, clock = pipeline(tmp_path, "text")
    first = p.estimator
    line = format_sample(LEVEL)
    for k in range(1000):
        clock.now_s = k / 203.0  # within 5 % of 200 Hz: jitter, not a new rate
        p.process(line, clock.now_s)
    assert p.estimator is first and p.estimator_rate_hz == 200.0
