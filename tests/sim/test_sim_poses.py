"""Controllable motion: the base untouched, self-consistent truth through changes, smooth
changes, the commanded poses reached, sphere coverage of a tumble, reboots, threads."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from motion_checks import body_direction, integrate, sample

from bridge import quaternion as qm
from bridge.calibration import geodesic
from bridge.sim.earth import DEFAULT_FIELD
from bridge.sim.poses import ControllableMotion, MotionChange
from bridge.sim.scenarios import create_scenario


def _advance(motion: ControllableMotion, t_s: float, step_s: float = 0.005) -> None:
    """Sample the motion up to ``t_s``, as a simulator does."""
    t = motion.now_s
    while t < t_s:
        t = min(t + step_s, t_s)
        motion.truth(t)


def test_an_untouched_motion_is_its_base_bit_for_bit() -> None:
    base = create_scenario("tumble", seed=3)
    motion = ControllableMotion(create_scenario("tumble", seed=3))
    for t in np.arange(0.0, 30.0, 0.0123):
        a, b = base.truth(float(t)), motion.truth(float(t))
        for field in ("quaternion", "angular_velocity_rads", "specific_force_mps2", "position_m"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
        assert a.time_s == b.time_s


def test_truth_stays_self_consistent_through_changes_made_mid_motion() -> None:
    """Commands land while the hand carries and turns the device; integrating the rates and
    the acceleration still gives the truth's attitude and position (to RK4/Simpson accuracy)."""
    motion = ControllableMotion(create_scenario("handheld", seed=2))
    target = qm.from_euler(math.radians(80.0), math.radians(-20.0), 1.0)
    plan = {
        6.3: lambda: motion.hold(),  # in the middle of a carry
        7.0: lambda: motion.turn_to(target, delay_s=0.2),  # while still settling
        8.1: lambda: motion.tumble(delay_s=0.3),  # mid-turn
        21.7: lambda: motion.turn_about("Y", 2, delay_s=0.1),  # mid-tumble
        24.05: lambda: motion.hold(),  # mid-turns
        26.0: lambda: motion.resume_base(delay_s=0.4),
    }
    done: list[float] = []

    def before_step(t: float) -> None:
        for when, command in plan.items():
            if when not in done and t >= when:
                command()
                done.append(when)

    q, p, v = integrate(motion.truth, 0.0, 45.0, 1000.0, before_step)
    end = motion.truth_at(45.0)
    assert len(done) == len(plan) and motion.changes == len(plan)
    assert math.degrees(qm.angle_between(q, end.quaternion)) < 1e-4
    # The hand's smootherstep moves have jerk steps (~20 m/s^3 for a lift), where Simpson's
    # rule errs by O(h^3) per step: a few 1e-5 m over 45 s at 1 kHz (8x less per halved step).
    np.testing.assert_allclose(p, end.position_m, atol=1e-4)
    np.testing.assert_allclose(v, end.velocity_mps, atol=1e-5)


def _one_sided_rates(motion: ControllableMotion, t0: float, h: float) -> dict[str, np.ndarray]:
    before, at, after = (motion.truth_at(t) for t in (t0 - h, t0, t0 + h))
    return {
        "rate jump": after.angular_velocity_rads - before.angular_velocity_rads,
        "angular accel left": (at.angular_velocity_rads - before.angular_velocity_rads) / h,
        "angular accel right": (after.angular_velocity_rads - at.angular_velocity_rads) / h,
        "velocity jump": after.velocity_mps - before.velocity_mps,
        "accel left": (at.velocity_mps - before.velocity_mps) / h,
        "accel right": (after.velocity_mps - at.velocity_mps) / h,
        "attitude jump": np.array([qm.angle_between(before.quaternion, after.quaternion)]),
    }


@pytest.mark.parametrize("command", ["hold", "turn", "tumble", "turns", "base"])
def test_a_change_keeps_attitude_rate_and_acceleration_continuous(command: str) -> None:
    motion = ControllableMotion(create_scenario("handheld", seed=1))
    _advance(motion, 6.25)  # in the middle of the first carry: turning and moving
    state = motion.truth_at(6.25)
    assert np.linalg.norm(state.angular_velocity_rads) > 0.3
    assert np.linalg.norm(state.acceleration_mps2) > 0.1
    commands = {
        "hold": lambda: motion.hold(),
        "turn": lambda: motion.turn_to(qm.from_euler(1.0, 0.2, -2.0)),
        "tumble": lambda: motion.tumble(),
        "turns": lambda: motion.turn_about("X", 1),
        "base": lambda: motion.resume_base(),
    }
    change: MotionChange = commands[command]()
    assert change.changed_s == 6.25
    h = 1e-5
    d = _one_sided_rates(motion, 6.25, h)
    assert d["attitude jump"][0] < 1e-4  # about 2 h |omega|
    assert np.abs(d["rate jump"]).max() < 1e-3  # about 2 h |alpha|
    assert np.abs(d["velocity jump"]).max() < 1e-4
    # The acceleration on both sides agrees to the finite-difference error, far below its size.
    np.testing.assert_allclose(d["angular accel left"], d["angular accel right"], atol=2e-3)
    np.testing.assert_allclose(d["accel left"], d["accel right"], atol=1e-3)
    assert np.abs(d["angular accel left"]).max() > 0.1


