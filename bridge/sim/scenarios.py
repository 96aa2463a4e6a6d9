"""Scenarios: endless, smooth, reproducible motions with ground truth.

Every scenario answers ``truth(t_s)`` for any t_s >= 0; finite motions repeat with a pause between
repetitions, and the pose is continuous across the seam. All are built from closed forms (no
integration, no state), so evaluating a time costs a few microseconds and the same time always
gives the same truth.

- ``still``: at rest, roll 3 deg, pitch -2 deg, yaw 40 deg.
- ``tumble``: smooth random rotation in all axes about a fixed point (seeded).
- ``smr-square``: the 2015 report's square drive: 5 s still, then four times (drive 1.2 m,
  stop 1.5 s, turn 90 deg LEFT in place, stop), 5 s still at the end; period 51.5 s. The path runs
  counter-clockwise seen from above; heading 20, -70, -160, -250 (= 110) deg, back to 20.
- ``smr-straight``: the report's out-and-back drive: 5 s still, drive 5 m, stop, turn 180 deg
  left, stop, drive 5 m back, 5 s still at the start point, then turn 180 deg right to face the
  start heading again (so the next repetition is the same drive); period 58.3 s.
- ``handheld`` (``bridge.sim.handheld``): lies on a table, is picked up, carried, turned about
  and put down on another table, with rests, repeating; a motion whose position an IMU can hold.

The ground-robot courses start at the origin heading 20 deg (east of north), on a level floor with
a tiny deterministic pitch/roll vibration while moving (at most 0.1 deg; none when stopped).
Drives cruise at 0.3 m/s with 1.5 s S-curve ramps (peak 0.3 m/s^2), turns at 60 deg/s with 0.75 s
ramps; velocity and acceleration are continuous everywhere. The IMU is at the turning centre.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from bridge import quaternion as qm
from bridge.sim.handheld import HandheldScenario
from bridge.sim.motion import SCurve, TruthState, truth_from_euler


class Scenario(Protocol):
    """A source of ground truth over time."""

    name: str
    description: str

    def truth(self, t_s: float) -> TruthState:
        """The true state at ``t_s`` seconds (any t_s >= 0)."""
        ...


def _check_time(t_s: float) -> None:
    if not (t_s >= 0.0 and math.isfinite(t_s)):
        raise ValueError(f"scenario time must be finite and >= 0 s, got {t_s!r}")


_ZERO3 = (0.0, 0.0, 0.0)


class StillScenario:
    """At rest with a small fixed tilt: what a gyro-bias or level calibration sees."""

    name = "still"
    description = "at rest, tilted roll 3 deg, pitch -2 deg, yaw 40 deg"

    def __init__(
        self, roll_deg: float = 3.0, pitch_deg: float = -2.0, yaw_deg: float = 40.0
    ) -> None:
        self.euler_rad = (math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))
        self._state = truth_from_euler(0.0, self.euler_rad, _ZERO3, _ZERO3, _ZERO3, _ZERO3)

    def pose(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        return np.array(qm.from_euler(*self.euler_rad)), np.zeros(3)

    def truth(self, t_s: float) -> TruthState:
        _check_time(t_s)
        s = self._state
        return TruthState(
            time_s=t_s,
            quaternion=s.quaternion.copy(),
            angular_velocity_rads=np.zeros(3),
            specific_force_mps2=s.specific_force_mps2.copy(),
            position_m=np.zeros(3),
            velocity_mps=np.zeros(3),
            acceleration_mps2=np.zeros(3),
        )


_PITCH_WIGGLE_MAX_RAD = math.radians(8.0)


class TumbleScenario:
    """Smooth random rotation about a fixed point: a device turned over and over in the hand,
    after lying still for the first seconds (as a device does when the bridge starts).

    Each ZYX Euler angle is a slow drift plus a slow large swing plus two faster wiggles, all
    drawn from ``seed``: roll and yaw drift at 10-20 deg/s (random sign) so they keep turning
    round, upside down included; each angle swings with a 0.04-0.08 Hz sinusoid (pitch by
    30-45 deg, its wiggles capped at 8 deg each, so pitch stays within about +/-61 deg and
    Euler-angle filters such as the 2015 report's stay clear of gimbal lock); two sinusoids at
    0.12-0.5 Hz add 10-24 deg/s of rate each. Random phases. The body rates peak around
    100-130 deg/s, and the gravity and field directions sweep most of the sphere within a couple
    of minutes.
    """

    name = "tumble"
    description = (
        "picked up after 3 s on the table, then smooth random rotation in all axes (seeded), "
        "peak rates ~120 deg/s"
    )
    START_REST_S = 3.0
    PICKUP_S = 2.0

    def __init__(self, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        drift_dps = rng.uniform(10.0, 20.0, size=3) * rng.choice([-1.0, 1.0], size=3)
        drift_dps[1] = 0.0  # pitch swings instead
        slow_amplitude_deg = np.array(
            [rng.uniform(30.0, 60.0), rng.uniform(30.0, 45.0), rng.uniform(30.0, 60.0)]
        )
        slow_hz = rng.uniform(0.04, 0.08, size=3)
        fast_hz = np.exp(rng.uniform(math.log(0.12), math.log(0.5), size=(3, 2)))
        fast_rate_dps = rng.uniform(10.0, 24.0, size=(3, 2))
        phases = rng.uniform(0.0, 2.0 * math.pi, size=(3, 3))
        # Stored as plain floats: math.sin on nine scalars is cheaper than numpy on tiny arrays.
        self._drift_rads = tuple(math.radians(d) for d in drift_dps)
        self._terms = []
        for i in range(3):
            w_slow = 2.0 * math.pi * slow_hz[i]
            terms = [(math.radians(slow_amplitude_deg[i]), w_slow, phases[i, 0])]
            for k in range(2):
                w = 2.0 * math.pi * fast_hz[i, k]
                amplitude = math.radians(fast_rate_dps[i, k]) / w
                if i == 1:
                    amplitude = min(amplitude, _PITCH_WIGGLE_MAX_RAD)
                terms.append((amplitude, w, phases[i, k + 1]))
            self._terms.append([(float(a), float(w), float(p)) for a, w, p in terms])
        self.seed = seed

    def _motion_time(self, t_s: float) -> tuple[float, float]:
        """Warped time tau(t) and its rate: still for ``START_REST_S`` (the device lies on the
        table as the bridge starts), then a smooth pick-up over ``PICKUP_S`` in which the motion
        speeds up from nothing (tau' goes 0 -> 1 along a smoothstep, so rates and angular
        accelerations stay continuous), then the tumble proper."""
        u = (t_s - self.START_REST_S) / self.PICKUP_S
        if u <= 0.0:
            return 0.0, 0.0
        if u < 1.0:
            return self.PICKUP_S * (u**3 - 0.5 * u**4), 3.0 * u * u - 2.0 * u**3
        return t_s - self.START_REST_S - 0.5 * self.PICKUP_S, 1.0

    def _angles(self, t_s: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
        t_s, speed = self._motion_time(t_s)
        angles = []
        rates = []
        for drift, terms in zip(self._drift_rads, self._terms, strict=True):
            a = drift * t_s
            r = drift
            for amplitude, w, phase in terms:
                arg = w * t_s + phase
                a += amplitude * math.sin(arg)
                r += amplitude * w * math.cos(arg)
            angles.append(a)
            rates.append(r * speed)
        return tuple(angles), tuple(rates)

    def pose(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        angles, _ = self._angles(t_s)
        return np.array(qm.from_euler(*angles)), np.zeros(3)

    def truth(self, t_s: float) -> TruthState:
        _check_time(t_s)
        angles, rates = self._angles(t_s)
        return truth_from_euler(t_s, angles, rates, _ZERO3, _ZERO3, _ZERO3)


# --- ground robot courses ------------------------------------------------------------------------


@dataclass(frozen=True)
class Leg:
    """One piece of a ground course: ``("still", seconds)``, ``("drive", metres)`` forward, or
    ``("turn", degrees)`` in place (positive = right/clockwise seen from above, as NED yaw)."""

    kind: str
    amount: float


@dataclass(frozen=True)
class _PlannedLeg:
    start_s: float
    duration_s: float
    kind: str
    profile: SCurve | None
    direction: float
    north_m: float
    east_m: float
    yaw_rad: float


@dataclass(frozen=True)
class RobotMotion:
    """How a ground robot moves: S-curve speeds and the in-motion vibration."""

    cruise_speed_mps: float = 0.3
    speed_ramp_s: float = 1.5
    """Time to reach cruise speed: peak acceleration 1.5 * 0.3 / 1.5 = 0.3 m/s^2."""
    turn_rate_dps: float = 60.0
    turn_ramp_s: float = 0.75
    """Peak yaw acceleration 1.5 * 60 / 0.75 = 120 deg/s^2."""
    vibration_roll_deg: float = 0.1
    vibration_roll_hz: float = 3.1
    vibration_pitch_deg: float = 0.08
    vibration_pitch_hz: float = 4.7
    """Pitch/roll vibration amplitudes at full speed, scaled by (speed / cruise speed) so the
    robot is perfectly level whenever it stands still. Zero amplitudes turn it off."""


DEFAULT_ROBOT_MOTION = RobotMotion()


class GroundCourse:
    """A small ground robot driving a course of legs on a level floor, repeated forever.

    The course must end where it started (position and heading modulo 360 deg) so the loop has no
    seam. Yaw is kept continuous across repetitions by flipping the quaternion's sign for each
    odd whole revolution the course turns.
    """

    def __init__(
        self,
        name: str,
        description: str,
        legs: list[Leg],
        initial_yaw_deg: float = 20.0,
        motion: RobotMotion = DEFAULT_ROBOT_MOTION,
        seed: int = 0,
    ) -> None:
        self.name = name
        self.description = description
        self.motion = motion
        self.initial_yaw_rad = math.radians(initial_yaw_deg)
        planned: list[_PlannedLeg] = []
        t = 0.0
        north = east = 0.0
        yaw = self.initial_yaw_rad
        for leg in legs:
            if leg.kind == "still":
                if leg.amount <= 0:
                    raise ValueError(f"a still leg needs a positive duration, got {leg.amount} s")
                planned.append(_PlannedLeg(t, leg.amount, "still", None, 1.0, north, east, yaw))
                t += leg.amount
            elif leg.kind == "drive":
                profile = SCurve(leg.amount, motion.cruise_speed_mps, motion.speed_ramp_s)
                planned.append(
                    _PlannedLeg(t, profile.duration_s, "drive", profile, 1.0, north, east, yaw)
                )
                t += profile.duration_s
                north += leg.amount * math.cos(yaw)
                east += leg.amount * math.sin(yaw)
            elif leg.kind == "turn":
                profile = SCurve(
                    math.radians(abs(leg.amount)),
                    math.radians(motion.turn_rate_dps),
                    motion.turn_ramp_s,
                )
                direction = 1.0 if leg.amount > 0 else -1.0
                planned.append(
                    _PlannedLeg(t, profile.duration_s, "turn", profile, direction, north, east, yaw)
                )
                t += profile.duration_s
                yaw += math.radians(leg.amount)
            else:
                raise ValueError(f"unknown leg kind {leg.kind!r}; expected still, drive or turn")
        if not planned or planned[0].kind != "still" or planned[-1].kind != "still":
            raise ValueError("a course must start and end with a still leg (the pauses)")
        revolutions = (yaw - self.initial_yaw_rad) / (2.0 * math.pi)
        if abs(north) > 1e-9 or abs(east) > 1e-9 or abs(revolutions - round(revolutions)) > 1e-9:
            raise ValueError(
                f"course {name!r} does not return to its start: ends at N {north:.3f} m, "
                f"E {east:.3f} m, turned {math.degrees(yaw - self.initial_yaw_rad):.1f} deg"
            )
        self._legs = planned
        self._starts = [leg.start_s for leg in planned]
        self.period_s = t
        self._odd_revolutions = round(revolutions) % 2 == 1
        self._vib = (
            math.radians(motion.vibration_roll_deg),
            2.0 * math.pi * motion.vibration_roll_hz,
            math.radians(motion.vibration_pitch_deg),
            2.0 * math.pi * motion.vibration_pitch_hz,
        )
        rng = np.random.default_rng(seed)
        self._vib_phase = tuple(float(p) for p in rng.uniform(0.0, 2.0 * math.pi, size=2))

    @property
    def legs(self) -> list[tuple[str, float, float]]:
        """(kind, start_s, duration_s) of each leg in one repetition."""
        return [(leg.kind, leg.start_s, leg.duration_s) for leg in self._legs]

    def _state(self, t_s: float) -> tuple[tuple[float, ...], ...]:
        cycle, tc = divmod(t_s, self.period_s)
        leg = self._legs[max(0, bisect.bisect_right(self._starts, tc) - 1)]
        north, east, yaw = leg.north_m, leg.east_m, leg.yaw_rad
        vn = ve = an = ae = 0.0
        yaw_rate = 0.0
        activity = activity_rate = 0.0
        if leg.profile is not None:
            travelled, speed, accel = leg.profile.at(tc - leg.start_s)
            peak = leg.profile.peak_speed
            activity, activity_rate = speed / peak, accel / peak
            if leg.kind == "drive":
                c, s = math.cos(yaw), math.sin(yaw)
                north += travelled * c
                east += travelled * s
                vn, ve, an, ae = speed * c, speed * s, accel * c, accel * s
            else:
                yaw += leg.direction * travelled
                yaw_rate = leg.direction * speed
        roll = pitch = roll_rate = pitch_rate = 0.0
        if activity > 0.0:
            roll_amp, roll_w, pitch_amp, pitch_w = self._vib
            arg_r = roll_w * t_s + self._vib_phase[0]
            arg_p = pitch_w * t_s + self._vib_phase[1]
            sr, cr = math.sin(arg_r), math.cos(arg_r)
            sp, cp = math.sin(arg_p), math.cos(arg_p)
            roll = roll_amp * activity * sr
            roll_rate = roll_amp * (activity_rate * sr + activity * roll_w * cr)
            pitch = pitch_amp * activity * sp
            pitch_rate = pitch_amp * (activity_rate * sp + activity * pitch_w * cp)
        sign = -1.0 if self._odd_revolutions and int(cycle) % 2 == 1 else 1.0
        return (
            (roll, pitch, yaw),
            (roll_rate, pitch_rate, yaw_rate),
            (north, east, 0.0),
            (vn, ve, 0.0),
            (an, ae, 0.0),
            (sign,),
        )

    def pose(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Quaternion and position only; defined for negative t too (the loop extends back)."""
        euler, _, position, _, _, (sign,) = self._state(t_s)
        return sign * np.array(qm.from_euler(*euler)), np.array(position)

    def truth(self, t_s: float) -> TruthState:
        _check_time(t_s)
        euler, rates, position, velocity, acceleration, (sign,) = self._state(t_s)
        return truth_from_euler(t_s, euler, rates, position, velocity, acceleration, sign)


START_PAUSE_S = 5.0
"""Still time before the first move, so filters can settle."""
END_PAUSE_S = 5.0
STOP_S = 1.5
"""Still time between the segments of a course."""


def _square_legs(side_m: float = 1.2) -> list[Leg]:
    legs = [Leg("still", START_PAUSE_S)]
    for i in range(4):
        legs += [Leg("drive", side_m), Leg("still", STOP_S), Leg("turn", -90.0)]
        legs.append(Leg("still", STOP_S if i < 3 else END_PAUSE_S))
    return legs


def _straight_legs(length_m: float = 5.0) -> list[Leg]:
    return [
        Leg("still", START_PAUSE_S),
        Leg("drive", length_m),
        Leg("still", STOP_S),
        Leg("turn", -180.0),
        Leg("still", STOP_S),
        Leg("drive", length_m),
        Leg("still", END_PAUSE_S),
        Leg("turn", 180.0),
        Leg("still", STOP_S),
    ]


def smr_square(seed: int = 0) -> GroundCourse:
    return GroundCourse(
        "smr-square",
        SCENARIOS["smr-square"],
        _square_legs(),
        seed=seed,
    )


def smr_straight(seed: int = 0) -> GroundCourse:
    return GroundCourse(
        "smr-straight",
        SCENARIOS["smr-straight"],
        _straight_legs(),
        seed=seed,
    )


SCENARIOS: dict[str, str] = {
    "still": StillScenario.description,
    "tumble": TumbleScenario.description,
    "smr-square": (
        "ground robot drives a 1.2 m square, turning left in place, 0.3 m/s, repeats "
        "(2015 report's test)"
    ),
    "smr-straight": (
        "ground robot drives 5 m, turns around left, drives back, turns to the start heading, "
        "repeats (2015 report's test)"
    ),
    "handheld": HandheldScenario.description,
}
"""Scenario name -> one-line description (for --help)."""


def create_scenario(name: str, seed: int = 0) -> Scenario:
    """Build a scenario by name; ``seed`` picks the tumble, the robots' vibration phases and the
    handheld plan."""
    if name == "still":
        return StillScenario()
    if name == "tumble":
        return TumbleScenario(seed)
    if name == "smr-square":
        return smr_square(seed)
    if name == "smr-straight":
        return smr_straight(seed)
    if name == "handheld":
        return HandheldScenario(seed)
    raise ValueError(f"unknown scenario {name!r}; expected one of {', '.join(SCENARIOS)}")
