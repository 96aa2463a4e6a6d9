"""What the firmware says (TEXT packets), passed on to the person at a rate they can read.

A device that floods TEXT (a fault loop, a hostile or broken firmware) must not flood every
ground station: texts pass through a token bucket (``burst`` at once, then ``rate_per_s``);
the ones it holds back are counted and summarised in one line, at most every
``summary_interval_s``, so a long flood costs a ground station a line now and then.

Severity: the device's own severity is capped at WARNING, so a device cannot raise an
EMERGENCY on a ground station, unless the text reports a sensor failure (the firmware's
"MPU-9250 not answering ...", "MPU-9250 at 0x68 did not take its settings ...", "AK8963 ...
mag flagged ERROR" texts), which keeps its severity, capped at ERROR.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from bridge.records import DeviceText

MAV_SEVERITY_ERROR = 3
MAV_SEVERITY_WARNING = 4

SENSOR_FAILURE = re.compile(
    r"MPU-925\d (?:at \S+ )?(?:not answering|did not take its settings)"
    r"|AK8963 .*(?:mag|magnetometer) flagged ERROR"
)
"""The firmware's sensor failure texts (firmware/imu_bridge/imu_bridge_app.cpp)."""


@dataclass(frozen=True)
class DeviceTextSettings:
    """``rate_per_s`` texts per second on average (tokens), at most ``burst`` at once; the
    held-back ones summarised at most every ``summary_interval_s`` (s)."""

    rate_per_s: float = 2.0
    burst: float = 10.0
    summary_interval_s: float = 5.0


DEFAULT_DEVICE_TEXT_SETTINGS = DeviceTextSettings()


@dataclass(frozen=True, slots=True)
class TextOut:
    """A line to log and send as STATUSTEXT, at MAV_SEVERITY ``severity``."""

    severity: int
    text: str


def capped_severity(text: DeviceText) -> int:
    """The MAV_SEVERITY to pass ``text`` on with (see the module docstring)."""
    severity = min(max(int(text.severity), 0), 7)
    if SENSOR_FAILURE.search(text.text):
        return max(severity, MAV_SEVERITY_ERROR)
    return max(severity, MAV_SEVERITY_WARNING)


class DeviceTextLimiter:
    """Token bucket over the device's texts; times in s on the bridge clock."""

    def __init__(self, settings: DeviceTextSettings = DEFAULT_DEVICE_TEXT_SETTINGS) -> None:
        self.settings = settings
        self.passed = 0
        self.suppressed = 0
        """Texts held back since start."""
        self._tokens = settings.burst
        self._last_s: float | None = None
        self._held = 0
        """Texts held back since the last summary."""
        self._last_summary_s = -float("inf")

    def _refill(self, now_s: float) -> None:
        if self._last_s is not None and now_s > self._last_s:
            gained = (now_s - self._last_s) * self.settings.rate_per_s
            self._tokens = min(self.settings.burst, self._tokens + gained)
        if self._last_s is None or now_s > self._last_s:
            self._last_s = now_s

    def offer(self, text: DeviceText, now_s: float) -> list[TextOut]:
        """What to send for ``text`` arriving at ``now_s``: the summary of what was held back
        (when there is one and a token for it), then the text itself, or nothing."""
        self._refill(now_s)
        out = self._summary(now_s)
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            self.passed += 1
            out.append(TextOut(capped_severity(text), f"IMU: {text.text}"))
        else:
            self.suppressed += 1
            self._held += 1
        return out

    def poll(self, now_s: float) -> list[TextOut]:
        """The summary of held-back texts once a token is free again (call periodically)."""
        self._refill(now_s)
        return self._summary(now_s)

    def _summary(self, now_s: float) -> list[TextOut]:
        if not self._held or self._tokens < 1.0:
            return []
        if now_s - self._last_summary_s < self.settings.summary_interval_s:
            return []
        self._tokens -= 1.0
        self._last_summary_s = now_s
        held, self._held = self._held, 0
        plural = "s" if held != 1 else ""
        rate = f"{self.settings.rate_per_s:g}/s"
        return [TextOut(MAV_SEVERITY_WARNING, f"IMU: {held} text{plural} suppressed (over {rate})")]