def test_turn_to_reaches_the_target_then_holds_it_still() -> None:
    motion = ControllableMotion(create_scenario("still"))
    _advance(motion, 2.0)
    target = qm.from_euler(math.radians(-90.0), 0.0, math.radians(40.0))
    angle = qm.angle_between(motion.truth_at(2.0).quaternion, target)
    change = motion.turn_to(target, delay_s=1.3)
    assert change.kind == "turn" and change.target is not None
    assert change.moving_s == pytest.approx(3.3)
    # At a hand's pace: 90 deg/s cruise with 0.6 s S-curve ramps, i.e. angle / rate + 0.6 s.
    assert angle > math.radians(90.0) * 0.6  # long enough to reach the cruise rate
    expected_s = angle / math.radians(90.0) + 0.6
    assert change.settled_s - change.moving_s == pytest.approx(expected_s, abs=1e-9)
    still_before = sample(motion.truth_at, 2.0, change.moving_s, 0.01)
    assert all(np.array_equal(s.quaternion, still_before[0].quaternion) for s in still_before)
    turning = sample(motion.truth_at, change.moving_s, change.settled_s, 0.002)
    peak = max(np.linalg.norm(s.angular_velocity_rads) for s in turning)
    assert math.degrees(peak) == pytest.approx(90.0, rel=1e-6)
    for s in sample(motion.truth_at, change.settled_s, change.settled_s + 30.0, 0.5):
        assert math.degrees(qm.angle_between(s.quaternion, target)) < 1e-9
        assert not s.angular_velocity_rads.any() and not s.velocity_mps.any()
        np.testing.assert_allclose(s.specific_force_mps2, (0.0, 9.80665, 0.0), atol=1e-9)


def test_turn_about_makes_whole_turns_about_the_body_axis_and_ends_where_it_began() -> None:
    motion = ControllableMotion(create_scenario("still"))
    _advance(motion, 1.0)
    start = motion.truth_at(1.0).quaternion
    change = motion.turn_about("Z", -3, delay_s=0.5)
    states = sample(motion.truth_at, 1.0, change.settled_s + 1.0, 0.001)
    rates = np.array([s.angular_velocity_rads for s in states])
    turned = np.trapezoid(rates, dx=0.001, axis=0)
    assert turned[2] == pytest.approx(-6.0 * math.pi, abs=1e-5)
    assert np.abs(rates[:, :2]).max() == 0.0
    end = motion.truth_at(change.settled_s)
    assert math.degrees(qm.angle_between(start, end.quaternion)) < 1e-9


@pytest.mark.parametrize("start", [(0.0, 0.0, 0.0), (2.0, 0.5, -1.0), (-0.7, 1.2, 2.5)])
def test_a_tumble_points_the_field_and_gravity_into_all_80_sphere_sections(start) -> None:
    """What a compass calibration needs (ArduPilot's 80 sections of completion_mask), within
    75 s, at rates a hand makes and an MPU-9250 at +/-250 deg/s measures."""
    motion = ControllableMotion(create_scenario("still"))
    motion.turn_to(qm.from_euler(*start))
    _advance(motion, 5.0)
    change = motion.tumble(delay_s=1.0)
    assert math.isinf(change.settled_s)
    states = sample(motion.truth_at, 5.0, 80.0, 0.01)
    field = body_direction(states, DEFAULT_FIELD.ned_ut())
    gravity = np.array([s.specific_force_mps2 for s in states])
    assert len(set(geodesic.sections(field).tolist())) == 80
    assert len(set(geodesic.sections(gravity).tolist())) == 80
    rates = np.degrees(np.linalg.norm([s.angular_velocity_rads for s in states], axis=1))
    assert np.median(rates) > 60.0 and rates.max() < 170.0


