"""``handheld``: a device that lies on a table, is picked up, carried, turned about in the hand
and put down again, with rests, repeating: a scenario whose position an IMU can hold.

Each repetition visits ``HandheldMotion.spots`` places on a desk (0.3-1.0 m from the start) and
comes back to the start: rest there, then one *excursion* to the next place. An excursion grabs
the device (a small tilt), lifts it by 0.15-0.35 m, carries it over, turns it to a new heading,
tilts it in one or two "looks" while carrying it (roll up to 45 deg, pitch up to 35 deg, as a
person turning it to see it), and lowers it onto the table again, level; the pieces overlap, so
the device never stops in the air. At every rest it lies still on the table for 4-9 s: long
enough for a filter's zero-velocity update, which is what keeps the position bounded. Each
repetition (about 35-45 s) draws a plan of its own.

Every coordinate (north, east, down, roll, pitch, yaw) is a sum of smooth pieces with closed-form
derivatives: ``step`` (smootherstep 10x^3 - 15x^4 + 6x^5) and ``bump`` (64 x^3 (1-x)^3, up and
back), both with zero velocity and acceleration at their ends, so velocity, acceleration, rates and
angular accelerations are continuous everywhere and the truth (from ``truth_from_euler``) is
self-consistent. As a hand moves a small board: accelerations under 2.5 m/s^2, speeds under
1 m/s, turn rates under 150 deg/s (measured over 10 minutes of six seeds); the device rests
about 60 % of the time, and an excursion takes 3.2-5.4 s.

Why it looks like this (measured with the ``ekf`` on the default device, calibrated): the ekf's
position error grows while the device is in the hand, through the tilt error that the hand's
accelerations cause, and is frozen at each rest; so the looks happen during the carry rather than
after it, the hand grabs before it lifts (a gentle lift straight from rest is taken for rest for a
moment, which cost ~2 cm of height per excursion), and every repetition differs (one plan
repeated made the same errors add up linearly). The error then grows slowly, like a random walk:
about 2 m after 10 min, 3-5 m after an hour, against 235 m in 10 min for ``tumble``.
"""

from __future__ import annotations

import bisect
import math
import threading
from dataclasses import dataclass

import numpy as np

from bridge import quaternion as qm
from bridge.sim.motion import TruthState, truth_from_euler

_NORTH, _EAST, _DOWN, _ROLL, _PITCH, _YAW = range(6)


@dataclass(frozen=True)
class HandheldMotion:
    """How the hand moves; ranges are drawn uniformly per excursion."""

    start_rest_s: float = 5.0
    """Still at the start, so filters can settle (and at the start of every repetition)."""
    rest_s: tuple[float, float] = (4.0, 9.0)
    spots: int = 4
    """Places visited per repetition, the start included."""
    spot_distance_m: tuple[float, float] = (0.3, 1.0)
    """Distance of each place from the start."""
    grab_deg: float = 4.0
    grab_s: float = 0.8
    grab_lead_s: float = 0.3
    """Picking up starts with a small tilt (``grab_deg`` up and back over ``grab_s``); the lift
    follows ``grab_lead_s`` later. The turn at once tells a filter's rest detector that the
    device moves (its gyro threshold reacts faster than the accelerometer's to a gentle lift)."""
    lift_m: tuple[float, float] = (0.15, 0.35)
    lift_s: tuple[float, float] = (0.9, 1.3)
    carry_s_per_m: float = 1.2
    carry_min_s: float = 1.4
    """A carry over d metres takes carry_min_s + carry_s_per_m * d (peak speed 1.9 d / T)."""
    heading_change_deg: tuple[float, float] = (30.0, 150.0)
    turn_rate_dps: float = 60.0
    """Mean rate of a heading change (its peak is 1.9 times this)."""
    looks: tuple[int, int] = (1, 2)
    """Tilts per excursion ("turned about" to look at it), spread over the carry."""
    look_roll_deg: float = 45.0
    look_pitch_deg: float = 35.0
    look_min_s: float = 1.6
    """Shortest time the looks of an excursion are spread over."""
    look_rate_dps: float = 70.0
    """A look's roll and pitch are each kept to at most this peak rate."""
    sway_deg: float = 5.0
    """A slow tilt over the whole excursion, so the device never stops in the air."""
    initial_yaw_deg: float = 40.0


DEFAULT_HANDHELD_MOTION = HandheldMotion()


def _step(x: float) -> tuple[float, float, float]:
    """Smootherstep and its first two derivatives (per unit x), clamped outside [0, 1]."""
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0, 0.0
    x2 = x * x
    return (
        x2 * x * (10.0 - 15.0 * x + 6.0 * x2),
        30.0 * x2 * (1.0 - x) ** 2,
        60.0 * x * (1.0 - x) * (1.0 - 2.0 * x),
    )


