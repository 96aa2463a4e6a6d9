"""Starting, answering and refusing calibrations: MAV_CMD_PREFLIGHT_CALIBRATION and
MAV_CMD_USER_1, the ACKs ArduPilot gives, HEARTBEAT CALIBRATING, cancel and timeouts."""

from __future__ import annotations

import pytest
from calibration_testkit import (
    ACCEPTED,
    DENIED,
    DO_START_MAG_CAL,
    FAILED,
    GCS_COMPONENT,
    GCS_SYSTEM,
    IN_PROGRESS,
    PREFLIGHT_CALIBRATION,
    STATE_ACTIVE,
    STATE_CALIBRATING,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    USER_1,
    acks,
    texts,
)

from bridge.mavlink import calibration_run
from bridge.mavlink.requests import (
    CancelCalibration,
    RollbackCalibration,
    StartCalibration,
    StepCalibration,
)
from bridge.records import CalibrationKind as Kind
from bridge.records import CalibrationState as State


def start_request(station, kind: Kind, **kwargs) -> StartCalibration:
    return StartCalibration(GCS_SYSTEM, GCS_COMPONENT, station.peer.bridge_output, kind, **kwargs)


@pytest.mark.parametrize(
    ("params", "kind"),
    [((1,), Kind.GYRO), ((0, 0, 0, 0, 2), Kind.LEVEL), ((0, 0, 0, 0, 4), Kind.SIMPLE_ACCEL)],
)
def test_gyro_level_and_simple_accel_are_acked_when_they_finish(station, params, kind):
    ack, _, requests = station.command(PREFLIGHT_CALIBRATION, *params)
    assert ack.result == IN_PROGRESS  # ArduPilot runs these inside the command: wait for it
    assert requests == [start_request(station, kind)]
    assert station.heartbeat_state() == STATE_CALIBRATING
    msgs = station.update(kind, State.COLLECTING, "Hold the vehicle still")
    assert texts(msgs) == ["Hold the vehicle still"] and acks(msgs, PREFLIGHT_CALIBRATION) == []
    msgs = station.update(kind, State.SUCCESS, "Calibration done")
    assert texts(msgs) == ["Calibration done"]
    (final,) = [m for m in msgs if m.get_type() == "COMMAND_ACK"]
    assert (final.command, final.result) == (PREFLIGHT_CALIBRATION, ACCEPTED)
    assert (final.target_system, final.target_component) == (GCS_SYSTEM, GCS_COMPONENT)
    assert station.heartbeat_state() == STATE_ACTIVE


def test_a_failed_gyro_calibration_is_acked_failed_with_the_reason(station):
    station.command(PREFLIGHT_CALIBRATION, 1)
    msgs = station.update(Kind.GYRO, State.FAILED, "Gyro calibration failed: the device moved")
    assert texts(msgs) == ["Gyro calibration failed: the device moved"]
    assert acks(msgs, PREFLIGHT_CALIBRATION) == [FAILED]
    assert station.heartbeat_state() == STATE_ACTIVE


def test_six_position_and_compass_are_accepted_at_once(station):
    ack, _, requests = station.command(PREFLIGHT_CALIBRATION, 0, 0, 0, 0, 1)
    assert ack.result == ACCEPTED and requests == [start_request(station, Kind.ACCEL)]
    station.update(Kind.ACCEL, State.CANCELLED, "Calibration cancelled")
    ack, _, requests = station.command(PREFLIGHT_CALIBRATION, 0, 1)  # PX4's ground stations
    assert ack.result == ACCEPTED and requests == [start_request(station, Kind.COMPASS)]


def test_command_int_starts_a_calibration_too(station):
    ack, _, requests = station.command(PREFLIGHT_CALIBRATION, 0, 0, 0, 0, 1, via_int=True)
    assert ack.result == ACCEPTED and requests == [start_request(station, Kind.ACCEL)]


@pytest.mark.parametrize(
    "params",
    [
        (0, 0, 1),
        (0, 0, 0, 1),
        (0, 0, 0, 0, 3),
        (0, 0, 0, 0, 76),
        (0, 0, 0, 0, 0, 1),
        (0,) * 6 + (1,),
    ],
)
def test_what_the_bridge_cannot_calibrate_is_unsupported(station, params):
    ack, _, requests = station.command(PREFLIGHT_CALIBRATION, *params)
    assert ack.result == UNSUPPORTED and requests == []
    assert station.heartbeat_state() == STATE_ACTIVE


def test_a_second_calibration_is_refused_while_one_runs(station):
    station.command(PREFLIGHT_CALIBRATION, 0, 0, 0, 0, 1)
    station.update(Kind.ACCEL, State.WAITING, "Place vehicle level and press any key.")
    for command, params, kind in [
        (PREFLIGHT_CALIBRATION, (1,), "Gyro"),
        (DO_START_MAG_CAL, (0, 0, 1), "Compass"),
        (USER_1, (2, 1), "Gyro scale"),
    ]:
        ack, after, requests = station.command(command, *params)
        assert (ack.result, requests) == (TEMPORARILY_REJECTED, [])
        assert texts(after) == [
            f"{kind} calibration refused: the accelerometer calibration is running"
        ]
    # The same start again from the same ground station is a retry, not a second calibration.
    ack, after, requests = station.command(PREFLIGHT_CALIBRATION, 0, 0, 0, 0, 1)
    assert (ack.result, requests, texts(after)) == (ACCEPTED, [], [])


