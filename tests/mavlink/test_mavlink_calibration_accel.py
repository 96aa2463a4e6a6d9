"""The six-position accelerometer dialogue as QGroundControl, MAVProxy and Mission Planner hold
it: prompts, MAV_CMD_ACCELCAL_VEHICLE_POS every second, confirmations, duplicates, the end."""

from __future__ import annotations

from calibration_testkit import (
    ACCELCAL_VEHICLE_POS,
    ACCEPTED,
    FAILED,
    GCS_COMPONENT,
    GCS_SYSTEM,
    PREFLIGHT_CALIBRATION,
    PROMPTS,
    SEVERITY_CRITICAL,
    STATE_ACTIVE,
    TEMPORARILY_REJECTED,
    of_type,
    positions,
    texts,
)

from bridge.mavlink import calibration_run
from bridge.mavlink.requests import StepCalibration
from bridge.records import AccelPosition as Pos
from bridge.records import CalibrationKind as Kind
from bridge.records import CalibrationState as State

SUCCESS, FAILED_POS = 16777215, 16777216


def start(station) -> None:
    ack, _, requests = station.command(PREFLIGHT_CALIBRATION, 0, 0, 0, 0, 1)
    assert ack.result == ACCEPTED and len(requests) == 1


def prompt(station, position: Pos) -> list:
    return station.update(Kind.ACCEL, State.WAITING, PROMPTS[position], position=position)


def step(station, position: Pos | None = None) -> StepCalibration:
    return StepCalibration(GCS_SYSTEM, GCS_COMPONENT, station.peer.bridge_output, position)


def test_prompts_go_out_as_critical_statustext_with_the_position_every_second(station, clock):
    start(station)
    msgs = prompt(station, Pos.LEVEL)
    (text,) = of_type(msgs, "STATUSTEXT")
    assert (text.severity, text.text) == (SEVERITY_CRITICAL, PROMPTS[Pos.LEVEL])
    assert positions(msgs) == [(1, GCS_SYSTEM, GCS_COMPONENT)]  # at once, to the starter
    # Then once a second while it waits: 3.5 s of 50 Hz ticks give three more.
    msgs = station.run_ticks(3.5)
    assert positions(msgs) == [(1, GCS_SYSTEM, GCS_COMPONENT)] * 3
    # Once confirmed, no more (the session collects).
    assert station.ack(0, TEMPORARILY_REJECTED) == [step(station)]
    assert positions(station.run_ticks(6.0)) == []


def test_qgroundcontrol_confirms_with_command_0_and_duplicates_are_ignored(station):
    start(station)
    for position in Pos:
        if position in (Pos.SUCCESS, Pos.FAILED):
            continue
        msgs = prompt(station, position)
        assert texts(msgs) == [PROMPTS[position]]
        assert positions(msgs) == [(int(position), GCS_SYSTEM, GCS_COMPONENT)]
        assert station.ack(0, TEMPORARILY_REJECTED) == [step(station)]
        assert station.ack(0, TEMPORARILY_REJECTED) == []  # a double click
        station.update(Kind.ACCEL, State.COLLECTING, "Hold still", position=position)
        assert station.ack(0, TEMPORARILY_REJECTED) == []  # nothing waits while it collects
    msgs = station.update(Kind.ACCEL, State.SUCCESS, "Calibration successful")
    assert texts(msgs) == ["Calibration successful"]  # said once, by the session
    assert positions(msgs) == [(SUCCESS, GCS_SYSTEM, GCS_COMPONENT)]
    assert station.heartbeat_state() == STATE_ACTIVE


def test_mavproxy_confirms_with_its_count_and_only_the_starter_counts(station):
    start(station)
    for count, position in enumerate((Pos.LEVEL, Pos.LEFT, Pos.RIGHT), start=1):
        prompt(station, position)
        # Not confirmations: another ground station, another result, a command above 6.
        assert ack_from(station, 77, count, TEMPORARILY_REJECTED) == []
        assert station.ack(count, ACCEPTED) == []
        assert station.ack(7, TEMPORARILY_REJECTED) == []
        assert station.ack(count, TEMPORARILY_REJECTED) == [step(station)]
        station.update(Kind.ACCEL, State.COLLECTING, "Hold still", position=position)


