"""The calibration tracker, fed constructed pymavlink messages and STATUSTEXT lines as the
bridge sends them (its own builders where it has them), at chosen times: fast and exact."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import all as dialect

from bridge.mavlink.calibration_messages import accelcal_vehicle_pos
from bridge.mavlink.status_messages import command_ack
from tui.calibration_check import CalibrationCheck, SensorCalibration, spread_pct
from tui.calibration_kinds import SIX_POSITIONS, Kind, asked_turns, fitness_band
from tui.calibration_motion import TurnCounter, closest_position, reading
from tui.calibration_orientation import describe
from tui.calibration_tracker import CalibrationTracker, Phase
from tui.widgets.coverage import CELLS, covered

PREFLIGHT = dialect.MAV_CMD_PREFLIGHT_CALIBRATION


def ack(command: int, result: int) -> object:
    return command_ack(command, result, 255, 190)


def heartbeat(status: int) -> object:
    return dialect.MAVLink_heartbeat_message(0, 0, 0, 0, status, 3)


def mag_progress(pct: int, mask: bytes, status: int = dialect.MAG_CAL_RUNNING_STEP_ONE) -> object:
    return dialect.MAVLink_mag_cal_progress_message(
        0, 1, status, 1, pct, list(mask.ljust(10, b"\0")), 0.0, 0.0, 0.0
    )


def mag_report(status: int, autosaved: int, fitness: float = 3.0) -> object:
    return dialect.MAVLink_mag_cal_report_message(
        0, 1, status, autosaved, fitness, 1, 2, 3, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0
    )


def accel_started(now: float = 0.0) -> CalibrationTracker:
    t = CalibrationTracker()
    command, params = t.start(Kind.ACCEL, now)
    assert (command, params[4]) == (PREFLIGHT, 1)
    t.feed(ack(PREFLIGHT, dialect.MAV_RESULT_ACCEPTED), now + 0.1)
    return t


def test_next_only_when_asked_and_once_per_request() -> None:
    t = accel_started()
    assert t.phase is Phase.RUNNING and not t.can_next
    assert not t.next(0.2)  # nothing asked yet
    t.statustext("Place vehicle level and press any key.", 0.3)
    t.feed(accelcal_vehicle_pos(SIX_POSITIONS[0], 255, 190), 0.3)
    assert t.can_next and t.step == 0 and t.steps() == ["current"] + ["pending"] * 5
    assert t.next(1.0)
    assert not t.next(1.1)  # a second press is no second confirmation
    t.feed(accelcal_vehicle_pos(SIX_POSITIONS[0], 255, 190), 1.3)  # crossed ours in flight
    assert not t.can_next and t.phase is Phase.MEASURING
    t.statustext("Place vehicle on its LEFT side and press any key.", 4.0)
    assert t.can_next and t.step == 1
    assert t.steps() == ["done", "current"] + ["pending"] * 4
    assert t.fraction() == pytest.approx(1 / 6)


def test_a_request_still_repeated_after_the_grace_means_next_got_lost() -> None:
    t = accel_started()
    t.feed(accelcal_vehicle_pos(SIX_POSITIONS[0], 255, 190), 0.3)
    assert t.next(1.0)
    t.feed(accelcal_vehicle_pos(SIX_POSITIONS[0], 255, 190), 5.0)
    assert t.can_next and "press Next again" in t.reason


def test_a_position_asked_again_says_why() -> None:
    t = accel_started()
    t.statustext("Place vehicle on its LEFT side and press any key.", 0.3)
    t.next(1.0)
    t.statustext(
        "The vehicle is on its RIGHT side, expected on its LEFT side. "
        "Place vehicle on its LEFT side and press any key.",
        5.0,
    )
    assert t.can_next and t.step == 1
    assert t.reason.startswith("The vehicle is on its RIGHT side")
    assert t.instruction == "Place vehicle on its LEFT side and press any key."


def test_six_positions_end_in_success_or_failure() -> None:
    t = accel_started()
    t.feed(accelcal_vehicle_pos(dialect.ACCELCAL_VEHICLE_POS_SUCCESS, 255, 190), 9.0)
    assert t.phase is Phase.SUCCESS and t.steps() == ["done"] * 6 and not t.busy
    f = accel_started()
    f.statustext("Calibration FAILED: the fit's residual 0.2 m/s^2 exceeds 0.1", 3.0)
    assert f.phase is Phase.FAILED and f.reason.startswith("the fit's residual")


def test_gyro_movement_failure_is_reported_with_its_reason() -> None:
    t = CalibrationTracker()
    command, params = t.start(Kind.GYRO, 0.0)
    assert (command, params[0]) == (PREFLIGHT, 1)
    t.feed(ack(PREFLIGHT, dialect.MAV_RESULT_IN_PROGRESS), 0.1)
    t.statustext("Hold the vehicle still: measuring the gyro bias.", 0.2)
    assert t.phase is Phase.RUNNING and t.fraction() is None
    t.statustext("Calibration FAILED: the vehicle moved (turning at 12 deg/s); put it down", 6.0)
    assert t.phase is Phase.RUNNING  # the final ACK carries the result
    t.feed(ack(PREFLIGHT, dialect.MAV_RESULT_FAILED), 6.1)
    assert t.phase is Phase.FAILED and t.reason.startswith("the vehicle moved")


def test_gyro_success_text_read_after_the_final_ack_is_kept() -> None:
    t = CalibrationTracker()
    t.start(Kind.GYRO, 0.0)
    t.feed(ack(PREFLIGHT, dialect.MAV_RESULT_IN_PROGRESS), 0.1)
    t.feed(ack(PREFLIGHT, dialect.MAV_RESULT_ACCEPTED), 5.0)
    t.statustext("Calibration successful: gyro bias 0.1, 0.2, 0.3 deg/s", 5.0)
    assert t.phase is Phase.SUCCESS and "gyro bias" in t.result


def test_compass_coverage_accept_and_applied() -> None:
    t = CalibrationTracker()
    command, params = t.start(Kind.COMPASS, 0.0)
    assert command == dialect.MAV_CMD_DO_START_MAG_CAL and params[2] == 0  # autosave off
    t.feed(ack(command, dialect.MAV_RESULT_ACCEPTED), 0.1)
    t.feed(mag_progress(10, b"\x0f"), 1.0)
    assert t.compass.sections == 4 and t.fraction() == pytest.approx(0.1)
    t.feed(mag_progress(60, b"\xff\xff"), 2.0)
    assert t.compass.sections == 16
    assert t.stall(6.9) is None and "keep rotating" in (t.stall(7.1) or "")
    t.feed(mag_report(dialect.MAG_CAL_SUCCESS, 0), 8.0)
    assert t.phase is Phase.ACCEPT and t.can_accept and t.busy
    t.accept_sent(8.5)
    t.feed(mag_report(dialect.MAG_CAL_SUCCESS, 0), 8.6)  # a repeat from before the Accept
    assert t.phase is Phase.ACCEPT and not t.can_accept
    assert "not reported the result applied" in (t.stall(12.0) or "")
    t.feed(mag_report(dialect.MAG_CAL_SUCCESS, 1), 9.0)
    assert t.phase is Phase.SUCCESS and not t.busy


def test_compass_failure_gives_the_specific_reason() -> None:
    t = CalibrationTracker()
    command, _ = t.start(Kind.COMPASS, 0.0)
    t.feed(ack(command, dialect.MAV_RESULT_ACCEPTED), 0.1)
    t.statustext("Calibration FAILED: the field radius 180 uT is implausible", 30.0)
    assert t.phase is Phase.RUNNING  # the report ends it
    t.feed(mag_report(dialect.MAG_CAL_FAILED_RADIUS, 0), 30.1)
    assert t.phase is Phase.FAILED
    assert t.reason.startswith("the field radius 180 uT") and "field strength" in t.reason


def test_locked_while_the_bridge_calibrates_for_someone_else() -> None:
    t = CalibrationTracker()
    t.feed(heartbeat(dialect.MAV_STATE_CALIBRATING), 0.0)
    assert t.busy and t.remote_busy and not t.ours_running
    with pytest.raises(RuntimeError):
        t.start(Kind.GYRO, 0.0)
    t.feed(heartbeat(dialect.MAV_STATE_ACTIVE), 1.0)
    t.start(Kind.GYRO, 1.0)
    assert t.ours_running


def test_refusal_and_no_answer_are_said() -> None:
    t = CalibrationTracker()
    t.start(Kind.LEVEL, 0.0)
    assert t.stall(2.0) is None
    assert "not answered the start for 4 s" in (t.stall(4.0) or "")
    t.feed(ack(PREFLIGHT, dialect.MAV_RESULT_TEMPORARILY_REJECTED), 4.1)
    t.statustext("Level calibration refused: the compass calibration is running", 4.2)
    assert t.phase is Phase.REFUSED and "compass calibration is running" in t.reason


def test_gyro_scale_axes_and_the_live_turn_count() -> None:
    assert asked_turns("Turn the vehicle 2 full turns about its Y axis and put it back.") == (1, 2)
    t = CalibrationTracker()
    command, params = t.start(Kind.GYRO_SCALE, 0.0, turns=2)
    assert command == dialect.MAV_CMD_USER_1 and params[:2] == (2, 2.0)
    t.feed(ack(command, dialect.MAV_RESULT_ACCEPTED), 0.1)
    t.statustext("Turn the vehicle 2 full turns about its X axis and put it back.", 0.2)
    assert t.can_next and t.steps() == ["current", "pending", "pending"]
    t.next(1.0)
    t.statustext("Turn the vehicle 2 full turns about its Y axis and put it back.", 9.0)
    assert t.steps() == ["done", "current", "pending"] and t.turns == 2
    counter = TurnCounter()
    counter.reset(1)
    for i in range(101):  # 2 s at 50 Hz, at pi rad/s about y: one full turn
        msg = dialect.MAVLink_highres_imu_message(
            i * 20_000, 0, 0, -9.8, 0, math.pi, 0, 0, 0, 0, 0, 0, 0, 0, 0b11_1111, 0
        )
        r = reading(msg)
        assert r is not None
        counter.add(r)
    assert counter.turns == pytest.approx(1.0, abs=1e-6)


def test_check_recalibrates_the_readings_with_the_new_parameters() -> None:
    identity = {f"INS_ACCSCAL_{a}": 1.0 for a in "XYZ"} | {f"COMPASS_DIA_{a}": 1.0 for a in "XYZ"}
    zeros = [
        f"{p}_{a}"
        for p in ("INS_ACCOFFS", "INS_ACCODI", "COMPASS_OFS", "COMPASS_ODI")
        for a in "XYZ"
    ] + ["AHRS_TRIM_X", "AHRS_TRIM_Y"]
    old_params = identity | dict.fromkeys(zeros, 0.0)
    new_params = old_params | {"INS_ACCOFFS_Z": 0.2, "INS_ACCSCAL_Z": 1.01}
    old, new = SensorCalibration.from_params(old_params), SensorCalibration.from_params(new_params)
    assert old is not None and new is not None
    check = CalibrationCheck()
    check.old, check.new = old, new
    true_g = np.array([0.0, 0.0, -9.80665])
    published = (true_g / 1.01) + np.array([0, 0, 0.2])  # what the uncalibrated device reads
    for _ in range(30):
        check.add(published, None, still=True, rotating=False)
    check.close_rest()
    assert check.residual_mps2() == pytest.approx(0.0, abs=1e-9)
    line = check.accel_line()
    assert line.before is not None and line.after == "9.807 m/s²" and line.good


def test_small_pure_pieces() -> None:
    assert [fitness_band(f) for f in (3.0, 12.0, 20.0)] == ["good", "fair", "poor"]
    assert covered(b"\x01\x80") == {0, 15} and len(np.unique(CELLS)) == 80
    assert closest_position(np.array([0.0, 9.8, 0.0]))[0] == dialect.ACCELCAL_VEHICLE_POS_LEFT
    o = describe(10)
    assert o is not None and o.summary() == "IMU x right, IMU y forward, IMU z up"
    assert describe(38) is None
    assert spread_pct(np.tile([30.0, 0.0, 40.0], (30, 1))) == pytest.approx(0.0)
