"""The handheld scenario: self-consistent truth, a hand's accelerations and rates, real rests,
every repetition home again and different, reproducible."""

from __future__ import annotations

import math

import numpy as np
import pytest
from motion_checks import integrate, sample

from bridge import quaternion as qm
from bridge.sim.handheld import HandheldScenario
from bridge.sim.scenarios import SCENARIOS, create_scenario


def test_handheld_is_a_registered_scenario() -> None:
    assert "handheld" in SCENARIOS
    scenario = create_scenario("handheld", seed=3)
    assert isinstance(scenario, HandheldScenario) and scenario.seed == 3


def test_truth_is_self_consistent_across_repetitions() -> None:
    scenario = HandheldScenario(seed=2)
    phases = scenario.phases(200.0)
    seam = phases[8][1]  # the start of the second repetition
    t0, t1 = phases[7][1] - 1.0, phases[9][1] + phases[9][2] + 1.0  # an excursion either side
    q, p, v = integrate(scenario.truth, t0, t1, 1000.0)
    end = scenario.truth(t1)
    assert t0 < seam < t1
    assert math.degrees(qm.angle_between(q, end.quaternion)) < 1e-4
    assert np.dot(q, end.quaternion) > 0  # the sign is continuous across the seam too
    # Simpson's rule errs by O(h^3) at the smootherstep's jerk steps (see test_sim_poses).
    np.testing.assert_allclose(p, end.position_m, atol=3e-5)
    np.testing.assert_allclose(v, end.velocity_mps, atol=3e-6)


@pytest.fixture(scope="module")
def ten_minutes() -> dict[int, tuple[HandheldScenario, np.ndarray, np.ndarray, np.ndarray]]:
    """(scenario, times, [|w| |a| |v| horizontal-distance lift roll pitch], still) per seed."""
    out = {}
    for seed in (0, 1, 2):
        scenario = HandheldScenario(seed)
        states = sample(scenario.truth, 0.0, 600.0, 0.02)
        times = np.array([s.time_s for s in states])
        euler = np.degrees([qm.to_euler(s.quaternion) for s in states])
        figures = np.array(
            [
                [
                    math.degrees(float(np.linalg.norm(s.angular_velocity_rads))),
                    float(np.linalg.norm(s.acceleration_mps2)),
                    float(np.linalg.norm(s.velocity_mps)),
                    float(np.hypot(*s.position_m[:2])),
                    float(-s.position_m[2]),
                ]
                for s in states
            ]
        )
        still = (figures[:, 0] == 0.0) & (figures[:, 2] == 0.0) & (figures[:, 1] == 0.0)
        out[seed] = (scenario, times, np.column_stack([figures, euler[:, :2]]), still)
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_moves_are_those_of_a_hand(ten_minutes, seed: int) -> None:
    _, _, figures, _ = ten_minutes[seed]
    rate, accel, speed, distance, lift, roll, pitch = figures.T
    assert rate.max() < 160.0  # deg/s, well inside the MPU-9250's +/-250
    assert accel.max() < 2.6  # m/s^2
    assert speed.max() < 1.1  # m/s
    assert distance.max() < 1.1 and 0.1 < lift.max() < 0.36  # on a desk
    assert np.abs(roll).max() < 50.0 and np.abs(pitch).max() < 50.0
    assert lift.min() > -1e-12  # never below the table


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_device_rests_on_the_table_between_moves_and_never_stops_in_the_air(
    ten_minutes, seed: int
) -> None:
    scenario, times, figures, still = ten_minutes[seed]
    phases = scenario.phases(600.0)
    rests = [(start, length) for kind, start, length in phases if kind == "rest"]
    assert all(length >= 4.0 for _, length in rests[1:]) and rests[0][1] == 5.0
    assert 0.5 < still.mean() < 0.7
    for start, length in rests:
        inside = (times > start + 1e-9) & (times < start + length - 1e-9)
        assert still[inside].all()
        lift = figures[inside, 4]
        assert np.abs(lift).max() < 1e-12  # on the table
    # In the hand, the device is never still for 0.5 s (so a filter sees no false rest).
    slow = (figures[:, 0] < 0.5) & (figures[:, 2] < 0.01) & ~still
    run, longest = 0, 0
    for flag in slow:
        run = run + 1 if flag else 0
        longest = max(longest, run)
    assert longest * 0.02 < 0.5


def test_every_repetition_ends_home_at_the_start_heading_and_differs_from_the_last() -> None:
    scenario = HandheldScenario(seed=6)
    starts = [start for kind, start, _ in scenario.phases(600.0) if kind == "rest"][::4]
    home = scenario.truth(0.0)
    for start in starts[1:]:
        s = scenario.truth(start + 1.0)
        np.testing.assert_allclose(s.position_m, home.position_m, atol=1e-12)
        assert qm.angle_between(s.quaternion, home.quaternion) < 1e-12
    lengths = np.diff(starts)
    assert len(set(np.round(lengths, 6))) == len(lengths)  # each repetition has its own plan


def test_a_seed_gives_the_same_motion_and_another_seed_another() -> None:
    a, b, c = HandheldScenario(4), HandheldScenario(4), HandheldScenario(5)
    for t in (7.0, 33.3, 812.5):
        np.testing.assert_array_equal(a.truth(t).quaternion, b.truth(t).quaternion)
        np.testing.assert_array_equal(a.truth(t).position_m, b.truth(t).position_m)
    assert not np.array_equal(a.truth(7.0).position_m, c.truth(7.0).position_m)


def test_far_times_are_planned_on_demand_and_bad_times_refused() -> None:
    scenario = HandheldScenario(seed=1)
    late = scenario.truth(8 * 3600.0)  # a night's run
    assert np.isfinite(late.quaternion).all() and np.hypot(*late.position_m[:2]) < 1.1
    with pytest.raises(ValueError, match="finite and >= 0"):
        scenario.truth(-0.1)
