"""The bridge's settings tree: one frozen dataclass per stage, gathered in ``PipelineSettings``.

Each stage owns its settings type (``UnitsSettings``, ``TimebaseSettings``, ``EndpointSettings``,
``EkfSettings``, ``Report2015Settings``); this module only gathers them, so the config file
(``bridge.config``), the MAVLink parameters (``bridge.parameters``) and the CLI all work on the
same tree. Both estimators' settings are kept, whichever one runs, so switching estimator keeps
each one's tuning.

Each field's unit, range and MAVLink parameter name sit next to it (``bridge.settings_meta``);
``field_meta`` and ``field_description`` read them for any settings class of the tree, and
supply them for ``EndpointSettings``, whose module declares plain fields.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from bridge.calibration.model import IDENTITY_CALIBRATION, CalibrationSet
from bridge.fusion.ekf_settings import DEFAULT_EKF_SETTINGS, EkfSettings
from bridge.fusion.interface import DEFAULT_ESTIMATOR, estimator_names
from bridge.fusion.report2015 import DEFAULT_REPORT2015_SETTINGS, Report2015Settings
from bridge.mavlink.endpoint import DEFAULT_ENDPOINT_SETTINGS, EndpointSettings
from bridge.protocol.decoder import FORMATS
from bridge.settings_meta import SettingMeta, field_docs, meta_of, setting
from bridge.timebase import DEFAULT_TIMEBASE_SETTINGS, TimebaseSettings
from bridge.units import DEFAULT_UNITS_SETTINGS, UnitsSettings

EstimatorSettings = EkfSettings | Report2015Settings

ESTIMATOR_NUMBERS: Mapping[int, str] = {0: "ekf", 1: "report2015"}
"""AHRS_ESTIMATOR's values: a fixed number per estimator, so a saved parameter file keeps its
meaning when estimators are added (a test checks that every registered one has a number)."""


@dataclass(frozen=True)
class PipelineSettings:
    """Everything the pipeline is built from. Times in s."""

    fmt: str = setting("auto", allowed=FORMATS)
    """Wire format: "auto" (detect), "binary" or "text"."""
    estimator: str = setting(
        DEFAULT_ESTIMATOR,
        param="AHRS_ESTIMATOR",
        values=ESTIMATOR_NUMBERS,
        label="Estimator (fusion algorithm)",
        group="Estimator",
    )
    """Which estimator runs (``bridge.fusion.interface.ESTIMATORS``): "ekf", the error-state
    Kalman filter, or "report2015", the 2015 report's Kalman and complementary filters."""
    ekf: EkfSettings = DEFAULT_EKF_SETTINGS
    report2015: Report2015Settings = DEFAULT_REPORT2015_SETTINGS
    units: UnitsSettings = DEFAULT_UNITS_SETTINGS
    timebase: TimebaseSettings = DEFAULT_TIMEBASE_SETTINGS
    endpoint: EndpointSettings = DEFAULT_ENDPOINT_SETTINGS
    calibration: CalibrationSet = IDENTITY_CALIBRATION
    """The calibration in force at start (loaded from the calibration file)."""
    link_timeout_s: float = setting(0.5, unit="s", minimum=0.01, maximum=60.0)
    """No sample for this long: the sensors are reported unhealthy."""
    mag_timeout_s: float = setting(0.5, unit="s", minimum=0.01, maximum=60.0)
    """No fresh magnetometer reading for this long: the compass is reported unhealthy."""
    info_retry_s: float = setting(0.5, unit="s", minimum=0.01, maximum=60.0)
    """How often INFO is requested again while the device has not sent it."""
    info_wait_s: float = setting(2.0, unit="s", minimum=0.0, maximum=60.0)
    """Binary samples before INFO are held back this long; then the text-format ranges are
    assumed (with a warning) so that a firmware which never answers still gives data."""
    health_interval_s: float = setting(1.0, unit="s", minimum=0.01, maximum=60.0)
    """How often link health (and the drop rate over the interval) is handed to the endpoint."""
    read_timeout_s: float = setting(0.01, unit="s", minimum=0.0, maximum=1.0)
    """How long one read of the byte source waits for data."""
    idle_read_timeout_s: float = setting(0.05, unit="s", minimum=0.0, maximum=1.0)
    """While no sample has come for ``link_timeout_s`` (the device silent, unplugged or not
    sending yet): how long one read waits, and how seldom the loop's fixed work (MAVLink input,
    health, reconnecting) runs. A bridge left running without its device then wakes about 20
    times a second instead of 100; bytes from the device still wake it at once, and a ground
    station's command waits at most this long."""
    read_hold_max_s: float = setting(0.02, unit="s", minimum=0.0, maximum=0.05)
    """Longest the loop leaves the device's bytes waiting while no MAVLink stream is due for
    the samples they carry, so that one turn handles several frames (0: handle every frame as
    it arrives, and no read waits for the due frame's bytes either: ``bridge.loop_timing``). A
    stream due soon, or a ground station asking for every sample, ends the wait early: the
    sample a message carries is still read at once. 20 ms spans the default
    50 Hz streams' gap in one wait; at 1 kHz that leaves about 640 bytes of binary frames (1.3
    KB of text lines) waiting, well inside the 4 KB the kernel's tty layer holds for a reader."""

    def __post_init__(self) -> None:
        if self.estimator not in estimator_names():
            raise ValueError(
                f"unknown estimator {self.estimator!r}; expected one of: "
                f"{', '.join(estimator_names())}"
            )

    @property
    def estimator_settings(self) -> EstimatorSettings:
        """The settings of the estimator that runs."""
        return self.report2015 if self.estimator == "report2015" else self.ekf