def ack_from(station, system: int, command: int, result: int) -> list:
    """A COMMAND_ACK on the station's connection, but from ground-station system ``system``."""
    mav = station.peer.conn.mav
    saved, mav.srcSystem = mav.srcSystem, system
    try:
        return station.ack(command, result)
    finally:
        mav.srcSystem = saved


def test_mission_planner_names_the_position_and_gets_an_ack(station):
    start(station)
    prompt(station, Pos.LEVEL)
    ack, _, requests = station.command(ACCELCAL_VEHICLE_POS, 1)
    assert ack.result == ACCEPTED and requests == [step(station, Pos.LEVEL)]
    ack, _, requests = station.command(ACCELCAL_VEHICLE_POS, 1)  # its retry
    assert ack.result == ACCEPTED and requests == []
    station.update(Kind.ACCEL, State.COLLECTING, "Hold still", position=Pos.LEVEL)
    prompt(station, Pos.LEFT)
    ack, after, requests = station.command(ACCELCAL_VEHICLE_POS, 3)  # RIGHT, but LEFT is asked
    assert (ack.result, requests) == (FAILED, [])
    assert texts(after) == ["Vehicle position RIGHT is not the one asked for (LEFT)"]
    ack, _, requests = station.command(ACCELCAL_VEHICLE_POS, 2)
    assert ack.result == ACCEPTED and requests == [step(station, Pos.LEFT)]


def test_a_refused_confirmation_prompts_again_and_can_be_confirmed_again(station):
    start(station)
    prompt(station, Pos.LEFT)
    assert station.ack(0, TEMPORARILY_REJECTED) == [step(station)]
    # The session refuses it (the device was not on its left side) and asks again.
    why = "The vehicle is not on its LEFT side (it lies level)"
    msgs = station.update(Kind.ACCEL, State.WAITING, why, position=Pos.LEFT)
    assert texts(msgs) == [why]
    assert positions(msgs) == [(2, GCS_SYSTEM, GCS_COMPONENT)]
    msgs = prompt(station, Pos.LEFT)
    assert texts(msgs) == [PROMPTS[Pos.LEFT]]  # MAVProxy waits for Enter again on "Place "
    assert station.ack(0, TEMPORARILY_REJECTED) == [step(station)]


def test_a_failure_ends_with_the_failed_position_and_ardupilots_words(station, clock):
    start(station)
    prompt(station, Pos.LEVEL)
    station.ack(0, TEMPORARILY_REJECTED)
    msgs = station.update(
        Kind.ACCEL, State.FAILED, "The vehicle moved while it had to be still", position=Pos.LEVEL
    )
    assert texts(msgs) == ["The vehicle moved while it had to be still", "Calibration FAILED"]
    assert positions(msgs) == [(FAILED_POS, GCS_SYSTEM, GCS_COMPONENT)]
    # The result is repeated once a second for a while (ArduPilot repeats it until the next one).
    repeats = calibration_run.RESULT_REPEATS
    msgs = station.run_ticks(clock.now_s + repeats + 3)
    assert positions(msgs) == [(FAILED_POS, GCS_SYSTEM, GCS_COMPONENT)] * repeats


def test_a_cancel_ends_with_the_failed_position_but_not_failed_words(station):
    start(station)
    prompt(station, Pos.RIGHT)
    station.command(PREFLIGHT_CALIBRATION)  # QGroundControl's cancel
    msgs = station.update(Kind.ACCEL, State.CANCELLED, "Calibration cancelled")
    assert texts(msgs) == ["Calibration cancelled"]
    assert positions(msgs) == [(FAILED_POS, GCS_SYSTEM, GCS_COMPONENT)]


def test_a_new_calibration_stops_the_old_results_repeats(station, clock):
    start(station)
    prompt(station, Pos.LEVEL)
    station.update(Kind.ACCEL, State.SUCCESS, "Calibration successful")
    start(station)
    msgs = station.run_ticks(clock.now_s + 3)
    assert positions(msgs) == []  # no prompt yet, and the old SUCCESS is not repeated
