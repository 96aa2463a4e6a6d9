"""A ground station calibrates the simulated device over loopback UDP, then reads the results back
through the parameter protocol: the real CLI bridge, its simulated person moving the device, and a
plain pymavlink client doing what QGroundControl does (gyro, level, simple accel, six positions
confirmed with COMMAND_ACK, the compass with DO_START_MAG_CAL) and what Mission Planner does
(six positions confirmed with MAV_CMD_ACCELCAL_VEHICLE_POS).

The device starts uncalibrated (no first-start calibration), with the simulator's default errors;
the results are compared with those errors, rotated into the body frame, here in the test only.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from bridge_harness import cli_bridge, free_udp_port

from bridge.mavlink import mavutil
from bridge.rotations import DEFAULT_BOARD_ORIENTATION, rotation_matrix
from bridge.sim.sensor import DEFAULT_DEVICE_ERRORS

DIALECT = mavutil.mavlink
PREFLIGHT = DIALECT.MAV_CMD_PREFLIGHT_CALIBRATION
VEHICLE_POS = DIALECT.MAV_CMD_ACCELCAL_VEHICLE_POS
POSITION_DONE = (DIALECT.ACCELCAL_VEHICLE_POS_SUCCESS, DIALECT.ACCELCAL_VEHICLE_POS_FAILED)
BODY = rotation_matrix(DEFAULT_BOARD_ORIENTATION)


class GroundStation:
    """What a ground station keeps while it talks to the bridge: every message, in order."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=255, source_component=190, dialect="all"
        )
        self.texts: list[str] = []
        self.positions: list[int] = []
        self.states: set[int] = set()
        self.last: dict[str, object] = {}

    def read(self, seconds: float = 0.1) -> list:
        got = []
        end = time.monotonic() + seconds
        while True:
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            if msg is not None and msg.get_type() != "BAD_DATA":
                got.append(msg)
                self._keep(msg)
            if time.monotonic() >= end:
                return got

    def _keep(self, msg) -> None:
        kind = msg.get_type()
        self.last[kind] = msg
        if kind == "STATUSTEXT":
            self.texts.append(msg.text)
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.states.add(msg.system_status)
        elif kind == "COMMAND_LONG" and msg.command == VEHICLE_POS:
            self.positions.append(int(msg.param1))

    def until(self, what: str, done, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not done():
            assert time.monotonic() < deadline, f"no {what} within {timeout_s} s: {self.texts[-5:]}"
            self.read(0.1)

    def command(self, command: int, *params: float) -> None:
        values = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        self.conn.mav.command_long_send(1, 1, command, 0, *values)

    def ack_of(self, command: int, timeout_s: float = 60.0, final: bool = True) -> int:
        """The result of the next COMMAND_ACK for ``command`` (past IN_PROGRESS if ``final``)."""
        results: list[int] = []
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for msg in self.read(0.1):
                in_progress = msg.get_type() == "COMMAND_ACK" and msg.result == 5 and final
                if msg.get_type() == "COMMAND_ACK" and msg.command == command and not in_progress:
                    results.append(int(msg.result))
            if results:
                return results[0]
        raise AssertionError(f"no COMMAND_ACK for {command} within {timeout_s} s")

    def start(self, *params: float) -> int:
        """Start a calibration with MAV_CMD_PREFLIGHT_CALIBRATION, as a ground station does,
        and keep in ``positions`` only what belongs to it. The previous calibration's final
        position is repeated every second for a while, and one repeat can be on its way while
        the start is; the new calibration cannot have ended before its ACK, so a final position
        that came meanwhile is that repeat."""
        self.positions.clear()
        self.command(PREFLIGHT, *params)
        result = self.ack_of(PREFLIGHT)
        self.positions[:] = [p for p in self.positions if p not in POSITION_DONE]
        return result

    def param(self, name: str) -> float:
        values: list[float] = []
        deadline = time.monotonic() + 10.0
        while not values:
            assert time.monotonic() < deadline, f"no PARAM_VALUE {name}"
            self.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
            for msg in self.read(0.3):
                if msg.get_type() == "PARAM_VALUE" and msg.param_id == name:
                    values.append(float(msg.param_value))
        return values[-1]

    def vector(self, prefix: str) -> np.ndarray:
        return np.array([self.param(f"{prefix}_{axis}") for axis in "XYZ"])

    def close(self) -> None:
        self.conn.close()


@pytest.fixture(scope="module")
def bridge(tmp_path_factory):
    """The CLI bridge on the uncalibrated simulated device, its files in a folder of its own."""
    folder = tmp_path_factory.mktemp("calibration")
    port = free_udp_port()
    station = GroundStation(port)
    try:
        with cli_bridge(folder, port):
            station.until("HEARTBEAT", lambda: "HEARTBEAT" in station.last, timeout_s=30.0)
            yield station, folder
    finally:
        station.close()


def settle(station: GroundStation, seconds: float = 3.0) -> None:
    """Between calibrations: the simulated person puts the device down (reads meanwhile)."""
    station.read(seconds)


def test_gyro_calibration_the_qgroundcontrol_way(bridge) -> None:
    station, _ = bridge
    station.command(PREFLIGHT, 1)
    assert station.ack_of(PREFLIGHT) == DIALECT.MAV_RESULT_ACCEPTED
    assert DIALECT.MAV_STATE_CALIBRATING in station.states
    true_bias = BODY @ np.array(DEFAULT_DEVICE_ERRORS.gyro_bias_rads)
    measured = station.vector("INS_GYROFFS")
    # The bias drifts a little (its random walk) and warms with the die: 0.05 deg/s.
    assert np.abs(measured - true_bias).max() < math.radians(0.05), (measured, true_bias)


def test_six_positions_confirmed_as_qgroundcontrol_does(bridge) -> None:
    station, folder = bridge
    settle(station)
    assert station.start(0, 0, 0, 0, 1) == DIALECT.MAV_RESULT_ACCEPTED
    confirmed = 0
    deadline = time.monotonic() + 120.0
    while not any(p in POSITION_DONE for p in station.positions):
        assert time.monotonic() < deadline, station.texts[-5:]
        prompts = [t for t in station.texts if t.startswith("Place vehicle")]
        if len(prompts) > confirmed:
            station.read(3.0)  # the person turns the device and holds it still
            station.conn.mav.command_ack_send(0, 1, 0, 0, 1, 1)  # QGroundControl's "Next"
            confirmed = len(prompts)
        station.read(0.2)
    assert station.positions[-1] == DIALECT.ACCELCAL_VEHICLE_POS_SUCCESS, station.texts[-5:]
    station.until(
        "success text",
        lambda: any(t.startswith("Calibration successful: residual") for t in station.texts),
    )
    check_accelerometer(station)
    assert "accel" in (folder / "calibration.toml").read_text()


def test_six_positions_confirmed_as_mission_planner_does(bridge) -> None:
    station, _ = bridge
    settle(station)
    assert station.start(0, 0, 0, 0, 1) == DIALECT.MAV_RESULT_ACCEPTED
    deadline = time.monotonic() + 120.0
    done: list[int] = []
    while not any(p in POSITION_DONE for p in station.positions):
        assert time.monotonic() < deadline, station.texts[-5:]
        asked = station.positions[-1] if station.positions else None
        if asked is not None and asked not in done and asked not in POSITION_DONE:
            station.read(3.0)
            # Mission Planner names the position it thinks the vehicle is in.
            station.command(VEHICLE_POS, asked)
            assert station.ack_of(VEHICLE_POS, final=False) == DIALECT.MAV_RESULT_ACCEPTED
            done.append(asked)
        station.read(0.2)
    assert station.positions[-1] == DIALECT.ACCELCAL_VEHICLE_POS_SUCCESS, station.texts[-5:]
    assert done == [1, 2, 3, 4, 5, 6]
    check_accelerometer(station)


def check_accelerometer(station: GroundStation) -> None:
    true_offset = BODY @ np.array(DEFAULT_DEVICE_ERRORS.accel_offset_mps2)
    true_scale = np.abs(BODY) @ (1.0 + np.array(DEFAULT_DEVICE_ERRORS.accel_scale_error))
    # a = scale (raw - offset): the offset is in raw units, the scale corrects the gain.
    assert np.abs(station.vector("INS_ACCOFFS") - true_offset).max() < 0.05
    assert np.abs(station.vector("INS_ACCSCAL") * true_scale - 1.0).max() < 0.005


def test_compass_calibration_the_qgroundcontrol_way(bridge) -> None:
    station, folder = bridge
    station.command(DIALECT.MAV_CMD_DO_CANCEL_MAG_CAL)  # QGroundControl's probe
    assert station.ack_of(DIALECT.MAV_CMD_DO_CANCEL_MAG_CAL) == DIALECT.MAV_RESULT_ACCEPTED
    station.command(DIALECT.MAV_CMD_DO_START_MAG_CAL, 0, 0, 1, 0, 0)
    assert station.ack_of(DIALECT.MAV_CMD_DO_START_MAG_CAL) == DIALECT.MAV_RESULT_ACCEPTED
    station.until("MAG_CAL_REPORT", lambda: "MAG_CAL_REPORT" in station.last, timeout_s=300.0)
    report = station.last["MAG_CAL_REPORT"]
    assert report.cal_status == DIALECT.MAG_CAL_SUCCESS and report.autosaved
    assert 0 < report.fitness < 16.0
    assert "MAG_CAL_PROGRESS" in station.last
    # COMPASS_OFS is ArduPilot's (mGauss, added to the raw field): minus the hard iron.
    hard_iron_body_ut = BODY @ np.array(DEFAULT_DEVICE_ERRORS.mag_hard_iron_ut)
    offsets_ut = -station.vector("COMPASS_OFS") / 10.0
    assert np.abs(offsets_ut - hard_iron_body_ut).max() < 1.0, (offsets_ut, hard_iron_body_ut)
    assert "compass" in (folder / "calibration.toml").read_text()


def test_level_and_simple_accel_answer_when_done(bridge) -> None:
    station, _ = bridge
    for param5 in (2, 4):  # level trim, then simple accel
        settle(station, 6.0)
        station.command(PREFLIGHT, 0, 0, 0, 0, param5)
        assert station.ack_of(PREFLIGHT) == DIALECT.MAV_RESULT_ACCEPTED, station.texts[-3:]


def test_a_second_calibration_while_one_runs_is_refused(bridge) -> None:
    station, _ = bridge
    settle(station)
    assert station.start(0, 0, 0, 0, 1) == DIALECT.MAV_RESULT_ACCEPTED
    station.command(PREFLIGHT, 1)
    assert station.ack_of(PREFLIGHT) == DIALECT.MAV_RESULT_TEMPORARILY_REJECTED
    station.command(PREFLIGHT, 0, 0, 0, 0, 0, 0, 0)  # QGroundControl's cancel
    assert station.ack_of(PREFLIGHT) == DIALECT.MAV_RESULT_ACCEPTED
    station.until(
        "FAILED position", lambda: DIALECT.ACCELCAL_VEHICLE_POS_FAILED in station.positions
    )
