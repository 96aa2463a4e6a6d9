"""What the firmware says reaches the person at a readable rate and a believable severity: a
flood of TEXT is rate-limited and summarised, and only sensor failures exceed WARNING."""

from __future__ import annotations

import pytest
from device_testkit import HandFed

from bridge.device_text import DeviceTextLimiter, DeviceTextSettings, capped_severity
from bridge.protocol.binary import encode_text
from bridge.records import DeviceText

EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO = 0, 1, 2, 3, 4, 5, 6


@pytest.mark.parametrize(
    ("severity", "text", "expected"),
    [
        (EMERGENCY, "reboot the world", WARNING),
        (ALERT, "AK8963 re-initialised", WARNING),
        (INFO, "imu_bridge 1.2.0 MPU at 0x68", INFO),
        (ERROR, "MPU-9250 not answering at 0x68 or 0x69; retrying every 1000 ms", ERROR),
        (EMERGENCY, "MPU-9250 at 0x68 did not take its settings; retrying every 1000 ms", ERROR),
        (WARNING, "AK8963 not answering at 0x0c; mag flagged ERROR", WARNING),
        (ERROR, "unexpected AK8963 WIA 0x00 (expected 0x48); mag flagged ERROR", ERROR),
        (EMERGENCY, "unexpected AK8963 WIA 0x00 (expected 0x48); mag flagged ERROR", ERROR),
        (9, "out of range severity", 7),
        (-1, "out of range severity", WARNING),
    ],
)
def test_severity_is_capped_unless_a_sensor_failed(severity, text, expected) -> None:
    assert capped_severity(DeviceText(severity, text)) == expected


def test_token_bucket_passes_a_burst_then_the_rate_and_summarises() -> None:
    limiter = DeviceTextLimiter(DeviceTextSettings(rate_per_s=2.0, burst=10.0))
    out = []
    for k in range(1000):  # 1000 texts in 4 s
        out += limiter.offer(DeviceText(INFO, f"t{k}"), k * 0.004)
    out += limiter.poll(10.0)
    texts = [o.text for o in out]
    summaries = [t for t in texts if "suppressed" in t]
    # 10 at once, then 2 per second over 4 s (shared with the summaries), then one summary.
    assert limiter.passed + limiter.suppressed == 1000
    assert len(texts) <= 10 + 2 * 4 + 2
    held = sum(int(t.split()[1]) for t in summaries)
    assert held == limiter.suppressed > 950


def test_a_flood_of_emergency_texts_through_the_bridge(tmp_path) -> None:
    bridge = HandFed(tmp_path)
    try:
        for k in range(1000):  # 1000 TEXT packets in 4 s, at EMERGENCY
            bridge.feed(encode_text(DeviceText(EMERGENCY, f"flood {k}"), k + 1), k * 0.004)
        bridge.idle(10.0)
        got = bridge.settle()
        device = [m for m in got.of("STATUSTEXT") if m.text.startswith("IMU: ")]
        assert 10 <= len(device) <= 22, len(device)
        assert all(m.severity >= WARNING for m in device)
        summary = [m.text for m in device if "suppressed" in m.text]
        held = sum(int(t.split()[1]) for t in summary)
        assert held + len(device) - len(summary) == 1000
        assert bridge.pipeline.stats.device_texts == 1000
        assert bridge.pipeline.texts.suppressed == held
    finally:
        bridge.close()