def _bump(x: float) -> tuple[float, float, float]:
    """64 x^3 (1 - x)^3 (peak 1 at x = 1/2) and its first two derivatives, 0 outside [0, 1]."""
    if x <= 0.0 or x >= 1.0:
        return 0.0, 0.0, 0.0
    y = 1.0 - x
    return (
        64.0 * x**3 * y**3,
        192.0 * x * x * y * y * (y - x),
        384.0 * x * y * ((y - x) ** 2 - x * y),
    )


_SHAPES = {"step": _step, "bump": _bump}
_BUMP_PEAK_SLOPE = 192.0 / (25.0 * math.sqrt(5.0))
"""max |d/dx 64 x^3 (1 - x)^3| on [0, 1]: at x = 1/2 -/+ 1/(2 sqrt 5), where x (1 - x) = 1/5
and 1 - 2x = 1/sqrt 5, so 192 / 25 / sqrt 5 = 3.43."""


@dataclass(frozen=True)
class Piece:
    """``amplitude * shape((t - start_s) / duration_s)`` added to one coordinate (0..5: north,
    east, down in m, roll, pitch, yaw in rad), ``t`` from the start of its excursion."""

    coordinate: int
    start_s: float
    duration_s: float
    amplitude: float
    shape: str


@dataclass(frozen=True)
class _Phase:
    start_s: float
    duration_s: float
    pose: tuple[float, ...]
    """The six coordinates at the phase's start (rest pose)."""
    pieces: tuple[Piece, ...]
    """Empty for a rest."""


