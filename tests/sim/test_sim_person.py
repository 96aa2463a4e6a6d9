"""The simulated person: ArduPilot's six positions, placed as a person would, reproducibly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge import quaternion as qm
from bridge.calibration.accel_fit import POSITION_DIRECTIONS
from bridge.records import AccelPosition
from bridge.sim.person import (
    PersonSettings,
    SimulatedPerson,
    heading_of,
    position_attitude,
)
from bridge.sim.poses import ControllableMotion
from bridge.sim.scenarios import create_scenario

SIX = [p for p in AccelPosition if p not in (AccelPosition.SUCCESS, AccelPosition.FAILED)]
G = 9.80665


def _specific_force(q: tuple[float, ...]) -> np.ndarray:
    """What a still accelerometer reads in attitude ``q``: -g down, in the body frame."""
    return np.array(qm.rotate_inverse(q, (0.0, 0.0, -G)))


@pytest.mark.parametrize("position", SIX)
@pytest.mark.parametrize("heading_deg", [0.0, 40.0, -135.0])
def test_each_position_points_gravity_where_the_accelerometer_routine_expects_it(
    position: AccelPosition, heading_deg: float
) -> None:
    """The same convention on both sides: ArduPilot's positions as the calibration reads them
    (bridge.calibration.accel_fit), and as the person puts the device down."""
    q = position_attitude(position, math.radians(heading_deg))
    np.testing.assert_allclose(_specific_force(q) / G, POSITION_DIRECTIONS[position], atol=1e-12)
    assert heading_of(q) == pytest.approx(math.radians(heading_deg), abs=1e-9)


def test_position_attitude_refuses_the_end_markers() -> None:
    with pytest.raises(ValueError, match="not one of the six"):
        position_attitude(AccelPosition.SUCCESS, 0.0)


def _advance(motion: ControllableMotion, t_s: float) -> None:
    t = motion.now_s
    while t < t_s:
        t = min(t + 0.005, t_s)
        motion.truth(t)


def _place_all(seed: int) -> list[tuple[AccelPosition, float, float, np.ndarray]]:
    """(position, reaction delay, heading, still specific force) for each of the six."""
    motion = ControllableMotion(create_scenario("handheld", seed=1))
    person = SimulatedPerson(motion, seed=seed)
    _advance(motion, 2.0)
    out = []
    for position in SIX:
        change = person.place(position)
        _advance(motion, change.settled_s + 1.0)
        s = motion.truth_at(change.settled_s + 0.5)
        assert not s.angular_velocity_rads.any() and not s.velocity_mps.any()
        out.append(
            (
                position,
                change.moving_s - change.changed_s,
                heading_of(s.quaternion),
                s.specific_force_mps2,
            )
        )
    return out


def test_the_person_puts_the_device_down_nearly_square_after_a_human_delay() -> None:
    settings = PersonSettings()
    placed = _place_all(seed=3)
    headings = [h for _, _, h, _ in placed]
    for position, delay, heading, force in placed:
        assert settings.reaction_s[0] <= delay <= settings.reaction_s[1]
        tilt = math.degrees(math.acos(np.dot(force / G, POSITION_DIRECTIONS[position])))
        assert tilt <= settings.placement_tilt_deg + 1e-9
        # All positions face the heading the device had when the person took it.
        off = math.degrees(qm.wrap_angle(heading - headings[0]))
        assert abs(off) <= 2 * settings.placement_heading_deg + 1e-9
    assert (
        max(math.degrees(math.acos(np.dot(f / G, POSITION_DIRECTIONS[p]))) for p, _, _, f in placed)
        > 0.05
    )


def test_the_same_seed_places_the_same_way_and_another_seed_differently() -> None:
    a, b, c = _place_all(seed=3), _place_all(seed=3), _place_all(seed=4)
    for (_, da, ha, fa), (_, db, hb, fb) in zip(a, b, strict=True):
        assert da == db and ha == hb
        np.testing.assert_array_equal(fa, fb)
    assert [d for _, d, _, _ in a] != [d for _, d, _, _ in c]


def test_turns_tumble_and_putting_back() -> None:
    base = create_scenario("handheld", seed=2)
    motion = ControllableMotion(create_scenario("handheld", seed=2))
    person = SimulatedPerson(motion, seed=0)
    assert not person.holding
    turns = person.turn_about("Y", 2)
    assert person.holding and turns.kind == "turns"
    _advance(motion, turns.settled_s)
    tumble = person.tumble()
    assert tumble.kind == "tumble" and math.isinf(tumble.settled_s)
    _advance(motion, motion.now_s + 20.0)
    back = person.put_back()
    assert not person.holding
    _advance(motion, back.settled_s + 5.0)
    np.testing.assert_allclose(
        motion.truth_at(back.settled_s + 3.0).position_m, base.truth(3.0).position_m, atol=1e-12
    )


@pytest.mark.parametrize(
    "kwargs",
    [{"reaction_s": (2.0, 1.0)}, {"placement_tilt_deg": 25.0}, {"placement_heading_deg": -1.0}],
)
def test_bad_person_settings_are_refused(kwargs) -> None:
    with pytest.raises(ValueError):
        PersonSettings(**kwargs)
