"""The message registry: one row per message the endpoint sends, instead of a branch per message.

A row says how the message is built (from ``Published``, what the endpoint last got from the
pipeline), what drives it (``SAMPLE``: checked once per sample in ``publish`` and stamped with
the sample's time; ``CLOCK``: checked in ``tick`` on the endpoint clock; ``ONCE``: only on
request), which ``EndpointSettings`` field holds its default rate, which REQUEST_DATA_STREAM
group it belongs to, and what REQUEST_MESSAGE answers when it cannot be built. The rows'
order is the sending order within one ``publish`` or ``tick``.

Adding a message is adding a row: the stream schedule, SET_MESSAGE_INTERVAL,
GET_MESSAGE_INTERVAL, REQUEST_MESSAGE and REQUEST_DATA_STREAM all read this table.
"""

from __future__ import annotations

import enum
import math
import operator
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from pymavlink.dialects.v20 import all as dialect
from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink import messages, status_messages, wire
from bridge.records import Estimate, EstimatorFlags, ImuSample, LinkHealth


class CalibrationView(Protocol):
    """What the message builders need from the calibration protocol."""

    @property
    def calibrating(self) -> bool:
        """A calibration runs (HEARTBEAT says MAV_STATE_CALIBRATING)."""
        ...

    @property
    def compass_running(self) -> bool:
        """A compass calibration collects readings (MAG_CAL_PROGRESS has something to say)."""
        ...

    def mag_cal_progress(self, mag_ut: np.ndarray | None) -> Any | None:
        """MAG_CAL_PROGRESS while a compass calibration runs, else None."""
        ...

    def mag_cal_report(self) -> Any | None:
        """The latest MAG_CAL_REPORT, None before any compass calibration finished."""
        ...


class _NoCalibration:
    calibrating = False
    compass_running = False

    def mag_cal_progress(self, mag_ut: np.ndarray | None) -> Any | None:
        return None

    def mag_cal_report(self) -> Any | None:
        return None


@dataclass(slots=True)
class Published:
    """What the endpoint last got from the pipeline: the state every builder reads."""

    sample: ImuSample | None = None
    estimate_fn: Callable[[], Estimate] | None = None
    """Builds the current sample's estimate, the first time a message needs it."""
    built: Estimate | None = None
    flags: EstimatorFlags = EstimatorFlags.NONE
    """The estimator's flags at the current sample (read every sample, without an estimate)."""
    mag_ut: np.ndarray | None = None
    """The latest magnetometer reading (uT, held between fresh ones), None if never."""
    mag_seq: int = 0
    """Fresh magnetometer readings seen; HIGHRES_IMU flags the field only when it moved."""
    health: LinkHealth | None = None
    estimator_resets: int = 0
    """ResetEstimator requests issued (ODOMETRY.reset_counter mod 256)."""
    calibration: CalibrationView = field(default_factory=_NoCalibration)

    @property
    def estimate(self) -> Estimate | None:
        """The current sample's estimate (None before the first sample), built at most once."""
        if self.estimate_fn is not None:
            self.built, self.estimate_fn = self.estimate_fn(), None
        return self.built

    def set_estimate(
        self, estimate: Estimate | Callable[[], Estimate], flags: EstimatorFlags | None
    ) -> None:
        """A new sample's estimate, or what builds it (then ``flags`` must be given)."""
        if isinstance(estimate, Estimate):
            self.built, self.estimate_fn, self.flags = estimate, None, estimate.flags
        else:
            if flags is None:
                raise ValueError("an estimate built later needs the estimator's flags now")
            self.built, self.estimate_fn, self.flags = None, estimate, flags

    @property
    def heading_rad(self) -> float:
        return math.nan if self.estimate is None else float(self.estimate.mag_heading_rad)


Builder = Callable[[Published, float, bool], Any]
"""(state, time_s, mag_updated) -> message, or None when there is nothing to send."""
Request = Callable[[Published, float], tuple[int, Any]]
"""(state, clock_s) -> (MAV_RESULT, message or None) for REQUEST_MESSAGE."""
Fields = Callable[[Published, float, bool], "tuple[Any, ...] | None"]
"""(state, time_s, mag_updated) -> the message's field values in wire order, or None when
there is nothing to send."""