DEFAULT_PIPELINE_SETTINGS = PipelineSettings()


_RATE = SettingMeta(unit="Hz", minimum=0.0, maximum=1000.0, group="Streams")
ENDPOINT_META: Mapping[str, SettingMeta] = {
    "outputs": SettingMeta(),
    "system_id": SettingMeta(minimum=1, maximum=255),
    "component_id": SettingMeta(minimum=1, maximum=255),
    "imu_rate_hz": dataclasses.replace(_RATE, param="SR_IMU_HZ", label="IMU messages rate"),
    "attitude_rate_hz": dataclasses.replace(
        _RATE, param="SR_ATT_HZ", label="Attitude messages rate"
    ),
    "position_rate_hz": dataclasses.replace(
        _RATE, param="SR_POS_HZ", label="Position messages rate"
    ),
    "heartbeat_rate_hz": dataclasses.replace(
        _RATE, param="SR_HB_HZ", label="Heartbeat rate", minimum=0.2, maximum=10.0
    ),
    "sys_status_rate_hz": dataclasses.replace(_RATE, param="SR_SYS_HZ", label="SYS_STATUS rate"),
    "mag_heading_rate_hz": dataclasses.replace(
        _RATE, param="SR_MAGHDG_HZ", label="Magnetic heading (MAG_HDG) rate"
    ),
    "estimator_flags_rate_hz": dataclasses.replace(
        _RATE, param="SR_ESTFLAG_HZ", label="Estimator flags (EST_FLAGS) rate"
    ),
}
"""``EndpointSettings``' metadata (its module declares plain fields). Stream rates are the
defaults a ground station's SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM overrides per
connection; the heartbeat cannot be switched off, or ground stations lose the bridge."""

ENDPOINT_DOCS: Mapping[str, str] = {
    "outputs": "Where the endpoint sends: pymavlink connection strings (udpin:, udpout:, tcp:, "
    "tcpin:HOST:PORT or a serial device[,baud]).",
    "system_id": "MAVLink system id of the bridge.",
    "component_id": "MAVLink component id of the bridge (1: QGroundControl and MAVSDK only treat "
    "component 1 as a vehicle; 200, MAV_COMP_ID_IMU, beside an autopilot).",
    "imu_rate_hz": "Default rate of RAW_IMU, SCALED_IMU and HIGHRES_IMU, Hz (0: off until a "
    "ground station asks).",
    "attitude_rate_hz": "Default rate of ATTITUDE and ATTITUDE_QUATERNION, Hz (0: off until a "
    "ground station asks).",
    "position_rate_hz": "Default rate of LOCAL_POSITION_NED and ODOMETRY, Hz (0: off until a "
    "ground station asks).",
    "heartbeat_rate_hz": "Rate of HEARTBEAT, Hz (MAVLink expects 1 Hz).",
    "sys_status_rate_hz": "Default rate of SYS_STATUS, Hz (0: off until a ground station asks).",
    "mag_heading_rate_hz": "Default rate of the MAG_HDG NAMED_VALUE_FLOAT (tilt-compensated "
    "magnetic heading), Hz (0: off until a ground station asks).",
    "estimator_flags_rate_hz": "Default rate of the EST_FLAGS NAMED_VALUE_INT, Hz; it is also "
    "sent at once whenever the flags change, unless its stream is off.",
}


def field_meta(cls: type, name: str) -> SettingMeta:
    """The metadata of field ``name`` of settings class ``cls`` (empty when it has none)."""
    if cls is EndpointSettings:
        if name in ENDPOINT_META:
            return ENDPOINT_META[name]
        # A stream rate added to the endpoint without metadata here: checked as a rate.
        return _RATE if name.endswith("_rate_hz") else SettingMeta()
    f = _fields(cls)[name]
    return meta_of(f) or SettingMeta()


def field_description(cls: type, name: str) -> str:
    """The description of field ``name`` of settings class ``cls`` (its attribute docstring)."""
    if cls is EndpointSettings:
        return ENDPOINT_DOCS.get(name, "")
    return field_docs(cls).get(name, "")


def _fields(cls: type) -> dict[str, dataclasses.Field[Any]]:
    return {f.name: f for f in dataclasses.fields(cls)}
