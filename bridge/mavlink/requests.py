"""Requests from the MAVLink endpoint back to the pipeline: the control plane's one channel.

The endpoint never changes another stage itself. When a ground station asks for something
another stage must do, the endpoint answers the protocol (COMMAND_ACK) and returns one of these
from ``MavlinkEndpoint.poll``; the pipeline carries it to the stage it concerns.
"""

from __future__ import annotations

from dataclasses import dataclass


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