@dataclass(frozen=True, slots=True)
class WireForm:
    """How a sample-driven message is sent without a pymavlink object (``bridge.mavlink.wire``):
    its pymavlink class (id, CRC extra, ``struct``) and what gives its field values. The row's
    ``build`` makes the same message as an object, from the same values."""

    cls: Any
    fields: Fields

    def build(self, state: Published, time_s: float, mag_updated: bool) -> Any:
        """The row's message as a pymavlink object, made from the same field values."""
        fields = self.fields(state, time_s, mag_updated)
        return None if fields is None else wire.message(self.cls, fields)


class Driver(enum.Enum):
    SAMPLE = "sample"
    """Checked once per sample in ``publish``; stamped with the sample's time."""
    CLOCK = "clock"
    """Checked in ``tick`` on the endpoint clock, with or without samples."""
    ONCE = "once"
    """Only sent when a ground station asks (REQUEST_MESSAGE)."""


@dataclass(frozen=True, slots=True)
class MessageRow:
    """One message the endpoint sends. ``rate_field`` names the ``EndpointSettings`` field with
    its default rate (None for ``ONCE`` rows); ``stream_group`` its MAV_DATA_STREAM (None:
    REQUEST_DATA_STREAM does not touch it); ``unavailable`` the REQUEST_MESSAGE result when
    ``build`` gives None; ``mag_flagged`` rows get ``mag_updated`` per connection;
    ``change_key`` rows are also sent at once (unless stopped) when the key changes;
    ``request`` replaces the default REQUEST_MESSAGE handling; ``active`` (clock-driven rows)
    says whether the message has anything to send: while it is False the stream is dormant
    (``StreamSchedule.set_dormant``) and wakes nobody."""

    msg_id: int
    driver: Driver
    build: Builder
    rate_field: str | None = None
    stream_group: int | None = None
    unavailable: int = mavlink2.MAV_RESULT_FAILED
    mag_flagged: bool = False
    change_key: Callable[[Published], Hashable] | None = None
    request: Request | None = None
    wire: WireForm | None = None
    active: Callable[[Published], bool] | None = None

    @property
    def name(self) -> str:
        """The message's name in the dialect (RAW_IMU, MAG_CAL_PROGRESS, ...)."""
        return str(dialect.mavlink_map[self.msg_id].msgname)

    def answer_request(
        self, state: Published, clock_s: float, mag_updated: bool
    ) -> tuple[int, Any]:
        """(MAV_RESULT, message or None) for a REQUEST_MESSAGE of this row."""
        if self.request is not None:
            return self.request(state, clock_s)
        if self.driver is Driver.SAMPLE:
            if state.sample is None or state.estimate is None:
                return mavlink2.MAV_RESULT_TEMPORARILY_REJECTED, None
            time_s = state.sample.time_s
        else:
            time_s = clock_s
        msg = self.build(state, time_s, mag_updated)
        if msg is None:
            return self.unavailable, None
        return mavlink2.MAV_RESULT_ACCEPTED, msg


# Builders. Sample rows are only built once a sample and an estimate have arrived (the
# asserts say so to mypy without a call: publish runs them for every message).


def _raw_imu_fields(s: Published, t: float, mag_updated: bool) -> tuple[Any, ...] | None:
    assert s.sample is not None
    return messages.raw_imu_fields(s.sample)


def _scaled_imu_fields(s: Published, t: float, mag_updated: bool) -> tuple[Any, ...]:
    assert s.sample is not None
    return messages.scaled_imu_fields(s.sample, s.mag_ut)


def _highres_imu_fields(s: Published, t: float, mag_updated: bool) -> tuple[Any, ...]:
    assert s.sample is not None
    return messages.highres_imu_fields(s.sample, s.mag_ut, mag_updated)


def _attitude_fields(s: Published, t: float, mag_updated: bool) -> tuple[Any, ...]:
    assert s.estimate is not None
    return messages.attitude_fields(t, s.estimate)


