"""Typed records handed from one pipeline stage to the next.

Every stage imports its input and output types from here and nothing from the stages around it,
so data flows one way: source bytes -> frames (``RawSample``, ``DeviceInfo``, ``DeviceText``)
-> units (``ImuSample``) -> calibration (``ImuSample``) -> estimator -> MAVLink endpoint.

Frames: raw records are in the sensor's own axes (MPU-9250 accel/gyro axes, AK8963 axes for the
magnetometer). ``ImuSample`` is in the vehicle body frame FRD (x forward, y right, z down).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

STANDARD_GRAVITY_MPS2 = 9.80665
"""Conventional g, used to convert the accelerometer's g-based ranges to m/s^2."""


class MagStatus(enum.IntFlag):
    """Bits of the SAMPLE packet's ``mag_status`` byte (see firmware/PROTOCOL.md)."""

    NEW = 0x01
    """The magnetometer values were read in this sample (AK8963 ST1.DRDY was set)."""
    OVERRUN = 0x02
    """AK8963 ST1.DOR: at least one magnetometer sample was skipped before this one."""
    OVERFLOW = 0x04
    """AK8963 ST2.HOFL: the field exceeded the measurement range; the values are invalid."""
    ERROR = 0x08
    """The magnetometer did not answer on the bus; the values are stale or zero."""


GYRO_RANGES_DPS: tuple[int, ...] = (250, 500, 1000, 2000)
"""Gyro full-scale ranges selected by GYRO_CONFIG FS_SEL codes 0..3 (deg/s)."""
ACCEL_RANGES_G: tuple[int, ...] = (2, 4, 8, 16)
"""Accel full-scale ranges selected by ACCEL_CONFIG AFS_SEL codes 0..3 (g)."""


@dataclass(frozen=True, slots=True)
class RawSample:
    """One sensor reading exactly as the device sent it, in raw counts and sensor axes.

    ``seq`` and ``time_us`` are ``None`` for the text format, which carries neither.
    ``arrival_s`` is when the bridge received the end of the frame, on the bridge clock
    (seconds since bridge start).
    """

    accel: tuple[int, int, int]
    gyro: tuple[int, int, int]
    mag: tuple[int, int, int]
    temperature: int | None = None
    """MPU-9250 TEMP_OUT counts; None when the format does not carry it."""
    mag_status: int = int(MagStatus.NEW)
    time_us: int | None = None
    """Firmware ``micros()`` at data-ready, 32-bit, wraps every 71.6 min."""
    seq: int | None = None
    """Packet sequence number, 16-bit, wraps; gaps mean lost samples."""
    arrival_s: float = 0.0
    lost_before: int = 0
    """Packets lost (sequence gap) since the previous sample, as the frame decoder counted them;
    always 0 for the text format and for the first sample after a device restart."""


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    """What the firmware reports about itself and its sensor configuration (INFO packet)."""

    protocol_version: int = 1
    firmware_version: tuple[int, int, int] = (0, 0, 0)
    who_am_i: int = 0x71
    """MPU WHO_AM_I: 0x71 MPU-9250, 0x73 MPU-9255."""
    ak8963_wia: int = 0x48
    asa: tuple[int, int, int] = (128, 128, 128)
    """AK8963 fuse-ROM sensitivity adjustment; 128 means no adjustment."""
    gyro_fs_code: int = 0
    accel_fs_code: int = 0
    dlpf_cfg: int = 3
    rate_hz: int = 200
    mag_mode: int = 0x16
    """AK8963 CNTL1 value in use (0x16: 16-bit continuous 100 Hz)."""
    flags: int = 0x01
    """bit 0: magnetometer present and answering."""
    arrival_s: float = 0.0

    @property
    def gyro_range_dps(self) -> int:
        return GYRO_RANGES_DPS[self.gyro_fs_code & 3]

    @property
    def accel_range_g(self) -> int:
        return ACCEL_RANGES_G[self.accel_fs_code & 3]

    @property
    def mag_present(self) -> bool:
        return bool(self.flags & 0x01)


@dataclass(frozen=True, slots=True)
class DeviceText:
    """A log line or error the firmware sent (TEXT packet); severity as MAV_SEVERITY (0..7)."""

    severity: int
    text: str
    arrival_s: float = 0.0


class HostCommandType(enum.IntEnum):
    """Host-to-firmware packet types (see firmware/PROTOCOL.md)."""

    SET_RATE = 0x81
    SET_RANGES = 0x82
    REQUEST_INFO = 0x83
    SET_FORMAT = 0x84