def test_a_retried_gyro_start_gets_in_progress_again(station):
    station.command(PREFLIGHT_CALIBRATION, 1)
    ack, _, requests = station.command(PREFLIGHT_CALIBRATION, 1)
    assert (ack.result, requests) == (IN_PROGRESS, [])


def test_all_zero_cancels_the_running_calibration(station):
    ack, _, requests = station.command(PREFLIGHT_CALIBRATION)  # nothing runs: nothing to do
    assert (ack.result, requests) == (ACCEPTED, [])
    station.command(PREFLIGHT_CALIBRATION, 0, 0, 0, 0, 1)
    ack, _, requests = station.command(PREFLIGHT_CALIBRATION)  # QGroundControl's cancel button
    assert ack.result == ACCEPTED
    assert requests == [CancelCalibration(GCS_SYSTEM, GCS_COMPONENT, station.peer.bridge_output)]
    ack, _, requests = station.command(PREFLIGHT_CALIBRATION)  # its retry
    assert (ack.result, requests) == (ACCEPTED, [])
    msgs = station.update(Kind.ACCEL, State.CANCELLED, "Calibration cancelled")
    assert texts(msgs) == ["Calibration cancelled"]
    assert station.heartbeat_state() == STATE_ACTIVE


def test_a_start_the_pipeline_never_answers_is_given_up(station, clock):
    station.command(PREFLIGHT_CALIBRATION, 1)
    before = station.run_ticks(calibration_run.START_TIMEOUT_S - 0.1)
    assert acks(before, PREFLIGHT_CALIBRATION) == []
    after = station.run_ticks(calibration_run.START_TIMEOUT_S + 0.1)
    assert acks(after, PREFLIGHT_CALIBRATION) == [FAILED]
    assert texts(after) == ["Gyro calibration ended: the bridge did not answer"]
    ack, _, requests = station.command(PREFLIGHT_CALIBRATION, 1)
    assert ack.result == IN_PROGRESS and len(requests) == 1  # free again


def test_a_calibration_the_pipeline_starts_itself_is_shown_and_confirmable(station):
    msgs = station.update(
        Kind.GYRO_SCALE,
        State.WAITING,
        "Turn the vehicle 1 full turn about its X axis and put it back.",
    )
    assert texts(msgs) == ["Turn the vehicle 1 full turn about its X axis and put it back."]
    assert station.heartbeat_state() == STATE_CALIBRATING
    ack, _, requests = station.command(USER_1, 3)  # confirm
    assert ack.result == ACCEPTED
    assert requests == [StepCalibration(GCS_SYSTEM, GCS_COMPONENT, station.peer.bridge_output)]
    ack, _, requests = station.command(USER_1, 3)  # the same confirmation again: ignored
    assert (ack.result, requests) == (ACCEPTED, [])
    station.update(Kind.GYRO_SCALE, State.COLLECTING, "Turning")
    ack, _, requests = station.command(USER_1, 3)  # nothing to confirm while it collects
    assert (ack.result, requests) == (TEMPORARILY_REJECTED, [])


@pytest.mark.parametrize(
    ("params", "kind", "options"),
    [
        ((1,), Kind.COMPASS_MINMAX, {"autosave": False}),
        ((1, 1), Kind.COMPASS_MINMAX, {"autosave": True}),
        ((2,), Kind.GYRO_SCALE, {"turns": 1}),
        ((2, 3), Kind.GYRO_SCALE, {"turns": 3}),
        ((2, 10), Kind.GYRO_SCALE, {"turns": 10}),
    ],
)
def test_user_1_starts_the_bridges_own_calibrations(station, params, kind, options):
    ack, _, requests = station.command(USER_1, *params)
    assert ack.result == ACCEPTED
    assert requests == [start_request(station, kind, **options)]


@pytest.mark.parametrize("params", [(2, 11), (2, 2.5), (2, -1), (9,), (0,), (1.5,)])
def test_user_1_with_a_bad_selector_or_turns_is_denied(station, params):
    ack, _, requests = station.command(USER_1, *params)
    assert (ack.result, requests) == (DENIED, [])


def test_user_1_confirm_without_a_calibration_fails(station):
    ack, _, requests = station.command(USER_1, 3)
    assert (ack.result, requests) == (FAILED, [])


def test_user_1_rolls_back_the_calibration_unless_one_runs(station):
    ack, _, requests = station.command(USER_1, 4)
    assert ack.result == ACCEPTED
    assert requests == [RollbackCalibration(GCS_SYSTEM, GCS_COMPONENT, station.peer.bridge_output)]
    station.command(PREFLIGHT_CALIBRATION, 1)
    ack, after, requests = station.command(USER_1, 4)
    assert (ack.result, requests) == (TEMPORARILY_REJECTED, [])
    assert texts(after) == ["Rollback refused: a calibration is running"]
