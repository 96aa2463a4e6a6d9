"""Building the calibration protocol's messages from ``CalibrationProgress`` records: the
COMMAND_LONG MAV_CMD_ACCELCAL_VEHICLE_POS the vehicle sends during a six-position
calibration, MAG_CAL_PROGRESS and MAG_CAL_REPORT. Pure functions, no sockets.

These are ArduPilot's messages and commands (``ardupilotmega.xml``: MAG_CAL_PROGRESS,
MAV_CMD_ACCELCAL_VEHICLE_POS, MAV_CMD_DO_*_MAG_CAL; MAG_CAL_REPORT is in common.xml), filled
as ArduPilot's AP_AccelCal and AP_Compass / CompassCalibrator fill them.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import all as dialect
from pymavlink.dialects.v20 import common as mavlink2

from bridge.records import (
    AccelPosition,
    CalibrationFailure,
    CalibrationKind,
    CalibrationProgress,
    CalibrationState,
)

COMPASS_ID = 0
"""The bridge has one magnetometer (the MPU-9250's AK8963)."""
CAL_MASK = 1 << COMPASS_ID
COMPLETION_MASK_BYTES = 10
"""MAG_CAL_PROGRESS.completion_mask: 80 sphere sections, one bit each."""
STEP_TWO_PCT = 100.0 / 3.0
"""ArduPilot's CompassCalibrator reports its first step (the sphere fit's samples) as the
first third of completion_pct and the second (the ellipsoid fit's) as the rest; a progress
past a third is reported as MAG_CAL_RUNNING_STEP_TWO."""
ROTATION_NONE = 0
"""The AK8963 sits in the MPU-9250's package: its orientation to the board never changes."""

LABELS = {
    CalibrationKind.GYRO: "gyro",
    CalibrationKind.ACCEL: "accelerometer",
    CalibrationKind.LEVEL: "level",
    CalibrationKind.SIMPLE_ACCEL: "simple accelerometer",
    CalibrationKind.COMPASS: "compass",
    CalibrationKind.COMPASS_MINMAX: "compass (min/max)",
    CalibrationKind.GYRO_SCALE: "gyro scale",
}
"""What a person reads for each kind in the bridge's own STATUSTEXTs."""

_REPORT_STATUS = {
    CalibrationFailure.RADIUS: mavlink2.MAG_CAL_FAILED_RADIUS,
    CalibrationFailure.ORIENTATION: mavlink2.MAG_CAL_FAILED_ORIENTATION,
}
"""MAG_CAL_REPORT.cal_status for the failures the protocol tells apart (ArduPilot's
BAD_RADIUS 7 and BAD_ORIENTATION 6); every other failure is MAG_CAL_FAILED (5)."""


def position_name(position: int) -> str:
    """LEVEL, LEFT, ... for an ACCELCAL_VEHICLE_POS value, the number otherwise."""
    try:
        return AccelPosition(position).name
    except ValueError:
        return str(position)


def accelcal_vehicle_pos(
    position: int, target_system: int, target_component: int
) -> mavlink2.MAVLink_command_long_message:
    """COMMAND_LONG MAV_CMD_ACCELCAL_VEHICLE_POS with param1 = ``position`` (LEVEL 1 .. BACK 6,
    SUCCESS 16777215, FAILED 16777216), as ArduPilot sends it to the ground station."""
    return mavlink2.MAVLink_command_long_message(
        target_system=target_system,
        target_component=target_component,
        command=dialect.MAV_CMD_ACCELCAL_VEHICLE_POS,
        confirmation=0,
        param1=float(position),
        param2=0.0,
        param3=0.0,
        param4=0.0,
        param5=0.0,
        param6=0.0,
        param7=0.0,
    )


def _pct(progress: CalibrationProgress | None) -> int:
    if progress is None or not math.isfinite(progress.completion_pct):
        return 0
    return min(max(round(progress.completion_pct), 0), 100)


def _mask(progress: CalibrationProgress | None) -> list[int]:
    raw = b"" if progress is None else bytes(progress.completion_mask)
    return list(raw[:COMPLETION_MASK_BYTES].ljust(COMPLETION_MASK_BYTES, b"\x00"))


def _direction(mag_ut: np.ndarray | None) -> tuple[float, float, float]:
    """The latest field's direction in the body frame, for display (zeros when unknown)."""
    if mag_ut is None:
        return (0.0, 0.0, 0.0)
    norm = float(np.linalg.norm(mag_ut))
    if not (math.isfinite(norm) and norm > 0):
        return (0.0, 0.0, 0.0)
    x, y, z = (float(v) / norm for v in mag_ut[:3])
    return (x, y, z)


def mag_cal_status(progress: CalibrationProgress | None) -> int:
    """MAG_CAL_STATUS of a compass calibration that has not finished."""
    if progress is None or progress.state is CalibrationState.WAITING:
        return int(mavlink2.MAG_CAL_WAITING_TO_START)
    if _pct(progress) < STEP_TWO_PCT:
        return int(mavlink2.MAG_CAL_RUNNING_STEP_ONE)
    return int(mavlink2.MAG_CAL_RUNNING_STEP_TWO)


def mag_cal_progress(
    progress: CalibrationProgress | None, mag_ut: np.ndarray | None, attempt: int = 1
) -> dialect.MAVLink_mag_cal_progress_message:
    """MAG_CAL_PROGRESS for compass 0. ``progress`` None: asked for, not started yet."""
    dx, dy, dz = _direction(mag_ut)
    return dialect.MAVLink_mag_cal_progress_message(
        compass_id=COMPASS_ID,
        cal_mask=CAL_MASK,
        cal_status=mag_cal_status(progress),
        attempt=attempt,
        completion_pct=_pct(progress),
        completion_mask=_mask(progress),
        direction_x=dx,
        direction_y=dy,
        direction_z=dz,
    )


def report_status(progress: CalibrationProgress) -> int:
    """MAG_CAL_REPORT.cal_status of a finished compass calibration."""
    if progress.state is CalibrationState.SUCCESS:
        return int(mavlink2.MAG_CAL_SUCCESS)
    return int(_REPORT_STATUS.get(progress.failure, mavlink2.MAG_CAL_FAILED))


def mag_cal_report(progress: CalibrationProgress) -> mavlink2.MAVLink_mag_cal_report_message:
    """MAG_CAL_REPORT for compass 0: status, fit (fitness in mGauss, offsets in mGauss with
    ArduPilot's sign, diag, offdiag; zeros without a fit), ``autosaved`` once the result is
    in force. The orientation is not searched (``orientation_confidence`` 0, old = new =
    ROTATION_NONE) and no separate scale factor is fitted (``scale_factor`` 0: the diagonal
    carries the scale)."""
    fit = progress.fit
    if fit is not None:
        fitness = float(fit.fitness_mgauss)
        ofs, diag, offdiag = fit.offsets_mgauss, fit.diag, fit.offdiag
    else:
        fitness, ofs, diag, offdiag = 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    applied = progress.state is CalibrationState.SUCCESS and not progress.awaiting_accept
    return mavlink2.MAVLink_mag_cal_report_message(
        compass_id=COMPASS_ID,
        cal_mask=CAL_MASK,
        cal_status=report_status(progress),
        autosaved=1 if applied else 0,
        fitness=fitness,
        ofs_x=float(ofs[0]),
        ofs_y=float(ofs[1]),
        ofs_z=float(ofs[2]),
        diag_x=float(diag[0]),
        diag_y=float(diag[1]),
        diag_z=float(diag[2]),
        offdiag_x=float(offdiag[0]),
        offdiag_y=float(offdiag[1]),
        offdiag_z=float(offdiag[2]),
        orientation_confidence=0.0,
        old_orientation=ROTATION_NONE,
        new_orientation=ROTATION_NONE,
        scale_factor=0.0,
    )
