"""Scenarios: self-consistent truth, the report's courses, reproducibility."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from bridge import quaternion as qm
from bridge.sim.earth import GRAVITY_MPS2
from bridge.sim.motion import TruthState, truth_from_pose
from bridge.sim.scenarios import SCENARIOS, GroundCourse, Leg, create_scenario


def _rk4_attitude(scenario, t0: float, t1: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Integrate q' = q * (0, omega) / 2 with classic RK4, omega from the truth at t, t + h/2,
    t + h; returns (integrated, truth) quaternions at t1."""

    def deriv(q: np.ndarray, w: np.ndarray) -> np.ndarray:
        return 0.5 * np.array(qm.multiply(q, (0.0, w[0], w[1], w[2])))

    h = 1.0 / rate_hz
    steps = round((t1 - t0) * rate_hz)
    q = scenario.truth(t0).quaternion.copy()
    for i in range(steps):
        t = t0 + i * h
        w0 = scenario.truth(t).angular_velocity_rads
        wm = scenario.truth(t + 0.5 * h).angular_velocity_rads
        w1 = scenario.truth(t + h).angular_velocity_rads
        k1 = deriv(q, w0)
        k2 = deriv(q + 0.5 * h * k1, wm)
        k3 = deriv(q + 0.5 * h * k2, wm)
        k4 = deriv(q + h * k3, w1)
        q = q + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        q /= np.linalg.norm(q)
    return q, scenario.truth(t0 + steps * h).quaternion


def _integrate_position(scenario, t0: float, t1: float, rate_hz: float) -> TruthState:
    """Double-integrate the NED acceleration (Simpson per step: exact for quadratic
    acceleration); returns a TruthState-like pair via position/velocity arrays."""
    h = 1.0 / rate_hz
    steps = round((t1 - t0) * rate_hz)
    start = scenario.truth(t0)
    p = start.position_m.copy()
    v = start.velocity_mps.copy()
    for i in range(steps):
        t = t0 + i * h
        a0 = scenario.truth(t).acceleration_mps2
        am = scenario.truth(t + 0.5 * h).acceleration_mps2
        a1 = scenario.truth(t + h).acceleration_mps2
        p = p + h * v + h * h / 6.0 * (a0 + 2.0 * am)
        v = v + h / 6.0 * (a0 + 4.0 * am + a1)
    end = scenario.truth(t0 + steps * h)
    return TruthState(end.time_s, end.quaternion, end.angular_velocity_rads,
                      end.specific_force_mps2, p, v, end.acceleration_mps2)  # fmt: skip


def test_tumble_angular_velocity_integrates_to_the_truth_quaternion() -> None:
    tumble = create_scenario("tumble", seed=7)
    integrated, truth = _rk4_attitude(tumble, 3.0, 23.0, 1000.0)
    error_deg = math.degrees(qm.angle_between(integrated, truth))
    assert error_deg < 0.001  # far under the 0.05 deg requirement


@pytest.mark.parametrize("name", ["smr-square", "smr-straight"])
def test_course_truth_is_self_consistent_over_a_whole_repetition(name: str) -> None:
    """Attitude from the rates and position from the acceleration, across the loop seam."""
    course = create_scenario(name, seed=2)
    assert isinstance(course, GroundCourse)
    t0, t1 = 2.0, course.period_s + 2.5
    integrated, truth = _rk4_attitude(course, t0, t1, 200.0)
    assert math.degrees(qm.angle_between(integrated, truth)) < 0.001
    assert np.dot(integrated, truth) > 0  # sign continuous across the seam too
    end = _integrate_position(course, t0, t1, 200.0)
    final = course.truth(t1)
    np.testing.assert_allclose(end.position_m, final.position_m, atol=1e-6)
    np.testing.assert_allclose(end.velocity_mps, final.velocity_mps, atol=1e-6)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_analytic_truth_matches_numeric_derivatives_of_the_pose(name: str) -> None:
    scenario = create_scenario(name, seed=5)
    rng = np.random.default_rng(11)
    for t in rng.uniform(0.01, 200.0, size=60):
        a = scenario.truth(t)
        n = truth_from_pose(scenario.pose, t)  # type: ignore[attr-defined]
        assert qm.angle_between(a.quaternion, n.quaternion) < 1e-9
        np.testing.assert_allclose(a.angular_velocity_rads, n.angular_velocity_rads, atol=1e-5)
        np.testing.assert_allclose(a.position_m, n.position_m, atol=1e-12)
        np.testing.assert_allclose(a.velocity_mps, n.velocity_mps, atol=1e-5)
        np.testing.assert_allclose(a.acceleration_mps2, n.acceleration_mps2, atol=1e-4)
        np.testing.assert_allclose(a.specific_force_mps2, n.specific_force_mps2, atol=1e-4)


