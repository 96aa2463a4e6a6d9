"""The endpoint's settings: where it sends, who it is and how often it sends what."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from bridge.mavlink import registry


@dataclass(frozen=True)
class EndpointSettings:
    """Where the endpoint sends, who it is and how often it sends what.

    ``outputs`` are pymavlink connection strings (udpin:/udpout:/tcp:/tcpin:HOST:PORT or a
    serial device[,baud]). Rates are defaults in Hz (0 = off until a ground station asks);
    ground stations change them per connection with SET_MESSAGE_INTERVAL or
    REQUEST_DATA_STREAM. ``imu_rate_hz`` covers RAW_IMU, SCALED_IMU and HIGHRES_IMU;
    ``attitude_rate_hz`` ATTITUDE and ATTITUDE_QUATERNION; ``position_rate_hz``
    LOCAL_POSITION_NED and ODOMETRY; ``mag_heading_rate_hz`` the MAG_HDG NAMED_VALUE_FLOAT;
    ``estimator_flags_rate_hz`` the EST_FLAGS NAMED_VALUE_INT, which is also sent at once
    whenever the flags change (unless its stream is off); ``mag_cal_progress_rate_hz``
    MAG_CAL_PROGRESS, sent only while a compass calibration runs (ArduPilot's ground stations
    expect about 10 Hz). Which message each rate drives is in ``bridge.mavlink.registry``.
    """

    outputs: tuple[str, ...] = ("udpout:127.0.0.1:14550",)
    system_id: int = 1
    component_id: int = 1
    imu_rate_hz: float = 50.0
    attitude_rate_hz: float = 50.0
    position_rate_hz: float = 10.0
    heartbeat_rate_hz: float = 1.0
    sys_status_rate_hz: float = 1.0
    mag_heading_rate_hz: float = 1.0
    estimator_flags_rate_hz: float = 1.0
    mag_cal_progress_rate_hz: float = 10.0

    def __post_init__(self) -> None:
        if isinstance(self.outputs, str):
            raise ValueError("outputs must be a tuple of connection strings, not one string")
        for name in ("system_id", "component_id"):
            value = getattr(self, name)
            if not (1 <= value <= 255):
                raise ValueError(f"{name} must be 1..255, got {value}")
        for name in rate_fields():
            rate = getattr(self, name)
            if not (math.isfinite(rate) and rate >= 0):
                raise ValueError(f"{name} must be a finite rate >= 0 Hz (0 = off), got {rate!r}")

    def default_rates_hz(self) -> dict[int, float]:
        """Message id -> default rate (Hz) of every periodic stream (the registry's rows)."""
        rates: dict[int, float] = {}
        for row in registry.PERIODIC:
            if row.rate_field is None:
                raise TypeError(f"registry row {row.name} is periodic but names no rate field")
            rates[row.msg_id] = float(getattr(self, row.rate_field))
        return rates


def rate_fields() -> tuple[str, ...]:
    """The settings fields that are stream rates in Hz."""
    return tuple(f.name for f in fields(EndpointSettings) if f.name.endswith("_rate_hz"))


DEFAULT_ENDPOINT_SETTINGS = EndpointSettings()
