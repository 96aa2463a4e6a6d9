"""The calibration protocol's vocabulary: the commands it answers and their numbering, its
timers, and the records of a calibration in progress (``Run``) and of a result being repeated.
``bridge.mavlink.calibration_protocol`` says how they are used."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import all as dialect
from pymavlink.dialects.v20 import common as mavlink2

from bridge.mavlink.commands import whole_number
from bridge.mavlink.requests import EndpointRequest, StartCalibration
from bridge.records import CalibrationKind, CalibrationProgress, CalibrationState

M = mavlink2
K = CalibrationKind
PREFLIGHT = M.MAV_CMD_PREFLIGHT_CALIBRATION
START_MAG, ACCEPT_MAG, CANCEL_MAG = (
    dialect.MAV_CMD_DO_START_MAG_CAL,
    dialect.MAV_CMD_DO_ACCEPT_MAG_CAL,
    dialect.MAV_CMD_DO_CANCEL_MAG_CAL,
)
VEHICLE_POS = dialect.MAV_CMD_ACCELCAL_VEHICLE_POS
USER_1 = M.MAV_CMD_USER_1
COMMANDS = frozenset({PREFLIGHT, START_MAG, ACCEPT_MAG, CANCEL_MAG, VEHICLE_POS, USER_1})
"""The commands this protocol answers (the endpoint hands them here)."""

USER_COMPASS_MINMAX = 1
USER_GYRO_SCALE = 2
USER_CONFIRM = 3
USER_ROLLBACK = 4
MAX_TURNS = 10
DEFERRED_ACK = frozenset({K.GYRO, K.LEVEL, K.SIMPLE_ACCEL})
"""Kinds ArduPilot runs inside the command: the final ACK waits for the result."""
COMPASS_KINDS = frozenset({K.COMPASS, K.COMPASS_MINMAX})
POSITION_INTERVAL_S = 1.0
"""ArduPilot's AP_ACCELCAL_POSITION_REQUEST_INTERVAL_MS."""
RESULT_REPEATS = 5
"""How often the final ACCELCAL_VEHICLE_POS and MAG_CAL_REPORT are repeated, once a second."""
START_TIMEOUT_S = 5.0
"""A StartCalibration the pipeline has not answered for this long is given up (FAILED)."""
ACK_CONFIRMS = M.MAV_RESULT_TEMPORARILY_REJECTED
"""The COMMAND_ACK result that confirms a step (ArduPilot checks for exactly this)."""
MAX_ACK_POSITION = 6


@dataclass(frozen=True)
class CalibrationOutcome:
    """The COMMAND_ACK result, the requests for the pipeline, and STATUSTEXTs to send after
    the ACK on the command's connection."""

    result: int
    requests: tuple[EndpointRequest, ...] = ()
    texts: tuple[tuple[int, str], ...] = ()


@dataclass
class Run:
    """The calibration that runs, as the protocol sees it."""

    kind: CalibrationKind
    link: Any | None
    """The starter's connection; None when the pipeline started it (then to every one)."""
    requester: tuple[int, int] | None
    command: int | None = None
    params: tuple[float, ...] | None = None
    ack_deferred: bool = False
    start_result: int = M.MAV_RESULT_ACCEPTED
    started_s: float = 0.0
    start_due_s: float | None = None
    """A DO_START_MAG_CAL delay: the StartCalibration goes out then."""
    start_request: StartCalibration | None = None
    answered: bool = False
    progress: CalibrationProgress | None = None
    awaiting: bool = False
    """The session's latest progress is WAITING: a confirmation is wanted."""
    confirmed: bool = False
    """A StepCalibration went out for the current prompt."""
    confirmed_position: int | None = None
    position_due_s: float | None = None
    cancel_sent: bool = False
    accept_sent: bool = False

    def target(self) -> tuple[int, int]:
        return self.requester if self.requester is not None else (0, 0)


@dataclass
class Repeat:
    msg: Any
    link: Any | None
    due_s: float
    left: int = RESULT_REPEATS


def severity(progress: CalibrationProgress) -> int:
    """CRITICAL for prompts, failures and the whole six-position dialogue (AP_AccelCal sends
    all of it as CRITICAL so ground stations show it), INFO for the rest."""
    if progress.kind is K.ACCEL or progress.state in (
        CalibrationState.WAITING,
        CalibrationState.FAILED,
    ):
        return int(M.MAV_SEVERITY_CRITICAL)
    return int(M.MAV_SEVERITY_INFO)


def compass_mask(value: float) -> int | None:
    """A compass mask 0..255, None when the parameter is not one."""
    mask = whole_number(value)
    return mask if mask is not None and 0 <= mask <= 255 else None