@dataclass(frozen=True, slots=True)
class HostCommand:
    """A command the bridge sends to the firmware.

    ``rate_hz`` for SET_RATE; ``gyro_fs_code``/``accel_fs_code``/``dlpf_cfg`` for SET_RANGES;
    ``text_format`` for SET_FORMAT (True: the report's text lines, False: binary).
    """

    type: HostCommandType
    rate_hz: int = 0
    gyro_fs_code: int = 0
    accel_fs_code: int = 0
    dlpf_cfg: int = 0
    text_format: bool = False
    seq: int = 0


Frame = RawSample | DeviceInfo | DeviceText | HostCommand


@dataclass(slots=True)
class ImuSample:
    """One sample in SI units and the body frame FRD, ready for calibration and the estimator.

    ``gyro_rads`` rad/s, ``accel_mps2`` specific force in m/s^2 (reads (0, 0, -g) when level and
    still), ``mag_ut`` microtesla or None when this sample carries no fresh magnetometer reading.
    ``time_s`` is the sample instant on the bridge clock (seconds since bridge start), ``dt_s``
    the time since the previous sample as measured by the firmware clock when it has one.
    """

    time_s: float
    dt_s: float
    gyro_rads: np.ndarray
    accel_mps2: np.ndarray
    mag_ut: np.ndarray | None
    temperature_c: float = math.nan
    raw: RawSample | None = None


class EstimatorFlags(enum.IntFlag):
    """What an estimator knows about its own state, as one bit field.

    Published over MAVLink as NAMED_VALUE_INT "EST_FLAGS" (these bit values), so ground stations
    and the TUI can show them. Bits an estimator does not model stay 0.
    """

    NONE = 0
    INITIALISED = 0x01
    """A usable sample has been processed since start or the last reset."""
    HEADING_FROM_MAG = 0x02
    """Yaw is anchored to the magnetometer (else it is gyro-only, relative to the start)."""
    AT_REST = 0x04
    """The device is still now (rest detection: bias learning and zero-velocity updates)."""
    MAG_DISTURBED = 0x08
    """The magnetic field departs from the learned reference: the compass is not used."""
    YAW_RELATIVE = 0x10
    """Yaw is relative to the heading at start or reset, not to north (report2015 "initial")."""


@dataclass(slots=True)
class Estimate:
    """A snapshot of an estimator's output, as the MAVLink endpoint publishes it.

    ``quaternion`` (w, x, y, z) rotates body FRD vectors into NED. ``euler_rad`` is
    (roll, pitch, yaw). ``rates_rads`` are body rates with the estimated gyro bias removed.
    ``velocity_mps``/``position_m`` are NED. Covariances are None where the estimator has none.
    ``mag_heading_rad`` is the latest tilt-compensated magnetic heading (NaN without a compass).
    ``flags`` the estimator's state bits (``EstimatorFlags``).
    """

    time_s: float
    quaternion: np.ndarray
    euler_rad: np.ndarray
    rates_rads: np.ndarray
    velocity_mps: np.ndarray
    position_m: np.ndarray
    mag_heading_rad: float = math.nan
    attitude_covariance: np.ndarray | None = None
    velocity_covariance: np.ndarray | None = None
    position_covariance: np.ndarray | None = None
    flags: EstimatorFlags = EstimatorFlags.NONE


@dataclass(frozen=True, slots=True)
class LinkHealth:
    """The device link as the MAVLink endpoint reports it in SYS_STATUS and HEARTBEAT.

    ``errors_comm`` counts corrupt frames since start; ``drop_rate_comm`` is the share of
    samples lost to sequence gaps over the last reporting interval, in 0.01 % (0..10000).
    The SYS_STATUS error counters, all since start and saturating at 65535:

    - ``samples_lost`` (``errors_count1``): device samples lost to sequence gaps;
    - ``link_interruptions`` (``errors_count2``): disconnects and silent periods of the device;
    - ``device_restarts`` (``errors_count3``): sequence restarts (the firmware rebooted);
    - ``mavlink_rejected`` (``errors_count4``): MAVLink packets the endpoint rejected.

    ``logging_present``/``logging_healthy``: a recorder is running and writing
    (MAV_SYS_STATUS_LOGGING). ``reason`` says in a few words why something is unhealthy
    ("" when all is well): the link, unusable input, the firmware clock, the estimate.
    """

    device_connected: bool = False
    gyro_healthy: bool = False
    accel_healthy: bool = False
    mag_present: bool = True
    mag_healthy: bool = False
    ahrs_healthy: bool = False
    errors_comm: int = 0
    drop_rate_comm: int = 0
    samples_lost: int = 0
    link_interruptions: int = 0
    device_restarts: int = 0
    mavlink_rejected: int = 0
    logging_present: bool = False
    logging_healthy: bool = True
    reason: str = ""


