"""MavlinkEndpoint: the bridge's MAVLink face, tying connections, streams, messages and commands.

The pipeline drives it from one thread (it is not thread-safe):

- ``publish(sample, estimate)`` once per sample sends the sample-driven streams that are due;
- ``tick()`` often (>= 50 Hz) sends HEARTBEAT, SYS_STATUS and the MAG_HDG NAMED_VALUE_FLOAT on the
  endpoint clock, with or without samples (the EST_FLAGS NAMED_VALUE_INT is sample-driven);
- ``poll()`` reads what the ground stations sent, answers it and returns ``EndpointRequest``s.

Streams go to every connection, each with its own rates; replies go to the connection the
request came in on.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from bridge.mavlink import commands, messages, status_messages, streams
from bridge.mavlink.connection import EndpointError, open_connection, read_pending
from bridge.mavlink.links import ConnectionStats, EndpointStats, Link
from bridge.mavlink.requests import EndpointRequest, ResetEstimator
from bridge.mavlink.streams import StreamSchedule
from bridge.records import Estimate, ImuSample, LinkHealth

log = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_ENDPOINT_SETTINGS",
    "ConnectionStats",
    "EndpointError",
    "EndpointRequest",
    "EndpointSettings",
    "EndpointStats",
    "MavlinkEndpoint",
    "ResetEstimator",
]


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
    whenever the flags change (unless its stream is off).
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

    def __post_init__(self) -> None:
        if isinstance(self.outputs, str):
            raise ValueError("outputs must be a tuple of connection strings, not one string")
        for name in ("system_id", "component_id"):
            value = getattr(self, name)
            if not (1 <= value <= 255):
                raise ValueError(f"{name} must be 1..255, got {value}")
        for name in _RATE_FIELDS:
            rate = getattr(self, name)
            if not (math.isfinite(rate) and rate >= 0):
                raise ValueError(f"{name} must be a finite rate >= 0 Hz (0 = off), got {rate!r}")

    def default_rates_hz(self) -> dict[int, float]:
        """Message id -> default rate (Hz) of every periodic stream."""
        return {
            streams.MSG_RAW_IMU: self.imu_rate_hz,
            streams.MSG_SCALED_IMU: self.imu_rate_hz,
            streams.MSG_HIGHRES_IMU: self.imu_rate_hz,
            streams.MSG_ATTITUDE: self.attitude_rate_hz,
            streams.MSG_ATTITUDE_QUATERNION: self.attitude_rate_hz,
            streams.MSG_LOCAL_POSITION_NED: self.position_rate_hz,
            streams.MSG_ODOMETRY: self.position_rate_hz,
            streams.MSG_HEARTBEAT: self.heartbeat_rate_hz,
            streams.MSG_SYS_STATUS: self.sys_status_rate_hz,
            streams.MSG_NAMED_VALUE_FLOAT: self.mag_heading_rate_hz,
            streams.MSG_NAMED_VALUE_INT: self.estimator_flags_rate_hz,
        }


_RATE_FIELDS = (
    "imu_rate_hz",
    "attitude_rate_hz",
    "position_rate_hz",
    "heartbeat_rate_hz",
    "sys_status_rate_hz",
    "mag_heading_rate_hz",
    "estimator_flags_rate_hz",
)

DEFAULT_ENDPOINT_SETTINGS = EndpointSettings()


class MavlinkEndpoint:
    """The bridge's MAVLink endpoint. See the module docstring for how the pipeline drives it.

    ``clock`` returns seconds since bridge start; by default monotonic seconds since this object
    was made. Inject one for deterministic tests.
    """

    def __init__(
        self,
        settings: EndpointSettings = DEFAULT_ENDPOINT_SETTINGS,
        clock: Callable[[], float] | None = None,
    ):
        self._settings = settings
        if clock is None:
            start = time.monotonic()

            def clock() -> float:
                return time.monotonic() - start

        self._clock: Callable[[], float] = clock
        self._links: list[Link] = []
        self._open = False
        self._health: LinkHealth | None = None
        self._sample: ImuSample | None = None
        self._estimate: Estimate | None = None
        self._mag_ut: np.ndarray | None = None
        self._mag_seq = 0
        """Fresh magnetometer readings seen; HIGHRES_IMU flags mag fields when it moved."""
        self._sample_period_s: float | None = None
        self._text_id = 0
        self._estimator_resets = 0
        """ResetEstimator requests issued; ODOMETRY.reset_counter (mod 256)."""
        self._last_flags: int | None = None
        """The estimator flags last published; a change is sent at once."""

    @property
    def settings(self) -> EndpointSettings:
        return self._settings

    @property
    def is_open(self) -> bool:
        return self._open

    def open(self) -> None:
        """Open every output; on any failure close the ones already open and raise
        ``EndpointError``. Opening an open endpoint does nothing."""
        if self._open:
            return
        outputs = self._settings.outputs
        if not outputs:
            raise EndpointError(
                "no MAVLink outputs configured: give at least one connection string, "
                "e.g. udpout:127.0.0.1:14550"
            )
        seen: set[str] = set()
        for url in outputs:
            if url in seen:
                raise EndpointError(f"MAVLink output {url!r} is listed twice")
            seen.add(url)
        links: list[Link] = []
        try:
            for url in outputs:
                conn = open_connection(url, self._settings.system_id, self._settings.component_id)
                schedule = StreamSchedule(self._settings.default_rates_hz(), self._sample_period_s)
                links.append(Link(url, conn, schedule, self._build_once))
        except EndpointError:
            for link in links:
                link.conn.close()
            raise
        self._links = links
        self._open = True

    def close(self) -> None:
        """Close every connection; the stats stay readable. Safe to call twice."""
        if not self._open:
            return
        for link in self._links:
            try:
                link.conn.close()
            except OSError as exc:
                log.warning("closing MAVLink connection %s: %s", link.url, exc)
        self._open = False

    def __enter__(self) -> MavlinkEndpoint:
        self.open()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def set_sample_rate(self, rate_hz: float) -> None:
        """The device's sample rate (Hz): sample-driven intervals are clamped to >= 1/rate."""
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"sample rate must be a positive number of Hz, got {rate_hz!r}")
        self._sample_period_s = 1.0 / rate_hz
        for link in self._links:
            link.schedule.set_sample_period(self._sample_period_s)

    def set_health(self, health: LinkHealth) -> None:
        """The device link's health, reported in HEARTBEAT.system_status and SYS_STATUS."""
        self._health = health

    def publish(self, sample: ImuSample, estimate: Estimate) -> None:
        """Called once per sample: sends each due sample-driven stream, stamped with
        ``sample.time_s``. Does nothing while the endpoint is closed."""
        self._sample = sample
        self._estimate = estimate
        if sample.mag_ut is not None:
            self._mag_ut = np.array(sample.mag_ut, dtype=float)
            self._mag_seq += 1
        if not self._open:
            return
        now_s = sample.time_s
        built: dict[tuple[int, bool], Any] = {}
        flags_changed = int(estimate.flags) != self._last_flags
        self._last_flags = int(estimate.flags)
        for link in self._links:
            for msg_id in streams.SAMPLE_DRIVEN:
                if not link.schedule.due(msg_id, now_s) and not (
                    flags_changed
                    and msg_id == streams.MSG_NAMED_VALUE_INT
                    and link.schedule.interval_s(msg_id) is not None
                ):
                    continue
                msg = self._sample_message(link, msg_id, built)
                if msg is not None:
                    link.send(msg)

    def tick(self) -> None:
        """Sends HEARTBEAT, SYS_STATUS and MAG_HDG when due on the endpoint clock."""
        if not self._open:
            return
        now_s = self._clock()
        heading = self._heading_rad()
        built: dict[int, Any] = {}
        for link in self._links:
            if link.schedule.due(streams.MSG_HEARTBEAT, now_s):
                if streams.MSG_HEARTBEAT not in built:
                    built[streams.MSG_HEARTBEAT] = status_messages.heartbeat(self._health)
                link.send(built[streams.MSG_HEARTBEAT])
            if link.schedule.due(streams.MSG_SYS_STATUS, now_s):
                if streams.MSG_SYS_STATUS not in built:
                    built[streams.MSG_SYS_STATUS] = status_messages.sys_status(self._health)
                link.send(built[streams.MSG_SYS_STATUS])
            if link.schedule.due(streams.MSG_NAMED_VALUE_FLOAT, now_s) and math.isfinite(heading):
                if streams.MSG_NAMED_VALUE_FLOAT not in built:
                    built[streams.MSG_NAMED_VALUE_FLOAT] = status_messages.named_value_float(
                        now_s, status_messages.MAG_HEADING_NAME, heading
                    )
                link.send(built[streams.MSG_NAMED_VALUE_FLOAT])

    def poll(self) -> list[EndpointRequest]:
        """Reads and answers everything waiting on every connection, without blocking;
        returns what the pipeline has to do."""
        requests: list[EndpointRequest] = []
        if not self._open:
            return requests
        for link in self._links:
            result = read_pending(link.conn)
            if result.bad_packets:
                if link.bad_packets == 0:
                    log.warning(
                        "ignoring undecodable data on MAVLink connection %s (counted in stats)",
                        link.url,
                    )
                link.bad_packets += result.bad_packets
            if result.errors:
                link.receive_errors += len(result.errors)
                if result.errors[0] != link.last_receive_error:
                    link.last_receive_error = result.errors[0]
                    log.warning("reading MAVLink connection %s: %s", link.url, result.errors[0])
            link.packets_received += len(result.messages)
            for msg in result.messages:
                self._handle(link, msg, requests)
        return requests

    def statustext(self, severity: int, text: str) -> None:
        """Send ``text`` with MAV_SEVERITY ``severity`` to every connection; texts over 50 bytes
        go out as chunks sharing one id (MAVLink 2 id/chunk_seq). A severity outside 0..7 (it
        may come from the device) is clamped rather than refused."""
        severity = min(max(int(severity), 0), 7)
        text_id = 0
        if len(status_messages.split_statustext(text)) > 1:
            self._text_id = self._text_id % messages.UINT16_MAX + 1
            text_id = self._text_id
        chunks = status_messages.statustext(severity, text, text_id)
        if not self._open:
            log.debug("endpoint closed, STATUSTEXT not sent: %s", text)
            return
        for link in self._links:
            for chunk in chunks:
                link.send(chunk)

    @property
    def estimator_resets(self) -> int:
        """Estimator resets requested through this endpoint (ODOMETRY.reset_counter mod 256)."""
        return self._estimator_resets

    @property
    def stats(self) -> EndpointStats:
        return EndpointStats(tuple(link.stats() for link in self._links))

    # internals

    def _heading_rad(self) -> float:
        if self._estimate is None:
            return math.nan
        return float(self._estimate.mag_heading_rad)

    def _sample_message(self, link: Link, msg_id: int, built: dict[tuple[int, bool], Any]) -> Any:
        sample, estimate = self._sample, self._estimate
        if sample is None or estimate is None:
            return None
        mag_updated = False
        if msg_id == streams.MSG_HIGHRES_IMU:
            mag_updated = link.highres_mag_seq != self._mag_seq
            link.highres_mag_seq = self._mag_seq
        key = (msg_id, mag_updated)
        if key in built:
            return built[key]
        if msg_id == streams.MSG_RAW_IMU:
            msg = messages.raw_imu(sample)
        elif msg_id == streams.MSG_SCALED_IMU:
            msg = messages.scaled_imu(sample, self._mag_ut)
        elif msg_id == streams.MSG_HIGHRES_IMU:
            msg = messages.highres_imu(sample, self._mag_ut, mag_updated)
        elif msg_id == streams.MSG_ATTITUDE:
            msg = messages.attitude(sample.time_s, estimate)
        elif msg_id == streams.MSG_ATTITUDE_QUATERNION:
            msg = messages.attitude_quaternion(sample.time_s, estimate)
        elif msg_id == streams.MSG_LOCAL_POSITION_NED:
            msg = messages.local_position_ned(sample.time_s, estimate)
        elif msg_id == streams.MSG_ODOMETRY:
            msg = messages.odometry(sample.time_s, estimate, self._estimator_resets)
        elif msg_id == streams.MSG_NAMED_VALUE_INT:
            msg = status_messages.estimator_flags(sample.time_s, estimate)
        else:
            raise KeyError(f"message {msg_id} is not sample-driven")
        built[key] = msg
        return msg

    def _build_once(self, link: Link, msg_id: int) -> tuple[int, Any | None]:
        """A one-shot message for REQUEST_MESSAGE, with the MAV_RESULT to acknowledge."""
        if msg_id == streams.MSG_HEARTBEAT:
            return commands.MAV_RESULT_ACCEPTED, status_messages.heartbeat(self._health)
        if msg_id == streams.MSG_SYS_STATUS:
            return commands.MAV_RESULT_ACCEPTED, status_messages.sys_status(self._health)
        if msg_id == streams.MSG_AUTOPILOT_VERSION:
            return commands.MAV_RESULT_ACCEPTED, status_messages.autopilot_version()
        if msg_id == streams.MSG_NAMED_VALUE_FLOAT:
            heading = self._heading_rad()
            if math.isfinite(heading):
                msg = status_messages.named_value_float(
                    self._clock(), status_messages.MAG_HEADING_NAME, heading
                )
                return commands.MAV_RESULT_ACCEPTED, msg
            if self._health is not None and not self._health.mag_present:
                return commands.MAV_RESULT_FAILED, None  # no magnetometer: waiting will not help
            return commands.MAV_RESULT_TEMPORARILY_REJECTED, None
        if msg_id in streams.SAMPLE_DRIVEN:
            if self._sample is None or self._estimate is None:
                return commands.MAV_RESULT_TEMPORARILY_REJECTED, None
            msg = self._sample_message(link, msg_id, {})
            if msg is None:
                return commands.MAV_RESULT_FAILED, None  # RAW_IMU without a raw record
            return commands.MAV_RESULT_ACCEPTED, msg
        return commands.MAV_RESULT_DENIED, None

    def _handle(self, link: Link, msg: Any, requests: list[EndpointRequest]) -> None:
        src_system, src_component = msg.get_srcSystem(), msg.get_srcComponent()
        us = (self._settings.system_id, self._settings.component_id)
        if (src_system, src_component) == us:
            return  # our own packets looped back
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            self._handle_command(link, commands.from_command_long(msg), requests)
        elif kind == "COMMAND_INT":
            self._handle_command(link, commands.from_command_int(msg), requests)
        elif kind == "REQUEST_DATA_STREAM":
            self._handle_request_data_stream(link, msg)
        elif kind == "PING" and msg.target_system == 0 and msg.target_component == 0:
            # A request (targets 0); a PING with targets is someone's response: not for us.
            link.send(status_messages.ping_reply(msg.time_usec, msg.seq, src_system, src_component))

    def _handle_command(
        self, link: Link, cmd: commands.Command, requests: list[EndpointRequest]
    ) -> None:
        system_id, component_id = self._settings.system_id, self._settings.component_id
        if not commands.addressed_to_us(
            cmd.target_system, cmd.target_component, system_id, component_id
        ):
            return
        outcome = commands.handle_command(cmd, link, component_id)
        link.send(
            status_messages.command_ack(
                cmd.command, outcome.result, cmd.source_system, cmd.source_component
            )
        )
        for reply in outcome.replies:
            link.send(reply)
        if outcome.reset_estimator:
            # Counted here, where the reset is decided: the pipeline acts on the request before
            # the next publish, so every ODOMETRY after it carries the new count.
            self._estimator_resets += 1
            requests.append(ResetEstimator(cmd.source_system, cmd.source_component, link.url))

    def _handle_request_data_stream(self, link: Link, msg: Any) -> None:
        system_id, component_id = self._settings.system_id, self._settings.component_id
        if not commands.addressed_to_us(
            msg.target_system, msg.target_component, system_id, component_id
        ):
            return
        group = int(msg.req_stream_id)
        if group == streams.DATA_STREAM_ALL:
            msg_ids = [i for ids in streams.DATA_STREAM_GROUPS.values() for i in ids]
        elif group in streams.DATA_STREAM_GROUPS:
            msg_ids = list(streams.DATA_STREAM_GROUPS[group])
        else:
            log.debug("REQUEST_DATA_STREAM for group %d, which we do not send", group)
            return
        rate_hz: float | None
        if msg.start_stop == 0:
            rate_hz = 0.0
        elif msg.req_message_rate == 0:
            rate_hz = None  # "start" without a rate: the configured defaults
        else:
            rate_hz = float(msg.req_message_rate)
        link.schedule.set_group_rate(msg_ids, rate_hz)
