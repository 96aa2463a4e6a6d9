"""Session flow and bad input: moving, cancel, wrong and duplicate confirmations, a magnet,
acceptance, time limits, determinism."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from calibration_sim import POSES_DEG, Operator, run_six_position, true_calibration

from bridge.calibration.model import CalibrationSet
from bridge.calibration.sessions import DEFAULT_SESSION_SETTINGS, start_session
from bridge.records import (
    AccelPosition,
    CalibrationFailure,
    CalibrationKind,
    CalibrationState,
)
from bridge.sim import DEFAULT_DEVICE_ERRORS, MagneticField

SHORT = dataclasses.replace(DEFAULT_SESSION_SETTINGS, wait_timeout_s=20.0)


def feed_moving(op: Operator, seconds: float, seed: int = 1) -> None:
    """Feed ``op.session`` with ``seconds`` of tumbling, already in full motion (the tumble's
    first 6 s, its rest and pick-up, are not fed)."""
    session, op.session = op.session, None
    samples = op.tumble_samples(6.0 + seconds, seed=seed)
    for _ in range(round(6.0 * op.rate_hz)):
        next(samples)
    op.session = session
    for _ in samples:
        pass


@pytest.mark.parametrize(
    "kind", [CalibrationKind.GYRO, CalibrationKind.LEVEL, CalibrationKind.SIMPLE_ACCEL]
)
def test_started_while_moving_fails_saying_why(kind: CalibrationKind) -> None:
    """Moving past the start grace (the person lets go of the device) fails, once."""
    op = Operator(seed=1)
    op.session = session = start_session(kind, CalibrationSet())
    assert session.progress.state is CalibrationState.COLLECTING
    assert session.progress.message.startswith("Hold the vehicle still")
    grace_s = DEFAULT_SESSION_SETTINGS.start_grace_s
    feed_moving(op, grace_s - 0.5)
    assert session.progress.state is CalibrationState.COLLECTING  # still letting go
    feed_moving(op, 2.0, seed=2)
    p = session.progress
    assert p.state is CalibrationState.FAILED
    assert p.failure is CalibrationFailure.MOVED
    assert p.message.startswith("Calibration FAILED: the vehicle moved (the ")
    assert p.message.endswith("put it down, keep it still and start again")
    assert p.result is None
    assert op.reports == [p]  # reported once, at the first block past the grace


def test_a_device_put_down_within_the_grace_is_measured() -> None:
    op = Operator(seed=3)
    op.session = session = start_session(CalibrationKind.GYRO, CalibrationSet())
    feed_moving(op, DEFAULT_SESSION_SETTINGS.start_grace_s - 1.5)
    op.move_to(0.0, 0.0, 0.0, 0.5)
    op.hold(DEFAULT_SESSION_SETTINGS.gyro_still_s + 1.0)
    assert session.progress.state is CalibrationState.SUCCESS


def test_cancel_mid_way_ends_without_a_result() -> None:
    op = Operator(seed=2)
    op.session = session = start_session(CalibrationKind.ACCEL, CalibrationSet())
    for position in (AccelPosition.LEVEL, AccelPosition.LEFT):
        op.move_to(*POSES_DEG[position], 0.0)
        op.confirm()
        op.hold(3.0)
    assert session.progress.position is AccelPosition.RIGHT
    p = session.cancel()
    assert p.state is CalibrationState.CANCELLED and p.result is None
    assert p.message == "Calibration cancelled: the previous calibration stays in force."
    assert session.feed(next(op.still_samples(0.01))) is None
    assert session.confirm().message == "The calibration has ended."
    assert session.progress == p
    assert session.cancel() is session.progress


def test_a_wrong_orientation_is_named_and_asked_for_again() -> None:
    op = Operator(seed=3)
    op.session = session = start_session(CalibrationKind.ACCEL, CalibrationSet())
    op.move_to(0, 0, 0)
    op.confirm()
    op.hold(3.0)
    op.move_to(*POSES_DEG[AccelPosition.RIGHT], 0.0)  # LEFT was asked for
    op.confirm()
    op.hold(3.0)
    p = session.progress
    assert p.state is CalibrationState.WAITING
    assert p.position is AccelPosition.LEFT
    assert p.message == (
        "The vehicle is on its RIGHT side, expected on its LEFT side. "
        "Place vehicle on its LEFT side and press any key."
    )
    op.move_to(*POSES_DEG[AccelPosition.LEFT], 0.0)
    op.confirm()
    op.hold(3.0)
    assert session.progress.position is AccelPosition.RIGHT


def test_confirmations_naming_another_position_are_refused() -> None:
    op = Operator(seed=4)
    op.session = session = start_session(CalibrationKind.ACCEL, CalibrationSet())
    op.confirm(AccelPosition.LEVEL)
    op.hold(3.0)
    assert session.progress.position is AccelPosition.LEFT
    p = session.confirm(AccelPosition.RIGHT)
    assert p.state is CalibrationState.WAITING
    assert p.message == (
        "RIGHT confirmed, but the vehicle should be on its LEFT side. "
        "Place vehicle on its LEFT side and press any key."
    )
    p = session.confirm(AccelPosition.LEVEL)
    assert p.message.startswith("The LEVEL position is done already. Place vehicle on its LEFT")
    assert session.confirm(AccelPosition.SUCCESS).message.startswith(
        "Position 16777215 is not one of the six."
    )
    assert session.progress.state is CalibrationState.WAITING
    op.move_to(*POSES_DEG[AccelPosition.LEFT], 0.0)
    assert session.confirm(AccelPosition.LEFT).state is CalibrationState.COLLECTING


def test_a_duplicate_confirmation_is_refused_and_advances_nothing() -> None:
    op = Operator(seed=5)
    op.session = session = start_session(CalibrationKind.ACCEL, CalibrationSet())
    op.confirm()
    op.hold(0.5)
    p = session.confirm()
    assert p.state is CalibrationState.COLLECTING
    assert p.message == (
        "Already measuring the vehicle level. Place vehicle level and press any key."
    )
    op.hold(3.0)
    assert session.progress.position is AccelPosition.LEFT
    assert session.progress.state is CalibrationState.WAITING


def test_moving_in_a_position_asks_for_it_again() -> None:
    op = Operator(seed=6)
    op.session = session = start_session(CalibrationKind.ACCEL, CalibrationSet())
    op.confirm()
    feed_moving(op, 15.0)
    p = session.progress
    assert p.state is CalibrationState.WAITING and p.position is AccelPosition.LEVEL
    assert p.message.startswith("The vehicle did not keep still (the ")
    assert p.message.endswith("Place vehicle level and press any key.")


def test_the_six_positions_end_with_ardupilots_success_text_and_position() -> None:
    op = Operator(seed=7)
    op.session = session = start_session(CalibrationKind.ACCEL, CalibrationSet())
    run_six_position(op)
    seen = list(dict.fromkeys((p.position, p.message) for p in op.reports))
    assert session.progress.position is AccelPosition.SUCCESS
    # ArduPilot's words first (ground stations match them), then the fit's residual.
    assert session.progress.message.startswith("Calibration successful: residual ")
    assert session.accel_fit is not None
    assert f"{session.accel_fit.residual_mps2:.4f} m/s^2" in session.progress.message
    prompts = [m for _, m in seen if m.startswith("Place vehicle")]
    assert prompts[0] == "Place vehicle level and press any key."
    assert prompts[-1] == "Place vehicle on its BACK and press any key."
    assert session.accel_fit is not None and session.accel_fit.residual_mps2 < 0.01


def test_a_magnet_nearby_fails_the_compass_with_bad_radius() -> None:
    """Turned next to a magnet fixed in the room: the field it sees is 200 uT."""
    op = Operator(seed=8, rate_hz=100.0, field_=MagneticField(intensity_ut=200.0))
    op.session = session = start_session(CalibrationKind.COMPASS, CalibrationSet())
    op.tumble(300.0, seed=3)
    p = session.progress
    assert p.state is CalibrationState.FAILED
    assert p.failure is CalibrationFailure.RADIUS
    assert "implausible for the Earth" in p.message and "a magnet or steel nearby?" in p.message
    assert p.fit is not None and p.fit.field_mgauss == pytest.approx(2000.0, rel=0.02)
    assert p.result is None


def test_a_magnet_on_the_device_fails_the_compass_with_its_offset() -> None:
    errors = dataclasses.replace(DEFAULT_DEVICE_ERRORS, mag_hard_iron_ut=(0.0, 400.0, 0.0))
    op = Operator(errors, seed=9, rate_hz=100.0)
    op.session = session = start_session(CalibrationKind.COMPASS, CalibrationSet())
    op.tumble(300.0, seed=3)
    p = session.progress
    assert p.failure is CalibrationFailure.FIT
    assert "the offset x is 400 uT (at most 180)" in p.message  # body x = IMU y


def test_without_autosave_the_compass_result_waits_for_accept() -> None:
    op = Operator(seed=10, rate_hz=100.0)
    op.session = session = start_session(CalibrationKind.COMPASS, CalibrationSet(), autosave=False)
    op.tumble(300.0, seed=4)
    p = session.progress
    assert p.state is CalibrationState.SUCCESS and p.awaiting_accept
    assert p.message.endswith("accept to apply it")
    assert isinstance(p.result, CalibrationSet)
    accepted = session.accept()
    assert accepted.state is CalibrationState.SUCCESS and not accepted.awaiting_accept
    assert accepted.result == p.result
    assert session.accept().message == "There is no calibration result waiting to be accepted."
    assert session.progress == accepted  # a refusal leaves the last report alone
    assert session.cancel().state is CalibrationState.SUCCESS  # applied: nothing to cancel


def test_cancel_discards_a_result_awaiting_acceptance() -> None:
    op = Operator(seed=10, rate_hz=100.0)
    op.session = session = start_session(CalibrationKind.COMPASS, CalibrationSet(), autosave=False)
    op.tumble(300.0, seed=4)
    assert session.progress.awaiting_accept
    p = session.cancel()
    assert p.state is CalibrationState.CANCELLED and p.result is None and not p.awaiting_accept


@pytest.mark.parametrize(
    ("kind", "text"),
    [
        (CalibrationKind.ACCEL, "the vehicle was not placed level in time"),
        (CalibrationKind.COMPASS, "the turning did not cover the sphere in 20 s (1 of 80 sections"),
        (CalibrationKind.COMPASS_MINMAX, "the field never pointed along"),
        (CalibrationKind.GYRO_SCALE, "the vehicle was not turned about its X axis in time"),
    ],
)
def test_waiting_for_a_person_ends_with_a_timeout(kind: CalibrationKind, text: str) -> None:
    op = Operator(seed=11, rate_hz=100.0)
    op.session = session = start_session(kind, CalibrationSet(), settings=SHORT)
    op.hold(19.9)
    assert not session.progress.finished
    op.hold(0.2)
    p = session.progress
    assert p.state is CalibrationState.FAILED and p.failure is CalibrationFailure.TIMEOUT
    assert text in p.message, p.message


def test_reports_only_when_something_changes_and_runs_are_deterministic() -> None:
    def run() -> tuple[list, CalibrationSet]:
        op = Operator(seed=12)
        session = start_session(CalibrationKind.GYRO, CalibrationSet())
        reports = [r for s in op.still_samples(5.0) if (r := session.feed(s)) is not None]
        assert isinstance(session.progress.result, CalibrationSet)
        return reports, session.progress.result

    reports, result = run()
    assert len(reports) <= 101  # whole percents, then the result
    pcts = [r.completion_pct for r in reports]
    assert pcts == sorted(pcts) and pcts[-1] == 100.0
    assert reports[-1].state is CalibrationState.SUCCESS
    again, result_again = run()
    assert again == reports and result_again == result


@pytest.mark.parametrize(
    ("kind", "terms"),
    [
        (CalibrationKind.GYRO, ("gyro_bias_rads", "reference_temperature_c")),
        (CalibrationKind.LEVEL, ("level_trim_rad",)),
    ],
)
def test_results_replace_only_their_own_terms(kind: CalibrationKind, terms: tuple) -> None:
    current = CalibrationSet(
        gyro_bias_rads=(0.1, 0.2, 0.3),
        gyro_temp_coeff_rads_per_degc=(1e-4, 0.0, 0.0),
        reference_temperature_c=20.0,
        gyro_scale=(1.01, 0.99, 1.0),
        accel_offset_mps2=(0.5, 0.5, 0.5),
        mag_offset_ut=(1.0, 2.0, 3.0),
        mag_offdiag=(0.01, 0.0, 0.0),
        level_trim_rad=(0.01, 0.02),
    )
    op = Operator(seed=13)
    op.session = start_session(kind, current)
    op.hold(4.5)
    result = op.session.progress.result
    assert isinstance(result, CalibrationSet)
    assert all(getattr(result, t) != getattr(current, t) for t in terms)
    assert dataclasses.replace(result, **{t: getattr(current, t) for t in terms}) == current


def test_steps_nobody_asked_for_are_refused() -> None:
    session = start_session(CalibrationKind.GYRO, CalibrationSet())
    p = session.confirm()
    assert p.message == (
        "There is nothing to confirm: this calibration needs no steps. "
        "Hold the vehicle still: measuring the gyro bias."
    )
    assert p.state is CalibrationState.COLLECTING


def test_turn_counts_out_of_range_fail_at_the_start() -> None:
    session = start_session(CalibrationKind.GYRO_SCALE, CalibrationSet(), turns=0)
    assert session.progress.state is CalibrationState.FAILED
    assert (
        session.progress.message == "Calibration FAILED: the number of turns must be 1..10, got 0"
    )


def test_gyro_scale_refuses_a_turn_about_the_wrong_axis_then_takes_the_right_one() -> None:
    op = Operator(seed=14)
    op.session = session = start_session(CalibrationKind.GYRO_SCALE, CalibrationSet())
    op.confirm()  # confirm first, then turn: also accepted
    op.hold(1.5)
    op.turn(2, 1)  # Z, but X was asked for
    op.hold(1.5)
    p = session.progress
    assert p.state is CalibrationState.WAITING
    assert p.message == (
        "The vehicle turned about its Z axis, expected X. "
        "Turn the vehicle 1 full turn about its X axis and put it back."
    )
    op.turn(0, 1)
    op.hold(1.5)
    op.confirm()
    assert session.progress.message.startswith("Turn the vehicle 1 full turn about its Y axis")
    assert session.progress.completion_pct == pytest.approx(33.0)


def test_minmax_session_completes_on_the_default_device() -> None:
    """Min/max needs the field along each axis both ways. The tumble keeps pitch within about
    +/-61 deg, so under the default 70 deg dip the nose never comes within 10 deg of the field
    (the ellipsoid fit does not need it to): a 30 deg dip here."""
    truth = true_calibration(DEFAULT_DEVICE_ERRORS)
    op = Operator(seed=15, rate_hz=100.0, field_=MagneticField(inclination_deg=30.0))
    op.session = session = start_session(CalibrationKind.COMPASS_MINMAX, CalibrationSet())
    op.tumble(300.0, seed=5)
    p = session.progress
    assert p.state is CalibrationState.SUCCESS, p.message
    assert isinstance(p.result, CalibrationSet)
    assert np.abs(np.array(p.result.mag_offset_ut) - truth.mag_offset).max() < 2.0
    assert p.result.mag_offdiag == (0.0, 0.0, 0.0)
    assert not p.awaiting_accept


def test_a_timeout_in_the_six_positions_ends_at_position_failed() -> None:
    op = Operator(seed=16, rate_hz=50.0)
    op.session = session = start_session(CalibrationKind.ACCEL, CalibrationSet(), settings=SHORT)
    op.hold(21.0)
    assert session.progress.failure is CalibrationFailure.TIMEOUT
    assert session.progress.position is AccelPosition.FAILED


def test_a_confirmation_restarts_the_wait() -> None:
    op = Operator(seed=17, rate_hz=50.0)
    op.session = session = start_session(CalibrationKind.ACCEL, CalibrationSet(), settings=SHORT)
    op.hold(19.0)
    op.confirm()
    op.hold(3.0)  # past 20 s since the prompt, but not since the confirmation
    assert session.progress.state is CalibrationState.WAITING
    assert session.progress.position is AccelPosition.LEFT


@pytest.mark.parametrize(
    ("kind", "pose", "text"),
    [
        (CalibrationKind.LEVEL, (15.0, 0.0, 0.0), "deg; the level trim is at most 10 deg: place"),
        (
            CalibrationKind.SIMPLE_ACCEL,
            (180.0, 0.0, 0.0),
            "the vehicle is on its BACK, expected level",
        ),
    ],
)
def test_level_calibrations_refuse_a_vehicle_that_is_not_level(
    kind: CalibrationKind, pose: tuple, text: str
) -> None:
    op = Operator(seed=18)
    op.move_to(*pose)
    op.session = session = start_session(kind, CalibrationSet())
    op.hold(2.5)
    p = session.progress
    assert p.state is CalibrationState.FAILED and p.failure is CalibrationFailure.POSITION
    assert text in p.message, p.message
