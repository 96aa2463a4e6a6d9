"""The MAVLink endpoint: the one place in the bridge that talks MAVLink (pymavlink, MAVLink 2).

The pipeline hands it samples and estimates (``MavlinkEndpoint.publish``), link health
(``set_health``), the parameter table (``set_parameters``), calibration progress
(``calibration_update``) and a steady ``tick``; it answers ground stations on ``poll`` and returns
the requests the pipeline has to act on (``EndpointRequest`` and its subclasses in
``bridge.mavlink.requests``).
"""

import os

# pymavlink picks the wire protocol from this variable when a dialect is loaded; it must be set
# before pymavlink.mavutil is first imported (connection.py also reloads the dialect, so an
# earlier import elsewhere still ends up on MAVLink 2). ``mavutil`` is re-exported so that MAVLink
# clients of the bridge (tests, the TUI) can import pymavlink through here with MAVLINK20 set.
os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from bridge.mavlink.connection import EndpointError
from bridge.mavlink.endpoint import (
    DEFAULT_ENDPOINT_SETTINGS,
    ConnectionStats,
    EndpointRequest,
    EndpointSettings,
    EndpointStats,
    MavlinkEndpoint,
    ResetEstimator,
)
from bridge.mavlink.requests import (
    AcceptCalibration,
    ApplyCalibration,
    CancelCalibration,
    RollbackCalibration,
    SetParameter,
    StartCalibration,
    StepCalibration,
)

__all__ = [
    "DEFAULT_ENDPOINT_SETTINGS",
    "AcceptCalibration",
    "ApplyCalibration",
    "CancelCalibration",
    "ConnectionStats",
    "EndpointError",
    "EndpointRequest",
    "EndpointSettings",
    "EndpointStats",
    "MavlinkEndpoint",
    "ResetEstimator",
    "RollbackCalibration",
    "SetParameter",
    "StartCalibration",
    "StepCalibration",
    "mavutil",
]
