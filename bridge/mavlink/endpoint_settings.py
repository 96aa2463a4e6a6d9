"""The endpoint's settings: where it sends, who it is and how often it sends what."""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass, fields

from bridge.mavlink import registry

log = logging.getLogger(__name__)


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

    Who may talk to it: a udpin output serves at most ``max_clients`` ground stations at once
    (a sender beyond that is ignored, counted and logged once) and forgets one it has not heard
    a valid packet from for ``client_timeout_s`` seconds; every sender's packets are handled at
    most ``client_messages_per_s`` per second on average, ``client_message_burst`` at once
    (the rest is dropped and counted), so one sender's flood costs nobody else.
    ``accept_request_data_stream`` False ignores REQUEST_DATA_STREAM (MAVProxy sends "all
    streams at 4 Hz" about 15 s after it connects unless told ``set streamrate -1``; that
    request then slows that ground station's streams). ``clock_stream_max_hz`` caps what a
    ground station may ask of a clock-driven stream (HEARTBEAT, SYS_STATUS, ...); sample-driven
    streams are capped at the device's sample rate.

    ``one_datagram_per_sample``: on UDP, the messages of one sample go to a ground station in
    one datagram (every MAVLink parser reads all the packets of a datagram: QGroundControl,
    Mission Planner, MAVProxy, MAVSDK); False sends one packet per datagram, for a consumer
    that decodes a datagram as a single packet.

    ``signing_key_file`` (empty: off) turns MAVLink 2 signing on with the key derived from the
    passphrase in that file (``bridge.mavlink.signing``): every packet sent is signed, and
    commands, parameter writes, calibration confirmations and stream requests are handled only
    when signed with the same key; telemetry still flows to every ground station.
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
    max_clients: int = 8
    client_timeout_s: float = 5.0
    client_messages_per_s: float = 200.0
    client_message_burst: int = 400
    accept_request_data_stream: bool = True
    clock_stream_max_hz: float = 50.0
    signing_key_file: str = ""
    one_datagram_per_sample: bool = True

    def __post_init__(self) -> None:
        if isinstance(self.outputs, str):
            raise ValueError("outputs must be a tuple of connection strings, not one string")
        for name in ("system_id", "component_id"):
            value = getattr(self, name)
            if not (1 <= value <= 255):
                raise ValueError(f"{name} must be 1..255, got {value}")
        if not (1 <= self.max_clients <= 1000):
            raise ValueError(f"max_clients must be 1..1000, got {self.max_clients}")
        for name in ("client_timeout_s", "client_messages_per_s", "clock_stream_max_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if self.client_message_burst < 1:
            raise ValueError(
                f"client_message_burst must be at least 1 packet, got {self.client_message_burst}"
            )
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


FIXED_WHILE_RUNNING = ("outputs", "system_id", "component_id", "signing_key_file")
"""What cannot change under a running ground station's feet: it takes effect at the next
start (so do the client limits, which the outputs read when they open)."""


def keep_fixed(old: EndpointSettings, new: EndpointSettings) -> EndpointSettings:
    """``new`` with the ``FIXED_WHILE_RUNNING`` fields of ``old``; a change of those is logged."""
    if all(getattr(new, name) == getattr(old, name) for name in FIXED_WHILE_RUNNING):
        return new
    log.warning(
        "MAVLink outputs, ids and the signing key take effect at the next start; "
        "keeping %s as %d:%d",
        ", ".join(old.outputs),
        old.system_id,
        old.component_id,
    )
    return dataclasses.replace(new, **{name: getattr(old, name) for name in FIXED_WHILE_RUNNING})