def _attitude_quaternion_fields(s: Published, t: float, mag_updated: bool) -> tuple[Any, ...]:
    assert s.estimate is not None
    return messages.attitude_quaternion_fields(t, s.estimate)


def _local_position_ned_fields(s: Published, t: float, mag_updated: bool) -> tuple[Any, ...]:
    assert s.estimate is not None
    return messages.local_position_ned_fields(t, s.estimate)


def _odometry(s: Published, t: float, mag_updated: bool) -> Any:
    assert s.estimate is not None
    return messages.odometry(t, s.estimate, s.estimator_resets)


def _estimator_flags(s: Published, t: float, mag_updated: bool) -> Any:
    assert s.estimate is not None
    return status_messages.estimator_flags(t, s.estimate)


_FLAGS_KEY = operator.attrgetter("flags")
"""The estimator flags, without building the estimate; a C-level getter, not a Python
function, since publish reads it for every sample."""


def _heartbeat(s: Published, t: float, mag_updated: bool) -> Any:
    return status_messages.heartbeat(s.health, s.calibration.calibrating)


def _sys_status(s: Published, t: float, mag_updated: bool) -> Any:
    return status_messages.sys_status(s.health)


def _mag_heading(s: Published, t: float, mag_updated: bool) -> Any:
    heading = s.heading_rad
    if not math.isfinite(heading):
        return None  # no heading: the stream skips this slot
    return status_messages.named_value_float(t, status_messages.MAG_HEADING_NAME, heading)


def _request_mag_heading(s: Published, clock_s: float) -> tuple[int, Any]:
    msg = _mag_heading(s, clock_s, False)
    if msg is not None:
        return mavlink2.MAV_RESULT_ACCEPTED, msg
    if s.health is not None and not s.health.mag_present:
        return mavlink2.MAV_RESULT_FAILED, None  # no magnetometer: waiting will not help
    return mavlink2.MAV_RESULT_TEMPORARILY_REJECTED, None


def _mag_cal_progress(s: Published, t: float, mag_updated: bool) -> Any:
    return s.calibration.mag_cal_progress(s.mag_ut)


def _compass_running(s: Published) -> bool:
    return s.calibration.compass_running


def _mag_cal_report(s: Published, t: float, mag_updated: bool) -> Any:
    return s.calibration.mag_cal_report()


def _autopilot_version(s: Published, t: float, mag_updated: bool) -> Any:
    return status_messages.autopilot_version()


SAMPLE, CLOCK, ONCE = Driver.SAMPLE, Driver.CLOCK, Driver.ONCE
RAW_SENSORS = mavlink2.MAV_DATA_STREAM_RAW_SENSORS
EXTENDED_STATUS = mavlink2.MAV_DATA_STREAM_EXTENDED_STATUS
POSITION = mavlink2.MAV_DATA_STREAM_POSITION
EXTRA1 = mavlink2.MAV_DATA_STREAM_EXTRA1
TEMPORARILY = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED


def _wire_row(
    cls: Any, fields: Fields, rate_field: str, stream_group: int, mag_flagged: bool = False
) -> MessageRow:
    """A sample-driven row sent from its field values, its object made from the same values."""
    form = WireForm(cls, fields)
    return MessageRow(
        cls.id, SAMPLE, form.build, rate_field, stream_group, mag_flagged=mag_flagged, wire=form
    )


