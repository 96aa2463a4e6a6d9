"""The compass calibration as QGroundControl and MAVProxy drive ArduPilot's: DO_START /
DO_ACCEPT / DO_CANCEL_MAG_CAL, MAG_CAL_PROGRESS at 10 Hz and MAG_CAL_REPORT."""

from __future__ import annotations

import math

import pytest
from calibration_testkit import (
    ACCEPTED,
    DO_ACCEPT_MAG_CAL,
    DO_CANCEL_MAG_CAL,
    DO_START_MAG_CAL,
    FAILED,
    FIT,
    GCS_COMPONENT,
    GCS_SYSTEM,
    STATE_ACTIVE,
    STATE_CALIBRATING,
    of_type,
    texts,
)
from mavlink_testkit import make_estimate, make_sample

from bridge.mavlink import calibration_run
from bridge.mavlink.requests import (
    AcceptCalibration,
    CancelCalibration,
    StartCalibration,
)
from bridge.records import CalibrationFailure as Failure
from bridge.records import CalibrationKind as Kind
from bridge.records import CalibrationState as State

WAITING_TO_START, STEP_ONE, STEP_TWO, SUCCESS, MAG_FAILED = 1, 2, 3, 4, 5
BAD_ORIENTATION, BAD_RADIUS = 6, 7
MASK = bytes([0xFF, 0x0F, 0, 0, 0, 0, 0, 0, 0x80, 0x01])


def who(station) -> tuple[int, int, str]:
    return (GCS_SYSTEM, GCS_COMPONENT, station.peer.bridge_output)


def start(station, autosave: int = 1, delay_s: float = 0.0, mask: int = 0):
    # QGroundControl: mask of the compasses, no retry, autosave 1, no delay, no reboot.
    return station.command(DO_START_MAG_CAL, mask, 0, autosave, delay_s, 0)


def test_qgroundcontrol_probes_with_cancel_then_starts(station):
    ack, _, requests = station.command(DO_CANCEL_MAG_CAL)
    assert (ack.result, requests) == (ACCEPTED, [])  # "onboard mag cal is supported"
    ack, _, requests = start(station, mask=1)
    assert ack.result == ACCEPTED
    assert requests == [StartCalibration(*who(station), Kind.COMPASS, autosave=True)]
    assert station.heartbeat_state() == STATE_CALIBRATING


def test_progress_at_10_hz_with_status_percentage_and_sections(station, clock):
    station.endpoint.publish(make_sample(0.0, mag_ut=(30.0, 0.0, 40.0)), make_estimate(0.0))
    start(station)
    station.update(Kind.COMPASS, State.WAITING, "Turn the vehicle through all orientations")
    msgs = station.run_ticks(1.0)
    progress = of_type(msgs, "MAG_CAL_PROGRESS")
    assert len(progress) == 10
    first = progress[0]
    assert (first.compass_id, first.cal_mask, first.cal_status, first.attempt) == (
        0,
        1,
        WAITING_TO_START,
        1,
    )
    assert (first.direction_x, first.direction_y, first.direction_z) == pytest.approx(
        (0.6, 0.0, 0.8), rel=1e-6
    )
    for pct, status in ((20.0, STEP_ONE), (33.0, STEP_ONE), (34.0, STEP_TWO), (87.6, STEP_TWO)):
        station.update(Kind.COMPASS, State.COLLECTING, "Turning", pct=pct, mask=MASK)
        last = of_type(station.run_ticks(clock.now_s + 0.2), "MAG_CAL_PROGRESS")[-1]
        assert (last.cal_status, last.completion_pct) == (status, round(pct))
        assert bytes(last.completion_mask) == MASK


def test_progress_sleeps_without_a_compass_calibration(station, clock):
    """MAG_CAL_PROGRESS (10 Hz while one runs) does not wake the read loop otherwise: the
    clock-driven streams' quiet window is then the 1 Hz ones'."""
    endpoint = station.endpoint
    station.run_ticks(clock.now_s + 0.1)
    assert endpoint.quiet_until_s(sample_driven=False) - clock.now_s > 0.5
    start(station)
    station.update(Kind.COMPASS, State.WAITING, "Turn the vehicle through all orientations")
    assert len(of_type(station.run_ticks(clock.now_s + 0.02), "MAG_CAL_PROGRESS")) == 1
    assert endpoint.quiet_until_s(sample_driven=False) - clock.now_s <= 0.1
    ack, _, _ = station.command(DO_CANCEL_MAG_CAL, 0)
    assert ack.result == ACCEPTED
    station.update(Kind.COMPASS, State.CANCELLED, "Calibration cancelled")
    station.run_ticks(clock.now_s + 0.02)
    assert endpoint.quiet_until_s(sample_driven=False) - clock.now_s > 0.5


