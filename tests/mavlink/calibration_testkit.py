"""Helpers for the calibration protocol tests: a ground station talking to an endpoint, with a
scripted sequence of ``calibration_update`` calls standing in for the pipeline's sessions."""

from __future__ import annotations

import time
from typing import Any

from mavlink_testkit import GCS_COMPONENT, GCS_SYSTEM, ManualClock, Peer, of_type, texts

from bridge.mavlink import MavlinkEndpoint
from bridge.records import (
    AccelPosition,
    CalibrationFailure,
    CalibrationKind,
    CalibrationProgress,
    CalibrationState,
    CompassFit,
    LinkHealth,
)

ACCELCAL_VEHICLE_POS = 42429
PREFLIGHT_CALIBRATION = 241
DO_START_MAG_CAL, DO_ACCEPT_MAG_CAL, DO_CANCEL_MAG_CAL = 42424, 42425, 42426
USER_1 = 31010
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED, IN_PROGRESS = 0, 1, 2, 3, 4, 5
STATE_CALIBRATING, STATE_ACTIVE = 2, 4
SEVERITY_CRITICAL = 2
HEALTHY = LinkHealth(
    device_connected=True,
    gyro_healthy=True,
    accel_healthy=True,
    mag_present=True,
    mag_healthy=True,
    ahrs_healthy=True,
)
PROMPTS = {
    AccelPosition.LEVEL: "Place vehicle level and press any key.",
    AccelPosition.LEFT: "Place vehicle on its LEFT side and press any key.",
    AccelPosition.RIGHT: "Place vehicle on its RIGHT side and press any key.",
    AccelPosition.NOSEDOWN: "Place vehicle nose DOWN and press any key.",
    AccelPosition.NOSEUP: "Place vehicle nose UP and press any key.",
    AccelPosition.BACK: "Place vehicle on its BACK and press any key.",
}
FIT = CompassFit(
    fitness_mgauss=3.25,
    offsets_mgauss=(-120.5, 80.25, 15.0),
    diag=(1.02, 0.98, 1.01),
    offdiag=(0.01, -0.02, 0.005),
    field_mgauss=480.0,
)


def progress(
    kind: CalibrationKind,
    state: CalibrationState,
    message: str = "",
    position: AccelPosition | None = None,
    pct: float = 0.0,
    mask: bytes = bytes(10),
    fit: CompassFit | None = None,
    awaiting_accept: bool = False,
    failure: CalibrationFailure = CalibrationFailure.NONE,
) -> CalibrationProgress:
    return CalibrationProgress(
        kind=kind,
        state=state,
        message=message,
        position=position,
        completion_pct=pct,
        completion_mask=mask,
        fit=fit,
        awaiting_accept=awaiting_accept,
        failure=failure,
    )


class Station:
    """A ground station (``peer``) and the endpoint it talks to, on a manual clock."""

    def __init__(self, endpoint: MavlinkEndpoint, peer: Peer, clock: ManualClock):
        self.endpoint, self.peer, self.clock = endpoint, peer, clock
        self._marks = 0

    def marker(self) -> list[Any]:
        """Everything the endpoint sent since the last look (loopback UDP keeps order)."""
        self._marks += 1
        mark = f"mark {self._marks}"
        self.endpoint.statustext(7, mark)
        return self.peer.collect_until_marker(mark)

    def pump(self) -> list[Any]:
        """Let the endpoint read what the peer sent; the requests it made."""
        requests: list[Any] = []
        time.sleep(0.02)
        for _ in range(5):
            requests.extend(self.endpoint.poll())
            time.sleep(0.005)
        return requests

    def command(self, command: int, *params: float, via_int: bool = False, **target: int):
        """Send a command; (its COMMAND_ACK, the messages after it, the requests)."""
        requests: list[Any] = []
        if via_int:
            self.peer.command_int(command, params, **target)
        else:
            self.peer.command_long(command, params, **target)
        ack = self.peer.wait_for(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == command,
            pump=lambda: requests.extend(self.endpoint.poll()),
        )
        after = self.marker()
        return ack, after, requests

    def ack(self, command: int, result: int, peer: Peer | None = None) -> list[Any]:
        """A COMMAND_ACK from the ground station (how QGC and MAVProxy confirm a position)."""
        (peer or self.peer).conn.mav.command_ack_send(command, result, 0, 0, 0, 0)
        return self.pump()

    def update(self, *args: Any, **kwargs: Any) -> list[Any]:
        """The pipeline reports ``progress(*args, **kwargs)``; what went out."""
        self.endpoint.calibration_update(progress(*args, **kwargs))
        return self.marker()

    def run_ticks(self, until_s: float, hz: float = 50.0) -> list[Any]:
        """Tick at ``hz`` from the clock's time to ``until_s``; what went out."""
        steps = round((until_s - self.clock.now_s) * hz)
        start = self.clock.now_s
        for k in range(1, steps + 1):
            self.clock.now_s = start + k / hz
            self.endpoint.tick()
            if k % 10 == 0:
                self.peer.read()
        return self.marker()

    def heartbeat_state(self) -> int:
        """HEARTBEAT.system_status now (one asked for with REQUEST_MESSAGE)."""
        ack, after, _ = self.command(512, 0)
        assert ack.result == ACCEPTED
        return int(of_type(after, "HEARTBEAT")[0].system_status)


def positions(msgs: list[Any]) -> list[tuple[int, int, int]]:
    """(param1, target_system, target_component) of each ACCELCAL_VEHICLE_POS in ``msgs``."""
    return [
        (round(m.param1), m.target_system, m.target_component)
        for m in of_type(msgs, "COMMAND_LONG")
        if m.command == ACCELCAL_VEHICLE_POS
    ]


def acks(msgs: list[Any], command: int) -> list[int]:
    return [m.result for m in of_type(msgs, "COMMAND_ACK") if m.command == command]


__all__ = [
    "GCS_COMPONENT",
    "GCS_SYSTEM",
    "of_type",
    "texts",
]
