"""Requests from the MAVLink endpoint back to the pipeline: the control plane's one channel.

The endpoint never changes another stage itself. When a ground station asks for something
another stage must do, the endpoint answers the protocol (COMMAND_ACK) and returns one of these
from ``MavlinkEndpoint.poll``; the pipeline carries it to the stage it concerns.
"""

from __future__ import annotations

from dataclasses import dataclass

from bridge.calibration.model import CalibrationSet
from bridge.records import AccelPosition, CalibrationKind


@dataclass(frozen=True)
class EndpointRequest:
    """Something a ground station asked for that the pipeline has to do.

    ``source_system``/``source_component`` identify the requester, ``connection`` the
    connection string it came in on.
    """

    source_system: int
    source_component: int
    connection: str


@dataclass(frozen=True)
class ResetEstimator(EndpointRequest):
    """Restart the estimator from scratch (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, reboot); it was
    acknowledged ACCEPTED already."""


@dataclass(frozen=True)
class SetParameter(EndpointRequest):
    """PARAM_SET of a known parameter with a value of the right type and in range (the endpoint
    checked that against the parameter table); the pipeline applies and persists it, then tells
    the endpoint with ``MavlinkEndpoint.parameter_applied`` so it can echo PARAM_VALUE."""

    name: str
    value: float


@dataclass(frozen=True)
class StartCalibration(EndpointRequest):
    """Start a calibration (``bridge.records.CalibrationKind``). The pipeline answers with
    ``MavlinkEndpoint.calibration_update`` (a ``CalibrationProgress``): FAILED at once when it
    cannot start. ``autosave`` (compass): apply the result without waiting for an accept;
    ``turns`` (gyro scale): full turns about each axis the person will make."""

    kind: CalibrationKind
    autosave: bool = True
    turns: int = 1


@dataclass(frozen=True)
class StepCalibration(EndpointRequest):
    """The person confirms the current step ("press any key"): the device is in ``position``
    (Mission Planner names it; None when the ground station does not, as QGroundControl and
    MAVProxy)."""

    position: AccelPosition | None = None


@dataclass(frozen=True)
class CancelCalibration(EndpointRequest):
    """Cancel the running calibration; the previous calibration stays in force."""


@dataclass(frozen=True)
class AcceptCalibration(EndpointRequest):
    """Apply a finished compass calibration that waits for acceptance (autosave off)."""


@dataclass(frozen=True)
class ApplyCalibration(EndpointRequest):
    """Put a calibration set in force now and save it (the previous one goes to the history)."""

    calibration: CalibrationSet


@dataclass(frozen=True)
class RollbackCalibration(EndpointRequest):
    """Go back to the calibration set in force before the current one."""