def test_a_success_is_reported_with_the_fit_and_progress_stops(station, clock):
    start(station)
    station.update(Kind.COMPASS, State.COLLECTING, "Turning", pct=50.0)
    msgs = station.update(Kind.COMPASS, State.SUCCESS, "Compass calibrated", pct=100.0, fit=FIT)
    assert texts(msgs) == ["Compass calibrated"]
    (report,) = of_type(msgs, "MAG_CAL_REPORT")
    assert (report.compass_id, report.cal_mask, report.cal_status, report.autosaved) == (
        0,
        1,
        SUCCESS,
        1,
    )
    assert report.fitness == pytest.approx(FIT.fitness_mgauss)
    assert (report.ofs_x, report.ofs_y, report.ofs_z) == pytest.approx(FIT.offsets_mgauss)
    assert (report.diag_x, report.diag_y, report.diag_z) == pytest.approx(FIT.diag)
    assert (report.offdiag_x, report.offdiag_y, report.offdiag_z) == pytest.approx(FIT.offdiag)
    assert (report.old_orientation, report.new_orientation) == (0, 0)
    msgs = station.run_ticks(clock.now_s + calibration_run.RESULT_REPEATS + 2)
    assert of_type(msgs, "MAG_CAL_PROGRESS") == []
    assert len(of_type(msgs, "MAG_CAL_REPORT")) == calibration_run.RESULT_REPEATS
    assert station.heartbeat_state() == STATE_ACTIVE
    ack, after, _ = station.command(512, 192)  # REQUEST_MESSAGE MAG_CAL_REPORT
    assert ack.result == ACCEPTED and of_type(after, "MAG_CAL_REPORT")[0].cal_status == SUCCESS


def test_without_autosave_the_result_waits_for_accept(station, clock):
    start(station, autosave=0)
    msgs = station.update(
        Kind.COMPASS, State.SUCCESS, "Compass calibrated", pct=100.0, fit=FIT, awaiting_accept=True
    )
    assert of_type(msgs, "MAG_CAL_REPORT")[0].autosaved == 0
    assert of_type(station.run_ticks(clock.now_s + 0.5), "MAG_CAL_PROGRESS") == []
    assert station.heartbeat_state() == STATE_CALIBRATING  # the session waits for the person
    # MAVProxy sends DO_ACCEPT_MAG_CAL for each report it prints: one request, ACK each.
    ack, _, requests = station.command(DO_ACCEPT_MAG_CAL, 1)
    assert ack.result == ACCEPTED and requests == [AcceptCalibration(*who(station))]
    ack, _, requests = station.command(DO_ACCEPT_MAG_CAL, 1)
    assert (ack.result, requests) == (ACCEPTED, [])
    msgs = station.update(Kind.COMPASS, State.SUCCESS, "Compass calibration saved", fit=FIT)
    assert of_type(msgs, "MAG_CAL_REPORT")[0].autosaved == 1
    ack, _, requests = station.command(DO_ACCEPT_MAG_CAL, 0)  # nothing waits: ACCEPTED
    assert (ack.result, requests) == (ACCEPTED, [])


def test_accepting_while_it_collects_fails(station):
    start(station, autosave=0)
    station.update(Kind.COMPASS, State.COLLECTING, "Turning", pct=40.0)
    ack, after, requests = station.command(DO_ACCEPT_MAG_CAL, 0)
    assert (ack.result, requests) == (FAILED, [])
    assert texts(after) == ["Nothing to accept yet: the compass calibration is still running"]


@pytest.mark.parametrize(
    ("failure", "status"),
    [
        (Failure.RADIUS, BAD_RADIUS),
        (Failure.ORIENTATION, BAD_ORIENTATION),
        (Failure.FIT, MAG_FAILED),
        (Failure.TIMEOUT, MAG_FAILED),
    ],
)
def test_failures_are_reported_with_ardupilots_status(station, failure, status):
    start(station)
    why = "Compass calibration failed"
    msgs = station.update(Kind.COMPASS, State.FAILED, why, pct=100.0, failure=failure)
    (report,) = of_type(msgs, "MAG_CAL_REPORT")
    assert (report.cal_status, report.autosaved, report.fitness) == (status, 0, 0.0)
    ack, _, requests = station.command(DO_ACCEPT_MAG_CAL, 0)  # a failed fit cannot be accepted
    assert (ack.result, requests) == (FAILED, [])