class CalibrationKind(enum.Enum):
    """The calibrations the bridge runs (``bridge.calibration``), as ground stations start them."""

    GYRO = "gyro"
    """Gyro bias over a still window (MAV_CMD_PREFLIGHT_CALIBRATION param1 = 1)."""
    ACCEL = "accel"
    """Six-position accelerometer calibration: offsets, scales, misalignment (param5 = 1)."""
    LEVEL = "level"
    """Level trim: the roll and pitch the device reads when the vehicle is level (param5 = 2)."""
    SIMPLE_ACCEL = "simple-accel"
    """Accelerometer offsets from one still, level position (param5 = 4)."""
    COMPASS = "compass"
    """Magnetometer ellipsoid fit while the device is turned through all orientations
    (MAV_CMD_DO_START_MAG_CAL, or param2 = 1)."""
    COMPASS_MINMAX = "compass-minmax"
    """The 2015 report's magnetometer min/max method (offsets and per-axis scales)."""
    GYRO_SCALE = "gyro-scale"
    """Gyro scale factors from a known number of full turns about each axis."""


class AccelPosition(enum.IntEnum):
    """ACCELCAL_VEHICLE_POS (MAV_CMD_ACCELCAL_VEHICLE_POS param1), ArduPilot's numbering."""

    LEVEL = 1
    LEFT = 2
    RIGHT = 3
    NOSEDOWN = 4
    NOSEUP = 5
    BACK = 6
    SUCCESS = 16777215
    FAILED = 16777216


class CalibrationState(enum.Enum):
    """Where a calibration session is."""

    WAITING = "waiting"
    """Waiting for the person: to put the device in ``position`` and confirm, or to start
    turning it (compass)."""
    COLLECTING = "collecting"
    """Taking samples (the device must do what the last prompt asked)."""
    SUCCESS = "success"
    """Done; ``result`` holds the new calibration set (applied unless it awaits acceptance)."""
    FAILED = "failed"
    """Done without a result; ``message`` says why."""
    CANCELLED = "cancelled"


class CalibrationFailure(enum.Enum):
    """Why a calibration failed, where the protocol tells reasons apart (MAG_CAL_REPORT's
    cal_status: BAD_RADIUS, BAD_ORIENTATION, FAILED)."""

    NONE = "none"
    MOVED = "moved"
    """The device moved while it had to be still."""
    POSITION = "position"
    """The device was not in the orientation asked for."""
    FIT = "fit"
    """The fit did not converge or its residual (fitness) is too large."""
    RADIUS = "radius"
    """The fitted field strength is implausible for the Earth (a magnet nearby)."""
    ORIENTATION = "orientation"
    """The result implies a board orientation other than the configured one."""
    TIMEOUT = "timeout"
    """The person did not finish in time (too little coverage, no confirmation)."""


@dataclass(frozen=True, slots=True)
class CompassFit:
    """The result of a magnetometer fit, as MAG_CAL_REPORT carries it.

    ``fitness`` is the RMS residual in milligauss; offsets in milligauss as ArduPilot reports
    them (the body-frame field is ``S @ (m + ofs)``); ``diag``/``offdiag`` the symmetric soft-iron
    matrix S; ``field_mgauss`` the fitted field strength.
    """

    fitness_mgauss: float
    offsets_mgauss: tuple[float, float, float]
    diag: tuple[float, float, float]
    offdiag: tuple[float, float, float]
    field_mgauss: float


@dataclass(frozen=True, slots=True)
class CalibrationProgress:
    """One report of a running (or finished) calibration session, for the MAVLink endpoint and
    the log.

    ``message`` is what a person should read now (ArduPilot's wording where ground stations
    expect it, e.g. "Place vehicle on its LEFT side and press any key."); ``position`` the
    accelerometer position asked for or being collected; ``completion_pct`` 0..100;
    ``completion_mask`` the 80 sphere sections covered so far (compass; 10 bytes, bit i of byte
    i // 8 for section i); ``result`` the complete new calibration set on SUCCESS; ``fit`` the
    compass fit; ``awaiting_accept`` a compass result that is applied only once accepted.
    """

    kind: CalibrationKind
    state: CalibrationState
    message: str = ""
    position: AccelPosition | None = None
    completion_pct: float = 0.0
    completion_mask: bytes = bytes(10)
    result: object | None = None
    """A ``bridge.calibration.model.CalibrationSet`` (typed loosely: records import no stage)."""
    fit: CompassFit | None = None
    awaiting_accept: bool = False
    failure: CalibrationFailure = CalibrationFailure.NONE

    @property
    def finished(self) -> bool:
        return self.state in (
            CalibrationState.SUCCESS,
            CalibrationState.FAILED,
            CalibrationState.CANCELLED,
        )