def test_resume_base_carries_the_device_back_and_plays_the_base_from_its_start() -> None:
    base = create_scenario("handheld", seed=4)
    motion = ControllableMotion(create_scenario("handheld", seed=4))
    _advance(motion, 3.0)
    motion.turn_to(qm.from_euler(0.0, math.radians(90.0), 0.0))
    _advance(motion, 7.0)
    motion.tumble()
    _advance(motion, 20.0)
    change = motion.resume_base(delay_s=0.7)
    assert change.kind == "base"
    start = change.settled_s
    before = motion.truth_at(start - 1e-6).quaternion
    for tau in np.arange(0.0, 40.0, 0.05):
        ours, theirs = motion.truth_at(start + float(tau)), base.truth(float(tau))
        # Equal up to the rounding of start + tau - start.
        tol = {"rtol": 1e-12, "atol": 1e-12}
        np.testing.assert_allclose(ours.angular_velocity_rads, theirs.angular_velocity_rads, **tol)
        np.testing.assert_allclose(ours.position_m, theirs.position_m, **tol)
        np.testing.assert_allclose(ours.acceleration_mps2, theirs.acceleration_mps2, **tol)
        assert qm.angle_between(ours.quaternion, theirs.quaternion) < 1e-12
    assert np.dot(before, motion.truth_at(start).quaternion) > 0.999  # the sign continues too


def test_resume_base_refuses_a_base_time_where_the_base_moves() -> None:
    motion = ControllableMotion(create_scenario("tumble"))
    with pytest.raises(ValueError, match="moves at its time 10"):
        motion.resume_base(base_time_s=10.0)


def test_a_device_reboot_does_not_rewind_the_motion() -> None:
    """The device's clock restarts at 0; the motion carries on from where it was."""
    motion = ControllableMotion(create_scenario("handheld"))
    motion.tumble()
    _advance(motion, 12.0)
    expected = [motion.truth_at(12.0 + dt) for dt in (0.0, 0.005, 0.01)]
    got = [motion.truth(dt) for dt in (0.0, 0.005, 0.01)]
    for e, g, dt in zip(expected, got, (0.0, 0.005, 0.01), strict=True):
        np.testing.assert_array_equal(e.quaternion, g.quaternion)
        assert g.time_s == dt  # the device's own time stamp
    assert motion.now_s == pytest.approx(12.01)


def test_commands_from_another_thread_while_sampling_keep_the_truth_smooth() -> None:
    motion = ControllableMotion(create_scenario("handheld", seed=5))
    sampled: list[tuple[float, np.ndarray, np.ndarray]] = []
    done = threading.Event()

    def simulator() -> None:
        t = 0.0
        while not done.is_set() or t < 60.0:
            t += 0.005
            s = motion.truth(t)
            sampled.append((t, s.quaternion, s.angular_velocity_rads))

    thread = threading.Thread(target=simulator)
    thread.start()
    commands = [
        motion.hold,
        motion.tumble,
        lambda: motion.turn_to((0.0, 1.0, 0.0, 0.0)),
        lambda: motion.turn_about("X", 1),
        motion.resume_base,
    ]
    for i in range(40):
        commands[i % len(commands)]()
        done.wait(0.005)
    done.set()
    thread.join(timeout=30.0)
    assert not thread.is_alive()
    assert motion.changes == 40
    times = np.array([s[0] for s in sampled])
    assert np.all(np.diff(times) > 0)
    q = np.array([s[1] for s in sampled])
    w = np.array([s[2] for s in sampled])
    # Per 5 ms step: the attitude moves by rate * dt (< 0.02 rad), the rate by at most the peak
    # angular acceleration * dt (settling a tumble: ~10 rad/s^2 -> 0.05 rad/s); a jump would be
    # the whole rate (~1 rad/s).
    assert np.all(np.abs(np.sum(q[1:] * q[:-1], axis=1)) > np.cos(0.01))
    assert np.abs(np.diff(w, axis=0)).max() < 0.1


@pytest.mark.parametrize(
    "call",
    [
        lambda m: m.turn_to((1.0, 0.0, 0.0, 0.0), delay_s=-1.0),
        lambda m: m.turn_about("X", 0),
        lambda m: m.turn_about((0.0, 0.0, 0.0), 1),
        lambda m: m.truth(math.nan),
        lambda m: m.truth(-1.0),
    ],
)
def test_bad_commands_and_times_are_refused(call) -> None:
    motion = ControllableMotion(create_scenario("still"))
    with pytest.raises(ValueError):
        call(motion)
    assert motion.changes == 0