def test_cancel_while_it_runs(station, clock):
    start(station)
    station.update(Kind.COMPASS, State.COLLECTING, "Turning", pct=10.0)
    ack, _, requests = station.command(DO_CANCEL_MAG_CAL, 0)
    assert ack.result == ACCEPTED and requests == [CancelCalibration(*who(station))]
    msgs = station.update(Kind.COMPASS, State.CANCELLED, "Calibration cancelled")
    assert texts(msgs) == ["Calibration cancelled"] and of_type(msgs, "MAG_CAL_REPORT") == []
    assert of_type(station.run_ticks(clock.now_s + 1.0), "MAG_CAL_PROGRESS") == []
    ack, _, _ = station.command(512, 192)
    assert ack.result == 1  # no report to send (TEMPORARILY_REJECTED)


def test_cancel_does_not_touch_another_kind_of_calibration(station):
    station.command(241, 0, 0, 0, 0, 1)  # six-position accelerometer
    ack, _, requests = station.command(DO_CANCEL_MAG_CAL, 0)
    assert (ack.result, requests) == (ACCEPTED, [])
    assert station.heartbeat_state() == STATE_CALIBRATING


def test_a_delayed_start_waits_on_the_endpoint_clock(station, clock):
    ack, _, requests = start(station, delay_s=2.0)
    assert (ack.result, requests) == (ACCEPTED, [])
    msgs = station.run_ticks(1.5)
    assert {m.cal_status for m in of_type(msgs, "MAG_CAL_PROGRESS")} == {WAITING_TO_START}
    assert station.pump() == []
    station.run_ticks(2.0)
    assert station.pump() == [StartCalibration(*who(station), Kind.COMPASS, autosave=True)]


def test_a_delayed_start_cancelled_before_it_starts_never_reaches_the_pipeline(station, clock):
    start(station, delay_s=2.0)
    ack, after, requests = station.command(DO_CANCEL_MAG_CAL, 0)
    assert (ack.result, requests) == (ACCEPTED, [])
    assert texts(after) == ["Calibration cancelled"]
    station.run_ticks(3.0)
    assert station.pump() == []
    assert station.heartbeat_state() == STATE_ACTIVE


@pytest.mark.parametrize(
    ("command", "params"),
    [
        (DO_START_MAG_CAL, (256, 0, 1)),
        (DO_START_MAG_CAL, (-1, 0, 1)),
        (DO_START_MAG_CAL, (0.5, 0, 1)),
        (DO_START_MAG_CAL, (2, 0, 1)),  # compass 1: the bridge has compass 0 only
        (DO_START_MAG_CAL, (0, 0, 1, math.nan)),
        (DO_START_MAG_CAL, (0, 0, 1, -1)),
        (DO_ACCEPT_MAG_CAL, (300,)),
        (DO_CANCEL_MAG_CAL, (-3,)),
    ],
)
def test_bad_masks_and_delays_fail(station, command, params):
    ack, _, requests = station.command(command, *params)
    assert (ack.result, requests) == (FAILED, [])
    assert station.heartbeat_state() == STATE_ACTIVE


def test_min_max_calibration_uses_the_compass_messages(station, clock):
    ack, _, requests = station.command(31010, 1, 0)  # USER_1: min/max, no autosave
    assert ack.result == ACCEPTED
    assert requests == [StartCalibration(*who(station), Kind.COMPASS_MINMAX, autosave=False)]
    station.update(Kind.COMPASS_MINMAX, State.COLLECTING, "Turning", pct=45.0)
    assert (
        of_type(station.run_ticks(clock.now_s + 0.3), "MAG_CAL_PROGRESS")[-1].completion_pct == 45
    )
    station.update(Kind.COMPASS_MINMAX, State.SUCCESS, "Done", fit=FIT, awaiting_accept=True)
    ack, _, requests = station.command(DO_ACCEPT_MAG_CAL, 0)
    assert ack.result == ACCEPTED and requests == [AcceptCalibration(*who(station))]