def test_still_has_zero_rates_and_g_specific_force() -> None:
    still = create_scenario("still")
    for t in (0.0, 1.0, 1234.5):
        truth = still.truth(t)
        assert truth.time_s == t
        np.testing.assert_array_equal(truth.angular_velocity_rads, np.zeros(3))
        np.testing.assert_array_equal(truth.velocity_mps, np.zeros(3))
        np.testing.assert_array_equal(truth.acceleration_mps2, np.zeros(3))
        assert np.linalg.norm(truth.specific_force_mps2) == pytest.approx(GRAVITY_MPS2, abs=1e-12)
    roll, pitch, yaw = (math.degrees(a) for a in qm.to_euler(still.truth(0).quaternion))
    assert 1 < abs(roll) < 6 and 1 < abs(pitch) < 6 and abs(yaw) > 10


def _sampled(scenario, t0: float, t1: float, rate_hz: float) -> list[TruthState]:
    return [scenario.truth(t) for t in np.arange(t0, t1, 1.0 / rate_hz)]


def test_tumble_is_smooth_fast_enough_and_covers_most_attitudes() -> None:
    tumble = create_scenario("tumble", seed=0)
    states = _sampled(tumble, 0.0, 240.0, 50.0)
    w = np.array([s.angular_velocity_rads for s in states])
    peak_dps = np.degrees(np.linalg.norm(w, axis=1).max())
    assert 80.0 < peak_dps < 160.0
    np.testing.assert_array_equal([s.position_m for s in states], np.zeros((len(states), 3)))
    # Smooth: the rates change by at most a few deg/s between 20 ms samples.
    assert np.degrees(np.abs(np.diff(w, axis=0)).max()) < 10.0
    # Pitch stays clear of gimbal lock, so Euler-angle filters can follow it.
    pitch_deg = [abs(math.degrees(qm.to_euler(s.quaternion)[1])) for s in states]
    assert 40.0 < max(pitch_deg) < 65.0
    # Gravity direction in body axes visits the 24 directions of a cube's faces, edges and
    # corners that are not straight along the nose (pitch +/-90 deg).
    down = -np.array([s.specific_force_mps2 for s in states]) / GRAVITY_MPS2
    cube = np.array(
        [
            (i, j, k)
            for i in (-1, 0, 1)
            for j in (-1, 0, 1)
            for k in (-1, 0, 1)
            if (i, j, k) != (0, 0, 0)
        ],
        dtype=float,
    )
    cube /= np.linalg.norm(cube, axis=1)[:, None]
    visited = set(np.unique((down @ cube.T).argmax(axis=1)).tolist())
    nose = {i for i, c in enumerate(cube) if abs(c[0]) == 1.0}
    assert visited == set(range(26)) - nose


def test_scenarios_are_reproducible_and_seeded() -> None:
    for name in SCENARIOS:
        a = create_scenario(name, seed=3).truth(17.3)
        b = create_scenario(name, seed=3).truth(17.3)
        np.testing.assert_array_equal(a.quaternion, b.quaternion)
        np.testing.assert_array_equal(a.angular_velocity_rads, b.angular_velocity_rads)
        np.testing.assert_array_equal(a.specific_force_mps2, b.specific_force_mps2)
    a = create_scenario("tumble", seed=3).truth(17.3)
    b = create_scenario("tumble", seed=4).truth(17.3)
    assert qm.angle_between(a.quaternion, b.quaternion) > 1e-3


