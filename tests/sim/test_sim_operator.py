"""The simulated operator against a scripted bridge over UDP: it reads the calibration traffic
and moves the simulated device as a person would, and confirms like a ground station."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest
from motion_checks import body_direction, sample
from operator_rig import Rig

from bridge import quaternion as qm
from bridge.calibration import accel_fit, geodesic, gyro_scale, session_compass
from bridge.calibration.session_still import GyroSession
from bridge.mavlink.connection import EndpointError
from bridge.records import AccelPosition
from bridge.sim.earth import DEFAULT_FIELD
from bridge.sim.operator import OperatorSettings, SimOperator

SIX = [p for p in AccelPosition if p not in (AccelPosition.SUCCESS, AccelPosition.FAILED)]
G = 9.80665


@pytest.fixture
def rigs() -> Iterator[type[Rig]]:
    made: list[Rig] = []

    def make(**kwargs) -> Rig:
        rig = Rig(**kwargs)
        made.append(rig)
        return rig

    yield make  # type: ignore[misc]
    for rig in made:
        rig.close()


def _still(s) -> bool:
    """At rest (to rounding: at the very instant a move ends, t0 + d - t0 may fall a few ulp
    short of its end, where the S-curve's rate is ~1e-31)."""
    return bool(
        np.abs(s.angular_velocity_rads).max() < 1e-12 and np.abs(s.velocity_mps).max() < 1e-12
    )


def _tilt_deg(force: np.ndarray, position: AccelPosition) -> float:
    cos = float(np.dot(force / np.linalg.norm(force), accel_fit.POSITION_DIRECTIONS[position]))
    return math.degrees(math.acos(min(1.0, cos)))


def _ask_and_confirm(rig: Rig, position: AccelPosition) -> tuple[float, float]:
    """The bridge asks for ``position`` (prompt, then 42429 every simulated second) until the
    operator confirms; returns (settled_s, confirmed_s)."""
    placed = len(rig.events("place"))
    acks = len(rig.receive("COMMAND_ACK", 0))
    rig.text(accel_fit.prompt(position))
    rig.vehicle_pos(int(position))
    place = rig.wait_events("place", placed + 1)[-1]
    assert place.detail == position.name and place.change is not None
    settled = place.change.settled_s
    rig.advance(settled + rig.operator.settings.confirm_after_s + 0.2, 1.0,
                lambda: rig.vehicle_pos(int(position)))  # fmt: skip
    assert len(rig.receive("COMMAND_ACK", acks + 1)) == acks + 1
    return settled, rig.events("confirm")[-1].time_s


def test_six_positions_are_reached_held_and_confirmed_like_qgroundcontrol(rigs) -> None:
    rig = rigs(confirm="qgc")
    rig.advance(6.0)  # the hand is carrying the device
    assert np.linalg.norm(rig.motion.truth_at(6.0).velocity_mps) > 0.05
    rig.heartbeat(calibrating=True)
    assert rig.wait_events("still")[0].time_s == 6.0
    reaction = rig.person.settings.reaction_s
    for position in SIX:
        asked = rig.motion.now_s
        settled, confirmed = _ask_and_confirm(rig, position)
        place = rig.events("place")[-1]
        assert place.time_s == asked
        assert place.change is not None
        assert reaction[0] <= place.change.moving_s - asked <= reaction[1]
        assert confirmed >= settled + rig.operator.settings.confirm_after_s
        for s in sample(rig.motion.truth_at, settled, confirmed, 0.05):
            assert _still(s)
            assert _tilt_deg(s.specific_force_mps2, position) < 1.0
    acks = rig.receive("COMMAND_ACK", 6)
    assert [(a.command, a.result, a.target_system, a.target_component) for a in acks] == [
        (0, 1, 1, 1)
    ] * 6
    assert len(rig.events("place")) == 6  # the repeated 42429s moved nothing
    # The end: the last position marker, the text, the heartbeat; then, after a while, the
    # device goes back to where the base scenario starts, and the base plays again.
    rig.vehicle_pos(int(AccelPosition.SUCCESS))
    rig.text("Calibration successful")
    rig.heartbeat(calibrating=False)
    ended = rig.motion.now_s
    rig.advance(ended + rig.operator.settings.resume_after_s + 0.1)
    back = rig.wait_events("put back")[0]
    assert back.time_s >= ended + rig.operator.settings.resume_after_s
    assert back.change is not None
    rig.advance(back.change.settled_s + 10.0)
    later = rig.motion.truth_at(back.change.settled_s + 7.0)
    np.testing.assert_allclose(later.position_m, rig.base.truth(7.0).position_m, atol=1e-9)


@pytest.mark.parametrize("style", ["mavproxy", "missionplanner"])
def test_the_other_ground_stations_ways_of_confirming(rigs, style: str) -> None:
    rig = rigs(confirm=style)
    rig.advance(1.0)
    _ask_and_confirm_any(rig, AccelPosition.NOSEUP, style)


def _ask_and_confirm_any(rig: Rig, position: AccelPosition, style: str) -> None:
    rig.text(accel_fit.prompt(position))
    place = rig.wait_events("place")[-1]
    assert place.change is not None
    rig.advance(place.change.settled_s + rig.operator.settings.confirm_after_s + 0.1)
    if style == "mavproxy":
        (ack,) = rig.receive("COMMAND_ACK")
        assert (ack.command, ack.result) == (int(position), 1)
    else:
        longs = rig.receive("COMMAND_LONG")
        assert len(longs) == 1
        cmd = longs[0]
        assert (cmd.command, cmd.param1, cmd.target_system) == (42429, float(position), 1)


def test_without_the_flag_it_moves_but_never_confirms(rigs) -> None:
    rig = rigs()
    rig.advance(1.0)
    rig.vehicle_pos(int(AccelPosition.LEFT))
    rig.advance(20.0, 1.0, lambda: rig.vehicle_pos(int(AccelPosition.LEFT)))
    rig.vehicle_pos(int(AccelPosition.RIGHT))  # a later request: everything before it was read
    places = rig.wait_events("place", 2)
    assert [e.detail for e in places] == ["LEFT", "RIGHT"]
    assert rig.operator.stats().confirmations == 0
    assert rig.receive("COMMAND_ACK", 0) == []


def test_a_position_still_asked_for_after_the_confirmation_is_confirmed_again(rigs) -> None:
    rig = rigs(confirm="qgc")
    rig.advance(1.0)
    _, confirmed = _ask_and_confirm(rig, AccelPosition.LEVEL)
    again_s = confirmed + rig.operator.settings.reconfirm_s
    rig.advance(again_s + 1.5, 1.0, lambda: rig.vehicle_pos(int(AccelPosition.LEVEL)))
    acks = rig.receive("COMMAND_ACK", 2)
    assert len(acks) == 2
    assert rig.events("confirm")[1].time_s >= again_s
    assert len(rig.events("place")) == 1


def test_compass_calibration_tumbles_through_all_orientations_until_the_report(rigs) -> None:
    rig = rigs(confirm="qgc")
    rig.advance(2.0)
    rig.heartbeat(calibrating=True)
    rig.text(session_compass.PROMPT)
    tumble = rig.wait_events("tumble")[0]
    assert tumble.change is not None
    start = tumble.change.moving_s
    rig.advance(start + 75.0, 0.1, rig.mag_cal_progress)  # MAG_CAL_PROGRESS at 10 Hz
    assert len(rig.events("tumble")) == 1 and not rig.events("still")[1:]
    states = sample(rig.motion.truth_at, start, start + 75.0, 0.01)
    sections = geodesic.sections(body_direction(states, DEFAULT_FIELD.ned_ut()))
    assert len(set(sections.tolist())) == 80
    rig.mag_cal_report(autosaved=False)
    stop = rig.wait_events("still", 2)[-1]
    (accept,) = rig.receive("COMMAND_LONG")
    assert accept.command == 42425  # MAV_CMD_DO_ACCEPT_MAG_CAL: the result awaited it
    rig.advance(stop.time_s + 5.0)
    for s in sample(rig.motion.truth_at, stop.time_s + 0.5, stop.time_s + 5.0, 0.1):
        assert _still(s)


def test_a_tumble_stops_when_the_compass_progress_stops(rigs) -> None:
    rig = rigs()
    rig.advance(2.0)
    rig.text(session_compass.PROMPT)  # the prompt comes first: tumble, progress or not
    rig.wait_events("tumble")
    rig.advance(12.0)
    rig.heartbeat(calibrating=False)  # once read, the time-driven steps have run at 12 s too
    assert not rig.events("still")
    rig.advance(20.0, 0.1, rig.mag_cal_progress)  # progress at 10 Hz, then none
    quiet = rig.operator.settings.compass_quiet_s
    rig.advance(20.0 + quiet + 0.2)
    stop = rig.wait_events("still")[0]
    assert stop.detail == "no compass progress" and stop.time_s >= 20.0 + quiet
    assert len(rig.events("tumble")) == 1


@pytest.mark.parametrize(("axis", "turns"), [("Y", 2), ("Z", 1)])
def test_a_chunked_gyro_scale_prompt_gives_the_turns_asked_for(rigs, axis: str, turns: int) -> None:
    rig = rigs(confirm="qgc")
    rig.advance(2.0)  # lying on the table
    start = rig.motion.truth_at(2.0).quaternion
    rig.text(gyro_scale.prompt("XYZ".index(axis), turns), text_id=11)
    event = rig.wait_events("turns")[0]
    assert event.detail == f"{turns} about {axis}" and event.change is not None
    settled = event.change.settled_s
    rig.advance(settled + rig.operator.settings.confirm_after_s + 0.1)
    (ack,) = rig.receive("COMMAND_ACK")
    assert (ack.command, ack.result) == (0, 1)
    states = sample(rig.motion.truth_at, 2.0, settled, 0.001)
    turned = np.trapezoid([s.angular_velocity_rads for s in states], dx=0.001, axis=0)
    i = "XYZ".index(axis)
    assert turned[i] == pytest.approx(2.0 * math.pi * turns, abs=1e-4)
    assert np.abs(np.delete(turned, i)).max() < 1e-9
    assert math.degrees(qm.angle_between(start, rig.motion.truth_at(settled).quaternion)) < 1e-9


def test_a_hold_still_prompt_stops_a_device_being_carried(rigs) -> None:
    rig = rigs()
    rig.advance(6.2)
    assert np.linalg.norm(rig.motion.truth_at(6.2).velocity_mps) > 0.05
    rig.text(GyroSession.prompt_text)
    stop = rig.wait_events("still")[0]
    assert stop.time_s == 6.2
    rig.advance(30.0)
    for s in sample(rig.motion.truth_at, 6.2 + rig.motion.settings.settle_s, 30.0, 0.05):
        assert _still(s)


def test_a_failure_asking_for_a_level_surface_puts_the_device_down_level(rigs) -> None:
    rig = rigs()
    rig.advance(1.0)
    rig.vehicle_pos(int(AccelPosition.BACK))
    back = rig.wait_events("place")[0]
    assert back.change is not None
    rig.advance(back.change.settled_s + 1.0)
    rig.text("Calibration FAILED: the vehicle is tilted 180 deg; the level trim is at most 10 deg: "
             "place the vehicle level", text_id=3)  # fmt: skip
    level = rig.wait_events("place", 2)[-1]
    assert level.change is not None
    rig.advance(level.change.settled_s + 1.0)
    force = rig.motion.truth_at(level.change.settled_s + 0.5).specific_force_mps2
    assert _tilt_deg(force, AccelPosition.LEVEL) < 1.0


def test_bad_input_is_counted_and_moves_nothing(rigs) -> None:
    rig = rigs()
    rig.advance(1.0)
    rig.vehicle_pos(99)
    rig.text("PreArm: compass not calibrated")
    rig.raw(b"\xfd\x09garbage, not MAVLink")
    rig.text(GyroSession.prompt_text)  # a sentinel: once it acts, all of the above was read
    rig.wait_events("still")
    assert [e.what for e in rig.operator.events()] == ["still"]
    stats = rig.operator.stats()
    assert stats.bad_positions == 1
    assert stats.texts_ignored == 1 and stats.texts_understood == 1
    assert stats.bad_packets >= 1


def test_the_same_seed_and_requests_give_the_same_motion(rigs) -> None:
    changes = []
    for _ in range(2):
        rig = rigs(seed=7)
        rig.advance(1.0)
        for i, position in enumerate((AccelPosition.LEFT, AccelPosition.NOSEDOWN)):
            rig.vehicle_pos(int(position))
            events = rig.wait_events("place", i + 1)
            assert len(events) == i + 1
            event = events[-1]
            assert event.change is not None
            rig.advance(event.change.settled_s + 0.5)
        changes.append([e.change for e in rig.events("place")])
    assert changes[0] == changes[1]


def test_a_port_in_use_is_a_clear_error_and_stop_is_idempotent(rigs) -> None:
    rig = rigs()
    other = SimOperator(rig.person, OperatorSettings(port=rig.operator.port))
    with pytest.raises(EndpointError, match=f"127.0.0.1:{rig.operator.port}"):
        other.start()
    rig.operator.stop()
    rig.operator.stop()
    assert not rig.operator.running
    with pytest.raises(ValueError, match="confirm style"):
        OperatorSettings(confirm="keyboard")