class HandheldScenario:
    """See the module docstring. Every repetition has a plan of its own, drawn from
    (``seed``, repetition number) when the truth first reaches it, so a long run does not repeat
    one pattern (errors that one plan makes a filter commit then do not add up period after
    period); each starts and ends at rest at the start place and heading."""

    name = "handheld"
    description = (
        "lies still, picked up, carried, turned about in the hand and put down again on tables "
        "up to 1.5 m apart, 4-9 s rests, repeats with new moves (seeded)"
    )

    def __init__(self, seed: int = 0, motion: HandheldMotion = DEFAULT_HANDHELD_MOTION) -> None:
        if motion.spots < 2:
            raise ValueError(f"a handheld repetition visits at least 2 places, got {motion.spots}")
        self.seed = seed
        self.motion = motion
        self._lock = threading.Lock()
        self._phases: list[_Phase] = []
        self._starts: list[float] = []
        self._end_s = 0.0
        self._repetitions = 0
        self._extend(0.0)

    def _extend(self, t_s: float) -> None:
        """Plan repetitions until one covers ``t_s``."""
        with self._lock:
            while self._end_s <= t_s:
                phases = self._repetition(self._repetitions, self._end_s)
                self._phases += phases
                self._starts += [p.start_s for p in phases]
                self._end_s = phases[-1].start_s + phases[-1].duration_s
                self._repetitions += 1

    def _repetition(self, index: int, t0: float) -> list[_Phase]:
        m = self.motion
        rng = np.random.default_rng([self.seed, 0x4A4E44, index])
        spots = [(0.0, 0.0)]
        for _ in range(m.spots - 1):
            distance = rng.uniform(*m.spot_distance_m)
            bearing = rng.uniform(0.0, 2.0 * math.pi)
            spots.append((distance * math.cos(bearing), distance * math.sin(bearing)))
        spots.append((0.0, 0.0))
        yaw0 = math.radians(m.initial_yaw_deg)
        yaws = [yaw0]
        widest = math.radians(m.heading_change_deg[1])
        while len(yaws) < m.spots:
            change = math.radians(rng.uniform(*m.heading_change_deg))
            yaw = yaws[-1] + change * rng.choice([-1.0, 1.0])
            if abs(yaw - yaw0) <= widest:  # so the way back is a turn of a hand too
                yaws.append(yaw)
        yaws.append(yaw0)  # back to the start heading: repetitions join without a seam
        phases: list[_Phase] = []
        t = t0
        for k in range(m.spots):
            pose = (spots[k][0], spots[k][1], 0.0, 0.0, 0.0, yaws[k])
            rest = m.start_rest_s if k == 0 else rng.uniform(*m.rest_s)
            phases.append(_Phase(t, rest, pose, ()))
            t += rest
            target = (spots[k + 1][0], spots[k + 1][1], yaws[k + 1])
            pieces, duration = self._excursion(rng, pose, target)
            phases.append(_Phase(t, duration, pose, pieces))
            t += duration
        return phases

    def _excursion(
        self, rng: np.random.Generator, pose: tuple[float, ...], target: tuple[float, float, float]
    ) -> tuple[tuple[Piece, ...], float]:
        m = self.motion
        lift = rng.uniform(*m.lift_m)
        lift_s = rng.uniform(*m.lift_s)
        # The hand grabs the device (a small tilt) before it lifts it.
        grab = math.radians(m.grab_deg) * rng.choice([-1.0, 1.0])
        pieces = [
            Piece(_ROLL, 0.0, m.grab_s, grab, "bump"),
            Piece(_DOWN, m.grab_lead_s, lift_s, -lift, "step"),
        ]
        dn, de = target[0] - pose[_NORTH], target[1] - pose[_EAST]
        carry_s = m.carry_min_s + m.carry_s_per_m * math.hypot(dn, de)
        carry_at = m.grab_lead_s + 0.6 * lift_s
        pieces += [
            Piece(_NORTH, carry_at, carry_s, dn, "step"),
            Piece(_EAST, carry_at, carry_s, de, "step"),
        ]
        turn = target[2] - pose[_YAW]
        turn_s = max(1.2, abs(math.degrees(turn)) / m.turn_rate_dps)
        turn_at = m.grab_lead_s + 0.4 * lift_s
        pieces.append(Piece(_YAW, turn_at, turn_s, turn, "step"))
        ends = [carry_at + carry_s, turn_at + turn_s]
        # The looks happen while the device is carried, so it is not held long: the time in the
        # hand between two rests is what a filter's position error grows over.
        looks = int(rng.integers(m.looks[0], m.looks[1] + 1))
        looks_at = m.grab_lead_s + 0.5 * lift_s
        window = max(carry_at + carry_s - looks_at, m.look_min_s)
        look_s = 1.4 * window / (looks + 0.4)
        for k in range(looks):
            at = looks_at + k * look_s / 1.4
            cap = math.radians(m.look_rate_dps) * look_s / _BUMP_PEAK_SLOPE
            roll = min(math.radians(m.look_roll_deg), cap) * rng.uniform(-1.0, 1.0)
            pitch = min(math.radians(m.look_pitch_deg), cap) * rng.uniform(-1.0, 1.0)
            pieces.append(Piece(_ROLL, at, look_s, roll, "bump"))
            pieces.append(Piece(_PITCH, at + 0.1 * look_s, look_s, pitch, "bump"))
            ends.append(at + 1.1 * look_s)
        lower_s = rng.uniform(*m.lift_s)
        lower_at = max(ends) - 0.4
        pieces.append(Piece(_DOWN, lower_at, lower_s, lift, "step"))
        duration = lower_at + lower_s
        sway = math.radians(m.sway_deg) * rng.choice([-1.0, 1.0])
        pieces.append(Piece(_PITCH, 0.0, duration, sway, "bump"))
        return tuple(pieces), duration

    def phases(self, until_s: float) -> list[tuple[str, float, float]]:
        """("rest" or "carry", start_s, duration_s) of every phase that starts before
        ``until_s``."""
        self._extend(until_s)
        return [
            ("carry" if p.pieces else "rest", p.start_s, p.duration_s)
            for p in self._phases
            if p.start_s < until_s
        ]

    def _coordinates(self, t_s: float) -> tuple[list[float], list[float], list[float]]:
        """The six coordinates, their rates and their accelerations at ``t_s`` (>= 0)."""
        if t_s >= self._end_s:
            self._extend(t_s)
        phase = self._phases[bisect.bisect_right(self._starts, t_s) - 1]
        value = list(phase.pose)
        rate = [0.0] * 6
        accel = [0.0] * 6
        local = t_s - phase.start_s
        for piece in phase.pieces:
            f, df, ddf = _SHAPES[piece.shape]((local - piece.start_s) / piece.duration_s)
            scale = piece.amplitude / piece.duration_s
            value[piece.coordinate] += piece.amplitude * f
            rate[piece.coordinate] += scale * df
            accel[piece.coordinate] += scale / piece.duration_s * ddf
        return value, rate, accel

    def pose(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Quaternion and position only (before time 0 the device lay where it starts)."""
        value, _, _ = self._coordinates(max(0.0, t_s))
        return np.array(qm.from_euler(*value[3:])), np.array(value[:3])

    def truth(self, t_s: float) -> TruthState:
        if not (t_s >= 0.0 and math.isfinite(t_s)):
            raise ValueError(f"scenario time must be finite and >= 0 s, got {t_s!r}")
        value, rate, accel = self._coordinates(t_s)
        return truth_from_euler(t_s, value[3:], rate[3:], value[:3], rate[:3], accel[:3])