M = mavlink2
ROWS: tuple[MessageRow, ...] = (
    # Sample-driven, in sending order. RAW_IMU fails without a raw record (replays of SI data).
    _wire_row(M.MAVLink_raw_imu_message, _raw_imu_fields, "imu_rate_hz", RAW_SENSORS),
    _wire_row(M.MAVLink_scaled_imu_message, _scaled_imu_fields, "imu_rate_hz", RAW_SENSORS),
    _wire_row(
        M.MAVLink_highres_imu_message,
        _highres_imu_fields,
        "imu_rate_hz",
        RAW_SENSORS,
        mag_flagged=True,
    ),
    _wire_row(M.MAVLink_attitude_message, _attitude_fields, "attitude_rate_hz", EXTRA1),
    _wire_row(
        M.MAVLink_attitude_quaternion_message,
        _attitude_quaternion_fields,
        "attitude_rate_hz",
        EXTRA1,
    ),
    _wire_row(
        M.MAVLink_local_position_ned_message,
        _local_position_ned_fields,
        "position_rate_hz",
        POSITION,
    ),
    MessageRow(M.MAVLINK_MSG_ID_ODOMETRY, SAMPLE, _odometry, "position_rate_hz", POSITION),
    MessageRow(  # EST_FLAGS
        M.MAVLINK_MSG_ID_NAMED_VALUE_INT,
        SAMPLE,
        _estimator_flags,
        "estimator_flags_rate_hz",
        EXTENDED_STATUS,
        change_key=_FLAGS_KEY,
    ),
    # Clock-driven, in sending order.
    MessageRow(M.MAVLINK_MSG_ID_HEARTBEAT, CLOCK, _heartbeat, "heartbeat_rate_hz"),
    MessageRow(
        M.MAVLINK_MSG_ID_SYS_STATUS, CLOCK, _sys_status, "sys_status_rate_hz", EXTENDED_STATUS
    ),
    MessageRow(  # MAG_HDG
        M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
        CLOCK,
        _mag_heading,
        "mag_heading_rate_hz",
        request=_request_mag_heading,
    ),
    # Only while a compass calibration runs (ardupilotmega.xml); in no stream group, so
    # MAVProxy's "all streams at 4 Hz" leaves it at its own rate.
    MessageRow(
        dialect.MAVLINK_MSG_ID_MAG_CAL_PROGRESS,
        CLOCK,
        _mag_cal_progress,
        "mag_cal_progress_rate_hz",
        unavailable=TEMPORARILY,
        active=_compass_running,  # 10 Hz of wake-ups for nothing otherwise
    ),
    # On request only.
    MessageRow(M.MAVLINK_MSG_ID_MAG_CAL_REPORT, ONCE, _mag_cal_report, unavailable=TEMPORARILY),
    MessageRow(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, ONCE, _autopilot_version),
)

BY_ID: dict[int, MessageRow] = {row.msg_id: row for row in ROWS}
PERIODIC: tuple[MessageRow, ...] = tuple(row for row in ROWS if row.driver is not ONCE)
"""Rows with a stream schedule (a default rate)."""
SAMPLE_ROWS: tuple[MessageRow, ...] = tuple(row for row in ROWS if row.driver is SAMPLE)
CLOCK_ROWS: tuple[MessageRow, ...] = tuple(row for row in ROWS if row.driver is CLOCK)
SAMPLE_DRIVEN: frozenset[int] = frozenset(row.msg_id for row in SAMPLE_ROWS)
GATED_CLOCK_STREAMS: tuple[tuple[int, Callable[[Published], bool]], ...] = tuple(
    (row.msg_id, row.active) for row in CLOCK_ROWS if row.active is not None
)
"""(id, active) of the clock-driven rows that are dormant while they have nothing to send."""


def _stream_groups() -> dict[int, tuple[int, ...]]:
    groups: dict[int, tuple[int, ...]] = {}
    for row in PERIODIC:
        if row.stream_group is not None:
            groups[row.stream_group] = (*groups.get(row.stream_group, ()), row.msg_id)
    return groups


DATA_STREAM_GROUPS: dict[int, tuple[int, ...]] = _stream_groups()
"""REQUEST_DATA_STREAM groups, modelled on ArduPilot's (RAW_IMU in RAW_SENSORS, SYS_STATUS in
EXTENDED_STATUS, LOCAL_POSITION_NED in POSITION, ATTITUDE in EXTRA1); ODOMETRY, the position
with its covariances, goes with LOCAL_POSITION_NED, and the estimator flags with SYS_STATUS.
MAV_DATA_STREAM_ALL (0) means all of them."""
DATA_STREAM_ALL = mavlink2.MAV_DATA_STREAM_ALL