def _still_yaws_deg(course: GroundCourse) -> list[float]:
    """Heading in the middle of every still leg of one repetition."""
    return [
        math.degrees(qm.to_euler(course.truth(start + duration / 2).quaternion)[2])
        for kind, start, duration in course.legs
        if kind == "still"
    ]


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def test_square_drives_four_sides_with_four_left_turns_and_returns() -> None:
    course = create_scenario("smr-square", seed=1)
    assert isinstance(course, GroundCourse)
    kinds = [kind for kind, _, _ in course.legs]
    assert kinds.count("drive") == 4 and kinds.count("turn") == 4
    yaws = _still_yaws_deg(course)
    assert yaws[0] == pytest.approx(20.0, abs=1e-9)
    turns = [_wrap_deg(b - a) for a, b in itertools.pairwise(yaws) if abs(_wrap_deg(b - a)) > 1]
    assert turns == pytest.approx([-90.0] * 4, abs=1e-9)
    # Corners of a 1.2 m square, start at the origin, first side along 20 deg.
    corners = [
        course.truth(start + duration / 2).position_m
        for kind, start, duration in course.legs
        if kind == "turn"
    ]
    for i, corner in enumerate(corners):
        assert np.linalg.norm(corner - (corners[i - 1] if i else np.zeros(3))) == pytest.approx(
            1.2, abs=1e-12
        )
    assert math.degrees(math.atan2(corners[0][1], corners[0][0])) == pytest.approx(20.0)
    assert np.linalg.norm(corners[3]) < 1e-3  # back at the start
    # Path length by integrating the speed over one repetition.
    states = _sampled(course, 0.0, course.period_s, 100.0)
    speed = np.linalg.norm([s.velocity_mps for s in states], axis=1)
    assert speed.sum() / 100.0 == pytest.approx(4.8, abs=1e-3)
    assert speed.max() == pytest.approx(0.3, abs=1e-6)
    end = course.truth(course.period_s - 0.1)
    assert np.linalg.norm(end.position_m) < 1e-3
    np.testing.assert_array_equal(end.velocity_mps, np.zeros(3))
    # Still at the start long enough for filters to settle.
    first_move = next(start for kind, start, _ in course.legs if kind != "still")
    assert first_move >= 3.0


def test_straight_drives_out_5_m_turns_around_and_comes_back() -> None:
    course = create_scenario("smr-straight", seed=1)
    assert isinstance(course, GroundCourse)
    states = _sampled(course, 0.0, course.period_s, 100.0)
    pos = np.array([s.position_m for s in states])
    far = np.linalg.norm(pos, axis=1).argmax()
    assert np.linalg.norm(pos[far]) == pytest.approx(5.0, abs=1e-9)
    assert math.degrees(math.atan2(pos[far][1], pos[far][0])) == pytest.approx(20.0)
    assert np.linalg.norm(pos[-1]) < 1e-3
    yaws = _still_yaws_deg(course)
    assert yaws[0] == pytest.approx(20.0, abs=1e-9)
    assert _wrap_deg(yaws[2]) == pytest.approx(-160.0, abs=1e-9)  # after the 180 deg turn
    assert _wrap_deg(yaws[-1]) == pytest.approx(20.0, abs=1e-9)  # facing the start heading again
    np.testing.assert_allclose(pos[:, 2], 0.0)


@pytest.mark.parametrize("name", ["smr-square", "smr-straight"])
def test_course_acceleration_has_no_jumps(name: str) -> None:
    """Linear and angular acceleration continuous: consecutive 1 ms samples differ by no more
    than the bounded jerk allows (a step would show up as a jump of ~0.3 m/s^2)."""
    course = create_scenario(name, seed=0)
    assert isinstance(course, GroundCourse)
    states = _sampled(course, 0.0, course.period_s + 1.0, 1000.0)
    acc = np.array([s.acceleration_mps2 for s in states])
    assert np.linalg.norm(acc, axis=1).max() == pytest.approx(0.3, rel=1e-3)
    assert np.abs(np.diff(acc, axis=0)).max() < 0.002
    yaw_rate = np.array([s.angular_velocity_rads[2] for s in states])
    yaw_accel = np.diff(yaw_rate) * 1000.0
    assert np.abs(yaw_accel).max() == pytest.approx(1.5 * math.radians(60) / 0.75, rel=1e-2)
    assert np.abs(np.diff(yaw_accel)).max() < 0.03
    # Level: roll and pitch stay within the tiny vibration; none at all while standing still.
    euler = np.degrees([qm.to_euler(s.quaternion)[:2] for s in states])
    assert np.abs(euler).max() < 0.2
    still = np.array(
        [np.linalg.norm(s.velocity_mps) == 0 and s.angular_velocity_rads[2] == 0 for s in states]
    )
    np.testing.assert_array_equal(euler[still], 0.0)


def test_course_must_close() -> None:
    with pytest.raises(ValueError, match="does not return to its start"):
        GroundCourse("open", "", [Leg("still", 1), Leg("drive", 1.0), Leg("still", 1)])
    with pytest.raises(ValueError, match="unknown leg kind"):
        GroundCourse("bad", "", [Leg("still", 1), Leg("fly", 1.0), Leg("still", 1)])


def test_create_scenario_lists_valid_names() -> None:
    with pytest.raises(ValueError, match="still, tumble, smr-square, smr-straight"):
        create_scenario("loop-the-loop")
    for name, description in SCENARIOS.items():
        scenario = create_scenario(name)
        assert scenario.name == name
        assert scenario.description == description


@pytest.mark.parametrize("t", [-0.001, math.nan, math.inf])
def test_bad_time_is_rejected(t: float) -> None:
    with pytest.raises(ValueError, match="scenario time"):
        create_scenario("tumble").truth(t)
